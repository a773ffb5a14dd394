"""The action vocabulary shared by the simulated fleet and ``real/``.

Each command is a small frozen dataclass that mirrors one cflib call. Units are SI and
angles are radians everywhere in this API (``real/`` converts to cflib's degrees at the
boundary). Every command checks its own fields in ``__post_init__``: a NaN, an infinite
value or a non-positive duration raises ``ValueError`` naming the command and the field,
before anything reaches a vehicle.

| command             | cflib call                                            |
|---------------------|-------------------------------------------------------|
| Takeoff             | high_level_commander.takeoff(height, duration)        |
| Land                | high_level_commander.land(height, duration)           |
| GoTo                | high_level_commander.go_to(x, y, z, yaw, duration)    |
| HighLevelStop       | high_level_commander.stop()                           |
| UploadTrajectory    | trajectory memory write + define_trajectory           |
| StartTrajectory     | high_level_commander.start_trajectory(...)            |
| PositionSetpoint    | commander.send_position_setpoint(x, y, z, yaw_deg)    |
| VelocitySetpoint    | commander.send_velocity_world_setpoint(...)           |
| FullStateSetpoint   | commander.send_full_state_setpoint(...)               |
| StopSetpoint        | commander.send_stop_setpoint()                        |
| NotifyStop          | commander.send_notify_setpoint_stop()                 |
| RpmSetpoint         | (none: the simulator's rotor-speed path, no firmware)  |

Every consumer of commands (the simulated fleet's checks, the firmware emulation, the
safety filter and the cflib dispatch of ``real/``, the simulated Crazyflie) routes them
through one :class:`Dispatch` table: type -> handler, built once, covering every command
type (a new command fails at import until each consumer has decided what to do with it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Generic, TypeVar

import numpy as np

Vec3 = tuple[float, float, float]

GOTO_PEAK_FACTOR = 35.0 / 16.0
"""The peak speed of a (non-linear) go_to, takeoff or land is ``GOTO_PEAK_FACTOR * D / T``
(2.1875: the 7th-order polynomial ``35 s^4 - 84 s^5 + 70 s^6 - 20 s^7`` the firmware's
high-level planner flies over distance D in T s has its largest slope 35/16 at s = 1/2)."""


def goto_peak_speed(distance: float, duration: float, linear: bool = False) -> float:
    """m/s, the peak speed of a go_to over ``distance`` m in ``duration`` s (constant
    ``distance / duration`` when ``linear``)."""
    return (1.0 if linear else GOTO_PEAK_FACTOR) * distance / duration


def goto_min_duration(distance: float, max_speed: float, linear: bool = False) -> float:
    """s, the shortest go_to (or takeoff, land) duration over ``distance`` m whose peak speed
    stays within ``max_speed`` m/s."""
    return (1.0 if linear else GOTO_PEAK_FACTOR) * distance / max_speed


def _check_finite(cmd: object) -> None:
    for f in fields(cmd):  # type: ignore[arg-type]
        value = getattr(cmd, f.name)
        if isinstance(value, bool) or value is None:
            continue
        if isinstance(value, (int, float)):
            if not math.isfinite(value):
                raise ValueError(f"{type(cmd).__name__}.{f.name} must be finite, got {value!r}")
        elif isinstance(value, tuple) and value and isinstance(value[0], (int, float)):
            if len(value) != 3:
                raise ValueError(
                    f"{type(cmd).__name__}.{f.name} must have 3 components, got {len(value)}"
                )
            if not all(math.isfinite(v) for v in value):
                raise ValueError(f"{type(cmd).__name__}.{f.name} must be finite, got {value!r}")


def _check_positive(cmd: object, name: str) -> None:
    value = getattr(cmd, name)
    if not value > 0.0:
        raise ValueError(f"{type(cmd).__name__}.{name} must be > 0 s, got {value!r}")


def _check_group_mask(cmd: object) -> None:
    mask = cmd.group_mask  # type: ignore[attr-defined]
    if not (isinstance(mask, int) and 0 <= mask <= 255):
        raise ValueError(f"{type(cmd).__name__}.group_mask must be an int in 0..255, got {mask!r}")


@dataclass(frozen=True)
class Takeoff:
    """Rise vertically to ``height`` (m, absolute) in ``duration`` (s); refused unless idle."""

    height: float
    duration: float
    yaw: float | None = None
    group_mask: int = 0

    def __post_init__(self) -> None:
        _check_finite(self)
        _check_positive(self, "duration")
        _check_group_mask(self)


@dataclass(frozen=True)
class Land:
    """Descend to ``height`` (m, absolute) in ``duration`` (s), then switch the motors off."""

    height: float
    duration: float
    yaw: float | None = None
    group_mask: int = 0

    def __post_init__(self) -> None:
        _check_finite(self)
        _check_positive(self, "duration")
        _check_group_mask(self)


@dataclass(frozen=True)
class GoTo:
    """High-level go_to: a 7th-order polynomial to (x, y, z, yaw) over ``duration`` s.

    ``relative`` adds the current plan position and yaw; ``linear`` uses constant velocity.
    """

    x: float
    y: float
    z: float
    yaw: float
    duration: float
    relative: bool = False
    linear: bool = False
    group_mask: int = 0

    def __post_init__(self) -> None:
        _check_finite(self)
        _check_positive(self, "duration")
        _check_group_mask(self)


@dataclass(frozen=True)
class HighLevelStop:
    """Stop the high-level planner: the drone switches its motors off (as the firmware)."""

    group_mask: int = 0

    def __post_init__(self) -> None:
        _check_group_mask(self)


@dataclass(frozen=True)
class PolyPiece:
    """One poly4d piece: ``duration`` s and 8 coefficients per axis (x, y, z, yaw),
    lowest order first, in local time t in [0, duration]."""

    duration: float
    coeffs: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]]

    def __post_init__(self) -> None:
        _check_positive(self, "duration")
        arr = np.asarray(self.coeffs, dtype=float)
        if arr.shape != (4, 8):
            raise ValueError(f"PolyPiece.coeffs must have shape (4, 8), got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError("PolyPiece.coeffs must be finite")


@dataclass(frozen=True)
class UploadTrajectory:
    """Write a piecewise polynomial into trajectory memory under ``trajectory_id``."""

    trajectory_id: int
    pieces: tuple[PolyPiece, ...]

    def __post_init__(self) -> None:
        if not (isinstance(self.trajectory_id, int) and 0 <= self.trajectory_id <= 255):
            raise ValueError(
                f"UploadTrajectory.trajectory_id must be in 0..255, got {self.trajectory_id!r}"
            )
        if not self.pieces:
            raise ValueError("UploadTrajectory.pieces must not be empty")


@dataclass(frozen=True)
class StartTrajectory:
    """Fly an uploaded trajectory; ``time_scale`` > 1 slows it down."""

    trajectory_id: int
    time_scale: float = 1.0
    relative: bool = False
    reversed: bool = False
    group_mask: int = 0
    relative_yaw: bool = False
    """with ``relative``: also turn the trajectory about z so it starts at the current yaw"""

    def __post_init__(self) -> None:
        _check_finite(self)
        _check_positive(self, "time_scale")
        _check_group_mask(self)


@dataclass(frozen=True)
class PositionSetpoint:
    """Streamed absolute position setpoint (m) and yaw (rad)."""

    x: float
    y: float
    z: float
    yaw: float = 0.0

    def __post_init__(self) -> None:
        _check_finite(self)


@dataclass(frozen=True)
class VelocitySetpoint:
    """Streamed world-frame velocity (m/s) and yaw rate (rad/s)."""

    vx: float
    vy: float
    vz: float
    yaw_rate: float = 0.0

    def __post_init__(self) -> None:
        _check_finite(self)


@dataclass(frozen=True)
class FullStateSetpoint:
    """Streamed full state: position (m), velocity (m/s), acceleration (m/s^2) fed forward,
    yaw (rad) and body rates (rad/s)."""

    pos: Vec3
    vel: Vec3 = (0.0, 0.0, 0.0)
    acc: Vec3 = (0.0, 0.0, 0.0)
    yaw: float = 0.0
    roll_rate: float = 0.0
    pitch_rate: float = 0.0
    yaw_rate: float = 0.0

    def __post_init__(self) -> None:
        _check_finite(self)


@dataclass(frozen=True)
class StopSetpoint:
    """Streamed stop: motors off at once (the drone falls)."""


@dataclass(frozen=True)
class NotifyStop:
    """Hand control back from streaming setpoints to the high-level commander."""

    remain_valid_ms: int = 0


@dataclass(frozen=True)
class RpmSetpoint:
    """Rotor speeds (rpm) of motors M1..M4, bypassing the firmware (held until the next
    command; the simulator's low-level research path, refused over cflib)."""

    m1: float
    m2: float
    m3: float
    m4: float

    def __post_init__(self) -> None:
        _check_finite(self)
        for f in fields(self):
            if getattr(self, f.name) < 0.0:
                raise ValueError(f"RpmSetpoint.{f.name} must be >= 0 rpm, got "
                                 f"{getattr(self, f.name)!r}")  # fmt: skip

    @property
    def rpm(self) -> tuple[float, float, float, float]:
        """(m1, m2, m3, m4) rpm."""
        return (self.m1, self.m2, self.m3, self.m4)


Command = (
    Takeoff
    | Land
    | GoTo
    | HighLevelStop
    | UploadTrajectory
    | StartTrajectory
    | PositionSetpoint
    | VelocitySetpoint
    | FullStateSetpoint
    | StopSetpoint
    | NotifyStop
    | RpmSetpoint
)

COMMAND_TYPES: tuple[type, ...] = (
    Takeoff,
    Land,
    GoTo,
    HighLevelStop,
    UploadTrajectory,
    StartTrajectory,
    PositionSetpoint,
    VelocitySetpoint,
    FullStateSetpoint,
    StopSetpoint,
    NotifyStop,
    RpmSetpoint,
)
"""Every command type, in the order of the module docstring's table."""
HIGH_LEVEL = (Takeoff, Land, GoTo, HighLevelStop, StartTrajectory)
STREAMING = (PositionSetpoint, VelocitySetpoint, FullStateSetpoint, StopSetpoint)

H = TypeVar("H")


class Dispatch(Generic[H]):
    """One consumer's table ``command type -> handler`` (module docstring).

    ``handlers`` must name every type of :data:`COMMAND_TYPES` (ValueError otherwise, so a
    new command cannot be forgotten by a consumer); ``table[cmd]`` is the handler of a
    command's exact type, ValueError ``"<consumer>: unknown command type <name>"`` for
    anything else (a tuple, a string, a subclass)."""

    def __init__(self, consumer: str, handlers: Mapping[type, H]) -> None:
        missing = [t.__name__ for t in COMMAND_TYPES if t not in handlers]
        extra = [getattr(t, "__name__", repr(t)) for t in handlers if t not in COMMAND_TYPES]
        if missing or extra:
            raise ValueError(f"{consumer}: dispatch table misses {missing}, has unknown {extra}")
        self.consumer = consumer
        self._handlers: dict[type, H] = dict(handlers)

    def __getitem__(self, cmd: object) -> H:
        try:
            return self._handlers[type(cmd)]
        except KeyError:
            raise ValueError(
                f"{self.consumer}: unknown command type {type(cmd).__name__}"
            ) from None

    def handles(self, cmd: object) -> bool:
        """Whether ``cmd`` is of a command type of the table."""
        return type(cmd) in self._handlers


def group(types: tuple[type, ...], handler: H) -> dict[type, H]:
    """``{t: handler for t in types}``: one handler for several command types."""
    return dict.fromkeys(types, handler)


__all__ = [
    "COMMAND_TYPES",
    "GOTO_PEAK_FACTOR",
    "HIGH_LEVEL",
    "STREAMING",
    "Command",
    "Dispatch",
    "FullStateSetpoint",
    "GoTo",
    "HighLevelStop",
    "Land",
    "NotifyStop",
    "PolyPiece",
    "PositionSetpoint",
    "RpmSetpoint",
    "StartTrajectory",
    "StopSetpoint",
    "Takeoff",
    "UploadTrajectory",
    "VelocitySetpoint",
    "goto_min_duration",
    "goto_peak_speed",
    "group",
]
