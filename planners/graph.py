"""Grids, roadmaps and the search graph the planner runs on.

A :class:`Grid` is a 2D (``(height, width)``, index ``(i, j)``, the reference's row and
column) or 3D (``(nx, ny, nz)``, index ``(i, j, k)``) boolean occupancy array with a metric
``cell_size`` and ``origin``: vertex ``(i, j[, k])`` sits at ``origin + cell_size * (i, j[, k])``.
A :class:`Roadmap` is a directed graph with 2D vertex coordinates.

:func:`build_graph` turns either into a :class:`Graph`: vertex coordinates (always 3D) and,
per vertex, the valid moves with their lengths. Grid moves by connectedness ``k``:

* 2D (the reference CCBS): k = 2: the 4 axis moves; 3: + 4 diagonals; 4: + 8 moves
  (1, 2); 5: + 16 moves (1, 3) and (2, 3): 32 in all.
* 3D: k = 2: the 6 axis moves; k >= 3: every primitive integer move (gcd of the
  components 1) whose largest component is at most k - 2 (26 for k = 3, 98 for k = 4).

A move is valid when its target is on the grid and free, and the agent's shape swept along
the segment overlaps no obstacle cell. The exact test (:func:`planners.geometry.
segment_hits_box`): an obstacle cell is the open cube of side ``cell_size`` centred on its
vertex; a disk of radius r (2D), or a vertical cylinder of radius r and height h (3D),
swept along the move overlaps it iff, on the part of the move where the vertical extents
overlap, the horizontal distance between the swept centre and the cell's square is below
r. Touching is allowed. Cells outside the grid are free space (the grid boundary is not a
wall); the move's end points must be on the grid. For r <= sqrt(2)/4 this equals the
reference's test on every move of k <= 5: a diagonal is blocked when either side cell is
an obstacle, a (1, 2) move when any of the four cells its corridor grazes is.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass, field
from functools import cached_property, reduce

import numpy as np

from mapf_jitcache import njit
from planners.geometry import Shape, valid_moves

MOVES_2D = {
    2: [(0, 1), (1, 0), (-1, 0), (0, -1)],
    3: [(1, 1), (1, -1), (-1, -1), (-1, 1)],
    4: [(1, 2), (2, 1), (2, -1), (1, -2), (-1, -2), (-2, -1), (-2, 1), (-1, 2)],
    5: [
        (1, 3), (2, 3), (3, 2), (3, 1), (3, -1), (3, -2), (2, -3), (1, -3),
        (-1, -3), (-2, -3), (-3, -2), (-3, -1), (-3, 1), (-3, 2), (-2, 3), (-1, 3),
    ],
}  # fmt: skip


def grid_moves(ndim: int, connectedness: int) -> np.ndarray:
    """Integer move vectors, shape (M, ndim), for a 2D or 3D grid."""
    if ndim == 2:
        if connectedness not in (2, 3, 4, 5):
            raise ValueError(f"connectedness for a 2D grid must be 2..5, got {connectedness}")
        moves = [m for k in range(2, connectedness + 1) for m in MOVES_2D[k]]
        return np.array(moves, dtype=np.int64)
    if ndim != 3:
        raise ValueError(f"grids are 2D or 3D, got {ndim} dimensions")
    if connectedness < 2:
        raise ValueError(f"connectedness for a 3D grid must be >= 2, got {connectedness}")
    if connectedness == 2:
        return np.array(
            [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)], dtype=np.int64
        )
    m = connectedness - 2
    rng = range(-m, m + 1)
    moves = [
        (a, b, c)
        for a in rng
        for b in rng
        for c in rng
        if (a, b, c) != (0, 0, 0) and reduce(math.gcd, (abs(a), abs(b), abs(c))) == 1
    ]
    return np.array(moves, dtype=np.int64)


@dataclass(frozen=True)
class Grid:
    """Boolean occupancy grid (True = obstacle), 2D ``(height, width)`` or 3D
    ``(nx, ny, nz)``; vertex ``idx`` sits at ``origin + cell_size * idx`` (metres)."""

    occupied: np.ndarray
    cell_size: float = 1.0
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    name: str = ""

    def __post_init__(self) -> None:
        occ = np.asarray(self.occupied, dtype=bool)
        if occ.ndim not in (2, 3) or occ.size == 0:
            raise ValueError(f"grid {self.name!r}: occupancy must be a non-empty 2D or 3D array")
        if not (self.cell_size > 0.0 and math.isfinite(self.cell_size)):
            raise ValueError(f"grid {self.name!r}: cell_size must be > 0, got {self.cell_size}")
        origin = tuple(float(v) for v in self.origin)
        if len(origin) != 3:
            raise ValueError(f"grid {self.name!r}: origin must have 3 components")
        occ = occ.copy()
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        object.__setattr__(self, "origin", origin)

    @property
    def ndim(self) -> int:
        """Number of grid dimensions (2 or 3)."""
        return self.occupied.ndim

    @property
    def shape(self) -> tuple[int, ...]:
        """Cells per axis of the occupancy array."""
        return self.occupied.shape

    def contains(self, idx: tuple[int, ...]) -> bool:
        """Whether cell index ``idx`` has the grid's dimension and lies on the grid."""
        return len(idx) == self.ndim and all(0 <= v < n for v, n in zip(idx, self.shape))

    def vertex_id(self, idx: tuple[int, ...]) -> int:
        """Flat (C-order) vertex id of cell ``idx``; ValueError when it is off the grid."""
        if not self.contains(idx):
            raise ValueError(f"grid {self.name!r}: cell {tuple(idx)} is off the grid {self.shape}")
        return int(np.ravel_multi_index(tuple(idx), self.shape))

    def index_of(self, vid: int) -> tuple[int, ...]:
        """Cell index of flat vertex id ``vid`` (the inverse of :meth:`vertex_id`)."""
        return tuple(int(v) for v in np.unravel_index(vid, self.shape))

    def position(self, idx: tuple[int, ...]) -> np.ndarray:
        """Metric position (3,) of vertex ``idx`` (z = origin z for 2D grids)."""
        p = np.array(self.origin, dtype=float)
        p[: self.ndim] += self.cell_size * np.asarray(idx, dtype=float)
        return p


@dataclass(frozen=True)
class Roadmap:
    """Directed graph with 2D vertex coordinates ``coords`` (V, 2) and ``edges`` (E, 2)."""

    coords: np.ndarray
    edges: np.ndarray
    name: str = ""

    def __post_init__(self) -> None:
        c = np.asarray(self.coords, dtype=float).reshape(-1, 2)
        e = np.asarray(self.edges, dtype=np.int64).reshape(-1, 2)
        if e.size and (e.min() < 0 or e.max() >= len(c)):
            raise ValueError(f"roadmap {self.name!r}: an edge names a vertex that does not exist")
        object.__setattr__(self, "coords", c)
        object.__setattr__(self, "edges", e)


@dataclass(frozen=True)
class Graph:
    """What the search runs on: vertex coordinates (V, 3) and the valid moves in CSR form:
    the moves out of vertex v go to ``targets[indptr[v]:indptr[v + 1]]`` and have the
    ``lengths`` (coordinate units) beside them."""

    coords: np.ndarray
    indptr: np.ndarray
    targets: np.ndarray
    lengths: np.ndarray
    source: Grid | Roadmap | None = field(default=None, compare=False)
    #: a grid graph's distinct move offsets on its lattice (M, 3), as
    #: :func:`planners.sipp.occupancy.near_table` reads them; None for a roadmap
    moves: np.ndarray | None = field(default=None, compare=False)

    @property
    def n_vertices(self) -> int:
        """Number of vertices V."""
        return len(self.coords)

    def out(self, v: int) -> tuple[np.ndarray, np.ndarray]:
        """(targets, lengths) of the moves out of vertex ``v``."""
        a, b = self.indptr[v], self.indptr[v + 1]
        return self.targets[a:b], self.lengths[a:b]

    @cached_property
    def neighbors(self) -> tuple[np.ndarray, ...]:
        """Per vertex the array of vertices one move away."""
        return tuple(np.split(self.targets, self.indptr[1:-1]))

    def edge_index(self, u: int, v: int) -> int:
        """Index of the move u -> v in the CSR arrays, -1 if there is no such move
        (targets are sorted within each vertex's row)."""
        indptr, targets = self._lists
        a, b = indptr[u], indptr[u + 1]
        k = bisect_left(targets, v, a, b)
        return k if k < b and targets[k] == v else -1

    @cached_property
    def _lists(self) -> tuple[list[int], list[int]]:
        """indptr and targets as Python lists, for fast scalar look-ups."""
        return self.indptr.tolist(), self.targets.tolist()

    def edge_length(self, u: int, v: int) -> float | None:
        """Length of the move u -> v, None if there is no such move."""
        e = self.edge_index(u, v)
        return float(self.lengths[e]) if e >= 0 else None


@njit(cache=True)
def find_edge(indptr, targets, u, v):
    """CSR index of the move u -> v (``targets`` sorted within each vertex's row), -1 if
    the graph has no such move; the compiled twin of :meth:`Graph.edge_index`."""
    lo = indptr[u]
    hi = indptr[u + 1]
    end = hi
    while lo < hi:
        mid = (lo + hi) // 2
        if targets[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    if lo < end and targets[lo] == v:
        return lo
    return -1


def _csr(n: int, src: np.ndarray, dst: np.ndarray, length: np.ndarray):
    order = np.lexsort((dst, src))
    src, dst, length = src[order], dst[order], length[order]
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.add.at(indptr, src + 1, 1)
    return np.cumsum(indptr), dst.astype(np.int64), length.astype(float)


def build_graph(world: Grid | Roadmap, connectedness: int = 2, shape: Shape | None = None) -> Graph:
    """The search graph of a grid (moves by connectedness, checked against obstacles with
    the swept ``shape``, default the reference's disk of radius sqrt(2)/4 cells) or of a
    roadmap (its edges, Euclidean lengths)."""
    if isinstance(world, Roadmap):
        coords = np.zeros((len(world.coords), 3))
        coords[:, :2] = world.coords
        src, dst = world.edges[:, 0], world.edges[:, 1]
        length = np.linalg.norm(coords[dst] - coords[src], axis=1)
        return Graph(coords, *_csr(len(coords), src, dst, length), world)
    shape = shape or Shape(math.sqrt(2.0) / 4.0 * world.cell_size)
    occ = world.occupied
    nd = world.ndim
    moves = grid_moves(nd, connectedness)
    idx = np.indices(occ.shape).reshape(nd, -1).T  # (V, nd), C order == vertex ids
    coords = np.zeros((len(idx), 3))
    coords[:, :nd] = idx * world.cell_size
    coords += np.array(world.origin)
    cs = world.cell_size
    occ3 = occ if nd == 3 else occ[:, :, None]
    moves3 = np.zeros((len(moves), 3), dtype=np.int64)
    moves3[:, :nd] = moves
    height = shape.height / cs if nd == 3 else math.inf
    ok = valid_moves(np.ascontiguousarray(occ3), moves3, shape.radius / cs, height)
    move_len = np.linalg.norm(moves, axis=1) * cs
    src, col = np.nonzero(ok)
    dst = np.ravel_multi_index(tuple((idx[src] + moves[col]).T), occ.shape)
    used = moves3[np.flatnonzero(np.bincount(col, minlength=len(moves3)))]  # the moves in use
    return Graph(coords, *_csr(len(idx), src, dst, move_len[col]), world, used)
