"""Commands to cflib calls, and the keep-alive of streamed setpoints.

:class:`CommandDispatch` makes the cflib call of each command (already through the safety
filter), from one table (:data:`CFLIB_CALLS`, a :class:`mapf_envs.commands.Dispatch`), and
tracks each drone's command mode (``idle``, ``hl`` high level, ``stream``):

| command            | cflib call                                                      |
|--------------------|-----------------------------------------------------------------|
| Takeoff, Land      | ``high_level_commander.takeoff/land(height, duration, mask,     |
|                    | yaw=...)``                                                       |
| GoTo               | ``high_level_commander.go_to(x, y, z, yaw, duration, relative,  |
|                    | linear, mask)``                                                  |
| HighLevelStop      | ``high_level_commander.stop(mask)``                             |
| StartTrajectory    | ``high_level_commander.start_trajectory(...)``                  |
| UploadTrajectory   | trajectory memory write (``Poly4D``) + ``define_trajectory``    |
| PositionSetpoint   | ``commander.send_position_setpoint(x, y, z, degrees(yaw))``     |
| VelocitySetpoint   | ``commander.send_velocity_world_setpoint(vx, vy, vz,            |
|                    | degrees(yaw_rate))`` (counter-clockwise positive)               |
| FullStateSetpoint  | ``commander.send_full_state_setpoint(pos, vel, acc, q, rates)`` |
|                    | (body rates in rad/s: cflib packs value * 1000, the firmware    |
|                    | reads mrad/s)                                                   |
| NotifyStop         | ``commander.send_notify_setpoint_stop(remain_valid_ms)``        |
| StopSetpoint       | ``commander.send_stop_setpoint()``                              |
| RpmSetpoint        | none (refused before: cflib has no rotor-speed path)            |

A high-level command after streaming is preceded by ``send_notify_setpoint_stop`` (the
firmware gives the high-level commander its priority back). :class:`KeepAlive` re-sends
the last streamed setpoint of every drone older than ``stream_period`` s (the firmware's
watchdog levels a drone out after 0.5 s without setpoints); a high-level command,
``NotifyStop`` or ``StopSetpoint`` ends the stream.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from mapf_envs.commands import (
    HIGH_LEVEL,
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
    group,
)
from real.link import call_with_timeout

MODES = ("idle", "hl", "stream")


class CommandDispatch:
    """The cflib calls of N drones (module docstring). ``cf_of(i)``: drone i's cflib
    Crazyflie; ``now()``: the flight's time (s); ``upload_timeout`` s for a trajectory
    memory write; ``agents`` name the drones in errors."""

    def __init__(self, agents: list[str], cf_of: Callable[[int], object],
                 now: Callable[[], float], upload_timeout: float) -> None:  # fmt: skip
        n = len(agents)
        self.agents = list(agents)
        self.cf_of = cf_of
        self.now = now
        self.upload_timeout = upload_timeout
        self.mode = ["idle"] * n
        self.stream: list = [None] * n
        """the last streamed setpoint of each drone (None: not streaming)"""
        self.stream_at = np.zeros(n)
        """s, when it was last sent"""

    def reset(self) -> None:
        """Every drone idle, no stream."""
        n = len(self.agents)
        self.mode = ["idle"] * n
        self.stream = [None] * n

    def send(self, i: int, cmd) -> None:
        """The cflib call of ``cmd`` for drone ``i`` (module docstring)."""
        if isinstance(cmd, HIGH_LEVEL) and self.mode[i] == "stream":
            self.cf_of(i).commander.send_notify_setpoint_stop()
        CFLIB_CALLS[cmd](self, i, cmd)

    def resend(self, i: int) -> None:
        """Send drone ``i``'s last streamed setpoint again (nothing when not streaming)."""
        s = self.stream[i]
        if s is not None:
            _STREAM_CALLS[type(s)](self.cf_of(i).commander, s)
            self.stream_at[i] = self.now()

    def end_stream(self, i: int, mode: str) -> None:
        """Drone ``i`` stops streaming and is in ``mode`` (one of MODES) now."""
        self.mode[i] = mode
        self.stream[i] = None

    # ------------------------------------------------------------------ the calls
    def _takeoff(self, i: int, cmd: Takeoff) -> None:
        self.cf_of(i).high_level_commander.takeoff(cmd.height, cmd.duration, cmd.group_mask,
                                                   yaw=cmd.yaw)  # fmt: skip
        self.end_stream(i, "hl")

    def _land(self, i: int, cmd: Land) -> None:
        self.cf_of(i).high_level_commander.land(cmd.height, cmd.duration, cmd.group_mask,
                                                yaw=cmd.yaw)  # fmt: skip
        self.end_stream(i, "hl")

    def _go_to(self, i: int, cmd: GoTo) -> None:
        hl = self.cf_of(i).high_level_commander
        hl.go_to(cmd.x, cmd.y, cmd.z, cmd.yaw, cmd.duration, cmd.relative, cmd.linear,
                 cmd.group_mask)  # fmt: skip
        self.end_stream(i, "hl")

    def _hl_stop(self, i: int, cmd: HighLevelStop) -> None:
        self.cf_of(i).high_level_commander.stop(cmd.group_mask)
        self.end_stream(i, "hl")

    def _start_trajectory(self, i: int, cmd: StartTrajectory) -> None:
        self.cf_of(i).high_level_commander.start_trajectory(
            cmd.trajectory_id, cmd.time_scale, cmd.relative, False, cmd.reversed, cmd.group_mask
        )
        self.end_stream(i, "hl")

    def _upload(self, i: int, cmd: UploadTrajectory) -> None:
        from cflib.crazyflie.mem import MemoryElement, Poly4D

        cf = self.cf_of(i)
        mems = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        if not mems:
            raise RuntimeError(f"{self.agents[i]}: no trajectory memory")
        mem = mems[0]
        mem.trajectory = [
            Poly4D(p.duration, *(Poly4D.Poly(list(p.coeffs[k])) for k in range(4)))
            for p in cmd.pieces
        ]
        ok = call_with_timeout(mem.write_data_sync, self.upload_timeout,
                               f"{self.agents[i]}: trajectory upload")  # fmt: skip
        if not ok:
            raise RuntimeError(f"{self.agents[i]}: trajectory upload failed")
        cf.high_level_commander.define_trajectory(cmd.trajectory_id, 0, len(cmd.pieces))

    def _notify_stop(self, i: int, cmd: NotifyStop) -> None:
        self.cf_of(i).commander.send_notify_setpoint_stop(cmd.remain_valid_ms)
        self.end_stream(i, "hl")

    def _stream(self, i: int, cmd) -> None:
        _STREAM_CALLS[type(cmd)](self.cf_of(i).commander, cmd)
        self.stream[i] = cmd
        self.stream_at[i] = self.now()
        self.mode[i] = "stream"

    def _stop(self, i: int, cmd: StopSetpoint) -> None:
        self.cf_of(i).commander.send_stop_setpoint()
        self.end_stream(i, "idle")

    def _rpm(self, i: int, cmd: RpmSetpoint) -> None:
        raise ValueError(f"{self.agents[i]}: RpmSetpoint has no cflib path")


class KeepAlive:
    """Re-sends streamed setpoints older than ``period`` s (module docstring)."""

    def __init__(self, dispatch: CommandDispatch, period: float) -> None:
        self.dispatch = dispatch
        self.period = period

    def service(self, now: float, active: np.ndarray) -> None:
        """At time ``now`` (s): re-send every ``active`` drone's stream that is due."""
        d = self.dispatch
        for i, s in enumerate(d.stream):
            if s is not None and active[i] and now - d.stream_at[i] >= self.period:
                d.resend(i)


def _send_position(com, cmd: PositionSetpoint) -> None:
    com.send_position_setpoint(cmd.x, cmd.y, cmd.z, math.degrees(cmd.yaw))


def _send_velocity(com, cmd: VelocitySetpoint) -> None:
    com.send_velocity_world_setpoint(cmd.vx, cmd.vy, cmd.vz, math.degrees(cmd.yaw_rate))


def _send_full_state(com, cmd: FullStateSetpoint) -> None:
    q = (0.0, 0.0, math.sin(cmd.yaw / 2), math.cos(cmd.yaw / 2))
    com.send_full_state_setpoint(cmd.pos, cmd.vel, cmd.acc, q, cmd.roll_rate, cmd.pitch_rate,
                                 cmd.yaw_rate)  # fmt: skip


#: streamed setpoint type -> its cflib commander call (sent again by the keep-alive)
_STREAM_CALLS = {
    PositionSetpoint: _send_position,
    VelocitySetpoint: _send_velocity,
    FullStateSetpoint: _send_full_state,
}

CFLIB_CALLS: Dispatch = Dispatch(
    "cflib dispatch",
    {
        Takeoff: CommandDispatch._takeoff,
        Land: CommandDispatch._land,
        GoTo: CommandDispatch._go_to,
        HighLevelStop: CommandDispatch._hl_stop,
        StartTrajectory: CommandDispatch._start_trajectory,
        UploadTrajectory: CommandDispatch._upload,
        NotifyStop: CommandDispatch._notify_stop,
        **group(tuple(_STREAM_CALLS), CommandDispatch._stream),
        StopSetpoint: CommandDispatch._stop,
        RpmSetpoint: CommandDispatch._rpm,
    },
)
"""command type -> the :class:`CommandDispatch` method that makes its cflib call"""
