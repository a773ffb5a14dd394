"""Tests of the Crazyflie firmware emulation (mapf_envs.sim.firmware)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from mapf_envs.commands import (
    FullStateSetpoint,
    GoTo,
    HighLevelStop,
    Land,
    NotifyStop,
    PolyPiece,
    PositionSetpoint,
    StartTrajectory,
    StopSetpoint,
    Takeoff,
    UploadTrajectory,
    VelocitySetpoint,
)
from mapf_envs.sim import firmware as fwm
from mapf_envs.sim.firmware import Firmware, FirmwareConfig, Mode
from mapf_envs.sim.state import FIRMWARE, FIRMWARE_CONFIG, POSITIONING

DT = 1.0 / 500.0
MASS = 0.027
INERTIA = np.array([1.4e-5, 1.4e-5, 2.17e-5])
KM_OVER_KF = 7.94e-12 / 3.16e-10


def hover_est(n: int, pos=(0.0, 0.0, 1.0)) -> np.ndarray:
    est = np.zeros((n, 12))
    est[:, 0:3] = pos
    return est


class RigidBodies:
    """Minimal quadrotor rigid-body model to close the loop in tests: first-order motor lag
    (30 ms), no drag. Without a motor lag the firmware's rate D term (Kd 2.5) oscillates
    at the Nyquist rate of the 500 Hz loop, so the lag is needed, as on the real drone."""

    motor_tau = 0.03

    def __init__(self, pos: np.ndarray, yaw: np.ndarray | None = None) -> None:
        n = len(pos)
        self.pos = np.array(pos, dtype=float)
        self.vel = np.zeros((n, 3))
        self.R = np.repeat(np.eye(3)[None], n, axis=0)
        if yaw is not None:
            for i, y in enumerate(yaw):
                c, s = math.cos(y), math.sin(y)
                self.R[i] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
        self.omega = np.zeros((n, 3))
        self.motors: np.ndarray | None = None

    def est(self) -> np.ndarray:
        R = self.R
        out = np.zeros((len(self.pos), 12))
        out[:, 0:3] = self.pos
        out[:, 3:6] = self.vel
        out[:, 6] = np.arctan2(R[:, 2, 1], R[:, 2, 2])
        out[:, 7] = -np.arcsin(np.clip(R[:, 2, 0], -1, 1))
        out[:, 8] = np.arctan2(R[:, 1, 0], R[:, 0, 0])
        out[:, 9:12] = self.omega
        return out

    def step(self, pwm: np.ndarray, dt: float = DT) -> None:
        if self.motors is None:
            self.motors = np.array(pwm, dtype=float)
        self.motors += (pwm - self.motors) * (dt / self.motor_tau)
        f = self.motors / 65535.0 * 0.12  # (n, 4) N
        xy = fwm.MOTOR_POSITIONS
        tau = np.stack([f @ xy[:, 1], -(f @ xy[:, 0]), KM_OVER_KF * (f @ fwm.MOTOR_SPIN)], axis=1)
        acc = self.R[:, :, 2] * (f.sum(axis=1) / MASS)[:, None]
        acc[:, 2] -= 9.81
        self.vel += acc * dt
        self.pos += self.vel * dt
        w = self.omega
        wdot = (tau - np.cross(w, w * INERTIA)) / INERTIA
        self.omega = w + wdot * dt
        for i in range(len(self.pos)):
            th = self.omega[i] * dt
            a = np.linalg.norm(th)
            if a > 0:
                k = th / a
                K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
                self.R[i] = self.R[i] @ (np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K)
            if self.pos[i, 2] < 0.0:
                self.pos[i, 2] = 0.0
                self.vel[i] = 0.0


def run(fw: Firmware, est: np.ndarray, t0: float, t1: float) -> np.ndarray:
    """Tick at 500 Hz with a fixed estimate from t0 (inclusive) to t1; returns the last PWM."""
    pwm = np.zeros((fw.n, 4))
    for k in range(int(round((t1 - t0) / DT))):
        pwm = fw.tick(t0 + k * DT, est)
    return pwm


def fly(fw: Firmware, body: RigidBodies, t0: float, t1: float) -> float:
    """Run firmware + rigid bodies from t0 to t1; returns the end time."""
    t = t0
    for _ in range(int(round((t1 - t0) / DT))):
        pwm = fw.tick(t, body.est())
        body.step(pwm)
        t += DT
    return t


# ----------------------------------------------------------------- pure helpers
def test_mixer_shifts_all_motors_down_by_the_excess() -> None:
    out = np.zeros(4)
    fwm.mix_legacy(65000.0, 0.0, 2000.0, 0.0, out)
    # m1 = m4 = 66000, m2 = m3 = 64000 -> all lowered by 465
    np.testing.assert_array_equal(out, [65535.0, 63535.0, 63535.0, 65535.0])
    fwm.mix_legacy(30000.0, 1000.0, -600.0, 100.0, out)
    np.testing.assert_array_equal(
        out,
        [
            30000 - 500 - 300 + 100,
            30000 - 500 + 300 - 100,
            30000 + 500 + 300 + 100,
            30000 + 500 - 300 - 100,
        ],
    )
    fwm.mix_legacy(100.0, 1000.0, 0.0, 0.0, out)
    np.testing.assert_array_equal(out, [0.0, 0.0, 600.0, 600.0])


def test_motor_layout_is_consistent_with_the_mixer() -> None:
    # positive roll control raises the +y motors, positive pitch control the +x motors
    out = np.zeros(4)
    fwm.mix_legacy(30000.0, 2000.0, 0.0, 0.0, out)
    assert np.all(fwm.MOTOR_POSITIONS[out > 30000.0, 1] > 0)
    fwm.mix_legacy(30000.0, 0.0, 2000.0, 0.0, out)
    assert np.all(fwm.MOTOR_POSITIONS[out > 30000.0, 0] > 0)
    # positive yaw control raises the motors whose reaction torque is negative
    fwm.mix_legacy(30000.0, 0.0, 0.0, 1000.0, out)
    assert np.all(fwm.MOTOR_SPIN[out > 30000.0] < 0)
    assert fwm.MOTOR_POSITIONS.shape == (4, 2)


def _pid_records(**gains) -> tuple[np.ndarray, np.ndarray]:
    """A FIRMWARE record and a FIRMWARE_CONFIG record with PID 0's gains set."""
    fw = np.zeros(1, dtype=FIRMWARE)
    fc = np.zeros(1, dtype=FIRMWARE_CONFIG)
    for name, value in gains.items():
        fc[name][0, 0] = value
    return fw, fc


def test_pid_step_known_values() -> None:
    fw, fc = _pid_records(kp=2.0, ki=10.0, kd=0.5, i_limit=0.05)
    fw["pid_prev"][0, 0] = 1.0  # previous measurement
    out = fwm.pid_update(fw, fc, 0, 3.0, 1.0, 0.01, False)
    # P = 4, D on the measurement = 0 (no change), I = 10 * 0.02
    assert out == pytest.approx(4.0 + 0.2)
    out = fwm.pid_update(fw, fc, 0, 3.0, 1.1, 0.01, False)
    # P = 3.8, D = 0.5 * -(0.1 / 0.01) = -5, integral clamped at 0.05 -> I = 0.5
    assert fw["pid_integral"][0, 0] == pytest.approx(0.039)
    assert out == pytest.approx(3.8 - 5.0 + 0.39)
    out = fwm.pid_update(fw, fc, 0, 3.0, 1.1, 0.01, False)
    assert fw["pid_integral"][0, 0] == pytest.approx(0.05)
    fc["o_limit"][0, 0] = 1.0
    assert fwm.pid_update(fw, fc, 0, 3.0, 1.1, 0.01, False) == pytest.approx(1.0)
    # yaw errors wrap
    fw2, fc2 = _pid_records(kp=1.0, kd=1.0)
    fw2["pid_prev"][0, 0] = 179.0
    out = fwm.pid_update(fw2, fc2, 0, 170.0, -179.0, 1.0, True)
    assert out == pytest.approx(-11.0 - 2.0)


def test_saturate_int16() -> None:
    assert fwm.saturate_int16(40000.0) == 32767.0
    assert fwm.saturate_int16(-40000.0) == -32767.0
    assert fwm.saturate_int16(-12.7) == -12.0


# ----------------------------------------------------------------- controller
def test_hover_at_setpoint_gives_base_thrust_and_level_attitude() -> None:
    fw = Firmware(2)
    est = hover_est(2)
    fw.reset(est[:, 0:3], flying=[True, True])
    for k in range(10):
        pwm = fw.tick(k * DT, est)
        np.testing.assert_array_equal(pwm, 36000.0)
    np.testing.assert_allclose(fw.state["att_des"][:, 0:2], 0.0)
    assert list(fw.mode) == [Mode.HL, Mode.HL]
    assert fw.motors_on.all()


def test_x_error_pitches_forward_and_y_error_rolls_left() -> None:
    fw = Firmware(2)
    est = hover_est(2)
    fw.reset(np.array([[0.1, 0.0, 1.0], [0.0, 0.1, 1.0]]), flying=[True, True])
    pwm = fw.tick(0.0, est)
    att = fw.state["att_des"][:, 0:2]
    # x: vel setpoint 2 * 0.1 = 0.2 m/s -> legacy pitch -(25 * 0.2 + 1 * 0.2 * 0.01) deg
    assert att[0, 1] == pytest.approx(-5.002)
    assert att[0, 0] == pytest.approx(0.0)
    # nose down: the front motors (M1, M4) slow down
    assert pwm[0, 0] < pwm[0, 1] and pwm[0, 3] < pwm[0, 2]
    # y: roll -5 deg (legacy = standard for roll): right side (M1, M2) speeds up
    assert att[1, 0] == pytest.approx(-5.002)
    assert pwm[1, 0] > pwm[1, 3] and pwm[1, 1] > pwm[1, 2]


def test_closed_loop_go_to_reaches_goal_with_yaw() -> None:
    fw = Firmware(1)
    body = RigidBodies(np.array([[0.0, 0.0, 1.0]]))
    fw.reset(body.pos, flying=[True])
    t = fly(fw, body, 0.0, 1.0)
    assert np.linalg.norm(body.pos[0] - [0, 0, 1]) < 0.02
    fw.submit(0, GoTo(1.0, 0.5, 1.2, math.radians(90), duration=3.0), t, body.est())
    t = fly(fw, body, t, t + 5.0)
    assert np.linalg.norm(body.pos[0] - [1.0, 0.5, 1.2]) < 0.05
    assert body.est()[0, 8] == pytest.approx(math.pi / 2, abs=0.05)
    assert np.linalg.norm(body.vel[0]) < 0.05


# ----------------------------------------------------------------- high-level commander
def test_go_to_setpoint_follows_the_polynomial() -> None:
    fw = Firmware(1)
    est = hover_est(1)
    fw.reset(est[:, 0:3], flying=[True])
    fw.tick(0.0, est)
    fw.submit(0, GoTo(2.0, 0.0, 1.0, 0.0, duration=2.0), 0.0, est)
    for k in range(1, 500):
        fw.tick(k * DT, est)
        if k == 250:  # t = 0.5 s, s = 1/4 (an HL tick: 250 % 5 == 0)
            s = 0.25
            pos, vel, _ = fw.setpoint()
            assert pos[0, 0] == pytest.approx(2.0 * (35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7))
            assert vel[0, 0] > 0
    ev = fw.plan_eval(0, 1.0)
    assert ev[0] == pytest.approx(1.0)
    assert ev[3] == pytest.approx(2.1875 * 2.0 / 2.0)


def test_go_to_from_idle_starts_from_the_estimate() -> None:
    fw = Firmware(1)
    est = hover_est(1, (0.3, 0.2, 0.8))
    est[0, 3:6] = (0.5, 0.0, 0.0)
    fw.tick(0.0, est)
    assert fw.hl_state(0) == "IDLE"
    fw.submit(0, GoTo(1.0, 0.0, 0.0, 0.0, duration=2.0, relative=True), 0.0, est)
    ev = fw.plan_eval(0, 0.0)
    np.testing.assert_allclose(ev[0:3], [0.3, 0.2, 0.8])
    np.testing.assert_allclose(ev[3:6], [0.5, 0.0, 0.0])
    np.testing.assert_allclose(ev[6:9], 0.0, atol=1e-12)
    np.testing.assert_allclose(fw.plan_eval(0, 2.0)[0:3], [1.3, 0.2, 0.8])


def test_go_to_mid_flight_continues_from_plan_state() -> None:
    fw = Firmware(1)
    est = hover_est(1)
    fw.reset(est[:, 0:3], flying=[True])
    fw.submit(0, GoTo(1.0, 0.0, 1.0, 0.0, duration=2.0), 0.0, est)
    before = fw.plan_eval(0, 0.7).copy()
    fw.submit(0, GoTo(0.0, 1.0, 1.0, 0.0, duration=2.0), 0.7, est)
    after = fw.plan_eval(0, 0.7)
    np.testing.assert_allclose(after[0:9], before[0:9], atol=1e-12)
    np.testing.assert_allclose(fw.plan_eval(0, 2.7)[0:3], [0.0, 1.0, 1.0], atol=1e-12)


def test_takeoff_is_refused_unless_idle() -> None:
    fw = Firmware(1)
    est = hover_est(1, (0.0, 0.0, 0.0))
    fw.submit(0, Takeoff(1.0, 2.0), 0.0, est)
    assert fw.hl_state(0) == "FLYING"
    assert fw.mode_of(0) == Mode.HL
    np.testing.assert_allclose(fw.plan_eval(0, 2.0)[0:3], [0.0, 0.0, 1.0])
    fw.submit(0, Takeoff(2.0, 2.0), 0.5, est)
    assert fw.events[-1][1] == 0 and "Takeoff refused" in fw.events[-1][2]
    np.testing.assert_allclose(fw.plan_eval(0, 2.0)[0:3], [0.0, 0.0, 1.0])


def test_land_then_idle_then_motors_off() -> None:
    fw = Firmware(1)
    body = RigidBodies(np.array([[0.0, 0.0, 1.0]]))
    fw.reset(body.pos, flying=[True])
    t = fly(fw, body, 0.0, 0.5)
    fw.submit(0, Land(0.0, 2.0), t, body.est())
    assert fw.hl_state(0) == "LANDING"
    fw.submit(0, Land(0.0, 2.0), t, body.est())
    assert "already landing" in fw.events[-1][2]
    t = fly(fw, body, t, t + 1.9)
    assert fw.motors_on[0]
    t = fly(fw, body, t, t + 0.2)
    assert fw.hl_state(0) == "IDLE"
    assert fw.mode_of(0) == Mode.IDLE
    assert not fw.motors_on[0]
    assert np.all(fw.tick(t, body.est()) == 0.0)
    assert any("landed" in e[2] for e in fw.events)
    assert body.pos[0, 2] < 0.1


def test_high_level_stop_switches_motors_off() -> None:
    fw = Firmware(1)
    est = hover_est(1)
    fw.reset(est[:, 0:3], flying=[True])
    assert fw.tick(0.0, est).min() > 0
    fw.submit(0, HighLevelStop(), DT, est)
    pwm = run(fw, est, DT, 0.01 + DT)  # the next HL tick writes the null setpoint
    assert np.all(pwm == 0.0)
    assert fw.mode_of(0) == Mode.IDLE


def test_group_masks() -> None:
    fw = Firmware(4, groups=[0, 1, 2, 3])
    est = hover_est(4, (0.0, 0.0, 0.0))
    fw.broadcast(Takeoff(1.0, 2.0, group_mask=1), 0.0, est)
    assert [fw.hl_state(i) for i in range(4)] == ["IDLE", "FLYING", "IDLE", "FLYING"]
    fw.broadcast(Takeoff(1.0, 2.0, group_mask=2), 0.0, est)
    assert [fw.hl_state(i) for i in range(4)] == ["IDLE", "FLYING", "FLYING", "FLYING"]
    fw.broadcast(Takeoff(1.0, 2.0, group_mask=0), 0.0, est)  # mask 0 = all
    assert fw.hl_state(0) == "FLYING"
    assert any("group mask" in e[2] and e[1] == 0 for e in fw.events)
    fw.set_group_mask(0, 4)
    fw.submit(0, Land(0.0, 1.0, group_mask=4), 0.1, est)
    assert fw.hl_state(0) == "LANDING"


def _piece(p0, p1, duration: float) -> PolyPiece:
    coeffs = []
    for a, b in zip(p0, p1, strict=True):
        c = [0.0] * 8
        c[0], c[1] = a, (b - a) / duration
        coeffs.append(tuple(c))
    return PolyPiece(duration, tuple(coeffs))


def test_trajectory_upload_limit() -> None:
    fw = Firmware(2)
    est = hover_est(2)
    piece = _piece((0, 0, 1, 0), (1, 0, 1, 0), 1.0)
    fw.submit(0, UploadTrajectory(0, (piece,) * 30), 0.0, est)
    fw.submit(0, UploadTrajectory(1, (piece,)), 0.0, est)  # 31 pieces = 4092 bytes
    with pytest.raises(ValueError, match="trajectory memory"):
        fw.submit(0, UploadTrajectory(2, (piece,)), 0.0, est)
    with pytest.raises(ValueError, match="trajectory memory"):
        fw.submit(1, UploadTrajectory(0, (piece,) * 32), 0.0, est)
    fw.submit(0, UploadTrajectory(0, (piece,) * 2), 0.0, est)  # replacing frees memory
    fw.submit(0, UploadTrajectory(2, (piece,) * 28), 0.0, est)
    with pytest.raises(ValueError, match="trajectory_id"):
        fw.submit(0, UploadTrajectory(10, (piece,)), 0.0, est)


def test_start_trajectory_relative_reversed_time_scale() -> None:
    fw = Firmware(1)
    est = hover_est(1, (2.0, 2.0, 1.0))
    fw.reset(est[:, 0:3], flying=[True])
    pieces = (_piece((0, 0, 1, 0), (1, 0, 1, 0), 1.0), _piece((1, 0, 1, 0), (1, 2, 1, 0), 2.0))
    fw.submit(0, StartTrajectory(0), 0.0, est)
    assert "not defined" in fw.events[-1][2]
    fw.submit(0, UploadTrajectory(0, pieces), 0.0, est)
    fw.submit(0, StartTrajectory(0, time_scale=2.0), 1.0, est)
    ev = fw.plan_eval(0, 2.0)  # 1 s in, scaled: original 0.5 s
    np.testing.assert_allclose(ev[0:6], [0.5, 0.0, 1.0, 0.5, 0.0, 0.0])
    np.testing.assert_allclose(fw.plan_eval(0, 10.0)[0:3], [1.0, 2.0, 1.0])  # end held
    fw = Firmware(1)
    fw.reset(est[:, 0:3], flying=[True])
    fw.submit(0, UploadTrajectory(0, pieces), 0.0, est)
    fw.submit(0, StartTrajectory(0, relative=True, reversed=True), 10.0, est)
    ev = fw.plan_eval(0, 10.0)  # starts at the current plan position (2, 2, 1)
    np.testing.assert_allclose(ev[0:3], [2.0, 2.0, 1.0])
    ev = fw.plan_eval(0, 12.5)  # original time 0.5 s, shifted by (1, 0, 0)
    np.testing.assert_allclose(ev[0:6], [1.5, 0.0, 1.0, -1.0, 0.0, 0.0])
    run(fw, est, 12.5, 12.5 + 5 * DT)
    np.testing.assert_allclose(fw.setpoint()[0][0], [1.5, 0.0, 1.0])
    np.testing.assert_allclose(fw.plan_eval(0, 20.0)[0:3], [1.0, 0.0, 1.0])


# ----------------------------------------------------------------- commander and watchdog
def test_streaming_stops_high_level_and_notify_stop_hands_back() -> None:
    fw = Firmware(1)
    est = hover_est(1)
    fw.reset(est[:, 0:3], flying=[True])
    run(fw, est, 0.0, 0.01)
    fw.submit(0, GoTo(1.0, 0.0, 1.0, 0.0, duration=2.0), 0.01, est)
    fw.submit(0, PositionSetpoint(0.0, 0.5, 1.0), 0.01, est)
    assert fw.mode_of(0) == Mode.STREAM_POSITION
    assert fw.hl_state(0) == "IDLE"
    run(fw, est, 0.01, 0.03)
    np.testing.assert_allclose(fw.setpoint()[0][0], [0.0, 0.5, 1.0])
    # a go_to while streaming is planned but cannot take over (lower priority)
    fw.submit(0, GoTo(1.0, 0.0, 1.0, 0.0, duration=2.0), 0.03, est)
    run(fw, est, 0.03, 0.05)
    np.testing.assert_allclose(fw.setpoint()[0][0], [0.0, 0.5, 1.0])
    assert fw.mode_of(0) == Mode.STREAM_POSITION
    # NotifyStop hands back: a go_to (from the estimate) right after it takes effect
    fw.submit(0, NotifyStop(), 0.05, est)
    fw.submit(0, GoTo(1.0, 0.0, 1.0, 0.0, duration=2.0), 0.05, est)
    run(fw, est, 0.05, 0.07)
    assert fw.mode_of(0) == Mode.HL
    assert 0.0 < fw.setpoint()[0][0, 0] < 0.01
    assert fw.setpoint()[0][0, 1] == pytest.approx(0.0)
    assert run(fw, est, 0.07, 0.1).min() > 0.0
    # NotifyStop without a high-level command: planner idle -> motors off
    fw.submit(0, VelocitySetpoint(0.1, 0.0, 0.0), 0.1, est)
    assert fw.hl_state(0) == "IDLE"
    assert run(fw, est, 0.1, 0.12).min() > 0.0
    fw.submit(0, NotifyStop(), 0.12, est)
    assert np.all(run(fw, est, 0.12, 0.14) == 0.0)
    assert fw.mode_of(0) == Mode.IDLE


def test_stop_setpoint_cuts_motors_without_locking() -> None:
    fw = Firmware(1)
    est = hover_est(1)
    fw.reset(est[:, 0:3], flying=[True])
    fw.tick(0.0, est)
    fw.submit(0, StopSetpoint(), 0.002, est)
    for k in range(1, 1500):
        pwm = fw.tick(0.002 * k, est)
    assert np.all(pwm == 0.0)
    assert fw.mode_of(0) == Mode.STREAM_STOP
    assert not fw.locked[0]


def test_watchdog_levels_out_then_locks() -> None:
    fw = Firmware(1)
    est = hover_est(1)
    est[0, 0] = -0.2  # position error in x: the position loop would pitch
    fw.submit(0, PositionSetpoint(0.0, 0.0, 1.0), 0.0, est)
    t = 0.0
    att = fw.state["att_des"][0, 0:2]
    while t < 0.49:
        pwm = fw.tick(t, est)
        t += DT
    assert fw.mode_of(0) == Mode.STREAM_POSITION
    assert att[1] < -1.0  # pitching toward +x
    while t < 0.52:
        pwm = fw.tick(t, est)
        t += DT
    assert fw.mode_of(0) == Mode.LEVEL_OUT
    np.testing.assert_allclose(att, 0.0)
    assert pwm.min() > 30000.0  # z keeps its thrust behaviour
    assert any("levelling out" in e[2] for e in fw.events)
    while t < 1.99:
        pwm = fw.tick(t, est)
        t += DT
    assert fw.mode_of(0) == Mode.LEVEL_OUT
    while t < 2.02:
        pwm = fw.tick(t, est)
        t += DT
    assert fw.mode_of(0) == Mode.LOCKED
    assert fw.locked[0] and not fw.motors_on[0]
    assert np.all(pwm == 0.0)
    fw.submit(0, PositionSetpoint(0.0, 0.0, 1.0), t, est)
    assert "locked" in fw.events[-1][2]
    assert np.all(fw.tick(t, est) == 0.0)
    fw.reset(est[:, 0:3], flying=[True])
    assert not fw.locked[0]
    assert fw.tick(t, est).min() > 0.0


def test_streaming_resumes_after_level_out_and_hl_never_times_out() -> None:
    fw = Firmware(2)
    est = hover_est(2)
    fw.reset(est[:, 0:3], flying=[False, True])
    fw.submit(0, PositionSetpoint(0.0, 0.0, 1.0), 0.0, est)
    for k in range(400):
        fw.tick(k * DT, est)
    assert fw.mode_of(0) == Mode.LEVEL_OUT
    fw.submit(0, PositionSetpoint(0.0, 0.0, 1.0), 400 * DT, est)
    for k in range(400, 1800):
        fw.tick(k * DT, est)
        if k % 100 == 0:
            fw.submit(0, PositionSetpoint(0.0, 0.0, 1.0), k * DT, est)
    assert fw.mode_of(0) == Mode.STREAM_POSITION
    assert fw.mode_of(1) == Mode.HL
    assert not fw.locked.any()


def test_velocity_mode_integrates_yaw_rate() -> None:
    fw = Firmware(1)
    est = hover_est(1)
    fw.submit(0, VelocitySetpoint(0.0, 0.0, 0.0, yaw_rate=0.5), 0.0, est)
    for k in range(100):
        fw.tick(k * DT, est)
    yaw_sp = fw.state["att_des"][0, 2]
    assert yaw_sp == pytest.approx(math.degrees(0.5 * 100 * DT), rel=1e-9)
    assert fw.mode_of(0) == Mode.STREAM_VELOCITY


def test_fullstate_velocity_is_ignored_by_default_and_optional_feedforward() -> None:
    est = hover_est(1)
    out = []
    for ff in (False, True):
        fw = Firmware(1, FirmwareConfig(fullstate_velocity_feedforward=ff))
        fw.submit(0, FullStateSetpoint((0.0, 0.0, 1.0), vel=(0.4, 0.0, 0.0)), 0.0, est)
        fw.tick(0.0, est)
        assert fw.mode_of(0) == Mode.STREAM_FULLSTATE
        out.append(fw.state["att_des"][0, 1])
    assert out[0] == pytest.approx(0.0)
    assert out[1] == pytest.approx(-25.0 * 0.4 - 0.4 * 0.01)


def test_world_velocity_is_rotated_into_the_body_frame() -> None:
    fw = Firmware(1)
    est = hover_est(1)
    est[0, 8] = math.pi / 2  # facing +y
    fw.submit(0, VelocitySetpoint(0.0, 0.2, 0.0), 0.0, est)
    fw.tick(0.0, est)
    att = fw.state["att_des"][0, 0:2]
    assert att[1] == pytest.approx(-5.002)  # forward in the body frame: pitch
    assert att[0] == pytest.approx(0.0, abs=1e-9)


# ----------------------------------------------------------------- API checks
@pytest.mark.parametrize("bad", [-1, 3, 1.0, "0", None])
def test_unknown_drone_id_raises(bad) -> None:
    fw = Firmware(3)
    with pytest.raises(ValueError, match="unknown drone id"):
        fw.submit(bad, NotifyStop(), 0.0, hover_est(3))


def test_bad_est_shape_raises() -> None:
    fw = Firmware(2)
    with pytest.raises(ValueError, match="est must have shape"):
        fw.tick(0.0, np.zeros((2, 9)))


def test_config_validation() -> None:
    with pytest.raises(ValueError, match="rate_hz"):
        FirmwareConfig(rate_hz=50.0)
    cfg = FirmwareConfig(rate_hz=1000.0)
    assert (cfg.pos_div, cfg.att_div) == (10, 2)


@njit
def _fused(fw, fc, lps, t0, n_steps):
    t = t0
    for _ in range(n_steps):
        fwm.firmware_tick_range(fw, fc, lps, t, 0, fw.shape[0])
        t += 0.002
    return t


def test_firmware_tick_is_callable_from_njit_and_matches_python_ticks() -> None:
    est = hover_est(3, (0.0, 0.0, 1.0))
    est[:, 0] = [0.0, 0.05, -0.05]
    a = Firmware(3)
    b = Firmware(3)
    for fw in (a, b):
        fw.reset(np.zeros((3, 3)) + [0.0, 0.0, 1.0], flying=[True] * 3)
    lps = np.zeros(3, dtype=POSITIONING)
    lps["est"] = est
    _fused(a.state, a.config_record[0], lps, 0.0, 50)
    for k in range(50):
        pwm_b = b.tick(k * 0.002, est)
    np.testing.assert_array_equal(a.pwm, pwm_b)
    for name in a.state.dtype.names:  # events: b's were collected by tick()
        if name != "events":  # times: t accumulated by += in _fused, k * dt in tick()
            np.testing.assert_allclose(a.state[name], b.state[name], atol=1e-9, err_msg=name)


# ----------------------------------------------------------------- fidelity fixes (issue 13)
def _ticks(fw: Firmware, est: np.ndarray, k0: int, k1: int) -> np.ndarray:
    """Ticks k0 .. k1 - 1 (at k DT); returns the PWM of the last one."""
    pwm = np.zeros((fw.n, 4))
    for k in range(k0, k1):
        pwm = fw.tick(k * DT, est)
    return pwm


def test_goto_replanned_in_flight_starts_from_the_body_yaw_rate() -> None:
    """planner.c plan_go_to_from: the new yaw polynomial starts at omega.z = z_body.z dyaw."""
    fw = Firmware(1)
    est = hover_est(1)
    fw.reset(est[:, 0:3], flying=[True])
    fw.submit(0, GoTo(1.5, 0.0, 1.0, 1.0, duration=1.0), 0.0, est)
    _ticks(fw, est, 0, 100)
    now = 0.2
    old = fw.state["plan_coef"][0].copy()
    ev = fw.plan_eval(0, now)
    dyaw = np.polynomial.polynomial.polyval(now, np.polynomial.polynomial.polyder(old[3]))
    tz = ev[8] + 9.81
    zb = tz / math.sqrt(ev[6] ** 2 + ev[7] ** 2 + tz**2)
    assert zb < 0.99
    fw.submit(0, GoTo(0.5, 0.5, 1.0, 1.0, duration=1.0), now, est)
    assert fw.state["plan_coef"][0, 3, 1] == pytest.approx(zb * dyaw, rel=1e-12)


def test_land_and_takeoff_plan_from_the_setpoint_saved_at_the_last_hl_tick() -> None:
    """crtp_commander_high_level.c land2/takeoff2: from the saved pos/yaw, not the plan now."""
    fw = Firmware(1)
    est = hover_est(1)
    fw.reset(est[:, 0:3], flying=[True])
    fw.submit(0, GoTo(1.0, 0.0, 1.0, 0.0, duration=1.0), 0.0, est)
    _ticks(fw, est, 0, 253)  # the last HL tick ran at 0.500 s, the last tick at 0.504 s
    at_tick = fw.plan_eval(0, 0.500)[0:3]
    later = fw.plan_eval(0, 0.505)[0:3]
    assert abs(later[0] - at_tick[0]) > 0.004  # ~1.1 m/s for 5 ms
    fw.submit(0, Land(0.0, 2.0), 0.505, est)
    np.testing.assert_allclose(fw.plan_eval(0, 0.505)[0:3], at_tick, atol=1e-12)
    # takeoff from the ground: from the estimate of the last HL tick
    fw2 = Firmware(1)
    ground = hover_est(1, (0.3, 0.2, 0.0))
    _ticks(fw2, ground, 0, 3)  # HL tick 0 saves (0.3, 0.2, 0)
    moved = hover_est(1, (0.4, 0.2, 0.0))
    fw2.submit(0, Takeoff(1.0, 2.0), 3 * DT, moved)
    np.testing.assert_allclose(fw2.plan_eval(0, 3 * DT)[0:2], [0.3, 0.2], atol=1e-12)


def test_motors_off_in_the_tick_the_landing_ends() -> None:
    """planner.c plan_current_goal: the planner is stopped in that tick -> null setpoint."""
    fw = Firmware(1)
    est = hover_est(1, (0.0, 0.0, 0.3))
    fw.reset(est[:, 0:3], flying=[True])
    fw.submit(0, Land(0.0, 0.5), 0.0, est)
    for k in range(400):
        pwm = fw.tick(k * DT, est)
        if any("landed" in e[2] for e in fw.events):
            break
    else:
        raise AssertionError("no landing")
    assert k * DT == pytest.approx(0.5)
    np.testing.assert_array_equal(pwm, 0.0)
    assert not fw.motors_on[0]


def test_controller_reset_zeroes_the_derivative_filters() -> None:
    """position_controller_pid.c: a controller reset re-initialises the derivative filters."""
    fw = Firmware(1)
    est = hover_est(1)
    fw.reset(est[:, 0:3], flying=[True])
    for k in range(6):  # position loop at ticks 0 and 5, the estimate moving
        est[0, 0:3] += 0.01
        est[0, 3:6] = 0.3
        fw.tick(k * DT, est)
    pos_pids = slice(fwm.PID_X, fwm.PID_VZ + 1)
    assert np.abs(fw.state["pid_lpf1"][0, pos_pids]).max() > 0.0
    fw.submit(0, VelocitySetpoint(0.1, 0.0, 0.0, 0.0), 6 * DT, est)
    fw.tick(6 * DT, est)  # modes change -> reset; no position loop at tick 6
    np.testing.assert_array_equal(fw.state["pid_lpf1"][0, pos_pids], 0.0)
    np.testing.assert_array_equal(fw.state["pid_lpf2"][0, pos_pids], 0.0)


def test_vertical_velocity_output_limit_is_the_integer_divided_one() -> None:
    """position_controller_pid.c: outputLimit = UINT16_MAX / 2 / thrustScale = 32767 / 1000."""
    cfg = fwm.config_record(FirmwareConfig())[0]
    assert cfg["o_limit"][fwm.PID_VZ] == 32.767


def test_start_trajectory_relative_yaw() -> None:
    """planner.c plan_start_trajectory: relative_yaw turns the trajectory to the current yaw."""
    line = PolyPiece(1.0, ((0.0, 1.0) + (0.0,) * 6, (0.0,) * 8, (0.0,) * 8, (0.0,) * 8))
    start = np.array([[0.5, 0.5, 1.0]])
    out = []
    for relative_yaw in (False, True):
        fw = Firmware(1)
        fw.reset(start, yaw=[1.0], flying=[True])
        est = hover_est(1, (0.5, 0.5, 1.0))
        est[0, 8] = 1.0
        fw.submit(0, UploadTrajectory(0, (line,)), 0.0, est)
        cmd = StartTrajectory(0, relative=True, relative_yaw=relative_yaw)
        fw.submit(0, cmd, 0.0, est)
        out.append(fw.plan_eval(0, 0.5))
    np.testing.assert_allclose(out[0][0:3], [1.0, 0.5, 1.0], atol=1e-12)
    assert out[0][9] == pytest.approx(0.0)
    np.testing.assert_allclose(out[1][0:3], [0.5 + 0.5 * math.cos(1.0), 0.5 + 0.5 * math.sin(1.0),
                                             1.0], atol=1e-12)  # fmt: skip
    assert out[1][9] == pytest.approx(1.0)
