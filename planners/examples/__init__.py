"""Small instances shipped with the package, reachable by name (no data set needed).

=================  ===========================================================
name               what
=================  ===========================================================
counterexample     Combrink, Roselli and Fabian's counterexample (arXiv 2508.16410):
                   7 roadmap vertices (0, 1) (1, 1) (2, 1) (3, 1) (0.5, 0) (2, 0)
                   (3, 0), unit-length edges both ways 0-1 1-2 2-3 2-5 4-5 5-6,
                   4 agents 4->6, 5->5, 1->3, 0->1, disk radius 0.3535534. The
                   reference CCBS returns a sum of costs of 10.70710703; the
                   optimum is 9.
room-8-8           an 8 x 8 grid with three walls, 10 agents (reference XML)
empty-16-16        an empty 16 x 16 grid, 20 agents (MovingAI .map/.scen)
hall-3d            a 3 x 3 x 1.5 m hall with a column, 6 drones (our YAML)
=================  ===========================================================

``path("counterexample-task.xml")`` is a file's path, ``files("counterexample")`` the
(map, task, config) paths of an instance (None where it has none), so that every example
in the documentation runs in a fresh clone::

    import planners
    from planners import examples
    world = planners.load(examples.path("counterexample.xml"))
    tasks = planners.load_task(examples.path("counterexample-task.xml"), world=world)
"""

from __future__ import annotations

from pathlib import Path as _Path

_DIR = _Path(__file__).resolve().parent

#: instance name -> (map, task, config) file names (None: the instance has none)
INSTANCES: dict[str, tuple[str, str | None, str | None]] = {
    "counterexample": (
        "counterexample.xml",
        "counterexample-task.xml",
        "counterexample-config.xml",
    ),
    "room-8-8": ("room-8-8.xml", "room-8-8-task.xml", None),
    "empty-16-16": ("empty-16-16.map", "empty-16-16.scen", None),
    "hall-3d": ("hall-3d.yaml", None, None),
}


def names() -> list[str]:
    """The shipped instances' names."""
    return list(INSTANCES)


def path(name: str) -> _Path:
    """Path of a shipped file (``"room-8-8.xml"``) or of an instance's map (``"room-8-8"``);
    FileNotFoundError listing the files when there is no such file."""
    if name in INSTANCES:
        name = INSTANCES[name][0]
    p = _DIR / name
    if p.name != name or not p.is_file() or p.suffix == ".py":
        shipped = ", ".join(sorted(f.name for f in _DIR.iterdir() if f.suffix != ".py"))
        raise FileNotFoundError(f"no shipped example {name!r}; the examples are: {shipped}")
    return p


def files(name: str) -> tuple[_Path, _Path | None, _Path | None]:
    """(map, task, config) paths of the instance ``name`` (None where it has none);
    ValueError naming the instances otherwise."""
    if name not in INSTANCES:
        raise ValueError(f"no example instance {name!r}; choose one of {', '.join(INSTANCES)}")
    m, t, c = INSTANCES[name]
    return path(m), (path(t) if t else None), (path(c) if c else None)
