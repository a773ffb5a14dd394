"""The paper's experiment per positioning system: methods x ``localization=``.

Run: ``python benchmarks/paper_localization.py`` (13 runs per cell as the paper, 3 methods x
7 localizations = 273 flights, numpy physics: about 10 minutes on 2 shared cores;
``--runs 3`` for a quick look; ``--jobs`` worker processes).

Experiment 1 of Kulhan and Surynek: one CCBS plan (scenario ``arena-1``: 3 drones,
crossing paths, in the 2 x 2 x 2 m arena with the 8 Loco anchors in its corners) flown
``--runs`` times with each of the paper's methods (BHL: high-level go_to per plan
segment; BLL: position setpoints streamed along the plan; VLL: velocity commands towards
the plan when outside a box), through :func:`controllers.bench.sweep`, under each
positioning system: the statistical Loco model (``lps-statistical``), the firmware's EKF
over Loco TDoA2 / TDoA3 / TWR, Lighthouse, motion capture, and the truth (``perfect``).

Errors as the paper measured them: per run and agent, e(t) = |estimated position - plan|
over the flight (the paper logged the drones' own estimates every 10 ms), its max and its
time average; the table gives the mean over runs and agents of each (``max``, ``avg``),
the largest max over runs and agents (``worst``) and, for comparison, the same against
the true position (``max true``, ``avg true``, which the paper could not measure), beside
the paper's figures (its Table: BHL 0.644 / 0.223, BLL 0.662 / 0.241, VLL 0.601 / 0.282 m).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from controllers import PAPER_METHODS
from controllers.bench import summarize, sweep

LOCALIZATIONS = (
    "lps-statistical",
    "loco-tdoa3",
    "loco-tdoa2",
    "loco-twr",
    "lighthouse",
    "mocap",
    "perfect",
)
"""the columns of the experiment, the default Loco mode (``loco-tdoa3``) first after the
statistical model"""
PAPER = {"bhl": (0.644, 0.223), "bll": (0.662, 0.241), "vll": (0.601, 0.282)}
"""the paper's max and average error per method, m (experiment 1, 13 runs)"""


def run(runs: int, jobs: int, seed: int, physics: str, localizations) -> list[dict]:
    """The benchmark rows of every method under every localization."""
    rows = []
    for loc in localizations:
        t0 = time.perf_counter()
        res = sweep(list(PAPER_METHODS), ["arena-1"], runs, None, seed=seed, physics=physics,
                    localization=loc, jobs=jobs, progress=False)  # fmt: skip
        for spec, msg in res.errors:
            print(f"error: {spec.key}: {msg}", file=sys.stderr)
        rows += res.rows
        print(f"  {loc}: {res.flown} runs in {time.perf_counter() - t0:.0f} s", flush=True)
    return rows


def table(rows: list[dict], localizations) -> str:
    """The markdown table: method x localization, errors in m, the paper's row first."""
    by = {(s.controller, s.localization): s for s in summarize(rows)}
    head = ("| method | localization | max | worst | avg | max true | avg true | success |\n"
            "|---|---|---|---|---|---|---|---|")  # fmt: skip
    lines = [head]
    for c in PAPER_METHODS:
        pm, pa = PAPER[c]
        lines.append(f"| **{c.upper()}** | paper (Loco, 8 anchors) | {pm:.3f} | | {pa:.3f} | | | |")
        for loc in localizations:
            s = by.get((c, loc))
            if s is None:
                continue
            lines.append(
                f"| {c.upper()} | {loc} | {s.max_error:.3f} | {s.worst_max_error:.3f} | "
                f"{s.avg_error:.3f} | {s.max_error_true:.3f} | {s.avg_error_true:.3f} | "
                f"{s.success_rate:.0%} |"
            )
    return "\n".join(lines)


def ordering(rows: list[dict], localizations) -> str:
    """Per localization, the methods ordered by their max and by their avg error."""
    by = {(s.controller, s.localization): s for s in summarize(rows)}
    out = ["paper: max VLL < BHL < BLL, avg BHL < BLL < VLL"]
    for loc in localizations:
        got = [by[(c, loc)] for c in PAPER_METHODS if (c, loc) in by]
        mx = " < ".join(s.controller.upper() for s in sorted(got, key=lambda s: s.max_error))
        av = " < ".join(s.controller.upper() for s in sorted(got, key=lambda s: s.avg_error))
        out.append(f"{loc}: max {mx}, avg {av}")
    return "\n".join(out)


def main() -> None:
    """Fly the experiment and print the table and the orderings."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=13, help="runs per cell (default 13)")
    ap.add_argument("--jobs", "-j", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    ap.add_argument("--physics", choices=("numpy", "pybullet"), default="numpy")
    ap.add_argument("--localization", action="append", metavar="NAME",
                    help=f"repeatable (default: {', '.join(LOCALIZATIONS)})")  # fmt: skip
    ap.add_argument("--maps", type=Path, metavar="DIR",
                    help="also draw the estimate's error maps over the arena into DIR "
                         "(benchmarks/localization_maps.py)")  # fmt: skip
    a = ap.parse_args()
    locs = tuple(a.localization or LOCALIZATIONS)
    t0 = time.perf_counter()
    print(f"paper experiment (arena-1), {a.runs} runs per cell, {a.physics} physics:")
    rows = run(a.runs, a.jobs, a.seed, a.physics, locs)
    print()
    print(table(rows, locs))
    print()
    print(ordering(rows, locs))
    print(f"\n({time.perf_counter() - t0:.0f} s wall in all; errors in m: 'max' and 'avg' the "
          f"mean over runs and agents of each agent's max and time-averaged |estimate - plan|, "
          f"'worst' the largest max, 'true' against the true position)")  # fmt: skip
    if a.maps is not None:
        maps = Path(__file__).with_name("localization_maps.py")
        subprocess.run([sys.executable, str(maps), "--out", str(a.maps)], check=True)


if __name__ == "__main__":
    main()
