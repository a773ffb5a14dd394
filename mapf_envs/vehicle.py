"""The vehicle interface: what any fleet of Crazyflies, simulated or real, gives the env.

This module is the floor the env, the controllers and ``real/`` stand on. It imports no
simulator and no radio, so ``real/`` can use these types without loading the simulator.

```python
backend.reset(starts, hovering, seed)      # (N, 3) m; on the floor below them or hovering
backend.send({i: PositionSetpoint(...)})   # mapf_envs.commands, drone index -> command
t = backend.advance(dt)                    # s of vehicle time -> the backend's time (s)
backend.estimate(), backend.truth(), backend.status()   # Estimate, State, FleetStatus
backend.capabilities                       # Capabilities: limits, rpm path, ground truth
backend.close()
```

* :class:`State`: ground truth (the simulator has it; hardware returns its estimate).
* :class:`Estimate`: what the onboard estimator reports.
* :class:`FleetStatus`: per-drone motors, lock and crash status (a backend may subclass
  it to add fields, as ``real/`` does with battery and link state).
* :class:`FleetLimits`: command limits a backend enforces.
* :class:`Capabilities`: what a backend can do (limits, rotor-speed control, ground truth).
* :class:`Backend`: the protocol the env flies drones through.

Quaternions are (x, y, z, w), body -> world; body rates are in the body frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

CRAZYFLIE_MAX_RPM = 19487.0
"""rpm, the Crazyflie 2.x's largest rotor speed: its largest motor force 0.12 N at the
thrust constant 3.16e-10 N/rpm^2 (``sqrt(0.12 / 3.16e-10)``, rounded down to 1 rpm). The
simulator derives its own value from its parameters (``CrazyflieParams.max_rpm``)."""


@dataclass(frozen=True)
class FleetLimits:
    """Limits a fleet enforces on commands (``ValueError`` beyond them in the simulator).
    SI units."""

    max_duration: float = 60.0
    """s, longest Takeoff / Land / GoTo duration."""
    max_speed: float = 3.0
    """m/s: VelocitySetpoint / FullStateSetpoint speed, and a GoTo's peak speed
    (``GOTO_PEAK_FACTOR`` (2.1875) D / T, or D / T when linear; D from the current
    estimated position)."""
    max_yaw_rate: float = 2.0 * math.pi
    """rad/s, VelocitySetpoint / FullStateSetpoint yaw rate."""
    max_acceleration: float = 20.0
    """m/s^2, FullStateSetpoint acceleration."""
    max_abs_position: float = 100.0
    """m, largest |coordinate| of a position target (|offset| for relative GoTo)."""
    max_height: float = 10.0
    """m, Takeoff / Land heights must lie in [0, max_height]."""


@dataclass(frozen=True)
class State:
    """Ground truth of N drones: ``pos`` (N,3) m, ``vel`` (N,3) m/s world, ``quat`` (N,4)
    (x, y, z, w) body -> world, ``omega`` (N,3) rad/s body frame."""

    pos: np.ndarray
    vel: np.ndarray
    quat: np.ndarray
    omega: np.ndarray


@dataclass(frozen=True)
class Estimate:
    """What the onboard estimator reports (the firmware's input): ``pos`` (N,3) m,
    ``vel`` (N,3) m/s world, ``quat`` (N,4) (x, y, z, w) and ``omega`` (N,3) rad/s body
    rates."""

    pos: np.ndarray
    vel: np.ndarray
    quat: np.ndarray
    omega: np.ndarray


@dataclass(frozen=True)
class FleetStatus:
    """Per-drone status (arrays of length N)."""

    motors_on: np.ndarray
    """bool: any motor commanded above 0 (firmware, or the rpm path)."""
    locked: np.ndarray
    """bool: firmware locked (watchdog timeout, crash or emergency stop)."""
    crashed: np.ndarray
    """bool"""
    crash_reason: tuple[str, ...]
    """'' or one of 'floor', 'obstacle', 'drone', 'arena', 'numeric' (simulator), or
    'abort: ...' (a safety response of ``real/``)."""
    crash_time: np.ndarray
    """s, NaN while not crashed."""
    crash_other: np.ndarray
    """int, the drone or obstacle index that was hit, -1 otherwise."""
    contacts: np.ndarray
    """uint8 bitmask of the current contacts: 1 floor, 2 obstacle, 4 drone."""
    rpm_mode: np.ndarray
    """bool: driven by rotor-speed commands (firmware bypassed)."""


@dataclass(frozen=True)
class Capabilities:
    """What a backend can do; the env reads its action bounds from it."""

    limits: FleetLimits = field(default_factory=FleetLimits)
    """the command limits the backend enforces (or clips to)."""
    max_rpm: float = CRAZYFLIE_MAX_RPM
    """rpm, the largest rotor speed of an :class:`~mapf_envs.commands.RpmSetpoint`."""
    rpm_control: bool = True
    """rotor-speed commands reach the motors (False: they are refused, as over cflib)."""
    ground_truth: bool = True
    """``truth()`` is ground truth (False: it returns the estimate)."""
    hovering_start: bool = True
    """``reset(..., hovering=True)`` is possible (False: the drones start on the floor)."""
    wall_clock: bool = False
    """``advance`` waits on the wall clock (real time) instead of stepping a simulation."""


@runtime_checkable
class Backend(Protocol):
    """What the env needs from a fleet of vehicles (module docstring)."""

    n: int
    capabilities: Capabilities

    def reset(self, starts: np.ndarray, hovering: bool, seed: int | None) -> None:
        """Start an episode with the drones at ``starts`` (N, 3) m: hovering there, or on the floor
        below them."""
        ...

    def send(self, commands: dict) -> None:
        """Send commands (drone index -> :mod:`mapf_envs.commands` command) to the drones."""
        ...

    def set_rpm(self, rpm: dict) -> None:
        """Set rotor speeds (drone index -> (4,) rpm), bypassing the firmware; the same as
        sending :class:`~mapf_envs.commands.RpmSetpoint` commands."""
        ...

    def advance(self, dt: float) -> float:
        """Let ``dt`` s of vehicle time pass; returns the backend's time (s)."""
        ...

    @property
    def time(self) -> float:
        """The backend's time (s)."""
        ...

    def estimate(self) -> Estimate:
        """The onboard estimates of all drones (:class:`Estimate`)."""
        ...

    def truth(self) -> State:
        """Ground truth of all drones, or the estimate where there is none."""
        ...

    def status(self) -> FleetStatus:
        """Fleet status (:class:`FleetStatus` or a subclass)."""
        ...

    def close(self) -> None:
        """Release the vehicles and any resources."""
        ...
