"""Vectorised emulation of the Crazyflie 2.x firmware control stack (numba kernels).

One :class:`Firmware` holds N drones as a struct of arrays; :func:`firmware_tick` advances
all of them by one firmware tick and writes motor PWM. The kernel is a module-level
``@njit`` function, so a fused "firmware tick + physics step" loop can call it from
another ``@njit`` function (``firmware_tick(*fw.state_arrays(), est, now, pwm)``).

What is emulated (crazyflie-firmware 2024/2025, default PID controller, CF2 defaults)
--------------------------------------------------------------------------------
* **Commander priorities**: high-level commander (HL) priority 1, streaming setpoints
  priority 2. A streaming setpoint stops the HL planner (``crtpCommanderHighLevelStop``:
  state IDLE). ``NotifyStop`` relaxes the priority to 1 and tells the HL the estimated
  state; the HL then writes its setpoint on its next 100 Hz tick: a running plan, or the
  **null setpoint (motors off) when it is idle**, so send the HL command (go_to, land)
  right after ``NotifyStop``, exactly as on the real drone. ``remain_valid_ms`` is ignored
  (current firmware ignores it too).
* **Watchdog** (supervisor): only while streaming (priority 2) and only while the motors
  are on (the supervisor's "flying"): no streaming setpoint for more than 0.5 s -> level
  out: x/y modes disabled, roll = pitch = 0, yaw rate 0, **z keeps its last mode and value**
  (a position setpoint keeps holding altitude, a velocity setpoint keeps its vz); no
  setpoint for more than 2.0 s -> motors off and the drone LOCKED until :meth:`reset`
  (the firmware needs a reboot). A new streaming setpoint during level-out recovers.
  After a ``StopSetpoint`` the motors are off, so the watchdog does not lock the drone.
  While the HL is in charge it refreshes the setpoint every 10 ms: never a timeout.
* **High-level commander** at 100 Hz (see :mod:`mapf_envs.sim.hl_planner`): Takeoff
  (refused unless the planner is IDLE), Land (refused while already landing; when the
  landing polynomial ends the planner is IDLE -> null setpoint -> motors off), GoTo
  (from the current plan state p, v, a, yaw, yaw rate; from the estimate with a = 0 when
  the planner is idle; ``relative``, ``linear``; shortest yaw), HighLevelStop (IDLE:
  motors off), UploadTrajectory (4 KiB memory, 132 bytes per poly4d piece, ids 0..9),
  StartTrajectory (time_scale, relative position shift, reversed; allowed in any state).
* **Group masks**: drone ``i`` has a group bitmask ``groups[i]`` (default 0: member of no
  group). A HL command with mask m applies when ``m == 0 or (m & groups[i]) != 0``; so
  with the default group 0 only mask-0 ("all") commands reach it, as in the firmware.
  Streaming setpoints and uploads have no mask.
* **PID controller** (``controller_pid.c``): position PID at 100 Hz (x, y in the
  yaw-rotated body frame; pos -> velocity setpoint limited to 1.1 m/s; velocity ->
  roll/pitch in degrees limited to 20 deg, thrust = raw * 1000 + 36000, at least 20000,
  at most 65535), attitude and rate PIDs at 500 Hz, derivative on the measurement,
  2nd-order Butterworth (``lpf2p``) 20 Hz low-pass on the position/velocity derivative
  terms (attitude/rate filters off, the firmware default), integral clamp on the
  accumulated error (``iLimit``), rate outputs saturated to int16, yaw output negated.
  All PIDs are reset when the setpoint's modes change and while the thrust is 0.
  The firmware's legacy sign convention is used internally (pitch and pitch rate
  negated); ``est`` uses the standard right-handed convention (below).
* **Feed-forward**: the firmware's PID position controller does **not** use the
  velocity or acceleration of an absolute-position setpoint (HL or full-state): they
  are ignored. ``FirmwareConfig.fullstate_velocity_feedforward=True`` (not firmware
  behaviour) adds the full-state velocity to the position loop's velocity setpoint.
  Full-state body rates are ignored (the PID controller disables roll/pitch/yaw modes).
* **Yaw rate mode** (VelocitySetpoint): the attitude yaw setpoint integrates the yaw rate
  at the attitude rate. Our ``yaw_rate`` is counter-clockwise positive (d yaw / dt), as
  is cflib's ``send_velocity_world_setpoint`` yawrate (generic setpoint type 8 passes it
  through unchanged; only the legacy type-1 setpoint is negated, and cflib pre-negates
  that one). ``real/`` sends +degrees(yaw_rate) and a test flies it.
* **Mixer** (legacy quadrotor x): r = trunc(roll / 2), p = trunc(pitch / 2);
  m1 = T - r + p + y, m2 = T - r - p - y, m3 = T + r - p + y, m4 = T + r + p - y;
  if a motor exceeds 65535 all are lowered by the excess; clipped at 0.

Motor convention (``MOTOR_POSITIONS``, ``MOTOR_SPIN``)
------------------------------------------------------
Body frame x forward, y left, z up. M1 front-right (+x, -y), M2 back-right (-x, -y),
M3 back-left (-x, +y), M4 front-left (+x, +y), props at (+-0.028, +-0.028) m (arm
0.0397 m). Seen from above M1 and M3 spin counter-clockwise, M2 and M4 clockwise, so the
drag reaction torque on the body about +z is ``MOTOR_SPIN[i] * (km / kf) * F_i`` with
``MOTOR_SPIN = (-1, +1, -1, +1)``. PWM -> force: ``F_i = pwm_i / 65535 * 0.12 N``; the
base thrust 36000 then gives 0.264 N, the weight of 0.027 kg (the z integrators take
up the small rest).

Rates
-----
The tick rate is ``FirmwareConfig.rate_hz`` (default 500 Hz = the physics rate). The
attitude/rate loop runs every ``att_div = max(1, round(rate_hz / 500))`` ticks and the
position loop and HL planner every ``pos_div = max(1, round(rate_hz / 100))`` ticks, on
tick counts divisible by the divider (tick 0 runs both). Their PID ``dt`` and filter sample
rates are the actual intervals ``div / rate_hz``; when rate_hz is not a multiple of 100
the position loop therefore runs at ``rate_hz / pos_div`` (e.g. 120 Hz at 240 Hz).

``est`` (N, 12) float64: 0:3 estimated position (m, world), 3:6 velocity (m/s, world),
6:9 roll, pitch, yaw (rad, ZYX Euler angles of the body in the world, standard
right-handed: positive pitch = nose down = thrust tilted to +x), 9:12 body angular rates
p, q, r (rad/s, gyro).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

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
    group,
)
from mapf_envs.sim.hl_planner import (
    MAX_PIECES,
    NUM_TRAJECTORY_DEFINITIONS,
    check_memory_fits,
    piece_eval,
    pieces_to_arrays,
    plan_goto_coeffs,
    plan_vertical_coeffs,
    trajectory_eval,
)
from planners.jitcache import njit

# --------------------------------------------------------------------------- constants
MOTOR_POSITIONS = np.array([[0.028, -0.028], [-0.028, -0.028], [-0.028, 0.028], [0.028, 0.028]])
"""(4, 2) m: (x, y) of motors M1..M4 in the body frame (x forward, y left)."""
MOTOR_SPIN = np.array([-1.0, 1.0, -1.0, 1.0])
"""(4,): sign of each motor's reaction yaw torque on the body (about +z) per unit thrust."""
PWM_MAX = 65535.0
"""Largest motor PWM value."""
THRUST_PER_MOTOR_AT_MAX_PWM = 0.12
"""N: force of one motor at PWM 65535 (the physics side's linear map)."""

# setpoint modes (stab_mode_t)
MODE_DISABLE = 0
MODE_ABS = 1
MODE_VELOCITY = 2

# commander priorities
PRIO_DISABLE = 0
PRIO_HL = 1
PRIO_STREAM = 2

# kind of the stored setpoint (for the ``mode`` property)
KIND_NULL = 0
KIND_HL = 1
KIND_POSITION = 2
KIND_VELOCITY = 3
KIND_FULLSTATE = 4
KIND_STOP = 5

# high-level planner states
HL_IDLE = 0
HL_FLYING = 1
HL_LANDING = 2
HL_DISABLED = 3
_HL_STATE_NAMES = {
    HL_IDLE: "IDLE",
    HL_FLYING: "FLYING",
    HL_LANDING: "LANDING",
    HL_DISABLED: "DISABLED",
}

# high-level plan types
PLAN_PLANNED = 0
PLAN_TRAJECTORY = 1

# kernel event bits (fw_i[:, I_EVENTS]); collected by Firmware.poll_events
EV_LANDED = 1
EV_LEVEL_OUT = 2
EV_LOCKED = 4

# ---- fw_f (N, NF) float64 columns
F_SP_POS = 0  # 0:3 setpoint position (m)
F_SP_VEL = 3  # 3:6 setpoint velocity (m/s)
F_SP_ACC = 6  # 6:9 setpoint acceleration (m/s^2)
F_SP_YAW = 9  # setpoint yaw (rad)
F_SP_YAWRATE = 10  # setpoint yaw rate (rad/s, CCW positive)
F_SP_ROLL = 11  # setpoint roll (rad), used when x/y modes are disabled
F_SP_PITCH = 12  # setpoint pitch (rad, standard sign)
F_SP_THRUST = 13  # setpoint thrust (PWM units) when z mode is disabled
F_SP_TIME = 14  # timestamp of the stored setpoint (s)
F_HL_POS = 15  # 15:18 HL "last setpoint" position (m)
F_HL_VEL = 18  # 18:21 HL last velocity (m/s)
F_HL_YAW = 21  # HL last yaw (rad)
F_PLAN_T0 = 22  # start time of the planned piece (s)
F_PLAN_DUR = 23  # duration of the planned piece (s)
F_TRAJ_T0 = 24  # start time of the running trajectory (s)
F_TRAJ_SCALE = 25  # time scale of the running trajectory
F_TRAJ_SHIFT = 26  # 26:29 position shift of the running trajectory (m)
F_ATT_DES = 29  # 29:32 attitude setpoint roll, pitch (legacy sign), yaw (deg)
F_RATE_DES = 32  # 32:35 rate setpoint roll, pitch (legacy), yaw (deg/s)
F_ACT_THRUST = 35  # thrust from the position loop (PWM units)
F_CTRL = 36  # 36:39 control roll, pitch, yaw (int16 values, after yaw negation)
F_PID = 39  # 39:87 12 PIDs x (integral, previous measurement, lpf delay 1, lpf delay 2)
F_EVENT_TIME = 87  # time of the latest kernel event (s)
F_EV = 88  # 88:99 scratch: the latest HL plan evaluation (pos, vel, acc, yaw, yaw rate)
NF = 99

# ---- fw_i (N, NI) int64 columns
I_PRIORITY = 0
I_SP_KIND = 1
I_MODE_X = 2
I_MODE_Y = 3
I_MODE_Z = 4
I_MODE_YAW = 5
I_MODE_RP = 6  # roll/pitch mode: MODE_ABS uses F_SP_ROLL/F_SP_PITCH (level-out)
I_HL_STATE = 7
I_HL_TYPE = 8
I_TRAJ_ID = 9
I_TRAJ_REVERSED = 10
I_GROUP = 11
I_TICK = 12
I_LOCKED = 13
I_MOTORS_ON = 14
I_LEVEL_OUT = 15
I_PREV_MODES = 16
I_EVENTS = 17
NI = 18

# ---- PID indices (rows of ``gains``; blocks of 4 columns from F_PID)
PID_X, PID_Y, PID_Z, PID_VX, PID_VY, PID_VZ = 0, 1, 2, 3, 4, 5
PID_ROLL, PID_PITCH, PID_YAW = 6, 7, 8
PID_ROLL_RATE, PID_PITCH_RATE, PID_YAW_RATE = 9, 10, 11
N_PID = 12

# ---- gains (N_PID, NG) float64 columns
G_KP, G_KI, G_KD, G_KFF, G_ILIMIT, G_OLIMIT, G_FILT = 0, 1, 2, 3, 4, 5, 6
G_B0, G_B1, G_B2, G_A1, G_A2 = 7, 8, 9, 10, 11
NG = 12

# ---- cfg (NC,) float64
C_POS_DIV, C_ATT_DIV, C_POS_DT, C_ATT_DT = 0, 1, 2, 3
C_THRUST_BASE, C_THRUST_MIN, C_THRUST_SCALE, C_RP_LIMIT = 4, 5, 6, 7
C_WDT_LEVEL, C_WDT_LOCK, C_FS_VEL_FF = 8, 9, 10
NC = 11


class Mode(IntEnum):
    """What is in charge of a drone (``Firmware.mode``)."""

    IDLE = 0  # motors off: HL idle (null setpoint) or nothing commanded yet
    HL = 1  # high-level commander flying or landing a plan
    STREAM_POSITION = 2
    STREAM_VELOCITY = 3
    STREAM_FULLSTATE = 4
    STREAM_STOP = 5  # a streamed stop setpoint: motors off
    LEVEL_OUT = 6  # watchdog: no streaming setpoint for > 0.5 s
    LOCKED = 7  # watchdog timeout or crash: motors off until reset


# --------------------------------------------------------------------------- config
@dataclass(frozen=True)
class PidGains:
    """Gains of one firmware PID: output = kp e + ki integral(e) - kd d(measured)/dt + kff
    desired; ``i_limit`` clamps the integral of the error (0 = none); ``filter_hz`` is the
    cutoff of the derivative's 2nd-order low-pass (0 = off)."""

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    kff: float = 0.0
    i_limit: float = 5000.0
    filter_hz: float = 0.0


@dataclass(frozen=True)
class FirmwareConfig:
    """Firmware parameters; the defaults are crazyflie-firmware's CF2 defaults.

    Units: Hz, seconds, degrees (``roll_pitch_limit_deg``), m/s, PWM units (thrust).
    """

    rate_hz: float = 500.0
    watchdog_level_out_s: float = 0.5
    watchdog_lock_s: float = 2.0
    thrust_base: float = 36000.0
    thrust_min: float = 20000.0
    thrust_scale: float = 1000.0
    roll_pitch_limit_deg: float = 20.0
    roll_pitch_limit_overhead: float = 1.10
    vel_max_xy: float = 1.0
    vel_max_z: float = 1.0
    vel_max_overhead: float = 1.10
    fullstate_velocity_feedforward: bool = False
    pid_x: PidGains = field(default_factory=lambda: PidGains(2.0, filter_hz=20.0))
    pid_y: PidGains = field(default_factory=lambda: PidGains(2.0, filter_hz=20.0))
    pid_z: PidGains = field(default_factory=lambda: PidGains(2.0, 0.5, filter_hz=20.0))
    pid_vx: PidGains = field(default_factory=lambda: PidGains(25.0, 1.0, filter_hz=20.0))
    pid_vy: PidGains = field(default_factory=lambda: PidGains(25.0, 1.0, filter_hz=20.0))
    pid_vz: PidGains = field(default_factory=lambda: PidGains(25.0, 15.0, filter_hz=20.0))
    pid_roll: PidGains = field(default_factory=lambda: PidGains(6.0, 3.0, i_limit=20.0))
    pid_pitch: PidGains = field(default_factory=lambda: PidGains(6.0, 3.0, i_limit=20.0))
    pid_yaw: PidGains = field(default_factory=lambda: PidGains(6.0, 1.0, 0.35, i_limit=360.0))
    pid_roll_rate: PidGains = field(
        default_factory=lambda: PidGains(250.0, 500.0, 2.5, i_limit=33.3)
    )
    pid_pitch_rate: PidGains = field(
        default_factory=lambda: PidGains(250.0, 500.0, 2.5, i_limit=33.3)
    )
    pid_yaw_rate: PidGains = field(default_factory=lambda: PidGains(120.0, 16.7, i_limit=166.7))

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz >= 100.0):
            raise ValueError(f"FirmwareConfig.rate_hz must be >= 100 Hz, got {self.rate_hz!r}")
        if not 0.0 < self.watchdog_level_out_s < self.watchdog_lock_s:
            raise ValueError(
                "FirmwareConfig.watchdog_level_out_s must be > 0 and < watchdog_lock_s, got "
                f"{self.watchdog_level_out_s!r} and {self.watchdog_lock_s!r}"
            )

    @property
    def pos_div(self) -> int:
        """Ticks per position-loop / HL run."""
        return max(1, round(self.rate_hz / 100.0))

    @property
    def att_div(self) -> int:
        """Ticks per attitude/rate-loop run."""
        return max(1, round(self.rate_hz / 500.0))


def lpf2p_coeffs(sample_hz: float, cutoff_hz: float) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of the firmware's 2nd-order Butterworth low-pass."""
    ohm = math.tan(math.pi * cutoff_hz / sample_hz)
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    a1 = 2.0 * (ohm * ohm - 1.0) / c
    a2 = (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
    return b0, 2.0 * b0, b0, a1, a2


def build_gains(config: FirmwareConfig) -> np.ndarray:
    """The (N_PID, NG) gain table used by the kernel (output limits included)."""
    pos_hz = config.rate_hz / config.pos_div
    att_hz = config.rate_hz / config.att_div
    rows = [
        (config.pid_x, config.vel_max_xy * config.vel_max_overhead, pos_hz),
        (config.pid_y, config.vel_max_xy * config.vel_max_overhead, pos_hz),
        (config.pid_z, max(config.vel_max_z, 0.5) * config.vel_max_overhead, pos_hz),
        (config.pid_vx, config.roll_pitch_limit_deg * config.roll_pitch_limit_overhead, pos_hz),
        (config.pid_vy, config.roll_pitch_limit_deg * config.roll_pitch_limit_overhead, pos_hz),
        (config.pid_vz, PWM_MAX / 2.0 / config.thrust_scale, pos_hz),
        (config.pid_roll, 0.0, att_hz),
        (config.pid_pitch, 0.0, att_hz),
        (config.pid_yaw, 0.0, att_hz),
        (config.pid_roll_rate, 0.0, att_hz),
        (config.pid_pitch_rate, 0.0, att_hz),
        (config.pid_yaw_rate, 0.0, att_hz),
    ]
    gains = np.zeros((N_PID, NG))
    for k, (g, out_limit, sample_hz) in enumerate(rows):
        gains[k, G_KP : G_KFF + 1] = (g.kp, g.ki, g.kd, g.kff)
        gains[k, G_ILIMIT] = g.i_limit
        gains[k, G_OLIMIT] = out_limit
        if g.filter_hz > 0.0:
            gains[k, G_FILT] = 1.0
            gains[k, G_B0 : G_A2 + 1] = lpf2p_coeffs(sample_hz, g.filter_hz)
    return gains


def build_cfg(config: FirmwareConfig) -> np.ndarray:
    """The (NC,) scalar configuration array used by the kernel."""
    cfg = np.zeros(NC)
    cfg[C_POS_DIV] = config.pos_div
    cfg[C_ATT_DIV] = config.att_div
    cfg[C_POS_DT] = config.pos_div / config.rate_hz
    cfg[C_ATT_DT] = config.att_div / config.rate_hz
    cfg[C_THRUST_BASE] = config.thrust_base
    cfg[C_THRUST_MIN] = config.thrust_min
    cfg[C_THRUST_SCALE] = config.thrust_scale
    cfg[C_RP_LIMIT] = config.roll_pitch_limit_deg
    cfg[C_WDT_LEVEL] = config.watchdog_level_out_s
    cfg[C_WDT_LOCK] = config.watchdog_lock_s
    cfg[C_FS_VEL_FF] = 1.0 if config.fullstate_velocity_feedforward else 0.0
    return cfg


# --------------------------------------------------------------------------- pure kernels
# Performance notes: the per-drone code below is scalar and allocation free. It reads and
# writes the state arrays element by element (no slices: a slice is a new array object with
# reference counting, which made the tick 3-4x slower), and the only scratch it needs (the
# 11 values of a high-level plan evaluation) lives in the drone's own ``F_EV`` columns. The
# arithmetic is the same, operation for operation, as the straightforward version it
# replaced, so results are bit-identical. No ``fastmath``: it would let LLVM reorder
# floating-point sums and break bit-identical results across code changes and machines.
@njit(cache=True, error_model="numpy", inline="always")
def cap_angle_deg(angle: float) -> float:
    """Wrap an angle (deg) into [-180, 180] like the firmware's capAngle."""
    while angle > 180.0:
        angle -= 360.0
    while angle < -180.0:
        angle += 360.0
    return angle


@njit(cache=True, error_model="numpy", inline="always")
def saturate_int16(value: float) -> float:
    """Saturate to +-32767 and truncate toward zero (the firmware's int16 cast)."""
    if value > 32767.0:
        return 32767.0
    if value < -32767.0:
        return -32767.0
    return float(int(value))


@njit(cache=True, error_model="numpy", inline="always")
def _pid(
    st: np.ndarray,
    row: int,
    col: int,
    gains: np.ndarray,
    k: int,
    desired: float,
    measured: float,
    dt: float,
    is_yaw: bool,
) -> float:
    """One firmware ``pidUpdate`` on PID state ``st[row, col:col + 4]`` with gains
    ``gains[k]`` (see :func:`pid_update`); scalar, no array views."""
    error = desired - measured
    if is_yaw:
        if error > 180.0:
            error -= 360.0
        elif error < -180.0:
            error += 360.0
    output = gains[k, G_KP] * error
    delta = -(measured - st[row, col + 1])
    if is_yaw:
        if delta > 180.0:
            delta -= 360.0
        elif delta < -180.0:
            delta += 360.0
    deriv = delta / dt
    if gains[k, G_FILT] != 0.0:
        s2 = st[row, col + 2]
        s3 = st[row, col + 3]
        d0 = deriv - s2 * gains[k, G_A1] - s3 * gains[k, G_A2]
        if not math.isfinite(d0):
            d0 = deriv
        filtered = d0 * gains[k, G_B0] + s2 * gains[k, G_B1] + s3 * gains[k, G_B2]
        st[row, col + 3] = s2
        st[row, col + 2] = d0
        deriv = filtered
    if math.isnan(deriv):
        deriv = 0.0
    output += gains[k, G_KD] * deriv
    integral = st[row, col] + error * dt
    limit = gains[k, G_ILIMIT]
    if limit != 0.0:
        integral = min(max(integral, -limit), limit)
    st[row, col] = integral
    output += gains[k, G_KI] * integral + gains[k, G_KFF] * desired
    olimit = gains[k, G_OLIMIT]
    if olimit != 0.0:
        output = min(max(output, -olimit), olimit)
    st[row, col + 1] = measured
    return output


@njit(cache=True, error_model="numpy")
def pid_update(
    state: np.ndarray,
    gains: np.ndarray,
    desired: float,
    measured: float,
    dt: float,
    is_yaw: bool,
) -> float:
    """One firmware ``pidUpdate`` step.

    ``state`` (4,) is updated in place: integral of the error, previous measurement, two
    low-pass delay elements. ``gains`` (NG,) is one row of the gain table. ``dt`` in s.
    For yaw angles (deg) the error and the measurement change are wrapped to +-180.
    Output = kp e + ki integral(e) - kd d(measured)/dt + kff desired, the integral
    clamped to ``iLimit``, the output to ``oLimit`` (0 = no limit).
    """
    return _pid(
        state.reshape((1, 4)), 0, 0, gains.reshape((1, NG)), 0, desired, measured, dt, is_yaw
    )


@njit(cache=True, error_model="numpy", inline="always")
def _mix(thrust: float, roll: float, pitch: float, yaw: float, out: np.ndarray, i: int) -> None:
    """The legacy mixer into ``out[i, 0:4]`` (see :func:`mix_legacy`)."""
    r = float(int(roll / 2.0))
    p = float(int(pitch / 2.0))
    m0 = float(int(thrust - r + p + yaw))
    m1 = float(int(thrust - r - p - yaw))
    m2 = float(int(thrust + r - p + yaw))
    m3 = float(int(thrust + r + p - yaw))
    highest = max(max(m0, m1), max(m2, m3))
    reduction = highest - PWM_MAX if highest > PWM_MAX else 0.0
    out[i, 0] = max(m0 - reduction, 0.0)
    out[i, 1] = max(m1 - reduction, 0.0)
    out[i, 2] = max(m2 - reduction, 0.0)
    out[i, 3] = max(m3 - reduction, 0.0)


@njit(cache=True, error_model="numpy")
def mix_legacy(thrust: float, roll: float, pitch: float, yaw: float, out: np.ndarray) -> None:
    """Legacy x-quadrotor mixer: control (PWM units, int16 roll/pitch/yaw) -> ``out`` (4,)
    PWM of M1..M4, shifted down together if one exceeds 65535, clipped at 0."""
    _mix(thrust, roll, pitch, yaw, out.reshape((1, 4)), 0)


@njit(cache=True, error_model="numpy", inline="always")
def _reset_pid(fw_f: np.ndarray, i: int, k: int, actual: float) -> None:
    fw_f[i, F_PID + 4 * k] = 0.0
    fw_f[i, F_PID + 4 * k + 1] = actual


@njit(cache=True, error_model="numpy")
def _reset_all_pids(fw_f: np.ndarray, est: np.ndarray, i: int) -> None:
    """controllerResetAllPids: position/velocity and attitude/rate PIDs, attitude setpoint."""
    roll = math.degrees(est[i, 6])
    pitch = -math.degrees(est[i, 7])
    yaw = math.degrees(est[i, 8])
    _reset_pid(fw_f, i, PID_X, est[i, 0])
    _reset_pid(fw_f, i, PID_Y, est[i, 1])
    _reset_pid(fw_f, i, PID_Z, est[i, 2])
    _reset_pid(fw_f, i, PID_VX, 0.0)
    _reset_pid(fw_f, i, PID_VY, 0.0)
    _reset_pid(fw_f, i, PID_VZ, 0.0)
    _reset_pid(fw_f, i, PID_ROLL_RATE, 0.0)
    _reset_pid(fw_f, i, PID_PITCH_RATE, 0.0)
    _reset_pid(fw_f, i, PID_YAW_RATE, 0.0)
    _reset_pid(fw_f, i, PID_ROLL, roll)
    _reset_pid(fw_f, i, PID_PITCH, pitch)
    _reset_pid(fw_f, i, PID_YAW, yaw)
    fw_f[i, F_ATT_DES] = roll
    fw_f[i, F_ATT_DES + 1] = pitch


@njit(cache=True, error_model="numpy")
def hl_eval(
    fw_f: np.ndarray,
    fw_i: np.ndarray,
    plan_coef: np.ndarray,
    traj_coef: np.ndarray,
    traj_dur: np.ndarray,
    traj_table: np.ndarray,
    i: int,
    t: float,
    out: np.ndarray,
) -> bool:
    """Evaluate drone ``i``'s current HL plan at time ``t`` (s) into ``out`` (11,): position,
    velocity, acceleration, yaw, yaw rate. Returns False when nothing is planned (IDLE or
    DISABLED). Does not change the planner state."""
    state = fw_i[i, I_HL_STATE]
    if state != HL_FLYING and state != HL_LANDING:
        return False
    if fw_i[i, I_HL_TYPE] == PLAN_PLANNED:
        piece_eval(plan_coef[i], fw_f[i, F_PLAN_DUR], t - fw_f[i, F_PLAN_T0], out)
    else:
        tid = fw_i[i, I_TRAJ_ID]
        trajectory_eval(
            traj_coef[i],
            traj_dur[i],
            traj_table[i, tid, 0],
            traj_table[i, tid, 1],
            t - fw_f[i, F_TRAJ_T0],
            fw_f[i, F_TRAJ_SCALE],
            fw_i[i, I_TRAJ_REVERSED] != 0,
            fw_f[i, F_TRAJ_SHIFT : F_TRAJ_SHIFT + 3],
            out,
        )
    return True


@njit(cache=True, error_model="numpy", inline="always")
def _poly(c: np.ndarray, i: int, axis: int, t: float) -> tuple[float, float, float]:
    """Position, velocity, acceleration of polynomial ``c[i, axis]`` at t (as poly_eval)."""
    n = c.shape[2]
    p = 0.0
    v = 0.0
    a = 0.0
    for k in range(n - 1, -1, -1):
        p = p * t + c[i, axis, k]
    for k in range(n - 1, 0, -1):
        v = v * t + k * c[i, axis, k]
    for k in range(n - 1, 1, -1):
        a = a * t + k * (k - 1) * c[i, axis, k]
    return p, v, a


@njit(cache=True, error_model="numpy")
def _plan_eval_scratch(fw_f: np.ndarray, plan_coef: np.ndarray, i: int, t: float) -> None:
    """``piece_eval`` of drone ``i``'s planned piece (every go_to, takeoff, land) at time
    ``t`` s into its scratch columns ``fw_f[i, F_EV:F_EV + 11]``, without array views."""
    duration = fw_f[i, F_PLAN_DUR]
    local = t - fw_f[i, F_PLAN_T0]
    if local >= duration:  # hold the end, zero derivatives
        for k in range(3):
            p, _, _ = _poly(plan_coef, i, k, duration)
            fw_f[i, F_EV + k] = p
            fw_f[i, F_EV + 3 + k] = 0.0
            fw_f[i, F_EV + 6 + k] = 0.0
        p, _, _ = _poly(plan_coef, i, 3, duration)
        fw_f[i, F_EV + 9] = p
        fw_f[i, F_EV + 10] = 0.0
        return
    local = max(local, 0.0)
    for k in range(3):
        p, v, a = _poly(plan_coef, i, k, local)
        fw_f[i, F_EV + k] = p
        fw_f[i, F_EV + 3 + k] = v
        fw_f[i, F_EV + 6 + k] = a
    p, v, _ = _poly(plan_coef, i, 3, local)
    fw_f[i, F_EV + 9] = p
    fw_f[i, F_EV + 10] = v


@njit(cache=True, error_model="numpy", inline="always")
def _write_null_setpoint(fw_f: np.ndarray, fw_i: np.ndarray, i: int, kind: int) -> None:
    for c in range(F_SP_POS, F_SP_THRUST + 1):
        fw_f[i, c] = 0.0
    fw_i[i, I_SP_KIND] = kind
    fw_i[i, I_MODE_X] = MODE_DISABLE
    fw_i[i, I_MODE_Y] = MODE_DISABLE
    fw_i[i, I_MODE_Z] = MODE_DISABLE
    fw_i[i, I_MODE_YAW] = MODE_DISABLE
    fw_i[i, I_MODE_RP] = MODE_DISABLE


@njit(cache=True, error_model="numpy")
def _hl_step(fw_f, fw_i, plan_coef, traj_coef, traj_dur, traj_table, est, i, now) -> None:
    """The HL commander's 100 Hz step: evaluate the plan, end landings, write the setpoint
    at HL priority when allowed."""
    state = fw_i[i, I_HL_STATE]
    if state == HL_IDLE or state == HL_DISABLED:
        for a in range(3):
            fw_f[i, F_HL_POS + a] = est[i, a]
            fw_f[i, F_HL_VEL + a] = est[i, 3 + a]
        fw_f[i, F_HL_YAW] = est[i, 8]
        if state == HL_IDLE and fw_i[i, I_PRIORITY] <= PRIO_HL:
            _write_null_setpoint(fw_f, fw_i, i, KIND_NULL)
            fw_f[i, F_SP_TIME] = now
            fw_i[i, I_PRIORITY] = PRIO_HL
        return
    if fw_i[i, I_HL_TYPE] == PLAN_PLANNED:
        _plan_eval_scratch(fw_f, plan_coef, i, now)
    else:  # an uploaded trajectory (rare: views are fine here)
        hl_eval(fw_f, fw_i, plan_coef, traj_coef, traj_dur, traj_table, i, now,
                fw_f[i, F_EV : F_EV + 11])  # fmt: skip
    if state == HL_LANDING and now - fw_f[i, F_PLAN_T0] >= fw_f[i, F_PLAN_DUR]:
        fw_i[i, I_HL_STATE] = HL_IDLE
        fw_i[i, I_EVENTS] |= EV_LANDED
        fw_f[i, F_EVENT_TIME] = now
    for a in range(3):
        fw_f[i, F_HL_POS + a] = fw_f[i, F_EV + a]
        fw_f[i, F_HL_VEL + a] = fw_f[i, F_EV + 3 + a]
    fw_f[i, F_HL_YAW] = fw_f[i, F_EV + 9]
    if fw_i[i, I_PRIORITY] <= PRIO_HL:
        for a in range(9):  # position, velocity, acceleration
            fw_f[i, F_SP_POS + a] = fw_f[i, F_EV + a]
        fw_f[i, F_SP_YAW] = fw_f[i, F_EV + 9]
        fw_f[i, F_SP_YAWRATE] = fw_f[i, F_EV + 10]
        fw_f[i, F_SP_ROLL] = 0.0
        fw_f[i, F_SP_PITCH] = 0.0
        fw_f[i, F_SP_THRUST] = 0.0
        fw_f[i, F_SP_TIME] = now
        fw_i[i, I_SP_KIND] = KIND_HL
        fw_i[i, I_MODE_X] = MODE_ABS
        fw_i[i, I_MODE_Y] = MODE_ABS
        fw_i[i, I_MODE_Z] = MODE_ABS
        fw_i[i, I_MODE_YAW] = MODE_ABS
        fw_i[i, I_MODE_RP] = MODE_DISABLE
        fw_i[i, I_PRIORITY] = PRIO_HL


@njit(cache=True, error_model="numpy")
def _position_controller(fw_f, fw_i, gains, cfg, est, i, mx, my, mz) -> None:
    """positionController + velocityController (100 Hz): sets the roll/pitch setpoint (deg,
    legacy sign) and the thrust (PWM units)."""
    dt = cfg[C_POS_DT]
    yaw = est[i, 8]
    cy = math.cos(yaw)
    sy = math.sin(yaw)
    spx = fw_f[i, F_SP_POS]
    spy = fw_f[i, F_SP_POS + 1]
    gvx = fw_f[i, F_SP_VEL]
    gvy = fw_f[i, F_SP_VEL + 1]
    vsx = gvx
    vsy = gvy
    vsz = fw_f[i, F_SP_VEL + 2]
    pid0 = F_PID
    if mx == MODE_ABS:
        setp_bx = spx * cy + spy * sy
        state_bx = est[i, 0] * cy + est[i, 1] * sy
        vsx = _pid(fw_f, i, pid0 + 4 * PID_X, gains, PID_X, setp_bx, state_bx, dt, False)
    else:
        vsx = gvx * cy + gvy * sy
    if my == MODE_ABS:
        setp_by = -spx * sy + spy * cy
        state_by = -est[i, 0] * sy + est[i, 1] * cy
        vsy = _pid(fw_f, i, pid0 + 4 * PID_Y, gains, PID_Y, setp_by, state_by, dt, False)
    else:
        vsy = gvy * cy - gvx * sy
    if mz == MODE_ABS:
        vsz = _pid(fw_f, i, pid0 + 4 * PID_Z, gains, PID_Z, fw_f[i, F_SP_POS + 2], est[i, 2],
                   dt, False)  # fmt: skip
    if cfg[C_FS_VEL_FF] != 0.0 and fw_i[i, I_SP_KIND] == KIND_FULLSTATE:
        if mx == MODE_ABS:
            vsx += gvx * cy + gvy * sy
        if my == MODE_ABS:
            vsy += gvy * cy - gvx * sy
        if mz == MODE_ABS:
            vsz += fw_f[i, F_SP_VEL + 2]
    # velocity controller
    bvx = est[i, 3] * cy + est[i, 4] * sy
    bvy = -est[i, 3] * sy + est[i, 4] * cy
    lim = cfg[C_RP_LIMIT]
    pitch = -_pid(fw_f, i, pid0 + 4 * PID_VX, gains, PID_VX, vsx, bvx, dt, False)
    roll = -_pid(fw_f, i, pid0 + 4 * PID_VY, gains, PID_VY, vsy, bvy, dt, False)
    fw_f[i, F_ATT_DES] = min(max(roll, -lim), lim)
    fw_f[i, F_ATT_DES + 1] = min(max(pitch, -lim), lim)
    raw = _pid(fw_f, i, pid0 + 4 * PID_VZ, gains, PID_VZ, vsz, est[i, 5], dt, False)
    thrust = raw * cfg[C_THRUST_SCALE] + cfg[C_THRUST_BASE]
    if thrust < cfg[C_THRUST_MIN]:
        thrust = cfg[C_THRUST_MIN]
    fw_f[i, F_ACT_THRUST] = min(max(thrust, 0.0), PWM_MAX)


@njit(cache=True, error_model="numpy", inline="always")
def _motors_off(fw_i: np.ndarray, pwm_out: np.ndarray, i: int) -> None:
    for m in range(4):
        pwm_out[i, m] = 0.0
    fw_i[i, I_MOTORS_ON] = 0


@njit(cache=True, error_model="numpy")
def _drone_tick(
    fw_f, fw_i, plan_coef, traj_coef, traj_dur, traj_table, gains, cfg, est, now, pwm_out, i
) -> None:
    tick = fw_i[i, I_TICK]
    fw_i[i, I_TICK] = tick + 1
    if fw_i[i, I_LOCKED] != 0:
        _motors_off(fw_i, pwm_out, i)
        return
    run_pos = tick % int(cfg[C_POS_DIV]) == 0
    run_att = tick % int(cfg[C_ATT_DIV]) == 0
    if run_pos:
        _hl_step(fw_f, fw_i, plan_coef, traj_coef, traj_dur, traj_table, est, i, now)

    # supervisor watchdog (streaming only, motors on)
    level = False
    if fw_i[i, I_PRIORITY] == PRIO_STREAM and fw_i[i, I_MOTORS_ON] != 0:
        inactive = now - fw_f[i, F_SP_TIME]
        if inactive > cfg[C_WDT_LOCK]:
            fw_i[i, I_LOCKED] = 1
            fw_i[i, I_LEVEL_OUT] = 0
            fw_i[i, I_EVENTS] |= EV_LOCKED
            fw_f[i, F_EVENT_TIME] = now
            _motors_off(fw_i, pwm_out, i)
            return
        level = inactive > cfg[C_WDT_LEVEL]
    if level and fw_i[i, I_LEVEL_OUT] == 0:
        fw_i[i, I_EVENTS] |= EV_LEVEL_OUT
        fw_f[i, F_EVENT_TIME] = now
    fw_i[i, I_LEVEL_OUT] = 1 if level else 0

    # effective setpoint modes (supervisorOverrideSetpoint)
    mx = fw_i[i, I_MODE_X]
    my = fw_i[i, I_MODE_Y]
    mz = fw_i[i, I_MODE_Z]
    myaw = fw_i[i, I_MODE_YAW]
    mrp = fw_i[i, I_MODE_RP]
    sp_roll = fw_f[i, F_SP_ROLL]
    sp_pitch = fw_f[i, F_SP_PITCH]
    yaw_rate = fw_f[i, F_SP_YAWRATE]
    if level:
        mx = MODE_DISABLE
        my = MODE_DISABLE
        mrp = MODE_ABS
        myaw = MODE_VELOCITY
        sp_roll = 0.0
        sp_pitch = 0.0
        yaw_rate = 0.0
    packed = mx + 3 * my + 9 * mz + 27 * myaw + 81 * mrp
    if packed != fw_i[i, I_PREV_MODES]:
        _reset_all_pids(fw_f, est, i)
        fw_i[i, I_PREV_MODES] = packed

    att_dt = cfg[C_ATT_DT]
    if run_att:
        if myaw == MODE_VELOCITY:
            fw_f[i, F_ATT_DES + 2] = cap_angle_deg(
                fw_f[i, F_ATT_DES + 2] + math.degrees(yaw_rate) * att_dt
            )
        elif myaw == MODE_ABS:
            fw_f[i, F_ATT_DES + 2] = math.degrees(fw_f[i, F_SP_YAW])
        fw_f[i, F_ATT_DES + 2] = cap_angle_deg(fw_f[i, F_ATT_DES + 2])
    if run_pos:
        _position_controller(fw_f, fw_i, gains, cfg, est, i, mx, my, mz)
    if mz == MODE_DISABLE:
        fw_f[i, F_ACT_THRUST] = fw_f[i, F_SP_THRUST]
    if run_att:
        if mx == MODE_DISABLE or my == MODE_DISABLE:
            fw_f[i, F_ATT_DES] = math.degrees(sp_roll)
            fw_f[i, F_ATT_DES + 1] = -math.degrees(sp_pitch)
        roll = math.degrees(est[i, 6])
        pitch = -math.degrees(est[i, 7])
        yaw = math.degrees(est[i, 8])
        p0 = F_PID
        rr = _pid(fw_f, i, p0 + 4 * PID_ROLL, gains, PID_ROLL, fw_f[i, F_ATT_DES], roll,
                  att_dt, False)  # fmt: skip
        pr = _pid(fw_f, i, p0 + 4 * PID_PITCH, gains, PID_PITCH, fw_f[i, F_ATT_DES + 1], pitch,
                  att_dt, False)  # fmt: skip
        yr = _pid(fw_f, i, p0 + 4 * PID_YAW, gains, PID_YAW, fw_f[i, F_ATT_DES + 2], yaw,
                  att_dt, True)  # fmt: skip
        fw_f[i, F_RATE_DES] = rr
        fw_f[i, F_RATE_DES + 1] = pr
        fw_f[i, F_RATE_DES + 2] = yr
        gx = math.degrees(est[i, 9])
        gy = -math.degrees(est[i, 10])
        gz = math.degrees(est[i, 11])
        fw_f[i, F_CTRL] = saturate_int16(
            _pid(fw_f, i, p0 + 4 * PID_ROLL_RATE, gains, PID_ROLL_RATE, rr, gx, att_dt, False)
        )
        fw_f[i, F_CTRL + 1] = saturate_int16(
            _pid(fw_f, i, p0 + 4 * PID_PITCH_RATE, gains, PID_PITCH_RATE, pr, gy, att_dt, False)
        )
        fw_f[i, F_CTRL + 2] = -saturate_int16(
            _pid(fw_f, i, p0 + 4 * PID_YAW_RATE, gains, PID_YAW_RATE, yr, gz, att_dt, False)
        )
    thrust = fw_f[i, F_ACT_THRUST]
    if thrust == 0.0:
        fw_f[i, F_CTRL] = 0.0
        fw_f[i, F_CTRL + 1] = 0.0
        fw_f[i, F_CTRL + 2] = 0.0
        _reset_all_pids(fw_f, est, i)
        fw_f[i, F_ATT_DES + 2] = math.degrees(est[i, 8])
        _motors_off(fw_i, pwm_out, i)
        return
    _mix(thrust, fw_f[i, F_CTRL], fw_f[i, F_CTRL + 1], fw_f[i, F_CTRL + 2], pwm_out, i)
    on = pwm_out[i, 0] > 0.0 or pwm_out[i, 1] > 0.0 or pwm_out[i, 2] > 0.0 or pwm_out[i, 3] > 0.0
    fw_i[i, I_MOTORS_ON] = 1 if on else 0


@njit(cache=True, error_model="numpy")
def firmware_tick_range(
    fw_f, fw_i, plan_coef, traj_coef, traj_dur, traj_table, gains, cfg, est, now, pwm_out,
    lo: int, hi: int,
) -> None:  # fmt: skip
    """:func:`firmware_tick` for drones ``lo .. hi - 1`` only (one world of a batch)."""
    for i in range(lo, hi):
        _drone_tick(
            fw_f, fw_i, plan_coef, traj_coef, traj_dur, traj_table, gains, cfg, est, now,
            pwm_out, i,
        )  # fmt: skip


@njit(cache=True, error_model="numpy")
def firmware_tick(
    fw_f: np.ndarray,
    fw_i: np.ndarray,
    plan_coef: np.ndarray,
    traj_coef: np.ndarray,
    traj_dur: np.ndarray,
    traj_table: np.ndarray,
    gains: np.ndarray,
    cfg: np.ndarray,
    est: np.ndarray,
    now: float,
    pwm_out: np.ndarray,
) -> None:
    """Advance the firmware of all N drones by one tick (1 / rate_hz s) at time ``now``.

    Signature: ``firmware_tick(fw_f, fw_i, plan_coef, traj_coef, traj_dur, traj_table,
    gains, cfg, est, now, pwm_out)``; the first eight are ``Firmware.state_arrays()``:

    * ``fw_f`` (N, NF) float64 and ``fw_i`` (N, NI) int64: per-drone state (``F_*``/``I_*``
      column constants of this module), updated in place;
    * ``plan_coef`` (N, 4, 8) float64: the HL's planned polynomial (x, y, z, yaw);
    * ``traj_coef`` (N, MAX_PIECES, 4, 8), ``traj_dur`` (N, MAX_PIECES) float64 and
      ``traj_table`` (N, NUM_TRAJECTORY_DEFINITIONS, 2) int64 (offset, n_pieces):
      trajectory memory (read only here);
    * ``gains`` (N_PID, NG), ``cfg`` (NC,) float64: configuration (read only);
    * ``est`` (N, 12) float64: state estimates (module docstring), ``now`` in s;
    * ``pwm_out`` (N, 4) float64: written with the PWM of M1..M4 (0..65535).

    Callable from Python or from another ``@njit`` function; allocates nothing.
    """
    firmware_tick_range(fw_f, fw_i, plan_coef, traj_coef, traj_dur, traj_table, gains, cfg,
                        est, now, pwm_out, 0, fw_f.shape[0])  # fmt: skip


# --------------------------------------------------------------------------- Python API
_STREAM_KIND_TO_MODE = {
    KIND_POSITION: Mode.STREAM_POSITION,
    KIND_VELOCITY: Mode.STREAM_VELOCITY,
    KIND_FULLSTATE: Mode.STREAM_FULLSTATE,
    KIND_STOP: Mode.STREAM_STOP,
    KIND_NULL: Mode.STREAM_STOP,
    KIND_HL: Mode.STREAM_POSITION,
}


class Firmware:
    """The firmware of ``n`` simulated Crazyflies, as a struct of arrays.

    ``groups`` (n,) ints 0..255: each drone's HL group bitmask (default 0 = no group).
    After construction all drones are on the ground, motors off, HL planner idle.
    Times (``now``) are simulated seconds; ``est`` is (n, 12) as in the module docstring.
    """

    def __init__(self, n: int, config: FirmwareConfig | None = None, groups=None) -> None:
        if not (isinstance(n, (int, np.integer)) and n >= 1):
            raise ValueError(f"Firmware.n must be an int >= 1, got {n!r}")
        self.n = int(n)
        self.config = config if config is not None else FirmwareConfig()
        self._gains = build_gains(self.config)
        self._cfg = build_cfg(self.config)
        self._fw_f = np.zeros((self.n, NF))
        self._fw_i = np.zeros((self.n, NI), dtype=np.int64)
        self._plan_coef = np.zeros((self.n, 4, 8))
        self._traj_coef = np.zeros((self.n, MAX_PIECES, 4, 8))
        self._traj_dur = np.zeros((self.n, MAX_PIECES))
        self._traj_table = np.zeros((self.n, NUM_TRAJECTORY_DEFINITIONS, 2), dtype=np.int64)
        self._trajs: list[dict[int, tuple[np.ndarray, np.ndarray]]] = [{} for _ in range(self.n)]
        self._pwm = np.zeros((self.n, 4))
        self.events: list[tuple[float, int, str]] = []
        self._groups = np.zeros(self.n, dtype=np.int64)
        if groups is not None:
            g = np.asarray(groups)
            if g.shape != (self.n,) or not np.all((g >= 0) & (g <= 255)):
                raise ValueError(f"Firmware.groups must be ({self.n},) ints in 0..255, got {g!r}")
            self._groups[:] = g.astype(np.int64)
        self.reset(np.zeros((self.n, 3)))

    # ------------------------------------------------------------------ state
    def reset(self, pos, yaw=None, flying=None) -> None:
        """Reset every drone (also unlocks, clears trajectory memory and events).

        ``pos`` (n, 3) m, ``yaw`` (n,) rad (default 0), ``flying`` (n,) bool (default all
        False): a flying drone hovers at ``pos``/``yaw`` under the high-level commander
        (planner FLYING, holding that point); the others are on the ground, motors off.
        """
        pos = self._check_array(pos, (self.n, 3), "pos")
        yaw = np.zeros(self.n) if yaw is None else self._check_array(yaw, (self.n,), "yaw")
        flying = (
            np.zeros(self.n, dtype=bool)
            if flying is None
            else np.asarray(flying, dtype=bool).reshape(self.n)
        )
        self._fw_f[:] = 0.0
        self._fw_i[:] = 0
        self._plan_coef[:] = 0.0
        self._traj_coef[:] = 0.0
        self._traj_dur[:] = 0.0
        self._traj_table[:] = 0
        self._trajs = [{} for _ in range(self.n)]
        self.events = []
        self._fw_i[:, I_GROUP] = self._groups
        self._fw_i[:, I_PREV_MODES] = -1
        self._fw_f[:, F_HL_POS : F_HL_POS + 3] = pos
        self._fw_f[:, F_HL_YAW] = yaw
        self._fw_f[:, F_ATT_DES + 2] = np.degrees(yaw)
        self._fw_f[:, F_TRAJ_SCALE] = 1.0
        for i in np.flatnonzero(flying):
            self._plan_coef[i, :3, 0] = pos[i]
            self._plan_coef[i, 3, 0] = yaw[i]
            self._fw_f[i, F_PLAN_T0] = 0.0
            self._fw_f[i, F_PLAN_DUR] = 1.0
            self._fw_i[i, I_HL_STATE] = HL_FLYING
            self._fw_i[i, I_HL_TYPE] = PLAN_PLANNED
            self._fw_i[i, I_PRIORITY] = PRIO_HL

    def state_arrays(self) -> tuple[np.ndarray, ...]:
        """(fw_f, fw_i, plan_coef, traj_coef, traj_dur, traj_table, gains, cfg): the arrays
        passed to :func:`firmware_tick` (live views: the kernel updates them in place)."""
        return (
            self._fw_f,
            self._fw_i,
            self._plan_coef,
            self._traj_coef,
            self._traj_dur,
            self._traj_table,
            self._gains,
            self._cfg,
        )

    def tick(self, now: float, est) -> np.ndarray:
        """One firmware tick for all drones at ``now`` s; returns PWM (n, 4) of M1..M4."""
        est = self._check_est(est)
        firmware_tick(*self.state_arrays(), est, float(now), self._pwm)
        self.poll_events()
        return self._pwm.copy()

    def poll_events(self) -> None:
        """Move events raised inside the kernel (landed, level-out, locked) to ``events``.
        Called by :meth:`tick`; call it after running the kernel from a fused loop."""
        flags = self._fw_i[:, I_EVENTS]
        if not flags.any():
            return
        for i in np.flatnonzero(flags):
            t = float(self._fw_f[i, F_EVENT_TIME])
            f = int(flags[i])
            if f & EV_LANDED:
                self.events.append((t, int(i), "landed: high-level planner idle, motors off"))
            if f & EV_LEVEL_OUT:
                self.events.append((t, int(i), "watchdog: no setpoint for 0.5 s, levelling out"))
            if f & EV_LOCKED:
                self.events.append((t, int(i), "watchdog: no setpoint for 2 s, motors off, locked"))
        flags[:] = 0

    def lock(self, drone: int, now: float = float("nan"), reason: str = "crash") -> None:
        """Switch drone's motors off and lock it until :meth:`reset` (e.g. after a crash)."""
        self._check_drone(drone)
        self._fw_i[drone, I_LOCKED] = 1
        self._fw_i[drone, I_MOTORS_ON] = 0
        self._pwm[drone] = 0.0
        self.events.append((float(now), drone, f"locked: {reason}"))

    # ------------------------------------------------------------------ read-only views
    @property
    def locked(self) -> np.ndarray:
        """(n,) bool: locked drones (motors off until reset)."""
        return self._fw_i[:, I_LOCKED] != 0

    @property
    def motors_on(self) -> np.ndarray:
        """(n,) bool: drones whose last tick commanded any motor above 0."""
        return self._fw_i[:, I_MOTORS_ON] != 0

    @property
    def groups(self) -> np.ndarray:
        """(n,) int: group bitmasks."""
        return self._fw_i[:, I_GROUP].copy()

    def set_group_mask(self, drone: int, mask: int) -> None:
        """Set a drone's group bitmask (the firmware's ``set_group_mask``)."""
        self._check_drone(drone)
        if not (isinstance(mask, (int, np.integer)) and 0 <= mask <= 255):
            raise ValueError(f"group mask must be an int in 0..255, got {mask!r}")
        self._groups[drone] = mask
        self._fw_i[drone, I_GROUP] = mask

    @property
    def mode(self) -> np.ndarray:
        """(n,) int64 of :class:`Mode` values (compare with ``Mode.HL`` etc.)."""
        return np.array([self.mode_of(i) for i in range(self.n)], dtype=np.int64)

    def mode_of(self, drone: int) -> Mode:
        """The :class:`Mode` of one drone."""
        self._check_drone(drone)
        fi = self._fw_i[drone]
        if fi[I_LOCKED]:
            return Mode.LOCKED
        if fi[I_PRIORITY] == PRIO_STREAM:
            if fi[I_LEVEL_OUT]:
                return Mode.LEVEL_OUT
            return _STREAM_KIND_TO_MODE[int(fi[I_SP_KIND])]
        if fi[I_HL_STATE] in (HL_FLYING, HL_LANDING):
            return Mode.HL
        return Mode.IDLE

    def hl_state(self, drone: int) -> str:
        """Name of the HL planner state of a drone: IDLE, FLYING, LANDING or DISABLED."""
        self._check_drone(drone)
        return _HL_STATE_NAMES[int(self._fw_i[drone, I_HL_STATE])]

    def setpoint(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stored setpoint position (m), velocity (m/s), acceleration (m/s^2), (n, 3) each:
        what the controller tracks (HL setpoints are refreshed at 100 Hz)."""
        f = self._fw_f
        return (
            f[:, F_SP_POS : F_SP_POS + 3].copy(),
            f[:, F_SP_VEL : F_SP_VEL + 3].copy(),
            f[:, F_SP_ACC : F_SP_ACC + 3].copy(),
        )

    def plan_eval(self, drone: int, t: float) -> np.ndarray | None:
        """The HL plan of a drone at time ``t`` s as (11,): position (3), velocity (3),
        acceleration (3), yaw, yaw rate; None when the planner is idle or disabled."""
        self._check_drone(drone)
        out = np.zeros(11)
        ok = hl_eval(*self.state_arrays()[:6], drone, float(t), out)
        return out if ok else None

    # ------------------------------------------------------------------ commands
    def broadcast(self, cmd, now: float, est) -> None:
        """Send one command to every drone (each applies its own group-mask check)."""
        for i in range(self.n):
            self.submit(i, cmd, now, est)

    def submit(self, drone: int, cmd, now: float, est) -> None:
        """Apply one command to ``drone`` at ``now`` s, given the estimates ``est`` (n, 12).

        Raises ValueError for an unknown drone, a bad ``est``, a command type the firmware
        does not take (:class:`~mapf_envs.commands.RpmSetpoint` bypasses it) or an upload
        that does not fit. The firmware's own refusals (takeoff when not idle, land while
        landing, unknown trajectory, locked drone, not in the command's group) are
        recorded in ``events`` and otherwise ignored, as on the real drone.
        """
        self._check_drone(drone)
        est = self._check_est(est)
        handler = _FIRMWARE_INTAKE[cmd]
        handler(self, drone, cmd, float(now), est)

    def _accepts(self, drone: int, cmd, now: float, masked: bool) -> bool:
        """False (and an event) when the drone is locked or, for a command with a group
        mask (``masked``), not in the command's group."""
        name = type(cmd).__name__
        if self._fw_i[drone, I_LOCKED]:
            self.events.append((now, drone, f"{name} refused: drone is locked"))
            return False
        if masked:
            mask = cmd.group_mask
            group = int(self._fw_i[drone, I_GROUP])
            if not (mask == 0 or (mask & group) != 0):
                self.events.append(
                    (now, drone, f"{name} ignored: group mask {mask} does not match group {group}")
                )
                return False
        return True

    def _start_state(self, drone: int, now: float, est: np.ndarray):
        """(pos, vel, acc, yaw, yaw_rate) a new plan starts from: the plan at ``now``, or the
        estimate (acceleration and yaw rate 0) when the planner is idle or disabled."""
        ev = self.plan_eval(drone, now)
        if ev is None:
            e = est[drone]
            return e[0:3].copy(), e[3:6].copy(), np.zeros(3), float(e[8]), 0.0
        return ev[0:3], ev[3:6], ev[6:9], float(ev[9]), float(ev[10])

    def _set_plan(self, drone: int, now: float, duration: float, state: int) -> None:
        self._fw_f[drone, F_PLAN_T0] = now
        self._fw_f[drone, F_PLAN_DUR] = duration
        self._fw_i[drone, I_HL_TYPE] = PLAN_PLANNED
        self._fw_i[drone, I_HL_STATE] = state

    def _hl_stop(self, drone: int, cmd: HighLevelStop, now: float, est: np.ndarray) -> None:
        if self._accepts(drone, cmd, now, masked=True):
            self._fw_i[drone, I_HL_STATE] = HL_IDLE

    def _takeoff(self, drone: int, cmd: Takeoff, now: float, est: np.ndarray) -> None:
        if not self._accepts(drone, cmd, now, masked=True):
            return
        state = int(self._fw_i[drone, I_HL_STATE])
        pos, vel, acc, yaw, yaw_rate = self._start_state(drone, now, est)
        if state != HL_IDLE:
            self.events.append(
                (now, drone, f"Takeoff refused: planner is {_HL_STATE_NAMES[state]}, not IDLE")
            )
            return
        goal_yaw = yaw if cmd.yaw is None else cmd.yaw
        plan_vertical_coeffs(self._plan_coef[drone], pos, yaw, cmd.height, goal_yaw, cmd.duration)
        self._set_plan(drone, now, cmd.duration, HL_FLYING)

    def _land(self, drone: int, cmd: Land, now: float, est: np.ndarray) -> None:
        if not self._accepts(drone, cmd, now, masked=True):
            return
        state = int(self._fw_i[drone, I_HL_STATE])
        pos, vel, acc, yaw, yaw_rate = self._start_state(drone, now, est)
        if state == HL_LANDING:
            self.events.append((now, drone, "Land refused: already landing"))
            return
        goal_yaw = yaw if cmd.yaw is None else cmd.yaw
        plan_vertical_coeffs(self._plan_coef[drone], pos, yaw, cmd.height, goal_yaw, cmd.duration)
        self._set_plan(drone, now, cmd.duration, HL_LANDING)

    def _goto(self, drone: int, cmd: GoTo, now: float, est: np.ndarray) -> None:
        if not self._accepts(drone, cmd, now, masked=True):
            return
        pos, vel, acc, yaw, yaw_rate = self._start_state(drone, now, est)
        goal = np.array([cmd.x, cmd.y, cmd.z], dtype=float)
        plan_goto_coeffs(
            self._plan_coef[drone],
            pos,
            vel,
            acc,
            yaw,
            yaw_rate,
            goal,
            cmd.yaw,
            cmd.duration,
            bool(cmd.relative),
            bool(cmd.linear),
        )
        self._set_plan(drone, now, cmd.duration, HL_FLYING)

    def _start_trajectory(
        self, drone: int, cmd: StartTrajectory, now: float, est: np.ndarray
    ) -> None:
        if not self._accepts(drone, cmd, now, masked=True):
            return
        pos, vel, acc, yaw, yaw_rate = self._start_state(drone, now, est)
        fi = self._fw_i[drone]
        tid = cmd.trajectory_id
        if tid >= NUM_TRAJECTORY_DEFINITIONS or self._traj_table[drone, tid, 1] == 0:
            self.events.append(
                (now, drone, f"StartTrajectory refused: trajectory {tid} is not defined")
            )
            return
        ff = self._fw_f[drone]
        ff[F_TRAJ_SHIFT : F_TRAJ_SHIFT + 3] = 0.0
        if cmd.relative:
            out = np.zeros(11)
            off, npieces = self._traj_table[drone, tid]
            trajectory_eval(
                self._traj_coef[drone],
                self._traj_dur[drone],
                int(off),
                int(npieces),
                0.0,
                float(cmd.time_scale),
                bool(cmd.reversed),
                np.zeros(3),
                out,
            )
            ff[F_TRAJ_SHIFT : F_TRAJ_SHIFT + 3] = pos - out[0:3]
        ff[F_TRAJ_T0] = now
        ff[F_TRAJ_SCALE] = cmd.time_scale
        fi[I_TRAJ_ID] = tid
        fi[I_TRAJ_REVERSED] = 1 if cmd.reversed else 0
        fi[I_HL_TYPE] = PLAN_TRAJECTORY
        fi[I_HL_STATE] = HL_FLYING

    def _notify_stop(self, drone: int, cmd: NotifyStop, now: float, est: np.ndarray) -> None:
        if not self._accepts(drone, cmd, now, masked=False):
            return
        fi = self._fw_i[drone]
        ff = self._fw_f[drone]
        fi[I_PRIORITY] = PRIO_HL
        ff[F_HL_POS : F_HL_POS + 3] = est[drone, 0:3]
        ff[F_HL_VEL : F_HL_VEL + 3] = est[drone, 3:6]
        ff[F_HL_YAW] = est[drone, 8]

    def _stream(self, drone: int, cmd, now: float, est: np.ndarray) -> None:
        """A streaming setpoint: its fields, modes and kind from ``_STREAM_SETPOINT``."""
        if not self._accepts(drone, cmd, now, masked=False):
            return
        fi = self._fw_i[drone]
        ff = self._fw_f[drone]
        if PRIO_STREAM < fi[I_PRIORITY]:
            return
        ff[F_SP_POS : F_SP_THRUST + 1] = 0.0
        modes, kind = _STREAM_SETPOINT[type(cmd)](ff, cmd)
        fi[I_MODE_X], fi[I_MODE_Y], fi[I_MODE_Z], fi[I_MODE_YAW] = modes
        fi[I_MODE_RP] = MODE_DISABLE
        fi[I_SP_KIND] = kind
        ff[F_SP_TIME] = now
        fi[I_PRIORITY] = PRIO_STREAM
        fi[I_HL_STATE] = HL_IDLE  # a streaming setpoint stops the high-level planner

    def _upload_command(
        self, drone: int, cmd: UploadTrajectory, now: float, est: np.ndarray
    ) -> None:
        self._upload(drone, cmd)  # memory writes are taken even when locked

    def _upload(self, drone: int, cmd: UploadTrajectory) -> None:
        tid = cmd.trajectory_id
        if tid >= NUM_TRAJECTORY_DEFINITIONS:
            raise ValueError(
                f"UploadTrajectory.trajectory_id must be < {NUM_TRAJECTORY_DEFINITIONS} "
                f"(the firmware's trajectory table), got {tid}"
            )
        coeffs, durations = pieces_to_arrays(cmd.pieces)
        trajs = dict(self._trajs[drone])
        trajs[tid] = (coeffs, durations)
        check_memory_fits(sum(len(d) for _, d in trajs.values()))
        self._trajs[drone] = trajs
        self._traj_table[drone] = 0
        offset = 0
        for k in sorted(trajs):
            c, d = trajs[k]
            self._traj_coef[drone, offset : offset + len(d)] = c
            self._traj_dur[drone, offset : offset + len(d)] = d
            self._traj_table[drone, k] = (offset, len(d))
            offset += len(d)

    # ------------------------------------------------------------------ checks
    def _check_drone(self, drone) -> None:
        if not (isinstance(drone, (int, np.integer)) and 0 <= drone < self.n):
            raise ValueError(f"unknown drone id {drone!r}: expected an int in 0..{self.n - 1}")

    def _check_est(self, est) -> np.ndarray:
        est = np.asarray(est, dtype=np.float64)
        if est.shape != (self.n, 12):
            raise ValueError(f"est must have shape ({self.n}, 12), got {est.shape}")
        return np.ascontiguousarray(est)

    def _check_array(self, value, shape: tuple[int, ...], name: str) -> np.ndarray:
        arr = np.asarray(value, dtype=np.float64)
        if arr.shape != shape or not np.all(np.isfinite(arr)):
            raise ValueError(
                f"Firmware.reset: {name} must be finite with shape {shape}, got {arr.shape}"
            )
        return arr.copy()


# ----------------------------------------------------------------------------------------
# command intake: one table per consumer (mapf_envs.commands.Dispatch)


def _position_fields(ff: np.ndarray, cmd: PositionSetpoint):
    ff[F_SP_POS : F_SP_POS + 3] = (cmd.x, cmd.y, cmd.z)
    ff[F_SP_YAW] = cmd.yaw
    return (MODE_ABS, MODE_ABS, MODE_ABS, MODE_ABS), KIND_POSITION


def _velocity_fields(ff: np.ndarray, cmd: VelocitySetpoint):
    ff[F_SP_VEL : F_SP_VEL + 3] = (cmd.vx, cmd.vy, cmd.vz)
    ff[F_SP_YAWRATE] = cmd.yaw_rate
    return (MODE_VELOCITY,) * 4, KIND_VELOCITY


def _full_state_fields(ff: np.ndarray, cmd: FullStateSetpoint):
    ff[F_SP_POS : F_SP_POS + 3] = cmd.pos
    ff[F_SP_VEL : F_SP_VEL + 3] = cmd.vel
    ff[F_SP_ACC : F_SP_ACC + 3] = cmd.acc
    ff[F_SP_YAW] = cmd.yaw
    return (MODE_ABS, MODE_ABS, MODE_ABS, MODE_ABS), KIND_FULLSTATE


def _stop_fields(ff: np.ndarray, cmd: StopSetpoint):
    return (MODE_DISABLE,) * 4, KIND_STOP  # the null setpoint: motors off


#: streaming setpoint type -> writes its fields into the drone's float state, returns
#: (modes x, y, z, yaw; setpoint kind)
_STREAM_SETPOINT = {
    PositionSetpoint: _position_fields,
    VelocitySetpoint: _velocity_fields,
    FullStateSetpoint: _full_state_fields,
    StopSetpoint: _stop_fields,
}


def _refuse_rpm(fw: Firmware, drone: int, cmd: RpmSetpoint, now: float, est) -> None:
    raise ValueError("Firmware.submit: RpmSetpoint bypasses the firmware (Fleet.send takes it)")


_FIRMWARE_INTAKE: Dispatch = Dispatch(
    "Firmware.submit",
    {
        Takeoff: Firmware._takeoff,
        Land: Firmware._land,
        GoTo: Firmware._goto,
        HighLevelStop: Firmware._hl_stop,
        StartTrajectory: Firmware._start_trajectory,
        UploadTrajectory: Firmware._upload_command,
        NotifyStop: Firmware._notify_stop,
        **group(tuple(_STREAM_SETPOINT), Firmware._stream),
        RpmSetpoint: _refuse_rpm,
    },
)
