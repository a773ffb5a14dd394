"""SIPP's compiled search: A* over (vertex, safe interval piece, landmarks met).

:func:`search_under` is the one compiled call of a search: it sorts the constraint rows
into the tables (:mod:`planners.sipp.tables`), builds the other agents' visits for the
tie-break (:mod:`planners.sipp.occupancy`), runs the A* (:func:`_sipp_kernel`, OPEN in
:mod:`planners.sipp.heap`) and resets the workspace. The earliest arrival at a state
dominates; the heuristic (:func:`_h`) is the exact travel time to the goal chained through
the remaining landmarks. The goal must be reached in its last, unbounded safe interval,
after which the agent stays there.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from mapf_jitcache import njit
from planners.geometry import EPS, INF
from planners.sipp.heap import Open, grid_time, pop, push
from planners.sipp.occupancy import candidates, clear, meetings, mid_edge, occupancy, popcount
from planners.sipp.tables import (
    OK,
    Intervals,
    Moves,
    goal_status,
    intervals,
    landmarks,
    no_landmarks,
    rows_by_kind,
)


class Query(NamedTuple):
    """One search's agent and goal: the distance to the goal from every vertex ``h_goal``
    (V,) (coordinate units), ``inv_speed`` (s per unit), ``start`` and ``goal`` vertices,
    the latest final-arrival bound ``goal_after`` (s; the goal counts as reached only from
    then on) and ``h_floor`` (s), below which no arrival at the goal to stay there can come
    (the start of its last safe interval, or ``goal_after``); ``c_max`` the longest move's
    duration (s)."""

    h_goal: np.ndarray
    inv_speed: float
    start: int
    goal: int
    goal_after: float
    h_floor: float
    c_max: float


class Nodes(NamedTuple):
    """The search's nodes (views of rows of its tables): per node its state ``key``,
    vertex ``v``, safe interval piece ``iv``, landmarks met ``layer``, ``parent`` node
    (-1: the start), the other paths met on the way ``mask`` (bits as in
    :class:`planners.sipp.occupancy.Visits`), arrival ``g`` and departure from the parent
    ``dep`` (s)."""

    key: np.ndarray
    v: np.ndarray
    iv: np.ndarray
    layer: np.ndarray
    parent: np.ndarray
    mask: np.ndarray
    g: np.ndarray
    dep: np.ndarray


#: _search_loop's outcomes: OPEN ran empty, the goal was popped, the node arrays are full
_EXHAUSTED, _REACHED, _GROW = 0, 1, 2
#: rows of the search's integer table: the int fields of :class:`Nodes`, then OPEN's node
#: indices and numbers of paths met (:class:`planners.sipp.heap.Open`)
_KEY, _V, _IV, _LAYER, _PARENT, _MASK, _HEAP_IDX, _HEAP_MEET = 0, 1, 2, 3, 4, 5, 6, 7
#: rows of the search's float table: per node its arrival (g) and departure from the
#: parent; and OPEN's keys (f, raw f, g on the 1e-8 s grid)
_G, _DEP, _HEAP_F, _HEAP_RAW, _HEAP_G = 0, 1, 2, 3, 4
#: the node table's first capacity (nodes); it doubles whenever an expansion might not fit
FIRST_CAPACITY = 1024


@njit(cache=True)
def search_under(base, extra, graph, agent, ws, best, avoid, near):
    """Sort the constraint rows of ``base`` then ``extra`` into the search's tables, search
    and reset the workspace. The arguments are plain tuples (numba types those several times
    faster than NamedTuples, and this runs once per search): ``graph`` the fields of
    :class:`planners.sipp.tables.Moves`, ``agent`` (h_goal, inv_speed, start, goal, c_max) as in
    :class:`Query`, ``ws`` the workspace's (v_slot, e_slot, occ_head, lattice dims, block counts,
    vertex blocks),
    ``best`` its state
    table (grown and returned when too small), ``avoid`` the paths to avoid
    (:meth:`planners.sipp.Avoid.args`; none: plain), ``near`` the mid-edge test's stencil
    (:func:`planners.sipp.occupancy.near_table`; :data:`~planners.sipp.occupancy.NO_NEAR`:
    off). Returns (the rows as one array,
    status, row, row, found, vertices, times, positions, cost, expanded, best); status
    names a bad input's rows (:data:`planners.sipp.tables.OK` ...)."""
    g = Moves(*graph)
    h_goal, inv_speed, start, goal, c_max = agent
    v_slot, e_slot, occ_head, dims, blk, vblock = ws
    # the helpers of this function are written inline: each compiled function of its own
    # costs compile time on a cold cache (the first plan of an install)
    if extra.shape[0] == 0:
        C = base
    else:
        C = np.empty((base.shape[0] + extra.shape[0], base.shape[1]))
        C[: base.shape[0]] = base
        C[base.shape[0] :] = extra
    no = np.zeros(0, np.int64)
    nof = np.zeros(0)
    nop = np.zeros((0, 3))
    n_v = g.indptr.shape[0] - 1
    if C.shape[0] == 0 and avoid[4].shape[0] == 0:
        # no constraints and no paths to avoid: no tables to build, one safe interval
        # everywhere
        need = n_v * 2
        if best.shape[0] < need:
            best = np.full(need, -1, dtype=np.int64)
        q = Query(h_goal, inv_speed, start, goal, 0.0, 0.0, c_max)
        vis = occupancy(avoid, occ_head, g.coords, dims, near, blk, vblock)
        iv = Intervals(v_slot, no, np.empty((0, 3)), np.int64(1), e_slot, no, np.empty((0, 2)),
                       no, no)  # fmt: skip
        found, verts, times, cost, expanded = _sipp_kernel(g, q, iv, no_landmarks(), vis, best)
        clear(vis)
        return C, OK, -1, -1, found, verts, times, g.coords[verts], cost, expanded, best
    status, r1, rows = rows_by_kind(C, g, goal)
    if status != OK:
        return C, status, r1, -1, False, no, nof, nop, INF, 0, best
    status, r1, r2, lm = landmarks(C, rows.landmarks, g, h_goal, inv_speed)
    if status != OK:
        return C, status, r1, r2, False, no, nof, nop, INF, 0, best
    iv = intervals(rows, v_slot, e_slot, start)
    status, goal_t0 = goal_status(iv, lm, goal)
    found = False
    verts = no
    times = nof
    cost = INF
    expanded = 0
    # the other agents' visits, for the tie-break toward meeting fewer of them (none: no
    # tables to allocate)
    vis = occupancy(avoid, occ_head, g.coords, dims, near, blk, vblock)
    if status == OK:
        need = n_v * (iv.max_iv + 1) * (lm.u.shape[0] + 1)
        if best.shape[0] < need:
            best = np.full(need, -1, dtype=np.int64)
        q = Query(h_goal, inv_speed, start, goal, rows.goal_after,
                  max(goal_t0, rows.goal_after), c_max)  # fmt: skip
        found, verts, times, cost, expanded = _sipp_kernel(g, q, iv, lm, vis, best)
    # reset the workspace: the visits' heads, the vertices' and moves' slots
    clear(vis)
    for r in range(iv.v_ids.shape[0]):
        v_slot[iv.v_ids[r]] = -1
    for r in range(iv.e_ids.shape[0]):
        e_slot[iv.e_ids[r]] = -1
    return C, status, -1, -1, found, verts, times, g.coords[verts], cost, expanded, best


@njit(cache=True, inline="always")  # per node: no call passing three records
def _h(g, q, lm, v, t, layer):
    """(f, f_raw) of a node at vertex v, arrived at t (s), with ``layer`` landmarks met: f
    is the admissible arrival bound (travel time, landmark windows and the query's
    ``h_floor``); f_raw ignores the windows and breaks ties toward the shortest path, so a
    search that must wait does not flood the map."""
    if layer == lm.u.shape[0]:
        raw = t + q.h_goal[v] * q.inv_speed
        return max(raw, q.h_floor), raw
    coords = g.coords
    u = lm.u[layer]
    dx = coords[v, 0] - coords[u, 0]
    dy = coords[v, 1] - coords[u, 1]
    dz = coords[v, 2] - coords[u, 2]
    to_u = math.sqrt(dx * dx + dy * dy + dz * dz) * q.inv_speed
    raw = t + to_u + lm.tail[layer]
    return max(max(t + to_u, lm.t1[layer]) + lm.tail[layer], q.h_floor), raw


@njit(cache=True)
def _sipp_kernel(g, q, iv, lm, vis, best):
    """A* over (vertex, safe interval, landmarks met) on the graph ``g`` (:class:`Moves`)
    for the query ``q`` (:class:`Query`) under the tables ``iv`` and ``lm``
    (:mod:`planners.sipp.tables`); ``best`` maps a state to its node (all -1 on entry;
    cleared again before returning); the visits ``vis`` (none: a plain search) break ties
    toward meeting fewer other paths. Sets up the node and OPEN tables and runs
    :func:`_search_loop`, growing the tables whenever it stops for room. Returns (found,
    vertices, times, cost, expanded)."""
    start = q.start
    v_slot, v_ptr, v_iv, max_iv = iv.v_slot, iv.v_ptr, iv.v_iv, iv.max_iv
    n_lm = lm.u.shape[0]
    n_layers = n_lm + 1
    n_slots = max_iv + 1  # slot max_iv: at the goal's last interval but arrived too early
    # the start state: first safe interval of the start vertex must contain t = 0
    s_slot = v_slot[start]
    if s_slot >= 0:
        if v_ptr[s_slot + 1] == v_ptr[s_slot] or v_iv[v_ptr[s_slot], 0] > 0.0:
            return False, np.zeros(0, np.int64), np.zeros(0), INF, 0
    cap = FIRST_CAPACITY
    ints = np.empty((8, cap), dtype=np.int64)  # rows _KEY ... _HEAP_MEET
    floats = np.empty((5, cap))  # rows _G ... _HEAP_G
    ints[_V, 0] = start
    ints[_IV, 0] = 0
    ints[_LAYER, 0] = 0
    floats[_G, 0] = 0.0
    ints[_PARENT, 0] = -1
    ints[_MASK, 0] = 0
    floats[_DEP, 0] = 0.0
    slot0 = 0
    end0 = INF if s_slot < 0 else v_iv[v_ptr[s_slot], 1]
    if start == q.goal and n_lm == 0 and end0 == INF and q.goal_after > 0.0:
        slot0 = max_iv  # parked at the goal from t = 0, but the final arrival must be later
    key0 = (start * n_slots + slot0) * n_layers
    ints[_KEY, 0] = key0
    best[key0] = 0
    # the layer as a typed value (a literal 0 would compile _h once more)
    f0, raw0 = _h(g, q, lm, start, 0.0, ints[_LAYER, 0])
    # OPEN: a binary heap over the _HEAP_* rows (planners.sipp.heap)
    floats[_HEAP_F, 0] = grid_time(f0)
    floats[_HEAP_RAW, 0] = grid_time(raw0)
    floats[_HEAP_G, 0] = 0.0
    ints[_HEAP_IDX, 0] = 0
    ints[_HEAP_MEET, 0] = 0
    counts = np.zeros(4, dtype=np.int64)  # nodes, OPEN entries, expansions, room needed
    counts[0] = 1
    counts[1] = 1
    while True:
        outcome, idx = _search_loop(g, q, iv, lm, vis, best, ints, floats, counts)
        if outcome != _GROW:
            break
        while cap < counts[3]:
            cap *= 2
        ints = _grow_i(ints, cap)
        floats = _grow_f(floats, cap)
    n_nodes = counts[0]
    expanded = counts[2]
    found = outcome == _REACHED
    if found:
        verts, times = _reconstruct_kernel(idx, ints[_V], floats[_G], ints[_PARENT], floats[_DEP])
        cost = floats[_G, idx]
    else:
        verts, times, cost = np.zeros(0, np.int64), np.zeros(0), INF
    for i in range(n_nodes):
        best[ints[_KEY, i]] = -1
    return found, verts, times, cost, expanded


@njit(cache=True)
def _search_loop(g, q, iv, lm, vis, best, ints, floats, counts):
    """The A* loop over fixed-size node and OPEN tables (``ints``: rows _KEY ... _HEAP_MEET,
    ``floats``: rows _G ... _HEAP_G, viewed once on entry as :class:`Nodes` and
    :class:`planners.sipp.heap.Open`; no array is replaced inside the loop, which keeps
    numba's reference counting out of it); the other arguments as in :func:`_sipp_kernel`.
    ``counts`` holds (nodes, OPEN entries, expansions, room needed) and is updated in place.
    Returns (outcome, node): _REACHED with the goal's node, _EXHAUSTED, or _GROW before an
    expansion that might not fit (``counts[3]``: the capacity it needs); calling again
    resumes."""
    indptr, targets, lengths = g.indptr, g.targets, g.lengths
    goal, goal_after, inv_speed = q.goal, q.goal_after, q.inv_speed
    v_slot, v_ptr, v_iv, max_iv = iv.v_slot, iv.v_ptr, iv.v_iv, iv.max_iv
    e_slot, e_ptr, e_iv = iv.e_slot, iv.e_ptr, iv.e_iv
    n_lm = lm.u.shape[0]
    n_layers = n_lm + 1
    n_slots = max_iv + 1
    avoiding = vis.lo.shape[0] > 0
    mid = avoiding and vis.reach > 0.0
    # the longest move's duration: the horizon of the mid-edge test's gathered visits
    c_max = q.c_max
    cap = ints.shape[1]
    nodes = Nodes(ints[_KEY], ints[_V], ints[_IV], ints[_LAYER], ints[_PARENT], ints[_MASK],
                  floats[_G], floats[_DEP])  # fmt: skip
    heap = Open(floats[_HEAP_F], floats[_HEAP_RAW], floats[_HEAP_G], ints[_HEAP_MEET],
                ints[_HEAP_IDX])  # fmt: skip
    node_key, node_v, node_iv = nodes.key, nodes.v, nodes.iv
    node_layer, node_parent = nodes.layer, nodes.parent
    node_mask, node_g, node_dep = nodes.mask, nodes.g, nodes.dep
    n_nodes = counts[0]
    n_heap = counts[1]
    expanded = counts[2]
    while n_heap > 0:
        idx = heap.idx[0]
        stale = best[node_key[idx]] != idx
        if not stale:
            # children of one expansion: per move, two variants (landmark or not), per
            # safe interval piece two candidates (early arrival at the goal, or not)
            v = node_v[idx]
            need = n_nodes + 4 * (indptr[v + 1] - indptr[v]) * max_iv
            if need > cap:
                counts[0] = n_nodes
                counts[1] = n_heap
                counts[2] = expanded
                counts[3] = need
                return _GROW, -1
        n_heap = pop(heap, n_heap)
        if stale:
            continue
        t = node_g[idx]
        v = node_v[idx]
        layer = node_layer[idx]
        vs = v_slot[v]
        if vs >= 0:
            v_end = v_iv[v_ptr[vs] + node_iv[idx], 1]
        else:
            v_end = INF
        expanded += 1
        # the other agents' visits near v, for the mid-edge part of the tie-break
        if mid:
            candidates(vis, v, t, t + c_max)
        if v == goal and layer == n_lm and v_end == INF and t >= goal_after:
            counts[0] = n_nodes
            counts[1] = n_heap
            counts[2] = expanded
            return _REACHED, idx
        for e in range(indptr[v], indptr[v + 1]):
            w = targets[e]
            c = lengths[e] * inv_speed
            ws_ = v_slot[w]
            if ws_ >= 0:
                iv_a = v_ptr[ws_]
                iv_n = v_ptr[ws_ + 1] - iv_a
            else:
                iv_a = 0
                iv_n = 1
            es = e_slot[e]
            n_var = 2 if (layer < n_lm and lm.u[layer] == v and lm.v[layer] == w) else 1
            for variant in range(n_var):
                is_lm = variant == 1
                new_layer = layer + 1 if is_lm else layer
                arrive = t + c
                for k in range(iv_n):
                    if ws_ >= 0:
                        a_w = v_iv[iv_a + k, 0]
                        b_w = v_iv[iv_a + k, 1]
                        h_w = v_iv[iv_a + k, 2]
                    else:
                        a_w = 0.0
                        b_w = INF
                        h_w = INF
                    if h_w < arrive:
                        continue
                    if a_w > arrive:
                        arrive = a_w
                    dep = arrive - c
                    if is_lm and dep < lm.t1[layer]:
                        dep = lm.t1[layer]
                    if es >= 0:
                        for r in range(e_ptr[es], e_ptr[es + 1]):
                            if dep + EPS > e_iv[r, 0] and dep < e_iv[r, 1]:
                                dep = e_iv[r, 1]
                    if is_lm and dep >= lm.t2[layer]:
                        break
                    arrive = dep + c
                    if dep > v_end + EPS:
                        break
                    if arrive > h_w + EPS:
                        continue
                    if new_layer < n_lm and arrive > lm.t2[new_layer]:
                        continue  # too late to start the next landmark's move
                    early = w == goal and b_w == INF and new_layer == n_lm and arrive < goal_after
                    # an arrival at the goal's final interval before ``goal_after`` is not the
                    # goal (slot max_iv keeps it from dominating); the goal itself is then
                    # reached by leaving later, arriving at goal_after
                    for cand in range(2 if early else 1):
                        if cand == 0:
                            c_arr, c_dep, slot = arrive, dep, max_iv if early else k
                        else:
                            c_dep = goal_after - c
                            if es >= 0:
                                for r in range(e_ptr[es], e_ptr[es + 1]):
                                    if c_dep + EPS > e_iv[r, 0] and c_dep < e_iv[r, 1]:
                                        c_dep = e_iv[r, 1]
                            if c_dep > v_end + EPS:
                                break
                            c_arr, slot = c_dep + c, k
                        key = (w * n_slots + slot) * n_layers + new_layer
                        tie = best[key] >= 0 and c_arr >= node_g[best[key]] - 1e-12
                        if tie and (c_arr > node_g[best[key]] + 1e-12 or not avoiding):
                            continue  # a later arrival (the meetings are not needed)
                        mask = node_mask[idx]
                        if avoiding:
                            parked = (w == goal and b_w == INF and new_layer == n_lm
                                      and c_arr >= goal_after)  # fmt: skip
                            mask |= meetings(vis, v, w, t, c_dep, c_arr, c, parked)
                            if mid and vis.n_cand[0] > 0:  # others near v: test them
                                mask |= mid_edge(vis, v, w, t, c_dep, c_arr, parked, mask,
                                                 t + c_max)  # fmt: skip
                        if tie and popcount(mask) >= popcount(node_mask[best[key]]):
                            # an arrival as early as the state's best replaces it only when
                            # it meets fewer other paths
                            continue
                        node_v[n_nodes] = w
                        node_key[n_nodes] = key
                        node_iv[n_nodes] = k
                        node_layer[n_nodes] = new_layer
                        node_g[n_nodes] = c_arr
                        node_parent[n_nodes] = idx
                        node_dep[n_nodes] = c_dep
                        node_mask[n_nodes] = mask
                        best[key] = n_nodes
                        fh, raw = _h(g, q, lm, w, c_arr, new_layer)
                        nm = popcount(mask) if avoiding else 0
                        n_heap = push(heap, n_heap, grid_time(fh), grid_time(raw), nm,
                                      grid_time(c_arr), n_nodes)  # fmt: skip
                        n_nodes += 1
    counts[0] = n_nodes
    counts[1] = n_heap
    counts[2] = expanded
    return _EXHAUSTED, -1


@njit(cache=True)
def _grow_i(a, cap):
    """The integer table ``a`` (rows, n) widened to (rows, cap), its columns kept."""
    out = np.empty((a.shape[0], cap), dtype=np.int64)
    out[:, : a.shape[1]] = a
    return out


@njit(cache=True)
def _grow_f(a, cap):
    """The float table ``a`` (rows, n) widened to (rows, cap), its columns kept."""
    out = np.empty((a.shape[0], cap))
    out[:, : a.shape[1]] = a
    return out


@njit(cache=True)
def _reconstruct_kernel(idx, node_v, node_g, node_parent, node_dep):
    """The path (vertices, times) ending at node ``idx``, a wait inserted before every move
    that departs after its parent's arrival."""
    # count nodes (with inserted waits) first
    n = 0
    cur = idx
    while cur >= 0:
        n += 1
        p = node_parent[cur]
        if p >= 0 and node_dep[cur] > node_g[p] + EPS:
            n += 1
        cur = p
    verts = np.empty(n, dtype=np.int64)
    times = np.empty(n)
    k = n - 1
    cur = idx
    while cur >= 0:
        verts[k] = node_v[cur]
        times[k] = node_g[cur]
        k -= 1
        p = node_parent[cur]
        if p >= 0 and node_dep[cur] > node_g[p] + EPS:
            verts[k] = node_v[p]
            times[k] = node_dep[cur]
            k -= 1
        cur = p
    return verts, times
