"""Safety for real flights: limits applied to every command, and the checks that trip the
fleet response.

Commands (:func:`filter_command`, before anything reaches cflib)
----------------------------------------------------------------
The **geofence** is the fleet's arena shrunk by ``geofence_margin`` on every side.

| command            | what the filter does                                             |
|--------------------|------------------------------------------------------------------|
| PositionSetpoint   | position clipped into the geofence                               |
| VelocitySetpoint   | speed scaled down to ``max_speed``, yaw rate clipped to           |
|                    | ``max_yaw_rate``; components pushing further out zeroed when the  |
|                    | estimate is outside the geofence                                  |
| FullStateSetpoint  | position clipped, velocity and acceleration scaled to their limits|
| GoTo               | target clipped (a relative one made absolute from the estimate), |
|                    | duration stretched so the peak speed ``GOTO_PEAK_FACTOR`` D / T   |
|                    | (2.1875 D / T; D / T linear)                                      |
|                    | stays within ``max_speed``                                        |
| Takeoff, Land      | height clipped to the geofence top; duration stretched as GoTo   |
| StartTrajectory,   | passed (an uploaded trajectory is checked when uploaded:          |
| NotifyStop         | UploadTrajectory is refused if a sample leaves the geofence or    |
|                    | exceeds ``max_speed``)                                            |
| StopSetpoint,      | refused: cutting the motors in flight is the safety layer's own  |
| HighLevelStop,     | decision (emergency stop), not a policy's; RpmSetpoint has no     |
| RpmSetpoint        | cflib path                                                        |

Checks (:class:`SafetyMonitor`, every ~10 ms of the control loop)
------------------------------------------------------------------
A drone trips the fleet response when its estimate is more than ``trip_margin`` outside
the arena for ``trip_samples`` consecutive samples (Loco outliers are single samples),
its link is lost, no estimate arrived for ``estimate_timeout`` s, the link's round-trip
latency exceeds ``max_latency`` s, its battery reads below
``min_vbat`` for ``low_battery_time`` s, or its supervisor reports crashed or locked.
The response (``response``): ``"land"`` (default) lands every drone; ``"stop"``
emergency-stops every drone. A drone ``out_of_control_margin`` outside the arena is
emergency-stopped whatever the response (the others land).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from mapf_envs.commands import (
    Dispatch,
    FullStateSetpoint,
    GoTo,
    HighLevelStop,
    Land,
    NotifyStop,
    PositionSetpoint,
    RpmSetpoint,
    StartTrajectory,
    StopSetpoint,
    Takeoff,
    UploadTrajectory,
    VelocitySetpoint,
    goto_min_duration,
)

RESPONSES = ("land", "stop")


@dataclass(frozen=True)
class SafetyLimits:
    """Every limit of a real flight (SI units; the fleet file's ``safety`` section)."""

    geofence_margin: float = 0.1
    """m: commanded positions stay this far inside the arena"""
    trip_margin: float = 0.3
    """m: an estimate this far outside the arena (sustained) trips the response"""
    trip_samples: int = 5
    """consecutive estimates (10 ms each) outside before it trips"""
    out_of_control_margin: float = 0.8
    """m outside the arena: that drone is emergency-stopped"""
    max_speed: float = 2.0
    """m/s: commanded speed (setpoints, peak of GoTo/Takeoff/Land). The default equals
    ``mapf_envs.actions.ActionLimits.goto_max_speed``, so go_to policies (BHL) fly as in
    simulation (a go_to peaks at 2.19 x its mean speed); the firmware itself caps the
    position loop's velocity at 1.1 m/s. Lower it in the fleet file for a first flight."""
    max_yaw_rate: float = math.pi / 2
    """rad/s"""
    max_acceleration: float = 3.0
    """m/s^2 (full-state feed-forward)"""
    min_vbat: float = 3.3
    """V: below it in flight (sustained) trips the response"""
    low_battery_time: float = 0.5
    """s below ``min_vbat`` before it trips (motor sag spikes are brief)"""
    min_vbat_takeoff: float = 3.8
    """V: reset refuses to arm a drone below it"""
    estimate_timeout: float = 0.3
    """s without a logged estimate trips the response"""
    max_latency: float = 0.25
    """s: round-trip link latency (cflib's 95th-percentile ping) above it trips"""
    min_log_rate: float = 0.8
    """fraction of the expected 10 ms estimates; fewer in a second is logged as a
    degraded link (an event, not a trip)"""
    start_tolerance: float = 0.3
    """m: reset refuses when a drone is farther than this (x, y) from its start"""
    stream_period: float = 0.1
    """s: the last streamed setpoint is re-sent at least this often (watchdog: 0.5 s)"""
    land_speed: float = 0.3
    """m/s of the safety landing"""
    land_timeout: float = 10.0
    """s for a landing to finish before the drone is emergency-stopped"""
    response: str = "land"
    """'land' or 'stop'"""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "response":
                if v not in RESPONSES:
                    raise ValueError(f"safety.response must be one of {RESPONSES}, got {v!r}")
            elif f.name == "trip_samples":
                if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                    raise ValueError(f"safety.trip_samples must be an int >= 1, got {v!r}")
            elif not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"safety.{f.name} must be a finite number >= 0, got {v!r}")
        for name in ("max_speed", "stream_period", "land_speed", "estimate_timeout"):
            if not getattr(self, name) > 0:
                raise ValueError(f"safety.{name} must be > 0, got {getattr(self, name)!r}")
        if self.stream_period >= 0.5:
            raise ValueError("safety.stream_period must be < 0.5 s (the firmware watchdog)")


def geofence(arena, limits: SafetyLimits) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (3,) m: the arena shrunk by ``geofence_margin``."""
    lo = np.asarray(arena[0], float) + limits.geofence_margin
    hi = np.asarray(arena[1], float) - limits.geofence_margin
    if np.any(lo >= hi):
        raise ValueError(f"safety.geofence_margin {limits.geofence_margin} m leaves no arena")
    return lo, hi


def _scale(v, limit: float) -> tuple[tuple[float, float, float], bool]:
    a = np.asarray(v, float)
    n = float(np.linalg.norm(a))
    if n <= limit:
        return tuple(float(x) for x in a), False  # type: ignore[return-value]
    return tuple(float(x) for x in a * (limit / n)), True  # type: ignore[return-value]


def _clip3(p, lo, hi) -> tuple[tuple[float, float, float], bool]:
    a = np.asarray(p, float)
    c = np.clip(a, lo, hi)
    return (float(c[0]), float(c[1]), float(c[2])), bool(np.any(c != a))


def filter_command(cmd, est_pos: np.ndarray, arena, limits: SafetyLimits):
    """``(command or None, note)``: the command to send (clipped) or None (refused), and
    a note saying what was changed ('' when nothing). ``est_pos`` (3,) m."""
    lo, hi = geofence(arena, limits)
    if not _FILTERS.handles(cmd):
        return None, f"refused: unknown command {type(cmd).__name__}"
    return _FILTERS[cmd](cmd, np.asarray(est_pos, float), lo, hi, limits)


# One filter per command type: (cmd, est_pos (3,) m, geofence lo, hi (3,) m, limits) ->
# (command or None, note).


def _refuse_rpm(cmd: RpmSetpoint, est_pos, lo, hi, limits: SafetyLimits):
    return None, "refused: rpm commands have no cflib path"


def _refuse_motor_cut(cmd, est_pos, lo, hi, limits: SafetyLimits):
    return None, f"refused: {type(cmd).__name__} (motor cut-off is the safety layer's)"


def _pass(cmd, est_pos, lo, hi, limits: SafetyLimits):
    return cmd, ""


def _filter_position(cmd: PositionSetpoint, est_pos, lo, hi, limits: SafetyLimits):
    p, c = _clip3((cmd.x, cmd.y, cmd.z), lo, hi)
    if c:
        return PositionSetpoint(*p, cmd.yaw), "position clipped to the geofence"
    return cmd, ""


def _filter_velocity(cmd: VelocitySetpoint, est_pos, lo, hi, limits: SafetyLimits):
    vmax, yr = limits.max_speed, limits.max_yaw_rate
    v = np.array([cmd.vx, cmd.vy, cmd.vz], float)
    notes = []
    outward = ((est_pos < lo) & (v < 0)) | ((est_pos > hi) & (v > 0))
    if outward.any():
        v[outward] = 0.0
        notes.append("outward velocity zeroed outside the geofence")
    vs, c = _scale(v, vmax)
    if c:
        notes.append(f"speed scaled to {vmax} m/s")
    rate = float(np.clip(cmd.yaw_rate, -yr, yr))
    if rate != cmd.yaw_rate:
        notes.append(f"yaw rate clipped to {yr:.3f} rad/s")
    return VelocitySetpoint(*vs, rate), "; ".join(notes)


def _filter_full_state(cmd: FullStateSetpoint, est_pos, lo, hi, limits: SafetyLimits):
    yr = limits.max_yaw_rate
    p, c1 = _clip3(cmd.pos, lo, hi)
    v, c2 = _scale(cmd.vel, limits.max_speed)
    a, c3 = _scale(cmd.acc, limits.max_acceleration)
    rates = [float(np.clip(r, -yr, yr)) for r in (cmd.roll_rate, cmd.pitch_rate, cmd.yaw_rate)]
    c4 = rates != [cmd.roll_rate, cmd.pitch_rate, cmd.yaw_rate]
    notes = [
        n
        for n, c in (
            ("position clipped", c1),
            ("velocity scaled", c2),
            ("acceleration scaled", c3),
            ("rates clipped", c4),
        )
        if c
    ]
    return FullStateSetpoint(p, v, a, cmd.yaw, *rates), "; ".join(notes)


def _filter_goto(cmd: GoTo, est_pos, lo, hi, limits: SafetyLimits):
    target = np.array([cmd.x, cmd.y, cmd.z], float)
    if cmd.relative:
        target = target + est_pos
    p, c = _clip3(target, lo, hi)
    dist = float(np.linalg.norm(np.asarray(p) - est_pos))
    duration = max(cmd.duration, goto_min_duration(dist, limits.max_speed, cmd.linear))
    stretched = duration > cmd.duration
    notes = [n for n, f in (("target clipped to the geofence", c),
                            (f"duration stretched to {duration:.2f} s", stretched),
                            ("made absolute", cmd.relative)) if f]  # fmt: skip
    out = replace(cmd, x=p[0], y=p[1], z=p[2], duration=duration, relative=False)
    return out, "; ".join(notes)


def _filter_vertical(cmd: Takeoff | Land, est_pos, lo, hi, limits: SafetyLimits):
    h = float(min(cmd.height, hi[2]))
    rise = abs(h - float(est_pos[2]))
    duration = max(cmd.duration, goto_min_duration(rise, limits.max_speed))
    notes = [n for n, f in (("height clipped to the geofence", h != cmd.height),
                            (f"duration stretched to {duration:.2f} s",
                             duration > cmd.duration)) if f]  # fmt: skip
    return replace(cmd, height=h, duration=duration), "; ".join(notes)


def _filter_upload(cmd: UploadTrajectory, est_pos, lo, hi, limits: SafetyLimits):
    vmax = limits.max_speed
    for piece in cmd.pieces:
        t = np.linspace(0.0, piece.duration, 11)
        c = np.asarray(piece.coeffs, float)
        pos = np.stack([np.polyval(c[k][::-1], t) for k in range(3)], axis=1)
        dc = c[:3, 1:] * np.arange(1, 8)
        vel = np.stack([np.polyval(dc[k][::-1], t) for k in range(3)], axis=1)
        if np.any(pos < lo - 1e-6) or np.any(pos > hi + 1e-6):
            return None, "refused: the trajectory leaves the geofence"
        if np.any(np.linalg.norm(vel, axis=1) > vmax + 1e-6):
            return None, f"refused: the trajectory exceeds {vmax} m/s"
    return cmd, ""


_FILTERS: Dispatch = Dispatch(
    "safety filter",
    {
        PositionSetpoint: _filter_position,
        VelocitySetpoint: _filter_velocity,
        FullStateSetpoint: _filter_full_state,
        GoTo: _filter_goto,
        Takeoff: _filter_vertical,
        Land: _filter_vertical,
        UploadTrajectory: _filter_upload,
        StartTrajectory: _pass,
        NotifyStop: _pass,
        StopSetpoint: _refuse_motor_cut,
        HighLevelStop: _refuse_motor_cut,
        RpmSetpoint: _refuse_rpm,
    },
)


@dataclass(frozen=True)
class Trip:
    """A check that failed: ``drone`` index, ``reason`` text, ``out_of_control``."""

    drone: int
    reason: str
    out_of_control: bool = False


class SafetyMonitor:
    """The per-sample checks of the module docstring over N drones."""

    def __init__(self, n: int, arena, limits: SafetyLimits) -> None:
        self.limits = limits
        self.lo = np.asarray(arena[0], float)
        self.hi = np.asarray(arena[1], float)
        self._outside = np.zeros(n, dtype=int)
        self._low_since = np.full(n, np.nan)

    def check(
        self,
        now: float,
        pos: np.ndarray,
        since_rx: np.ndarray,
        vbat: np.ndarray,
        link_lost: np.ndarray,
        crashed: np.ndarray,
        active: np.ndarray,
        latency: np.ndarray | None = None,
    ) -> list[Trip]:
        """Trips at backend time ``now`` s for the ``active`` drones: ``pos`` (N, 3) m,
        ``since_rx`` (N,) s since the last estimate, ``vbat`` (N,) V, ``link_lost``,
        ``crashed`` (N,) bool, ``latency`` (N,) s round trip (None: unknown)."""
        L = self.limits
        out = np.maximum(self.lo - pos, pos - self.hi).max(axis=1)  # m outside (<0 inside)
        self._outside = np.where(out > L.trip_margin, self._outside + 1, 0)
        low = vbat < L.min_vbat
        self._low_since = np.where(low, np.where(np.isnan(self._low_since), now,
                                                 self._low_since), np.nan)  # fmt: skip
        trips = []
        for i in np.flatnonzero(active):
            if link_lost[i]:
                trips.append(Trip(int(i), "link lost"))
            elif since_rx[i] > L.estimate_timeout:
                trips.append(Trip(int(i), f"no estimate for {since_rx[i]:.2f} s"))
            elif latency is not None and latency[i] > L.max_latency:
                trips.append(Trip(int(i), f"link latency {latency[i]:.3f} s > {L.max_latency} s"))
            elif crashed[i]:
                trips.append(Trip(int(i), "supervisor reports crashed or locked"))
            elif out[i] > L.out_of_control_margin and self._outside[i] >= L.trip_samples:
                trips.append(Trip(int(i), f"{out[i]:.2f} m outside the arena: out of control",
                                  True))  # fmt: skip
            elif self._outside[i] >= L.trip_samples:
                trips.append(Trip(int(i), f"left the geofence ({out[i]:.2f} m outside the arena)"))
            elif low[i] and now - self._low_since[i] >= L.low_battery_time:
                trips.append(Trip(int(i), f"low battery ({vbat[i]:.2f} V < {L.min_vbat} V)"))
        return trips
