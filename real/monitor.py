"""What the drones report, and the checks run on it during a flight.

:class:`Telemetry` starts the log blocks of every drone (``stateEstimate`` position and
velocity, quaternion, gyro, battery at 10 ms; supervisor state and Kalman variances at
100 ms) and keeps the latest values (thread-safe: cflib's threads write them). Times are
those of the flight's :class:`~real.clock.Clock`.

:class:`FleetMonitor` runs every ~10 ms of the control loop: it counts the estimates that
arrived (fewer than ``min_log_rate`` of the expected ones in a second is logged as a
degraded link, an event, not a trip) and runs :class:`real.safety.SafetyMonitor` on the
latest telemetry, the supervisor's crashed/locked bits included.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from cflib.crazyflie.log import LogConfig

from mapf_envs.vehicle import Estimate
from real.clock import Clock
from real.safety import SafetyLimits, SafetyMonitor, Trip

SAMPLE_PERIOD = 0.01
"""s between samples of the estimates (and safety checks) in the control loop"""

SUP_ARMED, SUP_FLYING, SUP_LOCKED, SUP_CRASHED = 1 << 1, 1 << 4, 1 << 6, 1 << 7
"""bits of the firmware's ``supervisor.info``"""


@dataclass(frozen=True)
class Snapshot:
    """The latest telemetry of N drones: ``pos`` (N, 3) m, ``vbat`` (N,) V, ``sup`` (N,)
    supervisor bits, ``since_rx`` (N,) s since the last estimate, ``link_lost`` (N,)
    bool, ``latency`` (N,) s round trip."""

    pos: np.ndarray
    vbat: np.ndarray
    sup: np.ndarray
    since_rx: np.ndarray
    link_lost: np.ndarray
    latency: np.ndarray

    @property
    def flying(self) -> np.ndarray:
        """(N,) bool: the supervisor reports flying."""
        return (self.sup & SUP_FLYING) != 0

    @property
    def crashed(self) -> np.ndarray:
        """(N,) bool: the supervisor reports crashed or locked."""
        return (self.sup & (SUP_CRASHED | SUP_LOCKED)) != 0


class Telemetry:
    """The latest logged values of ``n`` drones (module docstring)."""

    def __init__(self, n: int, clock: Clock,
                 on_event: Callable[[int | None, str, str], None]) -> None:  # fmt: skip
        self.n = n
        self.clock = clock
        self.on_event = on_event
        self.lock = threading.RLock()  # re-entrant: the second Ctrl-C handler reads it
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
        self.omega = np.zeros((n, 3))
        self.vbat = np.full(n, np.nan)
        self.sup = np.zeros(n, dtype=int)
        self.rx = np.full(n, -np.inf)
        """clock time (s) of each drone's last estimate"""
        self.kvar: list[deque] = [deque(maxlen=10) for _ in range(n)]
        self.link_lost = np.zeros(n, dtype=bool)
        self.latency = np.zeros(n)
        """s, cflib's 95th-percentile round trip"""
        self.pose_count = np.zeros(n, dtype=int)

    # ------------------------------------------------------------------ cflib side
    def start(self, cf_of: Callable[[int], object], timeout: float) -> None:
        """Start the log blocks of every drone (``cf_of(i)``: its cflib Crazyflie) and wait
        up to ``timeout`` s (of the clock) for the first estimate of each; RuntimeError
        naming the drones (by index) that sent none."""
        for i in range(self.n):
            cf = cf_of(i)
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
            cf.connection_lost.add_callback(lambda uri, msg, i=i: self._on_lost(i, msg))
            cf.link_statistics.latency_updated.add_callback(
                lambda ms, i=i: self.latency.__setitem__(i, ms / 1000.0)
            )
            for lc in (pose, att, sup):
                cf.log.add_config(lc)
                lc.start()
        deadline = self.clock.now() + timeout
        while self.clock.now() < deadline and not np.all(np.isfinite(self.rx)):
            self.clock.sleep(0.01)
        missing = np.flatnonzero(~np.isfinite(self.rx)).tolist()
        if missing:
            raise RuntimeError(f"no stateEstimate log data from drones {missing} within "
                               f"{timeout} s")  # fmt: skip

    def _on_pose(self, i: int, d: dict) -> None:
        with self.lock:
            self.pos[i] = (d["stateEstimate.x"], d["stateEstimate.y"], d["stateEstimate.z"])
            self.vel[i] = (d["stateEstimate.vx"], d["stateEstimate.vy"], d["stateEstimate.vz"])
            self.rx[i] = self.clock.now()
            self.pose_count[i] += 1

    def _on_att(self, i: int, d: dict) -> None:
        q = np.array([d[f"stateEstimate.q{c}"] for c in "xyzw"])
        nq = float(np.linalg.norm(q))
        with self.lock:
            if nq > 0.5:
                self.quat[i] = q / nq
            self.omega[i] = np.radians([d["gyro.x"], d["gyro.y"], d["gyro.z"]])
            self.vbat[i] = d["pm.vbat"]

    def _on_sup(self, i: int, d: dict) -> None:
        with self.lock:
            self.sup[i] = int(d["supervisor.info"])
            self.kvar[i].append((d["kalman.varPX"], d["kalman.varPY"], d["kalman.varPZ"]))

    def _on_lost(self, i: int, msg: str) -> None:
        self.link_lost[i] = True
        self.on_event(i, "link", f"connection lost: {msg.splitlines()[0] if msg else ''}")

    def restart(self) -> None:
        """A new episode: link-lost flags, latencies and estimate counters cleared."""
        with self.lock:
            self.link_lost[:] = False
            self.latency[:] = 0.0
            self.pose_count[:] = 0

    # ------------------------------------------------------------------ readers
    def estimate(self) -> Estimate:
        """A copy of the latest estimates (pos m, vel m/s, quat, body rates rad/s)."""
        with self.lock:
            return Estimate(self.pos.copy(), self.vel.copy(), self.quat.copy(),
                            self.omega.copy())  # fmt: skip

    def snapshot(self) -> Snapshot:
        """The latest values the checks need (copies)."""
        now = self.clock.now()
        with self.lock:
            return Snapshot(self.pos.copy(), self.vbat.copy(), self.sup.copy(), now - self.rx,
                            self.link_lost.copy(), self.latency.copy())  # fmt: skip

    def variances_settled(self) -> list[bool]:
        """Per drone: the last 10 Kalman position variances (100 ms apart) spread less than
        0.001 m^2."""
        with self.lock:
            return [len(h) == h.maxlen and float(np.ptp(np.array(h), axis=0).max()) < 1e-3
                    for h in self.kvar]  # fmt: skip

    def clear_variances(self) -> None:
        """Forget the variance history (after an estimator reset)."""
        with self.lock:
            for h in self.kvar:
                h.clear()

    def take_pose_counts(self) -> np.ndarray:
        """Estimates received per drone since the last call (the counters restart)."""
        with self.lock:
            counts = self.pose_count.copy()
            self.pose_count[:] = 0
        return counts


class FleetMonitor:
    """The per-sample checks of a flight (module docstring). ``on_event(drone, kind, text)``
    records what it notices; :meth:`check` returns the trips."""

    def __init__(self, n: int, arena, limits: SafetyLimits,
                 on_event: Callable[[int | None, str, str], None]) -> None:  # fmt: skip
        self.limits = limits
        self.on_event = on_event
        self.safety = SafetyMonitor(n, arena, limits)
        self.degraded = np.zeros(n, dtype=bool)
        self._rate_t0 = 0.0

    def restart(self, now: float) -> None:
        """A new episode at time ``now`` (s): degraded flags cleared, rate window restarted."""
        self.degraded[:] = False
        self._rate_t0 = now

    def check(self, now: float, snap: Snapshot, telemetry: Telemetry,
              active: np.ndarray) -> list[Trip]:  # fmt: skip
        """The trips at time ``now`` (s) for the ``active`` drones; logs a degraded link
        once per drone when fewer than ``min_log_rate`` of the 10 ms estimates arrived over
        the last second."""
        L = self.limits
        if now - self._rate_t0 >= 1.0:
            frac = telemetry.take_pose_counts() / ((now - self._rate_t0) / SAMPLE_PERIOD)
            self._rate_t0 = now
            for i in np.flatnonzero((frac < L.min_log_rate) & ~self.degraded & active):
                self.degraded[i] = True
                self.on_event(int(i), "link", f"degraded link: {100 * frac[i]:.0f} % of the "
                              "expected estimates arrived in the last second")  # fmt: skip
        vb = np.nan_to_num(snap.vbat, nan=9.9)
        return self.safety.check(now, snap.pos, snap.since_rx, vb, snap.link_lost, snap.crashed,
                                 active, snap.latency)  # fmt: skip
