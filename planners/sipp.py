"""SIPP: safe-interval path planning for one agent under CCBS constraints.

Constraints (all for one agent, times in seconds):

* a *move constraint* ``(u, v, t1, t2)``: the agent must not start the move u -> v at a
  time in [t1, t2); the search pushes such a departure to t2 (waiting at u before it);
* a *vertex constraint* ``(v, v, t1, t2)``: the agent must not be at v during [t1, t2);
  the vertex's safe intervals are the complement, closed at both ends;
* a *positive constraint* (landmark, from disjoint splitting) ``(u, v, t1, t2)``: the agent
  must start the move u -> v at some time in [t1, t2]. Landmarks are ordered by t1 and the
  search state carries how many have been met, so one A* search handles them all exactly.

A state is (vertex, safe interval, landmarks met); the earliest arrival dominates. The
heuristic is the exact travel time to the goal (a reverse Dijkstra, cached per target)
chained through the remaining landmarks. The goal must be reached in its last, unbounded
safe interval, after which the agent stays there.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from planners.geometry import EPS
from planners.graph import Graph

INF = math.inf


class Constraint(NamedTuple):
    """A CCBS constraint on ``agent``: move u -> v (vertex v when u == v) over [t1, t2).

    ``e`` is the move's index in the graph's CSR arrays when the caller knows it (-1: look
    it up)."""

    agent: int
    u: int
    v: int
    t1: float
    t2: float
    positive: bool = False
    e: int = -1

    def as_positive(self) -> Constraint:
        """The same constraint made positive (the agent must make that move)."""
        return self._replace(positive=True)


@dataclass
class Path:
    """A single-agent path: vertices and arrival times; consecutive equal vertices are a
    wait. ``cost`` is the arrival time at the goal (inf when no path exists)."""

    vertices: np.ndarray
    times: np.ndarray
    cost: float
    expanded: int = 0
    #: node positions (K, 3), filled in by the caller that knows the graph
    pos: np.ndarray | None = None


NO_PATH = Path(np.zeros(0, dtype=np.int64), np.zeros(0), INF, 0)


class Distances:
    """Exact travel distances to any target over a graph (reverse Dijkstra, cached)."""

    def __init__(self, graph: Graph) -> None:
        self.graph = graph
        n = graph.n_vertices
        rows = np.repeat(np.arange(n), np.diff(graph.indptr))
        cols, vals = graph.targets, graph.lengths
        # reversed graph: distance from every vertex *to* the target
        self._rev = csr_matrix((vals, (cols, rows)), shape=(n, n))
        self._cache: dict[int, np.ndarray] = {}

    def to(self, target: int) -> np.ndarray:
        """Travel distance (coordinate units) from every vertex to ``target`` (V,), inf where
        unreachable; cached per target."""
        d = self._cache.get(target)
        if d is None:
            d = dijkstra(self._rev, directed=True, indices=target)
            self._cache[target] = d
        return d


def _merge(intervals: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    for a, b in sorted(intervals):
        if out and a <= out[-1][1] + EPS:
            if b > out[-1][1]:
                out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


def _safe_intervals(
    unsafe: list[tuple[float, float]], keep_origin: bool = False
) -> list[tuple[float, float]]:
    """Complement of merged unsafe intervals in [0, inf). With ``keep_origin`` (the start
    vertex) an unsafe interval that begins at 0 still leaves the instant [0, 0], so the
    agent may leave at once, as in the reference."""
    safe: list[tuple[float, float]] = []
    start = 0.0
    for a, b in unsafe:
        if a > start:
            safe.append((start, a))
        elif keep_origin and not safe and start == 0.0:
            safe.append((0.0, 0.0))
        start = max(start, b)
    if start < INF:
        safe.append((start, INF))
    return safe


def ordered_landmarks(landmarks: list[Constraint]) -> list[Constraint]:
    """Positive constraints sorted by window, in the form the search meets exactly: one
    after another, each by its own move.

    A positive constraint asks for some start of its move inside its window, so of two on
    the same move with nested windows the inner one implies the outer, which is dropped.
    Any other two windows must be disjoint (then every path meets them in window order);
    overlapping ones raise ValueError, since either order (or one shared move) could meet
    them. CCBS only adds positives that keep to this (``planners.ccbs._add_landmark``)."""
    kept: list[Constraint] = []
    for c in sorted(landmarks, key=lambda c: (c.t1, c.t2)):
        for i, k in enumerate(kept):
            if max(k.t1, c.t1) > min(k.t2, c.t2) + EPS:
                continue
            if (k.u, k.v) == (c.u, c.v) and c.t1 - EPS <= k.t1 and k.t2 <= c.t2 + EPS:
                break  # c contains k: implied
            if (k.u, k.v) == (c.u, c.v) and k.t1 - EPS <= c.t1 and c.t2 <= k.t2 + EPS:
                kept[i] = c  # k contains c: k is implied
                break
            raise ValueError(
                f"sipp: positive constraints on moves {k.u}->{k.v} [{k.t1}, {k.t2}] and "
                f"{c.u}->{c.v} [{c.t1}, {c.t2}] have overlapping windows; they must be "
                "disjoint unless one window of a move lies inside the other"
            )
        else:
            kept.append(c)
    kept.sort(key=lambda c: (c.t1, c.t2))
    return kept


class Workspace:
    """Per-graph scratch arrays that map constrained vertices and moves to their slots in
    the kernel's interval tables; reset after every search, so a search costs O(constraints)
    to set up, not O(graph)."""

    def __init__(self, graph: Graph) -> None:
        self.v_slot = np.full(graph.n_vertices, -1, dtype=np.int64)
        self.e_slot = np.full(len(graph.targets), -1, dtype=np.int64)
        #: best node per search state (vertex, safe interval, landmarks met); all -1
        #: between searches (the kernel clears what it touched)
        self.best = np.full(graph.n_vertices, -1, dtype=np.int64)

    def best_table(self, n_states: int) -> np.ndarray:
        """The per-state best-node table (all -1), grown to at least ``n_states`` entries."""
        if len(self.best) < n_states:
            self.best = np.full(n_states, -1, dtype=np.int64)
        return self.best


_ZERO_PTR = np.zeros(1, dtype=np.int64)
_EMPTY_IV = np.zeros((0, 2))
_NO_LANDMARKS = (
    np.zeros(0, dtype=np.int64),
    np.zeros(0, dtype=np.int64),
    np.zeros(0),
    np.zeros(0),
    np.zeros(0),
    np.zeros(1),
)


def _landmark_tables(graph: Graph, landmarks, h_goal, inv_speed):
    """Arrays the kernel needs for landmarks sorted by time: sources, targets, windows,
    move times and the chained tail heuristic (s). Between landmarks the heuristic is the
    straight-line distance (moves are straight segments, so it is admissible); after the
    last one it is the exact distance to the goal."""
    landmarks.sort(key=lambda c: (c.t1, c.t2))
    n = len(landmarks)
    lm_len = np.zeros(n)
    tail = np.zeros(n + 1)
    coords = graph.coords
    for k in range(n - 1, -1, -1):
        length = graph.edge_length(landmarks[k].u, landmarks[k].v)
        if length is None:
            return None
        lm_len[k] = length * inv_speed
        if k == n - 1:
            after = h_goal[landmarks[k].v] * inv_speed
        else:
            gap = coords[landmarks[k + 1].u] - coords[landmarks[k].v]
            after = math.sqrt(float(gap @ gap)) * inv_speed
        tail[k] = lm_len[k] + after + tail[k + 1]
    return (
        np.array([c.u for c in landmarks], dtype=np.int64),
        np.array([c.v for c in landmarks], dtype=np.int64),
        np.array([c.t1 for c in landmarks]),
        np.array([c.t2 for c in landmarks]),
        lm_len,
        tail,
    )


def sipp(
    graph: Graph,
    dist: Distances,
    start: int,
    goal: int,
    constraints: list[Constraint],
    speed: float = 1.0,
    workspace: Workspace | None = None,
) -> Path:
    """Earliest-arrival path from ``start`` to ``goal`` under ``constraints``.

    ``speed`` converts graph lengths to seconds."""
    ws = workspace or Workspace(graph)
    vertex_unsafe: dict[int, list[tuple[float, float]]] = {}
    move_cons: dict[int, list[tuple[float, float]]] = {}
    landmarks: list[Constraint] = []
    goal_after = 0.0  # the final arrival at the goal must come no earlier than this (s)
    for c in constraints:
        if c.positive and c.u == c.v:
            if c.u != goal:
                raise ValueError(f"sipp: a final-arrival constraint names vertex {c.u}, "
                                 f"not the agent's goal {goal}")  # fmt: skip
            goal_after = max(goal_after, c.t1)
        elif c.positive:
            landmarks.append(c)
        elif c.u == c.v:
            vertex_unsafe.setdefault(c.u, []).append((c.t1, c.t2))
        else:
            e = c.e if c.e >= 0 else graph.edge_index(c.u, c.v)
            if e >= 0:  # a constraint on a move the graph does not have forbids nothing
                move_cons.setdefault(e, []).append((c.t1, c.t2))
    if len(landmarks) > 1:
        landmarks = ordered_landmarks(landmarks)
    inv_speed = 1.0 / speed
    h_goal = dist.to(goal)
    if not math.isfinite(h_goal[start]):
        return NO_PATH
    # vertex safe intervals
    v_ids = list(vertex_unsafe)
    v_ptr = [0]
    v_iv: list[tuple[float, float]] = []
    max_iv = 1
    goal_t0 = 0.0  # the goal's last safe interval starts here: no arrival to stay before
    for v in v_ids:
        iv = _safe_intervals(_merge(vertex_unsafe[v]), keep_origin=(v == start))
        v_iv.extend(iv)
        v_ptr.append(len(v_iv))
        max_iv = max(max_iv, len(iv))
        if v == goal:
            if not iv or iv[-1][1] != INF:
                return NO_PATH
            goal_t0 = iv[-1][0]
    # move constraints by CSR edge index
    e_ids: list[int] = []
    e_ptr = [0]
    e_iv: list[tuple[float, float]] = []
    for e, iv in move_cons.items():
        e_ids.append(e)
        e_iv.extend(_merge(iv))
        e_ptr.append(len(e_iv))
    # a positive constraint inside a negative one on the same move cannot be met
    for c in landmarks:
        e = c.e if c.e >= 0 else graph.edge_index(c.u, c.v)
        for t1, t2 in move_cons.get(e, ()):
            if t1 - EPS <= c.t1 and c.t2 <= t2 + EPS:
                return NO_PATH
    # landmarks, in time order, with the heuristic chained through them
    if landmarks:
        lm = _landmark_tables(graph, landmarks, h_goal, inv_speed)
        if lm is None:
            return NO_PATH
    else:
        lm = _NO_LANDMARKS
    n_lm = len(landmarks)
    try:
        if v_ids:
            ws.v_slot[v_ids] = np.arange(len(v_ids))
        if e_ids:
            ws.e_slot[e_ids] = np.arange(len(e_ids))
        found, verts, times, cost, expanded = _sipp_kernel(
            graph.indptr,
            graph.targets,
            graph.lengths,
            inv_speed,
            h_goal,
            start,
            goal,
            ws.v_slot,
            np.array(v_ptr, dtype=np.int64) if v_ids else _ZERO_PTR,
            np.array(v_iv, dtype=float) if v_ids else _EMPTY_IV,
            max_iv,
            ws.e_slot,
            np.array(e_ptr, dtype=np.int64) if e_ids else _ZERO_PTR,
            np.array(e_iv, dtype=float) if e_ids else _EMPTY_IV,
            *lm,
            ws.best_table(graph.n_vertices * (max_iv + 1) * (n_lm + 1)),
            max(goal_t0, goal_after),
            graph.coords,
            goal_after,
        )
    finally:
        if v_ids:
            ws.v_slot[v_ids] = -1
        if e_ids:
            ws.e_slot[e_ids] = -1
    if not found:
        return Path(NO_PATH.vertices, NO_PATH.times, INF, int(expanded))
    return Path(verts, times, float(cost), int(expanded))


@njit(cache=True)
def _h(v, g, layer, n_lm, h_goal, inv_speed, lm_u, coords, lm_t1, tail, goal_t0):
    """(f, f_raw): f is the admissible arrival bound (travel time, landmark windows and
    the start of the goal's last safe interval); f_raw ignores the windows and breaks
    ties toward the shortest path, so a search that must wait does not flood the map."""
    if layer == n_lm:
        raw = g + h_goal[v] * inv_speed
        return max(raw, goal_t0), raw
    u = lm_u[layer]
    dx = coords[v, 0] - coords[u, 0]
    dy = coords[v, 1] - coords[u, 1]
    dz = coords[v, 2] - coords[u, 2]
    to_u = math.sqrt(dx * dx + dy * dy + dz * dz) * inv_speed
    raw = g + to_u + tail[layer]
    return max(max(g + to_u, lm_t1[layer]) + tail[layer], goal_t0), raw


@njit(cache=True)
def _sipp_kernel(
    indptr, targets, lengths, inv_speed, h_goal, start, goal,
    v_slot, v_ptr, v_iv, max_iv, e_slot, e_ptr, e_iv,
    lm_u, lm_v, lm_t1, lm_t2, lm_len, tail, best, goal_t0, coords, goal_after,
):  # fmt: skip
    """A* over (vertex, safe interval, landmarks met); ``best`` maps a state to its node
    (all -1 on entry; cleared again before returning)."""
    found, verts, times, cost, expanded, n_nodes, node_key = _search(
        indptr,
        targets,
        lengths,
        inv_speed,
        h_goal,
        start,
        goal,
        v_slot,
        v_ptr,
        v_iv,
        max_iv,
        e_slot,
        e_ptr,
        e_iv,
        lm_u,
        lm_v,
        lm_t1,
        lm_t2,
        lm_len,
        tail,
        best,
        goal_t0,
        coords,
        goal_after,
    )
    for i in range(n_nodes):
        best[node_key[i]] = -1
    return found, verts, times, cost, expanded


@njit(cache=True)
def _search(
    indptr, targets, lengths, inv_speed, h_goal, start, goal,
    v_slot, v_ptr, v_iv, max_iv, e_slot, e_ptr, e_iv,
    lm_u, lm_v, lm_t1, lm_t2, lm_len, tail, best, goal_t0, coords, goal_after,
):  # fmt: skip
    n_lm = lm_u.shape[0]
    n_layers = n_lm + 1
    n_slots = max_iv + 1  # slot max_iv: at the goal's last interval but arrived too early
    cap = 1024
    node_key = np.empty(cap, dtype=np.int64)
    node_v = np.empty(cap, dtype=np.int64)
    node_iv = np.empty(cap, dtype=np.int64)
    node_layer = np.empty(cap, dtype=np.int64)
    node_g = np.empty(cap)
    node_parent = np.empty(cap, dtype=np.int64)
    node_dep = np.empty(cap)
    # the start state: first safe interval of the start vertex must contain t = 0
    s_slot = v_slot[start]
    if s_slot >= 0:
        if v_ptr[s_slot + 1] == v_ptr[s_slot] or v_iv[v_ptr[s_slot], 0] > 0.0:
            return False, np.zeros(0, np.int64), np.zeros(0), INF, 0, 0, node_key
    n_nodes = 1
    node_v[0] = start
    node_iv[0] = 0
    node_layer[0] = 0
    node_g[0] = 0.0
    node_parent[0] = -1
    node_dep[0] = 0.0
    slot0 = 0
    end0 = INF if s_slot < 0 else v_iv[v_ptr[s_slot], 1]
    if start == goal and n_lm == 0 and end0 == INF and goal_after > 0.0:
        slot0 = max_iv  # parked at the goal from t = 0, but the final arrival must be later
    node_key[0] = (start * n_slots + slot0) * n_layers
    best[node_key[0]] = 0
    f0, raw0 = _h(start, 0.0, 0, n_lm, h_goal, inv_speed, lm_u, coords, lm_t1, tail, goal_t0)
    heap = [(f0, raw0, 0.0, 0)]
    expanded = 0
    while len(heap) > 0:
        f, _, neg_g, idx = heapq.heappop(heap)
        g = -neg_g
        if g > node_g[idx]:
            continue
        v = node_v[idx]
        layer = node_layer[idx]
        vs = v_slot[v]
        if vs >= 0:
            v_end = v_iv[v_ptr[vs] + node_iv[idx], 1]
        else:
            v_end = INF
        if best[node_key[idx]] != idx:
            continue
        expanded += 1
        if v == goal and layer == n_lm and v_end == INF and g >= goal_after:
            verts, times = _reconstruct_kernel(idx, node_v, node_g, node_parent, node_dep)
            return True, verts, times, node_g[idx], expanded, n_nodes, node_key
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
            n_var = 2 if (layer < n_lm and lm_u[layer] == v and lm_v[layer] == w) else 1
            for variant in range(n_var):
                is_lm = variant == 1
                new_layer = layer + 1 if is_lm else layer
                arrive = g + c
                for k in range(iv_n):
                    if ws_ >= 0:
                        a_w = v_iv[iv_a + k, 0]
                        b_w = v_iv[iv_a + k, 1]
                    else:
                        a_w = 0.0
                        b_w = INF
                    if b_w < arrive:
                        continue
                    if a_w > arrive:
                        arrive = a_w
                    dep = arrive - c
                    if is_lm and dep < lm_t1[layer]:
                        dep = lm_t1[layer]
                    if es >= 0:
                        for q in range(e_ptr[es], e_ptr[es + 1]):
                            if dep + EPS > e_iv[q, 0] and dep < e_iv[q, 1]:
                                dep = e_iv[q, 1]
                    if is_lm and dep >= lm_t2[layer]:
                        break
                    arrive = dep + c
                    if dep > v_end + EPS:
                        break
                    if arrive > b_w + EPS:
                        continue
                    if new_layer < n_lm and arrive > lm_t2[new_layer]:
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
                                for q in range(e_ptr[es], e_ptr[es + 1]):
                                    if c_dep + EPS > e_iv[q, 0] and c_dep < e_iv[q, 1]:
                                        c_dep = e_iv[q, 1]
                            if c_dep > v_end + EPS:
                                break
                            c_arr, slot = c_dep + c, k
                        key = (w * n_slots + slot) * n_layers + new_layer
                        if best[key] >= 0 and c_arr >= node_g[best[key]] - 1e-12:
                            continue
                        if n_nodes == cap:
                            cap *= 2
                            node_v = _grow_i(node_v, cap)
                            node_key = _grow_i(node_key, cap)
                            node_iv = _grow_i(node_iv, cap)
                            node_layer = _grow_i(node_layer, cap)
                            node_parent = _grow_i(node_parent, cap)
                            node_g = _grow_f(node_g, cap)
                            node_dep = _grow_f(node_dep, cap)
                        node_v[n_nodes] = w
                        node_key[n_nodes] = key
                        node_iv[n_nodes] = k
                        node_layer[n_nodes] = new_layer
                        node_g[n_nodes] = c_arr
                        node_parent[n_nodes] = idx
                        node_dep[n_nodes] = c_dep
                        best[key] = n_nodes
                        fh, raw = _h(w, c_arr, new_layer, n_lm, h_goal, inv_speed, lm_u, coords,
                                     lm_t1, tail, goal_t0)  # fmt: skip
                        heapq.heappush(heap, (fh, raw, -c_arr, n_nodes))
                        n_nodes += 1
    return False, np.zeros(0, np.int64), np.zeros(0), INF, expanded, n_nodes, node_key


@njit(cache=True)
def _grow_i(a, cap):
    out = np.empty(cap, dtype=np.int64)
    out[: a.shape[0]] = a
    return out


@njit(cache=True)
def _grow_f(a, cap):
    out = np.empty(cap)
    out[: a.shape[0]] = a
    return out


@njit(cache=True)
def _reconstruct_kernel(idx, node_v, node_g, node_parent, node_dep):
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
