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

Every SIPP call of the search (the root's paths, agent after agent, and every re-plan)
breaks ties between optimal paths toward meeting fewer of the node's other paths
(:class:`planners.sipp.Avoid`): costs stay optimal, and on the reference benchmark the
search expands about half as many high-level nodes (geometric mean over rows).
"""

from __future__ import annotations

import gc
import heapq
import itertools
import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from planners.conflicts import (
    C_A1,
    C_A2,
    C_KIND,
    C_OVER,
    ConflictKind,
    child_conflicts,
    choose_conflict,
    greedy_cardinal_bound,
    root_conflicts,
)
from planners.constraints import (
    NO_CONSTRAINTS,
    Branching,
    add_landmark,
    as_positive,
    departs_within,
    n_positive,
    negative_rows,
)
from planners.geometry import (
    EPS,
    INF,
    Shape,
    path_box,
)
from planners.graph import Graph, Grid, Roadmap
from planners.jitcache import njit
from planners.plan import Plan
from planners.problem import Problem, TimeLimitReached, build_problem
from planners.sipp import Path

#: the conflict kinds as plain ints (comparing a table's floats with an IntEnum member
#: takes microseconds, which the high level would pay on every node)
_UNCLASSIFIED = int(ConflictKind.UNCLASSIFIED)
_NON_CARDINAL = int(ConflictKind.NON_CARDINAL)
_SEMI_CARDINAL = int(ConflictKind.SEMI_CARDINAL)
_CARDINAL = int(ConflictKind.CARDINAL)


class Heuristic(IntEnum):
    """The high-level heuristic (the reference's ``hlh_type`` codes)."""

    #: no heuristic: OPEN is ordered by cost
    NONE = 0
    #: the LP bound: minimise sum x_a subject to x_a + x_b >= delta_ab over cardinal conflicts
    LP = 1
    #: greedy matching of disjoint cardinal conflicts by their cost rise
    GREEDY_MATCHING = 2


@dataclass(frozen=True)
class CCBSConfig:
    """Search options; every limit has a default and ``None`` where it can be off.

    ``hlh_type`` takes a :class:`Heuristic` or its code (0, 1, 2), ``branching`` a
    :class:`~planners.constraints.Branching` or its name ("stay", "delta", "reference");
    both are stored as the enum."""

    use_cardinal: bool = True
    use_disjoint_splitting: bool = True
    hlh_type: Heuristic = Heuristic.GREEDY_MATCHING
    branching: Branching = Branching.STAY
    #: delta-BR's gamma in (0, 1): the share of the collision window given to the mover;
    #: 0.9 expands 1.7x fewer nodes than 0.5 on roadmap-sparse (n = 15) and the same
    #: on grids, with the same (optimal) costs
    gamma: float = 0.9
    #: wall-clock limit (s) for the whole search, checked inside the low level too
    time_limit: float = 30.0
    #: optional limit on high-level expansions
    node_limit: int | None = None

    def __post_init__(self) -> None:
        h = self.hlh_type
        if isinstance(h, bool) or not isinstance(h, int) or h not in (0, 1, 2):
            raise ValueError(f"CCBSConfig.hlh_type must be 0, 1 or 2, got {h!r}")
        object.__setattr__(self, "hlh_type", Heuristic(h))
        try:
            object.__setattr__(self, "branching", Branching.parse(self.branching))
        except ValueError as err:
            raise ValueError(f"CCBSConfig.{err}") from None
        if not 0.0 < self.gamma < 1.0:
            raise ValueError(f"CCBSConfig.gamma must be in (0, 1), got {self.gamma!r}")
        if not self.time_limit > 0.0:
            raise ValueError(f"CCBSConfig.time_limit must be > 0 s, got {self.time_limit!r}")
        if self.node_limit is not None and self.node_limit < 1:
            raise ValueError(f"CCBSConfig.node_limit must be >= 1, got {self.node_limit!r}")


@dataclass
class SearchStats:
    """CCBS search counters: high-level nodes expanded and generated, low-level (SIPP) searches and
    their expansions, conflicts split as cardinal or semi-cardinal, and two clocks (s):
    ``runtime_s`` the whole call (checking the input, building the search graph and the
    distance tables, searching), ``search_s`` the search alone, after those tables exist
    (what the reference CCBS reports as its runtime: it computes its heuristic tables
    before starting its clock)."""

    hl_expanded: int = 0
    hl_generated: int = 0
    ll_searches: int = 0
    ll_expanded: int = 0
    cardinal_solved: int = 0
    semicardinal_solved: int = 0
    runtime_s: float = 0.0
    search_s: float = 0.0


@dataclass
class CCBSResult:
    """The outcome of a search (every algorithm returns one).

    ``status``: 'solved', 'time_limit', 'node_limit' or 'infeasible' (no plan exists);
    an anytime or bounded search that stopped at its limit with a plan in hand reports
    'time_limit' and keeps the plan. ``lower_bound`` (s) is a proven lower bound on the
    optimal sum of costs (NaN when the algorithm proves none, as prioritized planning);
    ``algorithm`` names the search ('ccbs', 'eccbs', 'pp')."""

    status: str
    plan: Plan | None
    paths: list[Path] | None
    stats: SearchStats
    lower_bound: float = math.nan
    algorithm: str = "ccbs"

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

    @property
    def has_plan(self) -> bool:
        """True when the result carries a conflict-free plan (solved, or an anytime or
        bounded search's best plan when it stopped at its limit)."""
        return self.paths is not None

    @property
    def suboptimality(self) -> float:
        """Sum of costs over the lower bound (>= 1; NaN without both)."""
        if not self.paths or not self.lower_bound > 0.0:
            return math.nan
        return self.sum_of_costs / self.lower_bound


@dataclass(slots=True)
class _ConflictInfo:
    """What a conflict between two given paths needs more than once: the negative
    constraints of each side (constraint arrays) and the paths found while classifying
    it: (side, id of the agent's constraint array then) -> (that array, it with the
    side's constraints added, path); the same two paths can meet in nodes that constrain
    the agents differently."""

    neg: tuple[np.ndarray, np.ndarray]
    cache: dict = field(default_factory=dict)


@dataclass(slots=True)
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
    #: bounded-suboptimal search: the sum of the agents' lower bounds (s), and whether
    #: the node has left OPEN
    lb: float = 0.0
    closed: bool = False


class _PathArena:
    """Every path the search has put in a node, packed into growing arrays, so that the
    conflict kernel reads any node's paths by id without stacking them again."""

    def __init__(self, capacity: int = 1 << 14, paths: int = 1 << 10) -> None:
        self.pos = np.empty((capacity, 3))
        #: per row its vertex id (what SIPP's conflict-avoidance tie-break reads)
        self.verts = np.empty(capacity, dtype=np.int64)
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
        pid, row = self.slot(path)
        _arena_put(self.pos, self.verts, self.times, self.offs, self.lens, self.boxes, row, pid,
                   path.pos, path.vertices, path.times)  # fmt: skip
        return pid

    def slot(self, path: Path) -> tuple[int, int]:
        """Make room for a path not yet added and give it its id: (id, first row); the
        caller copies it in (:func:`_arena_put`) before the arena is read again."""
        k = len(path.times)
        if self.size + k > len(self.times):
            cap = max(2 * len(self.times), self.size + k)
            self.pos = np.concatenate((self.pos[: self.size], np.empty((cap - self.size, 3))))
            self.verts = np.concatenate(
                (self.verts[: self.size], np.empty(cap - self.size, dtype=np.int64))
            )
            self.times = np.concatenate((self.times[: self.size], np.empty(cap - self.size)))
        if self.count == len(self.offs):
            self.offs = np.concatenate((self.offs, np.empty_like(self.offs)))
            self.lens = np.concatenate((self.lens, np.empty_like(self.lens)))
            self.boxes = np.concatenate((self.boxes, np.empty_like(self.boxes)))
        pid, row = self.count, self.size
        self.size += k
        self.count += 1
        path.pid = pid
        return pid, row


@njit(cache=True)
def _child_table(table, agent, old, pos, verts, times, offs, lens, boxes, row, pid, p, v, t,
                 pids, R, H, fresh_kind, hlh, n_agents):  # fmt: skip
    """A child's path ``pid`` for ``agent`` (positions p, vertices v, times t) copied into
    the arena at ``row`` (row < 0: it is there already), and the child's conflict table
    from its parent's (see child_conflicts): (table, kept rows, greedy bound of the kept
    rows when ``hlh`` is 2, else 0)."""
    if row >= 0:
        _arena_put(pos, verts, times, offs, lens, boxes, row, pid, p, v, t)
    out, n_kept = child_conflicts(table, agent, old, pid, pids, pos, times, offs, lens, boxes,
                                  R, H, fresh_kind)  # fmt: skip
    h = 0.0
    if hlh == 2 and n_kept > 0:
        h = greedy_cardinal_bound(out[:n_kept], n_agents)
    return out, n_kept, h


@njit(cache=True)
def _arena_put(pos, verts, times, offs, lens, boxes, size, pid, p, v, t):
    """Copy path ``pid`` (positions p, vertices v, times t) into the arena rows from
    ``size`` on and record its offset, length and bounding box."""
    k = t.shape[0]
    for r in range(k):
        pos[size + r, 0] = p[r, 0]
        pos[size + r, 1] = p[r, 1]
        pos[size + r, 2] = p[r, 2]
        verts[size + r] = v[r]
        times[size + r] = t[r]
    offs[pid] = size
    lens[pid] = k
    path_box(pos, size, k, boxes[pid])


class CCBS:
    """One CCBS search; use :func:`ccbs` unless you need the object."""

    def __init__(self, problem: Problem, config: CCBSConfig) -> None:
        self.p = problem
        self.cfg = config
        self.stats = SearchStats()
        self.deadline = INF
        self.arena = _PathArena()
        #: per pair of path ids (lower agent first) with a conflict: its _ConflictInfo
        self.info: dict[tuple[int, int], _ConflictInfo] = {}
        self.branching = int(config.branching)
        #: the largest f popped from OPEN so far: a lower bound on the optimal sum of costs
        self.lower_bound = 0.0
        self._low_level = [problem.low_level(a) for a in range(problem.n)]
        self._hlh = int(config.hlh_type)
        #: the kind new conflicts get (cardinal mode classifies them when their node is popped)
        self._fresh = _UNCLASSIFIED if config.use_cardinal else _NON_CARDINAL
        #: per agent, how long (s) another agent at the same vertex counts as met before
        #: and after an arrival (SIPP's conflict-avoidance tie-break): twice the time the
        #: agent needs to cross its largest horizontal collision extent. Tuned on the
        #: reference benchmark: 1x, 1.5x, 2x, 3x gave 1544, 291, 195, 101 nodes on
        #: warehouse n = 35 k = 3 and 42376, 50850, 45566, 59257 on empty-16-16 n = 24
        #: k = 4 (the reference: 19569 and 38938); 2x was best over all rows
        self.window = (2.0 * problem.extent_r.max(axis=1) / np.asarray(problem.speeds)).tolist()

    # ------------------------------------------------------------- low level
    def _plan(self, agent: int, constraints: np.ndarray, others: np.ndarray | None = None,
              skip: int = -1) -> Path:  # fmt: skip
        """The agent's optimal path under ``constraints``; of the optimal paths SIPP prefers
        those meeting the paths ``others`` (ids in the path arena, but for others[skip])
        less often."""
        return self._plan_under(agent, constraints, NO_CONSTRAINTS, others, skip)[1]

    def _plan_under(self, agent: int, base: np.ndarray, extra: np.ndarray,
                    others: np.ndarray | None = None, skip: int = -1):  # fmt: skip
        """(base + extra as one constraint array, the agent's optimal path under it), with
        the tie-break of :meth:`_plan`."""
        if time.perf_counter() > self.deadline:
            raise TimeLimitReached
        avoid = None
        if others is not None:
            a = self.arena
            avoid = (a.verts, a.times, a.offs, a.lens, others, skip, self.window[agent])
        arr, path = self._low_level[agent].under(base, extra, avoid)
        stats = self.stats
        stats.ll_searches += 1
        stats.ll_expanded += path.expanded
        return arr, path

    def _replan(self, node: _Node, agent: int, base: np.ndarray, extra: np.ndarray):
        """(base + extra, the agent's path in a child of ``node`` under them): optimal
        here, avoiding the node's other paths; bounded-suboptimal searches choose among
        near-optimal ones."""
        return self._plan_under(agent, base, extra, node.pids, agent)

    # ------------------------------------------------------------- conflicts
    def _root_table(self, pids: np.ndarray) -> np.ndarray:
        a = self.arena
        return root_conflicts(pids, a.pos, a.times, a.offs, a.lens, a.boxes, self.p.extent_r,
                              self.p.extent_h, self._fresh)  # fmt: skip

    def _info(self, node: _Node, a1: int, a2: int, i1: int, i2: int) -> _ConflictInfo:
        """The negative constraints of the conflict of agents a1 < a2 at their actions i1,
        i2 (computed once per pair of paths)."""
        key = (node.pids[a1], node.pids[a2])
        info = self.info.get(key)
        if info is None:
            pa, pb = node.paths[a1], node.paths[a2]
            R, H = self.p.extent[a1][a2]
            g1, g2 = self.p.graphs[a1], self.p.graphs[a2]
            neg = negative_rows(
                a1, pa.vertices, pa.times, pa.pos, i1, a2, pb.vertices, pb.times, pb.pos, i2,
                R, H, self.branching, self.cfg.gamma, g1.indptr, g1.targets, g2.indptr,
                g2.targets,
            )  # fmt: skip
            info = _ConflictInfo(neg)
            self.info[key] = info
        return info

    def _classify(self, node: _Node, r: int) -> bool:
        """Set row r's kind and cost rise in the context of ``node``; False when neither
        side can be re-planned (the node has no solution)."""
        row = node.table[r]
        paths = node.paths
        a1, a2, i1, i2 = [int(x) for x in row[:4].tolist()]  # columns C_A1, C_A2, C_I1, C_I2
        info = self._info(node, a1, a2, i1, i2)
        costs = []
        for side, agent in ((0, a1), (1, a2)):
            base = node.arrs[agent]
            arr, path = self._plan_under(agent, base, info.neg[side], node.pids, agent)
            info.cache[side, id(base)] = (base, arr, path)
            costs.append(path.cost - paths[agent].cost)
        d1, d2 = costs
        if math.isinf(d1) and math.isinf(d2):
            return False
        kind, over = _NON_CARDINAL, 0.0
        if math.isinf(d1) or math.isinf(d2):
            kind, over = _CARDINAL, (d2 if math.isinf(d1) else d1)
        elif d1 > EPS and d2 > EPS:
            kind, over = _CARDINAL, min(d1, d2)
        elif d1 > EPS or d2 > EPS:
            kind = _SEMI_CARDINAL
        row[C_KIND] = kind
        row[C_OVER] = over
        return True

    def _heuristic(self, table: np.ndarray) -> float:
        hlh = self._hlh
        if hlh == 0 or len(table) == 0:
            return 0.0
        if hlh == 2:
            return greedy_cardinal_bound(table, self.p.n)
        card = table[(table[:, C_KIND] == _CARDINAL) & (table[:, C_OVER] > 0.0)]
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
        self.deadline = min(t0 + self.cfg.time_limit, self.p.deadline)
        # the search makes no reference cycles (nodes, paths and arrays form a tree), so
        # reference counting frees everything; the cyclic collector would only rescan
        # the ever larger set of live nodes (5-10% of the time on long searches)
        collecting = gc.isenabled()
        gc.disable()
        try:
            return self._solve(t0)
        except TimeLimitReached:
            self.stats.runtime_s = time.perf_counter() - t0
            return CCBSResult("time_limit", None, None, self.stats, self.lower_bound)
        finally:
            if collecting:
                gc.enable()

    def _solve(self, t0: float) -> CCBSResult:
        p = self.p
        paths = []
        pids = np.zeros(p.n, dtype=np.int64)
        for a in range(p.n):
            # each root path avoids the agents planned before it where that costs nothing
            path = self._plan(a, NO_CONSTRAINTS, pids[:a])
            if math.isinf(path.cost):
                self.stats.runtime_s = time.perf_counter() - t0
                return CCBSResult("infeasible", None, None, self.stats)
            paths.append(path)
            pids[a] = self.arena.add(path)
        root = _Node(
            paths,
            pids,
            float(sum(x.cost for x in paths)),
            [NO_CONSTRAINTS] * p.n,
            self._root_table(pids),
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
                return CCBSResult("time_limit", None, None, self.stats, self.lower_bound)
            if self.cfg.node_limit is not None and self.stats.hl_expanded >= self.cfg.node_limit:
                self.stats.runtime_s = time.perf_counter() - t0
                return CCBSResult("node_limit", None, None, self.stats, self.lower_bound)
            f, *_, node = heapq.heappop(open_heap)
            self.lower_bound = max(self.lower_bound, f)
            if node.n_settled < len(node.table):
                if not self._settle(node):
                    continue
                if node.cost + node.h > f:
                    push(node, False)  # its heuristic rose: back in line
                    continue
            if len(node.table) == 0:
                self.stats.runtime_s = time.perf_counter() - t0
                plan = self._to_plan(node.paths)
                lb = max(self.lower_bound, node.cost)
                return CCBSResult("solved", plan, node.paths, self.stats, lb)
            self.stats.hl_expanded += 1
            r = choose_conflict(node.table)
            kind = int(node.table[r, C_KIND])
            if kind == _CARDINAL:
                self.stats.cardinal_solved += 1
            elif kind == _SEMI_CARDINAL:
                self.stats.semicardinal_solved += 1
            for child in self._children(node, r):
                push(child)
        self.stats.runtime_s = time.perf_counter() - t0
        return CCBSResult("infeasible", None, None, self.stats)

    def _children(self, node: _Node, r: int) -> list[_Node]:
        paths = node.paths
        a1, a2, i1, i2 = [int(x) for x in node.table[r, :4].tolist()]  # C_A1, C_A2, C_I1, C_I2
        info = self._info(node, a1, a2, i1, i2)
        neg = info.neg
        agents = (a1, a2)
        positives: list[np.ndarray | None] = [None, None]
        if self.cfg.use_disjoint_splitting:
            v1, v2 = paths[a1].vertices, paths[a2].vertices
            moves1 = v1[i1] != v1[min(i1 + 1, len(v1) - 1)]
            moves2 = v2[i2] != v2[min(i2 + 1, len(v2) - 1)]
            # the other side gets the first negative constraint made positive
            if moves1 and n_positive(node.arrs[a2]) > n_positive(node.arrs[a1]):
                positives[1] = as_positive(neg[0][0])
            elif moves2:
                positives[0] = as_positive(neg[1][0])
            elif moves1:
                positives[1] = as_positive(neg[0][0])
        fresh_kind = self._fresh
        arena = self.arena
        extent_r, extent_h = self.p.extent_r, self.p.extent_h
        children = []
        for side in (0, 1):
            agent = agents[side]
            base = node.arrs[agent]
            cached = info.cache.get((side, id(base)))
            if cached is not None and cached[0] is base:
                _, arr, path = cached  # re-planned while classifying the conflict here
            else:
                arr, path = self._replan(node, agent, base, neg[side])
            if math.isinf(path.cost):
                continue
            arrs = list(node.arrs)
            arrs[agent] = arr
            n_new = len(neg[side])
            positive = positives[side]
            if positive is not None:
                pa = int(positive[0])
                pp = paths[pa]
                if not departs_within(pp.vertices, pp.times, int(positive[1]), int(positive[2]),
                                      positive[3], positive[4]):  # fmt: skip
                    continue
                merged = add_landmark(arrs[pa], positive)
                n_new += len(merged) - len(arrs[pa])
                arrs[pa] = merged
            new_paths = list(paths)
            new_paths[agent] = path
            pids = node.pids.copy()
            # a path another node holds is in the arena already (row -1: nothing to copy)
            pid, row0 = (path.pid, -1) if path.pid >= 0 else arena.slot(path)
            pids[agent] = pid
            table, n_kept, h = _child_table(
                node.table, agent, node.pids[agent], arena.pos, arena.verts, arena.times,
                arena.offs, arena.lens, arena.boxes, row0, pid, path.pos, path.vertices,
                path.times, pids, extent_r[agent], extent_h[agent], fresh_kind, self._hlh,
                self.p.n,
            )  # fmt: skip
            if self._hlh == 1 and n_kept:
                h = self._heuristic(table[:n_kept])
            child = _Node(
                new_paths,
                pids,
                node.cost - paths[agent].cost + path.cost,
                arrs,
                table,
                0.0,
                node.n_cons + n_new,
                len(table) if fresh_kind == _NON_CARDINAL else n_kept,
            )
            # until its new conflicts are classified, the parent's bound holds for the
            # child: its cost, plus the heuristic of the conflicts it inherits (the
            # conflicts are the inherited ones followed by the pending new ones)
            child.h = h
            children.append(child)
        return children

    def _to_plan(self, paths: list[Path]) -> Plan:
        return paths_to_plan(self.p, paths)


def paths_to_plan(problem: Problem, paths: list[Path]) -> Plan:
    """The Plan of one path per agent (waypoints: time, then the vertex position)."""
    wps = []
    for path in paths:
        wp = np.empty((len(path.times), 4))
        wp[:, 0] = path.times
        wp[:, 1:] = path.pos
        wps.append(wp)
    return Plan.from_search(tuple(problem.names), tuple(wps), tuple(problem.shapes))


def search(problem: Problem, config: CCBSConfig | None = None) -> CCBSResult:
    """Run optimal CCBS on a built problem (:func:`planners.problem.build_problem`); the
    search stops at ``config.time_limit`` or the problem's deadline, whichever is first."""
    warm_up()
    return CCBS(problem, config or CCBSConfig()).solve()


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
    """Deprecated: use ``planners.solve(..., algorithm="ccbs")`` (the same search; this
    name now belongs to the module :mod:`planners.ccbs`). Removed in the next release."""
    warnings.warn(
        "planners.ccbs.ccbs() is deprecated: use planners.solve(world, starts, goals, "
        "algorithm='ccbs', ...)",
        DeprecationWarning,
        stacklevel=2,
    )
    from planners.solver import solve

    return solve(world, starts, goals, shapes=shapes, speed=speed,
                 connectedness=connectedness, config=config, agents=agents)  # fmt: skip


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
    for branching in Branching:
        problem = build_problem(grid, [(0, 0), (0, 2)], [(0, 2), (0, 0)])
        CCBS(problem, CCBSConfig(branching=branching)).solve()
