"""The paper's figures of a run, drawn by :mod:`mapf_envs.plots`."""

from __future__ import annotations

from pathlib import Path

from mapf_envs.metrics import FlightLog


def write_figures(
    log: FlightLog, out_dir: str | Path, stem: str, use: str = "est", title: str | None = None
) -> list[Path]:
    """The paper's figures of one run as PNGs in ``out_dir``: ``<stem>_error.png`` (error
    over time per agent), ``<stem>_positions.png`` (x, y, z over time, flown vs planned),
    ``<stem>_paths3d.png`` (planned vs flown 3D paths, equal axis scales), each headed by
    ``title`` (method, scenario, run). Drawn by :mod:`mapf_envs.plots`."""
    from mapf_envs import plots

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        plots.plot_tracking_error(log, out / f"{stem}_error.png", use=use, title=title),
        plots.plot_positions(log, out / f"{stem}_positions.png", use=use, title=title),
        plots.plot_paths_3d(log, out / f"{stem}_paths3d.png", use=use, title=title),
    ]
