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
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mapf_jitcache import njit
from planners.arena import Arena, PathArena, arena_put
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
)
from planners.graph import Graph, Grid, Roadmap
from planners.plan import Plan
from planners.problem import Problem, TimeLimitReached, build_problem
from planners.result import CCBSConfig, CCBSResult, SearchStats, paths_to_plan
from planners.result import Heuristic as Heuristic  # re-exported: planners.ccbs.Heuristic
from planners.sipp import Path

#: the conflict kinds as plain ints (comparing a table's floats with an IntEnum member
#: takes microseconds, which the high level would pay on every node)
_UNCLASSIFIED = int(ConflictKind.UNCLASSIFIED)
_NON_CARDINAL = int(ConflictKind.NON_CARDINAL)
_SEMI_CARDINAL = int(ConflictKind.SEMI_CARDINAL)
_CARDINAL = int(ConflictKind.CARDINAL)

#: most conflict records a search keeps (the oldest is dropped first; a dropped record is
#: recomputed when needed, its classification paths re-planned): the records are most of
#: what a long search holds, and freeing them is most of its teardown. Most reuse is
#: right after a record is made (a node is classified when popped, then expanded)
INFO_CAP = 1 << 13
#: seconds to free one conflict record when a search ends, until the search has timed its
#: own evictions (then their mean, on this machine at its present load): the search stops
#: this much per record, and FREE_NODE_FACTOR times that per open node, before its
#: deadline (times FREE_MARGIN), so that it returns with its tree freed by then.
#: Measured (AMD EPYC, 2 cores, load 2) after 10 s of search: empty-16-16 n = 40 k = 3,
#: 32768 records in 0.47 s (14 us each), 7843 open nodes in 0.09 s (11 us);
#: roadmap-dense n = 22, 16 and 10 us; at load 10, 4x that
FREE_INFO_S = 24e-6
#: the teardown estimate's margin over the measured rate
FREE_MARGIN = 1.5
#: an open node's freeing time over a record's: 0.75 idle, but under load (10) long
#: roadmap-sparse searches (80k nodes) returned 1.0-1.2 s late with 0.75
FREE_NODE_FACTOR = 1.5
#: the most of its time limit a search keeps back for its teardown: until it has measured
#: its own freeing, the rates above are guesses, and on a short search (a 0.5 s limit,
#: 5500 nodes) they kept back half the limit for a teardown of 0.03 s
RESERVE_SHARE = 0.1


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


@njit(cache=True)
def _child_table(table, agent, old, arena, put, pids, extent, fresh_kind, hlh, n_agents):
    """A child's path for ``agent`` copied into the ``arena`` (the fields of
    :class:`planners.arena.Arena` as a plain tuple) when ``put`` (row, path id, positions,
    vertices, times) has a row >= 0 (row < 0: it is there already), and the child's conflict
    table from its parent's (see child_conflicts; ``extent`` the (R, H) rows of ``agent``):
    (table, kept rows, greedy bound of the kept rows when ``hlh`` is 2, else 0)."""
    row, pid, p, v, t = put
    if row >= 0:
        arena_put(arena, row, pid, p, v, t)
    R, H = extent
    out, n_kept = child_conflicts(table, agent, old, pid, pids, Arena(*arena), R, H, fresh_kind)
    h = 0.0
    if hlh == 2 and n_kept > 0:
        h = greedy_cardinal_bound(out[:n_kept], n_agents)
    return out, n_kept, h


class CCBS:
    """One CCBS search; use :func:`search` (or ``planners.solve``) unless you need the
    object."""

    def __init__(self, problem: Problem, config: CCBSConfig) -> None:
        self.p = problem
        self.cfg = config
        self.stats = SearchStats()
        #: when the search must return (s, perf_counter), and when it stops searching to
        #: have freed its tree by then (the low level checks this one)
        self.hard_deadline = INF
        self.deadline = INF
        self.arena = PathArena()
        #: per pair of path ids (lower agent first) with a conflict: its _ConflictInfo, the
        #: newest INFO_CAP of them
        self.info: OrderedDict[tuple[int, int], _ConflictInfo] = OrderedDict()
        #: the containers holding the search tree's open nodes (freed before solve returns)
        self._tree: list = []
        #: conflict records dropped so far and the seconds that took (the teardown rate)
        self._evicted = 0
        self._evict_s = 0.0
        #: seconds spent freeing expanded nodes (an open node holds about twice as much)
        self._node_free_s = 0.0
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
        #: per agent, the collision distances (R, H) of the tie-break's mid-edge test (R 0:
        #: off; :meth:`Problem.mid_edge_reach`)
        self.reach = problem.mid_edge_reach(config.mid_edge, config.mid_edge_max_stencil)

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
            avoid = (a.verts, a.times, a.offs, a.lens, others, skip, self.window[agent],
                     *self.reach[agent])  # fmt: skip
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
        return root_conflicts(pids, a.arrays, self.p.extent_r, self.p.extent_h, self._fresh)

    def _info(self, node: _Node, a1: int, a2: int, i1: int, i2: int) -> _ConflictInfo:
        """The negative constraints of the conflict of agents a1 < a2 at their actions i1,
        i2 (computed once per pair of paths)."""
        key = (node.pids[a1], node.pids[a2])
        info = self.info.get(key)
        if info is None:
            pa, pb = node.paths[a1], node.paths[a2]
            R, H = self.p.extent[a1][a2]
            g1, g2 = self.p.graphs[a1], self.p.graphs[a2]
            # each side as a plain tuple of Side's fields (typed faster than a NamedTuple)
            neg = negative_rows(
                (a1, pa.vertices, pa.times, pa.pos, i1, g1.indptr, g1.targets),
                (a2, pb.vertices, pb.times, pb.pos, i2, g2.indptr, g2.targets),
                R, H, self.branching, self.cfg.gamma,
            )  # fmt: skip
            info = _ConflictInfo(neg)
            self.info[key] = info
            if len(self.info) > INFO_CAP:
                t = time.perf_counter()
                self.info.popitem(last=False)
                self._evict_s += time.perf_counter() - t
                self._evicted += 1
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
    #: the name results carry
    ALGORITHM = "ccbs"

    def solve(self) -> CCBSResult:
        """Run the search within ``time_limit`` (s) and ``node_limit``; the result carries the
        status, the plan and the stats. The time limit covers freeing the search tree:
        the search stops early by the time that will take (see :data:`FREE_INFO_S`)."""
        t0 = time.perf_counter()
        self.hard_deadline = self.deadline = min(t0 + self.cfg.time_limit, self.p.deadline)
        # the search makes no reference cycles (nodes, paths and arrays form a tree), so
        # reference counting frees everything; the cyclic collector would only rescan
        # the ever larger set of live nodes (5-10% of the time on long searches)
        collecting = gc.isenabled()
        gc.disable()
        try:
            try:
                result = self._solve(t0)
            except TimeLimitReached:
                result = CCBSResult("time_limit", None, None, self.stats, self.lower_bound)
            result.algorithm = self.ALGORITHM
            t_free = time.perf_counter()
            self._tree = []
            self.info = OrderedDict()
            t_end = time.perf_counter()
        finally:
            if collecting:
                gc.enable()
        self.stats.teardown_s = t_end - t_free
        self.stats.runtime_s = t_end - t0
        return result

    def _out_of_time(self) -> bool:
        """True once the search must stop to free its tree by the hard deadline; moves the
        low level's deadline to match."""
        rate = self._evict_s / self._evicted if self._evicted >= 256 else FREE_INFO_S
        expanded = self.stats.hl_expanded
        node_rate = FREE_NODE_FACTOR * rate
        if expanded >= 256:
            node_rate = max(node_rate, 2.0 * self._node_free_s / expanded)
        live = self.stats.hl_generated - expanded
        reserve = FREE_MARGIN * (rate * len(self.info) + node_rate * live)
        reserve = min(reserve, RESERVE_SHARE * self.cfg.time_limit)
        self.deadline = self.hard_deadline - reserve
        return time.perf_counter() > self.deadline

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
        self._tree = [open_heap]

        def push(node: _Node, new: bool = True) -> None:
            heapq.heappush(
                open_heap,
                (node.cost + node.h, len(node.table), -node.n_cons, -next(counter), node),
            )
            self.stats.hl_generated += new

        push(root)
        while open_heap:
            if self._out_of_time():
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
            children = self._children(node, r)
            taken = self._bypass(node, children) if kind != _CARDINAL else None
            if taken is not None:
                self.stats.bypasses += 1
                push(taken, False)
                children = []
            for child in children:
                push(child)
            # the expanded node is freed here: its time is the teardown model's node rate
            t = time.perf_counter()
            del node
            self._node_free_s += time.perf_counter() - t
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
                node.table, agent, node.pids[agent], arena.args,
                (row0, pid, path.pos, path.vertices, path.times), pids,
                (extent_r[agent], extent_h[agent]), fresh_kind, self._hlh, self.p.n,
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

    def _bypass(self, node: _Node, children: list[_Node]) -> _Node | None:
        """The node with the path of the child that costs the same and leaves the fewest
        conflicting pairs, when that is fewer than the node's (bypass; None: branch). It
        keeps the node's constraints: the child's path meets them (it meets more), and the
        child's table is valid under them (its inherited rows were classified under the
        node's constraints, its new rows are not classified yet)."""
        if not self.cfg.bypass:
            return None
        best = None
        for child in children:
            if child.cost <= node.cost + EPS and len(child.table) < len(node.table):
                if best is None or len(child.table) < len(best.table):
                    best = child
        if best is None:
            return None
        return _Node(best.paths, best.pids, best.cost, node.arrs, best.table, best.h,
                     node.n_cons, best.n_settled)  # fmt: skip

    def _to_plan(self, paths: list[Path]) -> Plan:
        return paths_to_plan(self.p, paths)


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
    # the same search as solve's, without importing planners.solver (which imports this
    # module): the time limit covers building the problem and the search
    warm_up()
    t_call = time.perf_counter()
    config = config or CCBSConfig()
    problem = build_problem(world, starts, goals, shapes=shapes, speed=speed,
                            connectedness=connectedness, agents=agents,
                            deadline=t_call + config.time_limit)  # fmt: skip
    result = CCBS(problem, config).solve()
    result.stats.runtime_s = time.perf_counter() - t_call
    return result


_COMPILED = False


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel the search calls, once per
    process, so that compilation never counts against a search's time limit (prioritized
    planning's own kernels: :func:`planners.pp.warm_up`)."""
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
    # crossing diagonals at k = 3: the tie-break's mid-edge test and bypass
    square = Grid(np.zeros((3, 3), dtype=bool))
    starts, goals = [(0, 0), (0, 2), (2, 0)], [(2, 2), (2, 0), (0, 2)]
    CCBS(build_problem(square, starts, goals, connectedness=3), CCBSConfig()).solve()
