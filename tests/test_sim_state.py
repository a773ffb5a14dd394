"""The simulator's state is typed records, its compiled functions take few parameters."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

from numba.core.registry import CPUDispatcher

import mapf_envs.sim
from mapf_envs.sim import Fleet, state
from mapf_envs.sim import firmware as fwm

MAX_PARAMETERS = 12
"""Most parameters a compiled function under mapf_envs/sim/ may take (issue 12)."""
NOT_YET_ON_RECORDS = {
    "mapf_envs.sim.localization.estimator.run_ticks": 39,
    "mapf_envs.sim.localization.imu.imu_windows": 16,
}
"""Kernels of the localization package (another branch's files) that still pass their
state as positional arrays, with today's counts: they may shrink, never grow; new
kernels get no entry."""


def _sim_kernels() -> dict[str, CPUDispatcher]:
    """Every numba-compiled function defined in a module of ``mapf_envs.sim``."""
    found = {}
    for info in pkgutil.walk_packages(mapf_envs.sim.__path__, "mapf_envs.sim."):
        module = importlib.import_module(info.name)
        for name, obj in vars(module).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == info.name:
                found[f"{info.name}.{name}"] = obj
    return found


def test_no_compiled_function_takes_more_than_12_parameters() -> None:
    kernels = _sim_kernels()
    assert len(kernels) > 30  # the walk found the kernels
    counts = {name: len(inspect.signature(k.py_func).parameters) for name, k in kernels.items()}
    too_many = {
        name: c for name, c in counts.items() if c > NOT_YET_ON_RECORDS.get(name, MAX_PARAMETERS)
    }
    assert not too_many, f"compiled functions with more than {MAX_PARAMETERS} parameters"


def test_firmware_has_no_numbered_state_columns() -> None:
    numbered = [n for n in dir(fwm) if re.fullmatch(r"[FIGC]_[A-Z0-9_]+|N[FIGC]", n)]
    assert not numbered, numbered


def test_record_fields_are_declared_once_and_views_write_through() -> None:
    for spec, dtype in ((state.BODY_FIELDS, state.BODY), (state.FIRMWARE_FIELDS, state.FIRMWARE)):
        names = [f[0] for f in spec]
        assert len(set(names)) == len(names) and tuple(names) == dtype.names
    fleet = Fleet(2, physics="numpy", localization="perfect", hovering=True)
    fleet.physics.state.pos[1, 2] = 0.7  # a view into the BODY records
    assert fleet.physics.body["pos"][1, 2] == 0.7
    fleet.step(0.01)
    assert fleet.firmware.state["tick"].tolist() == [5, 5]
