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
time (``COMPILE_SECONDS``, CPU seconds of one process on an idle 2-core machine), or
``SECONDS_PER_KERNEL`` per kernel for a module not measured.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TextIO

from planners import jitcache

_ROOT = Path(__file__).resolve().parent.parent

#: The modules with kernels each command runs (paths from the repository root). A path that
#: does not exist is skipped, so the list can name a module before or after it moves.
COMMAND_MODULES: dict[str, tuple[str, ...]] = {
    "plan": (
        "planners/geometry.py",
        "planners/sipp.py",
        "planners/ccbs.py",
        "planners/conflicts.py",
        "planners/constraints.py",
    ),
}

#: Measured compile time of each module's kernels (CPU s, one process, idle 2-core machine,
#: numba 0.68): ``python benchmarks/cold_start.py --kernels``.
COMPILE_SECONDS: dict[str, float] = {}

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


def notice(command: str, stream: TextIO | None = None) -> float:
    """Print "compiling kernels, one-time, about N s" to ``stream`` (default stderr) when
    ``command``'s kernels are not in the cache, at most once per command and process.
    Returns the estimate in s (0.0 when the cache is warm or the notice was shown)."""
    if command in _shown:
        return 0.0
    cold = cold_modules(command)
    if not cold:
        return 0.0
    _shown.add(command)
    seconds = estimate_seconds(cold)
    names = ", ".join(cold[:3]) + (", ..." if len(cold) > 3 else "")
    out = stream if stream is not None else sys.stderr
    print(f"compiling kernels, one-time, about {_rounded(seconds)} s ({names})", file=out)
    out.flush()
    return seconds


def _rounded(seconds: float) -> int:
    """``seconds`` to a figure worth saying: nearest 5 s below a minute, 10 s above."""
    step = 5 if seconds < 60 else 10
    return max(step, int(round(seconds / step)) * step)
