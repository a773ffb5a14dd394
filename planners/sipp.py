"""SIPP: safe-interval path planning for one agent under CCBS constraints.

Constraints (all for one agent, times in seconds):

* a *move constraint* ``(u, v, t1, t2)``: the agent must not start the move u -> v at a
  time in [t1, t2); the search pushes such a departure to t2 (waiting at u before it);
* a *vertex constraint* ``(v, v, t1, t2)``: the agent must not be at v during [t1, t2);
  the vertex's safe intervals are the complement, closed at both ends;
* a *stay constraint* ``(v, v, t1, t2, stay=True)``: no visit to v may arrive before t1
  and still be there at t2; each such constraint splits the safe interval holding t1 into
  two search states (arrived before t1: must leave before t2; arrived later: free);
* a *positive constraint* (landmark, from disjoint splitting) ``(u, v, t1, t2)``: the agent
  must start the move u -> v at some time in [t1, t2]. Landmarks are ordered by t1 and the
  search state carries how many have been met, so one A* search handles them all exactly;
* a *final-arrival bound* ``(g, g, t1, inf, positive=True)`` on the goal g: the agent's
  last arrival at its goal is at t1 or later.

A state is (vertex, safe interval piece, landmarks met); the earliest arrival dominates. The
heuristic is the exact travel time to the goal (a reverse Dijkstra, cached per target)
chained through the remaining landmarks. The goal must be reached in its last, unbounded
safe interval, after which the agent stays there.

OPEN is ordered by f, then the raw f (see :func:`_h`), then the number of other agents'
paths met (only with ``avoid``, see :class:`Avoid`), then larger g, then the newest node,
with f and g on a 1e-8 s grid: on grids with diagonal moves many paths cost the same but
their sums differ in the last bits, and breaking those ties on rounding noise made the
number of high-level nodes swing by 5-30x either way from one instance to the next. The
rounding can return a path at most 1e-8 s longer than the optimum.

The conflict-avoidance tie-break (``avoid``) is what CBS implementations commonly do: of
the optimal paths, prefer one colliding with fewer of the other agents' current paths,
so that a re-plan does not trade one conflict for another at the same cost. Here "met"
is a cheap proxy for a collision, counted per other path (at most once each): being at a
vertex within ``window`` of another agent's stay there (for ever once parked at the
goal), waiting at a vertex another agent visits, or swapping a vertex pair head-on. Among
arrivals at a state at the same time the one meeting fewer paths is kept. Without
``avoid`` the search is exactly the plain one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from planners.constraints import (
    _NO_CONSTRAINTS,  # noqa: F401  (the old name, still imported by callers)
    N_FIELDS,
    NO_CONSTRAINTS,
    Constraint,
    constraint_array,
)
from planners.geometry import EPS
from planners.graph import Graph, find_edge
from planners.jitcache import njit

INF = math.inf


@dataclass(slots=True)
class Path:
    """A single-agent path: vertices and arrival times; consecutive equal vertices are a
    wait. ``cost`` is the arrival time at the goal (inf when no path exists)."""

    vertices: np.ndarray
    times: np.ndarray
    cost: float
    expanded: int = 0
    #: node positions (K, 3) (filled in by :class:`AgentSearch`; None on other paths)
    pos: np.ndarray | None = None
    #: the caller's id for the path, -1 until it gives one (CCBS: its row in a path arena)
    pid: int = -1
    #: a lower bound (s) on the agent's cost under the constraints it was planned with:
    #: nan for SIPP's own (optimal) paths, whose bound is their cost; bounded-suboptimal
    #: searches keep the optimum here when they take a dearer path
    bound: float = math.nan

    @property
    def lower_bound(self) -> float:
        """:attr:`bound` where set, else the path's own cost (s)."""
        return self.cost if math.isnan(self.bound) else self.bound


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
        #: per vertex, the last of the other agents' visits to it (see :class:`Avoid`);
        #: all -1 between searches
        self.occ_head = np.full(graph.n_vertices, -1, dtype=np.int64)


@dataclass(slots=True)
class Avoid:
    """Other agents' paths for SIPP's conflict-avoidance tie-break: among paths of equal
    cost it returns one meeting these paths less often. Paths are packed as in CCBS's path
    arena: path p is rows offs[p] .. offs[p] + lens[p] - 1 of ``verts`` (vertex ids of the
    planning agent's graph) and ``times`` (s); the paths to avoid are ``pids`` but for
    ``pids[skip]`` (skip -1: all of them).
    ``window`` (s) is how long before and after an arrival another agent at the same vertex
    counts as met (about the time the two need to clear each other)."""

    verts: np.ndarray
    times: np.ndarray
    offs: np.ndarray
    lens: np.ndarray
    pids: np.ndarray
    skip: int
    window: float

    def args(self) -> tuple:
        """The fields as the tuple :class:`AgentSearch` takes (its ``avoid`` argument)."""
        return (self.verts, self.times, self.offs, self.lens, self.pids, int(self.skip),
                float(self.window))  # fmt: skip


def sipp(
    graph: Graph,
    dist: Distances,
    start: int,
    goal: int,
    constraints,
    speed: float = 1.0,
    workspace: Workspace | None = None,
    avoid: Avoid | None = None,
) -> Path:
    """Earliest-arrival path from ``start`` to ``goal`` under ``constraints``: Constraint
    records, or the same as a :func:`constraint_array` (what CCBS keeps, to skip the
    conversion). ``speed`` converts graph lengths to seconds.

    Positive constraints on different moves must have disjoint windows; of two on the same
    move with nested windows the inner one implies the outer (one move meets both), so the
    outer is dropped. Overlapping windows otherwise raise ValueError, since either order
    (or one shared move) could meet them; CCBS only adds positives that keep to this.

    With ``avoid`` the search breaks ties between equally good nodes toward fewer meetings
    with those paths (:class:`Avoid`); the cost stays the optimum."""
    arr = constraints if isinstance(constraints, np.ndarray) else constraint_array(constraints)
    av = None if avoid is None else avoid.args()
    return AgentSearch(graph, dist, start, goal, speed, workspace)(arr, av)


class AgentSearch:
    """One agent's SIPP searches: what stays the same from one search to the next (its
    graph, distance table to the goal, start, goal, speed and scratch arrays) bound once,
    so that a search under a new constraint array is one compiled call. A CCBS search runs
    thousands of them per agent."""

    __slots__ = ("_graph", "_args", "_ws", "_start", "_goal", "_reachable")

    def __init__(
        self,
        graph: Graph,
        dist: Distances,
        start: int,
        goal: int,
        speed: float = 1.0,
        workspace: Workspace | None = None,
    ) -> None:
        ws = workspace or Workspace(graph)
        h_goal = dist.to(goal)
        self._graph = graph
        self._ws = ws
        self._start = int(start)
        self._goal = int(goal)
        self._reachable = bool(math.isfinite(h_goal[start]))
        self._args = (graph.indptr, graph.targets, graph.lengths, 1.0 / speed, h_goal,
                      self._start, self._goal, ws.v_slot, ws.e_slot)  # fmt: skip

    def __call__(self, arr: np.ndarray, avoid: tuple | None = None) -> Path:
        """The earliest-arrival path under the constraint array ``arr`` (see :func:`sipp`),
        with ``pos`` filled in; cost inf when there is none. ``avoid``: None, or the other
        paths for the tie-break as :meth:`Avoid.args` gives them."""
        return self.under(arr, NO_CONSTRAINTS, avoid)[1]

    def under(
        self, base: np.ndarray, extra: np.ndarray, avoid: tuple | None = None
    ) -> tuple[np.ndarray, Path]:
        """The path under the constraint rows of ``base`` followed by those of ``extra``,
        with those rows as one array (what CCBS keeps for a child), in one compiled call;
        ``avoid`` as in :meth:`__call__` (a plain tuple: this runs per CCBS re-plan)."""
        if not self._reachable:
            arr = np.concatenate((base, extra)) if len(extra) else base
            return arr, Path(NO_PATH.vertices, NO_PATH.times, INF, 0)
        ws = self._ws
        ip, tg, ln, inv_speed, h_goal, start, goal, v_slot, e_slot = self._args
        if avoid is None:
            avoid = _NO_AVOID
        arr, status, r1, r2, found, verts, times, pos, cost, expanded, best = _sipp_array(
            base, extra, ip, tg, ln, inv_speed, h_goal, start, goal, v_slot, e_slot, ws.best,
            self._graph.coords, ws.occ_head, *avoid,
        )  # fmt: skip
        ws.best = best
        if status > _NO_PATH:
            _raise_bad_input(status, arr, r1, r2, goal)
        if not found:
            return arr, Path(NO_PATH.vertices, NO_PATH.times, INF, int(expanded))
        return arr, Path(verts, times, float(cost), int(expanded), pos)


_NO_I = np.zeros(0, dtype=np.int64)
#: no paths to avoid (the ``avoid`` arguments of a plain search)
_NO_AVOID = (_NO_I, np.zeros(0), _NO_I, _NO_I, _NO_I, -1, 0.0)


def _raise_bad_input(status: int, arr: np.ndarray, r1: int, r2: int, goal: int) -> None:
    """The ValueError for a kernel status that names bad constraint rows r1 (and r2)."""
    if status == _BAD_FINAL:
        raise ValueError(f"sipp: a final-arrival constraint names vertex {int(arr[r1, 1])}, "
                         f"not the agent's goal {goal}")  # fmt: skip
    if status == _BAD_STAY:
        raise ValueError(f"sipp: a stay constraint must be a negative one on a vertex (u == v), "
                         f"got {Constraint(*arr[r1])}")  # fmt: skip
    a, b = arr[r1], arr[r2]
    raise ValueError(
        f"sipp: positive constraints on moves {int(a[1])}->{int(a[2])} [{a[3]}, {a[4]}] "
        f"and {int(b[1])}->{int(b[2])} [{b[3]}, {b[4]}] have overlapping windows; they "
        "must be disjoint unless one window of a move lies inside the other"
    )


_OK, _NO_PATH, _BAD_FINAL, _OVERLAP, _BAD_STAY = 0, 1, 2, 3, 4


@njit(cache=True)
def _occupancy(verts, times, offs, lens, pids, skip, head):
    """The visits of the paths ``pids`` but pids[skip] (packed as in :class:`Avoid`): per
    maximal stay at a vertex its vertex, arrival, departure (s; inf at the path's end), next
    vertex (-1 at the end), a link to the vertex's previous visit (-1: none) and a bit for
    its path (bit q % 62 for pids[q]); ``head[v]`` becomes v's last visit.
    Returns (vertex, arrival, departure, next, link, bit) arrays."""
    total = 0
    for q in range(pids.shape[0]):
        if q != skip:
            total += lens[pids[q]]
    rv = np.empty(total, dtype=np.int64)
    lo = np.empty(total)
    hi = np.empty(total)
    nxt = np.empty(total, dtype=np.int64)
    link = np.empty(total, dtype=np.int64)
    bit = np.empty(total, dtype=np.int64)
    m = 0
    for q in range(pids.shape[0]):
        if q == skip:
            continue
        s = offs[pids[q]]
        n = lens[pids[q]]
        i = 0
        while i < n:
            x = verts[s + i]
            j = i
            while j + 1 < n and verts[s + j + 1] == x:
                j += 1
            rv[m] = x
            lo[m] = times[s + i]
            hi[m] = INF if j == n - 1 else times[s + j]
            nxt[m] = -1 if j == n - 1 else verts[s + j + 1]
            link[m] = head[x]
            bit[m] = np.int64(1) << (q % 62)
            head[x] = m
            m += 1
            i = j + 1
    return rv[:m], lo[:m], hi[:m], nxt[:m], link[:m], bit[:m]


@njit(cache=True)
def _meetings(head, link, lo, hi, nxt, bit, v, w, g, dep, arr, c, window, parked):
    """The bits (:func:`_occupancy`) of the paths that a move meets which waits at v from g
    (s), leaves at dep and reaches w at arr, taking c: visits of v during the wait, visits of
    w within ``window`` of the arrival (from then on for ever when the agent is ``parked``
    there), and visits of w that leave for v while this move runs (a head-on swap)."""
    mask = np.int64(0)
    if dep > g + window:
        r = head[v]
        while r >= 0:
            if lo[r] <= dep and hi[r] >= g + window:
                mask |= bit[r]
            r = link[r]
    a = arr - window
    b = INF if parked else arr + window
    r = head[w]
    while r >= 0:
        if (lo[r] <= b and hi[r] >= a) or (nxt[r] == v and hi[r] < arr and hi[r] + c > dep):
            mask |= bit[r]
        r = link[r]
    return mask


@njit(cache=True)
def _popcount(x):
    """The number of set bits of x (>= 0)."""
    n = 0
    while x != 0:
        x &= x - 1
        n += 1
    return n


@njit(cache=True)
def _by_key_then_time(key, t1):
    """Order of rows sorted by key, then start time, then row (a stable sort); an
    insertion sort for the few rows a search usually has."""
    m = key.shape[0]
    if m > 32:
        o1 = np.argsort(t1, kind="mergesort")
        o2 = np.argsort(key[o1], kind="mergesort")
        return o1[o2]
    order = np.empty(m, dtype=np.int64)
    for i in range(m):
        k = key[i]
        t = t1[i]
        j = i
        while j > 0:
            p = order[j - 1]
            if key[p] < k or (key[p] == k and t1[p] <= t):
                break
            order[j] = p
            j -= 1
        order[j] = i
    return order


@njit(cache=True)
def _landmark_order(C, rows):
    """The constraint rows ``rows`` sorted by window start, then end, then position (a
    stable insertion sort; two stable mergesorts above 32 rows)."""
    m = rows.shape[0]
    order = np.empty(m, dtype=np.int64)
    if m > 32:
        o1 = np.argsort(C[rows, 4], kind="mergesort")
        o2 = np.argsort(C[rows[o1], 3], kind="mergesort")
        for q in range(m):
            order[q] = rows[o1[o2[q]]]
        return order
    for i in range(m):
        r = rows[i]
        t1 = C[r, 3]
        t2 = C[r, 4]
        j = i
        while j > 0:
            p = order[j - 1]
            if C[p, 3] < t1 or (C[p, 3] == t1 and C[p, 4] <= t2):
                break
            order[j] = p
            j -= 1
        order[j] = r
    return order


@njit(cache=True)
def _interval_tables(keys, t1, t2, slot, start_key, as_safe):
    """Per distinct key (in sorted order) its merged intervals, or with ``as_safe`` their
    complement in [0, inf) (a key equal to ``start_key`` keeps the instant [0, 0] when an
    unsafe interval starts at 0, so the agent may leave its start at once, as in the
    reference). Writes each key's slot into ``slot``; returns (ids, ptr, intervals, most),
    the intervals (n, 3) with their end repeated in the last column (the search states of
    :func:`_vertex_pieces` without stay constraints)."""
    m = keys.shape[0]
    order = _by_key_then_time(keys, t1)
    ids = np.empty(m, dtype=np.int64)
    ptr = np.zeros(m + 1, dtype=np.int64)
    out = np.empty((2 * m + 1, 3))
    n_ids = 0
    n_out = 0
    most = 1
    r = 0
    while r < m:
        key = keys[order[r]]
        first_out = n_out
        # merge this key's intervals (sorted by start)
        mstart = n_out
        while r < m and keys[order[r]] == key:
            a = t1[order[r]]
            b = t2[order[r]]
            if n_out > mstart and a <= out[n_out - 1, 1] + EPS:
                if b > out[n_out - 1, 1]:
                    out[n_out - 1, 1] = b
            else:
                out[n_out, 0] = a
                out[n_out, 1] = b
                n_out += 1
            r += 1
        if as_safe:
            # complement, written over the merged intervals from the front (one safe
            # interval never runs ahead of the unsafe one it precedes, which is read first)
            n_unsafe = n_out - mstart
            n_out = mstart
            cur = 0.0
            for q in range(n_unsafe):
                a = out[mstart + q, 0]
                b = out[mstart + q, 1]
                if a > cur:
                    out[n_out, 0] = cur
                    out[n_out, 1] = a
                    n_out += 1
                elif key == start_key and n_out == mstart and cur == 0.0:
                    out[n_out, 0] = 0.0
                    out[n_out, 1] = 0.0
                    n_out += 1
                cur = max(cur, b)
            if cur < INF:
                out[n_out, 0] = cur
                out[n_out, 1] = INF
                n_out += 1
        for q in range(first_out, n_out):
            out[q, 2] = out[q, 1]
        slot[key] = n_ids
        ids[n_ids] = key
        n_ids += 1
        ptr[n_ids] = n_out
        most = max(most, n_out - first_out)
    return ids[:n_ids], ptr[: n_ids + 1], out[:n_out], most


@njit(cache=True)
def _vertex_pieces(ids, ptr, iv, most, sk, sa, sb, slot):
    """Vertex intervals as the search's states: (entry from, stay until, entry until).

    Without stay constraints a safe interval [s, e] is one state (s, e, e). A stay
    constraint (A, B) on the vertex forbids visits that arrive before A and are still there
    at B, so it splits the safe interval holding A: arrivals before A may stay only until B
    (and until the earliest B of every stay whose A is later), arrivals from A on as long as
    the interval lasts. Each piece keeps the earliest arrival dominant within it. Vertices
    with stays but no vertex constraint get [0, inf) to split. Rewrites ``slot``."""
    ns = sk.shape[0]
    n0 = ids.shape[0]
    if ns == 0:
        return ids, ptr, iv, most  # iv's last column already repeats each end
    order = _by_key_then_time(sk, sa)
    # the vertices: constrained ones first, then those with only stays
    keys = np.empty(n0 + ns, dtype=np.int64)
    for q in range(n0):
        keys[q] = ids[q]
    n_keys = n0
    for q in range(ns):
        x = sk[order[q]]
        if slot[x] < 0 and (n_keys == n0 or keys[n_keys - 1] != x):
            keys[n_keys] = x
            n_keys += 1
    out = np.empty((iv.shape[0] + n_keys + 2 * ns, 3))
    new_ptr = np.zeros(n_keys + 1, dtype=np.int64)
    n_out = 0
    most = 1
    base = np.empty((1, 2))
    base[0, 0] = 0.0
    base[0, 1] = INF
    xa = np.empty(ns)
    xb = np.empty(ns)
    suf = np.empty(ns + 1)
    for kk in range(n_keys):
        x = keys[kk]
        ivs = iv[ptr[kk] : ptr[kk + 1]] if kk < n0 else base
        # this vertex's stays, by A, with the suffix minimum of B
        m = 0
        for q in range(ns):
            r = order[q]
            if sk[r] == x:
                xa[m] = sa[r]
                xb[m] = sb[r] - 2.0 * EPS  # gone before B, beyond the search's slack
                m += 1
        suf[m] = INF
        for j in range(m - 1, -1, -1):
            suf[j] = min(xb[j], suf[j + 1])
        first = n_out
        for i in range(ivs.shape[0]):
            s = ivs[i, 0]
            e = ivs[i, 1]
            lo = s
            j = 0
            while j < m and xa[j] <= s:
                j += 1  # arrivals here are all at or after A: not bound by it
            while j < m and xa[j] < e:
                a = xa[j]
                end = min(e, suf[j])
                if end >= lo:
                    out[n_out, 0] = lo
                    out[n_out, 1] = end
                    out[n_out, 2] = min(a, end)
                    n_out += 1
                lo = a
                while j < m and xa[j] == a:
                    j += 1
            end = min(e, suf[j])
            if end >= lo:
                out[n_out, 0] = lo
                out[n_out, 1] = end
                out[n_out, 2] = end
                n_out += 1
        slot[x] = kk
        new_ptr[kk + 1] = n_out
        most = max(most, n_out - first)
    return keys[:n_keys], new_ptr, out[:n_out], most


@njit(cache=True)
def _sipp_array(base, extra, indptr, targets, lengths, inv_speed, h_goal, start, goal,
                v_slot, e_slot, best, coords, occ_head, av_verts, av_times, av_offs, av_lens,
                av_pids, av_skip, window):  # fmt: skip
    """Sort the constraint rows of ``base`` then ``extra`` into the kernel's tables (vertex
    safe intervals, move intervals, landmarks), search, and reset the workspace. The av_*
    arguments and ``window`` are the paths to avoid (:class:`Avoid`; none: plain). Returns
    (the rows as one array, status, row, row, found, vertices, times, positions, cost,
    expanded, best); status names a bad input's rows."""
    nb = base.shape[0]
    if extra.shape[0] == 0:
        C = base
    else:
        C = np.empty((nb + extra.shape[0], N_FIELDS))
        C[:nb] = base
        C[nb:] = extra
    m = C.shape[0]
    no = np.zeros(0, np.int64)
    nof = np.zeros(0)
    nop = np.zeros((0, 3))
    if m == 0 and av_pids.shape[0] == 0:
        # no constraints and no paths to avoid: no tables to build, one safe interval
        # everywhere
        need = (indptr.shape[0] - 1) * 2
        if best.shape[0] < need:
            best = np.full(need, -1, dtype=np.int64)
        found, verts, times, cost, expanded = _sipp_kernel(
            indptr, targets, lengths, inv_speed, h_goal, start, goal,
            v_slot, no, np.empty((0, 3)), np.int64(1), e_slot, no, np.empty((0, 2)),
            no, no, nof, nof, nof, np.zeros(1), best, 0.0, coords, 0.0,
            occ_head, nof, nof, no, no, no, 0.0,
        )  # fmt: skip
        return C, _OK, -1, -1, found, verts, times, coords[verts], cost, expanded, best
    # the rows by kind, as rows of one integer and one float table (two allocations)
    ints = np.empty((4, m), dtype=np.int64)
    floats = np.empty((6, m))
    vk, ek, lm_rows, sk = ints[0], ints[1], ints[2], ints[3]
    vt1, vt2, et1, et2, sa, sb = floats[0], floats[1], floats[2], floats[3], floats[4], floats[5]
    nv = 0
    ne = 0
    nl = 0
    ns = 0
    goal_after = 0.0  # the final arrival at the goal must come no earlier than this (s)
    for r in range(m):
        u = int(C[r, 1])
        v = int(C[r, 2])
        positive = C[r, 5] != 0.0
        if C[r, 7] != 0.0:
            if u != v or positive:
                return C, _BAD_STAY, r, -1, False, no, nof, nop, INF, 0, best
            if C[r, 4] == INF:
                # never leaving: only at the goal, where it is a bound on the final arrival
                if u == goal:
                    goal_after = max(goal_after, C[r, 3])
            else:
                sk[ns] = u
                sa[ns] = C[r, 3]
                sb[ns] = C[r, 4]
                ns += 1
        elif positive and u == v:
            if u != goal:
                return C, _BAD_FINAL, r, -1, False, no, nof, nop, INF, 0, best
            goal_after = max(goal_after, C[r, 3])
        elif positive:
            lm_rows[nl] = r
            nl += 1
        elif u == v:
            vk[nv] = u
            vt1[nv] = C[r, 3]
            vt2[nv] = C[r, 4]
            nv += 1
        else:
            e = int(C[r, 6])
            if e < 0:
                e = find_edge(indptr, targets, u, v)
            if e >= 0:  # a constraint on a move the graph does not have forbids nothing
                ek[ne] = e
                et1[ne] = C[r, 3]
                et2[ne] = C[r, 4]
                ne += 1
    # landmarks by window; of two nested windows on one move keep the inner one
    lm_t1 = nof
    lm_t2 = nof
    lm_u = no
    lm_v = no
    lm_e = no
    n_lm = 0
    if nl > 0:
        lm_t1 = np.empty(nl)
        lm_t2 = np.empty(nl)
        lm_u = np.empty(nl, dtype=np.int64)
        lm_v = np.empty(nl, dtype=np.int64)
        lm_e = np.empty(nl, dtype=np.int64)
        lm_row = np.empty(nl, dtype=np.int64)
        order = _landmark_order(C, lm_rows[:nl])
        for q in range(nl):
            r = order[q]
            u = int(C[r, 1])
            v = int(C[r, 2])
            t1 = C[r, 3]
            t2 = C[r, 4]
            placed = False
            for k in range(n_lm):
                if max(lm_t1[k], t1) > min(lm_t2[k], t2) + EPS:
                    continue
                same = lm_u[k] == u and lm_v[k] == v
                if same and t1 - EPS <= lm_t1[k] and lm_t2[k] <= t2 + EPS:
                    placed = True  # the new window contains k's: implied
                    break
                if same and lm_t1[k] - EPS <= t1 and t2 <= lm_t2[k] + EPS:
                    lm_t1[k] = t1  # k's window contains the new one: k is implied
                    lm_t2[k] = t2
                    lm_row[k] = r
                    placed = True
                    break
                return C, _OVERLAP, lm_row[k], r, False, no, nof, nop, INF, 0, best
            if not placed:
                e = int(C[r, 6])
                if e < 0:
                    e = find_edge(indptr, targets, u, v)
                if e < 0:
                    return C, _NO_PATH, -1, -1, False, no, nof, nop, INF, 0, best
                lm_u[n_lm] = u
                lm_v[n_lm] = v
                lm_t1[n_lm] = t1
                lm_t2[n_lm] = t2
                lm_e[n_lm] = e
                lm_row[n_lm] = r
                n_lm += 1
        # a replaced window may start later than the next one: a stable insertion sort
        # by start
        for i in range(1, n_lm):
            u, v, t1, t2, e = lm_u[i], lm_v[i], lm_t1[i], lm_t2[i], lm_e[i]
            j = i
            while j > 0 and lm_t1[j - 1] > t1:
                lm_u[j], lm_v[j], lm_t1[j] = lm_u[j - 1], lm_v[j - 1], lm_t1[j - 1]
                lm_t2[j], lm_e[j] = lm_t2[j - 1], lm_e[j - 1]
                j -= 1
            lm_u[j], lm_v[j], lm_t1[j], lm_t2[j], lm_e[j] = u, v, t1, t2, e
    lm_u = lm_u[:n_lm]
    lm_v = lm_v[:n_lm]
    lm_t1 = lm_t1[:n_lm]
    lm_t2 = lm_t2[:n_lm]
    # vertex safe intervals and move intervals, by slot (empty tables without rows; run-time
    # flags, not literals: numba would compile _interval_tables once per literal)
    ptr0 = np.zeros(1, dtype=np.int64)
    iv0 = np.empty((0, 3))
    v_ids, v_ptr, v_iv2, max_iv = no, ptr0, iv0, np.int64(1)
    if nv > 0:
        v_ids, v_ptr, v_iv2, max_iv = _interval_tables(vk[:nv], vt1[:nv], vt2[:nv], v_slot,
                                                       start, np.bool_(True))  # fmt: skip
    v_iv = v_iv2
    if ns > 0:
        v_ids, v_ptr, v_iv, max_iv = _vertex_pieces(v_ids, v_ptr, v_iv2, max_iv, sk[:ns],
                                                    sa[:ns], sb[:ns], v_slot)  # fmt: skip
    e_ids, e_ptr, e_iv = no, ptr0, iv0
    if ne > 0:
        e_ids, e_ptr, e_iv, _ = _interval_tables(ek[:ne], et1[:ne], et2[:ne], e_slot,
                                                 np.int64(-1), np.bool_(False))  # fmt: skip
    status = _OK
    goal_t0 = 0.0  # the goal's last safe interval starts here: no arrival to stay before
    gs = v_slot[goal]
    if gs >= 0:
        a = v_ptr[gs]
        b = v_ptr[gs + 1]
        if b == a or v_iv[b - 1, 1] != INF:
            status = _NO_PATH
        else:
            goal_t0 = v_iv[b - 1, 0]
    # a positive constraint inside a negative one on the same move cannot be met
    for k in range(n_lm):
        s = e_slot[lm_e[k]]
        if s >= 0:
            for q in range(e_ptr[s], e_ptr[s + 1]):
                if e_iv[q, 0] - EPS <= lm_t1[k] and lm_t2[k] <= e_iv[q, 1] + EPS:
                    status = _NO_PATH
    # landmark move times and the heuristic chained through them: straight-line distance
    # between landmarks (moves are straight segments, so it is admissible), the exact
    # distance to the goal after the last one
    lm_len = np.zeros(n_lm)
    tail = np.zeros(n_lm + 1)
    for k in range(n_lm - 1, -1, -1):
        lm_len[k] = lengths[lm_e[k]] * inv_speed
        if k == n_lm - 1:
            after = h_goal[lm_v[k]] * inv_speed
        else:
            dx = coords[lm_u[k + 1], 0] - coords[lm_v[k], 0]
            dy = coords[lm_u[k + 1], 1] - coords[lm_v[k], 1]
            dz = coords[lm_u[k + 1], 2] - coords[lm_v[k], 2]
            after = math.sqrt(dx * dx + dy * dy + dz * dz) * inv_speed
        tail[k] = lm_len[k] + after + tail[k + 1]
    found = False
    verts = no
    times = nof
    cost = INF
    expanded = 0
    # the other agents' visits, for the tie-break toward meeting fewer of them (none: no
    # tables to allocate)
    o_v, o_lo, o_hi, o_nxt, o_link, o_bit = no, nof, nof, no, no, no
    if av_pids.shape[0] > 0:
        o_v, o_lo, o_hi, o_nxt, o_link, o_bit = _occupancy(av_verts, av_times, av_offs,
                                                           av_lens, av_pids, av_skip,
                                                           occ_head)  # fmt: skip
    if status == _OK:
        need = (indptr.shape[0] - 1) * (max_iv + 1) * (n_lm + 1)
        if best.shape[0] < need:
            best = np.full(need, -1, dtype=np.int64)
        found, verts, times, cost, expanded = _sipp_kernel(
            indptr, targets, lengths, inv_speed, h_goal, start, goal,
            v_slot, v_ptr, v_iv, max_iv, e_slot, e_ptr, e_iv,
            lm_u, lm_v, lm_t1, lm_t2, lm_len, tail, best, max(goal_t0, goal_after), coords,
            goal_after, occ_head, o_lo, o_hi, o_nxt, o_link, o_bit, window,
        )  # fmt: skip
    for q in range(o_v.shape[0]):
        occ_head[o_v[q]] = -1
    for q in range(v_ids.shape[0]):
        v_slot[v_ids[q]] = -1
    for q in range(e_ids.shape[0]):
        e_slot[e_ids[q]] = -1
    return C, status, -1, -1, found, verts, times, coords[verts], cost, expanded, best


@njit(cache=True)
def _q(x):
    """A time on a grid of 1e-8 s, so that sums of the same moves in another order tie
    (as the reference's comparisons with its epsilon do)."""
    return np.floor(x * 1e8 + 0.5)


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


#: _search_loop's outcomes: OPEN ran empty, the goal was popped, the node arrays are full
_EXHAUSTED, _REACHED, _GROW = 0, 1, 2
#: rows of the search's integer table: per node its state key, vertex, safe interval
#: piece, landmarks met, parent and the other paths met on the way (bits as in
#: :func:`_occupancy`); and OPEN's node indices and numbers of paths met
_KEY, _V, _IV, _LAYER, _PARENT, _MASK, _HEAP_IDX, _HEAP_MEET = 0, 1, 2, 3, 4, 5, 6, 7
#: rows of the search's float table: per node its arrival (g) and departure from the
#: parent; and OPEN's keys (f, raw f, g on the 1e-8 s grid)
_G, _DEP, _HEAP_F, _HEAP_RAW, _HEAP_G = 0, 1, 2, 3, 4


@njit(cache=True)
def _sipp_kernel(
    indptr, targets, lengths, inv_speed, h_goal, start, goal,
    v_slot, v_ptr, v_iv, max_iv, e_slot, e_ptr, e_iv,
    lm_u, lm_v, lm_t1, lm_t2, lm_len, tail, best, goal_t0, coords, goal_after,
    occ_head, o_lo, o_hi, o_nxt, o_link, o_bit, window,
):  # fmt: skip
    """A* over (vertex, safe interval, landmarks met); ``best`` maps a state to its node
    (all -1 on entry; cleared again before returning); the o_* visits (:func:`_occupancy`,
    none: a plain search) break ties toward meeting fewer other paths. Sets up the node and
    OPEN tables and runs :func:`_search_loop`, growing the tables whenever it stops for
    room."""
    n_lm = lm_u.shape[0]
    n_layers = n_lm + 1
    n_slots = max_iv + 1  # slot max_iv: at the goal's last interval but arrived too early
    # the start state: first safe interval of the start vertex must contain t = 0
    s_slot = v_slot[start]
    if s_slot >= 0:
        if v_ptr[s_slot + 1] == v_ptr[s_slot] or v_iv[v_ptr[s_slot], 0] > 0.0:
            return False, np.zeros(0, np.int64), np.zeros(0), INF, 0
    cap = 1024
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
    if start == goal and n_lm == 0 and end0 == INF and goal_after > 0.0:
        slot0 = max_iv  # parked at the goal from t = 0, but the final arrival must be later
    key0 = (start * n_slots + slot0) * n_layers
    ints[_KEY, 0] = key0
    best[key0] = 0
    f0, raw0 = _h(start, 0.0, 0, n_lm, h_goal, inv_speed, lm_u, coords, lm_t1, tail, goal_t0)
    # OPEN: a binary heap over the _HEAP_* rows, ordered as _pops_first says
    floats[_HEAP_F, 0] = _q(f0)
    floats[_HEAP_RAW, 0] = _q(raw0)
    floats[_HEAP_G, 0] = 0.0
    ints[_HEAP_IDX, 0] = 0
    ints[_HEAP_MEET, 0] = 0
    counts = np.zeros(4, dtype=np.int64)  # nodes, OPEN entries, expansions, room needed
    counts[0] = 1
    counts[1] = 1
    while True:
        outcome, idx = _search_loop(
            indptr, targets, lengths, inv_speed, h_goal, goal,
            v_slot, v_ptr, v_iv, max_iv, e_slot, e_ptr, e_iv,
            lm_u, lm_v, lm_t1, lm_t2, tail, best, goal_t0, coords, goal_after,
            occ_head, o_lo, o_hi, o_nxt, o_link, o_bit, window, ints, floats, counts,
        )  # fmt: skip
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
def _search_loop(
    indptr, targets, lengths, inv_speed, h_goal, goal,
    v_slot, v_ptr, v_iv, max_iv, e_slot, e_ptr, e_iv,
    lm_u, lm_v, lm_t1, lm_t2, tail, best, goal_t0, coords, goal_after,
    occ_head, o_lo, o_hi, o_nxt, o_link, o_bit, window, ints, floats, counts,
):  # fmt: skip
    """The A* loop over fixed-size node and OPEN tables (``ints``: rows _KEY ... _HEAP_MEET,
    ``floats``: rows _G ... _HEAP_G, viewed once on entry; no array is replaced inside the
    loop, which keeps numba's reference counting out of it). ``counts`` holds (nodes, OPEN
    entries, expansions, room needed) and is updated in place. Returns (outcome,
    node): _REACHED with the goal's node, _EXHAUSTED, or _GROW before an expansion that
    might not fit (``counts[3]``: the capacity it needs); calling again resumes."""
    n_lm = lm_u.shape[0]
    n_layers = n_lm + 1
    n_slots = max_iv + 1
    avoiding = o_lo.shape[0] > 0
    cap = ints.shape[1]
    node_key, node_v, node_iv = ints[_KEY], ints[_V], ints[_IV]
    node_layer, node_parent, heap_idx = ints[_LAYER], ints[_PARENT], ints[_HEAP_IDX]
    node_mask, heap_meet = ints[_MASK], ints[_HEAP_MEET]
    node_g, node_dep = floats[_G], floats[_DEP]
    heap_f, heap_raw, heap_g = floats[_HEAP_F], floats[_HEAP_RAW], floats[_HEAP_G]
    n_nodes = counts[0]
    n_heap = counts[1]
    expanded = counts[2]
    while n_heap > 0:
        idx = heap_idx[0]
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
        # pop OPEN's first entry: the last entry sifts down from the root
        n_heap -= 1
        if n_heap > 0:
            lf = heap_f[n_heap]
            lr = heap_raw[n_heap]
            lg = heap_g[n_heap]
            lm = heap_meet[n_heap]
            li = heap_idx[n_heap]
            pos = 0
            while True:
                child = 2 * pos + 1
                if child >= n_heap:
                    break
                other = child + 1
                if other < n_heap and _pops_first(
                    heap_f[other], heap_raw[other], heap_meet[other], heap_g[other],
                    heap_idx[other], heap_f[child], heap_raw[child], heap_meet[child],
                    heap_g[child], heap_idx[child],
                ):  # fmt: skip
                    child = other
                if not _pops_first(heap_f[child], heap_raw[child], heap_meet[child],
                                   heap_g[child], heap_idx[child], lf, lr, lm, lg,
                                   li):  # fmt: skip
                    break
                heap_f[pos] = heap_f[child]
                heap_raw[pos] = heap_raw[child]
                heap_meet[pos] = heap_meet[child]
                heap_g[pos] = heap_g[child]
                heap_idx[pos] = heap_idx[child]
                pos = child
            heap_f[pos] = lf
            heap_raw[pos] = lr
            heap_meet[pos] = lm
            heap_g[pos] = lg
            heap_idx[pos] = li
        if stale:
            continue
        g = node_g[idx]
        v = node_v[idx]
        layer = node_layer[idx]
        vs = v_slot[v]
        if vs >= 0:
            v_end = v_iv[v_ptr[vs] + node_iv[idx], 1]
        else:
            v_end = INF
        expanded += 1
        if v == goal and layer == n_lm and v_end == INF and g >= goal_after:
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
            n_var = 2 if (layer < n_lm and lm_u[layer] == v and lm_v[layer] == w) else 1
            for variant in range(n_var):
                is_lm = variant == 1
                new_layer = layer + 1 if is_lm else layer
                arrive = g + c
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
                    if arrive > h_w + EPS:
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
                        mask = node_mask[idx]
                        if avoiding:
                            parked = (w == goal and b_w == INF and new_layer == n_lm
                                      and c_arr >= goal_after)  # fmt: skip
                            mask |= _meetings(occ_head, o_link, o_lo, o_hi, o_nxt, o_bit, v, w,
                                              g, c_dep, c_arr, c, window, parked)  # fmt: skip
                        if best[key] >= 0 and c_arr >= node_g[best[key]] - 1e-12:
                            # an arrival as early as the state's best replaces it only when
                            # it meets fewer other paths
                            if c_arr > node_g[best[key]] + 1e-12 or not avoiding:
                                continue
                            if _popcount(mask) >= _popcount(node_mask[best[key]]):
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
                        fh, raw = _h(w, c_arr, new_layer, n_lm, h_goal, inv_speed, lm_u, coords,
                                     lm_t1, tail, goal_t0)  # fmt: skip
                        # push onto OPEN: the new entry sifts up from the end
                        nf = _q(fh)
                        nr = _q(raw)
                        ng = _q(c_arr)
                        nm = _popcount(mask) if avoiding else 0
                        pos = n_heap
                        while pos > 0:
                            parent = (pos - 1) >> 1
                            if not _pops_first(nf, nr, nm, ng, n_nodes, heap_f[parent],
                                               heap_raw[parent], heap_meet[parent],
                                               heap_g[parent], heap_idx[parent]):  # fmt: skip
                                break
                            heap_f[pos] = heap_f[parent]
                            heap_raw[pos] = heap_raw[parent]
                            heap_meet[pos] = heap_meet[parent]
                            heap_g[pos] = heap_g[parent]
                            heap_idx[pos] = heap_idx[parent]
                            pos = parent
                        heap_f[pos] = nf
                        heap_raw[pos] = nr
                        heap_meet[pos] = nm
                        heap_g[pos] = ng
                        heap_idx[pos] = n_nodes
                        n_heap += 1
                        n_nodes += 1
    counts[0] = n_nodes
    counts[1] = n_heap
    counts[2] = expanded
    return _EXHAUSTED, -1


@njit(cache=True)
def _pops_first(f1, r1, m1, g1, i1, f2, r2, m2, g2, i2):
    """Whether OPEN entry 1 comes before entry 2: smaller f, then smaller raw f, then
    fewer other paths met (m; 0 in a plain search), then larger g, then the newer (larger)
    node index: the order of the tuples (f, raw f, met, -g, -index) the search used to
    keep in a heapq. Keys are distinct (node indices are), so any heap pops them in this
    one order."""
    if f1 != f2:
        return f1 < f2
    if r1 != r2:
        return r1 < r2
    if m1 != m2:
        return m1 < m2
    if g1 != g2:
        return g1 > g2
    return i1 > i2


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
