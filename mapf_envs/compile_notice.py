"""Say once, before a command compiles its numba kernels, that it does and for how long.

A fresh install (or an edit of a kernel's module) leaves the project's numba cache
(:mod:`planners.jitcache`) without a compiled copy of the kernels, and the first command that
needs them compiles them: tens of seconds for ``mapf-envs plan``, minutes for
``mapf-envs demo``, with nothing on screen. :func:`notice` looks at the cache index files of
the modules a command uses (nothing is imported or compiled), and when any of them is cold
prints one line to stderr, once per process::

    compiling kernels, one-time, about 25 s (planners/ccbs.py, planners/sipp.py, ...)

A module counts as cold when none of its cached kernels has a fresh compiled copy: a
command compiles the kernels of a module together, so one fresh kernel means the module was
compiled for the current source. The estimate adds up each cold module's measured compile
time (``COMPILE_SECONDS``, CPU seconds of one process), or
``SECONDS_PER_KERNEL`` per kernel for a module not measured.

:func:`prepare` goes one step further for commands that fly (``demo``, ``bench``): when the
cache is cold it compiles the planner's and the simulator's kernels at the same time, in two
short-lived processes (``WARM_PLANNER``, ``WARM_FLEET``), before the command starts its
worker pool and its progress bar. The workers then load the kernels from the cache instead
of each compiling all of them, and the bar's rate counts flights, not compilation.
"""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from typing import TextIO

from planners import jitcache

_ROOT = Path(__file__).resolve().parent.parent

_PLANNER_MODULES = (
    "planners/graph.py",
    "planners/geometry.py",
    "planners/sipp.py",
    "planners/ccbs.py",
    "planners/conflicts.py",
    "planners/constraints.py",
)
_FLIGHT_MODULES = (
    "mapf_envs/sim/firmware.py",
    "mapf_envs/sim/hl_planner.py",
    "mapf_envs/sim/fleet.py",
    "mapf_envs/sim/step.py",
    "mapf_envs/sim/physics_pybullet.py",
    "mapf_envs/sim/physics_numpy.py",
    "mapf_envs/sim/positioning.py",
    "mapf_envs/observations.py",
    "mapf_envs/metrics.py",
)

#: The modules with kernels each command runs (paths from the repository root). A path that
#: does not exist, or has no cached kernels, is skipped, so the list can name a module
#: before or after it moves. Not listed: modules whose kernels the command never calls
#: (``sim/aero.py``'s non-inlined kernels), which would look cold for ever.
COMMAND_MODULES: dict[str, tuple[str, ...]] = {
    "plan": _PLANNER_MODULES,
    "demo": _PLANNER_MODULES + _FLIGHT_MODULES,
    "bench": _PLANNER_MODULES + _FLIGHT_MODULES,
}

#: Measured compile time of each module's kernels, numba's helpers they pull in included
#: (CPU s of one process, numba 0.68; the compile profile of ``benchmarks/cold_start.py
#: --kernels``, helpers shared out in proportion): the planner's from the cold plan at the
#: end of the 2026-12-16 planner round (idle machine), the simulator's from one arena-1
#: demo flight earlier that day (machine shared, so within ~20 %).
COMPILE_SECONDS: dict[str, float] = {
    "planners/graph.py": 0.1,
    "planners/geometry.py": 6.1,
    "planners/sipp.py": 14.3,
    "planners/conflicts.py": 2.6,
    "planners/constraints.py": 2.0,
    "planners/ccbs.py": 1.2,
    "mapf_envs/sim/firmware.py": 10.6,
    "mapf_envs/sim/hl_planner.py": 2.9,
    "mapf_envs/sim/fleet.py": 6.5,
    "mapf_envs/sim/physics_pybullet.py": 3.2,
    "mapf_envs/sim/physics_numpy.py": 1.5,
    "mapf_envs/sim/positioning.py": 0.7,
    "mapf_envs/observations.py": 1.3,
    "mapf_envs/metrics.py": 0.2,
}

#: What :func:`prepare` runs to fill a cold cache, one process each, all at once:
#: ``"module:function"`` names called without arguments; the planner's kernels, and the
#: simulator's of each physics backend.
WARM_PLANNER = "mapf_envs.compile_notice:warm_planner"
WARM_FLEET: dict[str, str] = {
    "pybullet": "mapf_envs.compile_notice:warm_pybullet",
    "numpy": "mapf_envs.compile_notice:warm_numpy",
}

#: Compile time assumed per cached kernel of a module missing from ``COMPILE_SECONDS`` (s).
SECONDS_PER_KERNEL = 0.7

_shown: set[str] = set()


def cold_modules(command: str) -> list[str]:
    """The modules of ``command`` (keys of ``COMMAND_MODULES``) that have cached kernels but
    no fresh compiled copy of any of them; ValueError for an unknown command."""
    if command not in COMMAND_MODULES:
        known = ", ".join(COMMAND_MODULES)
        raise ValueError(f"compile notice: unknown command {command!r}; known: {known}")
    cold = []
    for rel in COMMAND_MODULES[command]:
        kernels = jitcache.file_kernels(_ROOT / rel)
        if kernels and not any(jitcache.is_cached(k) for k in kernels):
            cold.append(rel)
    return cold


def estimate_seconds(modules: list[str]) -> float:
    """The expected compile time of the modules ``modules`` (s; module docstring)."""
    total = 0.0
    for rel in modules:
        if rel in COMPILE_SECONDS:
            total += COMPILE_SECONDS[rel]
        else:
            total += SECONDS_PER_KERNEL * len(jitcache.file_kernels(_ROOT / rel))
    return total


def notice(command: str, stream: TextIO | None = None, parallel: int = 1) -> float:
    """Print "compiling kernels, one-time, about N s" to ``stream`` (default stderr) when
    ``command``'s kernels are not in the cache, at most once per command and process;
    ``parallel``: processes that share the compilation (the estimate is divided by it).
    Returns the estimate in s (0.0 when the cache is warm or the notice was shown)."""
    if command in _shown:
        return 0.0
    cold = cold_modules(command)
    if not cold:
        return 0.0
    _shown.add(command)
    seconds = estimate_seconds(cold) / max(1, parallel)
    names = ", ".join(cold[:3]) + (", ..." if len(cold) > 3 else "")
    out = stream if stream is not None else sys.stderr
    print(f"compiling kernels, one-time, about {_rounded(seconds)} s ({names})", file=out)
    out.flush()
    return seconds


def _rounded(seconds: float) -> int:
    """``seconds`` to a figure worth saying: nearest 5 s below a minute, 10 s above."""
    step = 5 if seconds < 60 else 10
    return max(step, int(round(seconds / step)) * step)


def prepare(
    command: str,
    physics: str = "pybullet",
    stream: TextIO | None = None,
    jobs: int | None = None,
) -> float:
    """Before ``command`` (one that flies: ``demo``, ``bench``) starts its workers and its
    progress bar: when its kernels are not in the cache, say so (:func:`notice`) and compile
    the planner's kernels and the simulator's for ``physics`` in two processes at once
    (``WARM_PLANNER``, ``WARM_FLEET``), at most ``jobs`` at a time (default: the CPU count).
    Returns the wall time spent (s; 0.0 when the cache was warm). A target that fails is
    skipped: the command then compiles what is missing itself."""
    if physics not in WARM_FLEET:
        raise ValueError(
            f"compile notice: physics must be one of {tuple(WARM_FLEET)}, got {physics!r}"
        )
    targets = (WARM_PLANNER, WARM_FLEET[physics])
    if not cold_modules(command):
        return 0.0
    jobs = max(1, min(len(targets), jobs or os.cpu_count() or 1))
    notice(command, stream, parallel=jobs)
    return jitcache.warm_in_processes(targets, jobs)


def warm_planner() -> None:
    """Compile (or load) the CCBS search's kernels: ``planners.ccbs.warm_up``."""
    importlib.import_module("planners.ccbs").warm_up()


def warm_fleet(physics: str) -> None:
    """Compile (or load) the simulator's kernels for ``physics`` by flying two drones with
    Loco positioning for 1 simulated s: take-off, then a go_to (high-level commander) and a
    position setpoint (low-level), the paths the demo's controllers use."""
    from mapf_envs.commands import GoTo, PositionSetpoint, Takeoff
    from mapf_envs.sim import Fleet

    fleet = Fleet(n_drones=2, physics=physics, localization="lps", seed=0)
    try:
        fleet.send({0: Takeoff(0.3, 0.3), 1: Takeoff(0.3, 0.3)})
        fleet.step(0.4)
        fleet.send(
            {0: GoTo(0.6, 0.6, 0.4, 0.0, duration=0.4), 1: PositionSetpoint(1.0, 0.5, 0.4, 0.0)}
        )
        fleet.step(0.6)
        fleet.estimate()
    finally:
        fleet.close()


def warm_pybullet() -> None:
    """:func:`warm_fleet` with PyBullet physics (``mapf-envs demo``'s)."""
    warm_fleet("pybullet")


def warm_numpy() -> None:
    """:func:`warm_fleet` with the numpy physics (``mapf-envs bench``'s default)."""
    warm_fleet("numpy")
