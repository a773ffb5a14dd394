"""Tests of the high-level commander's polynomial planner (mapf_envs.sim.hl_planner)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mapf_envs.commands import PolyPiece
from mapf_envs.sim import hl_planner as hp


def _eval_all(coeffs: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    out = np.array([hp.poly_eval(coeffs, float(x)) for x in t])
    return out[:, 0], out[:, 1], out[:, 2]


def _jerk(coeffs: np.ndarray, t: float) -> float:
    return sum(k * (k - 1) * (k - 2) * coeffs[k] * t ** (k - 3) for k in range(3, 8))


def test_poly7_from_rest_matches_closed_form() -> None:
    p0, p1, T = 0.3, 2.3, 4.0
    c = hp.poly7_coeffs(p0, 0.0, 0.0, p1, 0.0, 0.0, T)
    t = np.linspace(0.0, T, 201)
    s = t / T
    expected = p0 + (p1 - p0) * (35 * s**4 - 84 * s**5 + 70 * s**6 - 20 * s**7)
    p, v, a = _eval_all(c, t)
    np.testing.assert_allclose(p, expected, atol=1e-12)
    D = p1 - p0
    assert np.max(v) == pytest.approx(2.1875 * D / T, rel=1e-9)
    assert v[100] == pytest.approx(2.1875 * D / T, rel=1e-9)  # peak at s = 1/2
    fine = np.linspace(0.0, T, 20001)
    _, _, a_fine = _eval_all(c, fine)
    assert np.max(np.abs(a_fine)) == pytest.approx(7.5132 * D / T**2, rel=1e-3)


@settings(max_examples=40, deadline=None)
@given(
    p0=st.floats(-5, 5),
    v0=st.floats(-2, 2),
    a0=st.floats(-5, 5),
    p1=st.floats(-5, 5),
    v1=st.floats(-2, 2),
    a1=st.floats(-5, 5),
    T=st.floats(0.2, 10.0),
)
def test_poly7_boundary_conditions(p0, v0, a0, p1, v1, a1, T) -> None:
    c = hp.poly7_coeffs(p0, v0, a0, p1, v1, a1, T)
    ps, vs, as_ = hp.poly_eval(c, 0.0)
    pe, ve, ae = hp.poly_eval(c, T)
    scale = 1.0 + abs(p0) + abs(p1) + abs(v0) * T + abs(a0) * T * T
    assert ps == pytest.approx(p0, abs=1e-9)
    assert vs == pytest.approx(v0, abs=1e-9)
    assert as_ == pytest.approx(a0, abs=1e-9)
    assert pe == pytest.approx(p1, abs=1e-8 * scale)
    assert ve == pytest.approx(v1, abs=1e-8 * scale / T)
    assert ae == pytest.approx(a1, abs=1e-8 * scale / T**2)
    assert _jerk(c, 0.0) == pytest.approx(0.0, abs=1e-9)
    assert _jerk(c, T) == pytest.approx(0.0, abs=1e-7 * scale / T**3)


def test_goto_with_nonzero_start_state() -> None:
    out = np.zeros((4, 8))
    pos0 = np.array([1.0, 2.0, 0.5])
    vel0 = np.array([0.4, -0.2, 0.1])
    acc0 = np.array([0.5, 0.0, -0.3])
    hp.plan_goto_coeffs(
        out, pos0, vel0, acc0, 0.1, 0.2, np.array([3.0, 1.0, 1.0]), 0.5, 2.0, False, False
    )
    ev = np.zeros(11)
    hp.piece_eval(out, 2.0, 0.0, ev)
    np.testing.assert_allclose(ev[0:3], pos0)
    np.testing.assert_allclose(ev[3:6], vel0)
    np.testing.assert_allclose(ev[6:9], acc0)
    assert ev[9] == pytest.approx(0.1)
    tz = acc0[2] + hp.GRAV  # the yaw rate is the body rate z_body.z * d(yaw)/dt
    assert ev[10] == pytest.approx(0.2 * tz / math.sqrt(acc0[0] ** 2 + tz**2))
    hp.piece_eval(out, 2.0, 2.0, ev)
    np.testing.assert_allclose(ev[0:3], [3.0, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(ev[3:9], 0.0, atol=1e-12)
    assert ev[9] == pytest.approx(0.5)
    # after the end: hold the goal
    hp.piece_eval(out, 2.0, 7.0, ev)
    np.testing.assert_allclose(ev[0:3], [3.0, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(ev[3:9], 0.0)


def test_goto_relative_and_linear() -> None:
    out = np.zeros((4, 8))
    pos0 = np.array([1.0, 1.0, 1.0])
    z3 = np.zeros(3)
    hp.plan_goto_coeffs(
        out, pos0, z3, z3, 0.5, 0.0, np.array([1.0, -2.0, 0.0]), 0.25, 4.0, True, True
    )
    ev = np.zeros(11)
    for t in (0.0, 1.0, 2.5, 4.0):
        hp.piece_eval(out, 4.0, t, ev) if t < 4.0 else hp.piece_eval_raw(out, t, ev)
        np.testing.assert_allclose(ev[0:3], pos0 + np.array([1.0, -2.0, 0.0]) * t / 4.0, atol=1e-12)
        np.testing.assert_allclose(ev[3:6], [0.25, -0.5, 0.0], atol=1e-12)
        np.testing.assert_allclose(ev[6:9], 0.0, atol=1e-12)
        assert ev[9] == pytest.approx(0.5 + 0.25 * t / 4.0)


def test_yaw_takes_the_shortest_way() -> None:
    out = np.zeros((4, 8))
    z3 = np.zeros(3)
    start = math.radians(170.0)
    goal = math.radians(-170.0)
    hp.plan_goto_coeffs(out, z3, z3, z3, start, 0.0, z3, goal, 1.0, False, False)
    ev = np.zeros(11)
    hp.piece_eval_raw(out, 1.0, ev)
    # +20 degrees through 180, not -340
    assert ev[9] == pytest.approx(math.radians(190.0))
    hp.piece_eval_raw(out, 0.5, ev)
    assert ev[10] > 0.0
    assert hp.shortest_signed_angle(math.radians(-170.0), math.radians(170.0)) == pytest.approx(
        math.radians(-20.0)
    )


def test_vertical_takeoff_keeps_xy() -> None:
    out = np.zeros((4, 8))
    hp.plan_vertical_coeffs(out, np.array([0.5, -0.5, 0.02]), 0.0, 1.0, 0.0, 2.0)
    ev = np.zeros(11)
    hp.piece_eval_raw(out, 1.0, ev)
    assert ev[0] == pytest.approx(0.5)
    assert ev[1] == pytest.approx(-0.5)
    assert ev[2] == pytest.approx(0.51)  # symmetric: half way at half time
    assert ev[5] == pytest.approx(2.1875 * 0.98 / 2.0)


def _linear_piece(p0: np.ndarray, p1: np.ndarray, duration: float) -> PolyPiece:
    coeffs = []
    for k in range(4):
        c = [0.0] * 8
        c[0] = float(p0[k])
        c[1] = float((p1[k] - p0[k]) / duration)
        coeffs.append(tuple(c))
    return PolyPiece(duration=duration, coeffs=tuple(coeffs))


def _two_piece_traj():
    a = np.array([0.0, 0.0, 1.0, 0.0])
    b = np.array([1.0, 0.0, 1.0, 0.2])
    c = np.array([1.0, 2.0, 1.0, 0.4])
    pieces = (_linear_piece(a, b, 1.0), _linear_piece(b, c, 2.0))
    return hp.pieces_to_arrays(pieces)


def test_trajectory_eval_forward_scaled_reversed() -> None:
    coeffs, durs = _two_piece_traj()
    ev = np.zeros(11)
    z3 = np.zeros(3)
    hp.trajectory_eval(coeffs, durs, 0, 2, 0.5, 1.0, False, z3, 0.0, ev)
    np.testing.assert_allclose(ev[0:3], [0.5, 0.0, 1.0])
    np.testing.assert_allclose(ev[3:6], [1.0, 0.0, 0.0])
    hp.trajectory_eval(coeffs, durs, 0, 2, 2.0, 1.0, False, z3, 0.0, ev)
    np.testing.assert_allclose(ev[0:3], [1.0, 1.0, 1.0])
    np.testing.assert_allclose(ev[3:6], [0.0, 1.0, 0.0])
    # time_scale 2: twice as slow, half the velocity
    hp.trajectory_eval(coeffs, durs, 0, 2, 4.0, 2.0, False, z3, 0.0, ev)
    np.testing.assert_allclose(ev[0:3], [1.0, 1.0, 1.0])
    np.testing.assert_allclose(ev[3:6], [0.0, 0.5, 0.0])
    assert ev[10] == pytest.approx(0.05)
    # reversed: starts at the end, velocity negated
    hp.trajectory_eval(coeffs, durs, 0, 2, 0.0, 1.0, True, z3, 0.0, ev)
    np.testing.assert_allclose(ev[0:3], [1.0, 2.0, 1.0])
    hp.trajectory_eval(coeffs, durs, 0, 2, 1.0, 1.0, True, z3, 0.0, ev)
    np.testing.assert_allclose(ev[0:3], [1.0, 1.0, 1.0])  # original time 2 s
    np.testing.assert_allclose(ev[3:6], [0.0, -1.0, 0.0])
    hp.trajectory_eval(coeffs, durs, 0, 2, 2.5, 1.0, True, z3, 0.0, ev)
    np.testing.assert_allclose(ev[0:3], [0.5, 0.0, 1.0])
    np.testing.assert_allclose(ev[3:6], [-1.0, 0.0, 0.0])
    # finished: hold end (start if reversed), zero velocity, shift applied
    shift = np.array([0.1, 0.2, 0.3])
    hp.trajectory_eval(coeffs, durs, 0, 2, 10.0, 1.0, False, shift, 0.0, ev)
    np.testing.assert_allclose(ev[0:6], [1.1, 2.2, 1.3, 0.0, 0.0, 0.0])
    hp.trajectory_eval(coeffs, durs, 0, 2, 10.0, 1.0, True, shift, 0.0, ev)
    np.testing.assert_allclose(ev[0:6], [0.1, 0.2, 1.3, 0.0, 0.0, 0.0])


def test_memory_limit() -> None:
    assert hp.POLY4D_BYTES == 132
    assert hp.MAX_PIECES == 31
    hp.check_memory_fits(31)
    with pytest.raises(ValueError, match="4096 bytes"):
        hp.check_memory_fits(32)


def test_yaw_rate_is_the_body_rate_under_lateral_acceleration() -> None:
    """pptraj.c: omega.z = z_body.z * dyaw, z_body along acceleration + gravity."""
    out = np.zeros((4, 8))
    z3 = np.zeros(3)
    hp.plan_goto_coeffs(out, z3, z3, z3, 0.0, 0.0, np.array([2.0, 0.0, 0.0]), 1.0, 1.0,
                        False, False)  # fmt: skip
    ev = np.zeros(11)
    t = 0.2
    hp.piece_eval(out, 1.0, t, ev)
    dyaw = np.polynomial.polynomial.polyval(t, np.polynomial.polynomial.polyder(out[3]))
    tz = ev[8] + 9.81
    zb = tz / math.sqrt(ev[6] ** 2 + ev[7] ** 2 + tz**2)
    assert abs(ev[6]) > 5.0 and zb < 0.9  # strong lateral acceleration
    assert ev[10] == pytest.approx(zb * dyaw, rel=1e-12)


def test_trajectory_relative_yaw_rotates_forwards_only() -> None:
    coeffs, durs = _two_piece_traj()
    ev = np.zeros(11)
    z3 = np.zeros(3)
    hp.trajectory_eval(coeffs, durs, 0, 2, 0.5, 1.0, False, z3, math.pi / 2, ev)
    np.testing.assert_allclose(ev[0:3], [0.0, 0.5, 1.0], atol=1e-12)  # x turned into y
    np.testing.assert_allclose(ev[3:6], [0.0, 1.0, 0.0], atol=1e-12)
    assert ev[9] == pytest.approx(0.1 + math.pi / 2)
    hp.trajectory_eval(coeffs, durs, 0, 2, 2.5, 1.0, True, z3, math.pi / 2, ev)
    np.testing.assert_allclose(ev[0:3], [0.5, 0.0, 1.0])  # reversed: not rotated
