"""The Crazyflie's IMU (BMI088) as the Kalman filter sees it: averages over a predict window.

The firmware samples accelerometer and gyro at 1 kHz and accumulates them
(``axis3fSubSampler``) until the Kalman task predicts, every 10 ms (``PREDICT_RATE``
100 Hz in ``estimator_kalman.c``), with the mean of the window. We produce that mean
directly from the true motion: the accelerometer's mean specific force in the body frame is
``R^T ((v(t) - v(t - T)) / T + g e_z)`` (the exact mean world acceleration over the window,
rotated with the attitude at mid-window), the gyro's mean the mean body rate. To it we add
the mean of ``T`` ms of white sensor noise (``std / sqrt(samples)``) and a constant bias per
drone. Defaults from the BMI088 data sheet densities over the 1 kHz sampling bandwidth
(accelerometer 175 ug/sqrt(Hz): 0.04 m/s^2 per sample; gyro 0.014 deg/s/sqrt(Hz): 0.0055
rad/s per sample); the biases are residuals after the firmware's at-rest calibration (a few
hundredths of m/s^2, a tenth of a degree per second). The sensors' on-chip low-pass filters
are not modelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81
"""m/s^2."""


@dataclass(frozen=True)
class ImuConfig:
    """IMU noise (SI units); see the module docstring."""

    acc_noise_std: float = 0.04
    """m/s^2, white noise of one 1 kHz accelerometer sample, per axis."""
    gyro_noise_std: float = 0.0055
    """rad/s, white noise of one 1 kHz gyro sample, per axis."""
    acc_bias_std: float = 0.03
    """m/s^2, std of each drone's constant accelerometer bias, per axis."""
    gyro_bias_std: float = 0.002
    """rad/s, std of each drone's constant gyro bias, per axis."""
    sample_hz: float = 1000.0
    """Hz, IMU sampling rate."""

    def __post_init__(self) -> None:
        for name in ("acc_noise_std", "gyro_noise_std", "acc_bias_std", "gyro_bias_std"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"ImuConfig.{name} must be finite and >= 0, got {v!r}")
        if not self.sample_hz > 0:
            raise ValueError(f"ImuConfig.sample_hz must be > 0, got {self.sample_hz!r}")


def rotation_xyzw(quat: np.ndarray) -> np.ndarray:
    """(..., 3, 3) body -> world rotation matrices of quaternions ``quat`` (..., 4) in
    (x, y, z, w) order."""
    x, y, z, w = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    r = np.empty(quat.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def draw_biases(cfg: ImuConfig, m: int, rng: np.random.Generator):
    """(acc_bias (m, 3) m/s^2, gyro_bias (m, 3) rad/s) drawn from ``rng``."""
    return rng.normal(0.0, cfg.acc_bias_std, (m, 3)), rng.normal(0.0, cfg.gyro_bias_std, (m, 3))


def window_means(
    cfg: ImuConfig,
    vel_start,
    vel_end,
    quat_mid,
    omega_mean,
    window_s,
    acc_bias,
    gyro_bias,
    acc_normals,
    gyro_normals,
):
    """Mean IMU readings of a predict window of ``window_s`` s, for M drones.

    ``vel_start``/``vel_end`` (..., M, 3) m/s world velocity at the window's ends,
    ``quat_mid`` (..., M, 4) (x, y, z, w) attitude at mid-window, ``omega_mean`` (..., M, 3)
    rad/s mean body rate (leading axes: several windows at once); ``acc_bias``/``gyro_bias``
    (M, 3); ``acc_normals``/``gyro_normals`` standard normals of the output's shape (drawn by
    the caller, who owns the random stream). Returns ``(acc (..., M, 3) m/s^2 body
    specific force, gyro (..., M, 3) rad/s)``."""
    a_world = (vel_end - vel_start) / window_s
    a_world[..., 2] += GRAVITY
    rot = rotation_xyzw(quat_mid)
    acc = np.einsum("...ji,...j->...i", rot, a_world)
    n = max(1, int(round(window_s * cfg.sample_hz)))
    acc += acc_bias + acc_normals * (cfg.acc_noise_std / math.sqrt(n))
    gyro = omega_mean + gyro_bias + gyro_normals * (cfg.gyro_noise_std / math.sqrt(n))
    return acc, gyro
