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

import heapq
import itertools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from planners.geometry import (
    EPS,
    INF,
    Shape,
    conflict_geometry,
    first_conflict,
    first_conflicts_with,
    pair_extent,
)
from planners.graph import Graph, Grid, Roadmap, build_graph
from planners.plan import Plan
from planners.sipp import (
    _NO_CONSTRAINTS,
    Constraint,
    Distances,
    Path,
    Workspace,
    constraint_array,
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
class _Conflict:
    a1: int
    a2: int
    i1: int  # action index in a1's path
    i2: int
    t: float
    overcost: float = 0.0
    kind: int = 0  # 2 cardinal, 1 semi-cardinal, 0 non-cardinal
    #: paths found while classifying: side -> (the agent's constraint tuple then, path)
    cache: dict = field(default_factory=dict)
    #: the negative constraints of each side, once computed (they depend only on the two
    #: paths, which stay as they are while the conflict is inherited)
    neg: tuple | None = None
    #: the same as constraint arrays, for SIPP
    neg_arr: tuple | None = None


@dataclass
class _Node:
    paths: list[Path]
    cost: float
    #: per agent, all constraints on it at this node (tuples shared with the parent)
    cons: list[tuple[Constraint, ...]]
    #: the same as constraint arrays (what SIPP reads; shared with the parent likewise)
    arrs: list[np.ndarray]
    conflicts: list[_Conflict] = field(default_factory=list)
    h: float = 0.0
    n_cons: int = 0
    #: new conflicts not yet classified (cardinal mode classifies them when the node is
    #: first popped, so nodes the search never reaches cost no re-planning)
    pending: list[_Conflict] = field(default_factory=list)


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


class CCBS:
    """One CCBS search; use :func:`ccbs` unless you need the object."""

    def __init__(self, problem: _Problem, config: CCBSConfig) -> None:
        self.p = problem
        self.cfg = config
        self.stats = SearchStats()
        self.deadline = INF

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

    @staticmethod
    def _agent_constraints(node: _Node, agent: int) -> tuple[Constraint, ...]:
        return node.cons[agent]

    # ------------------------------------------------------------- conflicts
    def _find_conflict(self, paths: list[Path], a: int, b: int) -> _Conflict | None:
        R, H = self.p.extent[a][b]
        ia, ib = first_conflict(paths[a].pos, paths[a].times, paths[b].pos, paths[b].times, R, H)
        if ia < 0:
            return None
        t = min(float(paths[a].times[ia]), float(paths[b].times[ib]))
        return _Conflict(a, b, int(ia), int(ib), t)

    def _negatives(self, paths: list[Path], c: _Conflict) -> tuple:
        if c.neg is None:
            pa, pb = paths[c.a1], paths[c.a2]
            R, H = self.p.extent[c.a1][c.a2]
            geo = conflict_geometry(pa.pos, pa.times, c.i1, pb.pos, pb.times, c.i2, R, H)
            c.neg = (
                tuple(self._constraints_for(paths, c, True, geo)),
                tuple(self._constraints_for(paths, c, False, geo)),
            )
            c.neg_arr = (constraint_array(c.neg[0]), constraint_array(c.neg[1]))
        return c.neg

    def _constraints_for(
        self, paths: list[Path], c: _Conflict, first: bool, geo: tuple
    ) -> list[Constraint]:
        """The negative constraint(s) for one side of a conflict; ``geo`` is its
        :func:`~planners.geometry.conflict_geometry`."""
        me, other = (c.a1, c.a2) if first else (c.a2, c.a1)
        i_me, i_other = (c.i1, c.i2) if first else (c.i2, c.i1)
        end_me = geo[0] if first else geo[1]
        if math.isnan(end_me):
            raise AssertionError("a conflict between actions that do not collide")
        act_me = _times(paths[me].times, i_me)
        act_ot = _times(paths[other].times, i_other)
        vm = paths[me].vertices
        vo = paths[other].vertices
        u_me = int(vm[i_me])
        v_me = int(vm[min(i_me + 1, len(vm) - 1)])
        me_waits = u_me == v_me
        ot_waits = vo[i_other] == vo[min(i_other + 1, len(vo) - 1)]
        g = self.p.graphs[me]
        if self.cfg.branching != "reference" and me_waits != ot_waits:
            waiter = act_me if me_waits else act_ot
            cs, ce = geo[2], geo[3]
            if self.cfg.branching == "stay":
                # the mover keeps the reference's constraint (no start while it would still
                # hit the wait as it is); the waiter may not arrive before the mover has
                # passed and still be there when its wait now ends (for a parked waiter:
                # its final arrival comes after the mover has passed). Every plan breaking
                # both collides, so the split is sound.
                if me_waits:
                    return [Constraint(me, u_me, u_me, ce, waiter[1], stay=True)]
                e = g.edge_index(u_me, v_me)
                return [Constraint(me, u_me, v_me, act_me[0], end_me, e=e)]
            if waiter[1] == INF and waiter[0] <= cs - EPS:
                # the waiter is parked at its goal since before the mover comes by: either
                # it stays parked from cs on (then the move collides for every later start:
                # forbid it from now on) or its final arrival is at cs or later
                if me_waits:
                    return [Constraint(me, u_me, u_me, cs, INF, True)]
                e = g.edge_index(u_me, v_me)
                return [Constraint(me, u_me, v_me, act_me[0], INF, e=e)]
            delta = min(self.cfg.gamma * (ce - cs), waiter[1] - cs)
            if me_waits:
                cons = [Constraint(me, u_me, u_me, cs + delta, ce)]
                a = int(g.indptr[u_me])
                cons.extend(
                    Constraint(me, u_me, int(w), cs + delta, ce, e=a + k)
                    for k, w in enumerate(g.out(u_me)[0])
                )
                return cons
            e = g.edge_index(u_me, v_me)
            return [Constraint(me, u_me, v_me, act_me[0], act_me[0] + delta, e=e)]
        end = end_me
        e = -1 if me_waits else g.edge_index(u_me, v_me)
        return [Constraint(me, u_me, v_me, act_me[0], end, e=e)]

    def _classify(self, node: _Node, c: _Conflict) -> bool:
        """Set the conflict's kind and overcost in the context of ``node``; False when
        neither side can be re-planned (the node has no solution)."""
        paths = node.paths
        costs = []
        self._negatives(paths, c)  # fills c.neg_arr
        for side in (0, 1):
            agent = (c.a1, c.a2)[side]
            base = self._agent_constraints(node, agent)
            path = self._plan(agent, np.concatenate((node.arrs[agent], c.neg_arr[side])))
            c.cache[side] = (base, path)
            costs.append(path.cost - paths[agent].cost)
        d1, d2 = costs
        if math.isinf(d1) and math.isinf(d2):
            return False
        if math.isinf(d1) or math.isinf(d2):
            c.kind = 2
            c.overcost = d2 if math.isinf(d1) else d1
        elif d1 > EPS and d2 > EPS:
            c.kind = 2
            c.overcost = min(d1, d2)
        elif d1 > EPS or d2 > EPS:
            c.kind = 1
        else:
            c.kind = 0
        return True

    @staticmethod
    def _choose(conflicts: list[_Conflict]) -> _Conflict:
        best_kind = max(c.kind for c in conflicts)
        pool = [c for c in conflicts if c.kind == best_kind]
        if best_kind == 2:
            return max(pool, key=lambda c: (c.overcost, c.t))
        return max(pool, key=lambda c: c.t)

    def _heuristic(self, conflicts: list[_Conflict]) -> float:
        card = [c for c in conflicts if c.kind == 2 and c.overcost > 0]
        if not card or self.cfg.hlh_type == 0:
            return 0.0
        if self.cfg.hlh_type == 2:
            used: set[int] = set()
            total = 0.0
            for c in sorted(card, key=lambda c: (-c.overcost, c.a1, c.a2)):
                if c.a1 in used or c.a2 in used:
                    continue
                total += c.overcost
                used.update((c.a1, c.a2))
            return total
        from scipy.optimize import linprog

        agents = sorted({a for c in card for a in (c.a1, c.a2)})
        col = {a: k for k, a in enumerate(agents)}
        a_ub = np.zeros((len(card), len(agents)))
        for r, c in enumerate(card):
            a_ub[r, col[c.a1]] = -1.0
            a_ub[r, col[c.a2]] = -1.0
        b_ub = -np.array([c.overcost for c in card])
        res = linprog(np.ones(len(agents)), A_ub=a_ub, b_ub=b_ub, bounds=(0, None))
        return float(res.fun) * (1.0 - 1e-9) if res.success else 0.0

    @staticmethod
    def _packed(paths: list[Path]) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[int]]:
        """All paths' node positions and times stacked, with per-agent counts and offsets."""
        lengths = [len(x.times) for x in paths]
        offsets = list(itertools.accumulate(lengths, initial=0))
        pos = np.concatenate([x.pos for x in paths])  # every path has pos (see _plan)
        times = np.concatenate([x.times for x in paths])
        return pos, times, np.array(lengths, dtype=np.int64), offsets

    def _new_conflicts(
        self, node: _Node, changed: int, parent_packed=None, old: Path | None = None
    ) -> None:
        """Recompute conflicts of ``changed`` in ``node`` (others are inherited from the
        parent, whose conflicts ``node.conflicts`` still are). ``parent_packed``:
        :meth:`_packed` of the parent's paths, to splice the new path in; ``old``: the
        agent's path in the parent. Where the new path repeats the old one, the parent's
        conflicts there still hold and the prefix needs no new test."""
        paths = node.paths
        new = paths[changed]
        skip = -INF
        shared = -1  # actions 0 .. shared - 1 of the new path are the old path's
        if old is not None:
            m = min(len(old.times), len(new.times))
            same = (old.vertices[:m] == new.vertices[:m]) & (old.times[:m] == new.times[:m])
            d = m if same.all() else int(np.argmin(same))
            shared = d - 1
            skip = float(new.times[d - 1]) if d >= 1 else -INF
        kept = []
        prior: dict[int, tuple[int, int]] = {}
        for c in node.conflicts:
            if c.a1 == changed:
                if c.i1 < shared:
                    prior[c.a2] = (c.i1, c.i2)
            elif c.a2 == changed:
                if c.i2 < shared:
                    prior[c.a1] = (c.i1, c.i2)
            else:
                kept.append(c)
        walk = np.ones(self.p.n, dtype=np.bool_)
        for other in prior:
            walk[other] = False
        fresh = []
        if parent_packed is None:
            pos, times, counts, _ = self._packed(paths)
        else:
            p_pos, p_times, p_counts, off = parent_packed
            a, b = off[changed], off[changed + 1]
            pos = np.concatenate((p_pos[:a], new.pos, p_pos[b:]))
            times = np.concatenate((p_times[:a], new.times, p_times[b:]))
            counts = p_counts.copy()
            counts[changed] = len(new.times)
        i_lo, i_hi = first_conflicts_with(
            changed,
            pos,
            times,
            counts,
            self.p.extent_r[changed],
            self.p.extent_h[changed],
            walk,
            skip,
        )
        for other, (ia, ib) in prior.items():
            i_lo[other], i_hi[other] = ia, ib
        for other in np.flatnonzero(i_lo >= 0).tolist():
            a, b = (other, changed) if other < changed else (changed, other)
            ia, ib = int(i_lo[other]), int(i_hi[other])
            t = min(float(paths[a].times[ia]), float(paths[b].times[ib]))
            fresh.append(_Conflict(a, b, ia, ib, t))
        node.conflicts = kept + fresh
        if self.cfg.use_cardinal:
            node.pending = fresh

    def _settle(self, node: _Node) -> bool:
        """Classify the node's pending conflicts and set its heuristic; False when some
        conflict has no re-plan on either side (no solution below the node)."""
        for c in node.pending:
            if not self._classify(node, c):
                return False
        node.pending = []
        # both bounds hold (each matches disjoint cardinal conflicts): keep the larger
        node.h = max(node.h, self._heuristic(node.conflicts))
        return True

    # ------------------------------------------------------------ high level
    def solve(self) -> CCBSResult:
        """Run the search within ``time_limit`` (s) and ``node_limit``; the result carries the
        status, the plan and the stats."""
        t0 = time.perf_counter()
        self.deadline = t0 + self.cfg.time_limit
        try:
            return self._solve(t0)
        except TimeLimitReached:
            self.stats.runtime_s = time.perf_counter() - t0
            return CCBSResult("time_limit", None, None, self.stats)

    def _solve(self, t0: float) -> CCBSResult:
        p = self.p
        paths = []
        for a in range(p.n):
            path = self._plan(a, _NO_CONSTRAINTS)
            if math.isinf(path.cost):
                self.stats.runtime_s = time.perf_counter() - t0
                return CCBSResult("infeasible", None, None, self.stats)
            paths.append(path)
        root = _Node(paths, float(sum(x.cost for x in paths)), [()] * p.n, [_NO_CONSTRAINTS] * p.n)
        for a, b in itertools.combinations(range(p.n), 2):
            c = self._find_conflict(paths, a, b)
            if c is not None:
                if self.cfg.use_cardinal and not self._classify(root, c):
                    self.stats.runtime_s = time.perf_counter() - t0
                    return CCBSResult("infeasible", None, None, self.stats)
                root.conflicts.append(c)
        root.h = self._heuristic(root.conflicts)
        counter = itertools.count()
        open_heap: list = []

        def push(node: _Node, new: bool = True) -> None:
            heapq.heappush(
                open_heap,
                (node.cost + node.h, len(node.conflicts), -node.n_cons, -next(counter), node),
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
            if node.pending:
                if not self._settle(node):
                    continue
                if node.cost + node.h > f:
                    push(node, False)  # its heuristic rose: back in line
                    continue
            if not node.conflicts:
                self.stats.runtime_s = time.perf_counter() - t0
                plan = self._to_plan(node.paths)
                return CCBSResult("solved", plan, node.paths, self.stats)
            self.stats.hl_expanded += 1
            conflict = self._choose(node.conflicts)
            if conflict.kind == 2:
                self.stats.cardinal_solved += 1
            elif conflict.kind == 1:
                self.stats.semicardinal_solved += 1
            for child in self._children(node, conflict):
                push(child)
        self.stats.runtime_s = time.perf_counter() - t0
        return CCBSResult("infeasible", None, None, self.stats)

    def _children(self, node: _Node, c: _Conflict) -> list[_Node]:
        paths = node.paths
        neg = self._negatives(paths, c)
        agents = (c.a1, c.a2)
        positives: list[Constraint | None] = [None, None]
        if self.cfg.use_disjoint_splitting:
            n_pos = [sum(1 for x in self._agent_constraints(node, a) if x.positive) for a in agents]
            moves = [
                paths[a].vertices[i] != paths[a].vertices[min(i + 1, len(paths[a].vertices) - 1)]
                for a, i in ((c.a1, c.i1), (c.a2, c.i2))
            ]
            if moves[0] and n_pos[1] > n_pos[0]:
                x = neg[0][0]
                positives[1] = x.as_positive()
            elif moves[1]:
                x = neg[1][0]
                positives[0] = x.as_positive()
            elif moves[0]:
                x = neg[0][0]
                positives[1] = x.as_positive()
        children = []
        packed = None
        for side in (0, 1):
            agent = agents[side]
            base = node.cons[agent]
            arr = np.concatenate((node.arrs[agent], c.neg_arr[side]))
            cached = c.cache.get(side)
            if cached is not None and cached[0] is base:
                path = cached[1]
            else:
                path = self._plan(agent, arr)
            if math.isinf(path.cost):
                continue
            cons = list(node.cons)
            arrs = list(node.arrs)
            cons[agent] = base + neg[side]
            arrs[agent] = arr
            n_new = len(neg[side])
            positive = positives[side]
            if positive is not None:
                if not _satisfies(paths[positive.agent], positive):
                    continue
                pa = positive.agent
                merged = _add_landmark(cons[pa], positive)
                if len(merged) > len(cons[pa]):
                    arrs[pa] = np.concatenate((arrs[pa], constraint_array((positive,))))
                elif merged is not cons[pa]:
                    arrs[pa] = constraint_array(merged)
                n_new += len(merged) - len(cons[pa])
                cons[pa] = merged
            new_paths = list(paths)
            new_paths[agent] = path
            child = _Node(
                new_paths,
                node.cost - paths[agent].cost + path.cost,
                cons,
                arrs,
                node.conflicts,
                0.0,
                node.n_cons + n_new,
            )
            if packed is None:
                packed = self._packed(paths)
            self._new_conflicts(child, agent, packed, paths[agent])
            # until its new conflicts are classified, the parent's bound holds for the
            # child: its cost, plus the heuristic of the conflicts it inherits (the
            # conflicts are the inherited ones followed by the pending new ones)
            n_inherited = len(child.conflicts) - len(child.pending)
            child.h = self._heuristic(child.conflicts[:n_inherited])
            children.append(child)
        return children

    def _to_plan(self, paths: list[Path]) -> Plan:
        wps = []
        for path in paths:
            wps.append(np.column_stack([path.times, path.pos]))
        return Plan(tuple(self.p.names), tuple(wps), tuple(self.p.shapes))


def _times(times: np.ndarray, i: int) -> tuple[float, float]:
    """(start, end) time of action i of a path (the last one, parked, ends at inf)."""
    if i == len(times) - 1:
        return float(times[i]), INF
    return float(times[i]), float(times[i + 1])


def _add_landmark(cons: tuple[Constraint, ...], new: Constraint) -> tuple[Constraint, ...]:
    """An agent's constraints with the positive ``new`` added where that keeps its
    landmarks exact for SIPP, which meets them one after another in window order.

    Each positive constraint only asks for *some* start of its move inside its window, so
    two positives on the same move with nested windows are met by one move: the outer one
    is implied by the inner and dropped. Two positives whose windows overlap otherwise
    could be met in either order, or by one move, which the ordered search does not see;
    then ``new`` is left out. Leaving out a disjoint-splitting positive keeps the split
    sound (the child only loses pruning), so the search stays optimal."""
    overlapping = [
        i
        for i, c in enumerate(cons)
        if c.positive and c.u != c.v and max(c.t1, new.t1) <= min(c.t2, new.t2) + EPS
    ]
    if not overlapping:
        return cons + (new,)
    if len(overlapping) == 1:
        old = cons[overlapping[0]]
        if (old.u, old.v) == (new.u, new.v):
            if new.t1 - EPS <= old.t1 and old.t2 <= new.t2 + EPS:
                return cons  # old is inside new: new adds nothing
            if old.t1 - EPS <= new.t1 and new.t2 <= old.t2 + EPS:
                i = overlapping[0]
                return cons[:i] + cons[i + 1 :] + (new,)  # new is inside old: old is implied
    return cons


def _satisfies(path: Path, positive: Constraint) -> bool:
    v = path.vertices
    t = path.times
    for i in range(len(v) - 1):
        if v[i] == positive.u and v[i + 1] == positive.v:
            dep = t[i]  # waits are explicit nodes, so a move departs at its node's time
            if positive.t1 - EPS <= dep < positive.t2:
                return True
    return False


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
