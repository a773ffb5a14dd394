"""The benchmark: fly plan-tracking controllers on scenarios, many seeds, in parallel.

```python
from controllers.bench import run_episode, sweep, summarize, summary_markdown
log, metrics, extra = run_episode("bhl", "arena-1", seed=0)           # one flight
result = sweep(["bhl", "bll", "vll", "lead"], ["arena-1"], runs=13, out="runs/x/bench.csv")
print(summary_markdown(summarize(result.rows)))
```

One concept per module:

* :mod:`~controllers.bench.episode`: one run (:func:`run_episode`, :func:`fly`,
  :func:`make_env`); the seed fixes everything random in a run, and the same seed flies
  every controller through the same noise (common random numbers);
* :mod:`~controllers.bench.specs`: what a sweep flies (:class:`RunSpec`,
  :func:`make_specs`) and a run's CSV rows (:func:`result_rows`);
* :mod:`~controllers.bench.storage`: the tidy CSV (:data:`CSV_FIELDS`, one row per run
  and agent), written so that nothing is lost (:func:`read_csv`, :func:`scan_csv`);
* :mod:`~controllers.bench.executors`: in this process, a pool of spawned processes
  (``executor="local"``, ``jobs`` workers, default ``os.cpu_count()``) or Ray
  (``executor="ray"``, ``ray_address`` ``"local"``/None a private instance, ``"auto"`` or
  an address an existing cluster; the optional extra ``mapf-envs[ray]``);
* :mod:`~controllers.bench.runner`: :func:`sweep`, seeds ``seed0 .. seed0 + R - 1`` of
  every (controller, scenario); ``resume`` and ``overwrite``;
* :mod:`~controllers.bench.summary`: :func:`summarize`, :func:`summary_markdown`;
* :mod:`~controllers.bench.figures`: :func:`write_figures`, the paper's figures of a run.

Each run is a pure function of its spec, so the numbers do not depend on ``jobs`` or the
executor (only the CSV's row order does). With ``log_dir`` each run's
:class:`~mapf_envs.metrics.FlightLog` is saved as ``<controller>_<scenario>_<seed>.npz``
(what :mod:`controllers.calibration` and the figures read).

Per-run numbers (from :func:`mapf_envs.metrics.flight_metrics`, samples at plan time
t >= 0 up to truncation, makespan + 5 s): for agent i, ``max_error`` = max over the
flight of e_i(t) = |p_est_i(t) - plan_i(t)| (m; the estimate, as the paper logged),
``avg_error`` its time average (uniform 50 Hz samples), ``*_true`` the same for the true
position, ``min_separation`` the smallest normalised separation to any other drone
(< 1: protection cylinders overlapped), ``violation_time`` s spent below 1.
"""

from __future__ import annotations

from controllers.bench.episode import (
    LOCALIZATION,
    PHYSICS,
    controller_class,
    fly,
    make_env,
    run_episode,
    send_initial_commands,
)
from controllers.bench.executors import EXECUTORS
from controllers.bench.figures import write_figures
from controllers.bench.runner import SweepResult, controller_rank, sweep
from controllers.bench.specs import RunResult, RunSpec, make_specs, result_rows, run_spec
from controllers.bench.storage import CSV_FIELDS, log_path, read_csv, scan_csv
from controllers.bench.summary import AGGREGATION_NOTE, SummaryRow, summarize, summary_markdown
from mapf_envs.metrics import FlightLog

__all__ = [
    "AGGREGATION_NOTE", "CSV_FIELDS", "EXECUTORS", "FlightLog", "LOCALIZATION", "PHYSICS",
    "RunResult", "RunSpec", "SummaryRow", "SweepResult", "controller_class", "controller_rank",
    "fly", "log_path", "make_env", "make_specs", "read_csv", "result_rows", "run_episode",
    "run_spec", "scan_csv", "send_initial_commands", "summarize", "summary_markdown", "sweep",
    "write_figures",
]  # fmt: skip
