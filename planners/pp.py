"""Prioritized planning in continuous time: SIPP agent by agent, each avoiding the paths of
the agents planned before it, with random restarts of the priority order.

Each planned path becomes *reservations* for the agents after it: for every action of the
path (a move or a wait, the last one parked forever at the goal) and every vertex within
reach, the interval during which an agent waiting there would collide (a vertex
constraint, from :func:`planners.geometry.static_window`) and, for every move out of that
vertex, the departure times that collide (a move constraint, the exact
:func:`planners.geometry.offset_interval`). Both are exact for disks and cylinders, so a
path SIPP finds under them is collision-free with every reserved path, and the plan is
conflict-free by construction.

An order fails when an agent finds no path (for example its goal lies on the route of an
agent parked later); the next order puts that agent first and shuffles the rest (seeded,
so results are deterministic). Without ``anytime`` the first complete order is returned;
with it, orders are tried until the time limit and the best sum of costs is kept.
The lower bound reported is the sum of the agents' shortest travel times.

The same reservations give ECCBS (:mod:`planners.eccbs`) its conflict-avoiding low level.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from mapf_jitcache import njit
from planners.constraints import (
    AGENT,
    N_FIELDS,
    NO_CONSTRAINTS,
    POSITIVE,
    STAY,
    T1,
    T2,
    E,
    U,
    V,
)
from planners.geometry import INF, offset_interval, static_window
from planners.graph import Graph
from planners.problem import Problem, TimeLimitReached
from planners.result import CCBSResult, SearchStats, paths_to_plan
from planners.sipp import Path
from planners.sipp.tables import Moves

#: how many orders prioritized planning tries before it gives up (without ``anytime``)
MAX_ORDERS = 200


class VertexBins:
    """The graph's vertices binned on a horizontal grid of ``size`` (coordinate units), so
    that the vertices near a segment are found without scanning the graph."""

    def __init__(self, graph: Graph, size: float) -> None:
        xy = graph.coords[:, :2]
        self.size = float(size)
        self.lo = xy.min(axis=0) - 1e-9
        span = xy.max(axis=0) - self.lo
        self.nx, self.ny = (np.floor(span / self.size).astype(np.int64) + 1).tolist()
        cell = np.floor((xy - self.lo) / self.size).astype(np.int64)
        key = cell[:, 0] * self.ny + cell[:, 1]
        self.order = np.argsort(key, kind="stable").astype(np.int64)
        self.ptr = np.searchsorted(key[self.order], np.arange(self.nx * self.ny + 1))
        self.ptr = self.ptr.astype(np.int64)


class Reservations:
    """Reservation rows (a constraint array, see :mod:`planners.constraints`) of paths for
    agents of a given graph and collision extent, cached per path key (the caller's
    unique name for the path: an agent within one order, a path id in ECCBS)."""

    def __init__(self) -> None:
        self._bins: dict[tuple[int, float], VertexBins] = {}
        self._rows: dict[tuple[int, int, float, float, float], np.ndarray] = {}

    def rows(
        self, key: int, path: Path, graph: Graph, speed: float, R: float, H: float
    ) -> np.ndarray:
        """Constraints keeping an agent on ``graph`` with speed ``speed`` (units/s) and the
        pair's collision extents R, H clear of ``path`` (which must have ``pos``)."""
        key = (key, id(graph), speed, R, H)
        out = self._rows.get(key)
        if out is None:
            reach = R + float(graph.lengths.max(initial=0.0))
            bkey = (id(graph), reach)
            bins = self._bins.get(bkey)
            if bins is None:
                bins = self._bins[bkey] = VertexBins(graph, reach)
            # plain tuples of Moves' and Bins' fields (typed faster than NamedTuples)
            out = path_reservations(
                path.pos, path.times, (graph.indptr, graph.targets, graph.lengths, graph.coords),
                1.0 / speed, R, H, (bins.lo, bins.nx, bins.ny, bins.ptr, bins.order, reach),
            )  # fmt: skip
            self._rows[key] = out
        return out


class Bins(NamedTuple):
    """:class:`VertexBins` as the kernel reads it: bins of side ``size`` (the collision
    radius plus the longest move) starting at ``lo`` (2,), ``nx`` by ``ny``; bin b holds
    the vertices vert[ptr[b]:ptr[b + 1]]."""

    lo: np.ndarray
    nx: int
    ny: int
    ptr: np.ndarray
    vert: np.ndarray
    size: float


@njit(cache=True)
def path_reservations(pos, times, graph, inv_speed, R, H, bins):
    """Vertex and move constraints (rows in Constraint's field order, agent -1) that keep
    an agent of ``graph`` (the fields of :class:`planners.sipp.tables.Moves` as a plain
    tuple) clear of the path (node positions ``pos`` (K, 3), times (K,), parked at its
    last node forever). Vertices are looked up in ``bins`` (the fields of :class:`Bins`
    as a plain tuple)."""
    g = Moves(*graph)
    b_ = Bins(*bins)
    coords, indptr, targets, lengths = g.coords, g.indptr, g.targets, g.lengths
    lo, nx, ny, bin_ptr, bin_vert, reach = b_.lo, b_.nx, b_.ny, b_.ptr, b_.vert, b_.size
    k = times.shape[0]
    cap = 256
    out = np.empty((cap, N_FIELDS))
    n = 0
    for i in range(k):
        b0 = pos[i]
        if i == k - 1:
            b1 = b0
            d = INF
        else:
            b1 = pos[i + 1]
            d = times[i + 1] - times[i]
            if d <= 0.0:
                continue
        s = times[i]
        if d == INF:
            vx = vy = vz = 0.0
        else:
            vx = (b1[0] - b0[0]) / d
            vy = (b1[1] - b0[1]) / d
            vz = (b1[2] - b0[2]) / d
        x0 = min(b0[0], b1[0]) - reach
        x1 = max(b0[0], b1[0]) + reach
        y0 = min(b0[1], b1[1]) - reach
        y1 = max(b0[1], b1[1]) + reach
        i0 = max(0, int(math.floor((x0 - lo[0]) / reach)))
        i1 = min(nx - 1, int(math.floor((x1 - lo[0]) / reach)))
        j0 = max(0, int(math.floor((y0 - lo[1]) / reach)))
        j1 = min(ny - 1, int(math.floor((y1 - lo[1]) / reach)))
        for bi in range(i0, i1 + 1):
            for bj in range(j0, j1 + 1):
                b = bi * ny + bj
                for q in range(bin_ptr[b], bin_ptr[b + 1]):
                    u = bin_vert[q]
                    cu = coords[u]
                    if n + 1 + indptr[u + 1] - indptr[u] > cap:
                        cap = 2 * cap + indptr[u + 1] - indptr[u]
                        grown = np.empty((cap, N_FIELDS))
                        grown[:n] = out[:n]
                        out = grown
                    t_in, t_out = static_window(b0[0], b0[1], b0[2], vx, vy, vz, d,
                                                cu[0], cu[1], cu[2], R, H)  # fmt: skip
                    if not math.isnan(t_in):
                        _row(out, n, u, u, s + t_in, s + t_out, -1.0)
                        n += 1
                    for e in range(indptr[u], indptr[u + 1]):
                        w = targets[e]
                        c = lengths[e] * inv_speed
                        if c <= 0.0:
                            # two vertices at one position (roadmap-sparse has a pair):
                            # the instant move is covered by both vertices' windows
                            continue
                        a_lo, a_hi = offset_interval(cu, coords[w], c, b0, b1, d, R, H)
                        if not math.isnan(a_lo):
                            _row(out, n, u, w, s + a_lo, s + a_hi, e)
                            n += 1
    return out[:n].copy()


@njit(cache=True)
def _row(out, r, u, v, t1, t2, e):
    """Write row r of a reservation array: the negative constraint (u, v, t1, t2) on the
    move e (-1: a vertex), for any agent (-1)."""
    out[r, AGENT] = -1.0
    out[r, U] = u
    out[r, V] = v
    out[r, T1] = t1
    out[r, T2] = t2
    out[r, POSITIVE] = 0.0
    out[r, E] = e
    out[r, STAY] = 0.0


def plan_agent(problem: Problem, agent: int, constraints: np.ndarray) -> Path:
    """SIPP for one agent of the problem under a constraint array; ``pos`` filled in."""
    problem.check_time()
    return problem.low_level(agent)(constraints)


def avoiding(problem: Problem, res: Reservations, agent: int, others) -> np.ndarray:
    """The reservation rows keeping ``agent`` clear of the paths in ``others`` ((agent,
    path key, path) triples)."""
    parts = []
    g = problem.graphs[agent]
    for j, key, path in others:
        R, H = problem.extent[agent][j]
        parts.append(res.rows(key, path, g, problem.speeds[agent], R, H))
    if not parts:
        return NO_CONSTRAINTS
    return np.concatenate(parts).reshape(-1, N_FIELDS)


class Ahead:
    """Every agent's free optimal path, packed as SIPP's conflict-avoidance tie-break reads
    them (:class:`planners.sipp.Avoid`): prioritized planning prefers, among an agent's
    optimal paths under its reservations, one meeting fewer of the agents still to plan."""

    def __init__(self, problem: Problem, mid_edge: bool = True, max_stencil: int = 64) -> None:
        paths = [plan_agent(problem, a, NO_CONSTRAINTS) for a in range(problem.n)]
        lens = np.array([len(p.times) for p in paths], dtype=np.int64)
        self.offs = np.concatenate(([0], np.cumsum(lens)[:-1])).astype(np.int64)
        self.lens = lens
        self.verts = np.concatenate([p.vertices for p in paths]).astype(np.int64)
        self.times = np.concatenate([p.times for p in paths]).astype(float)
        #: per agent, how long (s) another agent at the same vertex counts as met (as CCBS)
        self.window = (2.0 * problem.extent_r.max(axis=1) / np.asarray(problem.speeds)).tolist()
        #: per agent, the mid-edge test's collision distances (R, H) as CCBS (R 0: off)
        self.reach = problem.mid_edge_reach(mid_edge, max_stencil)

    def avoid(self, agent: int, later: np.ndarray) -> tuple:
        """The tie-break's arguments for ``agent`` against the agents ``later``."""
        return (self.verts, self.times, self.offs, self.lens, later, -1, self.window[agent],
                *self.reach[agent])  # fmt: skip


def plan_in_order(problem: Problem, order, res: Reservations, stats,
                  ahead: Ahead | None = None) -> tuple[list | None, int]:  # fmt: skip
    """Plan the agents one by one in ``order``; (paths by agent, -1) or (None, the agent
    that found no path). With ``ahead``, each agent's optimal path (under the agents
    before it) meets the free paths of the agents after it as little as it can."""
    paths: list[Path | None] = [None] * problem.n
    done: list[tuple[int, int, Path]] = []
    rest = np.asarray(order, dtype=np.int64)
    for i, agent in enumerate(order):
        constraints = avoiding(problem, res, agent, done)
        problem.check_time()
        avoid = None if ahead is None else ahead.avoid(agent, rest[i + 1 :])
        path = problem.low_level(agent)(constraints, avoid)
        stats.ll_searches += 1
        stats.ll_expanded += path.expanded
        if not math.isfinite(path.cost):
            return None, agent
        paths[agent] = path
        done.append((agent, agent, path))
    return paths, -1


_COMPILED = False


def warm_up() -> None:
    """Compile (or load from numba's cache) prioritized planning's kernels (its reservations,
    which eccbs's focal low level and the anytime searches use too, and SIPP's), once per
    process, so that compilation never counts against a search's time limit."""
    global _COMPILED
    if _COMPILED:
        return
    _COMPILED = True
    from planners.graph import Grid
    from planners.problem import build_problem
    from planners.result import CCBSConfig

    grid = Grid(np.zeros((2, 3), dtype=bool))
    search(build_problem(grid, [(0, 0), (0, 2)], [(0, 2), (0, 0)]), CCBSConfig())


def search(problem: Problem, config, *, anytime: bool = False, seed: int = 0,
           tie_break: bool = True):  # fmt: skip
    """Prioritized planning on a built problem within ``config.time_limit`` and the
    problem's deadline; returns a :class:`planners.result.CCBSResult` (status 'solved' with
    a plan, 'time_limit', or 'order_limit' when none of :data:`MAX_ORDERS` orders worked:
    prioritized planning is incomplete, so that does not prove the task infeasible).
    ``tie_break``: plan with :class:`Ahead` (False: the plain search)."""
    t0 = time.perf_counter()
    problem.deadline = min(problem.deadline, t0 + config.time_limit)
    stats = SearchStats()
    lower = float(sum(problem.path_lower_bound(a) for a in range(problem.n)))
    rng = np.random.default_rng(seed)
    order = list(range(problem.n))
    res = Reservations()
    best: list | None = None
    best_cost = INF
    tries = 0
    ahead: Ahead | None = None
    try:
        while tries < MAX_ORDERS or (anytime and best is not None):
            tries += 1
            stats.hl_expanded += 1
            if tie_break and ahead is None:
                ahead = Ahead(problem, config.mid_edge, config.mid_edge_max_stencil)
            paths, failed = plan_in_order(problem, order, res, stats, ahead)
            if paths is not None:
                cost = float(sum(p.cost for p in paths))
                if cost < best_cost - 1e-9:
                    best, best_cost = paths, cost
                if not anytime or best_cost <= lower + 1e-9:
                    break
                order = [int(a) for a in rng.permutation(problem.n)]
            else:
                rest = [a for a in range(problem.n) if a != failed]
                order = [failed] + [rest[int(i)] for i in rng.permutation(len(rest))]
            res = Reservations()  # paths of this order are not re-used by the next
    except TimeLimitReached:
        pass
    stats.runtime_s = time.perf_counter() - t0
    if best is None:
        status = "time_limit" if time.perf_counter() > problem.deadline else "order_limit"
        return CCBSResult(status, None, None, stats, lower, "pp")
    return CCBSResult("solved", paths_to_plan(problem, best), best, stats, lower, "pp")
