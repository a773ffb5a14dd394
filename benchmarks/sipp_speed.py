"""Speed of one SIPP call: free calls on the reference maps, and calls replayed with the
constraint sets a real CCBS search passed.

Prints absolute numbers (us per call, expansions per call, ns per expansion) and a sha256 of
every replayed call's outputs, so two versions of the kernel can be compared by running this
script on each (same machine, same load): equal digests mean bit-identical results. There is
no in-run baseline: the old kernel is not kept.

    python benchmarks/sipp_speed.py                  # free calls and the two recorded searches
    python benchmarks/sipp_speed.py --seconds 0.5    # shorter timing per row
    python benchmarks/sipp_speed.py --data /path/to/shared/data

The constrained calls are recorded by wrapping the low-level calls of
:class:`planners.ccbs.CCBS` during optimal CCBS (the full configuration) on the first
``--calls`` low-level searches of empty-16-16 n = 20 and warehouse n = 30 (k = 3), then
replayed in the same order.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

#: (map, connectedness) of the free calls (the first 10 agents of task 1)
FREE = [("den520d", 2), ("den520d", 4), ("empty-16-16", 3), ("warehouse-10-20-10-2-2", 3)]
#: (map, agents, connectedness) of the recorded CCBS searches
RECORDED = [("empty-16-16", 20, 3), ("warehouse-10-20-10-2-2", 30, 3)]


class _Enough(Exception):
    """Raised by the recorder once it holds the calls it was asked for."""


def _time_calls(calls, seconds: float) -> tuple[float, float]:
    """(us per call, expansions per call) over repeated passes of ``calls`` for about
    ``seconds``."""
    from planners.sipp import sipp

    n = 0
    exp = 0
    t0 = time.perf_counter()
    while True:
        for c in calls:
            exp += sipp(*c).expanded
        n += len(calls)
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return dt / n * 1e6, exp / n


def _digest(calls) -> str:
    from planners.sipp import sipp

    h = hashlib.sha256()
    for c in calls:
        p = sipp(*c)
        h.update(np.asarray(p.vertices, dtype=np.int64).tobytes())
        h.update(np.asarray(p.times, dtype=np.float64).tobytes())
        h.update(float(p.cost).hex().encode() + str(p.expanded).encode())
    return h.hexdigest()[:16]


def _row(label: str, calls, seconds: float) -> str:
    digest = _digest(calls)  # also a warm-up pass (loads or compiles the kernels)
    us, exp = _time_calls(calls, seconds)
    ns = us * 1e3 / exp if exp else float("nan")
    return f"{label:34s} {len(calls):6d} {us:10.1f} {exp:9.0f} {ns:8.0f}  {digest}"


def free_calls(data: Path, name: str, k: int) -> list[tuple]:
    """sipp() arguments without constraints for the first 10 agents of task 1."""
    import planners
    from planners.constraints import NO_CONSTRAINTS
    from planners.problem import build_problem

    world = planners.load_map(data / name / "map.xml")
    tasks = planners.load_task(data / name / "task-1.xml", 10)
    p = build_problem(world, [t.start for t in tasks], [t.goal for t in tasks], connectedness=k)
    return [
        (p.graphs[a], p.dists[a], p.starts[a], p.goals[a], NO_CONSTRAINTS, p.speeds[a],
         p.workspaces[a])
        for a in range(p.n)
    ]  # fmt: skip


def recorded_calls(data: Path, name: str, n: int, k: int, max_calls: int) -> list[tuple]:
    """The sipp() arguments of the first ``max_calls`` low-level searches of optimal CCBS."""
    import planners
    import planners.ccbs as ccbs_module

    world = planners.load_map(data / name / "map.xml")
    tasks = planners.load_task(data / name / "task-1.xml", n)
    calls: list[tuple] = []
    search = ccbs_module.CCBS
    plan, plan_under = search._plan, search._plan_under

    def record(ccbs, agent: int, arr: np.ndarray) -> None:
        p = ccbs.p
        calls.append((p.graphs[agent], p.dists[agent], p.starts[agent], p.goals[agent],
                      np.array(arr), p.speeds[agent], p.workspaces[agent]))  # fmt: skip
        if len(calls) >= max_calls:
            raise _Enough

    # the calls are replayed without the tie-break's paths to avoid (plain SIPP calls)
    def recorder(ccbs, agent, constraints, *avoid):
        record(ccbs, agent, constraints)
        return plan(ccbs, agent, constraints, *avoid)

    def recorder_under(ccbs, agent, base, extra, *avoid):
        record(ccbs, agent, np.concatenate((base, extra)))
        return plan_under(ccbs, agent, base, extra, *avoid)

    search._plan, search._plan_under = recorder, recorder_under
    try:
        cfg = planners.CCBSConfig(True, True, 2, time_limit=600.0)
        planners.solve(world, [t.start for t in tasks], [t.goal for t in tasks],
                       connectedness=k, config=cfg)  # fmt: skip
    except _Enough:
        pass
    finally:
        search._plan, search._plan_under = plan, plan_under
    return calls


def main(argv: list[str] | None = None) -> int:
    """Print the table; returns the exit status (2 without the data)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", type=Path, default=DATA, help="the shared data folder")
    ap.add_argument("--seconds", type=float, default=1.0, help="timing per row (s)")
    ap.add_argument("--calls", type=int, default=3000, help="recorded calls per search")
    a = ap.parse_args(argv)
    data = a.data / "ccbs"
    if not data.is_dir():
        print(f"sipp_speed: no reference maps at {data} (use --data)", file=sys.stderr)
        return 2
    print(f"{'calls':34s} {'n':>6s} {'us/call':>10s} {'expanded':>9s} {'ns/exp':>8s}  outputs")
    for name, k in FREE:
        print(_row(f"free {name} k={k}", free_calls(data, name, k), a.seconds), flush=True)
    for name, n, k in RECORDED:
        calls = recorded_calls(data, name, n, k, a.calls)
        print(_row(f"ccbs {name} n={n} k={k}", calls, a.seconds), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
