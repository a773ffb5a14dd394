"""SIPP for one agent, from Python: its distance tables, scratch arrays and searches.

:class:`AgentSearch` binds what stays the same from one search of an agent to the next
(graph, distances to the goal, start, goal, speed, :class:`Workspace`), so that each
search under a new constraint array is one compiled call
(:func:`planners.sipp.search.search_under`); :func:`sipp` is the one-off form.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from planners.constraints import NO_CONSTRAINTS, T1, T2, Constraint, U, V, constraint_array
from planners.graph import Graph
from planners.path import Path
from planners.sipp.occupancy import (
    NO_AVOID,
    NO_NEAR,
    Avoid,
    block_count,
    lattice_dims,
    lattice_moves,
    near_table,
    vertex_blocks,
)
from planners.sipp.search import search_under
from planners.sipp.tables import BAD_FINAL, BAD_STAY, NO_SOLUTION, Moves

INF = math.inf

#: no path (cost inf)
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
        #: the lattice of a grid graph (:func:`lattice_dims`; empty: a roadmap) and its
        #: mid-edge stencils per collision distances (R, H), made on first use
        self.dims = lattice_dims(graph)
        #: the other agents' visits per block of the lattice (all 0 between searches)
        self.blk = np.zeros(block_count(self.dims), dtype=np.int64)
        self.vblock = vertex_blocks(self.dims)
        self._graph = graph
        self._near: dict[tuple[float, float], tuple] = {}

    def stencil_size(self, R: float, H: float) -> int:
        """The most vertices the mid-edge test looks at for one move (the largest stencil
        of :meth:`near`; 0 on a roadmap): 2 on a 2D grid at k = 3 with the reference's
        disks, 22 at k = 4, 60 at k = 5."""
        near = self.near(R, H)
        member = near[2]
        return int((member & 1).sum(axis=1).max()) if member.size else 0

    def near(self, R: float, H: float) -> tuple:
        """The mid-edge test's stencil (:func:`near_table`) for collision distances R and
        H, :data:`NO_NEAR` on a roadmap or for R = 0 (cached)."""
        if R <= 0.0 or self.dims.shape[0] == 0:
            return NO_NEAR
        key = (float(R), float(H))
        got = self._near.get(key)
        if got is None:
            g = self._graph
            got = near_table(lattice_moves(g, self.dims), float(g.source.cell_size), R, H)
            self._near[key] = got
        return got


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

    __slots__ = ("_graph", "_agent", "_ws", "_ws_args", "_goal", "_reachable")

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
        self._ws = ws
        self._goal = int(goal)
        self._reachable = bool(math.isfinite(h_goal[start]))
        # plain tuples (the compiled call types them several times faster than NamedTuples)
        self._graph = tuple(Moves(graph.indptr, graph.targets, graph.lengths, graph.coords))
        longest = float(graph.lengths.max()) if len(graph.lengths) else 0.0
        self._agent = (h_goal, 1.0 / speed, int(start), self._goal, longest / speed)
        self._ws_args = (ws.v_slot, ws.e_slot, ws.occ_head, ws.dims, ws.blk, ws.vblock)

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
        if avoid is None:
            avoid, near = NO_AVOID, NO_NEAR
        else:
            near = ws.near(avoid[7], avoid[8]) if avoid[7] > 0.0 else NO_NEAR
        arr, status, r1, r2, found, verts, times, pos, cost, expanded, best = search_under(
            base, extra, self._graph, self._agent, self._ws_args, ws.best, avoid, near
        )
        ws.best = best
        if status > NO_SOLUTION:
            _raise_bad_input(status, arr, r1, r2, self._goal)
        if not found:
            return arr, Path(NO_PATH.vertices, NO_PATH.times, INF, int(expanded))
        return arr, Path(verts, times, float(cost), int(expanded), pos)


def _raise_bad_input(status: int, arr: np.ndarray, r1: int, r2: int, goal: int) -> None:
    """The ValueError for a kernel status that names bad constraint rows r1 (and r2)."""
    if status == BAD_FINAL:
        raise ValueError(f"sipp: a final-arrival constraint names vertex {int(arr[r1, U])}, "
                         f"not the agent's goal {goal}")  # fmt: skip
    if status == BAD_STAY:
        raise ValueError(f"sipp: a stay constraint must be a negative one on a vertex (u == v), "
                         f"got {Constraint(*arr[r1])}")  # fmt: skip
    a, b = arr[r1], arr[r2]
    raise ValueError(
        f"sipp: positive constraints on moves {int(a[U])}->{int(a[V])} [{a[T1]}, {a[T2]}] "
        f"and {int(b[U])}->{int(b[V])} [{b[T1]}, {b[T2]}] have overlapping windows; they "
        "must be disjoint unless one window of a move lies inside the other"
    )
