"""How many agents each algorithm plans within the time limit, next to the reference CCBS.

On room-64-64-8, empty-16-16, den520d and warehouse-10-20-10-2-2 (task 1, the first N
agents, connectedness 3), for optimal ccbs, eccbs at w = 1.05, 1.1 and 1.5, and pp: the
largest N solved, sweeping N up in steps and stopping at the first N not solved within
the time limit (as the reference's sweep does). Every plan goes through the validator;
where the reference's optimum for that N is known, costs are checked against it (ccbs
equal, eccbs at most w times, every lower bound at most the optimum). Then 100 drones in
a 9.5 x 9.5 x 2.5 m hall with columns and a wall, planned by pp (goal: at most 10 s), and
eccbs's proven bound on the same task.

    python benchmarks/ccbs_scale.py                 # all maps, 30 s per run
    python benchmarks/ccbs_scale.py --quick         # empty-16-16 and room, 5 s, coarse steps
    python benchmarks/ccbs_scale.py --data DIR      # the shared data folder elsewhere
    python benchmarks/ccbs_scale.py --aaai          # the AAAI 2021 protocol, below
    python benchmarks/ccbs_scale.py --vertex-tie-break --no-bypass   # this round's ablation

``--aaai``: the protocol of Andreychuk, Yakovlev, Boyarski and Stern, "Improving
Continuous-time Conflict Based Search" (AAAI 2021): per instance, optimal CCBS in its full
configuration (disjoint splitting, prioritized conflicts, the high-level heuristic) with
1, 2, 3, ... agents until the first N not solved within 30 s (the limit covers the whole
``planners.solve`` call); the median over the instances of the most agents solved, beside
the paper's published median (CCBS+DS+PC+H) and the 1.5x target of issue 24. The shared
data holds five instances per map (``task-1..5``; the paper used 25) and no super-dense
roadmap; the table says how many instances each median rests on. ``--start N`` begins
each sweep at N instead of 1 (the table says so: smaller N are then assumed solved; if N
itself fails, the sweep steps down to the first N solved).

The goal: eccbs at w = 1.1 solves at least twice the reference's count on every map.
Without the reference data it says where it looked and exits with status 2; a plan that
fails validation or breaks its bound exits with status 1. Timings are wall-clock on
whatever else the machine runs: report them with the load.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
MAPS = ("room-64-64-8", "empty-16-16", "den520d", "warehouse-10-20-10-2-2")
#: (label, algorithm, w)
ALGORITHMS = (
    ("ccbs", "ccbs", 1.0),
    ("eccbs-1.05", "eccbs", 1.05),
    ("eccbs-1.1", "eccbs", 1.1),
    ("eccbs-1.5", "eccbs", 1.5),
    ("pp", "pp", 1.0),
)
K = 3
TOL = 1e-6
#: the AAAI 2021 table's medians of the most agents solved by CCBS+DS+PC+H in 30 s
#: (the reference repository's ExpResults/AAAI21_experiments_raw_data.xlsx,
#: PathPlanning/Continuous-CBS): (set, connectedness or None for a roadmap) -> median
PUBLISHED = {
    ("empty-16-16", 3): 23,
    ("empty-16-16", 5): 17,
    ("den520d", 3): 33,
    ("den520d", 5): 18,
    ("warehouse-10-20-10-2-2", 3): 41,
    ("warehouse-10-20-10-2-2", 5): 36,
    ("roadmap-sparse", None): 20,
    ("roadmap-dense", None): 21,
    ("roadmap-super-dense", None): 13,
}
#: issue 24's target: the median at least this times the published one
TARGET = 1.5


def reference_rows(data: Path) -> dict[tuple[str, int], float]:
    """(set, N) -> the reference's optimal sum of costs (task 1, k = 3, full config)."""
    out = {}
    with (data / "ccbs" / "reference_results.csv").open() as f:
        for r in csv.DictReader(f):
            if r["task"] == "task-1.xml" and r["connectedness"] == str(K) and r["config"] == "full":
                if r["solved"] == "true":
                    out[r["set"], int(r["n_agents"])] = float(r["soc"])
    return out


def reference_max(ref: dict, name: str) -> int:
    """The most agents the reference solved on a map (0 if none)."""
    return max((n for (s, n) in ref if s == name), default=0)


#: the search options of the sweeps (``--vertex-tie-break``, ``--no-bypass``, ``--k``)
OPTIONS = {"mid_edge": True, "bypass": True, "k": K}


def run(world, tasks, n: int, algorithm: str, w: float, time_limit: float):
    """(result, seconds) of one planning call on the first n agents."""
    import planners

    t = time.perf_counter()
    starts, goals = [x.start for x in tasks[:n]], [x.goal for x in tasks[:n]]
    cfg = planners.CCBSConfig(time_limit=time_limit, mid_edge=OPTIONS["mid_edge"],
                              bypass=OPTIONS["bypass"])  # fmt: skip
    res = planners.solve(world, starts, goals, algorithm=algorithm, w=w,
                         connectedness=OPTIONS["k"], config=cfg)  # fmt: skip
    return res, time.perf_counter() - t


def optimum(ref: dict, name: str, n: int) -> float | None:
    """The reference's optimum for the first n agents of task 1 (k = 3 only)."""
    return ref.get((name, n)) if OPTIONS["k"] == K else None


def check(res, world, optimum: float | None, algorithm: str, w: float) -> list[str]:
    """What is wrong with a solved result (empty: nothing)."""
    import planners

    bad = []
    report = planners.validate(res.plan, world)
    if not report.ok:
        bad.append(f"invalid plan: {report.first.message}")
    if optimum is not None:
        tol = max(TOL, 1e-9 * optimum)
        if algorithm == "ccbs" and abs(res.sum_of_costs - optimum) > tol:
            bad.append(f"cost {res.sum_of_costs} != optimum {optimum}")
        if algorithm == "eccbs" and res.sum_of_costs > w * optimum + tol:
            bad.append(f"cost {res.sum_of_costs} > {w} x optimum {optimum}")
        if math.isfinite(res.lower_bound) and res.lower_bound > optimum + tol:
            bad.append(f"lower bound {res.lower_bound} > optimum {optimum}")
    return bad


def sweep(name: str, data: Path, ref: dict, step: int, cap: int, time_limit: float, algos):
    """Per algorithm label: (largest N solved, seconds of that run, problems found)."""
    import planners

    world = planners.load_map(data / "ccbs" / name / "map.xml")
    tasks = planners.load_task(data / "ccbs" / name / "task-1.xml", world=world)
    out = {}
    for label, algorithm, w in algos:
        best, secs, problems = 0, math.nan, []
        for n in range(step, min(cap, len(tasks)) + 1, step):
            res, dt = run(world, tasks, n, algorithm, w, time_limit)
            print(f"  {name:24s} {label:11s} n={n:4d} {res.status:10s} {dt:6.2f} s  nodes "
                  f"{res.stats.hl_expanded}", file=sys.stderr, flush=True)  # fmt: skip
            if not res.solved:
                break
            opt = optimum(ref, name, n)
            problems += [f"{name} {label} n={n}: {p}"
                         for p in check(res, world, opt, algorithm, w)]  # fmt: skip
            best, secs = n, dt
        out[label] = (best, secs, problems)
    return out


def hall_100(seed: int = 0):
    """100 drones in a 9.5 x 9.5 x 2.5 m hall (vertices every 0.5 m, 19 x 19 x 5) with 9
    columns and a low wall: starts on a 1 m lattice on the lowest level, goals the same
    lattice two levels up in a random (seeded) order; cylinders 0.2 m x 0.75 m, 0.5 m/s."""
    from planners import Grid, Shape

    occ = np.zeros((19, 19, 5), dtype=bool)
    for i in (5, 9, 13):
        for j in (5, 9, 13):
            occ[i, j, :] = True
    occ[9, 0:4, 0:3] = True
    lattice = [(i, j) for i in range(0, 19, 2) for j in range(0, 19, 2)]
    order = np.random.default_rng(seed).permutation(len(lattice))
    starts = [(i, j, 0) for i, j in lattice]
    goals = [(lattice[p][0], lattice[p][1], 2) for p in order]
    return Grid(occ, 0.5, (0.5, 0.5, 0.5), name="hall-100"), starts, goals, Shape(0.2, 0.75)


def hall_report(time_limit: float) -> tuple[list[str], bool, list[str]]:
    """Lines about the 100-drone hall, whether pp met its 10 s goal, and problems."""
    import planners

    grid, starts, goals, shape = hall_100()
    lines, ok, problems = [], True, []
    for algorithm, w in (("pp", 1.0), ("eccbs", 1.1), ("eccbs", 1.25)):
        t = time.perf_counter()
        res = planners.solve(grid, starts, goals, algorithm=algorithm, w=w, shapes=shape,
                             speed=0.5, time_limit=time_limit)  # fmt: skip
        dt = time.perf_counter() - t
        valid = res.has_plan and planners.validate(res.plan, grid).ok
        label = "pp" if algorithm == "pp" else f"eccbs w={w:g}"
        ratio = res.sum_of_costs / res.lower_bound if res.has_plan else math.nan
        lines.append(f"hall-100 {label:12s} {res.status:10s} {dt:6.2f} s  sum of costs "
                     f"{res.sum_of_costs:9.2f}  lower bound {res.lower_bound:8.2f}  "
                     f"proven ratio {ratio:5.3f}  valid {valid}")  # fmt: skip
        if algorithm == "pp":
            ok = res.solved and valid and dt <= 10.0
        if res.has_plan and not valid:
            problems.append(f"hall-100 {label}: invalid plan")
        if res.has_plan and res.sum_of_costs > w * res.lower_bound + TOL and algorithm != "pp":
            problems.append(f"hall-100 {label}: cost above w x its lower bound")
    return lines, ok, problems


def aaai_sweep(world, tasks, k: int | None, start: int, time_limit: float, label: str):
    """(most agents solved, problems): agents start, start + 1, ... until the first N not
    solved (the AAAI 2021 protocol; full configuration). When N = start already fails, it
    steps down from there to the first N solved."""
    import planners

    kw = {} if k is None else {"connectedness": k}
    best, problems = 0, []

    def attempt(n: int) -> bool:
        starts, goals = [x.start for x in tasks[:n]], [x.goal for x in tasks[:n]]
        t = time.perf_counter()
        cfg = planners.CCBSConfig(time_limit=time_limit, mid_edge=OPTIONS["mid_edge"],
                                  bypass=OPTIONS["bypass"])  # fmt: skip
        res = planners.solve(world, starts, goals, config=cfg, **kw)
        dt = time.perf_counter() - t
        print(f"  {label:34s} n={n:4d} {res.status:10s} {dt:6.2f} s  nodes "
              f"{res.stats.hl_expanded}", file=sys.stderr, flush=True)  # fmt: skip
        if res.solved:
            report = planners.validate(res.plan, world)
            if not report.ok:
                problems.append(f"{label} n={n}: invalid plan: {report.first.message}")
        return res.solved

    first = max(start, 1)
    best, n0 = 0, 1
    if first > 1:
        if not attempt(first):
            return next((m for m in range(first - 1, 0, -1) if attempt(m)), 0), problems
        best, n0 = first, first + 1
    for n in range(n0, len(tasks) + 1):
        if not attempt(n):
            break
        best = n
    return best, problems


def aaai_report(data: Path, configs, instances, start: int, time_limit: float) -> int:
    """Print the AAAI 2021 protocol's table; exit status 1 on an invalid plan."""
    import planners

    rows, problems = [], []
    for name, k in configs:
        folder = data / "ccbs" / name
        tasks_found = [i for i in instances if (folder / f"task-{i}.xml").is_file()]
        pub = PUBLISHED[name, k]
        kname = "" if k is None else f", k = {k}"
        if not tasks_found:
            rows.append(f"{name + kname:30s} {pub:>9d} {'-':>9s}  no instances in {folder}")
            continue
        world = planners.load_map(folder / "map.xml")
        most = []
        for i in tasks_found:
            tasks = planners.load_task(folder / f"task-{i}.xml", world=world)
            label = f"{name}{kname} task-{i}"
            best, bad = aaai_sweep(world, tasks, k, start, time_limit, label)
            most.append(best)
            problems += bad
        med = float(np.median(most))
        met = med >= TARGET * pub
        rows.append(f"{name + kname:30s} {pub:>9d} {med:>9.1f}  {med / pub:5.2f}x "
                    f"{'yes' if met else 'no':>4s}  {len(most)}  "
                    f"{' '.join(map(str, most))}")  # fmt: skip
    print(f"AAAI 2021 protocol: optimal CCBS (full configuration), agents added one at a time "
          f"from {max(start, 1)} until the first failure, {time_limit:g} s per call")  # fmt: skip
    print(f"{'map':30s} {'published':>9s} {'median':>9s}  ratio >= {TARGET:g}x  "
          "instances  most agents solved per instance")  # fmt: skip
    print("\n".join(rows))
    print(f"invalid plans: {len(problems)}")
    for p in problems:
        print(f"  {p}")
    return 1 if problems else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    ap.add_argument("--data", type=Path, default=DATA, help="the shared data folder")
    ap.add_argument("--quick", action="store_true",
                    help="empty-16-16 and room-64-64-8 only, 5 s per run, steps of 10")  # fmt: skip
    ap.add_argument("--maps", nargs="*", choices=MAPS, help="only these maps")
    ap.add_argument("--time-limit", type=float, help="per run, s (default 30; quick: 5)")
    ap.add_argument("--step", type=int, help="agents added per step (default 5; quick: 10)")
    ap.add_argument("--cap", type=int, default=400, help="largest N tried (default 400)")
    ap.add_argument("--algorithms", nargs="*", choices=[lab for lab, *_ in ALGORITHMS],
                    help="only these (default all)")  # fmt: skip
    ap.add_argument("--no-hall", action="store_true", help="skip the 100-drone hall")
    ap.add_argument("--k", type=int, default=K,
                    help=f"the sweeps' connectedness (default {K}; not --aaai)")  # fmt: skip
    ap.add_argument(
        "--vertex-tie-break",
        action="store_true",
        help="SIPP's tie-break without its mid-edge test (CCBSConfig.mid_edge)",
    )
    ap.add_argument("--no-bypass", action="store_true", help="optimal CCBS without bypass")
    ap.add_argument("--aaai", action="store_true",
                    help="the AAAI 2021 protocol beside its published medians (below)")  # fmt: skip
    ap.add_argument("--aaai-maps", nargs="*", metavar="SET[:K]",
                    help="--aaai: these (set, connectedness) pairs, e.g. den520d:3 "
                         "roadmap-dense (default: every published one)")  # fmt: skip
    ap.add_argument("--instances", type=int, nargs="*", default=[1, 2, 3, 4, 5],
                    help="--aaai: task numbers (default 1 2 3 4 5)")  # fmt: skip
    ap.add_argument("--start", type=int, default=1,
                    help="--aaai: first N of each sweep (default 1)")  # fmt: skip
    a = ap.parse_args(argv)
    OPTIONS.update(mid_edge=not a.vertex_tie_break, bypass=not a.no_bypass, k=a.k)
    csv_path = a.data / "ccbs" / "reference_results.csv"
    if not csv_path.is_file():
        print(f"error: the reference results are not at {csv_path}: this benchmark needs the "
              "CCBS reference data (../shared/data beside the repository, or --data DIR)",
              file=sys.stderr)  # fmt: skip
        return 2
    maps = a.maps or (("empty-16-16", "room-64-64-8") if a.quick else MAPS)
    limit = a.time_limit or (5.0 if a.quick else 30.0)
    step = a.step or (10 if a.quick else 5)
    ref = reference_rows(a.data)
    import planners

    if a.aaai:
        configs = list(PUBLISHED)
        if a.aaai_maps:
            configs = []
            for spec in a.aaai_maps:
                name, _, k = spec.partition(":")
                key = (name, int(k) if k else None)
                if key not in PUBLISHED:
                    known = " ".join(f"{n}:{c}" if c else n for n, c in PUBLISHED)
                    ap.error(f"--aaai-maps: {spec!r} has no published median (one of {known})")
                configs.append(key)
        planners.solve(planners.Grid(np.zeros((3, 3), dtype=bool)), [(0, 0), (2, 2)],
                       [(2, 2), (0, 0)])  # compile before timing  # fmt: skip
        return aaai_report(a.data, configs, a.instances, a.start, a.time_limit or 30.0)

    g = planners.Grid(np.zeros((3, 3), dtype=bool))
    for algorithm in ("ccbs", "eccbs", "pp"):  # compile before timing
        planners.solve(g, [(0, 0), (2, 2)], [(2, 2), (0, 0)], algorithm=algorithm, w=1.1)
    t0 = time.perf_counter()
    table, problems, goal_met = [], [], True
    algos = [x for x in ALGORITHMS if not a.algorithms or x[0] in a.algorithms]
    for name in maps:
        res = sweep(name, a.data, ref, step, a.cap, limit, algos)
        rmax = reference_max(ref, name)
        cells = "".join(f" {res[lab][0]:>11d}" for lab, *_ in algos)
        e11 = res["eccbs-1.1"][0] if "eccbs-1.1" in res else 0
        met = e11 >= 2 * rmax
        goal_met &= met
        table.append(
            f"{name:24s} {rmax:>9d}{cells}   {e11 / max(rmax, 1):4.1f}x {'yes' if met else 'no'}"
        )
        for lab, *_ in algos:
            problems += res[lab][2]
    head = f"{'map (k = ' + str(OPTIONS['k']) + ', task 1)':24s} {'reference':>9s}" + "".join(
        f" {lab:>11s}" for lab, *_ in algos) + "   eccbs-1.1 / reference, >= 2x"  # fmt: skip
    print(f"most agents solved within {limit:g} s (steps of {step}); reference: its "
          "recorded optimal maximum (full configuration)")  # fmt: skip
    print(head)
    print("\n".join(table))
    if not a.no_hall:
        lines, hall_ok, hall_problems = hall_report(limit)
        problems += hall_problems
        print("\n".join(lines))
        print(f"goal: pp plans the 100-drone hall in <= 10 s: {'yes' if hall_ok else 'no'}")
    print(f"goal: eccbs w=1.1 >= 2x the reference on every map: {'yes' if goal_met else 'no'}")
    print(f"bound and validity problems: {len(problems)}")
    for p in problems:
        print(f"  {p}")
    print(f"total {time.perf_counter() - t0:.0f} s")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
