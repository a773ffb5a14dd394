"""Physics alone (no firmware): force model, contacts, and agreement of the two backends."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapf_envs.sim.aero import downwash, drag, ground_effect
from mapf_envs.sim.params import CrazyflieParams, EffectFlags
from mapf_envs.sim.physics_numpy import (
    CONTACT_DRONE,
    CONTACT_FLOOR,
    CONTACT_OBSTACLE,
    REASON_DRONE,
    REASON_FLOOR,
    REASON_OBSTACLE,
    NumpyPhysics,
    world_offsets,
)
from mapf_envs.sim.physics_pybullet import PyBulletPhysics

P = CrazyflieParams()
PV = P.pack()
NO_EFFECTS = EffectFlags(motor_lag=False, drag=False, ground_effect=False, downwash=False)
BACKENDS = [NumpyPhysics, PyBulletPhysics]


def make(backend, starts, **kw):
    return backend(np.asarray(starts, dtype=float), **kw)


def hover(ph) -> None:
    ph.state.rpm[:] = P.hover_rpm
    ph.set_rpm(P.hover_rpm)


@pytest.mark.parametrize("backend", BACKENDS)
def test_free_fall(backend):
    ph = make(backend, [[0.0, 0.0, 2.0]], effects=NO_EFFECTS)
    ph.step(250)  # 0.5 s, motors off
    t = 0.5
    # semi-implicit Euler: z = z0 - g dt^2 k (k + 1) / 2
    k, dt = 250, 1 / 500
    assert ph.state.pos[0, 2] == pytest.approx(
        2.0 - P.gravity * dt * dt * k * (k + 1) / 2, abs=1e-9
    )
    assert ph.state.pos[0, 2] == pytest.approx(2.0 - 0.5 * P.gravity * t * t, abs=0.01)
    assert ph.state.vel[0, 2] == pytest.approx(-P.gravity * t, rel=1e-9)
    if hasattr(ph, "close"):
        ph.close()


def test_hover_rpm_gives_zero_net_force():
    pos = np.array([[0.0, 0.0, 1.0]])
    ph = make(NumpyPhysics, pos, effects=EffectFlags(ground_effect=False))
    ph.state.rpm[:] = P.hover_rpm
    force, torque = ph.wrench()
    assert np.abs(force).max() < 1e-12
    assert np.abs(torque).max() < 1e-15
    assert P.hover_rpm == pytest.approx(14476, abs=1)
    assert P.hover_pwm == pytest.approx(36163, abs=1)
    # and it stays put in the simulator
    ph = make(NumpyPhysics, pos, effects=EffectFlags(ground_effect=False))
    hover(ph)
    ph.step(500)
    assert np.abs(ph.state.pos[0] - pos[0]).max() < 1e-9


def test_yaw_torque_sign():
    """More speed on M1 and M3 (reaction -z) turns the drone clockwise (yaw rate < 0)."""
    ph = make(NumpyPhysics, [[0.0, 0.0, 1.0]], effects=NO_EFFECTS)
    h = P.hover_rpm
    ph.state.rpm[:] = h
    ph.set_rpm([h * 1.01, h * 0.99, h * 1.01, h * 0.99])
    ph.step(50)
    assert ph.state.omega[0, 2] < -0.05
    assert abs(ph.state.omega[0, 0]) < 1e-9 and abs(ph.state.omega[0, 1]) < 1e-9


@pytest.mark.parametrize("tau", [0.02, 0.05])
def test_motor_lag_time_constant(tau):
    ph = make(NumpyPhysics, [[0.0, 0.0, 1.0]], params=CrazyflieParams(motor_tau=tau))
    target = 15000.0
    ph.set_rpm(target)
    k = round(tau * 500)
    ph.step(k)
    assert ph.state.rpm[0, 0] / target == pytest.approx(1.0 - math.exp(-1.0), abs=1e-9)
    ph.step(4 * k)
    assert ph.state.rpm[0, 0] / target == pytest.approx(1.0 - math.exp(-5.0), abs=1e-9)
    no_lag = make(NumpyPhysics, [[0.0, 0.0, 1.0]], effects=EffectFlags(motor_lag=False))
    no_lag.set_rpm(target)
    no_lag.step(1)
    assert no_lag.state.rpm[0, 0] == target


def test_drag_opposes_velocity():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    v = rng.normal(size=(50, 3))
    rpm = np.full((50, 4), P.hover_rpm)
    f = drag(q, v, rpm, PV)
    dots = np.einsum("ij,ij->i", f, v)
    assert np.all(dots < 0.0)
    # magnitude at hover, level, 1 m/s along x: cxy * 4 * w * 2 pi / 60
    f1 = drag(np.array([[0, 0, 0, 1.0]]), np.array([[1.0, 0, 0]]), rpm[:1], PV)
    assert f1[0, 0] == pytest.approx(-P.drag_xy * 4 * P.hover_rpm * 2 * math.pi / 60, rel=1e-12)
    assert abs(f1[0, 0]) == pytest.approx(0.0056, abs=0.0002)
    # in flight: a drone coasting with drag slows more than without
    runs = []
    for eff in (EffectFlags(ground_effect=False), EffectFlags(ground_effect=False, drag=False)):
        ph = make(NumpyPhysics, [[0.0, 0.0, 1.0]], effects=eff)
        hover(ph)
        ph.state.vel[0] = (1.0, 0.0, 0.0)
        ph.step(500)
        runs.append(ph.state.vel[0, 0])
    assert runs[1] == pytest.approx(1.0, abs=1e-12)
    assert 0.7 < runs[0] < 0.95


def test_ground_effect_near_floor_only():
    gain = ground_effect(np.array([0.0, 0.0378, 0.05, 0.1, 0.3, 1.0]), PV)
    assert gain[0] == gain[1] == pytest.approx(11.37 * (0.0231 / (4 * 0.0378)) ** 2)
    assert gain[0] > 0.25
    assert np.all(np.diff(gain[1:]) < 0.0)
    assert gain[4] < 0.005 and gain[5] < 0.0005
    # hover rpm on the floor lifts off, hover rpm at 1 m stays
    low = make(NumpyPhysics, [[0.0, 0.0, 0.0]])
    hover(low)
    low.step(100)
    assert low.state.pos[0, 2] > 0.03
    high = make(NumpyPhysics, [[0.0, 0.0, 1.0]])
    hover(high)
    high.step(100)
    assert abs(high.state.pos[0, 2] - 1.0) < 2e-4


def test_downwash_below_not_beside_and_bounded():
    ws = world_offsets(None, 2)
    ratio = np.ones(2)
    below = downwash(np.array([[0.0, 0.0, 0.75], [0.0, 0.0, 1.0]]), ratio, ws, PV)
    beside = downwash(np.array([[0.0, 0.0, 1.0], [0.3, 0.0, 1.0]]), ratio, ws, PV)
    offset = downwash(np.array([[0.0, 0.0, 0.75], [0.3, 0.0, 1.0]]), ratio, ws, PV)
    weight = P.mass * P.gravity
    assert below[0, 2] == pytest.approx(-P.dw_max_weight_factor * weight)  # capped, 0.25 m below
    assert P.dw_max_weight_factor == 0.1
    assert below[1, 2] == 0.0  # nothing on the upper drone
    assert beside[0, 2] == 0.0 and beside[1, 2] == 0.0
    assert abs(offset[0, 2]) < 1e-3 * weight  # 0.3 m aside: 0.05 % of the weight
    for dz in (1e-9, 1e-4, 0.01, 0.05, 0.1, 0.2, 0.6875, 1.0):
        f = downwash(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0 + dz]]), ratio, ws, PV)
        assert np.isfinite(f).all()
        assert -P.dw_max_weight_factor * weight - 1e-12 <= f[0, 2] <= 0.0
    tiny = downwash(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0 + 1e-9]]), ratio, ws, PV)
    assert abs(tiny[0, 2]) < 1e-6
    # a drone with its motors off blows nothing
    off = downwash(np.array([[0.0, 0.0, 0.75], [0.0, 0.0, 1.0]]), np.zeros(2), ws, PV)
    assert off[0, 2] == 0.0
    # other worlds do not interact
    two = downwash(np.array([[0.0, 0.0, 0.75], [0.0, 0.0, 1.0]]), ratio, world_offsets(
        np.array([0, 1]), 2), PV)  # fmt: skip
    assert two[0, 2] == 0.0


def test_downwash_in_flight():
    starts = [[0.0, 0.0, 0.75], [0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.25, 0.0, 1.0]]
    ph = make(NumpyPhysics, starts, effects=EffectFlags(ground_effect=False))
    hover(ph)
    ph.step(50)  # 0.1 s
    dz = ph.state.pos[:, 2] - np.array(starts)[:, 2]
    assert dz[0] < -0.004  # the drone 0.25 m below sinks measurably (0.1 g: 4.9 mm in 0.1 s)
    assert abs(dz[1]) < 1e-9 and abs(dz[2]) < 1e-9 and abs(dz[3]) < 1e-9


@pytest.mark.parametrize("backend", BACKENDS)
def test_rest_on_floor_and_soft_landing(backend):
    ph = make(backend, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.1]])
    ph.step(500)
    s, c = ph.state, ph.contacts
    assert s.pos[0, 2] == pytest.approx(P.collision_height / 2, abs=2e-3)
    assert s.pos[1, 2] == pytest.approx(P.collision_height / 2, abs=2e-3)
    assert not c.crashed.any()  # a 9 cm drop (1.3 m/s) is below crash_speed
    assert np.all(c.contact & CONTACT_FLOOR)
    assert np.abs(s.vel).max() < 1e-2
    if hasattr(ph, "close"):
        ph.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_hard_floor_impact_is_a_crash(backend):
    ph = make(backend, [[0.0, 0.0, 0.5]])
    ph.step(250)
    assert ph.contacts.crashed[0] and ph.contacts.reason[0] == REASON_FLOOR
    assert ph.state.pos[0, 2] < 0.05
    if hasattr(ph, "close"):
        ph.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_obstacle_and_drone_contacts(backend):
    box = np.array([[[0.5, -0.5, 0.0], [1.0, 0.5, 2.0]]])
    starts = [[0.3, 0.0, 1.0], [3.0, 0.0, 1.0], [3.3, 0.0, 1.0], [6.0, 0.0, 1.0]]
    ph = make(backend, starts, obstacles=box)
    hover(ph)
    ph.state.vel[0] = (1.0, 0.0, 0.0)  # into the box
    ph.state.vel[1] = (0.5, 0.0, 0.0)  # into drone 2
    ph.state.vel[2] = (-0.5, 0.0, 0.0)
    if backend is PyBulletPhysics:
        import pybullet as pb

        for i in (0, 1, 2):
            pb.resetBaseVelocity(ph.ids[i], ph.state.vel[i].tolist(), [0, 0, 0],
                                 physicsClientId=ph.cid)  # fmt: skip
    ph.step(200)
    c = ph.contacts
    assert c.crashed[0] and c.reason[0] == REASON_OBSTACLE and c.other[0] == 0
    assert c.crashed[1] and c.reason[1] == REASON_DRONE and c.other[1] == 2
    assert c.crashed[2] and c.reason[2] == REASON_DRONE and c.other[2] == 1
    assert not c.crashed[3]
    assert abs(ph.state.pos[3, 2] - 1.0) < 1e-3
    assert ph.state.pos[0, 0] < 0.5 - P.collision_radius + 0.01  # not inside the box
    # the crashed drones fall (motors cut) and lie on the floor
    ph.step(500)
    assert np.all(ph.state.pos[:3, 2] < 0.1)
    assert np.all(ph.contacts.contact[:3] & CONTACT_FLOOR)
    assert np.all(np.isfinite(ph.state.pos))
    if backend is NumpyPhysics:
        assert CONTACT_OBSTACLE and CONTACT_DRONE  # bit values exist
    if hasattr(ph, "close"):
        ph.close()


def test_backends_agree_open_loop():
    """Same rpm commands, all effects: numpy and PyBullet integrate the same way."""
    h = P.hover_rpm
    starts = [[0.0, 0.0, 2.0], [0.2, 0.0, 1.85], [1.0, 1.0, 0.0]]
    cmd = np.array([[h * 1.001, h * 0.999, h * 1.001, h * 0.999],
                    [h * 1.0005, h, h, h * 1.0002], [h * 1.05] * 4])  # fmt: skip
    a = make(NumpyPhysics, starts)
    b = make(PyBulletPhysics, starts)
    for ph in (a, b):
        ph.state.rpm[:] = h
        ph.set_rpm(cmd)
    a.step(5)  # the lifting drone leaves the floor contact within 5 steps
    b.step(5)
    a.contacts.contact[:] = 0
    for _ in range(10):
        a.step(50)
        b.step(50)
        assert np.abs(a.state.pos - b.state.pos).max() < 1e-3
    # tilted, spinning, downwash from drone 0 onto drone 1: still within 1 mm after 1 s
    assert np.abs(a.state.omega[1]).max() > 0.01
    b.close()


def test_downwash_world_cutoff_is_bit_identical():
    """The kernel's far-pair shortcut changes no bit: same sums as plain downwash_one."""
    from mapf_envs.sim.aero import downwash_one
    from mapf_envs.sim.physics_numpy import DW_UNDERFLOW_U, downwash_world
    from mapf_envs.sim.state import BODY, WORK

    rng = np.random.default_rng(0)
    skipped = 0
    for trial in range(40):
        n = 12
        pos = rng.uniform([0, 0, 0.02], [8 if trial % 2 else 1.0, 8, 3.0], (n, 3))
        pos[: n // 3, 2] = pos[0, 2] + rng.normal(0.0, 1e-3, n // 3)  # near-equal heights
        ratio = rng.uniform(0.0, 1.8, n)
        ratio[0] = 0.0  # motors off: blows nothing
        force = rng.normal(0.0, 0.1, (n, 3))
        expected = force.copy()
        for i in range(n):
            for j in range(n):
                dz = pos[j, 2] - pos[i, 2]
                if j != i and dz > 0.0 and ratio[j] > 0.0:
                    d = pos[j, :2] - pos[i, :2]
                    dxy = math.sqrt(d[0] * d[0] + d[1] * d[1])
                    expected[i, 2] += downwash_one(dz, dxy, ratio[j], PV)
                    beta = max(abs(PV[16] * dz + PV[17]), PV[18])
                    if dxy > DW_UNDERFLOW_U * beta:
                        skipped += 1
                        assert downwash_one(dz, dxy, ratio[j], PV) == 0.0
        body = np.zeros(n, dtype=BODY)
        work = np.zeros(n, dtype=WORK)
        body["pos"], work["thrust_ratio"], work["force"] = pos, ratio, force
        downwash_world(body, work, 0, n, PV)
        assert np.array_equal(work["force"], expected)
    assert skipped > 50  # the shortcut was exercised
