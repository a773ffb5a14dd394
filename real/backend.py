"""The real fleet as a :class:`mapf_envs.backend.Backend`: cflib, wall clock, safety.

```python
backend = RealBackend(fleet_config, agents=["cf_0", "cf_1"])
backend.reset(floor_starts, hovering=False, seed=None)  # connect, check, arm (not take off)
backend.send({0: GoTo(...)}); t = backend.advance(0.02)  # waits for the next tick
backend.land_all("done"); backend.close()                 # land, then disconnect
```

``reset``: connect every drone (cflib ``Swarm`` of ``SyncCrazyflie`` with a TOC cache,
``open_link`` under ``radio.connect_timeout``), wait for the parameters, write the Loco
anchor positions if asked, start the log blocks (``stateEstimate`` position and velocity,
quaternion, gyro, battery at 10 ms; supervisor state at 100 ms), reset the Kalman filter
and wait until ``kalman.varPX/PY/PZ`` settle (spread of the last 10 samples at 100 ms <
0.001 m^2, ``radio.estimator_timeout``), check every battery >= ``min_vbat_takeoff`` and
every drone within ``start_tolerance`` of its start, set the group masks and arm. Any
failure raises RuntimeError naming the drones (after disconnecting).

``send`` passes each command through :func:`real.safety.filter_command` and the matching
cflib call (radians -> degrees for ``send_position_setpoint`` yaw and
``send_velocity_world_setpoint`` yaw rate, counter-clockwise positive; full-state body
rates are passed in rad/s: cflib packs value * 1000 and the firmware reads mrad/s). A
high-level command after streaming is preceded by ``send_notify_setpoint_stop``.

``advance(dt)`` waits on the wall clock until the next control tick, meanwhile every
~10 ms re-sending streamed setpoints older than ``stream_period``, sampling the estimates
into the flight recorder and running the :class:`real.safety.SafetyMonitor`. A trip
starts the fleet response and marks every drone aborted: ``status()`` then reports them
``crashed`` with ``crash_reason`` ``"abort: <agent>: <reason>"``, so the env terminates
them and the episode ends; later commands are dropped (logged as refused). Ctrl-C during
the flight (SIGINT, when the env runs in the main thread) does the same with reason
"Ctrl-C" instead of raising; a second Ctrl-C emergency-stops everyone and raises.

``time`` is wall-clock seconds since the first connection. ``estimate()`` is the latest
logged estimate; ``truth()`` returns it too (there is nothing better on hardware).
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from collections import deque
from types import SimpleNamespace

import numpy as np
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.swarm import Swarm
from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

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
from mapf_envs.vehicle import Capabilities, Estimate, FleetLimits, State
from real.fleet_config import FleetConfig
from real.flightlog import FlightRecorder
from real.safety import SafetyMonitor, filter_command

SAMPLE_PERIOD = 0.01
"""s between samples of the estimates (and safety checks) in the control loop"""
_SUP_FLYING, _SUP_LOCKED, _SUP_CRASHED, _SUP_ARMED = 1 << 4, 1 << 6, 1 << 7, 1 << 1


def call_with_timeout(fn, timeout: float, what: str):
    """Run ``fn()`` in a daemon thread; its result, or TimeoutError naming ``what``."""
    box: dict = {}

    def run() -> None:
        try:
            box["value"] = fn()
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller
            box["error"] = e

    th = threading.Thread(target=run, name=f"cflib:{what}", daemon=True)
    th.start()
    th.join(timeout)
    if th.is_alive():
        raise TimeoutError(f"{what}: no answer within {timeout} s")
    if "error" in box:
        raise box["error"]
    return box.get("value")


class _Prebuilt:
    """A cflib Swarm factory handing out SyncCrazyflie objects we keep references to."""

    def __init__(self, scfs: dict) -> None:
        self.scfs = scfs

    def construct(self, uri):
        return self.scfs[uri]


class RealBackend:
    """N Crazyflies over cflib (module docstring); drone i flies ``agents[i]``."""

    def __init__(self, fleet: FleetConfig, agents: list[str]) -> None:
        self.config = fleet
        self.agents = list(agents)
        self.drones = [fleet.drone_for(a) for a in self.agents]
        self.uris = [d.uri for d in self.drones]
        self.n = len(self.agents)
        self.safety = fleet.safety
        self.arena = fleet.arena
        self.capabilities = Capabilities(
            limits=FleetLimits(max_speed=fleet.safety.max_speed,
                               max_yaw_rate=fleet.safety.max_yaw_rate,
                               max_acceleration=fleet.safety.max_acceleration),
            rpm_control=False, ground_truth=False, hovering_start=False, wall_clock=True,
        )  # fmt: skip
        self.limits = self.capabilities.limits
        self.max_rpm = self.capabilities.max_rpm
        self.recorder = FlightRecorder(self.agents, self.uris)
        self._lock = threading.Lock()
        n = self.n
        self._pos = np.zeros((n, 3))
        self._vel = np.zeros((n, 3))
        self._quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        self._omega = np.zeros((n, 3))
        self._vbat = np.full(n, np.nan)
        self._sup = np.zeros(n, dtype=int)
        self._rx = np.full(n, -np.inf)  # monotonic time of the last estimate
        self._kvar: list[deque] = [deque(maxlen=10) for _ in range(n)]
        self._link_lost = np.zeros(n, dtype=bool)
        self._latency = np.zeros(n)  # s, cflib's p95 round trip
        self._pose_count = np.zeros(n, dtype=int)
        self._rate_t0 = 0.0
        self._degraded = np.zeros(n, dtype=bool)
        self._aborted = np.zeros(n, dtype=bool)
        self._abort_reason = [""] * n
        self._abort_time = np.full(n, np.nan)
        self._mode = ["idle"] * n  # idle | hl | stream
        self._stream: list = [None] * n
        self._stream_at = np.zeros(n)
        self._landing = np.zeros(n, dtype=bool)
        self._land_eta = np.full(n, np.inf)  # monotonic time a landing should be over
        self._scfs: dict = {}
        self._swarm: Swarm | None = None
        self._origin: float | None = None
        self._tick = 0.0
        self._last_sample = -np.inf
        self._monitor = SafetyMonitor(n, self.arena, self.safety)
        self._interrupts = 0
        self._old_sigint = None
        self._closed = False

    # ------------------------------------------------------------------ clock
    @property
    def time(self) -> float:
        """s of wall clock since the first connection."""
        return 0.0 if self._origin is None else time.monotonic() - self._origin

    def _event(self, drone: int | None, kind: str, text: str) -> None:
        self.recorder.event(self.time, drone, kind, text)

    # ------------------------------------------------------------------ connection
    def _cf(self, i: int) -> Crazyflie:
        return self._scfs[self.uris[i]].cf

    def _connect(self) -> None:
        import cflib.crtp

        cflib.crtp.init_drivers()
        import real.simlink

        real.simlink.register()
        cache = os.path.expanduser(self.config.radio.cache_dir)
        os.makedirs(cache, exist_ok=True)
        self._scfs = {u: SyncCrazyflie(u, cf=Crazyflie(rw_cache=cache)) for u in self.uris}
        swarm = Swarm(self.uris, factory=_Prebuilt(self._scfs))
        timeout = self.config.radio.connect_timeout
        try:
            call_with_timeout(swarm.open_links, timeout, f"connecting to {self.uris}")
        except Exception as e:
            self._force_close()
            raise RuntimeError(f"could not connect to the fleet: {e}") from e
        self._swarm = swarm
        self._origin = time.monotonic()
        self._event(None, "connect", f"connected to {self.uris}")
        for i in range(self.n):
            cf = self._cf(i)
            cf.connection_lost.add_callback(lambda uri, msg, i=i: self._on_link_lost(i, msg))
            cf.link_statistics.latency_updated.add_callback(
                lambda ms, i=i: self._latency.__setitem__(i, ms / 1000.0)
            )
        for i in range(self.n):
            scf = self._scfs[self.uris[i]]
            call_with_timeout(scf.wait_for_params, timeout, f"{self.uris[i]}: parameters")
        self._start_logs()

    def _on_link_lost(self, i: int, msg: str) -> None:
        self._link_lost[i] = True
        self._event(i, "link", f"connection lost: {msg.splitlines()[0] if msg else ''}")

    def _start_logs(self) -> None:
        for i in range(self.n):
            cf = self._cf(i)
            pose = LogConfig(name="pose", period_in_ms=10)
            for v in ("x", "y", "z", "vx", "vy", "vz"):
                pose.add_variable(f"stateEstimate.{v}", "float")
            att = LogConfig(name="att", period_in_ms=10)
            for v in ("qx", "qy", "qz", "qw"):
                att.add_variable(f"stateEstimate.{v}", "float")
            for v in ("x", "y", "z"):
                att.add_variable(f"gyro.{v}", "FP16")
            att.add_variable("pm.vbat", "FP16")
            sup = LogConfig(name="sup", period_in_ms=100)
            sup.add_variable("supervisor.info", "uint16_t")
            for v in ("varPX", "varPY", "varPZ"):
                sup.add_variable(f"kalman.{v}", "float")
            pose.data_received_cb.add_callback(lambda ts, d, lc, i=i: self._on_pose(i, d))
            att.data_received_cb.add_callback(lambda ts, d, lc, i=i: self._on_att(i, d))
            sup.data_received_cb.add_callback(lambda ts, d, lc, i=i: self._on_sup(i, d))
            for lc in (pose, att, sup):
                cf.log.add_config(lc)
                lc.start()
        deadline = time.monotonic() + self.config.radio.command_timeout
        while time.monotonic() < deadline and not np.all(np.isfinite(self._rx)):
            time.sleep(0.01)
        missing = [self.agents[i] for i in np.flatnonzero(~np.isfinite(self._rx))]
        if missing:
            raise RuntimeError(f"no stateEstimate log data from {missing} within "
                               f"{self.config.radio.command_timeout} s")  # fmt: skip

    def _on_pose(self, i: int, d: dict) -> None:
        with self._lock:
            self._pos[i] = (d["stateEstimate.x"], d["stateEstimate.y"], d["stateEstimate.z"])
            self._vel[i] = (d["stateEstimate.vx"], d["stateEstimate.vy"], d["stateEstimate.vz"])
            self._rx[i] = time.monotonic()
            self._pose_count[i] += 1

    def _on_att(self, i: int, d: dict) -> None:
        q = np.array([d[f"stateEstimate.q{c}"] for c in "xyzw"])
        nq = float(np.linalg.norm(q))
        with self._lock:
            if nq > 0.5:
                self._quat[i] = q / nq
            self._omega[i] = np.radians([d["gyro.x"], d["gyro.y"], d["gyro.z"]])
            self._vbat[i] = d["pm.vbat"]

    def _on_sup(self, i: int, d: dict) -> None:
        with self._lock:
            self._sup[i] = int(d["supervisor.info"])
            self._kvar[i].append((d["kalman.varPX"], d["kalman.varPY"], d["kalman.varPZ"]))

    def _reset_estimators(self) -> None:
        for i in range(self.n):
            self._cf(i).param.set_value("kalman.resetEstimation", "1")
        time.sleep(0.1)
        for i in range(self.n):
            self._cf(i).param.set_value("kalman.resetEstimation", "0")
            self._kvar[i].clear()
        t_end = time.monotonic() + self.config.radio.estimator_timeout
        while True:
            with self._lock:
                ok = [len(h) == h.maxlen and float(np.ptp(np.array(h), axis=0).max()) < 1e-3
                      for h in self._kvar]  # fmt: skip
            if all(ok):
                self._event(None, "estimator", "Kalman variances settled")
                return
            if time.monotonic() > t_end:
                bad = [a for a, o in zip(self.agents, ok) if not o]
                raise RuntimeError(f"estimator of {bad} did not settle within "
                                   f"{self.config.radio.estimator_timeout} s")  # fmt: skip
            time.sleep(0.05)

    def _write_anchors(self) -> None:
        from cflib.localization import LoPoAnchor

        anchor = LoPoAnchor(self._cf(0))
        for _ in range(3):  # LPP short packets are not acknowledged: repeat
            for k, p in enumerate(self.config.anchors):
                anchor.set_position(k, p)
            time.sleep(0.05)
        self._event(None, "info", f"wrote {len(self.config.anchors)} anchor positions")

    # ------------------------------------------------------------------ Backend
    def reset(self, starts: np.ndarray, hovering: bool, seed: int | None) -> None:
        """Connect (first time), check and arm; the drones stay on the floor."""
        if hovering:
            raise ValueError("real drones start on the floor: use start='floor'")
        if self._closed:
            raise RuntimeError("RealBackend is closed")
        starts = np.asarray(starts, dtype=float)
        try:
            if self._swarm is None:
                self._connect()
            else:
                self.land_all("new episode")
            self._aborted[:] = False
            self._abort_reason = [""] * self.n
            self._abort_time[:] = np.nan
            self._link_lost[:] = False
            self._degraded[:] = False
            self._latency[:] = 0.0
            if self.config.write_anchors:
                self._write_anchors()
            self._reset_estimators()
            with self._lock:
                vbat, pos = self._vbat.copy(), self._pos.copy()
            low = [f"{a} ({v:.2f} V)" for a, v in zip(self.agents, vbat)
                   if not v >= self.safety.min_vbat_takeoff]  # fmt: skip
            if low:
                raise RuntimeError(f"battery below {self.safety.min_vbat_takeoff} V: {low}")
            off = np.linalg.norm(pos[:, :2] - starts[:, :2], axis=1)
            far = [f"{a} ({d:.2f} m)" for a, d in zip(self.agents, off)
                   if d > self.safety.start_tolerance]  # fmt: skip
            if far:
                raise RuntimeError(f"drones not at their starts (> {self.safety.start_tolerance}"
                                   f" m in x, y): {far}")  # fmt: skip
            for i, d in enumerate(self.drones):
                cf = self._cf(i)
                cf.high_level_commander.set_group_mask(0 if d.group == 0 else 1 << (d.group - 1))
                cf.supervisor.send_arming_request(True)
            self._wait(lambda: np.all(self._sup & _SUP_ARMED), self.config.radio.command_timeout,
                       "arming")  # fmt: skip
            self._event(None, "arm", "all drones armed")
        except BaseException:
            self.close()
            raise
        self._mode = ["idle"] * self.n
        self._stream = [None] * self.n
        self._landing[:] = False
        self._tick = self.time
        self._rate_t0 = self._tick
        with self._lock:
            self._pose_count[:] = 0
        self._install_sigint()

    def _wait(self, cond, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise RuntimeError(f"{what}: not done within {timeout} s")
            time.sleep(0.02)

    def send(self, commands: dict) -> None:
        """Backend send: filter each command through the safety limits and send it by cflib; aborted
        drones' and refused commands are logged and dropped."""
        for i, cmd in commands.items():
            if self._aborted[i]:
                self._event(i, "refused", f"{type(cmd).__name__} dropped: {self._abort_reason[i]}")
                continue
            with self._lock:
                est = self._pos[i].copy()
            out, note = filter_command(cmd, est, self.arena, self.safety)
            if out is None:
                self._event(i, "refused", f"{cmd!r}: {note}")
                continue
            if note:
                self._event(i, "clipped", f"{type(cmd).__name__}: {note}")
            self._dispatch(i, out)

    def _dispatch(self, i: int, cmd) -> None:
        """The cflib call of one (already filtered) command (``_CFLIB``), then recorded."""
        if isinstance(cmd, HIGH_LEVEL) and self._mode[i] == "stream":
            self._cf(i).commander.send_notify_setpoint_stop()
        _CFLIB[cmd](self, i, cmd)
        self.recorder.command(self.time, i, cmd)

    def _takeoff(self, i: int, cmd: Takeoff) -> None:
        self._cf(i).high_level_commander.takeoff(cmd.height, cmd.duration, cmd.group_mask,
                                                 yaw=cmd.yaw)  # fmt: skip
        self._high_level_mode(i)

    def _land_command(self, i: int, cmd: Land) -> None:
        self._cf(i).high_level_commander.land(cmd.height, cmd.duration, cmd.group_mask,
                                              yaw=cmd.yaw)  # fmt: skip
        self._high_level_mode(i)

    def _go_to(self, i: int, cmd: GoTo) -> None:
        hl = self._cf(i).high_level_commander
        hl.go_to(cmd.x, cmd.y, cmd.z, cmd.yaw, cmd.duration, cmd.relative, cmd.linear,
                 cmd.group_mask)  # fmt: skip
        self._high_level_mode(i)

    def _hl_stop(self, i: int, cmd: HighLevelStop) -> None:
        self._cf(i).high_level_commander.stop(cmd.group_mask)
        self._high_level_mode(i)

    def _start_trajectory(self, i: int, cmd: StartTrajectory) -> None:
        self._cf(i).high_level_commander.start_trajectory(
            cmd.trajectory_id, cmd.time_scale, cmd.relative, False, cmd.reversed, cmd.group_mask
        )
        self._high_level_mode(i)

    def _high_level_mode(self, i: int) -> None:
        self._mode[i] = "hl"
        self._stream[i] = None

    def _notify_stop(self, i: int, cmd: NotifyStop) -> None:
        self._cf(i).commander.send_notify_setpoint_stop(cmd.remain_valid_ms)
        self._mode[i] = "hl"

    def _stream_setpoint(self, i: int, cmd) -> None:
        self._stream_call(i, cmd)
        self._stream[i] = cmd
        self._stream_at[i] = self.time
        self._mode[i] = "stream"

    def _stop_setpoint(self, i: int, cmd: StopSetpoint) -> None:
        self._cf(i).commander.send_stop_setpoint()
        self._mode[i] = "idle"

    def _rpm(self, i: int, cmd: RpmSetpoint) -> None:
        raise ValueError("RpmSetpoint has no cflib path (the safety filter refuses it)")

    def _stream_call(self, i: int, cmd) -> None:
        _STREAM_CALLS[type(cmd)](self._cf(i).commander, cmd)

    def _upload(self, i: int, cmd: UploadTrajectory) -> None:
        from cflib.crazyflie.mem import MemoryElement, Poly4D

        cf = self._cf(i)
        mems = cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        if not mems:
            raise RuntimeError(f"{self.agents[i]}: no trajectory memory")
        mem = mems[0]
        mem.trajectory = [
            Poly4D(p.duration, *(Poly4D.Poly(list(p.coeffs[k])) for k in range(4)))
            for p in cmd.pieces
        ]
        ok = call_with_timeout(mem.write_data_sync, self.config.radio.command_timeout,
                               f"{self.agents[i]}: trajectory upload")  # fmt: skip
        if not ok:
            raise RuntimeError(f"{self.agents[i]}: trajectory upload failed")
        cf.high_level_commander.define_trajectory(cmd.trajectory_id, 0, len(cmd.pieces))

    def set_rpm(self, rpm: dict) -> None:
        """Backend set_rpm: refused (logged) for every drone; cflib has no rpm path."""
        for i in rpm:
            self._event(i, "refused", "rpm commands have no cflib path")

    def advance(self, dt: float) -> float:
        """Wait until the next control tick (``dt`` s after the last), serving the link."""
        target = self._tick + dt
        try:
            while True:
                now = self.time
                if now >= target:
                    break
                self._service(now)
                time.sleep(min(SAMPLE_PERIOD, target - now))
            self._service(self.time)
        except KeyboardInterrupt:
            self.abort("Ctrl-C")
        if self._interrupts:
            self._interrupts_seen()
        now = self.time
        self._tick = target if now - target < dt else now  # do not accumulate lateness
        return now

    def _service(self, now: float) -> None:
        L = self.safety
        for i in range(self.n):
            s = self._stream[i]
            due = now - self._stream_at[i] >= L.stream_period
            if s is not None and not self._aborted[i] and due:
                self._stream_call(i, s)
                self._stream_at[i] = now
        if now - self._last_sample < SAMPLE_PERIOD * 0.999:
            return
        self._last_sample = now
        mono = time.monotonic()
        with self._lock:
            pos, vbat, sup, rx = self._pos.copy(), self._vbat.copy(), self._sup.copy(), self._rx
            since = mono - rx
        self.recorder.sample(now, pos, vbat)
        if now - self._rate_t0 >= 1.0:
            with self._lock:
                counts, self._pose_count[:] = self._pose_count.copy(), 0
            frac = counts / ((now - self._rate_t0) / SAMPLE_PERIOD)
            self._rate_t0 = now
            for i in np.flatnonzero((frac < L.min_log_rate) & ~self._degraded & ~self._aborted):
                self._degraded[i] = True
                self._event(int(i), "link", f"degraded link: {100 * frac[i]:.0f} % of the "
                            "expected estimates arrived in the last second")  # fmt: skip
        crashed = (sup & (_SUP_CRASHED | _SUP_LOCKED)) != 0
        vb = np.nan_to_num(vbat, nan=9.9)
        trips = self._monitor.check(now, pos, since, vb, self._link_lost, crashed,
                                    ~self._aborted, self._latency)  # fmt: skip
        for trip in trips[:1]:  # one trip lands everyone
            self._event(trip.drone, "safety", trip.reason)
            if trip.out_of_control:
                self._emergency_stop(trip.drone, trip.reason)
            self.abort(f"{self.agents[trip.drone]}: {trip.reason}")

    # ------------------------------------------------------------------ responses
    def abort(self, reason: str) -> None:
        """The fleet response (``safety.response``) for every drone not yet aborted."""
        todo = np.flatnonzero(~self._aborted)
        if len(todo) == 0:
            return
        self._event(None, "safety", f"fleet response '{self.safety.response}': {reason}")
        for i in todo:
            self._aborted[i] = True
            self._abort_reason[i] = f"abort: {reason}"
            self._abort_time[i] = self.time
            if self.safety.response == "stop":
                self._emergency_stop(int(i), reason)
            else:
                self._land(int(i))

    def _emergency_stop(self, i: int, reason: str) -> None:
        if not self._link_lost[i]:
            self._cf(i).supervisor.send_emergency_stop()
        self._stream[i] = None
        self._landing[i] = True
        self._event(i, "safety", f"emergency stop ({reason})")

    def _land(self, i: int) -> None:
        if self._landing[i]:
            return
        self._landing[i] = True
        self._stream[i] = None
        if self._link_lost[i]:
            self._event(i, "land", "cannot land: link lost (the firmware's watchdog and "
                        "the last high-level command decide)")  # fmt: skip
            return
        with self._lock:
            z = float(self._pos[i, 2])
        if self._mode[i] == "stream":
            self._cf(i).commander.send_notify_setpoint_stop()
        duration = max(1.0, z / self.safety.land_speed)
        self._cf(i).high_level_commander.land(0.0, duration)
        self._land_eta[i] = time.monotonic() + duration + 0.5
        self._mode[i] = "hl"
        self._event(i, "land", f"landing from {z:.2f} m")

    def land_all(self, reason: str = "end of flight") -> bool:
        """Land every flying drone and wait (``land_timeout``); drones still flying then
        are emergency-stopped. True when all are down or stopped."""
        if self._swarm is None:
            return True
        with self._lock:
            flying = (self._sup & _SUP_FLYING) != 0
        if not flying.any() and all(m == "idle" for m in self._mode):
            return True
        for i in range(self.n):
            if (flying[i] or self._mode[i] != "idle") and not self._landing[i]:
                self._land(i)
        if flying.any() or self._landing.any():
            self._event(None, "land", f"landing everyone ({reason})")

        def down() -> bool:
            # a drone whose log stream stopped cannot be watched: its landing is taken
            # as done when its duration is over (the firmware flies it on its own)
            mono = time.monotonic()
            with self._lock:
                f = (self._sup & _SUP_FLYING) != 0
                blind = (mono - self._rx > self.safety.estimate_timeout) & (mono > self._land_eta)
            return not np.any(f & ~self._link_lost & ~blind)

        end = time.monotonic() + self.safety.land_timeout
        while not down() and time.monotonic() < end:
            self._service(self.time)
            time.sleep(SAMPLE_PERIOD)
        # the supervisor bit is logged at 10 Hz: give it one more period
        time.sleep(0.12)
        mono = time.monotonic()
        with self._lock:
            seen = mono - self._rx <= self.safety.estimate_timeout
            still = np.flatnonzero(((self._sup & _SUP_FLYING) != 0) & ~self._link_lost & seen)
        for i in still:
            self._emergency_stop(int(i), f"still flying {self.safety.land_timeout} s after land")
        self._landing[:] = False
        self._land_eta[:] = np.inf
        self._mode = ["idle"] * self.n
        self._stream = [None] * self.n
        if len(still) == 0:
            self._event(None, "land", "all drones down")
        return len(still) == 0

    # ------------------------------------------------------------------ SIGINT
    def _install_sigint(self) -> None:
        if threading.current_thread() is not threading.main_thread() or self._old_sigint:
            return

        def handler(signum, frame) -> None:
            self._interrupts += 1
            if self._interrupts >= 2:
                for i in range(self.n):
                    self._emergency_stop(i, "second Ctrl-C")
                raise KeyboardInterrupt

        self._old_sigint = signal.signal(signal.SIGINT, handler)

    def _interrupts_seen(self) -> None:
        if not self._aborted.all():
            self._event(None, "safety", "Ctrl-C")
            self.abort("Ctrl-C")

    def _restore_sigint(self) -> None:
        if self._old_sigint is not None and threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGINT, self._old_sigint)
        self._old_sigint = None

    # ------------------------------------------------------------------ state
    def estimate(self) -> Estimate:
        """Backend estimate: a copy of the latest logged estimates (pos m, vel m/s, quat, body rates
        rad/s)."""
        with self._lock:
            return Estimate(self._pos.copy(), self._vel.copy(), self._quat.copy(),
                            self._omega.copy())  # fmt: skip

    def truth(self) -> State:
        """Backend truth: the estimate as a State (hardware has no ground truth)."""
        e = self.estimate()
        return State(e.pos, e.vel, e.quat, e.omega)

    def status(self) -> SimpleNamespace:
        """``crashed`` (aborted, or the supervisor reports crashed/locked) and
        ``crash_reason``; also ``flying``, ``vbat`` (V), ``link_lost``, ``crash_time``."""
        with self._lock:
            sup, vbat = self._sup.copy(), self._vbat.copy()
        crashed_fw = (sup & (_SUP_CRASHED | _SUP_LOCKED)) != 0
        reason = tuple(
            r if a else ("firmware: crashed or locked" if c else "")
            for r, a, c in zip(self._abort_reason, self._aborted, crashed_fw)
        )
        return SimpleNamespace(
            crashed=self._aborted | crashed_fw, crash_reason=reason,
            crash_time=self._abort_time.copy(), flying=(sup & _SUP_FLYING) != 0, vbat=vbat,
            link_lost=self._link_lost.copy(), motors_on=(sup & _SUP_FLYING) != 0,
        )  # fmt: skip

    def close(self) -> None:
        """Land everyone still flying, then disconnect (idempotent)."""
        if self._closed:
            return
        try:
            if self._swarm is not None:
                self.land_all("close")
                for i in range(self.n):
                    if not self._link_lost[i]:
                        self._cf(i).supervisor.send_arming_request(False)
        finally:
            self._closed = True
            self._restore_sigint()
            self._force_close()

    def _force_close(self) -> None:
        scfs, self._swarm = self._scfs, None
        self._scfs = {}

        def close_one(uri, scf) -> None:
            try:
                call_with_timeout(scf.close_link, self.config.radio.command_timeout,
                                  f"{uri}: close")  # fmt: skip
            except Exception as e:  # noqa: BLE001 - closing must go on
                self._event(None, "link", f"{uri}: close failed: {e}")

        threads = [threading.Thread(target=close_one, args=kv, daemon=True) for kv in scfs.items()]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        if scfs:
            self._event(None, "connect", "disconnected")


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

#: command type -> the RealBackend method that makes its cflib call
_CFLIB: Dispatch = Dispatch(
    "RealBackend",
    {
        Takeoff: RealBackend._takeoff,
        Land: RealBackend._land_command,
        GoTo: RealBackend._go_to,
        HighLevelStop: RealBackend._hl_stop,
        StartTrajectory: RealBackend._start_trajectory,
        UploadTrajectory: RealBackend._upload,
        NotifyStop: RealBackend._notify_stop,
        **group(tuple(_STREAM_CALLS), RealBackend._stream_setpoint),
        StopSetpoint: RealBackend._stop_setpoint,
        RpmSetpoint: RealBackend._rpm,
    },
)
