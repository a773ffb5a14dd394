"""Bypass in optimal CCBS (CCBSConfig.bypass): on a conflict that is not cardinal, a child
with the same cost and fewer conflicting pairs lends the node its path instead of
branching. It must never change the optimum, and it must actually happen."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import planners
from planners import CCBSConfig, Grid


def _instance(seed: int, n: int, size: int = 7, walls: int = 6):
    rng = np.random.default_rng(seed)
    occ = np.zeros((size, size), dtype=bool)
    occ.flat[rng.choice(size * size, walls, replace=False)] = True
    free = [tuple(int(x) for x in c) for c in zip(*np.nonzero(~occ))]
    order = rng.permutation(len(free))
    return Grid(occ), [free[i] for i in order[:n]], [free[i] for i in order[n : 2 * n]]


def _solve(grid, starts, goals, k, bypass):
    cfg = CCBSConfig(bypass=bypass, time_limit=20.0, node_limit=4000)
    return planners.solve(grid, starts, goals, connectedness=k, config=cfg)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10**6), n=st.integers(4, 9), k=st.sampled_from([2, 3, 4]))
def test_bypass_keeps_the_optimum(seed, n, k):
    grid, starts, goals = _instance(seed, n)
    try:
        off = _solve(grid, starts, goals, k, False)
    except ValueError:  # a goal the walls cut off from its start
        off = None
    assume(off is not None and off.solved)
    on = _solve(grid, starts, goals, k, True)
    assert on.solved
    assert abs(on.plan.sum_of_costs - off.plan.sum_of_costs) < 1e-6
    assert planners.validate(on.plan, grid).ok


def test_bypass_happens_and_saves_nodes():
    """Over a handful of crowded instances bypass is taken and the search expands fewer
    nodes in all (so the option is not a no-op)."""
    taken, nodes_on, nodes_off = 0, 0, 0
    for seed in range(8):
        grid, starts, goals = _instance(seed, 10, size=6, walls=4)
        on = _solve(grid, starts, goals, 3, True)
        off = _solve(grid, starts, goals, 3, False)
        if not (on.solved and off.solved):
            continue
        taken += on.stats.bypasses
        nodes_on += on.stats.hl_expanded
        nodes_off += off.stats.hl_expanded
    assert taken > 0
    assert nodes_on < nodes_off


@pytest.mark.parametrize("bypass", [True, False])
def test_the_option_is_reported(bypass):
    grid, starts, goals = _instance(3, 6)
    res = _solve(grid, starts, goals, 3, bypass)
    assert res.solved
    if not bypass:
        assert res.stats.bypasses == 0
