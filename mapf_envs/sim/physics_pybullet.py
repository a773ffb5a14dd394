"""PyBullet physics of the Crazyflie fleet (the ``physics="pybullet"`` backend).

PyBullet runs headless (``DIRECT``), one world per instance: the floor plane, the obstacle
boxes as static bodies and one merged rigid body per drone (the collision cylinder of
:class:`CrazyflieParams`, mass and principal inertia set explicitly, no damping). The force
model is the numba one of :mod:`mapf_envs.sim.physics_numpy` (motor lag, thrust, ground
effect, drag, bounded downwash): each physics step it yields a world force and a world
torque per drone, which are applied with ``applyExternalForce`` / ``applyExternalTorque``
(the force in the body frame at the centre of mass, the torque in the world frame;
gravity is PyBullet's own); PyBullet integrates and resolves contacts.

Per step the Python work is what PyBullet's API forces, one call per body: two to apply
the wrench (skipped for a drone whose rotors are stopped) and one
``getBasePositionAndOrientation``. Velocities are not read: in free flight Bullet
integrates ``x_{k+1} = x_k + dt v_{k+1}`` and ``q_{k+1} = exp(dt w_{k+1}) q_k``, so the
finite differences of the pose *are* its velocities (to rounding, ~1e-13 m/s). Only a drone
that an analytic test (in numba) finds within ``contact_margin`` of the floor, an obstacle
or another drone gets its velocity read (``getBaseVelocity``, Bullet's contact impulses
change it) and its contacts listed (``getContactPoints``). Crash rules as in the numpy
backend: any contact with an obstacle or a drone; the floor when touched faster than
``crash_speed`` or tilted more than ``crash_tilt``; leaving the arena. A crashed drone gets
no thrust and falls; PyBullet's contacts keep it on whatever it lands on.

Substeps (``setPhysicsEngineParameter(numSubSteps=k)``), measured with PyBullet 3.2.7: the
external force is held over all k substeps of one ``stepSimulation`` and cleared after it
(one call still advances one 1 / rate_hz step), and 10 bodies cost 30 us (k = 2) and 41 us
(k = 4) per step against 25 us (k = 0). Substeps only refine integration and collision
within a step; they cannot cover several 500 Hz control steps per Python call, so the
backend keeps ``numSubSteps=0``.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from mapf_envs.sim.aero import quat_to_matrix
from mapf_envs.sim.params import (
    P_COLL_H,
    P_COLL_R,
    P_CRASH_SPEED,
    P_CRASH_TILT,
    P_GRAVITY,
    P_MASS,
    CrazyflieParams,
    EffectFlags,
)
from mapf_envs.sim.physics_numpy import (
    CONTACT_DRONE,
    CONTACT_FLOOR,
    CONTACT_OBSTACLE,
    REASON_ARENA,
    REASON_DRONE,
    REASON_FLOOR,
    REASON_NUMERIC,
    REASON_OBSTACLE,
    RigidBodies,
    compute_wrench,
    motor_update,
)
from planners.jitcache import njit

CONTACT_MARGIN = 0.02
"""m, drones closer than this to a surface have their contacts queried from PyBullet."""


@njit(cache=True)
def world_wrench(quat, rpm, force, torque, params, out_force, out_torque, active) -> int:
    """PyBullet inputs: body-frame force without gravity (N, 3), world torque (N, 3).

    The force goes in the body (link) frame at the centre of mass: with ``WORLD_FRAME``
    PyBullet reads the point of application as a world position, not the body origin.

    ``force`` includes gravity and ``torque`` is in the body frame (from
    :func:`compute_wrench`). ``active[i]`` is False (and no call is needed) when drone i's
    rotors are stopped. Returns the number of active drones.
    """
    rot = np.empty((3, 3))
    weight = params[P_MASS] * params[P_GRAVITY]
    count = 0
    for i in range(quat.shape[0]):
        spinning = rpm[i, 0] + rpm[i, 1] + rpm[i, 2] + rpm[i, 3] > 0.0
        active[i] = spinning
        if not spinning:
            continue
        count += 1
        quat_to_matrix(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3], rot)
        fx = force[i, 0]
        fy = force[i, 1]
        fz = force[i, 2] + weight
        for a in range(3):
            out_force[i, a] = rot[0, a] * fx + rot[1, a] * fy + rot[2, a] * fz
        for a in range(3):
            out_torque[i, a] = (
                rot[a, 0] * torque[i, 0] + rot[a, 1] * torque[i, 1] + rot[a, 2] * torque[i, 2]
            )
    return count


@njit(cache=True)
def absorb_poses(
    new_pose, pos, vel, quat, omega, prev_vel, dt, boxes, arena, params, step,
    crashed, reason, other, crash_step, contact, near,
) -> int:  # fmt: skip
    """Take the poses PyBullet computed; derive velocities; flag drones near contacts.

    Velocities: ``(x_new - x) / dt``; body rates from ``q_new q^-1 = exp(dt w_world)``.
    ``prev_vel`` keeps the velocity before the step (impact speed for floor contacts).
    Sets ``near[i]`` for drones within ``CONTACT_MARGIN`` of the floor, a box or another
    drone and returns their count (-1, and nothing changed, if a pose is not finite).
    ``new_pose`` (N, 7): position and quaternion (x, y, z, w). Marks arena exits as crashes.
    """
    n = pos.shape[0]
    for i in range(n):
        for a in range(7):
            if not math.isfinite(new_pose[i, a]):
                return -1
    r = params[P_COLL_R]
    half_h = 0.5 * params[P_COLL_H]
    rot = np.empty((3, 3))
    count = 0
    for i in range(n):
        contact[i] = 0
        for a in range(3):
            prev_vel[i, a] = vel[i, a]
            vel[i, a] = (new_pose[i, a] - pos[i, a]) / dt
            pos[i, a] = new_pose[i, a]
        # relative rotation d = q_new * conj(q): world-frame rotation over the step
        ax, ay, az, aw = new_pose[i, 3], new_pose[i, 4], new_pose[i, 5], new_pose[i, 6]
        bx, by, bz, bw = -quat[i, 0], -quat[i, 1], -quat[i, 2], quat[i, 3]
        dx = aw * bx + ax * bw + ay * bz - az * by
        dy = aw * by - ax * bz + ay * bw + az * bx
        dz = aw * bz + ax * by - ay * bx + az * bw
        dw = aw * bw - ax * bx - ay * by - az * bz
        if dw < 0.0:
            dx, dy, dz, dw = -dx, -dy, -dz, -dw
        s = math.sqrt(dx * dx + dy * dy + dz * dz)
        angle = 2.0 * math.atan2(s, dw)
        k = angle / (s * dt) if s > 1e-15 else 2.0 / dt
        wx, wy, wz = dx * k, dy * k, dz * k
        for a in range(4):
            quat[i, a] = new_pose[i, 3 + a]
        quat_to_matrix(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3], rot)
        for a in range(3):
            omega[i, a] = rot[0, a] * wx + rot[1, a] * wy + rot[2, a] * wz
        for a in range(3):
            if pos[i, a] < arena[0, a] or pos[i, a] > arena[1, a]:
                if not crashed[i]:
                    crashed[i] = True
                    reason[i] = REASON_ARENA
                    crash_step[i] = step
        # analytic proximity (conservative): floor, boxes, other drones
        cos_t = min(max(rot[2, 2], -1.0), 1.0)
        sin_t = math.sqrt(max(0.0, 1.0 - cos_t * cos_t))
        is_near = pos[i, 2] - (half_h * abs(cos_t) + r * sin_t) < CONTACT_MARGIN
        for b in range(boxes.shape[0]):
            if is_near:
                break
            ex = r + CONTACT_MARGIN
            if (
                pos[i, 0] > boxes[b, 0, 0] - ex
                and pos[i, 0] < boxes[b, 1, 0] + ex
                and pos[i, 1] > boxes[b, 0, 1] - ex
                and pos[i, 1] < boxes[b, 1, 1] + ex
                and pos[i, 2] > boxes[b, 0, 2] - r - CONTACT_MARGIN
                and pos[i, 2] < boxes[b, 1, 2] + r + CONTACT_MARGIN
            ):
                is_near = True
        near[i] = is_near
    for i in range(n):
        for j in range(i + 1, n):
            ddx = pos[j, 0] - pos[i, 0]
            ddy = pos[j, 1] - pos[i, 1]
            ddz = pos[j, 2] - pos[i, 2]
            lim = 2.0 * r + CONTACT_MARGIN
            if ddx * ddx + ddy * ddy + ddz * ddz < lim * lim:
                near[i] = True
                near[j] = True
    for i in range(n):
        if near[i]:
            count += 1
    return count


class PyBulletPhysics(RigidBodies):
    """One PyBullet world with N drones; same state records as :class:`NumpyPhysics`."""

    def __init__(
        self,
        starts: np.ndarray,
        rate_hz: float = 500.0,
        params: CrazyflieParams | None = None,
        effects: EffectFlags | None = None,
        obstacles: np.ndarray | None = None,
        arena=None,
        motor_positions: np.ndarray | None = None,
        motor_torque_sign: np.ndarray | None = None,
        yaw: np.ndarray | None = None,
    ) -> None:
        super().__init__(
            starts, rate_hz, params, effects, obstacles, arena, None, motor_positions,
            motor_torque_sign, yaw,
        )  # fmt: skip
        n = self.n
        # scratch
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        self.thrust_ratio = np.zeros(n)
        self.pb_force = np.zeros((n, 3))
        self.pb_torque = np.zeros((n, 3))
        self.active = np.zeros(n, dtype=np.bool_)
        self.near = np.zeros(n, dtype=np.bool_)
        self.prev_vel = np.zeros((n, 3))
        self.new_pose = np.zeros((n, 7))
        self._new_pose_flat = self.new_pose.reshape(-1)  # a view
        self._build()

    def _build(self) -> None:
        cid = pb.connect(pb.DIRECT)
        self.cid = cid
        pb.resetSimulation(physicsClientId=cid)
        pb.setGravity(0.0, 0.0, -self.params.gravity, physicsClientId=cid)
        pb.setTimeStep(self.dt, physicsClientId=cid)
        pb.setPhysicsEngineParameter(
            numSubSteps=0, deterministicOverlappingPairs=1, physicsClientId=cid
        )
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid)
        self.floor_id = pb.createMultiBody(0.0, plane, physicsClientId=cid)
        pb.changeDynamics(
            self.floor_id, -1, lateralFriction=self.params.floor_friction, physicsClientId=cid
        )
        self.obstacle_ids: dict[int, int] = {}
        for b, box in enumerate(self.boxes):
            shape = pb.createCollisionShape(
                pb.GEOM_BOX, halfExtents=list(0.5 * (box[1] - box[0])), physicsClientId=cid
            )
            body = pb.createMultiBody(
                0.0, shape, basePosition=list(0.5 * (box[0] + box[1])), physicsClientId=cid
            )
            self.obstacle_ids[body] = b
        cyl = pb.createCollisionShape(
            pb.GEOM_CYLINDER,
            radius=self.params.collision_radius,
            height=self.params.collision_height,
            physicsClientId=cid,
        )
        self.ids: list[int] = []
        for i in range(self.n):
            body = pb.createMultiBody(
                self.params.mass,
                cyl,
                basePosition=list(self.state.pos[i]),
                baseOrientation=list(self.state.quat[i]),
                physicsClientId=cid,
            )
            pb.changeDynamics(
                body,
                -1,
                linearDamping=0.0,
                angularDamping=0.0,
                localInertiaDiagonal=list(self.params.inertia),
                lateralFriction=self.params.floor_friction,
                restitution=0.0,
                physicsClientId=cid,
            )
            self.ids.append(body)
        self.drone_index = {b: i for i, b in enumerate(self.ids)}

    def prepare(self) -> None:
        """Motor model and wrench of the current state into the PyBullet inputs (numba)."""
        s = self.state
        motor_update(s.rpm, self.rpm_cmd, self.contacts.crashed, self.dt, self.p, self.e)
        compute_wrench(
            s.pos, s.vel, s.quat, s.rpm, self.world_start, self.p, self.e, self.motor_xy,
            self.torque_sign, self.force, self.torque,
        )  # fmt: skip
        world_wrench(
            s.quat, s.rpm, self.force, self.torque, self.p, self.pb_force, self.pb_torque,
            self.active,
        )  # fmt: skip

    def push(self) -> None:
        """Apply the prepared wrenches, step PyBullet once and read the poses (``new_pose``).

        Only the per-body PyBullet calls are left in Python, with their arguments
        positional (keyword parsing costs about 0.3 us per call, a fifth of a pose read):
        the wrenches come out as lists in two ``tolist`` calls and the poses go back in
        one slice assignment."""
        cid = self.cid
        apply_force = pb.applyExternalForce
        apply_torque = pb.applyExternalTorque
        link_frame = pb.LINK_FRAME
        world_frame = pb.WORLD_FRAME
        origin = (0.0, 0.0, 0.0)
        for body, on, f, t in zip(
            self.ids, self.active.tolist(), self.pb_force.tolist(), self.pb_torque.tolist()
        ):
            if on:
                apply_force(body, -1, f, origin, link_frame, cid)
                apply_torque(body, -1, t, world_frame, cid)
        pb.stepSimulation(cid)
        get_pose = pb.getBasePositionAndOrientation
        flat: list[float] = []
        for body in self.ids:
            p, q = get_pose(body, cid)
            flat += p
            flat += q
        self._new_pose_flat[:] = flat
        self.steps += 1

    def absorb(self) -> None:
        """Take the poses read by :meth:`push` into the state; handle contacts (numba)."""
        s, c = self.state, self.contacts
        n_near = absorb_poses(
            self.new_pose, s.pos, s.vel, s.quat, s.omega, self.prev_vel, self.dt,
            self.boxes, self.arena, self.p, self.steps, c.crashed, c.reason, c.other,
            c.crash_step, c.contact, self.near,
        )  # fmt: skip
        self.after_absorb(n_near)

    def after_absorb(self, n_near: int) -> None:
        """Python part of absorbing a step: non-finite poses (-1) and near contacts (> 0)."""
        if n_near < 0:
            self._reset_nonfinite()
            self.absorb()
        elif n_near > 0:
            self._contacts()

    def advance(self) -> None:
        """One PyBullet step with the prepared wrenches, then absorb its result."""
        self.push()
        self.absorb()

    def _reset_nonfinite(self) -> None:
        bad = ~np.isfinite(self.new_pose).all(axis=1)
        c = self.contacts
        cid = self.cid
        for i in np.flatnonzero(bad):
            pos = self.state.pos[i].tolist()
            pb.resetBasePositionAndOrientation(self.ids[i], pos, [0, 0, 0, 1], physicsClientId=cid)
            pb.resetBaseVelocity(self.ids[i], [0, 0, 0], [0, 0, 0], physicsClientId=cid)
            self.new_pose[i] = pos + [0.0, 0.0, 0.0, 1.0]
            self.state.quat[i] = (0.0, 0.0, 0.0, 1.0)
            self.state.vel[i] = 0.0
            if not c.crashed[i]:
                c.crashed[i] = True
                c.reason[i] = REASON_NUMERIC
                c.crash_step[i] = self.steps

    def _contacts(self) -> None:
        """Exact velocities and contact classification for the drones flagged as near."""
        s, c, cid = self.state, self.contacts, self.cid
        crash_speed = self.p[P_CRASH_SPEED]
        crash_tilt = self.p[P_CRASH_TILT]
        for i in np.flatnonzero(self.near):
            body = self.ids[i]
            lin, ang = pb.getBaseVelocity(body, physicsClientId=cid)
            s.vel[i] = lin
            w = np.asarray(ang)
            x, y, z, qw = s.quat[i]
            # world -> body: R^T w
            rot = np.array(
                [
                    [1 - 2 * (y * y + z * z), 2 * (x * y - z * qw), 2 * (x * z + y * qw)],
                    [2 * (x * y + z * qw), 1 - 2 * (x * x + z * z), 2 * (y * z - x * qw)],
                    [2 * (x * z - y * qw), 2 * (y * z + x * qw), 1 - 2 * (x * x + y * y)],
                ]
            )
            s.omega[i] = rot.T @ w
            for point in pb.getContactPoints(bodyA=body, physicsClientId=cid):
                other = point[2]
                if other == self.floor_id:
                    c.contact[i] |= CONTACT_FLOOR
                    tilt = math.acos(min(1.0, max(-1.0, rot[2, 2])))
                    if not c.crashed[i] and (
                        self.prev_vel[i, 2] < -crash_speed or tilt > crash_tilt
                    ):
                        self._crash(i, REASON_FLOOR, -1)
                elif other in self.obstacle_ids:
                    c.contact[i] |= CONTACT_OBSTACLE
                    self._crash(i, REASON_OBSTACLE, self.obstacle_ids[other])
                elif other in self.drone_index:
                    c.contact[i] |= CONTACT_DRONE
                    self._crash(i, REASON_DRONE, self.drone_index[other])

    def _crash(self, i: int, reason: int, other: int) -> None:
        c = self.contacts
        if not c.crashed[i]:
            c.crashed[i] = True
            c.reason[i] = reason
            c.other[i] = other
            c.crash_step[i] = self.steps

    def step(self, k: int = 1) -> None:
        """Advance ``k`` physics steps with the commanded rotor speeds (physics alone)."""
        for _ in range(int(k)):
            self.prepare()
            self.advance()

    def close(self) -> None:
        """Disconnect from PyBullet (idempotent)."""
        if self.cid is not None and pb.isConnected(self.cid):
            pb.disconnect(self.cid)
        self.cid = None
