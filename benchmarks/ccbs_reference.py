"""Our CCBS against the reference C++ CCBS's recorded results.

Runs the planner on every row of ``../shared/data/ccbs/reference_results.csv`` (same set,
task, first N agents, connectedness and configuration) and prints, per set and
connectedness: rows solved (ours / reference), cost mismatches (absolute tolerance 1e-6,
relative 1e-9), and the median of our search time over the reference's recorded runtime
on the rows both solved; then the distribution of that ratio, of the whole call's (which
adds building the search graph and the distance tables), of the high-level expansions
against the reference's, and the slowest rows.

Search time (``stats.search_s``) starts once the search graph and the per-agent distance
tables exist and ends with the plan, as the reference's clock does (it fills its
heuristic tables before starting it). The reference's runtimes come from another run on
this kind of machine, so the ratio is a yardstick, not a measurement of both in one run.

    python benchmarks/ccbs_reference.py                # all rows, 30 s limit
    python benchmarks/ccbs_reference.py --quick        # rows the reference solved < 0.05 s
    python benchmarks/ccbs_reference.py --sets empty-16-16 --config full --csv out.csv
    python benchmarks/ccbs_reference.py --data /path/to/shared/data   # data elsewhere

Without the reference data (``../shared/data/ccbs`` beside the repository, or ``--data``)
it says where it looked and exits with status 2.
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import sys
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "ccbs"


def _config(name: str, time_limit: float, branching: str):
    from planners import CCBSConfig

    if name == "full":
        return CCBSConfig(True, True, 2, branching=branching, time_limit=time_limit)
    return CCBSConfig(False, False, 0, branching=branching, time_limit=time_limit)


_WORLD_CACHE: dict = {}


def run_row(row: dict, time_limit: float, branching: str) -> dict:
    import planners

    key = row["set"]
    if key not in _WORLD_CACHE:
        _WORLD_CACHE[key] = planners.load_map(DATA / key / "map.xml")
    world = _WORLD_CACHE[key]
    tasks = planners.load_task(DATA / key / row["task"], int(row["n_agents"]))
    k = int(row["connectedness"]) if row["connectedness"] else 2
    t0 = time.perf_counter()
    res = planners.solve(
        world,
        [t.start for t in tasks],
        [t.goal for t in tasks],
        connectedness=k,
        config=_config(row["config"], time_limit, branching),
    )
    wall = time.perf_counter() - t0
    return {
        **row,
        "ours_status": res.status,
        "ours_soc": res.sum_of_costs,
        "ours_runtime_s": res.stats.runtime_s,
        "ours_search_s": res.stats.search_s,
        "ours_wall_s": wall,
        "ours_hl_expanded": res.stats.hl_expanded,
    }


def _cost_matches(ours: float, ref: float) -> bool:
    return abs(ours - ref) <= max(1e-6, 1e-9 * abs(ref))


def summarise(results: list[dict]) -> str:
    groups: dict[tuple[str, str, str], list[dict]] = defaultdict(list)
    for r in results:
        groups[(r["set"], r["connectedness"] or "-", r["config"])].append(r)
    lines = [
        f"{'set':24s} {'k':>2s} {'config':8s} {'solved ours/ref':>16s} {'extra':>5s} "
        f"{'mismatch':>8s} {'median ours/ref runtime':>24s}"
    ]
    all_ratios: list[float] = []
    tot = defaultdict(int)
    for (s, k, cfg), rows in sorted(groups.items()):
        ref_solved = [r for r in rows if r["solved"] == "true"]
        ours_solved = [r for r in rows if r["ours_status"] == "solved"]
        missed = [r for r in ref_solved if r["ours_status"] != "solved"]
        extra = [r for r in ours_solved if r["solved"] != "true"]
        both = [r for r in ref_solved if r["ours_status"] == "solved"]
        mism = [r for r in both if not _cost_matches(r["ours_soc"], float(r["soc"]))]
        ratios = [_ratio(r) for r in both]
        all_ratios += ratios
        med = statistics.median(ratios) if ratios else math.nan
        lines.append(
            f"{s:24s} {k:>2s} {cfg:8s} {len(ref_solved) - len(missed):>7d} / {len(ref_solved):<6d} "
            f"{len(extra):>5d} {len(mism):>8d} {med:>24.2f}"
        )
        tot["ref"] += len(ref_solved)
        tot["missed"] += len(missed)
        tot["extra"] += len(extra)
        tot["mism"] += len(mism)
    med_all = statistics.median(all_ratios) if all_ratios else math.nan
    lines.append(
        f"{'ALL':24s} {'':>2s} {'':8s} {tot['ref'] - tot['missed']:>7d} / {tot['ref']:<6d} "
        f"{tot['extra']:>5d} {tot['mism']:>8d} {med_all:>24.2f}"
    )
    lines += _distribution(results)
    lines.append(
        "target: every row the reference solved, within half the time limit, no cost "
        "mismatch, median search time ratio <= 1.0"
    )
    for r in results:
        if r["solved"] == "true" and r["ours_status"] != "solved":
            lines.append(
                f"  missed: {r['set']} n={r['n_agents']} k={r['connectedness']} {r['config']}: "
                f"{r['ours_status']} (reference {float(r['runtime_s']):.3f} s)"
            )
        elif r["solved"] == "true" and not _cost_matches(r["ours_soc"], float(r["soc"])):
            lines.append(
                f"  cost differs: {r['set']} n={r['n_agents']} k={r['connectedness']}: "
                f"ours {r['ours_soc']:.9f} reference {float(r['soc']):.9f}"
            )
    return "\n".join(lines)


def _ratio(r: dict) -> float:
    """Our search time over the reference's recorded runtime (which, like ``search_s``,
    starts after its heuristic tables are built)."""
    return r["ours_search_s"] / max(float(r["runtime_s"]), 1e-6)


def _quantiles(xs: list[float]) -> str:
    if not xs:
        return "-"
    q = statistics.quantiles(xs, n=20, method="inclusive") if len(xs) > 1 else xs * 19
    pick = {"min": min(xs), "p10": q[1], "p25": q[4], "median": statistics.median(xs),
            "p75": q[14], "p90": q[17], "max": max(xs)}  # fmt: skip
    return "  ".join(f"{k} {v:.2f}" for k, v in pick.items())


def _distribution(results: list[dict]) -> list[str]:
    """The ratio distribution, the whole-call ratio, node counts and the slowest rows."""
    both = [r for r in results if r["solved"] == "true" and r["ours_status"] == "solved"]
    if not both:
        return []
    search = [_ratio(r) for r in both]
    call = [r["ours_runtime_s"] / max(float(r["runtime_s"]), 1e-6) for r in both]
    # the reference counts the root as one expansion; we count splits
    nodes = [
        (r["ours_hl_expanded"] + 1) / max(int(r["hl_expanded"]), 1)
        for r in both
        if r["hl_expanded"] not in ("", None)
    ]
    out = [
        f"search time / reference ({len(both)} rows): {_quantiles(search)}",
        f"whole call / reference (graph build and distance tables too): {_quantiles(call)}",
        f"high-level expansions / reference's (root counted as one): {_quantiles(nodes)}",
        f"rows over 1x: {sum(x > 1.0 for x in search)}; slowest searches:",
    ]
    for r in sorted(both, key=lambda r: -r["ours_search_s"])[:5]:
        out.append(
            f"  {r['set']} n={r['n_agents']} k={r['connectedness'] or '-'} {r['config']}: "
            f"{r['ours_search_s']:.2f} s (reference {float(r['runtime_s']):.2f} s), nodes "
            f"{r['ours_hl_expanded']} (reference {r['hl_expanded']})"
        )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", nargs="*", help="only these sets")
    ap.add_argument("--config", choices=("full", "vanilla"), help="only this configuration")
    ap.add_argument("--quick", action="store_true", help="only rows the reference solved < 0.05 s")
    ap.add_argument("--time-limit", type=float, default=30.0, help="per row, s (default 30)")
    ap.add_argument("--branching", choices=("stay", "delta", "reference"), default="stay")
    ap.add_argument("--jobs", type=int, default=1, help="parallel processes (timings get noisier)")
    ap.add_argument("--csv", help="write per-row results here")
    ap.add_argument("--data", type=Path, help="the shared data folder (default ../shared/data)")
    a = ap.parse_args(argv)
    global DATA
    if a.data is not None:
        DATA = a.data / "ccbs"
    path = DATA / "reference_results.csv"
    if not path.is_file():
        print(f"error: the reference results are not at {path}: this benchmark needs the CCBS "
              "reference data (../shared/data/ccbs beside the repository, or --data DIR)",
              file=sys.stderr)  # fmt: skip
        return 2
    rows = list(csv.DictReader(path.open()))
    if a.sets:
        rows = [r for r in rows if r["set"] in a.sets]
    if a.config:
        rows = [r for r in rows if r["config"] == a.config]
    if a.quick:
        rows = [r for r in rows if r["solved"] == "true" and float(r["runtime_s"]) < 0.05]
    # warm the compiled kernels so the first row does not pay for compilation
    import planners

    g = planners.Grid(__import__("numpy").zeros((3, 3), dtype=bool))
    planners.solve(g, [(0, 0), (2, 2)], [(2, 2), (0, 0)])
    results: list[dict] = []
    t0 = time.perf_counter()
    if a.jobs > 1:
        with ProcessPoolExecutor(a.jobs) as ex:
            futs = [ex.submit(run_row, r, a.time_limit, a.branching) for r in rows]
            for i, f in enumerate(futs):
                results.append(f.result())
                _progress(i + 1, len(rows), results[-1], t0)
    else:
        for i, r in enumerate(rows):
            results.append(run_row(r, a.time_limit, a.branching))
            _progress(i + 1, len(rows), results[-1], t0)
    print(file=sys.stderr)
    if a.csv:
        with open(a.csv, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(results[0]))
            w.writeheader()
            w.writerows(results)
    print(summarise(results))
    return 0


def _progress(i: int, n: int, r: dict, t0: float) -> None:
    print(
        f"\r[{i}/{n}] {time.perf_counter() - t0:7.1f} s  {r['set']} n={r['n_agents']} "
        f"k={r['connectedness']} {r['ours_status']}          ",
        end="",
        file=sys.stderr,
        flush=True,
    )


if __name__ == "__main__":
    sys.exit(main())
