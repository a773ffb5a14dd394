"""SIPP's conflict-avoidance tie-break: of the optimal paths it takes one meeting fewer of
the other agents' paths, never a dearer one."""

from __future__ import annotations

import numpy as np
import pytest

from planners.graph import Grid, build_graph
from planners.sipp import Avoid, Distances, sipp


@pytest.fixture(scope="module")
def grid3():
    g = build_graph(Grid(np.zeros((3, 3), dtype=bool)), 2)
    return g, Distances(g)


def _avoid(paths, skip=-1, window=0.7):
    """An Avoid over paths given as (vertices, times) lists, packed one after another."""
    verts = np.concatenate([np.asarray(v, dtype=np.int64) for v, _ in paths])
    times = np.concatenate([np.asarray(t, dtype=float) for _, t in paths])
    lens = np.array([len(v) for v, _ in paths], dtype=np.int64)
    offs = np.concatenate(([0], np.cumsum(lens)[:-1])).astype(np.int64)
    pids = np.arange(len(paths), dtype=np.int64)
    return Avoid(verts, times, offs, lens, pids, skip, window)


@pytest.mark.parametrize("parked", [1, 3, 4])
def test_an_optimal_path_around_a_parked_agent(grid3, parked):
    g, d = grid3
    plain = sipp(g, d, 0, 8, [])
    path = sipp(g, d, 0, 8, [], avoid=_avoid([([parked], [0.0])]))
    assert path.cost == plain.cost == 4.0
    assert parked not in path.vertices.tolist()


def test_the_plain_search_would_pass_a_parked_agent(grid3):
    """The tie-break changes the answer (so the test above can fail)."""
    g, d = grid3
    plain = sipp(g, d, 0, 8, []).vertices.tolist()
    assert any(v in plain for v in (1, 3))


def test_skip_leaves_out_one_path(grid3):
    g, d = grid3
    plain = sipp(g, d, 0, 8, [])
    through = plain.vertices.tolist()[1]  # the plain path's first step, as a parked agent
    others = [([through], [0.0]), ([2], [0.0])]  # 2: off the plain path
    got = sipp(g, d, 0, 8, [], avoid=_avoid(others, skip=0)).vertices.tolist()
    assert got == plain.vertices.tolist()


def test_no_way_around_keeps_the_optimum(grid3):
    """An agent parked on every optimal path: the cost does not rise to avoid it."""
    g, d = grid3
    path = sipp(g, d, 0, 2, [], avoid=_avoid([([1], [0.0])]))
    assert path.cost == 2.0 and path.vertices.tolist() == [0, 1, 2]


def test_a_head_on_swap_is_avoided(grid3):
    """Another agent comes down the middle column toward the start corner's neighbour at
    the time a plain path would meet it there."""
    g, d = grid3
    plain = sipp(g, d, 0, 8, []).vertices.tolist()
    # the other agent walks the plain path backward, one step ahead of the meeting
    back = plain[::-1]
    other = (back, [float(i) for i in range(len(back))])
    path = sipp(g, d, 0, 8, [], avoid=_avoid([other]))
    assert path.cost == 4.0
    assert path.vertices.tolist() != plain
