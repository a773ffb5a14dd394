"""Numba rigid-body physics of the Crazyflie fleet (the ``physics="numpy"`` backend).

Force model (``/work/shared/reference/crazyflie.md``), per drone and physics step ``dt``:

1. motors: rotor speed ``w`` follows the commanded speed with a first-order lag
   (``motor_tau``), discretized exactly: ``w += (w_cmd - w) (1 - exp(-dt / tau))``;
2. thrust ``kf w_i^2`` per prop along body z, plus ground effect per prop; body torques
   from the thrusts at the motor positions and the reaction torques ``sign_i km w_i^2``;
3. world force: thrust + drag + bounded downwash from drones above (same world) + gravity;
4. integration, semi-implicit Euler like Bullet's: ``v += dt F / m``, ``x += dt v``;
   body rates ``w += dt I^-1 (tau - w x I w)``; orientation by the exponential map;
5. analytic contacts (upright collision cylinder, radius r, height h, centred on the
   centre of mass): the floor z = 0, obstacle boxes (axis-aligned, ``(M, 2, 3)``: min and
   max corner) and other drones of the same world; and leaving the optional arena.

Contacts and crashes: a drone touching the floor softly (downward speed <= ``crash_speed``,
tilt <= ``crash_tilt``) rests on it: z is lifted out, downward velocity removed, Coulomb
friction on the horizontal velocity, attitude levelled (yaw kept) and rates zeroed while it
is not crashed. Touching the floor harder or more tilted, touching an obstacle or another
drone, or leaving the arena marks the drone crashed (reason codes ``REASON_*``); a crashed
drone gets no thrust (its motors spin down with the lag), is pushed out of what it hit with
its velocity into the contact removed (drone-drone: inelastic, both drones) and falls to
the floor, where it lies still. A non-finite state (never seen, guarded anyway) is reset
to the last finite position, at rest, and reported as crashed with ``REASON_NUMERIC``, so
one drone never spreads NaN to the others.

Worlds: several independent worlds are stepped in one batch. Drones of world ``w`` are the
contiguous block ``world_start[w]:world_start[w + 1]``; downwash and drone-drone contacts
act only inside a world, obstacles and the arena are shared.

State layout (float64 unless stated): ``pos (N,3)`` m, ``vel (N,3)`` m/s world,
``quat (N,4)`` (x, y, z, w) body -> world, ``omega (N,3)`` rad/s body frame, ``rpm (N,4)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mapf_envs.sim.aero import downwash_one, ground_effect_gain, quat_rot
from mapf_envs.sim.params import (
    DEFAULT_MOTOR_POSITIONS,
    DEFAULT_MOTOR_TORQUE_SIGN,
    E_DOWNWASH,
    E_DRAG,
    E_GROUND_EFFECT,
    E_MOTOR_LAG,
    P_COLL_H,
    P_COLL_R,
    P_CRASH_SPEED,
    P_CRASH_TILT,
    P_DRAG_XY,
    P_DRAG_Z,
    P_DW_OFFSET,
    P_DW_SLOPE,
    P_DW_WIDTH_MIN,
    P_FRICTION,
    P_GRAVITY,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_KF,
    P_KM,
    P_MASS,
    P_MAX_FORCE,
    P_MOTOR_TAU,
    CrazyflieParams,
    EffectFlags,
)
from planners.jitcache import njit

REASON_NONE = 0
REASON_FLOOR = 1
REASON_OBSTACLE = 2
REASON_DRONE = 3
REASON_ARENA = 4
REASON_NUMERIC = 5
REASON_NAMES = ("", "floor", "obstacle", "drone", "arena", "numeric")

CONTACT_FLOOR = 1
CONTACT_OBSTACLE = 2
CONTACT_DRONE = 4


@dataclass
class BodyState:
    """Rigid-body state of N drones (arrays are modified in place by the kernels)."""

    pos: np.ndarray
    """(N, 3) m, centre of mass in the world frame."""
    vel: np.ndarray
    """(N, 3) m/s, world frame."""
    quat: np.ndarray
    """(N, 4) (x, y, z, w), body -> world."""
    omega: np.ndarray
    """(N, 3) rad/s, body-frame angular velocity (what a gyro measures)."""
    rpm: np.ndarray
    """(N, 4) rotor speeds, rpm."""

    @classmethod
    def at_rest(cls, pos: np.ndarray, yaw: np.ndarray | None = None) -> BodyState:
        """Drones at ``pos`` (N, 3), level, at rest, motors stopped, heading ``yaw`` rad."""
        pos = np.array(pos, dtype=float).reshape(-1, 3)
        n = pos.shape[0]
        yaw = np.zeros(n) if yaw is None else np.asarray(yaw, dtype=float)
        quat = np.zeros((n, 4))
        quat[:, 2] = np.sin(yaw / 2.0)
        quat[:, 3] = np.cos(yaw / 2.0)
        return cls(pos, np.zeros((n, 3)), quat, np.zeros((n, 3)), np.zeros((n, 4)))


@dataclass
class ContactState:
    """Per-drone contact and crash records (modified in place by the kernels)."""

    crashed: np.ndarray
    """(N,) bool"""
    reason: np.ndarray
    """(N,) int8, ``REASON_*`` of the crash (0 while not crashed)."""
    other: np.ndarray
    """(N,) int64, the drone or obstacle index that was hit (-1 if none)."""
    crash_step: np.ndarray
    """(N,) int64, physics step of the crash (-1 if none)."""
    contact: np.ndarray
    """(N,) uint8 bitmask of the current contacts: ``CONTACT_FLOOR | _OBSTACLE | _DRONE``."""

    @classmethod
    def empty(cls, n: int) -> ContactState:
        """Records for ``n`` drones with no crash and no contact."""
        return cls(
            np.zeros(n, dtype=np.bool_),
            np.zeros(n, dtype=np.int8),
            np.full(n, -1, dtype=np.int64),
            np.full(n, -1, dtype=np.int64),
            np.zeros(n, dtype=np.uint8),
        )


def world_offsets(world: np.ndarray | None, n: int) -> np.ndarray:
    """(W + 1,) int64 block offsets from per-drone world ids (must be sorted: contiguous)."""
    if world is None:
        return np.array([0, n], dtype=np.int64)
    world = np.asarray(world, dtype=np.int64)
    if world.shape != (n,):
        raise ValueError(f"world ids must have shape ({n},), got {world.shape}")
    if n and (np.any(np.diff(world) < 0) or world[0] < 0):
        raise ValueError("world ids must be non-negative and sorted (each world contiguous)")
    n_worlds = int(world[-1]) + 1 if n else 1
    return np.searchsorted(world, np.arange(n_worlds + 1)).astype(np.int64)


def check_boxes(obstacles: np.ndarray | None) -> np.ndarray:
    """Validate obstacle boxes to a (M, 2, 3) float64 array (min corner, max corner), m."""
    if obstacles is None:
        return np.zeros((0, 2, 3))
    boxes = np.array(obstacles, dtype=float)
    if boxes.ndim != 3 or boxes.shape[1:] != (2, 3):
        raise ValueError(f"obstacles must have shape (M, 2, 3), got {boxes.shape}")
    if not np.all(np.isfinite(boxes)):
        raise ValueError("obstacles must be finite")
    if np.any(boxes[:, 1] <= boxes[:, 0]):
        raise ValueError("each obstacle needs max corner > min corner on every axis")
    return boxes


def check_arena(arena) -> np.ndarray:
    """Validate an arena ((xmin, ymin, zmin), (xmax, ymax, zmax)) to (2, 3); None -> infinite."""
    if arena is None:
        return np.array([[-np.inf] * 3, [np.inf] * 3])
    box = np.array(arena, dtype=float)
    if box.shape != (2, 3) or np.any(np.isnan(box)) or np.any(box[1] <= box[0]):
        raise ValueError("arena must be ((xmin, ymin, zmin), (xmax, ymax, zmax)) with max > min")
    return box


# ----------------------------------------------------------------------------------------
# kernels


# Performance notes: every kernel has a ``*_range`` / ``*_world`` form that works on the
# drones ``lo .. hi - 1`` (one world of a batch), so a batch of worlds can be stepped world
# by world, in parallel (see ``mapf_envs.sim.fleet``). The per-drone code is scalar and
# allocation free (rotation matrices as 9 scalars, the thrust ratios in caller scratch);
# ``error_model="numpy"`` removes the ZeroDivision raise paths (every divisor is non-zero
# or guarded), which lets numba drop per-call reference counting. The arithmetic is the
# same, operation for operation, as before: results are bit-identical. No fastmath.
_FAST = dict(cache=True, error_model="numpy")


@njit(**_FAST)
def motor_update_range(rpm, rpm_cmd, crashed, dt, params, effects, lo, hi) -> None:
    """:func:`motor_update` for drones ``lo .. hi - 1``."""
    if effects[E_MOTOR_LAG]:
        gain = 1.0 - math.exp(-dt / params[P_MOTOR_TAU])
    else:
        gain = 1.0
    for i in range(lo, hi):
        for m in range(4):
            target = 0.0 if crashed[i] else rpm_cmd[i, m]
            rpm[i, m] += (target - rpm[i, m]) * gain
            if target == 0.0 and rpm[i, m] < 1e-3:
                rpm[i, m] = 0.0  # stopped (lets the PyBullet backend skip the body)


@njit(**_FAST)
def motor_update(
    rpm: np.ndarray, rpm_cmd: np.ndarray, crashed: np.ndarray, dt: float, params, effects
) -> None:
    """Advance rotor speeds (N, 4) towards ``rpm_cmd``; crashed drones are commanded 0."""
    motor_update_range(rpm, rpm_cmd, crashed, dt, params, effects, 0, rpm.shape[0])


@njit(**_FAST)
def pwm_to_rpm_range(pwm: np.ndarray, rpm_cmd: np.ndarray, params, lo: int, hi: int) -> None:
    """:func:`pwm_to_rpm` for drones ``lo .. hi - 1``."""
    for i in range(lo, hi):
        for m in range(4):
            p = min(max(pwm[i, m], 0.0), 65535.0)
            rpm_cmd[i, m] = math.sqrt(p / 65535.0 * params[P_MAX_FORCE] / params[P_KF])


@njit(**_FAST)
def pwm_to_rpm(pwm: np.ndarray, rpm_cmd: np.ndarray, params) -> None:
    """Commanded rotor speed (rpm) from PWM (N, 4) in 0..65535: ``sqrt((pwm/65535) Fmax / kf)``."""
    pwm_to_rpm_range(pwm, rpm_cmd, params, 0, pwm.shape[0])


@njit(**_FAST)
def compute_wrench_world(
    pos, vel, quat, rpm, lo, hi, params, effects, motor_xy, torque_sign, force, torque,
    thrust_ratio,
) -> None:  # fmt: skip
    """:func:`compute_wrench` for the drones ``lo .. hi - 1`` of one world (downwash among
    them only); ``thrust_ratio`` (N,) is scratch."""
    weight = params[P_MASS] * params[P_GRAVITY]
    for i in range(lo, hi):
        s = 0.0
        for m in range(4):
            s += rpm[i, m] * rpm[i, m]
        thrust_ratio[i] = params[P_KF] * s / weight
    for i in range(lo, hi):
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = quat_rot(
            quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        )
        thrust = 0.0
        tx = 0.0
        ty = 0.0
        tz = 0.0
        rpm_sum = 0.0
        for m in range(4):
            w = rpm[i, m]
            t = params[P_KF] * w * w
            if effects[E_GROUND_EFFECT] and r22 > 0.0:
                h = pos[i, 2] + r20 * motor_xy[m, 0] + r21 * motor_xy[m, 1]
                t += t * ground_effect_gain(h, params)
            thrust += t
            tx += motor_xy[m, 1] * t
            ty -= motor_xy[m, 0] * t
            tz += torque_sign[m] * params[P_KM] * w * w
            rpm_sum += w
        fx = r02 * thrust
        fy = r12 * thrust
        fz = r22 * thrust - weight
        if effects[E_DRAG]:  # inline drag_one (no allocation in the hot loop)
            k = rpm_sum * (2.0 * math.pi / 60.0)
            vx, vy, vz = vel[i, 0], vel[i, 1], vel[i, 2]
            b0 = -params[P_DRAG_XY] * k * (r00 * vx + r10 * vy + r20 * vz)
            b1 = -params[P_DRAG_XY] * k * (r01 * vx + r11 * vy + r21 * vz)
            b2 = -params[P_DRAG_Z] * k * (r02 * vx + r12 * vy + r22 * vz)
            fx += r00 * b0 + r01 * b1 + r02 * b2
            fy += r10 * b0 + r11 * b1 + r12 * b2
            fz += r20 * b0 + r21 * b1 + r22 * b2
        force[i, 0] = fx
        force[i, 1] = fy
        force[i, 2] = fz
        torque[i, 0] = tx
        torque[i, 1] = ty
        torque[i, 2] = tz
    if effects[E_DOWNWASH]:
        downwash_world(pos, thrust_ratio, lo, hi, params, force)


DW_UNDERFLOW_U = 40.0
"""``exp(-0.5 u^2)`` is exactly 0.0 in float64 for ``u > 38.6``: a pair farther apart than
``DW_UNDERFLOW_U`` Gaussian widths contributes exactly -0.0 to the downwash sum."""
_DW_SAFE = 1e100
"""Bound on ``1 / dz`` and on the thrust ratio under which ``alpha * 0.0 * ratio`` is 0.0
(not NaN), so skipping such a pair changes no bit."""


@njit(**_FAST)
def downwash_world(pos, thrust_ratio, lo, hi, params, force) -> None:
    """Add the downwash of each drone of one world to ``force[i, 2]`` of the drones below.

    The same operations, in the same order, as summing :func:`downwash_one` over
    ``j = lo .. hi - 1``, with one shortcut that changes no bit: a pair whose horizontal
    distance exceeds ``DW_UNDERFLOW_U`` Gaussian widths is skipped (its ``exp`` underflows
    to 0.0, its term is -0.0 and ``x + -0.0 == x``), so far pairs cost a few multiplies
    instead of a square root, two divisions and an ``exp``.
    """
    slope = params[P_DW_SLOPE]
    offset = params[P_DW_OFFSET]
    width_min = params[P_DW_WIDTH_MIN]
    for i in range(lo, hi):
        xi = pos[i, 0]
        yi = pos[i, 1]
        zi = pos[i, 2]
        fz = force[i, 2]
        for j in range(lo, hi):
            dz = pos[j, 2] - zi
            if j == i or not (dz > 0.0) or not (thrust_ratio[j] > 0.0):
                continue
            dx = pos[j, 0] - xi
            dy = pos[j, 1] - yi
            d2 = dx * dx + dy * dy
            reach = DW_UNDERFLOW_U * max(abs(slope * dz + offset), width_min)
            if d2 > reach * reach and dz * _DW_SAFE > 1.0 and thrust_ratio[j] < _DW_SAFE:
                continue
            fz += downwash_one(dz, math.sqrt(d2), thrust_ratio[j], params)
        force[i, 2] = fz


@njit(**_FAST)
def compute_wrench(
    pos, vel, quat, rpm, world_start, params, effects, motor_xy, torque_sign, force, torque
) -> None:
    """Total world force (N, 3) N, incl. gravity, and body torque (N, 3) N m of every drone."""
    thrust_ratio = np.empty(pos.shape[0])
    for w in range(world_start.shape[0] - 1):
        compute_wrench_world(
            pos, vel, quat, rpm, world_start[w], world_start[w + 1], params, effects,
            motor_xy, torque_sign, force, torque, thrust_ratio,
        )  # fmt: skip


@njit(**_FAST)
def integrate_range(pos, vel, quat, omega, force, torque, params, dt, lo, hi) -> None:
    """:func:`integrate` for drones ``lo .. hi - 1``."""
    inv_m = 1.0 / params[P_MASS]
    ixx = params[P_IXX]
    iyy = params[P_IYY]
    izz = params[P_IZZ]
    for i in range(lo, hi):
        for a in range(3):
            vel[i, a] += dt * force[i, a] * inv_m
            pos[i, a] += dt * vel[i, a]
        wx = omega[i, 0]
        wy = omega[i, 1]
        wz = omega[i, 2]
        # Euler's equations with the gyroscopic term: I dw/dt = tau - w x (I w)
        ax = (torque[i, 0] - (wy * izz * wz - wz * iyy * wy)) / ixx
        ay = (torque[i, 1] - (wz * ixx * wx - wx * izz * wz)) / iyy
        az = (torque[i, 2] - (wx * iyy * wy - wy * ixx * wx)) / izz
        wx += dt * ax
        wy += dt * ay
        wz += dt * az
        omega[i, 0] = wx
        omega[i, 1] = wy
        omega[i, 2] = wz
        # q <- q (x) exp(w dt / 2), body-frame rates
        norm = math.sqrt(wx * wx + wy * wy + wz * wz)
        half = 0.5 * norm * dt
        if norm > 1e-12:
            s = math.sin(half) / norm
            rx = wx * s
            ry = wy * s
            rz = wz * s
            rw = math.cos(half)
            qx = quat[i, 0]
            qy = quat[i, 1]
            qz = quat[i, 2]
            qw = quat[i, 3]
            nx = qw * rx + qx * rw + qy * rz - qz * ry
            ny = qw * ry - qx * rz + qy * rw + qz * rx
            nz = qw * rz + qx * ry - qy * rx + qz * rw
            nw = qw * rw - qx * rx - qy * ry - qz * rz
            inv = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
            quat[i, 0] = nx * inv
            quat[i, 1] = ny * inv
            quat[i, 2] = nz * inv
            quat[i, 3] = nw * inv


@njit(**_FAST)
def integrate(pos, vel, quat, omega, force, torque, params, dt) -> None:
    """Semi-implicit Euler step of all drones (velocity first, then position)."""
    integrate_range(pos, vel, quat, omega, force, torque, params, dt, 0, pos.shape[0])


@njit(cache=True, inline="always")
def _mark_crash(i, reason_code, other_id, step, crashed, reason, other, crash_step) -> None:
    if not crashed[i]:
        crashed[i] = True
        reason[i] = reason_code
        other[i] = other_id
        crash_step[i] = step


@njit(**_FAST)
def level_quat(quat: np.ndarray, i: int) -> None:
    """Remove roll and pitch of drone i's quaternion, keep its yaw."""
    qx = quat[i, 0]
    qy = quat[i, 1]
    qz = quat[i, 2]
    qw = quat[i, 3]
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    quat[i, 0] = 0.0
    quat[i, 1] = 0.0
    quat[i, 2] = math.sin(0.5 * yaw)
    quat[i, 3] = math.cos(0.5 * yaw)


@njit(**_FAST)
def resolve_contacts_world(
    pos, vel, quat, omega, prev_pos, lo, hi, boxes, arena, params, dt, step,
    crashed, reason, other, crash_step, contact,
) -> None:  # fmt: skip
    """:func:`resolve_contacts` for the drones ``lo .. hi - 1`` of one world."""
    r = params[P_COLL_R]
    half_h = 0.5 * params[P_COLL_H]
    g = params[P_GRAVITY]
    for i in range(lo, hi):
        contact[i] = 0
        # numeric guard: one drone's NaN must not reach the others
        finite = True
        for a in range(3):
            if not (math.isfinite(pos[i, a]) and math.isfinite(vel[i, a])):
                finite = False
            if not math.isfinite(omega[i, a]):
                finite = False
        for a in range(4):
            if not math.isfinite(quat[i, a]):
                finite = False
        if not finite:
            _mark_crash(i, REASON_NUMERIC, -1, step, crashed, reason, other, crash_step)
            for a in range(3):
                pos[i, a] = prev_pos[i, a]
                vel[i, a] = 0.0
                omega[i, a] = 0.0
            quat[i, 0] = 0.0
            quat[i, 1] = 0.0
            quat[i, 2] = 0.0
            quat[i, 3] = 1.0
        # arena
        for a in range(3):
            if pos[i, a] < arena[0, a] or pos[i, a] > arena[1, a]:
                _mark_crash(i, REASON_ARENA, -1, step, crashed, reason, other, crash_step)
        # obstacles: upright cylinder against an axis-aligned box
        for b in range(boxes.shape[0]):
            if pos[i, 2] + half_h <= boxes[b, 0, 2] or pos[i, 2] - half_h >= boxes[b, 1, 2]:
                continue
            dx = max(boxes[b, 0, 0] - pos[i, 0], 0.0, pos[i, 0] - boxes[b, 1, 0])
            dy = max(boxes[b, 0, 1] - pos[i, 1], 0.0, pos[i, 1] - boxes[b, 1, 1])
            if dx * dx + dy * dy >= r * r:
                continue
            contact[i] |= CONTACT_OBSTACLE
            _mark_crash(i, REASON_OBSTACLE, b, step, crashed, reason, other, crash_step)
            # push out along the axis of least penetration, remove velocity into the box
            best = np.inf
            axis = 0
            sign = 1.0
            for a in range(3):
                ext = r if a < 2 else half_h
                lo_pen = pos[i, a] + ext - boxes[b, 0, a]
                hi_pen = boxes[b, 1, a] - (pos[i, a] - ext)
                if lo_pen < best:
                    best = lo_pen
                    axis = a
                    sign = -1.0
                if hi_pen < best:
                    best = hi_pen
                    axis = a
                    sign = 1.0
            pos[i, axis] += sign * best
            if vel[i, axis] * sign < 0.0:
                vel[i, axis] = 0.0
            if axis == 2 and sign > 0.0:  # lying on top of the box
                vel[i, 0] = 0.0
                vel[i, 1] = 0.0
                for a in range(3):
                    omega[i, a] = 0.0
        # floor: lowest point of the tilted cylinder (rot[2, 2] of quat_to_matrix)
        qx = quat[i, 0]
        qy = quat[i, 1]
        cos_t = min(max(1.0 - 2.0 * (qx * qx + qy * qy), -1.0), 1.0)
        sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
        low = pos[i, 2] - (half_h * abs(cos_t) + r * sin_t)
        if low < 0.0:
            contact[i] |= CONTACT_FLOOR
            vz = vel[i, 2]
            if vz < -params[P_CRASH_SPEED] or math.acos(cos_t) > params[P_CRASH_TILT]:
                _mark_crash(i, REASON_FLOOR, -1, step, crashed, reason, other, crash_step)
            pos[i, 2] -= low
            dv_normal = 0.0
            if vz < 0.0:
                dv_normal = -vz
                vel[i, 2] = 0.0
            # Coulomb friction: the normal impulse per mass is the removed speed + g dt
            vxy = math.sqrt(vel[i, 0] ** 2 + vel[i, 1] ** 2)
            dv = params[P_FRICTION] * (dv_normal + g * dt)
            if vxy <= dv:
                vel[i, 0] = 0.0
                vel[i, 1] = 0.0
            else:
                vel[i, 0] *= 1.0 - dv / vxy
                vel[i, 1] *= 1.0 - dv / vxy
            if crashed[i]:
                for a in range(3):
                    omega[i, a] = 0.0
            else:
                level_quat(quat, i)
                pos[i, 2] = max(pos[i, 2], half_h)
                omega[i, 0] = 0.0
                omega[i, 1] = 0.0
    # drone-drone: two upright cylinders of one world
    for i in range(lo, hi):
        for j in range(i + 1, hi):
            dz = pos[j, 2] - pos[i, 2]
            pen_z = 2.0 * half_h - abs(dz)
            if pen_z <= 0.0:
                continue
            dx = pos[j, 0] - pos[i, 0]
            dy = pos[j, 1] - pos[i, 1]
            dxy = math.sqrt(dx * dx + dy * dy)
            pen_xy = 2.0 * r - dxy
            if pen_xy <= 0.0:
                continue
            contact[i] |= CONTACT_DRONE
            contact[j] |= CONTACT_DRONE
            _mark_crash(i, REASON_DRONE, j, step, crashed, reason, other, crash_step)
            _mark_crash(j, REASON_DRONE, i, step, crashed, reason, other, crash_step)
            nx = 0.0
            ny = 0.0
            nz = 0.0
            if pen_xy < pen_z and dxy > 1e-9:
                nx = dx / dxy
                ny = dy / dxy
                pen = pen_xy
            else:
                nz = 1.0 if dz >= 0.0 else -1.0
                pen = pen_z
            pos[i, 0] -= 0.5 * pen * nx
            pos[i, 1] -= 0.5 * pen * ny
            pos[i, 2] -= 0.5 * pen * nz
            pos[j, 0] += 0.5 * pen * nx
            pos[j, 1] += 0.5 * pen * ny
            pos[j, 2] += 0.5 * pen * nz
            # inelastic: both take the mean normal velocity if approaching
            vi = vel[i, 0] * nx + vel[i, 1] * ny + vel[i, 2] * nz
            vj = vel[j, 0] * nx + vel[j, 1] * ny + vel[j, 2] * nz
            if vj - vi < 0.0:
                mean = 0.5 * (vi + vj)
                vel[i, 0] += (mean - vi) * nx
                vel[i, 1] += (mean - vi) * ny
                vel[i, 2] += (mean - vi) * nz
                vel[j, 0] += (mean - vj) * nx
                vel[j, 1] += (mean - vj) * ny
                vel[j, 2] += (mean - vj) * nz


@njit(**_FAST)
def resolve_contacts(
    pos, vel, quat, omega, prev_pos, world_start, boxes, arena, params, dt, step,
    crashed, reason, other, crash_step, contact,
) -> None:  # fmt: skip
    """Detect and resolve contacts of all drones after integration (see module docstring)."""
    for w in range(world_start.shape[0] - 1):
        resolve_contacts_world(
            pos, vel, quat, omega, prev_pos, world_start[w], world_start[w + 1], boxes, arena,
            params, dt, step, crashed, reason, other, crash_step, contact,
        )  # fmt: skip


@njit(**_FAST)
def physics_step_world(
    pos, vel, quat, omega, rpm, rpm_cmd, lo, hi, boxes, arena, params, effects,
    motor_xy, torque_sign, dt, step, crashed, reason, other, crash_step, contact,
    force, torque, prev_pos, thrust_ratio,
) -> None:  # fmt: skip
    """One physics step of the drones ``lo .. hi - 1`` of one world; the last four arrays
    (N, 3), (N, 3), (N, 3), (N,) are scratch."""
    motor_update_range(rpm, rpm_cmd, crashed, dt, params, effects, lo, hi)
    compute_wrench_world(
        pos, vel, quat, rpm, lo, hi, params, effects, motor_xy, torque_sign, force, torque,
        thrust_ratio,
    )  # fmt: skip
    for i in range(lo, hi):
        for a in range(3):
            prev_pos[i, a] = pos[i, a]
    integrate_range(pos, vel, quat, omega, force, torque, params, dt, lo, hi)
    resolve_contacts_world(
        pos, vel, quat, omega, prev_pos, lo, hi, boxes, arena, params, dt, step,
        crashed, reason, other, crash_step, contact,
    )  # fmt: skip


@njit(**_FAST)
def physics_step(
    pos, vel, quat, omega, rpm, rpm_cmd, world_start, boxes, arena, params, effects,
    motor_xy, torque_sign, dt, step, crashed, reason, other, crash_step, contact,
    force, torque, prev_pos,
) -> None:  # fmt: skip
    """One physics step of all drones: motors, wrench, integration, contacts."""
    thrust_ratio = np.empty(pos.shape[0])
    for w in range(world_start.shape[0] - 1):
        physics_step_world(
            pos, vel, quat, omega, rpm, rpm_cmd, world_start[w], world_start[w + 1], boxes,
            arena, params, effects, motor_xy, torque_sign, dt, step, crashed, reason, other,
            crash_step, contact, force, torque, prev_pos, thrust_ratio,
        )  # fmt: skip


@njit(**_FAST)
def run_rpm(
    k, step0, pos, vel, quat, omega, rpm, rpm_cmd, world_start, boxes, arena, params, effects,
    motor_xy, torque_sign, dt, crashed, reason, other, crash_step, contact,
) -> None:  # fmt: skip
    """``k`` physics steps with constant commanded rotor speeds ``rpm_cmd`` (N, 4)."""
    n = pos.shape[0]
    force = np.zeros((n, 3))
    torque = np.zeros((n, 3))
    prev_pos = np.empty((n, 3))
    thrust_ratio = np.empty(n)
    for w in range(world_start.shape[0] - 1):
        for s in range(k):
            physics_step_world(
                pos, vel, quat, omega, rpm, rpm_cmd, world_start[w], world_start[w + 1],
                boxes, arena, params, effects, motor_xy, torque_sign, dt, step0 + s, crashed,
                reason, other, crash_step, contact, force, torque, prev_pos, thrust_ratio,
            )  # fmt: skip


# ----------------------------------------------------------------------------------------
# a small object around the kernels (physics only, commanded in rpm)


class RigidBodies:
    """What both physics backends share: the drones' state and contact records, the
    vehicle and effect parameters, obstacles, arena, motor layout and the rpm command.

    ``world`` (N,) sorted world ids groups drones into independent worlds (numpy backend
    only; None: one world)."""

    def __init__(
        self,
        starts: np.ndarray,
        rate_hz: float = 500.0,
        params: CrazyflieParams | None = None,
        effects: EffectFlags | None = None,
        obstacles: np.ndarray | None = None,
        arena=None,
        world: np.ndarray | None = None,
        motor_positions: np.ndarray | None = None,
        motor_torque_sign: np.ndarray | None = None,
        yaw: np.ndarray | None = None,
    ) -> None:
        self.params = params or CrazyflieParams()
        self.effects = effects or EffectFlags()
        self.p = self.params.pack()
        self.e = self.effects.pack()
        self.dt = 1.0 / float(rate_hz)
        self.state = BodyState.at_rest(starts, yaw)
        n = self.state.pos.shape[0]
        self.n = n
        self.state.pos[:, 2] = np.maximum(self.state.pos[:, 2], 0.5 * self.params.collision_height)
        self.contacts = ContactState.empty(n)
        self.world_start = world_offsets(world, n)
        self.boxes = check_boxes(obstacles)
        self.arena = check_arena(arena)
        self.motor_xy = np.array(
            DEFAULT_MOTOR_POSITIONS if motor_positions is None else motor_positions, dtype=float
        )
        self.torque_sign = np.array(
            DEFAULT_MOTOR_TORQUE_SIGN if motor_torque_sign is None else motor_torque_sign,
            dtype=float,
        )
        self.rpm_cmd = np.zeros((n, 4))
        self.steps = 0

    @property
    def time(self) -> float:
        """Simulated seconds."""
        return self.steps * self.dt

    def set_rpm(self, rpm: np.ndarray) -> None:
        """Command rotor speeds (N, 4) rpm, held until the next call."""
        self.rpm_cmd[:] = np.broadcast_to(np.asarray(rpm, dtype=float), (self.n, 4))


class NumpyPhysics(RigidBodies):
    """Physics of N drones in one or several worlds, stepped by numba kernels.

    This is the physics alone: commands are rotor speeds (rpm, through the motor model).
    :class:`mapf_envs.sim.Fleet` adds the firmware and the positioning model and runs all
    of it in one fused kernel. Constructor: :class:`RigidBodies`.
    """

    def step(self, k: int = 1) -> None:
        """Advance ``k`` physics steps."""
        s, c = self.state, self.contacts
        run_rpm(
            int(k), self.steps, s.pos, s.vel, s.quat, s.omega, s.rpm, self.rpm_cmd,
            self.world_start, self.boxes, self.arena, self.p, self.e, self.motor_xy,
            self.torque_sign, self.dt, c.crashed, c.reason, c.other, c.crash_step, c.contact,
        )  # fmt: skip
        self.steps += int(k)
