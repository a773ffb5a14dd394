"""The records every planner shares: the search options (:class:`CCBSConfig`,
:class:`Heuristic`), the counters (:class:`SearchStats`) and the outcome
(:class:`CCBSResult`, built from one path per agent by :func:`paths_to_plan`).

They sit apart from the searches so that :mod:`planners.ccbs`, :mod:`planners.eccbs`,
:mod:`planners.pp` and :mod:`planners.solver` import them without importing each other
(``planners.ccbs`` re-exports them under their old names)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np

from planners.constraints import Branching
from planners.plan import Plan

if TYPE_CHECKING:
    from planners.path import Path
    from planners.problem import Problem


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
    #: SIPP's conflict-avoidance tie-break also sees actions sharing no vertex (moves
    #: crossing mid-edge, passing a waiting agent; :mod:`planners.sipp.occupancy`)
    mid_edge: bool = True
    #: ... on lattices whose largest per-move stencil (vertices looked at per move,
    #: :meth:`planners.sipp.Workspace.stencil_size`) is at most this: 2 at k = 3, 22 at
    #: k = 4, 60 at k = 5 (2D grids: on), 94 on a 3D grid at k = 3 (off: not measured).
    #: At k = 5 it costs 3-6x per node; over the AAAI sweeps it still gained more than it
    #: lost (benchmarks/RESULTS.md, planner scale)
    mid_edge_max_stencil: int = 64
    #: bypass (Boyarski et al., IJCAI 2015): on a conflict that is not cardinal, a child
    #: whose path costs the same and leaves fewer conflicting pairs gives the node that
    #: path instead of branching (the node keeps its constraints, so nothing is pruned)
    bypass: bool = True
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
        if (
            isinstance(self.mid_edge_max_stencil, bool)
            or not isinstance(self.mid_edge_max_stencil, int)
            or self.mid_edge_max_stencil < 0
        ):
            raise ValueError(
                "CCBSConfig.mid_edge_max_stencil must be an int >= 0, got "
                f"{self.mid_edge_max_stencil!r}"
            )
        if self.node_limit is not None and self.node_limit < 1:
            raise ValueError(f"CCBSConfig.node_limit must be >= 1, got {self.node_limit!r}")


@dataclass
class SearchStats:
    """CCBS search counters: high-level nodes expanded and generated, low-level (SIPP) searches and
    their expansions, conflicts split as cardinal or semi-cardinal, and two clocks (s):
    ``runtime_s`` the whole call (checking the input, building the search graph and the
    distance tables, searching), ``search_s`` the search alone, after those tables exist
    (what the reference CCBS reports as its runtime: it computes its heuristic tables
    before starting its clock), and ``teardown_s`` the part of both spent freeing the
    search tree before returning."""

    hl_expanded: int = 0
    hl_generated: int = 0
    ll_searches: int = 0
    ll_expanded: int = 0
    cardinal_solved: int = 0
    semicardinal_solved: int = 0
    #: expansions that took a child's path into the node instead of branching (bypass)
    bypasses: int = 0
    runtime_s: float = 0.0
    search_s: float = 0.0
    #: of ``runtime_s``, the time spent freeing the search tree before returning (s)
    teardown_s: float = 0.0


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


def paths_to_plan(problem: Problem, paths: list[Path]) -> Plan:
    """The Plan of one path per agent (waypoints: time, then the vertex position)."""
    wps = []
    for path in paths:
        wp = np.empty((len(path.times), 4))
        wp[:, 0] = path.times
        wp[:, 1:] = path.pos
        wps.append(wp)
    return Plan.from_search(tuple(problem.names), tuple(wps), tuple(problem.shapes))
