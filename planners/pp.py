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

import numpy as np

from planners.constraints import N_FIELDS, NO_CONSTRAINTS
from planners.geometry import INF, offset_interval, static_window
from planners.graph import Graph
from planners.jitcache import njit
from planners.problem import Problem, TimeLimitReached
from planners.sipp import Path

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
            out = path_reservations(
                path.pos, path.times, graph.coords, graph.indptr, graph.targets,
                graph.lengths, 1.0 / speed, R, H, reach, bins.lo, bins.nx, bins.ny,
                bins.ptr, bins.order,
            )  # fmt: skip
            self._rows[key] = out
        return out


@njit(cache=True)
def path_reservations(pos, times, coords, indptr, targets, lengths, inv_speed, R, H, reach,
                      lo, nx, ny, bin_ptr, bin_vert):  # fmt: skip
    """Vertex and move constraints (rows in Constraint's field order, agent -1) that keep
    an agent clear of the path (node positions ``pos`` (K, 3), times (K,), parked at its
    last node forever). Vertices are looked up in bins of side ``reach`` (the collision
    radius plus the longest move) starting at ``lo`` (2,), ``nx`` by ``ny``."""
    k = times.shape[0]
    cap = 256
    out = np.empty((cap, 8))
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
                        grown = np.empty((cap, 8))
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
                        a_lo, a_hi = offset_interval(cu, coords[w], c, b0, b1, d, R, H)
                        if not math.isnan(a_lo):
                            _row(out, n, u, w, s + a_lo, s + a_hi, e)
                            n += 1
    return out[:n].copy()


@njit(cache=True)
def _row(out, r, u, v, t1, t2, e):
    out[r, 0] = -1.0
    out[r, 1] = u
    out[r, 2] = v
    out[r, 3] = t1
    out[r, 4] = t2
    out[r, 5] = 0.0
    out[r, 6] = e
    out[r, 7] = 0.0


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


def plan_in_order(problem: Problem, order, res: Reservations, stats) -> tuple[list | None, int]:
    """Plan the agents one by one in ``order``; (paths by agent, -1) or (None, the agent
    that found no path)."""
    paths: list[Path | None] = [None] * problem.n
    done: list[tuple[int, int, Path]] = []
    for agent in order:
        path = plan_agent(problem, agent, avoiding(problem, res, agent, done))
        stats.ll_searches += 1
        stats.ll_expanded += path.expanded
        if not math.isfinite(path.cost):
            return None, agent
        paths[agent] = path
        done.append((agent, agent, path))
    return paths, -1


def search(problem: Problem, config, *, anytime: bool = False, seed: int = 0):
    """Prioritized planning on a built problem within ``config.time_limit`` and the
    problem's deadline; returns a :class:`planners.ccbs.CCBSResult` (status 'solved' with
    a plan, 'time_limit', or 'order_limit' when none of :data:`MAX_ORDERS` orders worked:
    prioritized planning is incomplete, so that does not prove the task infeasible)."""
    from planners.ccbs import CCBSResult, SearchStats, paths_to_plan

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
    try:
        while tries < MAX_ORDERS or (anytime and best is not None):
            tries += 1
            stats.hl_expanded += 1
            paths, failed = plan_in_order(problem, order, res, stats)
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
