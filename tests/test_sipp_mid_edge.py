"""The mid-edge part of SIPP's conflict-avoidance tie-break (planners.sipp.occupancy): on a
grid it sees the other agents' actions that share no vertex with a move but come within
the collision distance of it (crossing diagonals, knight moves, passing a waiting agent),
exactly as the planner's own collision test does."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from mapf_jitcache import njit
from planners.geometry import actions_collide
from planners.graph import Grid, build_graph, grid_moves
from planners.sipp import Distances, Workspace, sipp
from planners.sipp.occupancy import (
    Avoid,
    candidates,
    clear,
    lattice_dims,
    lattice_moves,
    mid_edge,
    near_table,
    occupancy,
)

R = math.sqrt(2.0) / 2.0  # two of the reference's disks, radius sqrt(2) / 4


def _stencil_rows(moves2d, offset):
    """The rows of uni in the stencil of the move ``offset`` from its start (bit 1)."""
    m = np.zeros((len(moves2d), 3), dtype=np.int64)
    m[:, :2] = moves2d
    dm, type_of, member, uni = near_table(m, 1.0, R, math.inf)
    w = 2 * dm + 1
    a = type_of[((offset[0] + dm) * w + offset[1] + dm) * w + dm]
    return {tuple(int(x) for x in uni[u, :2]) for u in range(uni.shape[0]) if member[a, u] & 1}


def test_at_k3_only_the_other_diagonal_of_the_square_crosses_a_diagonal():
    moves = grid_moves(2, 3)
    assert _stencil_rows(moves, (1, 1)) == {(1, 0), (0, 1)}
    assert _stencil_rows(moves, (0, 1)) == set()  # an axis move meets nothing mid-edge
    assert _stencil_rows(moves, (0, 0)) == set()  # nor does a wait: R is the diagonal's half


def test_at_k4_a_knight_move_passes_vertices():
    """(1, 2) passes (0, 1) and (1, 1) at 1/sqrt(5) < R: a stay there is in its stencil."""
    rows = _stencil_rows(grid_moves(2, 4), (1, 2))
    assert {(0, 1), (1, 1)} <= rows


@njit(cache=False)
def _mid(avoid, ws, coords, near, v, w, g, dep, arr, parked):
    head, dims, blk, vblock = ws
    vis = occupancy(avoid, head, coords, dims, near, blk, vblock)
    candidates(vis, v, g, g + 100.0)
    got = mid_edge(vis, v, w, g, dep, arr, parked, np.int64(0), g + 100.0)
    clear(vis)
    return got


def _walk(g, rng, start, n_moves):
    """A random path from ``start``: moves along the graph's edges with random waits."""
    verts, times = [start], [float(rng.integers(0, 3)) * 0.5]
    for _ in range(n_moves):
        v = verts[-1]
        a, b = g.indptr[v], g.indptr[v + 1]
        if a == b:
            break
        e = int(rng.integers(a, b))
        wait = float(rng.integers(0, 3)) * 0.5
        if wait > 0:
            verts.append(v)
            times.append(times[-1] + wait)
        verts.append(int(g.targets[e]))
        times.append(times[-1] + float(g.lengths[e]))
    return np.array(verts, dtype=np.int64), np.array(times)


def _brute(g, paths, v, w, s0, dep, arr, parked):
    """The paths with an action that collides with the wait at v (s0 .. dep), the move
    v -> w (dep .. arr) or the stay at w for ever (``parked``) and shares no vertex with
    that action."""
    c = g.coords
    parts = []
    if dep > s0:
        parts.append((v, v, s0, dep - s0))
    parts.append((v, w, dep, arr - dep))
    if parked:
        parts.append((w, w, arr, math.inf))
    hits = set()
    for q, (pv, pt) in enumerate(paths):
        acts = []
        for i in range(len(pv)):
            end = pt[i + 1] if i + 1 < len(pv) else math.inf
            y = pv[i + 1] if i + 1 < len(pv) else pv[i]
            acts.append((pv[i], y, pt[i], end))
        for x, y, sx, ex in acts:
            if ex - sx <= 0:
                continue
            for u0, u1, sa, da in parts:
                if x in (u0, u1) or y in (u0, u1):
                    continue
                if actions_collide(c[u0], c[u1], sa, da, c[x], c[y], sx, ex - sx, R, math.inf):
                    hits.add(q)
    return hits


@pytest.fixture(scope="module", params=[3, 4, 5])
def lattice(request):
    g = build_graph(Grid(np.zeros((7, 7), dtype=bool)), request.param)
    ws = Workspace(g)
    return g, ws, ws.near(R, math.inf)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    seed=st.integers(0, 2**31 - 1),
    n_paths=st.integers(1, 6),
    wait=st.sampled_from([0.0, 0.5, 1.5]),
    t0=st.sampled_from([0.0, 0.5, 1.0, 2.5]),
    parked=st.booleans(),
)
def test_mid_edge_equals_the_exact_collision_test(lattice, seed, n_paths, wait, t0, parked):
    g, ws, near = lattice
    rng = np.random.default_rng(seed)
    v = int(rng.integers(0, g.n_vertices))
    a, b = g.indptr[v], g.indptr[v + 1]
    assume(b > a)
    e = int(rng.integers(a, b))
    w = int(g.targets[e])
    dep = t0 + wait
    arr = dep + float(g.lengths[e])
    paths = [_walk(g, rng, int(rng.integers(0, g.n_vertices)), 4) for _ in range(n_paths)]
    verts = np.concatenate([p[0] for p in paths])
    times = np.concatenate([p[1] for p in paths])
    lens = np.array([len(p[0]) for p in paths], dtype=np.int64)
    offs = np.concatenate(([0], np.cumsum(lens)[:-1])).astype(np.int64)
    avoid = Avoid(
        verts, times, offs, lens, np.arange(n_paths, dtype=np.int64), -1, 0.0, R, math.inf
    )
    arrays = (ws.occ_head, ws.dims, ws.blk, ws.vblock)
    got = _mid(avoid.args(), arrays, g.coords, near, v, w, t0, dep, arr, parked)
    want = _brute(g, paths, v, w, t0, dep, arr, parked)
    assert {q for q in range(n_paths) if got >> q & 1} == want
    assert (ws.occ_head == -1).all() and (ws.blk == 0).all()  # the workspace is reset


def test_a_crossing_diagonal_is_avoided_at_equal_cost():
    """From (0, 0) to (2, 1) at k = 3 there are two optimal paths, diagonal first or last.
    Another agent crosses the plain path's diagonal mid-edge at the time it is flown (the
    other diagonal of its square, sharing no vertex): with the mid-edge test the search
    takes the other optimal path; without it (reach 0) it cannot tell them apart."""
    g = build_graph(Grid(np.zeros((6, 6), dtype=bool)), 3)
    d = Distances(g)
    vid = lambda i, j: i * 6 + j  # noqa: E731
    s, goal = vid(0, 0), vid(2, 1)
    plain = sipp(g, d, s, goal, [])
    pv = plain.vertices.tolist()
    # the plain path's diagonal move and its times
    k = next(i for i in range(len(pv) - 1) if abs(pv[i + 1] - pv[i]) in (5, 7))
    (i0, j0), (i1, j1) = divmod(pv[k], 6), divmod(pv[k + 1], 6)
    other_v = np.array([vid(i0, j1), vid(i1, j0)], dtype=np.int64)  # the square's other diagonal
    t = plain.times[k]
    other_t = np.array([t, t + math.sqrt(2.0)])
    far = np.array([vid(5, 5)], dtype=np.int64)  # parks out of the way afterwards
    verts = np.concatenate([other_v, far])
    times = np.concatenate([other_t, [other_t[-1] + 10.0]])
    lens, offs = np.array([3]), np.array([0])
    verts[2] = other_v[1]  # the crossing agent stays where its diagonal ends
    pids = np.array([0])
    off = sipp(g, d, s, goal, [], avoid=Avoid(verts, times, offs, lens, pids, -1, 0.0, 0.0))
    on = sipp(g, d, s, goal, [], avoid=Avoid(verts, times, offs, lens, pids, -1, 0.0, R))
    assert on.cost == off.cost == plain.cost
    assert off.vertices.tolist() == pv  # nothing seen: the plain choice
    assert on.vertices.tolist() != pv  # the crossing seen: the other optimal path


def test_roadmaps_have_no_stencil():
    from planners.graph import Roadmap

    rm = Roadmap(
        np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), np.array([[0, 1], [1, 0], [0, 2], [2, 0]])
    )
    g = build_graph(rm)
    assert lattice_dims(g).shape == (0,)
    assert Workspace(g).near(R, math.inf)[3].shape[0] == 0


@pytest.mark.parametrize("shape,k", [((5, 5), 4), ((6, 7), 5), ((4, 5, 3), 3)])
def test_lattice_moves_are_the_grids_moves(shape, k):
    """What build_graph keeps, and what is found from the edges when it is not kept."""
    import dataclasses

    g = build_graph(Grid(np.zeros(shape, dtype=bool)), k)
    want = {tuple(m) for m in grid_moves(len(shape), k)}
    for graph in (g, dataclasses.replace(g, moves=None)):
        got = {
            tuple(int(x) for x in m[: len(shape)])
            for m in lattice_moves(graph, lattice_dims(graph))
        }
        assert got == want


@pytest.mark.parametrize("shape,k,on", [((6, 6), 3, True), ((6, 6), 5, True),
                                         ((4, 4, 3), 3, False)])  # fmt: skip
def test_the_default_runs_the_test_where_its_stencil_is_small(shape, k, on):
    """CCBSConfig.mid_edge_max_stencil (64): on for 2D grids up to k = 5 (stencils of 2,
    22, 60 vertices), off on a 3D grid at k = 3 (94; not measured)."""
    from planners import CCBSConfig
    from planners.problem import build_problem

    cfg = CCBSConfig()
    ends = [(0,) * len(shape), tuple(n - 1 for n in shape)]
    p = build_problem(Grid(np.zeros(shape, dtype=bool)), ends, ends[::-1], connectedness=k)
    reach = p.mid_edge_reach(cfg.mid_edge, cfg.mid_edge_max_stencil)
    assert [r > 0 for r, _ in reach] == [on, on]
    assert all(r == 0 for r, _ in p.mid_edge_reach(False, 10**6))
    assert all(r > 0 for r, _ in p.mid_edge_reach(True, 10**6))


@pytest.mark.parametrize("bad", [-1, 2.5, True, None])
def test_a_bad_stencil_limit_is_refused(bad):
    from planners import CCBSConfig

    with pytest.raises(ValueError, match="mid_edge_max_stencil"):
        CCBSConfig(mid_edge_max_stencil=bad)
