"""The benchmark: fly plan-tracking controllers on scenarios, many seeds, in parallel.

```python
from controllers.bench import run_episode, sweep, summarize, summary_markdown
log, metrics, extra = run_episode("bhl", "arena-1", seed=0)           # one flight
result = sweep(["bhl", "bll", "vll", "lead"], ["arena-1"], runs=13, out="runs/x/bench.csv")
print(summary_markdown(summarize(result.rows)))
```

One run
-------
:func:`run_episode` builds the env (``mapf_envs.parallel_env``) with the controller's
action type, resets it with the run's seed, builds one controller per agent
(``Controller(plan, agent, **params)``), calls ``initial_commands(env)`` once per
controller if the class has it (e.g. a trajectory upload; the commands go out through
``env.unwrapped.send_commands``), and steps until every agent is truncated or
terminated. The seed fixes everything random in a run: the Loco positioning noise and
hence the take-off and the initial hover error, and every later estimate. The same seed
flies every controller through the same noise (common random numbers).

A sweep
-------
:func:`sweep` flies every (controller, scenario, seed) for seeds ``seed0 .. seed0 + R -
1``, in parallel processes (``executor="local"``: a ``ProcessPoolExecutor`` with
``jobs`` workers, default ``os.cpu_count()``; ``jobs=1`` flies in this process) or on Ray
(``executor="ray"``, ``ray_address``: ``"auto"`` an existing cluster, ``None`` or
``"local"`` a local instance with ``jobs`` CPUs, else a cluster address; Ray is the
optional extra ``mapf-envs[ray]``). Each run is a pure function of its spec, so the
numbers do not depend on ``jobs`` or the executor (only the CSV's row order does).

The tidy CSV (:data:`CSV_FIELDS`) gets one row per run and agent, appended and flushed
as each run finishes, so an interrupted sweep keeps every finished run. ``resume=True``
skips the runs whose (controller, scenario, seed, physics, localization) is already in
the CSV; without it an existing CSV is overwritten. With ``log_dir`` each run's
:class:`~mapf_envs.metrics.FlightLog` is saved as ``<controller>_<scenario>_<seed>.npz``
(what :mod:`controllers.calibration` and the figures read).

Per-run numbers (from :func:`mapf_envs.metrics.flight_metrics`, samples at plan time
t >= 0 up to truncation, makespan + 5 s): for agent i, ``max_error`` = max over the
flight of e_i(t) = |p_est_i(t) - plan_i(t)| (m; the estimate, as the paper logged),
``avg_error`` its time average (uniform 50 Hz samples), ``*_true`` the same for the true
position, ``min_separation`` the smallest normalised separation to any other drone
(< 1: protection cylinders overlapped), ``violation_time`` s spent below 1.

Aggregation (:func:`summarize`, one row per controller and scenario, and per physics /
localization if a CSV mixes them): ``max error`` = the mean over runs and agents of the
per-agent max, ``worst max`` = the max of it over runs and agents, ``avg error`` = the
mean over runs and agents of the per-agent time average (agents of a run have the same
samples, so this is the mean of the runs' overall averages); ``success`` = share of
agent-runs that did not crash and ended within 0.15 m of the goal; ``collisions`` =
agent-runs that crashed into a drone or an obstacle; ``min sep`` = min over everything
of the normalised separation; ``violations`` = agent-runs with any violation time.
"""

from __future__ import annotations

import csv
import json
import math
import os
import time
import warnings
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from controllers import CONTROLLERS
from controllers.base import Controller
from mapf_envs.metrics import FlightLog, FlightMetrics, flight_metrics
from mapf_envs.scenarios import DEFAULT_SCENARIO, Scenario
from mapf_envs.sim.localization import LOCALIZATIONS

PHYSICS = ("numpy", "pybullet")
LOCALIZATION = ("lps", *LOCALIZATIONS)
EXECUTORS = ("local", "ray")

#: columns of the tidy CSV, one row per run and agent (units: m, s)
CSV_FIELDS = (
    "controller", "scenario", "seed", "agent", "physics", "localization",
    "max_error", "avg_error", "max_error_true", "avg_error_true", "final_goal_distance",
    "success", "crashed", "crash_reason", "crash_time", "min_separation", "violation_time",
    "run_max_error", "run_avg_error", "duration", "makespan", "commands", "wall_time",
    "params",
)  # fmt: skip
_FLOAT_FIELDS = (
    "max_error", "avg_error", "max_error_true", "avg_error_true", "final_goal_distance",
    "crash_time", "min_separation", "violation_time", "run_max_error", "run_avg_error",
    "duration", "makespan", "wall_time",
)  # fmt: skip
_BOOL_FIELDS = ("success", "crashed")
_INT_FIELDS = ("seed", "commands")


# ----------------------------------------------------------------------------- one run
def _controller_class(controller: str | type[Controller]) -> tuple[str, type[Controller]]:
    if isinstance(controller, str):
        try:
            return controller, CONTROLLERS[controller]
        except KeyError:
            raise ValueError(
                f"unknown controller {controller!r}; known: {', '.join(CONTROLLERS)}"
            ) from None
    if isinstance(controller, type) and issubclass(controller, Controller):
        return controller.name, controller
    raise ValueError(f"controller must be a registry name or a Controller class: {controller!r}")


def _check_choice(what: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{what} must be one of {choices}, got {value!r}")


def make_env(
    controller: str | type[Controller],
    scenario: str | Scenario = DEFAULT_SCENARIO,
    physics: str = "numpy",
    localization: str = "lps",
    env_options: Mapping | None = None,
):
    """The ParallelEnv a controller flies in: its action type, SI actions."""
    import mapf_envs

    _, cls = _controller_class(controller)
    _check_choice("physics", physics, PHYSICS)
    _check_choice("localization", localization, LOCALIZATION)
    opts = dict(env_options or {})
    if opts.get("normalize_actions"):
        raise ValueError("the benchmark flies SI actions: env option normalize_actions must be off")
    for k in ("scenario", "action", "physics", "localization"):
        if k in opts:
            raise ValueError(f"env option {k!r} is set by the benchmark itself")
    return mapf_envs.parallel_env(scenario=scenario, action=cls.action_type, physics=physics,
                                  localization=localization, **opts)  # fmt: skip


def send_initial_commands(env, controllers: Mapping[str, Controller]) -> int:
    """Call ``initial_commands(env)`` of each controller that has it and send what it
    returns (a command or a list) through ``env.unwrapped.send_commands({agent: cmds})``;
    returns the number of commands sent."""
    raw = env.unwrapped
    batch: dict[str, list] = {}
    for agent, ctrl in controllers.items():
        hook = getattr(ctrl, "initial_commands", None)
        if hook is None:
            continue
        cmds = hook(raw)
        if cmds is None:
            continue
        cmds = list(cmds) if isinstance(cmds, (list, tuple)) else [cmds]
        if cmds:
            batch[agent] = cmds
    if not batch:
        return 0
    send = getattr(raw, "send_commands", None)
    if send is None:
        raise RuntimeError(
            f"controllers {sorted(batch)} have initial commands but the env has no "
            "send_commands() to send them"
        )
    send(batch)
    return sum(len(c) for c in batch.values())


def fly(env, controllers: Mapping[str, Controller], seed: int) -> FlightLog:
    """Reset ``env`` with ``seed``, send the initial commands, step the controllers until
    every agent is done; the episode's flight log."""
    obs, infos = env.reset(seed=seed)
    for c in controllers.values():
        c.reset()
    send_initial_commands(env, controllers)
    while env.agents:
        actions = {a: controllers[a].act(obs[a], infos[a]["plan_time"]) for a in env.agents}
        obs, _, _, _, infos = env.step(actions)
    return env.unwrapped.flight_log()


def run_episode(
    controller: str | type[Controller],
    scenario: str | Scenario = DEFAULT_SCENARIO,
    seed: int = 0,
    physics: str = "numpy",
    localization: str = "lps",
    controller_params: Mapping | None = None,
    env_options: Mapping | None = None,
) -> tuple[FlightLog, FlightMetrics, dict]:
    """Fly one controller on one scenario with one seed (module docstring).

    Returns the flight log, its metrics and ``extra``: ``controller``, ``scenario``
    (names), ``seed``, ``wall_time`` (s), ``steps``, ``makespan`` (s), ``commands``
    {agent: number of commands sent}, ``command_types`` {agent: {class name: count}},
    ``crash_time`` per agent (s of plan time, NaN if it did not crash)."""
    name, cls = _controller_class(controller)
    t0 = time.perf_counter()
    env = make_env(cls, scenario, physics, localization, env_options)
    try:
        plan = env.unwrapped.plan
        params = dict(controller_params or {})
        ctrls = {a: cls(plan, a, **params) for a in env.unwrapped.possible_agents}
        log = fly(env, ctrls, seed)
        cmd_log = env.unwrapped.command_log
        types = {a: _count_types(cmd_log[a]) for a in cmd_log}
        extra = {
            "controller": name,
            "scenario": env.unwrapped.scenario.name,
            "seed": int(seed),
            "steps": len(log.times) - 1,
            "makespan": float(plan.makespan),
            "commands": {a: len(cmd_log[a]) for a in cmd_log},
            "command_types": types,
            "crash_time": [float(v) for v in log.crash_time],
        }
    finally:
        env.close()
    extra["wall_time"] = time.perf_counter() - t0
    return log, flight_metrics(log), extra


def _count_types(entries: list) -> dict[str, int]:
    out: dict[str, int] = {}
    for _, cmd in entries:
        k = cmd[0] if isinstance(cmd, tuple) else type(cmd).__name__
        out[k] = out.get(k, 0) + 1
    return out


# ----------------------------------------------------------------------------- specs
@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything :func:`run_episode` needs (picklable)."""

    controller: str | type[Controller]
    scenario: str | Scenario
    seed: int
    physics: str = "numpy"
    localization: str = "lps"
    controller_params: Mapping = field(default_factory=dict)
    env_options: Mapping = field(default_factory=dict)

    @property
    def scenario_name(self) -> str:
        """The scenario's name (the string itself when given by name)."""
        return self.scenario.name if isinstance(self.scenario, Scenario) else str(self.scenario)

    @property
    def controller_name(self) -> str:
        """The registry name, or a Controller class's ``name``."""
        return _controller_class(self.controller)[0]

    @property
    def key(self) -> tuple[str, str, int, str, str]:
        """What ``resume`` matches on."""
        return (self.controller_name, self.scenario_name, int(self.seed), self.physics,
                self.localization)  # fmt: skip


@dataclass
class RunResult:
    """A finished run: its CSV rows (one per agent), the flight log and metrics."""

    spec: RunSpec
    rows: list[dict]
    log: FlightLog
    metrics: FlightMetrics
    extra: dict


def run_spec(spec: RunSpec) -> RunResult:
    """Fly one spec (the function the executors map)."""
    log, m, extra = run_episode(spec.controller, spec.scenario, spec.seed, spec.physics,
                                spec.localization, spec.controller_params,
                                spec.env_options)  # fmt: skip
    return RunResult(spec, result_rows(spec, m, extra), log, m, extra)


def result_rows(spec: RunSpec, m: FlightMetrics, extra: dict) -> list[dict]:
    """The CSV rows of a run (:data:`CSV_FIELDS`), one per agent."""
    params = json.dumps(dict(spec.controller_params), sort_keys=True, default=str)
    rows = []
    for i, a in enumerate(m.agents):
        rows.append({
            "controller": spec.controller_name, "scenario": spec.scenario_name,
            "seed": int(spec.seed), "agent": a.agent, "physics": spec.physics,
            "localization": spec.localization, "max_error": a.max_error,
            "avg_error": a.avg_error, "max_error_true": a.max_error_true,
            "avg_error_true": a.avg_error_true, "final_goal_distance": a.final_goal_distance,
            "success": a.success, "crashed": a.crashed, "crash_reason": a.crash_reason,
            "crash_time": float(extra["crash_time"][i]),
            "min_separation": a.min_separation, "violation_time": a.violation_time,
            "run_max_error": m.max_error, "run_avg_error": m.avg_error,
            "duration": m.duration, "makespan": extra["makespan"],
            "commands": int(extra["commands"].get(a.agent, 0)),
            "wall_time": float(extra.get("wall_time", math.nan)), "params": params,
        })  # fmt: skip
    return rows


def make_specs(
    controllers: Sequence[str],
    scenarios: Sequence[str | Scenario],
    runs: int,
    seed: int = 0,
    physics: str = "numpy",
    localization: str = "lps",
    controller_params: Mapping[str, Mapping] | None = None,
    env_options: Mapping | None = None,
) -> list[RunSpec]:
    """Every (scenario, controller, seed) with seeds ``seed .. seed + runs - 1``."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs must be an int >= 1, got {runs!r}")
    _check_choice("physics", physics, PHYSICS)
    _check_choice("localization", localization, LOCALIZATION)
    for c in controllers:
        _controller_class(c)
    params = dict(controller_params or {})
    unknown = set(params) - set(controllers)
    if unknown:
        raise ValueError(f"controller_params for controllers not in the sweep: {sorted(unknown)}")
    return [
        RunSpec(
            c, sc, seed + r, physics, localization, dict(params.get(c, {})), dict(env_options or {})
        )  # fmt: skip
        for sc in scenarios
        for c in controllers
        for r in range(runs)
    ]


# ----------------------------------------------------------------------------- CSV
def read_csv(path: str | Path) -> list[dict]:
    """The rows of a benchmark CSV with typed values (floats, bools, ints)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in _FLOAT_FIELDS:
            if k in r:
                r[k] = float(r[k]) if r[k] != "" else math.nan
        for k in _BOOL_FIELDS:
            if k in r:
                r[k] = r[k] == "True"
        for k in _INT_FIELDS:
            if k in r:
                r[k] = int(r[k])
    return rows


def _row_key(r: Mapping) -> tuple[str, str, int, str, str]:
    return (r["controller"], r["scenario"], int(r["seed"]), r["physics"], r["localization"])


class _CsvSink:
    """Appends rows and flushes after each run."""

    def __init__(self, path: Path, append: bool) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        new = not (append and path.exists() and path.stat().st_size > 0)
        self.f = open(path, "w" if new else "a", newline="")  # noqa: SIM115
        self.w = csv.DictWriter(self.f, fieldnames=CSV_FIELDS)
        if new:
            self.w.writeheader()
            self.f.flush()

    def write(self, rows: Iterable[dict]) -> None:
        self.w.writerows(rows)
        self.f.flush()

    def close(self) -> None:
        self.f.close()


# ----------------------------------------------------------------------------- sweep
@dataclass
class SweepResult:
    """``rows``: the CSV rows of every requested run (new and resumed), sorted by
    controller, scenario, seed, agent; ``flown`` / ``skipped`` run counts; ``errors``
    (spec, message) of runs that raised; ``csv``, ``log_dir`` where things were written;
    ``wall_time`` s; ``logs`` {spec key: FlightLog} of the flown runs if ``keep_logs``."""

    rows: list[dict]
    flown: int
    skipped: int
    errors: list[tuple[RunSpec, str]]
    csv: Path | None
    log_dir: Path | None
    wall_time: float
    logs: dict[tuple, FlightLog] = field(default_factory=dict)


def log_path(log_dir: str | Path, controller: str, scenario: str, seed: int) -> Path:
    """Where a sweep saves a run's flight log."""
    safe = scenario.replace("/", "_").replace(" ", "_")
    return Path(log_dir) / f"{controller}_{safe}_{seed}.npz"


def _local_results(specs: list[RunSpec], jobs: int) -> Iterator[tuple[RunSpec, RunResult | str]]:
    if jobs == 1:
        for s in specs:
            yield s, _guarded(s)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # spawn, not fork: the parent may hold PyBullet connections and numba threads
    ctx = mp.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=min(jobs, len(specs)), mp_context=ctx)
    try:
        futures = {pool.submit(_guarded, s): s for s in specs}
        for fut in as_completed(futures):
            yield futures[fut], fut.result()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _guarded(spec: RunSpec) -> RunResult | str:
    """run_spec, with an exception turned into its message (the sweep goes on)."""
    try:
        return run_spec(spec)
    except Exception as err:  # noqa: BLE001 - reported per run by the sweep
        return f"{type(err).__name__}: {err}"


def _ray_results(
    specs: list[RunSpec], jobs: int, address: str | None
) -> Iterator[tuple[RunSpec, RunResult | str]]:
    try:
        import ray
    except ImportError:
        raise RuntimeError(
            "executor='ray' needs Ray: pip install 'mapf-envs[ray]' (ray[default]>=2.9)"
        ) from None
    started = False
    if not ray.is_initialized():
        if address in (None, "local"):
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
        started = True
    remote = ray.remote(num_cpus=1)(_guarded)
    refs = {remote.remote(s): s for s in specs}
    pending = list(refs)
    try:
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield refs[done[0]], ray.get(done[0])
    finally:
        for r in pending:
            ray.cancel(r, force=True)
        if started:
            ray.shutdown()


def sweep(
    controllers: Sequence[str],
    scenarios: Sequence[str | Scenario] = (DEFAULT_SCENARIO,),
    runs: int = 13,
    out: str | Path | None = None,
    *,
    seed: int = 0,
    physics: str = "numpy",
    localization: str = "lps",
    controller_params: Mapping[str, Mapping] | None = None,
    env_options: Mapping | None = None,
    jobs: int | None = None,
    executor: str = "local",
    ray_address: str | None = None,
    resume: bool = False,
    log_dir: str | Path | None = None,
    keep_logs: bool = False,
    progress: bool = True,
) -> SweepResult:
    """Fly ``runs`` seeds of every controller on every scenario (module docstring).

    ``out``: the CSV path (None: keep the rows in memory only). ``seed``: the first seed.
    ``controller_params``: {controller name: constructor keywords}. ``jobs``: worker
    processes (default ``os.cpu_count()``; Ray: CPUs of a local instance). ``log_dir``:
    save each flown run's log there; ``keep_logs``: also return them (``result.logs``)."""
    _check_choice("executor", executor, EXECUTORS)
    jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    specs = make_specs(controllers, scenarios, runs, seed, physics, localization,
                       controller_params, env_options)  # fmt: skip
    t0 = time.perf_counter()
    csv_path = Path(out) if out is not None else None
    old: list[dict] = []
    if resume and csv_path is not None and csv_path.exists() and csv_path.stat().st_size > 0:
        old = read_csv(csv_path)
    done_keys = {_row_key(r) for r in old}
    todo = [s for s in specs if s.key not in done_keys]
    wanted = {s.key for s in specs}
    rows = [r for r in old if _row_key(r) in wanted]
    logs = Path(log_dir) if log_dir is not None else None
    if logs is not None:
        logs.mkdir(parents=True, exist_ok=True)
    sink = _CsvSink(csv_path, append=resume) if csv_path is not None else None
    errors: list[tuple[RunSpec, str]] = []
    kept: dict[tuple, FlightLog] = {}
    flown = 0
    bar = None
    if progress and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo), desc="bench", unit="run", dynamic_ncols=True)
    try:
        if not todo:
            results: Iterator = iter(())
        elif executor == "ray":
            results = _ray_results(todo, jobs, ray_address)
        else:
            results = _local_results(todo, jobs)
        for spec, res in results:
            if isinstance(res, str):
                errors.append((spec, res))
                warnings.warn(f"bench: run {spec.key} failed: {res}", stacklevel=2)
            else:
                flown += 1
                rows.extend(res.rows)
                if sink is not None:
                    sink.write(res.rows)
                if logs is not None:
                    path = log_path(logs, spec.controller_name, spec.scenario_name, spec.seed)
                    res.log.save(path)
                if keep_logs:
                    kept[spec.key] = res.log
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{spec.controller_name} {spec.scenario_name} s{spec.seed}")
    finally:
        if bar is not None:
            bar.close()
        if sink is not None:
            sink.close()
    rows.sort(key=_sort_key)
    return SweepResult(rows, flown, len(specs) - len(todo), errors, csv_path, logs,
                       time.perf_counter() - t0, kept)  # fmt: skip


def _controller_rank(name: str) -> tuple[int, str]:
    order = list(CONTROLLERS)
    return (order.index(name) if name in order else len(order), name)


def _sort_key(r: Mapping) -> tuple:
    return (_controller_rank(r["controller"]), r["scenario"], r["physics"], r["localization"],
            int(r["seed"]), r["agent"])  # fmt: skip


# ----------------------------------------------------------------------------- summary
@dataclass(frozen=True)
class SummaryRow:
    """One controller on one scenario over its runs (aggregation: module docstring).
    Errors m, separation normalised by the protection cylinders, times s."""

    controller: str
    scenario: str
    physics: str
    localization: str
    runs: int
    agent_runs: int
    max_error: float
    """mean over runs and agents of the per-agent max error (estimate vs plan)"""
    max_error_std: float
    """standard deviation over runs and agents of the per-agent max error"""
    worst_max_error: float
    avg_error: float
    """mean over runs and agents of the per-agent time-averaged error"""
    avg_error_std: float
    max_error_true: float
    avg_error_true: float
    success_rate: float
    collisions: int
    crashes: int
    min_separation: float
    violations: int
    violation_time: float
    """s, total over runs and agents"""


def _mean(v: list[float]) -> float:
    return sum(v) / len(v) if v else math.nan


def _std(v: list[float]) -> float:
    if len(v) < 2:
        return 0.0 if v else math.nan
    m = _mean(v)
    return math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1))


def summarize(rows: Iterable[Mapping]) -> list[SummaryRow]:
    """One :class:`SummaryRow` per controller and scenario (and physics, localization),
    controllers in registry order."""
    groups: dict[tuple, list[Mapping]] = {}
    for r in rows:
        key = (r["controller"], r["scenario"], r["physics"], r["localization"])
        groups.setdefault(key, []).append(r)
    out = []
    for key in sorted(groups, key=lambda k: (_controller_rank(k[0]), *k[1:])):
        g = groups[key]
        mx = [float(r["max_error"]) for r in g]
        av = [float(r["avg_error"]) for r in g]
        out.append(SummaryRow(
            controller=key[0], scenario=key[1], physics=key[2], localization=key[3],
            runs=len({int(r["seed"]) for r in g}), agent_runs=len(g),
            max_error=_mean(mx), max_error_std=_std(mx), worst_max_error=max(mx),
            avg_error=_mean(av), avg_error_std=_std(av),
            max_error_true=_mean([float(r["max_error_true"]) for r in g]),
            avg_error_true=_mean([float(r["avg_error_true"]) for r in g]),
            success_rate=_mean([1.0 if r["success"] else 0.0 for r in g]),
            collisions=sum(r["crash_reason"] in ("drone", "obstacle") for r in g),
            crashes=sum(bool(r["crashed"]) for r in g),
            min_separation=min(float(r["min_separation"]) for r in g),
            violations=sum(float(r["violation_time"]) > 0.0 for r in g),
            violation_time=sum(float(r["violation_time"]) for r in g),
        ))  # fmt: skip
    return out


def summary_markdown(summary: Sequence[SummaryRow]) -> str:
    """The paper-style table as markdown; a scenario column when several scenarios, a
    physics / localization column when several."""
    multi_sc = len({s.scenario for s in summary}) > 1
    multi_cfg = len({(s.physics, s.localization) for s in summary}) > 1
    head = ["method"] + (["scenario"] if multi_sc else []) + (["physics/loc"] if multi_cfg else [])
    head += ["runs", "max error (m)", "worst max (m)", "avg error (m)", "avg error true (m)",
             "success", "collisions", "min sep / r_p", "violations"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for s in summary:
        cells = [s.controller] + ([s.scenario] if multi_sc else [])
        cells += [f"{s.physics}/{s.localization}"] if multi_cfg else []
        cells += [
            str(s.runs), f"{s.max_error:.3f} ± {s.max_error_std:.3f}", f"{s.worst_max_error:.3f}",
            f"{s.avg_error:.3f} ± {s.avg_error_std:.3f}", f"{s.avg_error_true:.3f}",
            f"{s.success_rate:.0%}", str(s.collisions), f"{s.min_separation:.2f}",
            f"{s.violations}/{s.agent_runs} ({s.violation_time:.1f} s)",
        ]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


AGGREGATION_NOTE = (
    "Per run and agent: max error = max over the flight (t >= 0 to makespan + 5 s) of "
    "|estimate - plan|, avg error = its time average (50 Hz samples), as the paper. "
    "Table: mean ± std over runs and agents; worst max = max over runs and agents; "
    "'true' = true position instead of the estimate; success = share of agent-runs that "
    "did not crash and ended within 0.15 m of the goal; collisions = agent-runs crashed "
    "into a drone or obstacle; min sep / r_p = the smallest separation normalised by the "
    "protection cylinders (< 1: cylinders overlapped); violations = agent-runs with any "
    "time below 1 (total time)."
)


# ----------------------------------------------------------------------------- figures
def figures(log: FlightLog, out_dir: str | Path, stem: str, use: str = "est") -> list[Path]:
    """The paper's figures of one run as PNGs in ``out_dir``: ``<stem>_error.png`` (error
    over time per agent), ``<stem>_positions.png`` (x, y, z over time, flown vs planned),
    ``<stem>_paths3d.png`` (planned vs flown 3D paths). Drawn by :mod:`mapf_envs.plots`."""
    from mapf_envs import plots

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        plots.plot_tracking_error(log, out / f"{stem}_error.png", use=use),
        plots.plot_positions(log, out / f"{stem}_positions.png", use=use),
        plots.plot_paths_3d(log, out / f"{stem}_paths3d.png", use=use),
    ]
