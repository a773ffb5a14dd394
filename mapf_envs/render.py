"""Rendering: the arena, obstacles, drones, their plans and protection cylinders.

:class:`Renderer` draws with matplotlib's Agg canvas (no global pyplot state, imported
lazily) into one reused 3D figure: the static parts (arena box, obstacle boxes, planned
paths, goals) once, the moving parts (drones, their reference points, cylinder
wireframes) updated per frame. ``draw`` returns an (H, W, 3) uint8 frame. In ``human``
mode it also shows the frame in a pyplot window when a display exists; without one it
warns once and only draws off-screen.

:func:`save_video` writes frames as a GIF (or MP4 when ``imageio-ffmpeg`` is installed)
with imageio.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from planners.plan import Plan

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
          "tab:pink", "tab:olive", "tab:cyan", "tab:gray")  # fmt: skip


def _box_edges(lo, hi) -> list[np.ndarray]:
    """The 12 edges of an axis-aligned box as (2, 3) arrays."""
    c = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    edges = []
    for a in range(8):
        for b in range(a + 1, 8):
            if np.count_nonzero(c[a] != c[b]) == 1:
                edges.append(c[[a, b]])
    return edges


def _cylinder_lines(p: np.ndarray, r: float, h: float, n: int = 16) -> np.ndarray:
    """Wireframe of a vertical cylinder centred at p: (n + 1) * 2 points + 2 NaN breaks,
    as one (M, 3) polyline (two rings joined by NaN gaps)."""
    th = np.linspace(0.0, 2 * np.pi, n + 1)
    ring = np.column_stack([p[0] + r * np.cos(th), p[1] + r * np.sin(th), np.zeros(n + 1)])
    lo, hi = ring.copy(), ring.copy()
    lo[:, 2] = p[2] - h / 2
    hi[:, 2] = p[2] + h / 2
    gap = np.full((1, 3), np.nan)
    return np.vstack([lo, gap, hi])


class Renderer:
    """A reused matplotlib figure for one scenario and plan (module docstring)."""

    def __init__(self, scenario, plan: Plan, mode: str = "rgb_array", size=(640, 480)):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.mode = mode
        self.plan = plan
        self.scenario = scenario
        self.fig = Figure(figsize=(size[0] / 100, size[1] / 100), dpi=100)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_subplot(projection="3d")
        self.ax = ax
        lo, hi = scenario.arena
        for e in _box_edges(lo, hi):
            ax.plot(*e.T, color="0.6", lw=0.8)
        for box in scenario.obstacles:
            for e in _box_edges(box[0], box[1]):
                ax.plot(*e.T, color="0.3", lw=0.6)
        self.colors = [COLORS[i % len(COLORS)] for i in range(plan.n_agents)]
        for i, wp in enumerate(plan.waypoints):
            ax.plot(wp[:, 1], wp[:, 2], wp[:, 3], color=self.colors[i], lw=1, ls="--", alpha=0.7)
            ax.scatter(*wp[-1, 1:], color=self.colors[i], marker="x", s=30)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        self.drones = [ax.plot([], [], [], "o", color=c, ms=6)[0] for c in self.colors]
        self.refs = [ax.plot([], [], [], ".", color=c, ms=4, alpha=0.6)[0] for c in self.colors]
        self.cyls = [ax.plot([], [], [], color=c, lw=0.7)[0] for c in self.colors]
        self.title = ax.set_title("")
        self._window = None
        if mode == "human":
            if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
                import matplotlib.pyplot as plt

                self._plt = plt
                self._window = plt.figure("crazyflie_mapf")
            else:
                warnings.warn("render_mode='human' but no display: drawing off-screen only",
                              stacklevel=3)  # fmt: skip

    def draw(self, pos: np.ndarray, t: float, alive: np.ndarray | None = None) -> np.ndarray:
        """Update the drones at ``pos`` (N, 3) m at plan time ``t`` s; an (H, W, 3) uint8."""
        for i in range(self.plan.n_agents):
            p = pos[i]
            self.drones[i].set_data_3d([p[0]], [p[1]], [p[2]])
            if alive is not None and not alive[i]:
                self.drones[i].set_marker("X")
            ref = self.plan.position(i, t)
            self.refs[i].set_data_3d([ref[0]], [ref[1]], [ref[2]])
            shp = self.plan.shapes[i]
            h = shp.height if np.isfinite(shp.height) else 0.2
            c = _cylinder_lines(p, shp.radius, h)
            self.cyls[i].set_data_3d(c[:, 0], c[:, 1], c[:, 2])
        self.title.set_text(f"{self.scenario.name}  t = {t:5.2f} s")
        self.canvas.draw()
        frame = np.asarray(self.canvas.buffer_rgba())[:, :, :3].copy()
        if self._window is not None:
            self._window.clf()
            self._window.figimage(frame)
            self._plt.pause(0.001)
        return frame

    def close(self) -> None:
        """Close the matplotlib window, if one is open."""
        if self._window is not None:
            self._plt.close(self._window)
            self._window = None


def save_video(frames, path: str | Path, fps: float = 10.0) -> Path:
    """Write frames ((H, W, 3) uint8) to ``path``: ``.gif`` always, ``.mp4`` when
    imageio-ffmpeg is installed (ValueError naming the missing package otherwise)."""
    import imageio.v2 as imageio

    path = Path(path)
    frames = [np.asarray(f, dtype=np.uint8) for f in frames]
    if not frames:
        raise ValueError("save_video: no frames")
    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, frames, duration=1.0 / fps, loop=0)
    elif path.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError as err:
            raise ValueError("save_video: MP4 needs the imageio-ffmpeg package; use .gif") from err
        imageio.mimsave(path, frames, fps=fps)
    else:
        raise ValueError(f"save_video: unknown video format {path.suffix!r}; use .gif or .mp4")
    return path
