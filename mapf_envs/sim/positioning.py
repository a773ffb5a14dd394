"""Loco Positioning model: what the onboard Kalman filter reports, estimate = truth + error.

The Crazyflie's extended Kalman filter fuses the UWB ranges (TWR/TDoA, ~0.25-0.30 m
measurement noise) with the IMU, so the position it reports is smooth: its error wanders
slowly (multipath, anchor geometry) rather than jumping every sample, and the Bitcraze
specification puts it at about 0.1 m. We model the filter's *output* error per drone and
axis, not the filter itself:

* ``raw = fast + bias``: ``fast`` an Ornstein-Uhlenbeck process (correlation time
  ``tau``, 1 s), ``bias`` a slower one (``bias_tau``, 30 s);
* rare TDoA-like outliers: with rate ``outlier_rate`` (per drone per second) a Gaussian
  kick of ``outlier_std`` per axis is added to ``fast`` and decays with ``tau``;
* ``error`` = first-order low-pass of ``raw`` (``smooth_tau``, 0.2 s): the filter's
  inertia. It makes the error differentiable, so the velocity estimate is consistent with
  the position estimate: ``vel_est = vel_true + (error_k - error_{k-1}) / dt_update``.
  The OU amplitudes are scaled so that after the low-pass the stationary per-axis std of
  the fast part is exactly ``std`` and of the bias part ``bias_std`` (discrete-time
  formula, see :func:`lowpass_gain`).

Defaults: ``std = bias_std = 0.04`` m per axis: 0.057 m per axis and 0.098 m in 3-D (RMS),
the ~0.1 m of the arena; the velocity error is then about 0.09 m/s per axis. The estimate
is refreshed at ``update_hz`` (100 Hz, the Kalman filter's rate; an integer divisor of the
physics rate) and held in between. Attitude and body rates are taken from the truth: the
gyro is accurate and the filter's attitude error (< 1 degree) is far below what the
position loop notices. ``perfect=True`` reports the truth at every physics step.

All randomness comes from the fleet's one seeded ``numpy.random.Generator``: per update
and drone 10 standard normals (3 fast, 3 bias, 3 kick, 1 trigger: an outlier happens when
the trigger exceeds the normal quantile of ``1 - outlier_rate / update_hz``), drawn for a
whole block of updates before the kernel runs, so trajectories do not depend on how the
simulated time is cut into ``step()`` calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from mapf_envs.sim.state import POSITIONING, POSITIONING_CONFIG, FieldView
from planners.jitcache import njit

N_NOISE = 10
"""standard normals per update and drone"""


@dataclass(frozen=True)
class LpsConfig:
    """Loco Positioning error model (metres, seconds). See the module docstring."""

    std: float = 0.04
    """m, stationary per-axis std of the fast (OU) error component after smoothing."""
    tau: float = 1.0
    """s, correlation time of the fast component (and decay of outlier kicks)."""
    bias_std: float = 0.04
    """m, stationary per-axis std of the slowly varying bias."""
    bias_tau: float = 30.0
    """s, correlation time of the bias."""
    smooth_tau: float = 0.2
    """s, low-pass time constant of the filter output (makes the error differentiable)."""
    outlier_rate: float = 0.05
    """outliers per drone per second (TDoA-like)."""
    outlier_std: float = 0.2
    """m, per-axis std of an outlier kick."""
    update_hz: float = 100.0
    """Hz, estimate refresh rate; must divide the physics rate."""
    perfect: bool = False
    """report the truth (no error, refreshed every physics step)."""

    def __post_init__(self) -> None:
        for name in ("std", "bias_std", "outlier_std", "outlier_rate"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"LpsConfig.{name} must be finite and >= 0, got {v!r}")
        for name in ("tau", "bias_tau", "smooth_tau", "update_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"LpsConfig.{name} must be finite and > 0, got {v!r}")
        if self.outlier_rate >= self.update_hz:
            raise ValueError("LpsConfig.outlier_rate must be below update_hz")


def lowpass_gain(dt: float, tau: float, smooth_tau: float) -> float:
    """Std ratio output/input of a discrete AR(1) (``a = exp(-dt/tau)``) through a first-order
    low-pass (``b = exp(-dt/smooth_tau)``, ``y_k = b y_{k-1} + (1 - b) x_k``), stationary:
    ``sqrt((1 - b)(1 + a b) / ((1 + b)(1 - a b)))``; ``-> sqrt(tau / (tau + smooth_tau))``."""
    a = math.exp(-dt / tau)
    b = math.exp(-dt / smooth_tau)
    return math.sqrt((1.0 - b) * (1.0 + a * b) / ((1.0 + b) * (1.0 - a * b)))


def positioning_config(cfg: LpsConfig, spu: int) -> np.ndarray:
    """The (1,) :data:`~mapf_envs.sim.state.POSITIONING_CONFIG` record of the kernels, for
    an estimator update every ``spu`` physics steps."""
    dt = 1.0 / cfg.update_hz
    a = math.exp(-dt / cfg.tau)
    ab = math.exp(-dt / cfg.bias_tau)
    b = math.exp(-dt / cfg.smooth_tau)
    sig_fast = cfg.std / lowpass_gain(dt, cfg.tau, cfg.smooth_tau)
    sig_bias = cfg.bias_std / lowpass_gain(dt, cfg.bias_tau, cfg.smooth_tau)
    p = cfg.outlier_rate * dt
    out = np.zeros(1, dtype=POSITIONING_CONFIG)
    out["spu"] = spu
    out["perfect"] = cfg.perfect
    out["a_fast"] = a
    out["q_fast"] = sig_fast * math.sqrt(1.0 - a * a)
    out["a_bias"] = ab
    out["q_bias"] = sig_bias * math.sqrt(1.0 - ab * ab)
    out["smooth"] = b
    out["kick_std"] = cfg.outlier_std
    out["trigger"] = NormalDist().inv_cdf(1.0 - p) if p > 0.0 else np.inf
    out["update_dt"] = dt
    return out


def stationary_records(n: int, cfg: LpsConfig, rng: np.random.Generator) -> np.ndarray:
    """(n,) :data:`~mapf_envs.sim.state.POSITIONING` records with every error process in
    its stationary distribution (draws 6 n normals from ``rng`` unless ``cfg.perfect``)."""
    rec = np.zeros(n, dtype=POSITIONING)
    if cfg.perfect:
        return rec
    dt = 1.0 / cfg.update_hz
    draw = rng.standard_normal((n, 6))
    gain_fast = lowpass_gain(dt, cfg.tau, cfg.smooth_tau)
    gain_bias = lowpass_gain(dt, cfg.bias_tau, cfg.smooth_tau)
    fast = draw[:, 0:3] * (cfg.std / gain_fast)
    bias = draw[:, 3:6] * (cfg.bias_std / gain_bias)
    rec["fast"] = fast
    rec["bias"] = bias
    # the smoothed error starts where the raw processes are (no start-up transient), with
    # the fast part scaled to its smoothed spread
    rec["error"] = bias * gain_bias + fast * gain_fast
    return rec


@njit(cache=True, error_model="numpy")
def lps_update_range(noise, lc, lps, lo: int, hi: int) -> None:
    """One estimator update of the error processes of drones ``lo .. hi - 1`` (records
    ``lps``, config record ``lc``) from ``noise`` (N, 10) standard normals (rows by drone):
    advances ``fast``, ``bias`` and the smoothed ``error``, counts ``outliers`` and writes
    the error's finite-difference rate ``err_vel``."""
    a = lc.a_fast
    qa = lc.q_fast
    ab = lc.a_bias
    qb = lc.q_bias
    b = lc.smooth
    kick = lc.kick_std
    threshold = lc.trigger
    dt = lc.update_dt
    for i in range(lo, hi):
        r = lps[i]
        outlier = noise[i, 9] > threshold
        if outlier:
            r.outliers += 1
        for ax in range(3):
            f = a * r.fast[ax] + qa * noise[i, ax]
            if outlier:
                f += kick * noise[i, 6 + ax]
            r.fast[ax] = f
            r.bias[ax] = ab * r.bias[ax] + qb * noise[i, 3 + ax]
            new = b * r.error[ax] + (1.0 - b) * (f + r.bias[ax])
            r.err_vel[ax] = (new - r.error[ax]) / dt
            r.error[ax] = new


@njit(cache=True, inline="always")
def euler_of(qx: float, qy: float, qz: float, qw: float) -> tuple[float, float, float]:
    """Roll, pitch, yaw (rad, ZYX: R = Rz(yaw) Ry(pitch) Rx(roll)) of quaternion (x,y,z,w)."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    s = 2.0 * (qw * qy - qz * qx)
    pitch = math.asin(min(1.0, max(-1.0, s)))
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return roll, pitch, yaw


@njit(cache=True, error_model="numpy")
def write_estimate_range(body, lps, perfect: bool, refresh: bool, lo: int, hi: int) -> None:
    """Fill the estimate ``lps[i].est`` (12,) of drones ``lo .. hi - 1`` from the truth in
    ``body``: position (0:3) m and velocity (3:6) m/s, truth + error (written only when
    ``refresh``, i.e. held between estimator updates; always when ``perfect``, without
    error); roll, pitch, yaw (6:9) rad and body rates (9:12) rad/s from the truth, every
    step."""
    for i in range(lo, hi):
        b = body[i]
        r = lps[i]
        est = r.est
        if perfect:
            for ax in range(3):
                est[ax] = b.pos[ax]
                est[3 + ax] = b.vel[ax]
        elif refresh:
            for ax in range(3):
                est[ax] = b.pos[ax] + r.error[ax]
                est[3 + ax] = b.vel[ax] + r.err_vel[ax]
        q = b.quat
        roll, pitch, yaw = euler_of(q[0], q[1], q[2], q[3])
        est[6] = roll
        est[7] = pitch
        est[8] = yaw
        for ax in range(3):
            est[9 + ax] = b.omega[ax]


class LpsModel:
    """The positioning model of N drones, stepped outside of a fused kernel.

    ``Fleet`` uses the kernels directly; this class is the standalone form (tests, tools):
    ``model.update(pos, vel)`` advances one estimator update and returns the estimated
    position and velocity (N, 3). ``state`` gives the error records' fields as views
    (``state.error`` (N, 3) m, ``state.outliers`` (N,)).
    """

    def __init__(self, n: int, cfg: LpsConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.config = positioning_config(cfg, 1)
        self.records = stationary_records(n, cfg, rng)
        self.state = FieldView(self.records)
        self.n = n

    def draw(self, n_updates: int) -> np.ndarray:
        """(n_updates, N, 10) standard normals for a block of updates."""
        return self.rng.standard_normal((n_updates, self.n, N_NOISE))

    def update(
        self, pos: np.ndarray, vel: np.ndarray, noise: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Advance one update; return (estimated position, estimated velocity), (N, 3) each."""
        if self.cfg.perfect:
            return np.array(pos, dtype=float), np.array(vel, dtype=float)
        if noise is None:
            noise = self.draw(1)[0]
        lps_update_range(np.ascontiguousarray(noise, dtype=float), self.config[0],
                         self.records, 0, self.n)  # fmt: skip
        return pos + self.records["error"], vel + self.records["err_vel"]
