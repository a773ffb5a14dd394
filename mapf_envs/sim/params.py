"""Vehicle parameters and physics-effect switches of the simulated Crazyflie 2.1.

Every number here is a documented default (SI units) that the caller may override:
``CrazyflieParams(mass=0.0325)`` for the thrust-upgrade kit, ``EffectFlags(downwash=False)``
to switch one aerodynamic effect off. The numba kernels never see these dataclasses: they
receive the flat float64 vector of :meth:`CrazyflieParams.pack` indexed by the ``P_*``
constants below, so the kernels stay free of Python objects.

Sources (see the project's reference notes on the Crazyflie 2.1): cf2x.urdf of gym-pybullet-drones
(mass, arm, inertia, kf, km, prop radius, drag, collision cylinder), the crazyflie firmware
(PWM to force ``(pwm / 65535) * 0.12 N`` per motor). With that PWM mapping the hover PWM
for 0.027 kg is ``0.027 * 9.81 / 4 / 0.12 * 65535 = 36163``, next to the firmware's
36000 thrust base; the largest motor force 0.12 N is ``sqrt(0.12 / kf) = 19487 rpm``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

GRAVITY = 9.81
"""m/s^2, pointing down (-z)."""

# Indices into CrazyflieParams.pack(); the kernels read parameters through these.
P_MASS = 0
P_IXX = 1
P_IYY = 2
P_IZZ = 3
P_KF = 4
P_KM = 5
P_PROP_R = 6
P_MOTOR_TAU = 7
P_DRAG_XY = 8
P_DRAG_Z = 9
P_COLL_R = 10
P_COLL_H = 11
P_MAX_FORCE = 12
P_GE_COEFF = 13
P_GE_H_MIN = 14
P_DW_COEFF = 15
P_DW_SLOPE = 16
P_DW_OFFSET = 17
P_DW_WIDTH_MIN = 18
P_DW_MAX_FACTOR = 19
P_DW_DZ_MIN = 20
P_DW_RANGE = 21
P_CRASH_SPEED = 22
P_CRASH_TILT = 23
P_FRICTION = 24
P_GRAVITY = 25
N_PARAMS = 26


@dataclass(frozen=True)
class CrazyflieParams:
    """Physical constants of one Crazyflie 2.1 (SI units; all overridable).

    Motor model: PWM -> commanded force ``(pwm / 65535) * max_motor_force`` -> commanded
    rotor speed ``sqrt(F / kf)`` rpm -> first-order lag with ``motor_tau`` (30 ms, inside
    the 20-50 ms range measured for the Crazyflie's brushed motors) on the rotor speed.

    Downwash bound: the raw formula ``alpha = dw_coeff (prop_radius / (4 dz))^2`` grows
    without bound as ``dz -> 0`` (1e22 N at equal altitudes), and even at dz = 0.25 m it
    gives 1.2 N, 4.6 weights. We cap the force at ``dw_max_weight_factor`` (0.1) times the
    weight of the drone below and fade it out linearly below ``dw_dz_min`` (0.05 m: there
    the two bodies touch anyway). Why 0.1: the upper drone's jet carries a momentum flux
    equal to its weight, of which the lower drone's four 2.3 cm props catch a small part;
    and real Crazyflies 0.25-0.3 m under another dip but keep flying. With the former cap
    of 2 weights (above the thrust-to-weight ratio of 1.8) such a drone was pushed to the
    floor. Measured with 0.1 (firmware PID, perfect positioning, drone 0.25 m under a
    hovering one from t = 0): it sinks by at most 4.8 cm (at 0.8 s, PWM up to 39700 of
    65535), is 1.6 cm low after 2 s and back within 1 cm later; a drone 0.3 m beside is not
    moved (tests/test_fleet.py). The Gaussian
    width ``|dw_slope dz + dw_offset|`` of the raw formula vanishes at ``dz = 0.6875 m``; we
    floor it at ``dw_width_min`` (0.05 m, about two prop radii). The force also scales with
    the upper drone's thrust over its weight, so a drone with its motors off blows nothing.

    Crash thresholds: touching the floor faster than ``crash_speed`` (2.0 m/s, the speed
    of a free fall from 0.2 m; a ``Land`` cuts the motors some 5 cm up and touches down at
    about 1 m/s) or with a tilt above
    ``crash_tilt`` (60 degrees) is a crash; any touch of an obstacle or another drone is a
    crash.
    """

    mass: float = 0.027
    """kg (the firmware assumes 0.029; 0.0325 with the thrust kit)."""
    arm: float = 0.0397
    """m, centre to motor (x-configuration, props at (+-0.028, +-0.028))."""
    ixx: float = 1.4e-5
    """kg m^2"""
    iyy: float = 1.4e-5
    """kg m^2"""
    izz: float = 2.17e-5
    """kg m^2"""
    kf: float = 3.16e-10
    """N / rpm^2, thrust per prop ``kf w^2``."""
    km: float = 7.94e-12
    """N m / rpm^2, reaction torque per prop ``km w^2``."""
    prop_radius: float = 0.0231
    """m"""
    motor_tau: float = 0.030
    """s, first-order time constant of the rotor speed (choose in 20-50 ms)."""
    drag_xy: float = 9.18e-7
    """kg / rad, body-frame drag coefficient x and y: ``F = -C v_body sum(2 pi w / 60)``."""
    drag_z: float = 1.03e-6
    """kg / rad, body-frame drag coefficient z."""
    collision_radius: float = 0.06
    """m, collision cylinder radius."""
    collision_height: float = 0.025
    """m, collision cylinder height (centred on the centre of mass)."""
    max_motor_force: float = 0.12
    """N per motor at PWM 65535 (force = pwm / 65535 * max_motor_force)."""
    ground_effect_coeff: float = 11.37
    """extra thrust per prop ``kf w^2 coeff (r_p / (4 h))^2``."""
    ground_effect_h_min: float = 0.0378
    """m, prop height is clipped at this value in the ground-effect formula."""
    dw_coeff: float = 2267.18
    """N, downwash magnitude ``alpha = dw_coeff (r_p / (4 dz))^2``."""
    dw_slope: float = 0.16
    """downwash Gaussian width ``beta = dw_slope dz + dw_offset`` (m/m)."""
    dw_offset: float = -0.11
    """m"""
    dw_width_min: float = 0.05
    """m, floor of ``|beta|`` (the raw width vanishes at dz = 0.6875 m)."""
    dw_max_weight_factor: float = 0.1
    """cap of the downwash force, in weights (mass * g) of the drone below (see above)."""
    dw_dz_min: float = 0.05
    """m, below this vertical distance the downwash fades out linearly to 0 at dz = 0."""
    dw_range: float = 10.0
    """m, no downwash beyond this horizontal distance (as gym-pybullet-drones)."""
    crash_speed: float = 2.0
    """m/s, touching the floor faster than this (downwards) is a crash."""
    crash_tilt: float = math.radians(60.0)
    """rad, touching the floor tilted more than this is a crash (tipping over)."""
    floor_friction: float = 0.5
    """Coulomb friction coefficient between drone and floor (PyBullet lateralFriction)."""
    gravity: float = GRAVITY
    """m/s^2"""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ValueError(f"CrazyflieParams.{f.name} must be finite, got {value!r}")
        for name in ("mass", "ixx", "iyy", "izz", "kf", "km", "prop_radius", "motor_tau"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"CrazyflieParams.{name} must be > 0, got {getattr(self, name)}")

    @property
    def max_rpm(self) -> float:
        """rpm at the largest motor force (``sqrt(max_motor_force / kf)``, 19487 rpm)."""
        return math.sqrt(self.max_motor_force / self.kf)

    @property
    def hover_rpm(self) -> float:
        """rpm per prop that balances gravity out of ground effect (14476 rpm)."""
        return math.sqrt(self.mass * self.gravity / (4.0 * self.kf))

    @property
    def hover_pwm(self) -> float:
        """PWM per motor at hover out of ground effect (36163 for 0.027 kg)."""
        return self.mass * self.gravity / 4.0 / self.max_motor_force * 65535.0

    @property
    def inertia(self) -> np.ndarray:
        """(3,) kg m^2, principal moments (the body axes are principal axes)."""
        return np.array([self.ixx, self.iyy, self.izz])

    def pack(self) -> np.ndarray:
        """Flat float64 vector for the numba kernels, indexed by the ``P_*`` constants."""
        p = np.zeros(N_PARAMS)
        p[P_MASS] = self.mass
        p[P_IXX] = self.ixx
        p[P_IYY] = self.iyy
        p[P_IZZ] = self.izz
        p[P_KF] = self.kf
        p[P_KM] = self.km
        p[P_PROP_R] = self.prop_radius
        p[P_MOTOR_TAU] = self.motor_tau
        p[P_DRAG_XY] = self.drag_xy
        p[P_DRAG_Z] = self.drag_z
        p[P_COLL_R] = self.collision_radius
        p[P_COLL_H] = self.collision_height
        p[P_MAX_FORCE] = self.max_motor_force
        p[P_GE_COEFF] = self.ground_effect_coeff
        p[P_GE_H_MIN] = self.ground_effect_h_min
        p[P_DW_COEFF] = self.dw_coeff
        p[P_DW_SLOPE] = self.dw_slope
        p[P_DW_OFFSET] = self.dw_offset
        p[P_DW_WIDTH_MIN] = self.dw_width_min
        p[P_DW_MAX_FACTOR] = self.dw_max_weight_factor
        p[P_DW_DZ_MIN] = self.dw_dz_min
        p[P_DW_RANGE] = self.dw_range
        p[P_CRASH_SPEED] = self.crash_speed
        p[P_CRASH_TILT] = self.crash_tilt
        p[P_FRICTION] = self.floor_friction
        p[P_GRAVITY] = self.gravity
        return p


# Indices into EffectFlags.pack().
E_MOTOR_LAG = 0
E_DRAG = 1
E_GROUND_EFFECT = 2
E_DOWNWASH = 3
N_EFFECTS = 4


@dataclass(frozen=True)
class EffectFlags:
    """Switchable physics effects; all on by default.

    ``motor_lag``: first-order lag on the rotor speed (off: rotor speed = command at once).
    ``drag``: rotor-speed-proportional body drag. ``ground_effect``: extra thrust near the
    floor, per prop. ``downwash``: bounded push-down by drones above (same world only).
    """

    motor_lag: bool = True
    drag: bool = True
    ground_effect: bool = True
    downwash: bool = True

    def pack(self) -> np.ndarray:
        """(4,) bool vector for the numba kernels, indexed by the ``E_*`` constants."""
        return np.array([self.motor_lag, self.drag, self.ground_effect, self.downwash])


# Default motor layout (x configuration, firmware order M1..M4 = front-right, back-right,
# back-left, front-left): where each thrust acts (metres, body frame x forward, y left)
# and the sign of each rotor's reaction torque about body +z (M1, M3 spin
# counter-clockwise seen from above, so their reaction is clockwise). Same values as the
# firmware module's MOTOR_POSITIONS / MOTOR_SPIN, which the fleet passes explicitly.
DEFAULT_MOTOR_POSITIONS = np.array(
    [[0.028, -0.028], [-0.028, -0.028], [-0.028, 0.028], [0.028, 0.028]]
)
DEFAULT_MOTOR_TORQUE_SIGN = np.array([-1.0, 1.0, -1.0, 1.0])
