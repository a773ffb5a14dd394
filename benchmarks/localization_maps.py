"""Maps of the onboard estimate's error over the arena at flight height, per Loco mode and
anchor layout (and for Lighthouse), drawn from the estimator alone.

Run: ``python benchmarks/localization_maps.py --out DIR`` (about a minute).

A hovering drone sits at each point of a ``--grid`` x ``--grid`` grid over the 2 x 2 m
arena at ``--height`` m (the truth fixed, the IMU consistent with it); its Kalman filter
(:class:`mapf_envs.sim.localization.Estimator`, default models) starts 0.1 m off, runs
``--seconds`` s, and the map shows the RMS of the 3-D position error after ``--settle`` s.
Each point is a drone alone in its world (TWR anchors serve the drones of one world in
turns), all worlds sharing one installation (anchor offsets and survey errors, multipath,
base-station calibration).
Layouts: the paper's 8 corners of the 2 x 2 x 2 m box, and its 4 floor corners only.
Writes ``loco_error_maps.png`` and ``lighthouse_error_map.png`` to ``DIR`` and prints the
mean, median and max of each map, horizontal and vertical parts apart.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm, Normalize  # noqa: E402

from mapf_envs.sim.localization import Estimator  # noqa: E402
from mapf_envs.sim.localization.anchors import corner_anchors, floor_anchors  # noqa: E402
from mapf_envs.sim.localization.lighthouse import LighthouseConfig  # noqa: E402

DT = 0.002
BLOCK = 250


def error_map(
    system: str, anchors, grid: int, height: float, seconds: float, settle: float, seed: int, **kw
):
    """(rms3d, rms_xy, rms_z) each (grid, grid) m, and the grid's x, y (grid,) m."""
    xs = np.linspace(0.1, 1.9, grid)
    gx, gy = np.meshgrid(xs, xs, indexing="xy")
    pts = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, height)], axis=1)
    n = pts.shape[0]
    # one drone per world (TWR anchors serve the drones of a world in turns), all worlds
    # sharing world 0's installation: anchor offsets, survey errors, multipath, base stations
    est = Estimator(system, 1, n_worlds=n, anchors=anchors, **kw)
    est.reset(pts + [0.1, -0.1, 0.1], rng=np.random.default_rng(seed))
    if est.loco is not None:
        st = est.loco_state
        for arr in (st.bias, st.true_anchors, st.multipath):
            arr[:] = arr[0]
    else:
        est.bs_true_pos[:] = est.bs_true_pos[0]
        est.bs_true_rot[:] = est.bs_true_rot[0]
    pos = np.repeat(pts[None], BLOCK, 0)
    zero = np.zeros((BLOCK, n, 3))
    quat = np.zeros((BLOCK, n, 4))
    quat[..., 3] = 1.0
    sq3 = np.zeros(n)
    sqz = np.zeros(n)
    count = 0
    for b in range(int(round(seconds / (BLOCK * DT)))):
        out = est.advance(pos, zero, quat, zero, DT)
        if (b + 1) * BLOCK * DT > settle:
            err = out.pos - pts
            sq3 += (err**2).sum(axis=(0, 2))
            sqz += (err[..., 2] ** 2).sum(axis=0)
            count += BLOCK
    rms3 = np.sqrt(sq3 / count).reshape(grid, grid)
    rmsz = np.sqrt(sqz / count).reshape(grid, grid)
    rmsxy = np.sqrt(np.maximum(rms3**2 - rmsz**2, 0.0))
    return rms3, rmsxy, rmsz, xs


def _panel(ax, values, anchors, title, norm):
    im = ax.imshow(values, origin="lower", extent=(0, 2, 0, 2), norm=norm, cmap="viridis",
                   interpolation="nearest")  # fmt: skip
    if anchors is not None:
        ax.scatter(anchors[:, 0], anchors[:, 1], marker="^", c="red", s=40, clip_on=False)
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return im


def main() -> None:
    """Draw and save the maps (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="directory for the PNGs")
    ap.add_argument("--grid", type=int, default=11, help="points per side (default 11)")
    ap.add_argument("--height", type=float, default=1.0, help="flight height, m (default 1)")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated s per map")
    ap.add_argument("--settle", type=float, default=3.0, help="s ignored at the start")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    layouts = {"8 corners": corner_anchors(), "4 floor anchors": floor_anchors()}
    modes = ("loco-tdoa2", "loco-tdoa3", "loco-twr")
    maps = {}
    print(f"RMS 3-D position error at z = {args.height} m "
          f"(mean / median / max over the grid; xy and z means), metres")  # fmt: skip
    for lname, anchors in layouts.items():
        for mode in modes:
            r3, rxy, rz, xs = error_map(mode, anchors, args.grid, args.height, args.seconds,
                                        args.settle, args.seed)  # fmt: skip
            maps[lname, mode] = r3
            print(f"  {lname:<16} {mode:<11} {r3.mean():.3f} / {np.median(r3):.3f} / "
                  f"{r3.max():.3f}   xy {rxy.mean():.3f}  z {rz.mean():.3f}")  # fmt: skip
    fig, axes = plt.subplots(2, 3, figsize=(12, 7.5), constrained_layout=True)
    norm = LogNorm(vmin=0.01, vmax=1.0)  # one log scale for all six: 1 cm to 1 m
    for row, (lname, anchors) in enumerate(layouts.items()):
        for col, mode in enumerate(modes):
            r3 = np.clip(maps[lname, mode], 0.01, 1.0)
            title = f"{mode}, {lname}: mean {maps[lname, mode].mean() * 100:.1f} cm"
            im = _panel(axes[row, col], r3, anchors, title, norm)
    fig.colorbar(im, ax=axes, label="RMS 3-D position error [m] (clipped to 1 cm - 1 m)")
    fig.suptitle(f"Loco: onboard Kalman estimate's RMS error, hovering at z = {args.height} m "
                 f"(anchors: red, projected)")  # fmt: skip
    path = args.out / "loco_error_maps.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")
    lh = LighthouseConfig(occlusion_radius=0.0)
    r3, rxy, rz, xs = error_map("lighthouse", None, args.grid, args.height, args.seconds,
                                args.settle, args.seed, lighthouse=lh)  # fmt: skip
    print(f"  {'2 base stations':<16} {'lighthouse':<11} {r3.mean():.4f} / {np.median(r3):.4f} "
          f"/ {r3.max():.4f}   xy {rxy.mean():.4f}  z {rz.mean():.4f}")  # fmt: skip
    fig, ax = plt.subplots(figsize=(5.5, 4.5), constrained_layout=True)
    title = f"lighthouse (2 base stations): mean {r3.mean() * 1000:.1f} mm"
    im = _panel(ax, r3, None, title, Normalize(vmin=0.0, vmax=float(r3.max())))
    fig.colorbar(im, ax=ax, label="RMS position error [m]")
    path = args.out / "lighthouse_error_map.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
