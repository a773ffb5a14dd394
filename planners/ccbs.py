"""CCBS: conflict-based search in continuous time (Andreychuk et al., AIJ 2022).

The high level searches a tree of constraint sets; each node holds one path per agent,
found by SIPP (:mod:`planners.sipp`) under that agent's constraints. The first conflict of
each pair of paths is found in closed form (:mod:`planners.geometry`); a node without
conflicts is an optimal solution (sum of costs = sum of arrival times).

Enhancements, each switchable in :class:`CCBSConfig`:

* ``use_cardinal``: classify every new conflict by re-planning both agents with its
  constraint: cardinal (both costs rise), semi-cardinal (one rises), non-cardinal; split
  on a cardinal conflict first (largest cost rise, then latest), then semi-cardinal, then
  the latest conflict, as the reference does.
* ``use_disjoint_splitting``: one child forbids agent i's move over the interval, the
  other forces it (a positive constraint / landmark) and forbids agent j's action.
* ``hlh_type``: 0 none; 1 the LP bound (minimise sum x_a subject to x_a + x_b >= delta_ab
  over the node's cardinal conflicts); 2 greedy matching of disjoint cardinal conflicts.
* ``branching``: how a conflict between a wait (agent i at vertex u over [s, e)) and a
  move (agent j, started at t, within reach of u during [cs, ce)) is split:

  - ``"stay"`` (default): j keeps the reference's constraint (no start in [t, t'), t'
    the last start that still hits i's wait as it is); i gets a *stay constraint*: no
    visit to u that arrives before ce and is still there at e. If i is parked at its
    goal (e = inf), its final arrival must come at ce or later. Any plan breaking both
    has i at u from before j has passed until j, started in [t, t'), comes by: a
    collision. So every solution keeps one child (sound and complete), and j's side
    prunes as much as the reference's rule, which is what makes this fast.
  - ``"delta"``: delta-BR (Combrink, Roselli, Fabian, 2025): i may not be at u during
    [cs + delta, ce) and j may not start during [t, t + delta), with
    delta = min(gamma (ce - cs), e - cs); sound, but j advances by at most delta per
    split, so a long wait costs many splits. A parked waiter is split as in "stay"
    (final arrival at cs or later / the move forbidden from t on).
  - ``"reference"``: the reference implementation's rule (each action's unsafe interval
    against the other at its own time, waits treated as fixed-length actions), which can
    prune optimal solutions.

Move-move conflicts use the exact unsafe interval in every mode: for two fixed-length
motions the set of colliding start-time offsets is one interval, so forbidding each
agent's start over its own unsafe interval loses no solution.
"""

from __future__ import annotations

import gc
import heapq
import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from planners.geometry import (
    C_A1,
    C_A2,
    C_I1,
    C_I2,
    C_KIND,
    C_OVER,
    EPS,
    INF,
    N_CONFLICT_FIELDS,
    Shape,
    child_conflicts,
    choose_conflict,
    conflict_geometry,
    first_conflict,
    greedy_cardinal_bound,
    pair_extent,
    path_box,
)
from planners.graph import Graph, Grid, Roadmap, build_graph
from planners.jitcache import njit
from planners.plan import Plan
from planners.sipp import (
    _NO_CONSTRAINTS,
    Constraint,
    Distances,
    Path,
    Workspace,
    sipp,
)


class TimeLimitReached(Exception):
    """Raised between low-level searches when the search's deadline has passed."""


@dataclass(frozen=True)
class CCBSConfig:
    """Search options; every limit has a default and ``None`` where it can be off."""

    use_cardinal: bool = True
    use_disjoint_splitting: bool = True
    hlh_type: int = 2
    branching: Literal["stay", "delta", "reference"] = "stay"
    #: delta-BR's gamma in (0, 1): the share of the collision window given to the mover;
    #: 0.9 expands 1.7x fewer nodes than 0.5 on roadmap-sparse (n = 15) and the same
    #: on grids, with the same (optimal) costs
    gamma: float = 0.9
    #: wall-clock limit (s) for the whole search, checked inside the low level too
    time_limit: float = 30.0
    #: optional limit on high-level expansions
    node_limit: int | None = None

    def __post_init__(self) -> None:
        if self.hlh_type not in (0, 1, 2):
            raise ValueError(f"CCBSConfig.hlh_type must be 0, 1 or 2, got {self.hlh_type!r}")
        if self.branching not in ("stay", "delta", "reference"):
            raise ValueError(
                "CCBSConfig.branching must be 'stay', 'delta' or 'reference', "
                f"got {self.branching!r}"
            )
        if not 0.0 < self.gamma < 1.0:
            raise ValueError(f"CCBSConfig.gamma must be in (0, 1), got {self.gamma!r}")
        if not self.time_limit > 0.0:
            raise ValueError(f"CCBSConfig.time_limit must be > 0 s, got {self.time_limit!r}")
        if self.node_limit is not None and self.node_limit < 1:
            raise ValueError(f"CCBSConfig.node_limit must be >= 1, got {self.node_limit!r}")


@dataclass
class SearchStats:
    """CCBS search counters: high-level nodes expanded and generated, low-level (SIPP) searches and
    their expansions, conflicts split as cardinal or semi-cardinal, and the runtime (s)."""

    hl_expanded: int = 0
    hl_generated: int = 0
    ll_searches: int = 0
    ll_expanded: int = 0
    cardinal_solved: int = 0
    semicardinal_solved: int = 0
    runtime_s: float = 0.0


@dataclass
class CCBSResult:
    """``status``: 'solved', 'time_limit', 'node_limit' or 'infeasible' (no plan exists)."""

    status: str
    plan: Plan | None
    paths: list[Path] | None
    stats: SearchStats

    @property
    def solved(self) -> bool:
        """True when the search found a conflict-free plan."""
        return self.status == "solved"

    @property
    def sum_of_costs(self) -> float:
        """Sum of the agents' arrival times at their goals (s); NaN without paths."""
        return float(sum(p.cost for p in self.paths)) if self.paths else math.nan

    @property
    def makespan(self) -> float:
        """Latest arrival time at a goal over the agents (s); NaN without paths."""
        return float(max(p.cost for p in self.paths)) if self.paths else math.nan


@dataclass(slots=True)
class _ConflictInfo:
    """What a conflict between two given paths needs more than once: the negative
    constraints of each side (constraint arrays) and the paths found while classifying
    it: (side, id of the agent's constraint array then) -> (that array, it with the
    side's constraints added, path); the same two paths can meet in nodes that constrain
    the agents differently."""

    neg: tuple[np.ndarray, np.ndarray]
    cache: dict = field(default_factory=dict)


@dataclass
class _Node:
    paths: list[Path]
    #: per agent, its path's id in the search's path arena
    pids: np.ndarray
    cost: float
    #: per agent, all constraints on it at this node as a constraint array (what SIPP
    #: reads; shared with the parent where unchanged, so its identity marks a change)
    arrs: list[np.ndarray]
    #: the first conflict of every colliding pair, one row each (columns C_A1 .. C_OVER)
    table: np.ndarray
    h: float = 0.0
    n_cons: int = 0
    #: rows from here on are new conflicts not yet classified (cardinal mode classifies
    #: them when the node is first popped, so nodes never reached cost no re-planning)
    n_settled: int = 0


class _PathArena:
    """Every path the search has put in a node, packed into growing arrays, so that the
    conflict kernel reads any node's paths by id without stacking them again."""

    def __init__(self, capacity: int = 1 << 14, paths: int = 1 << 10) -> None:
        self.pos = np.empty((capacity, 3))
        self.times = np.empty(capacity)
        self.offs = np.empty(paths, dtype=np.int64)
        self.lens = np.empty(paths, dtype=np.int64)
        self.boxes = np.empty((paths, 6))
        self.size = 0
        self.count = 0

    def add(self, path: Path) -> int:
        """The path's id (added on first use)."""
        if path.pid >= 0:
            return path.pid
        k = len(path.times)
        if self.size + k > len(self.times):
            cap = max(2 * len(self.times), self.size + k)
            self.pos = np.concatenate((self.pos[: self.size], np.empty((cap - self.size, 3))))
            self.times = np.concatenate((self.times[: self.size], np.empty(cap - self.size)))
        if self.count == len(self.offs):
            self.offs = np.concatenate((self.offs, np.empty_like(self.offs)))
            self.lens = np.concatenate((self.lens, np.empty_like(self.lens)))
            self.boxes = np.concatenate((self.boxes, np.empty_like(self.boxes)))
        pid = self.count
        self.pos[self.size : self.size + k] = path.pos
        self.times[self.size : self.size + k] = path.times
        self.offs[pid] = self.size
        self.lens[pid] = k
        path_box(self.pos, self.size, k, self.boxes[pid])
        self.size += k
        self.count += 1
        path.pid = pid
        return pid


class _Problem:
    def __init__(self, graphs, starts, goals, shapes, speeds, names):
        self.graphs: list[Graph] = graphs
        self.dists: list[Distances] = []
        self.workspaces: list[Workspace] = []
        cache: dict[int, tuple[Distances, Workspace]] = {}
        for g in graphs:
            if id(g) not in cache:
                cache[id(g)] = (Distances(g), Workspace(g))
            self.dists.append(cache[id(g)][0])
            self.workspaces.append(cache[id(g)][1])
        self.starts = starts
        self.goals = goals
        self.shapes = shapes
        self.speeds = speeds
        self.names = names
        self.n = len(starts)
        self.extent = [[pair_extent(a, b) for b in shapes] for a in shapes]
        ext = np.array(self.extent, dtype=float).reshape(self.n, self.n, 2)
        #: per pair: horizontal and vertical collision extents, as arrays for the kernels
        self.extent_r = np.ascontiguousarray(ext[:, :, 0])
        self.extent_h = np.ascontiguousarray(ext[:, :, 1])


#: branching rules as the constraint kernel's codes
_BRANCHING_CODE = {"stay": 0, "delta": 1, "reference": 2}


@njit(cache=True)
def _move_index(indptr, targets, u, v):
    """CSR index of the move u -> v (targets sorted per vertex), -1 if there is none.

    The same search as planners.sipp's ``_find_edge``, written again on purpose: numba's
    on-disk cache only notices changes to the file a kernel is defined in, so a cached
    kernel that called into sipp.py would keep running a stale copy of it."""
    lo, hi = indptr[u], indptr[u + 1]
    while lo < hi:
        mid = (lo + hi) // 2
        if targets[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo if lo < indptr[u + 1] and targets[lo] == v else -1


@njit(cache=True)
def _put(out, r, agent, u, v, t1, t2, positive, e, stay):
    """Write row r of a constraint array (fields in Constraint's order)."""
    out[r, 0] = agent
    out[r, 1] = u
    out[r, 2] = v
    out[r, 3] = t1
    out[r, 4] = t2
    out[r, 5] = positive
    out[r, 6] = e
    out[r, 7] = stay


@njit(cache=True)
def _one(agent, u, v, t1, t2, positive, e, stay):
    """A constraint array of one row."""
    out = np.empty((1, 8))
    _put(out, 0, agent, u, v, t1, t2, positive, e, stay)
    return out


@njit(cache=True)
def _side_rows(me, vm, tm, i_me, vo, to, i_other, end_me, cs, ce, mode, gamma, indptr, targets):
    """Constraint rows (one per row, fields in Constraint's order) for agent ``me``'s side
    of a conflict between its action i_me and the other agent's action i_other; see
    :class:`CCBSConfig` for the rules."""
    km, ko = vm.shape[0], vo.shape[0]
    s_me = tm[i_me]
    u = vm[i_me]
    v = vm[min(i_me + 1, km - 1)]
    me_waits = u == v
    ot_waits = vo[i_other] == vo[min(i_other + 1, ko - 1)]
    e = -1 if me_waits else _move_index(indptr, targets, u, v)
    if mode == 2 or me_waits == ot_waits:
        return _one(me, u, v, s_me, end_me, 0.0, e, 0.0)
    if me_waits:
        w_start, w_end = s_me, (INF if i_me == km - 1 else tm[i_me + 1])
    else:
        w_start, w_end = to[i_other], (INF if i_other == ko - 1 else to[i_other + 1])
    if mode == 0:
        # the mover keeps the reference's constraint (no start while it would still hit the
        # wait as it is); the waiter may not arrive before the mover has passed and still be
        # there when its wait now ends (for a parked waiter: its final arrival comes after
        # the mover has passed). Every plan breaking both collides.
        if me_waits:
            return _one(me, u, u, ce, w_end, 0.0, -1.0, 1.0)
        return _one(me, u, v, s_me, end_me, 0.0, e, 0.0)
    if w_end == INF and w_start <= cs - EPS:
        # the waiter is parked at its goal since before the mover comes by: either it stays
        # parked from cs on (then the move collides for every later start: forbid it from
        # now on) or its final arrival is at cs or later
        if me_waits:
            return _one(me, u, u, cs, INF, 1.0, -1.0, 0.0)
        return _one(me, u, v, s_me, INF, 0.0, e, 0.0)
    delta = min(gamma * (ce - cs), w_end - cs)
    if not me_waits:
        return _one(me, u, v, s_me, s_me + delta, 0.0, e, 0.0)
    a, b = indptr[u], indptr[u + 1]
    out = np.empty((1 + b - a, 8))
    _put(out, 0, me, u, u, cs + delta, ce, 0.0, -1.0, 0.0)
    for k in range(a, b):
        _put(out, 1 + k - a, me, u, targets[k], cs + delta, ce, 0.0, k, 0.0)
    return out


@njit(cache=True)
def negative_rows(a1, v1, t1, i1, a2, v2, t2, i2, geo, mode, gamma, ip1, tg1, ip2, tg2):
    """Both sides' negative constraints of a conflict of agents a1 < a2 at actions i1, i2
    (paths as vertices and times); ``geo`` is the pair's conflict_geometry."""
    end1, end2, cs, ce = geo
    if math.isnan(end1) or math.isnan(end2):
        raise AssertionError("a conflict between actions that do not collide")
    rows1 = _side_rows(a1, v1, t1, i1, v2, t2, i2, end1, cs, ce, mode, gamma, ip1, tg1)
    rows2 = _side_rows(a2, v2, t2, i2, v1, t1, i1, end2, cs, ce, mode, gamma, ip2, tg2)
    return rows1, rows2


class CCBS:
    """One CCBS search; use :func:`ccbs` unless you need the object."""

    def __init__(self, problem: _Problem, config: CCBSConfig) -> None:
        self.p = problem
        self.cfg = config
        self.stats = SearchStats()
        self.deadline = INF
        self.arena = _PathArena()
        #: per pair of path ids (lower agent first) with a conflict: its _ConflictInfo
        self.info: dict[tuple[int, int], _ConflictInfo] = {}
        self.branching = _BRANCHING_CODE[config.branching]

    # ------------------------------------------------------------- low level
    def _plan(self, agent: int, constraints: np.ndarray) -> Path:
        if time.perf_counter() > self.deadline:
            raise TimeLimitReached
        p = self.p
        path = sipp(
            p.graphs[agent],
            p.dists[agent],
            p.starts[agent],
            p.goals[agent],
            constraints,
            p.speeds[agent],
            p.workspaces[agent],
        )
        self.stats.ll_searches += 1
        self.stats.ll_expanded += path.expanded
        path.pos = self.p.graphs[agent].coords[path.vertices]
        return path

    # ------------------------------------------------------------- conflicts
    def _root_table(self, paths: list[Path]) -> np.ndarray:
        rows = []
        for a, b in itertools.combinations(range(self.p.n), 2):
            R, H = self.p.extent[a][b]
            pa, pb = paths[a], paths[b]
            ia, ib = first_conflict(pa.pos, pa.times, pb.pos, pb.times, R, H)
            if ia >= 0:
                t = min(float(pa.times[ia]), float(pb.times[ib]))
                kind = -1 if self.cfg.use_cardinal else 0
                rows.append((a, b, ia, ib, t, kind, 0.0))
        return np.array(rows, dtype=float).reshape(-1, N_CONFLICT_FIELDS)

    def _info(self, node: _Node, row: np.ndarray) -> _ConflictInfo:
        """The conflict's negative constraints (computed once per pair of paths)."""
        a1, a2, i1, i2 = int(row[C_A1]), int(row[C_A2]), int(row[C_I1]), int(row[C_I2])
        key = (int(node.pids[a1]), int(node.pids[a2]))
        info = self.info.get(key)
        if info is None:
            pa, pb = node.paths[a1], node.paths[a2]
            R, H = self.p.extent[a1][a2]
            g1, g2 = self.p.graphs[a1], self.p.graphs[a2]
            neg = negative_rows(
                a1, pa.vertices, pa.times, i1, a2, pb.vertices, pb.times, i2,
                conflict_geometry(pa.pos, pa.times, i1, pb.pos, pb.times, i2, R, H),
                self.branching, self.cfg.gamma, g1.indptr, g1.targets, g2.indptr, g2.targets,
            )  # fmt: skip
            info = _ConflictInfo(neg)
            self.info[key] = info
        return info

    def _classify(self, node: _Node, r: int) -> bool:
        """Set row r's kind and cost rise in the context of ``node``; False when neither
        side can be re-planned (the node has no solution)."""
        row = node.table[r]
        paths = node.paths
        info = self._info(node, row)
        costs = []
        for side in (0, 1):
            agent = int(row[C_A1 + side])
            base = node.arrs[agent]
            arr = np.concatenate((base, info.neg[side]))
            path = self._plan(agent, arr)
            info.cache[side, id(base)] = (base, arr, path)
            costs.append(path.cost - paths[agent].cost)
        d1, d2 = costs
        if math.isinf(d1) and math.isinf(d2):
            return False
        kind, over = 0, 0.0
        if math.isinf(d1) or math.isinf(d2):
            kind, over = 2, (d2 if math.isinf(d1) else d1)
        elif d1 > EPS and d2 > EPS:
            kind, over = 2, min(d1, d2)
        elif d1 > EPS or d2 > EPS:
            kind = 1
        row[C_KIND] = kind
        row[C_OVER] = over
        return True

    def _heuristic(self, table: np.ndarray) -> float:
        if self.cfg.hlh_type == 0 or len(table) == 0:
            return 0.0
        if self.cfg.hlh_type == 2:
            return greedy_cardinal_bound(table, self.p.n)
        card = table[(table[:, C_KIND] == 2) & (table[:, C_OVER] > 0.0)]
        if len(card) == 0:
            return 0.0
        from scipy.optimize import linprog

        pairs = card[:, [C_A1, C_A2]].astype(np.int64)
        agents, cols = np.unique(pairs, return_inverse=True)
        cols = cols.reshape(pairs.shape)
        a_ub = np.zeros((len(card), len(agents)))
        rows = np.arange(len(card))
        a_ub[rows, cols[:, 0]] = -1.0
        a_ub[rows, cols[:, 1]] = -1.0
        res = linprog(np.ones(len(agents)), A_ub=a_ub, b_ub=-card[:, C_OVER], bounds=(0, None))
        return float(res.fun) * (1.0 - 1e-9) if res.success else 0.0

    def _settle(self, node: _Node) -> bool:
        """Classify the node's pending conflicts and set its heuristic; False when some
        conflict has no re-plan on either side (no solution below the node)."""
        for r in range(node.n_settled, len(node.table)):
            if not self._classify(node, r):
                return False
        node.n_settled = len(node.table)
        # both bounds hold (each matches disjoint cardinal conflicts): keep the larger
        node.h = max(node.h, self._heuristic(node.table))
        return True

    # ------------------------------------------------------------ high level
    def solve(self) -> CCBSResult:
        """Run the search within ``time_limit`` (s) and ``node_limit``; the result carries the
        status, the plan and the stats."""
        t0 = time.perf_counter()
        self.deadline = t0 + self.cfg.time_limit
        # the search makes no reference cycles (nodes, paths and arrays form a tree), so
        # reference counting frees everything; the cyclic collector would only rescan
        # the ever larger set of live nodes (5-10% of the time on long searches)
        collecting = gc.isenabled()
        gc.disable()
        try:
            return self._solve(t0)
        except TimeLimitReached:
            self.stats.runtime_s = time.perf_counter() - t0
            return CCBSResult("time_limit", None, None, self.stats)
        finally:
            if collecting:
                gc.enable()

    def _solve(self, t0: float) -> CCBSResult:
        p = self.p
        paths = []
        for a in range(p.n):
            path = self._plan(a, _NO_CONSTRAINTS)
            if math.isinf(path.cost):
                self.stats.runtime_s = time.perf_counter() - t0
                return CCBSResult("infeasible", None, None, self.stats)
            paths.append(path)
        pids = np.array([self.arena.add(x) for x in paths], dtype=np.int64)
        root = _Node(
            paths,
            pids,
            float(sum(x.cost for x in paths)),
            [_NO_CONSTRAINTS] * p.n,
            self._root_table(paths),
        )
        if not self.cfg.use_cardinal:
            root.n_settled = len(root.table)
        if not self._settle(root):
            self.stats.runtime_s = time.perf_counter() - t0
            return CCBSResult("infeasible", None, None, self.stats)
        counter = itertools.count()
        open_heap: list = []

        def push(node: _Node, new: bool = True) -> None:
            heapq.heappush(
                open_heap,
                (node.cost + node.h, len(node.table), -node.n_cons, -next(counter), node),
            )
            self.stats.hl_generated += new

        push(root)
        while open_heap:
            if time.perf_counter() > self.deadline:
                self.stats.runtime_s = time.perf_counter() - t0
                return CCBSResult("time_limit", None, None, self.stats)
            if self.cfg.node_limit is not None and self.stats.hl_expanded >= self.cfg.node_limit:
                self.stats.runtime_s = time.perf_counter() - t0
                return CCBSResult("node_limit", None, None, self.stats)
            f, *_, node = heapq.heappop(open_heap)
            if node.n_settled < len(node.table):
                if not self._settle(node):
                    continue
                if node.cost + node.h > f:
                    push(node, False)  # its heuristic rose: back in line
                    continue
            if len(node.table) == 0:
                self.stats.runtime_s = time.perf_counter() - t0
                plan = self._to_plan(node.paths)
                return CCBSResult("solved", plan, node.paths, self.stats)
            self.stats.hl_expanded += 1
            r = choose_conflict(node.table)
            kind = node.table[r, C_KIND]
            if kind == 2:
                self.stats.cardinal_solved += 1
            elif kind == 1:
                self.stats.semicardinal_solved += 1
            for child in self._children(node, r):
                push(child)
        self.stats.runtime_s = time.perf_counter() - t0
        return CCBSResult("infeasible", None, None, self.stats)

    def _children(self, node: _Node, r: int) -> list[_Node]:
        paths = node.paths
        row = node.table[r]
        info = self._info(node, row)
        neg = info.neg
        agents = (int(row[C_A1]), int(row[C_A2]))
        acts = (int(row[C_I1]), int(row[C_I2]))
        positives: list[np.ndarray | None] = [None, None]
        if self.cfg.use_disjoint_splitting:
            n_pos = [int(np.count_nonzero(node.arrs[a][:, _POSITIVE])) for a in agents]
            moves = [
                paths[a].vertices[i] != paths[a].vertices[min(i + 1, len(paths[a].vertices) - 1)]
                for a, i in zip(agents, acts)
            ]
            # the other side gets the first negative constraint made positive
            if moves[0] and n_pos[1] > n_pos[0]:
                positives[1] = _as_positive(neg[0][0])
            elif moves[1]:
                positives[0] = _as_positive(neg[1][0])
            elif moves[0]:
                positives[1] = _as_positive(neg[0][0])
        fresh_kind = -1 if self.cfg.use_cardinal else 0
        arena = self.arena
        children = []
        for side in (0, 1):
            agent = agents[side]
            base = node.arrs[agent]
            cached = info.cache.get((side, id(base)))
            if cached is not None and cached[0] is base:
                _, arr, path = cached  # re-planned while classifying the conflict here
            else:
                arr = np.concatenate((base, neg[side]))
                path = self._plan(agent, arr)
            if math.isinf(path.cost):
                continue
            arrs = list(node.arrs)
            arrs[agent] = arr
            n_new = len(neg[side])
            positive = positives[side]
            if positive is not None:
                pa = int(positive[0])
                if not _satisfies(paths[pa], positive):
                    continue
                merged = _add_landmark(arrs[pa], positive)
                n_new += len(merged) - len(arrs[pa])
                arrs[pa] = merged
            new_paths = list(paths)
            new_paths[agent] = path
            pids = node.pids.copy()
            pids[agent] = arena.add(path)
            table, n_kept = child_conflicts(
                node.table,
                agent,
                node.pids[agent],
                pids[agent],
                pids,
                arena.pos,
                arena.times,
                arena.offs,
                arena.lens,
                arena.boxes,
                self.p.extent_r[agent],
                self.p.extent_h[agent],
                fresh_kind,
            )
            child = _Node(
                new_paths,
                pids,
                node.cost - paths[agent].cost + path.cost,
                arrs,
                table,
                0.0,
                node.n_cons + n_new,
                len(table) if fresh_kind == 0 else n_kept,
            )
            # until its new conflicts are classified, the parent's bound holds for the
            # child: its cost, plus the heuristic of the conflicts it inherits (the
            # conflicts are the inherited ones followed by the pending new ones)
            child.h = self._heuristic(table[:n_kept])
            children.append(child)
        return children

    def _to_plan(self, paths: list[Path]) -> Plan:
        wps = []
        for path in paths:
            wps.append(np.column_stack([path.times, path.pos]))
        return Plan(tuple(self.p.names), tuple(wps), tuple(self.p.shapes))


#: columns of a constraint array (the fields of planners.sipp.Constraint, in order)
_U, _V, _T1, _T2, _POSITIVE = (
    Constraint._fields.index(f) for f in ("u", "v", "t1", "t2", "positive")
)


def _as_positive(row: np.ndarray) -> np.ndarray:
    """A constraint row made positive (the agent must make that move)."""
    out = row.copy()
    out[_POSITIVE] = 1.0
    return out


def _add_landmark(arr: np.ndarray, new: np.ndarray) -> np.ndarray:
    """An agent's constraint array with the positive row ``new`` added where that keeps
    its landmarks exact for SIPP, which meets them one after another in window order
    (``arr`` itself when ``new`` is left out or implied).

    Each positive constraint only asks for *some* start of its move inside its window, so
    two positives on the same move with nested windows are met by one move: the outer one
    is implied by the inner and dropped. Two positives whose windows overlap otherwise
    could be met in either order, or by one move, which the ordered search does not see;
    then ``new`` is left out. Leaving out a disjoint-splitting positive keeps the split
    sound (the child only loses pruning), so the search stays optimal."""
    t1, t2 = new[_T1], new[_T2]
    overlapping = np.flatnonzero(
        (arr[:, _POSITIVE] != 0.0)
        & (arr[:, _U] != arr[:, _V])
        & (np.maximum(arr[:, _T1], t1) <= np.minimum(arr[:, _T2], t2) + EPS)
    )
    if len(overlapping) == 0:
        return np.concatenate((arr, new[None]))
    if len(overlapping) == 1:
        i = int(overlapping[0])
        old = arr[i]
        if old[_U] == new[_U] and old[_V] == new[_V]:
            if t1 - EPS <= old[_T1] and old[_T2] <= t2 + EPS:
                return arr  # old is inside new: new adds nothing
            if old[_T1] - EPS <= t1 and t2 <= old[_T2] + EPS:
                # new is inside old: old is implied
                return np.concatenate((arr[:i], arr[i + 1 :], new[None]))
    return arr


def _satisfies(path: Path, positive: np.ndarray) -> bool:
    """Whether the path starts the positive constraint's move inside its window."""
    v, t = path.vertices, path.times
    # waits are explicit nodes, so a move departs at its node's time
    dep = t[:-1][(v[:-1] == positive[_U]) & (v[1:] == positive[_V])]
    return bool(np.any((positive[_T1] - EPS <= dep) & (dep < positive[_T2])))


def ccbs(
    world: Grid | Roadmap | Graph,
    starts: Sequence,
    goals: Sequence,
    *,
    shapes: Shape | Sequence[Shape] | None = None,
    speed: float | Sequence[float] = 1.0,
    connectedness: int = 2,
    config: CCBSConfig | None = None,
    agents: Sequence[str] | None = None,
) -> CCBSResult:
    """Plan collision-free, sum-of-costs optimal paths for all agents.

    ``starts``/``goals``: grid cell indices (tuples) for a Grid, vertex ids for a Roadmap
    or Graph. ``shapes``: one Shape for all or one per agent (default: the reference's disk
    of radius sqrt(2)/4 cells). ``speed`` in coordinate units per second, one or per agent.
    Raises ValueError for bad input (the message names the agent and what is wrong)."""
    config = config or CCBSConfig()
    n = len(starts)
    if len(goals) != n:
        raise ValueError(f"ccbs: {n} starts but {len(goals)} goals")
    names = list(agents) if agents is not None else [f"agent_{i}" for i in range(n)]
    if len(names) != n:
        raise ValueError(f"ccbs: {n} agents but {len(names)} names")
    cell = world.cell_size if isinstance(world, Grid) else 1.0
    if shapes is None:
        shape_list = [Shape(math.sqrt(2.0) / 4.0 * cell)] * n
    elif isinstance(shapes, Shape):
        shape_list = [shapes] * n
    else:
        shape_list = list(shapes)
        if len(shape_list) != n:
            raise ValueError(f"ccbs: {n} agents but {len(shape_list)} shapes")
    speeds = [float(speed)] * n if np.ndim(speed) == 0 else [float(s) for s in speed]
    if len(speeds) != n:
        raise ValueError(f"ccbs: {n} agents but {len(speeds)} speeds")
    for name, s in zip(names, speeds):
        if not (s > 0.0 and math.isfinite(s)):
            raise ValueError(f"ccbs: agent {name}: speed must be > 0, got {s}")
    graphs: list[Graph] = []
    cache: dict[Shape, Graph] = {}
    for shp in shape_list:
        if isinstance(world, Graph):
            graphs.append(world)
        elif isinstance(world, Roadmap):
            g = cache.get(Shape(1.0)) or build_graph(world)
            cache[Shape(1.0)] = g
            graphs.append(g)
        else:
            if shp not in cache:
                cache[shp] = build_graph(world, connectedness, shp)
            graphs.append(cache[shp])
    start_ids = [_vertex(world, s, names[i], "start") for i, s in enumerate(starts)]
    goal_ids = [_vertex(world, g, names[i], "goal") for i, g in enumerate(goals)]
    problem = _Problem(graphs, start_ids, goal_ids, shape_list, speeds, names)
    _check_endpoints(problem)
    warm_up()
    return CCBS(problem, config).solve()


_COMPILED = False


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel the search calls, once per
    process, so that compilation never counts against a search's time limit."""
    global _COMPILED
    if _COMPILED:
        return
    _COMPILED = True
    grid = Grid(np.zeros((2, 3), dtype=bool))
    # a head-on swap in a 2 x 3 grid exercises moves, waits, vertex and move constraints
    # and landmarks, in every branching mode
    for branching in ("stay", "delta", "reference"):
        ccbs(grid, [(0, 0), (0, 2)], [(0, 2), (0, 0)], config=CCBSConfig(branching=branching))


def _vertex(world, spec, name: str, what: str) -> int:
    if isinstance(world, Grid):
        idx = tuple(int(v) for v in spec)
        if not world.contains(idx):
            raise ValueError(f"ccbs: agent {name}: {what} {idx} is off the grid {world.shape}")
        if world.occupied[idx]:
            raise ValueError(f"ccbs: agent {name}: {what} {idx} is on an obstacle")
        return world.vertex_id(idx)
    vid = int(spec)
    n = len(world.coords)
    if not 0 <= vid < n:
        raise ValueError(f"ccbs: agent {name}: {what} vertex {vid} does not exist (0..{n - 1})")
    return vid


def _check_endpoints(problem: _Problem) -> None:
    names = problem.names
    for kind, ids in (("start", problem.starts), ("goal", problem.goals)):
        seen: dict[int, str] = {}
        for name, v in zip(names, ids):
            if v in seen:
                raise ValueError(f"ccbs: agents {seen[v]} and {name} share the {kind} vertex {v}")
            seen[v] = name
    for i in range(problem.n):
        if not math.isfinite(problem.dists[i].to(problem.goals[i])[problem.starts[i]]):
            raise ValueError(
                f"ccbs: agent {names[i]}: the goal is unreachable from the start "
                f"(no sequence of valid moves connects them)"
            )
