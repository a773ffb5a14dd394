"""Plots of a flight log (PNG, matplotlib's Agg canvas; no pyplot state, imported lazily).

* :func:`plot_tracking_error`: error (m) over plan time (s), one line per agent (the
  paper's error figure);
* :func:`plot_positions`: x, y, z (m) over time per agent, flown (solid) vs planned
  (dashed) (the paper's second figure);
* :func:`plot_paths_3d`: planned (dashed) vs flown (solid) 3D paths, x, y and z on one
  scale (metres are metres: a few centimetres of height noise look like what they are).

Each takes a :class:`mapf_envs.metrics.FlightLog` and a path, writes the PNG and returns
the path. ``use="est"`` (default, as the paper) or ``"true"`` picks the positions;
``title`` (e.g. "bhl on arena-1, run 0") heads the figure, followed by what is plotted.
The legends name the agents and, where the plan is drawn, the line styles.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mapf_envs.metrics import FlightLog, reference_positions, tracking_errors
from mapf_envs.render import COLORS


def _figure(w: float, h: float, projection: str | None = None, n: int = 1):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(n, 1, i + 1, projection=projection) for i in range(n)]
    return fig, axes


def _positions(log: FlightLog, use: str) -> np.ndarray:
    if use == "est":
        return log.est_pos
    if use == "true":
        if log.true_pos is None:
            raise ValueError("this flight log has no true positions")
        return log.true_pos
    raise ValueError(f"use must be 'est' or 'true', got {use!r}")


def _title(fig, title: str | None, what: str) -> None:
    fig.suptitle(f"{title}: {what}" if title else what, fontsize=11)


def _style_legend(ax, loc: str = "upper right") -> None:
    """The agents' colours and the two line styles: flown solid, plan dashed."""
    from matplotlib.lines import Line2D

    handles, labels = ax.get_legend_handles_labels()
    handles += [Line2D([], [], color="k", lw=1.2), Line2D([], [], color="k", ls="--", lw=0.8)]
    labels += ["flown", "plan"]
    ax.legend(handles, labels, loc=loc, fontsize=8)


def _save(fig, path) -> Path:
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, format="png")
    return path


def plot_tracking_error(log: FlightLog, path, use: str = "est", title: str | None = None) -> Path:
    """Tracking error (m) over plan time (s) per agent."""
    fig, (ax,) = _figure(8, 4)
    _title(fig, title, f"tracking error |{use} - plan|")
    err = tracking_errors(_positions(log, use), reference_positions(log.plan, log.times))
    for i, a in enumerate(log.agents):
        ax.plot(log.times, err[:, i], color=COLORS[i % len(COLORS)], label=a)
    ax.set_xlabel("plan time (s)")
    ax.set_ylabel(f"tracking error, {use} (m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def plot_positions(log: FlightLog, path, use: str = "est", title: str | None = None) -> Path:
    """x, y, z (m) over plan time (s) per agent: flown solid, planned dashed."""
    fig, axes = _figure(8, 7, n=3)
    _title(fig, title, f"positions ({use}) and plan")
    pos = _positions(log, use)
    ref = reference_positions(log.plan, log.times)
    for k, ax in enumerate(axes):
        for i, a in enumerate(log.agents):
            c = COLORS[i % len(COLORS)]
            ax.plot(log.times, pos[:, i, k], color=c, label=a)
            ax.plot(log.times, ref[:, i, k], color=c, ls="--", lw=0.8)
        ax.set_ylabel(f"{'xyz'[k]} (m)")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("plan time (s)")
    _style_legend(axes[0])
    return _save(fig, path)


def plot_paths_3d(log: FlightLog, path, use: str = "est", title: str | None = None) -> Path:
    """Planned (dashed) vs flown (solid) paths in 3D, equal scales on x, y, z (m)."""
    fig, (ax,) = _figure(7, 6, projection="3d")
    _title(fig, title, f"paths ({use}) and plan, equal axis scales")
    pos = _positions(log, use)
    for i, a in enumerate(log.agents):
        c = COLORS[i % len(COLORS)]
        wp = log.plan.waypoints[i]
        ax.plot(wp[:, 1], wp[:, 2], wp[:, 3], color=c, ls="--", lw=1)
        ax.plot(pos[:, i, 0], pos[:, i, 1], pos[:, i, 2], color=c, lw=1.2, label=a)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    pts = np.concatenate([pos.reshape(-1, 3), *(wp[:, 1:] for wp in log.plan.waypoints)])
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.05)
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    _style_legend(ax, loc="upper left")
    return _save(fig, path)
