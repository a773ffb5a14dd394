"""The onboard estimator of N drones x B worlds: IMU predict + one positioning system.

:class:`Estimator` replays, per 1 ms kalman task tick, what ``estimator_kalman.c`` does:
``kalmanCorePredict`` every 10 ms with the IMU averaged over the window
(:mod:`.imu`), ``kalmanCoreAddProcessNoise`` every tick, the queued measurements of the
chosen system (:mod:`.loco`, :mod:`.lighthouse`, :mod:`.mocap`) through their update
functions (:mod:`.kalman`), then ``kalmanCoreFinalize``. One compiled kernel
(:func:`run_ticks`) runs a block for all M = B x N filter instances.

Usage (truth sampled at the physics rate, after each physics step)::

    est = Estimator("loco-tdoa2", n_drones=10)
    est.reset(pos0, yaw0, rng)                  # pos0 (M, 3) m, yaw0 (M,) rad
    out = est.advance(pos, vel, quat, omega, dt) # (K, M, ...) arrays, dt s (a whole ms)
    out.pos[-1], out.vel[-1], out.quat           # estimate after the block
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planners.jitcache import njit

from . import kalman
from .anchors import check_anchors, corner_anchors
from .imu import ImuConfig, draw_biases, imu_windows, roll_tail
from .lighthouse import (
    SENSOR_POSITIONS,
    LighthouseConfig,
    default_base_stations,
    lighthouse_schedule,
    sweep_visible,
    true_poses,
)
from .loco import LocoConfig, init_state, loco_schedule, multipath_amplitude, multipath_delay
from .measurements import (
    ATTITUDE,
    DISTANCE,
    DISTANCE_ERR,
    POSITION,
    SWEEP,
    SWEEP_ERR,
    TDOA,
    TDOA_ERR,
    Events,
)
from .mocap import MocapConfig, mocap_events

SYSTEMS = ("loco-tdoa2", "loco-tdoa3", "loco-twr", "lighthouse", "mocap")
"""positioning systems the estimator runs (``localization=`` names)."""
PREDICT_MS = 10
"""ms between predicts (``PREDICT_RATE`` 100 Hz)."""
_XYZW = np.array([1, 2, 3, 0])
CHUNK_MS = 1000
"""ms of Loco schedule and IMU noise drawn at a time (aligned to absolute time, so the
random stream does not depend on how the caller cuts time into blocks)."""


@njit(cache=True)
def run_ticks(
    S,
    q,
    R,
    P,
    upd,
    of,
    last_pred,
    proc,
    flying,
    q_init,
    t_start,
    n_ms,
    pred_tick,
    acc,
    gyro,
    ev_tick,
    ev_m,
    ev_kind,
    ev_i0,
    ev_i1,
    ev_val,
    ev_std,
    anchors,
    bs_pos,
    bs_rot,
    sensors,
    out_pos,
    out_vel,
    n_acc,
    pos_s,
    r,
    true_anchors,
    n_per_world,
    multipath,
    mp_amp,
    quat_s,
    bs_true_pos,
    bs_true_rot,
    lh_geom,
):
    """Run ``n_ms`` kalman task ticks for all M instances (the loop of ``kalmanTask``).

    Tick ``j`` is at ``t_start + j`` ms; ``flying`` (M,) uint8 the firmware's
    ``quadIsFlying`` per instance. ``pred_tick`` (P,) ascending ticks with a predict,
    ``acc``/``gyro`` (P, M, 3) its IMU means (m/s^2, rad/s); ``last_pred`` (M,) ms of the
    previous predict (updated). Events (``ev_*``, sorted by tick; see
    :mod:`.measurements`) use ``anchors`` (K, 3) m, base stations ``bs_pos`` (L, 3) m and
    ``bs_rot`` (L, 3, 3), deck ``sensors`` (4, 3) m. Scheduled Loco events (kinds
    ``TDOA_ERR``/``DISTANCE_ERR``) get their true part here, at their tick, from the truth
    samples ``pos_s`` (K, M, 3) m (sample ``j // r`` holds tick ``j``) and the anchors'
    true positions ``true_anchors`` (B, K, 3) m (instance ``m`` is in world
    ``m // n_per_world``), plus each anchor's multipath delay there (``multipath`` (B, K, F,
    4), ``mp_amp`` m: :func:`.loco.multipath_delay`). Writes the estimate after each tick
    to ``out_pos``/``out_vel`` (n_ms, M, 3) (world frame, m and m/s); ``n_acc`` (M,)
    counts fused measurements. Scheduled sweeps (``SWEEP_ERR``) are measured from the true
    pose (``quat_s`` (K, M, 4) (x, y, z, w)) against the base stations' true poses
    ``bs_true_pos`` (B, L, 3), ``bs_true_rot`` (B, L, 3, 3), with ``lh_geom`` = (field of
    view horizontal, vertical (rad), occlusion radius (m)) (:func:`.lighthouse.sweep_visible`)
    and fused against the calibrated ``bs_pos``/``bs_rot``."""
    m_count = S.shape[0]
    work = np.empty(kalman.WORK)
    e = 0
    p = 0
    n_ev = ev_tick.shape[0]
    for j in range(n_ms):
        now = t_start + j
        if p < pred_tick.shape[0] and pred_tick[p] == j:
            for m in range(m_count):
                dt = (now - last_pred[m]) / 1000.0
                kalman.predict(
                    S[m],
                    q[m],
                    R[m],
                    P[m],
                    upd[m : m + 1],
                    acc[p, m],
                    gyro[p, m],
                    dt,
                    flying[m] != 0,
                    q_init[m],
                )
                last_pred[m] = now
            p += 1
        for m in range(m_count):
            kalman.add_process_noise(P[m], 0.001, proc)
        while e < n_ev and ev_tick[e] == j:
            m = ev_m[e]
            k = ev_kind[e]
            if k == TDOA_ERR or k == DISTANCE_ERR:
                w = m // n_per_world
                smp = j // r
                a0 = true_anchors[w, ev_i0[e]]
                px, py, pz = pos_s[smp, m, 0], pos_s[smp, m, 1], pos_s[smp, m, 2]
                d0 = math.sqrt((px - a0[0]) ** 2 + (py - a0[1]) ** 2 + (pz - a0[2]) ** 2)
                d0 += multipath_delay(multipath[w, ev_i0[e]], mp_amp, px, py, pz)
                if k == DISTANCE_ERR:
                    kalman.update_distance(
                        S[m], P[m], upd[m : m + 1], anchors[ev_i0[e]], d0 + ev_val[e, 0],
                        ev_std[e], work,
                    )  # fmt: skip
                    n_acc[m] += 1
                else:
                    a1 = true_anchors[w, ev_i1[e]]
                    d1 = math.sqrt((px - a1[0]) ** 2 + (py - a1[1]) ** 2 + (pz - a1[2]) ** 2)
                    d1 += multipath_delay(multipath[w, ev_i1[e]], mp_amp, px, py, pz)
                    ok = kalman.update_tdoa(
                        S[m], P[m], upd[m : m + 1], of[m], anchors[ev_i0[e]],
                        anchors[ev_i1[e]], d1 - d0 + ev_val[e, 0], ev_std[e], now, work,
                    )  # fmt: skip
                    if ok:
                        n_acc[m] += 1
            elif k == SWEEP_ERR:
                w = m // n_per_world
                smp = j // r
                bsi = ev_i0[e]
                sb = sensors[ev_i1[e]]
                qx, qy, qz, qw = (
                    quat_s[smp, m, 0],
                    quat_s[smp, m, 1],
                    quat_s[smp, m, 2],
                    quat_s[smp, m, 3],
                )
                sw = np.empty(3)
                sw[0] = (
                    pos_s[smp, m, 0]
                    + (1 - 2 * (qy * qy + qz * qz)) * sb[0]
                    + 2 * (qx * qy - qz * qw) * sb[1]
                    + 2 * (qx * qz + qy * qw) * sb[2]
                )
                sw[1] = (
                    pos_s[smp, m, 1]
                    + 2 * (qx * qy + qz * qw) * sb[0]
                    + (1 - 2 * (qx * qx + qz * qz)) * sb[1]
                    + 2 * (qy * qz - qx * qw) * sb[2]
                )
                sw[2] = (
                    pos_s[smp, m, 2]
                    + 2 * (qx * qz - qy * qw) * sb[0]
                    + 2 * (qy * qz + qx * qw) * sb[1]
                    + (1 - 2 * (qx * qx + qy * qy)) * sb[2]
                )
                x, y, z, vis = sweep_visible(
                    bs_true_pos[w, bsi], bs_true_rot[w, bsi], sw, pos_s, smp, m,
                    w * n_per_world, n_per_world, lh_geom[0], lh_geom[1], lh_geom[2],
                )  # fmt: skip
                if vis:
                    t = ev_val[e, 1]
                    meas = kalman.sweep_angle_lh2(x, y, z, t) + ev_val[e, 0]
                    ok = kalman.update_sweep_angle(
                        S[m], R[m], P[m], upd[m : m + 1], sb, bs_pos[bsi], bs_rot[bsi], t,
                        meas, ev_std[e], work,
                    )  # fmt: skip
                    if ok:
                        n_acc[m] += 1
            elif k == TDOA:
                ok = kalman.update_tdoa(
                    S[m],
                    P[m],
                    upd[m : m + 1],
                    of[m],
                    anchors[ev_i0[e]],
                    anchors[ev_i1[e]],
                    ev_val[e, 0],
                    ev_std[e],
                    now,
                    work,
                )
                if ok:
                    n_acc[m] += 1
            elif k == DISTANCE:
                kalman.update_distance(
                    S[m], P[m], upd[m : m + 1], anchors[ev_i0[e]], ev_val[e, 0], ev_std[e], work
                )
                n_acc[m] += 1
            elif k == ATTITUDE:
                rv0, rv1, rv2 = ev_val[e, 0], ev_val[e, 1], ev_val[e, 2]
                ang = math.sqrt(rv0 * rv0 + rv1 * rv1 + rv2 * rv2)
                qm = np.empty(4)
                sc = math.sin(ang / 2) / ang if ang > 1e-12 else 0.5
                qm[0], qm[1], qm[2], qm[3] = rv0 * sc, rv1 * sc, rv2 * sc, math.cos(ang / 2)
                kalman.update_attitude(S[m], q[m], P[m], upd[m : m + 1], qm, ev_std[e], work)
                n_acc[m] += 1
            elif k == POSITION:
                kalman.update_position(S[m], P[m], upd[m : m + 1], ev_val[e], ev_std[e], work)
                n_acc[m] += 1
            elif k == SWEEP:
                ok = kalman.update_sweep_angle(
                    S[m],
                    R[m],
                    P[m],
                    upd[m : m + 1],
                    sensors[ev_i1[e]],
                    bs_pos[ev_i0[e]],
                    bs_rot[ev_i0[e]],
                    ev_val[e, 1],
                    ev_val[e, 0],
                    ev_std[e],
                    work,
                )
                if ok:
                    n_acc[m] += 1
            e += 1
        for m in range(m_count):
            kalman.finalize(S[m], q[m], R[m], P[m], upd[m : m + 1])
            for i in range(3):
                out_pos[j, m, i] = S[m, i]
                out_vel[j, m, i] = (
                    R[m, i, 0] * S[m, 3] + R[m, i, 1] * S[m, 4] + R[m, i, 2] * S[m, 5]
                )


@dataclass(frozen=True)
class EstimateBlock:
    """The estimate over a block, at the physics samples given to :meth:`Estimator.advance`:
    ``pos`` (K, M, 3) m and ``vel`` (K, M, 3) m/s world frame; ``quat`` (M, 4) (x, y, z, w)
    body -> world and ``omega`` (M, 3) rad/s (the last gyro mean) at the block's end."""

    pos: np.ndarray
    vel: np.ndarray
    quat: np.ndarray
    omega: np.ndarray


class Estimator:
    """The firmware's Kalman filter for ``n_drones`` x ``n_worlds`` drones fed by one
    positioning ``system`` (:data:`SYSTEMS`); see the module docstring.

    ``anchors`` (K, 3) m (default: the corners of the 2 x 2 x 2 m arena), ``loco`` /
    ``lighthouse`` / ``mocap`` / ``imu`` the models' configs (defaults: the module docs;
    ``loco.mode`` is taken from ``system``), ``base_stations`` ``(pos (L, 3), rot (L, 3, 3))``
    as calibrated, ``flying`` the firmware's ``quadIsFlying`` (True: the accelerometer's
    z only), ``proc_noise`` (7,) :data:`.kalman.PROC_NOISE_DEFAULTS`."""

    def __init__(
        self,
        system: str,
        n_drones: int,
        n_worlds: int = 1,
        anchors=None,
        loco: LocoConfig | None = None,
        lighthouse: LighthouseConfig | None = None,
        mocap: MocapConfig | None = None,
        imu: ImuConfig | None = None,
        base_stations=None,
        flying: bool = True,
        proc_noise=None,
    ) -> None:
        if system not in SYSTEMS:
            raise ValueError(f"Estimator: system must be one of {SYSTEMS}, got {system!r}")
        if n_drones < 1 or n_worlds < 1:
            raise ValueError(
                f"Estimator: n_drones and n_worlds must be >= 1, got {n_drones}, {n_worlds}"
            )
        self.system = system
        self.n_drones = n_drones
        self.n_worlds = n_worlds
        self.m = n_drones * n_worlds
        self.anchors = check_anchors(corner_anchors() if anchors is None else anchors)
        if system.startswith("loco-"):
            base = loco or LocoConfig()
            fields = {f: getattr(base, f) for f in base.__dataclass_fields__}
            fields["mode"] = system[5:]
            self.loco = LocoConfig(**fields)
        else:
            self.loco = loco
        self.lighthouse = lighthouse or LighthouseConfig()
        self.mocap = mocap or MocapConfig()
        self.imu = imu or ImuConfig()
        bp, br = default_base_stations() if base_stations is None else base_stations
        self.bs_pos = np.ascontiguousarray(bp, float)
        self.bs_rot = np.ascontiguousarray(br, float)
        self.flying = bool(flying)
        self.proc = np.array(
            kalman.PROC_NOISE_DEFAULTS if proc_noise is None else proc_noise, float
        )
        self.tail = max(PREDICT_MS, self.mocap.latency_ms)
        self._no_anchors = np.zeros((1, 1, 3))
        self._no_field = np.zeros((1, 1, 1, 4))
        lh = self.lighthouse
        self._lh_geom = np.array([lh.fov_h, lh.fov_v, lh.occlusion_radius])
        self.bs_true_pos = self.bs_pos[None].copy()
        self.bs_true_rot = self.bs_rot[None].copy()
        self.t_ms = 0
        self._ready = False

    def reset(
        self,
        pos,
        yaw=None,
        rng: np.random.Generator | None = None,
        init_from_truth: bool = True,
        init_std=None,
    ) -> None:
        """Start every filter (``kalmanCoreInit``) at time 0 with the drones at rest at
        ``pos`` (M, 3) m and yaw ``yaw`` (M,) rad (default 0). ``init_from_truth``: the
        initial guess is ``pos`` (as when ``kalman.initialX/Y/Z`` are set), else the
        firmware's (0, 0, 0). ``rng`` draws every random number of the models (default:
        ``numpy.random.default_rng(0)``); ``init_std`` (5,)
        :data:`.kalman.INIT_STD_DEFAULTS`."""
        m = self.m
        pos = np.asarray(pos, float).reshape(m, 3)
        yaw = np.zeros(m) if yaw is None else np.asarray(yaw, float).reshape(m)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        std = np.array(kalman.INIT_STD_DEFAULTS if init_std is None else init_std, float)
        self.S = np.zeros((m, 9))
        self.q = np.zeros((m, 4))
        self.R = np.zeros((m, 3, 3))
        self.P = np.zeros((m, 9, 9))
        self.upd = np.zeros(m, np.uint8)
        self.of = np.tile(np.array([0.0, 1.0, 0.0]), (m, 1))
        self.q_init = np.zeros((m, 4))
        guess = pos if init_from_truth else np.zeros((m, 3))
        for i in range(m):
            kalman.init(
                self.S[i],
                self.q[i],
                self.R[i],
                self.P[i],
                self.upd[i : i + 1],
                guess[i],
                yaw[i],
                std,
            )
        self.q_init[:] = self.q
        self.last_pred = np.zeros(m, np.int64)
        self.n_fused = np.zeros(m, np.int64)
        self.acc_bias, self.gyro_bias = draw_biases(self.imu, m, self.rng)
        if self.loco is not None:
            self.loco_state = init_state(
                self.loco, self.anchors, self.n_worlds, self.n_drones, self.rng
            )
        if self.system == "lighthouse":
            self.bs_true_pos, self.bs_true_rot = true_poses(
                self.lighthouse, self.bs_pos, self.bs_rot, self.n_worlds, self.rng
            )
        half = np.stack([np.zeros(m), np.zeros(m), np.sin(yaw / 2), np.cos(yaw / 2)], 1)
        L = self.tail
        self._pos = np.repeat(pos[None], L, 0)
        self._vel = np.zeros((L, m, 3))
        self._quat = np.repeat(half[None], L, 0)
        self._omega = np.zeros((L, m, 3))
        self.t_ms = 0
        self._gyro_last = np.zeros((m, 3))
        self._flying_m = np.full(m, self.flying, np.uint8)
        if self.loco is not None:
            self._true_anchors = self.loco_state.true_anchors
            self._multipath = self.loco_state.multipath
            self._mp_amp = multipath_amplitude(self.loco)
        else:
            self._true_anchors, self._multipath, self._mp_amp = (
                self._no_anchors,
                self._no_field,
                0.0,
            )
        self._drawn_to = 0  # ms: schedule and IMU noise drawn for ticks <= this
        self._sched = Events.empty()
        self._imu_n = np.zeros((0, 2, m, 3))
        self._imu_row0 = 1  # predict number (tick / PREDICT_MS) of _imu_n[0]
        self._ready = True

    def reset_world(self, world: int, pos, yaw=None, init_std=None) -> None:
        """Restart the filters of world ``world`` only (``kalmanCoreInit`` at ``pos`` (N, 3) m,
        yaw ``yaw`` (N,) rad, at rest; the outlier filters reset), e.g. when a vectorised
        env resets one world. The clock, the installation (anchors, base stations) and the
        random stream go on."""
        if not self._ready:
            raise RuntimeError("Estimator.reset_world before reset")
        if not 0 <= world < self.n_worlds:
            raise ValueError(f"Estimator.reset_world: world must be in [0, {self.n_worlds})")
        n = self.n_drones
        pos = np.asarray(pos, float).reshape(n, 3)
        yaw = np.zeros(n) if yaw is None else np.asarray(yaw, float).reshape(n)
        std = np.array(kalman.INIT_STD_DEFAULTS if init_std is None else init_std, float)
        for i in range(n):
            m = world * n + i
            kalman.init(self.S[m], self.q[m], self.R[m], self.P[m], self.upd[m : m + 1],
                        pos[i], yaw[i], std)  # fmt: skip
            self.q_init[m] = self.q[m]
            self.of[m] = (0.0, 1.0, 0.0)
            self.last_pred[m] = (self.t_ms // PREDICT_MS) * PREDICT_MS
        sl = slice(world * n, (world + 1) * n)
        self._pos[:, sl] = pos
        self._vel[:, sl] = 0.0
        self._quat[:, sl] = np.stack([0 * yaw, 0 * yaw, np.sin(yaw / 2), np.cos(yaw / 2)], 1)
        self._omega[:, sl] = 0.0

    def _draw_ahead(self, t_last: int) -> None:
        """Draw the Loco schedule and the IMU noise in CHUNK_MS pieces up to tick t_last
        (and forget what lies in the past)."""
        if self._drawn_to >= t_last:
            return
        keep = self._sched.tick > self.t_ms
        parts = [Events(*(getattr(self._sched, f)[keep] for f in Events.__dataclass_fields__))]
        drop = max(0, self.t_ms // PREDICT_MS + 1 - self._imu_row0)
        imu = [self._imu_n[drop:]]
        self._imu_row0 += drop
        while self._drawn_to < t_last:
            t0 = self._drawn_to + 1
            ev = None
            if self.loco is not None:
                ev = loco_schedule(self.loco, self.loco_state, t0, CHUNK_MS, self.m,
                                   self.n_drones, self.rng)  # fmt: skip
            elif self.system == "lighthouse":
                ev = lighthouse_schedule(self.lighthouse, self.bs_pos.shape[0], t0, CHUNK_MS,
                                         self.m, self.rng)  # fmt: skip
            if ev is not None:
                parts.append(Events(ev.tick + t0, ev.m, ev.kind, ev.i0, ev.i1, ev.val, ev.std))
            imu.append(self.rng.standard_normal((CHUNK_MS // PREDICT_MS, 2, self.m, 3)))
            self._drawn_to += CHUNK_MS
        self._sched = Events.concat(parts) if len(parts) > 1 else parts[0]
        self._imu_n = np.concatenate(imu) if len(imu) > 1 else imu[0]

    def advance(self, pos, vel, quat, omega, dt: float, flying=None) -> EstimateBlock:
        """Run the filters over K physics steps of ``dt`` s (a whole number of ms).

        ``pos`` (K, M, 3) m, ``vel`` (K, M, 3) m/s world, ``quat`` (K, M, 4) (x, y, z, w)
        body -> world, ``omega`` (K, M, 3) rad/s body: the truth *after* each step; each
        sample is held over its ``dt`` for the 1 ms ticks. ``flying``: the firmware's
        ``quadIsFlying`` for this block, a bool or (M,) bools (default: the constructor's;
        the supervisor reports flying once the motors lift the drone). Returns the estimate
        at the same K samples (:class:`EstimateBlock`)."""
        if not self._ready:
            raise RuntimeError("Estimator.advance before reset")
        r = int(round(dt * 1000.0))
        if r < 1 or abs(r - dt * 1000.0) > 1e-9:
            raise ValueError(f"Estimator.advance: dt must be a whole number of ms, got {dt!r}")
        m = self.m
        arrs = [np.ascontiguousarray(a, float) for a in (pos, vel, quat, omega)]
        for a, w, name in zip(arrs, (3, 3, 4, 3), ("pos", "vel", "quat", "omega")):
            if a.ndim != 3 or a.shape[1:] != (m, w):
                raise ValueError(f"Estimator.advance: {name} must be (K, {m}, {w}), got {a.shape}")
        k = arrs[0].shape[0]
        n_ms = k * r
        if flying is None:
            flying_m = self._flying_m
        else:
            flying_m = np.broadcast_to(np.asarray(flying, np.uint8), (m,)).copy()
        L = self.tail
        t_start = self.t_ms + 1
        t_last = self.t_ms + n_ms
        self._draw_ahead(t_last)
        # predicts at absolute multiples of PREDICT_MS within (t_ms, t_ms + n_ms]; truth
        # rows: 0..L-1 the previous block's last L ms, then each sample held r ms
        first = -(-t_start // PREDICT_MS) * PREDICT_MS
        tp = np.arange(first, t_last + 1, PREDICT_MS)
        rows = tp - t_start + L
        acc = np.empty((tp.size, m, 3))
        gyro = np.empty((tp.size, m, 3))
        if tp.size:
            n_avg = max(1, int(round(PREDICT_MS / 1000.0 * self.imu.sample_hz)))
            imu_windows(
                self._vel, self._quat, self._omega, arrs[1], arrs[2], arrs[3], r, rows,
                PREDICT_MS, self.acc_bias, self.gyro_bias,
                self._imu_n[tp // PREDICT_MS - self._imu_row0],
                self.imu.acc_noise_std / math.sqrt(n_avg),
                self.imu.gyro_noise_std / math.sqrt(n_avg), acc, gyro,
            )  # fmt: skip
            self._gyro_last = gyro[-1]
        if self.system != "mocap":
            lo = np.searchsorted(self._sched.tick, t_start, "left")
            hi = np.searchsorted(self._sched.tick, t_last, "right")
            sc = self._sched
            ev = Events(sc.tick[lo:hi] - t_start, sc.m[lo:hi], sc.kind[lo:hi], sc.i0[lo:hi],
                        sc.i1[lo:hi], sc.val[lo:hi], sc.std[lo:hi])  # fmt: skip
        else:  # mocap: positions latency_ms old, from the tail and the samples
            lat = self.mocap.latency_ms
            rows_all = np.arange(L - lat, L + n_ms)
            src = np.where(rows_all < L, rows_all, L + (rows_all - L) // r)
            hist = np.concatenate([self._pos, arrs[0]])[src]
            qhist = np.concatenate([self._quat, arrs[2]])[src] if self.mocap.attitude else None
            ev = mocap_events(self.mocap, t_start, hist, self.rng, qhist)
        out_pos = np.empty((n_ms, m, 3))
        out_vel = np.empty((n_ms, m, 3))
        run_ticks(
            self.S,
            self.q,
            self.R,
            self.P,
            self.upd,
            self.of,
            self.last_pred,
            self.proc,
            flying_m,
            self.q_init,
            t_start,
            n_ms,
            (tp - t_start).astype(np.int64),
            acc,
            gyro,
            ev.tick,
            ev.m,
            ev.kind,
            ev.i0,
            ev.i1,
            ev.val,
            ev.std,
            self.anchors,
            self.bs_pos,
            self.bs_rot,
            SENSOR_POSITIONS,
            out_pos,
            out_vel,
            self.n_fused,
            arrs[0],
            r,
            self._true_anchors,
            self.n_drones,
            self._multipath,
            self._mp_amp,
            arrs[2],
            self.bs_true_pos,
            self.bs_true_rot,
            self._lh_geom,
        )
        self._pos = roll_tail(self._pos, arrs[0], r, n_ms)
        self._vel = roll_tail(self._vel, arrs[1], r, n_ms)
        self._quat = roll_tail(self._quat, arrs[2], r, n_ms)
        self._omega = roll_tail(self._omega, arrs[3], r, n_ms)
        self.t_ms += n_ms
        quat_out = self.q[:, _XYZW]  # (w, x, y, z) -> (x, y, z, w)
        return EstimateBlock(
            out_pos[r - 1 :: r], out_vel[r - 1 :: r], quat_out, self._gyro_last.copy()
        )

    def estimate(self) -> EstimateBlock:
        """The current estimate as one sample: ``pos``/``vel`` (1, M, 3) m, m/s world,
        ``quat`` (M, 4) (x, y, z, w), ``omega`` (M, 3) rad/s (the last gyro mean)."""
        if not self._ready:
            raise RuntimeError("Estimator.estimate before reset")
        vel = np.einsum("mij,mj->mi", self.R, self.S[:, 3:6])
        qq = self.q
        quat = np.stack([qq[:, 1], qq[:, 2], qq[:, 3], qq[:, 0]], axis=1)
        return EstimateBlock(self.S[None, :, :3].copy(), vel[None], quat, self._gyro_last.copy())

    def _tails(self):
        return self._pos, self._vel, self._quat, self._omega
