"""SIPP under each kind of constraint, on a 3 x 3 grid (unit moves of 1 s)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.graph import Grid, build_graph
from planners.sipp import Constraint, Distances, sipp

INF = math.inf


@pytest.fixture(scope="module")
def grid3():
    g = build_graph(Grid(np.zeros((3, 3), dtype=bool)), 2)
    return g, Distances(g)


def _run(grid3, start, goal, cons):
    g, d = grid3
    p = sipp(g, d, start, goal, cons)
    return p.vertices.tolist(), p.times.tolist(), p.cost


def test_free_path(grid3):
    assert _run(grid3, 0, 2, []) == ([0, 1, 2], [0.0, 1.0, 2.0], 2.0)


def test_move_constraint_pushes_the_departure(grid3):
    # 0 -> 1 forbidden before 2.5 s and 0 -> 3 before 3 s: wait at 0, leave at 2.5
    verts, times, cost = _run(grid3, 0, 2, [Constraint(0, 0, 1, 0.0, 2.5),
                                            Constraint(0, 0, 3, 0.0, 3.0)])  # fmt: skip
    assert verts[:3] == [0, 0, 1] and times[1] == 2.5 and cost == 4.5


def test_vertex_constraint_at_the_goal(grid3):
    verts, times, cost = _run(grid3, 0, 2, [Constraint(0, 2, 2, 1.0, 5.0)])
    assert verts[-1] == 2 and times[-1] == 5.0 and cost == 5.0


def test_landmark_is_taken_in_its_window(grid3):
    verts, times, cost = _run(grid3, 0, 2, [Constraint(0, 3, 4, 3.0, 9.0, True)])
    moves = [i for i in range(len(verts) - 1) if (verts[i], verts[i + 1]) == (3, 4)]
    assert moves and 3.0 - 1e-9 <= times[moves[0]] < 9.0  # departs inside the window
    assert cost == 6.0  # 0-3 (t=1), wait to 3, 3-4 (t=4), 4-1-2 (t=6)


def test_positive_inside_a_negative_has_no_path(grid3):
    cons = [Constraint(0, 3, 4, 2.0, 3.0, True), Constraint(0, 3, 4, 1.0, 4.0)]
    assert _run(grid3, 0, 2, cons)[2] == INF


def test_final_arrival_bound_makes_the_agent_arrive_late(grid3):
    # final arrival at 2 no earlier than 5 s: wait next to it, arrive at 5
    verts, times, cost = _run(grid3, 0, 2, [Constraint(0, 2, 2, 5.0, INF, True)])
    assert cost == 5.0 and times[-1] == 5.0 and verts[-1] == 2
    # and with the last move blocked around 5 s, come back another way
    cons = [Constraint(0, 2, 2, 5.0, INF, True), Constraint(0, 1, 2, 3.5, 6.0)]
    verts, times, cost = _run(grid3, 0, 2, cons)
    assert cost == 5.0 and verts[-2] == 5


def test_final_arrival_bound_for_an_agent_starting_at_its_goal(grid3):
    verts, times, cost = _run(grid3, 2, 2, [Constraint(0, 2, 2, 1.5, INF, True)])
    assert verts[0] == 2 and verts[-1] == 2 and len(verts) >= 3 and cost == 2.0
    with pytest.raises(ValueError, match="goal"):
        _run(grid3, 0, 2, [Constraint(0, 4, 4, 1.0, INF, True)])


def test_nested_landmarks_on_one_move_are_met_by_one_move(grid3):
    # two positives on 0 -> 1, [0, 3] inside [0, 5]: one move at t = 0 meets both; an
    # ordered search that wanted one move per landmark would go 0-1-0-1-2 (cost 4)
    cons = [Constraint(0, 0, 1, 0.0, 5.0, True), Constraint(0, 0, 1, 0.0, 3.0, True)]
    assert _run(grid3, 0, 2, cons) == ([0, 1, 2], [0.0, 1.0, 2.0], 2.0)
    # the inner window decides: it starts at 1.5, so the move waits for it
    cons = [Constraint(0, 0, 1, 0.0, 5.0, True), Constraint(0, 0, 1, 1.5, 3.0, True)]
    verts, times, cost = _run(grid3, 0, 2, cons)
    assert verts == [0, 0, 1, 2] and times[1] == 1.5 and cost == 3.5


def test_disjoint_landmarks_on_one_move_need_two_moves(grid3):
    cons = [Constraint(0, 0, 1, 0.0, 0.5, True), Constraint(0, 0, 1, 2.0, 2.5, True)]
    verts, times, cost = _run(grid3, 0, 2, cons)
    starts = [times[i] for i in range(len(verts) - 1) if (verts[i], verts[i + 1]) == (0, 1)]
    assert len(starts) == 2 and starts[0] <= 0.5 and 2.0 <= starts[1] <= 2.5
    assert cost == 4.0  # 0-1 (t=1), 1-0 (t=2), 0-1 (t=3), 1-2 (t=4)


def test_overlapping_landmarks_on_different_moves_are_refused(grid3):
    cons = [Constraint(0, 0, 1, 0.0, 5.0, True), Constraint(0, 1, 2, 1.0, 3.0, True)]
    with pytest.raises(ValueError, match="overlapping windows"):
        _run(grid3, 0, 2, cons)


@pytest.fixture(scope="module")
def row3():
    g = build_graph(Grid(np.zeros((1, 3), dtype=bool)), 2)
    return g, Distances(g)


def test_stay_constraint_makes_the_agent_come_later(row3):
    # 1 -> 2 is closed until 3 s, so the agent waits at 1; a stay (2.0, 2.5) at 1 forbids
    # arriving there before 2 s and still being there at 2.5 s: it arrives at 1 at 2 s
    cons = [Constraint(0, 1, 2, 0.0, 3.0), Constraint(0, 1, 1, 2.0, 2.5, stay=True)]
    verts, times, cost = _run(row3, 0, 2, cons)
    arrival_at_1 = times[verts.index(1)]
    assert arrival_at_1 >= 2.0 - 1e-9 and cost == 4.0


def test_stay_constraint_lets_the_agent_leave_before_its_end(row3):
    # at the start since t = 0 and 0 -> 1 closed until 2 s: a stay (1.0, 2.5) is met by
    # leaving at 2 s; a stay (1.0, 1.5) cannot be met (there is no other way out)
    closed = Constraint(0, 0, 1, 0.0, 2.0)
    verts, times, cost = _run(row3, 0, 2, [closed, Constraint(0, 0, 0, 1.0, 2.5, stay=True)])
    assert cost == 4.0 and times[verts.index(1)] == 3.0
    assert _run(row3, 0, 2, [closed, Constraint(0, 0, 0, 1.0, 1.5, stay=True)])[2] == INF
    # leaving exactly at the stay's end is still being there: not allowed
    assert _run(row3, 0, 2, [closed, Constraint(0, 0, 0, 1.0, 2.0, stay=True)])[2] == INF


def test_stay_constraint_without_end(row3):
    # at the goal it bounds the final arrival; elsewhere no visit lasts forever anyway
    verts, times, cost = _run(row3, 0, 2, [Constraint(0, 2, 2, 5.0, INF, stay=True)])
    assert cost == 5.0
    assert _run(row3, 0, 2, [Constraint(0, 1, 1, 5.0, INF, stay=True)])[2] == 2.0
    with pytest.raises(ValueError, match="stay constraint"):
        _run(row3, 0, 2, [Constraint(0, 0, 1, 1.0, 2.0, stay=True)])
