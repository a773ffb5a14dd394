"""SIPP's conflict-avoidance tie-break: the other agents' visits and which of them a move meets.

The conflict-avoidance tie-break (``avoid``) is what CBS implementations commonly do: of
the optimal paths, prefer one colliding with fewer of the other agents' current paths,
so that a re-plan does not trade one conflict for another at the same cost. Here "met"
is a cheap proxy for a collision, counted per other path (at most once each): being at a
vertex within ``window`` of another agent's stay there (for ever once parked at the
goal), waiting at a vertex another agent visits, or swapping a vertex pair head-on. Among
arrivals at a state at the same time the one meeting fewer paths is kept. Without
``avoid`` the search is exactly the plain one.

Those proxies only see agents at a shared vertex. Two moves crossing mid-edge (the
diagonals of a square at k = 3, knight moves at k >= 4) or a move passing an agent waiting
or parked at another vertex share none. On a grid graph, with ``reach`` > 0 (the
horizontal collision distance R, vertical H as in :mod:`planners.geometry`), every such
pair of actions is tested as far as the disks go: the closest horizontal approach of the
two straight motions over their common time below R, and their vertical gap somewhere
below H (3D). Which vertices can hold such an action depends only on the move's offset on
the lattice: :func:`near_table` lists them once per set of moves and R (the stencil), and
a search walks the visits of those vertices only. Roadmaps keep the vertex proxies (their
tie-break sees few exact ties; measured in ``benchmarks/RESULTS.md``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from mapf_jitcache import njit
from planners.geometry import EPS, GEOM_TOL, INF, _seg_seg_dist2


class Avoid(NamedTuple):
    """Other agents' paths for SIPP's conflict-avoidance tie-break: among paths of equal
    cost it returns one meeting these paths less often. Paths are packed as in CCBS's path
    arena: path p is rows offs[p] .. offs[p] + lens[p] - 1 of ``verts`` (vertex ids of the
    planning agent's graph) and ``times`` (s); the paths to avoid are ``pids`` but for
    ``pids[skip]`` (skip -1: all of them).
    ``window`` (s) is how long before and after an arrival another agent at the same vertex
    counts as met (about the time the two need to clear each other).

    The compiled search takes it as a plain tuple of these fields (:meth:`args`; numba
    types a plain tuple argument several times faster than a NamedTuple, and a CCBS
    search passes one per re-plan)."""

    verts: np.ndarray
    times: np.ndarray
    offs: np.ndarray
    lens: np.ndarray
    pids: np.ndarray
    skip: int
    window: float
    #: horizontal collision distance R (units) for the mid-edge test; 0: only the vertex
    #: proxies
    reach: float = 0.0
    #: vertical collision distance H (units; inf in 2D)
    height: float = INF

    def args(self) -> tuple:
        """The fields as the plain tuple the search takes (its ``avoid`` argument)."""
        return (self.verts, self.times, self.offs, self.lens, self.pids, int(self.skip),
                float(self.window), float(self.reach), float(self.height))  # fmt: skip


_NO_I = np.zeros(0, dtype=np.int64)
#: no paths to avoid (the ``avoid`` argument of a plain search, as :meth:`Avoid.args`)
NO_AVOID = (_NO_I, np.zeros(0), _NO_I, _NO_I, _NO_I, -1, 0.0, 0.0, INF)


#: side (lattice cells per axis) of the blocks the mid-edge test counts visits in, to skip
#: the stencil where no other agent is near (:func:`candidates`)
BLOCK = 8

#: no stencil (:func:`near_table`): the mid-edge test is off (the ``near`` argument)
NO_NEAR = (0, np.zeros(0, dtype=np.int64), np.zeros((0, 0), dtype=np.int64),
           np.zeros((0, 3), dtype=np.int64))  # fmt: skip


def lattice_dims(graph) -> np.ndarray:
    """The lattice (n0, n1, n2) of a grid graph (vertex id = ravelled cell index; a 2D grid
    has n2 = 1), or an empty array for a roadmap."""
    from planners.graph import Grid  # the graph module imports the geometry this uses

    src = getattr(graph, "source", None)
    if not isinstance(src, Grid):
        return np.zeros(0, dtype=np.int64)
    shape = tuple(src.occupied.shape) + ((1,) if src.ndim == 2 else ())
    return np.array(shape, dtype=np.int64)


def lattice_moves(graph, dims: np.ndarray) -> np.ndarray:
    """The distinct move offsets (M, 3) of a grid graph's edges on its lattice ``dims``
    (what :func:`planners.graph.build_graph` kept, else found from the edges)."""
    if getattr(graph, "moves", None) is not None:
        return np.asarray(graph.moves, dtype=np.int64).reshape(-1, 3)
    src = np.repeat(np.arange(graph.n_vertices), np.diff(graph.indptr))
    d = np.stack(np.unravel_index(graph.targets, tuple(dims)), axis=1) - np.stack(
        np.unravel_index(src, tuple(dims)), axis=1
    )
    n = int(dims.max())
    w = 2 * n + 1  # each component in [-n, n]: one integer key per offset
    key = ((d[:, 0] + n) * w + d[:, 1] + n) * w + d[:, 2] + n
    _, first = np.unique(key, return_index=True)
    return d[first].astype(np.int64)


#: stencils made so far, by (moves, cell, R, H): a process solving many problems on
#: grids of one kind makes each once (:func:`near_table`)
_NEAR_CACHE: dict[tuple, tuple] = {}
#: the most stencils kept (each a few kB to a few MB)
NEAR_CACHE_SIZE = 64


def near_table(moves: np.ndarray, cell: float, R: float, H: float) -> tuple:
    """The mid-edge test's stencil for a lattice of pitch ``cell`` with the move offsets
    ``moves`` (M, 3) and collision distances R, H (graph units): (dm, type_of, member,
    uni). Action type 0 is a stay, type 1 + m the move ``moves[m]``; ``type_of`` maps an
    offset (dx, dy, dz), each in [-dm, dm], to its type (index ((dx + dm) * w + dy + dm)
    * w + dz + dm, w = 2 dm + 1; -1: not a move). An action's stencil is the set of
    offsets, from its start, of the vertices other than its ends with a stay or a move
    out (not onto its ends) that comes horizontally closer than R to it, with vertical
    ranges closer than H: only those vertices' visits can meet it mid-edge. ``uni``
    (U, 3) is the union of the stencils of every action out of a vertex (its moves and the
    stays at either end), relative to it; ``member[a, u]`` has bit 1 when row u of uni is
    in the stencil of type a, bit 2 when it is in that of the stay at the end of an action
    of type a."""
    if not (R > 0.0 and cell > 0.0):
        raise ValueError(f"near_table: R and cell must be > 0, got R={R!r}, cell={cell!r}")
    moves = np.ascontiguousarray(moves, dtype=np.int64).reshape(-1, 3)
    key = (moves.tobytes(), float(cell), float(R), float(H))
    got = _NEAR_CACHE.get(key)
    if got is None:
        dm = int(np.abs(moves).max()) if len(moves) else 0
        got = _near_table(moves, dm, float(cell), float(R), float(H))
        if len(_NEAR_CACHE) >= NEAR_CACHE_SIZE:
            _NEAR_CACHE.pop(next(iter(_NEAR_CACHE)))
        _NEAR_CACHE[key] = got
    return got


@njit(cache=True)
def _near_table(moves, dm, cell, R, H):
    """:func:`near_table`'s loops."""
    w = 2 * dm + 1
    n_types = moves.shape[0] + 1
    acts = np.zeros((n_types, 3), dtype=np.int64)
    acts[1:] = moves
    type_of = np.full(w * w * w, -1, dtype=np.int64)
    for a in range(n_types):
        d = acts[a]
        type_of[((d[0] + dm) * w + d[1] + dm) * w + d[2] + dm] = a
    reach = int(math.ceil(R / cell)) + 1
    span = 2 * dm + reach  # a candidate's offset from the action's start, per axis
    z_span = span if np.any(moves[:, 2] != 0) else 0  # a 2D lattice has no third axis
    ptr = np.zeros(n_types + 1, dtype=np.int64)
    found = np.empty((n_types * (2 * span + 1) ** 2 * (2 * z_span + 1), 3), dtype=np.int64)
    n = 0
    r2 = (R - GEOM_TOL) ** 2
    for a in range(n_types):
        d = acts[a]
        for ox in range(-span, span + 1):
            for oy in range(-span, span + 1):
                for oz in range(-z_span, z_span + 1):
                    if (ox == 0 and oy == 0 and oz == 0) or (
                        ox == d[0] and oy == d[1] and oz == d[2]
                    ):
                        continue  # the action's own ends: the proxies' case
                    hit = False
                    for b in range(n_types):
                        e = acts[b]
                        ex, ey, ez = ox + e[0], oy + e[1], oz + e[2]
                        if (ex == 0 and ey == 0 and ez == 0) or (
                            ex == d[0] and ey == d[1] and ez == d[2]
                        ):
                            continue  # a move onto the action's ends shares a vertex
                        d2 = _seg_seg_dist2(0.0, 0.0, d[0] * cell, d[1] * cell, ox * cell,
                                            oy * cell, ex * cell, ey * cell)  # fmt: skip
                        if d2 >= r2:
                            continue
                        # the vertical ranges of the two segments closer than H
                        a_lo, a_hi = min(0, d[2]) * cell, max(0, d[2]) * cell
                        b_lo, b_hi = min(oz, ez) * cell, max(oz, ez) * cell
                        if max(b_lo - a_hi, a_lo - b_hi) < H - GEOM_TOL:
                            hit = True
                            break
                    if hit:
                        found[n, 0], found[n, 1], found[n, 2] = ox, oy, oz
                        n += 1
        ptr[a + 1] = n
    out = found[:n].copy()
    # every vertex near any action out of the start vertex: the stencils of the moves and
    # of the stays at either end
    cand = np.empty((out.shape[0] * (1 + n_types), 3), dtype=np.int64)
    m = 0
    for q in range(out.shape[0]):
        cand[m] = out[q]
        m += 1
    for a in range(n_types):
        for q in range(ptr[0], ptr[1]):
            cand[m] = out[q] + acts[a]
            m += 1
    uni = _unique_rows(cand[:m])
    # per stencil offset its row in uni; per action type and offset of the stay's stencil
    # the row in uni of that offset from the action's end (a stay there at the goal)
    off_u = np.empty(out.shape[0], dtype=np.int64)
    for q in range(out.shape[0]):
        off_u[q] = _row_of(uni, out[q, 0], out[q, 1], out[q, 2])
    n_stay = ptr[1] - ptr[0]
    park_u = np.empty((n_types, n_stay), dtype=np.int64)
    for a in range(n_types):
        for q in range(n_stay):
            o = out[ptr[0] + q] + acts[a]
            park_u[a, q] = _row_of(uni, o[0], o[1], o[2])
    # per action type and row of uni: 1 if in the type's stencil from its start, 2 if in
    # the stencil of the stay at its end
    member = np.zeros((n_types, uni.shape[0]), dtype=np.int64)
    for a in range(n_types):
        for q in range(ptr[a], ptr[a + 1]):
            member[a, off_u[q]] |= 1
        for q in range(n_stay):
            member[a, park_u[a, q]] |= 2
    return dm, type_of, member, uni


@njit(cache=True)
def _row_of(a, x, y, z):
    """The index of row (x, y, z) in the integer array ``a`` (n, 3); -1 if absent."""
    for i in range(a.shape[0]):
        if a[i, 0] == x and a[i, 1] == y and a[i, 2] == z:
            return i
    return -1


@njit(cache=True)
def _unique_rows(a):
    """The distinct rows of the integer array ``a`` (n, 3), in first-seen order."""
    keep = np.zeros(a.shape[0], dtype=np.bool_)
    n = 0
    for i in range(a.shape[0]):
        dup = False
        for j in range(i):
            if keep[j] and a[j, 0] == a[i, 0] and a[j, 1] == a[i, 1] and a[j, 2] == a[i, 2]:
                dup = True
                break
        if not dup:
            keep[i] = True
            n += 1
    out = np.empty((n, 3), dtype=np.int64)
    k = 0
    for i in range(a.shape[0]):
        if keep[i]:
            out[k] = a[i]
            k += 1
    return out


class Visits(NamedTuple):
    """The other agents' visits (:func:`occupancy`): per maximal stay at a vertex its
    vertex ``v``, arrival ``lo``, departure ``hi`` (s; inf at the path's end), next vertex
    ``nxt`` (-1 at the end), a ``link`` to the vertex's previous visit (-1: none) and a
    ``bit`` for its path (bit q % 62 for pids[q]); ``head[x]`` (V,) is vertex x's last
    visit (-1: none; all -1 between searches); ``window`` as in :class:`Avoid`. No visits:
    a plain search.

    For the mid-edge test (``reach`` > 0, a stencil): ``arr`` the arrival at ``nxt`` (s),
    the vertices' ``coords``, the lattice ``dims`` (:func:`lattice_dims`) and the
    stencil's ``dm``, ``type_of``, ``member`` and ``uni`` (:func:`near_table`), uni's rows
    as vertex id offsets ``uni_lin`` and its reach per axis ``span``, the visits per block
    ``blk`` (:data:`BLOCK`) and each vertex's block ``vblock``; the first ``n_cand[0]`` of
    ``cand`` are the visits near the vertex being expanded, at the rows ``cand_u`` of uni,
    the first ``n_cand[1]`` of them those starting within the gather's horizon
    (:func:`candidates`)."""

    head: np.ndarray
    v: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    nxt: np.ndarray
    link: np.ndarray
    bit: np.ndarray
    window: float
    arr: np.ndarray
    coords: np.ndarray
    dims: np.ndarray
    dm: int
    type_of: np.ndarray
    member: np.ndarray
    uni: np.ndarray
    uni_lin: np.ndarray
    span: np.ndarray
    blk: np.ndarray
    vblock: np.ndarray
    cand: np.ndarray
    cand_u: np.ndarray
    n_cand: np.ndarray
    reach: float
    height: float


@njit(cache=True)
def occupancy(avoid, head, coords, dims, near, blk, vblock):
    """The visits (:class:`Visits`) of the paths of ``avoid`` (:class:`Avoid`), linked per
    vertex through the workspace's ``head``; for the mid-edge test the graph's vertex
    ``coords``, lattice ``dims``, the stencil ``near`` (:func:`near_table`; off when it
    is empty, :data:`NO_NEAR`), the workspace's visit counts per block ``blk``
    (:func:`block_count`; all 0 between searches) and each vertex's block ``vblock``
    (:func:`vertex_blocks`)."""
    a = Avoid(*avoid)
    verts, times, offs, lens, pids, skip = a.verts, a.times, a.offs, a.lens, a.pids, a.skip
    total = 0
    for q in range(pids.shape[0]):
        if q != skip:
            total += lens[pids[q]]
    rv = np.empty(total, dtype=np.int64)
    lo = np.empty(total)
    hi = np.empty(total)
    nxt = np.empty(total, dtype=np.int64)
    arr = np.empty(total)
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
            arr[m] = INF if j == n - 1 else times[s + j + 1]
            link[m] = head[x]
            bit[m] = np.int64(1) << (q % 62)
            head[x] = m
            m += 1
            i = j + 1
    dm, type_of, member, uni = near
    reach = a.reach if (dims.shape[0] == 3 and uni.shape[0] > 0) else 0.0
    if reach > 0.0:
        for r in range(m):
            blk[vblock[rv[r]]] += 1
    # the stencil's offsets as vertex id offsets, and how far it reaches per axis
    uni_lin = np.empty(uni.shape[0], dtype=np.int64)
    span = np.zeros(3, dtype=np.int64)
    if dims.shape[0] == 3:
        for q in range(uni.shape[0]):
            uni_lin[q] = (uni[q, 0] * dims[1] + uni[q, 1]) * dims[2] + uni[q, 2]
            for d in range(3):
                span[d] = max(span[d], abs(uni[q, d]))
    cand = np.empty(m, dtype=np.int64)
    cand_u = np.empty(m, dtype=np.int64)
    n_cand = np.zeros(2, dtype=np.int64)
    return Visits(head, rv[:m], lo[:m], hi[:m], nxt[:m], link[:m], bit[:m], a.window, arr[:m],
                  coords, dims, dm, type_of, member, uni, uni_lin, span, blk, vblock, cand,
                  cand_u, n_cand, reach, a.height)  # fmt: skip


def block_count(dims: np.ndarray) -> int:
    """The number of :data:`BLOCK`-sided blocks over a lattice ``dims`` (0: a roadmap)."""
    if dims.shape[0] == 0:
        return 0
    return int(np.prod([-(-int(n) // BLOCK) for n in dims]))


def vertex_blocks(dims: np.ndarray) -> np.ndarray:
    """Each lattice vertex's block (:data:`BLOCK`; blocks in C order over the lattice
    ``dims``); empty for a roadmap."""
    if dims.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    idx = np.indices(tuple(int(n) for n in dims)).reshape(3, -1) // BLOCK
    nb = [-(-int(n) // BLOCK) for n in dims]
    return ((idx[0] * nb[1] + idx[1]) * nb[2] + idx[2]).astype(np.int64)


@njit(cache=True)
def clear(vis):
    """Reset the workspace's per-vertex heads and block counts the visits ``vis`` set."""
    for r in range(vis.v.shape[0]):
        vis.head[vis.v[r]] = -1
    if vis.reach > 0.0:
        for r in range(vis.v.shape[0]):
            vis.blk[vis.vblock[vis.v[r]]] = 0


@njit(cache=True, inline="always")
def _closer(p0, p1, s0, e0, q0, q1, s1, e1, R, H):
    """Whether an action from p0 (at s0) to p1 (at e0) and one from q0 (at s1) to q1 (at
    e1), each a straight constant-speed motion (a stay when its ends are equal; e = inf: for
    ever), come horizontally closer than R at some common time and vertically closer than
    H at some common time (the test of :class:`Visits` for actions sharing no vertex)."""
    lo = max(s0, s1)
    hi = min(e0, e1)
    if hi - lo <= EPS:
        return False
    # each position at time lo and its velocity (a stay has none; inf durations are stays)
    vx0 = vy0 = vz0 = 0.0
    if e0 < INF and e0 - s0 > EPS:
        f = 1.0 / (e0 - s0)
        vx0, vy0, vz0 = (p1[0] - p0[0]) * f, (p1[1] - p0[1]) * f, (p1[2] - p0[2]) * f
    vx1 = vy1 = vz1 = 0.0
    if e1 < INF and e1 - s1 > EPS:
        f = 1.0 / (e1 - s1)
        vx1, vy1, vz1 = (q1[0] - q0[0]) * f, (q1[1] - q0[1]) * f, (q1[2] - q0[2]) * f
    dx = p0[0] + vx0 * (lo - s0) - q0[0] - vx1 * (lo - s1)
    dy = p0[1] + vy0 * (lo - s0) - q0[1] - vy1 * (lo - s1)
    dz = p0[2] + vz0 * (lo - s0) - q0[2] - vz1 * (lo - s1)
    ux, uy, uz = vx0 - vx1, vy0 - vy1, vz0 - vz1
    span = hi - lo  # may be inf (two stays for ever; then u = 0)
    uu = ux * ux + uy * uy
    t = 0.0
    if uu > 0.0:
        t = min(max(-(dx * ux + dy * uy) / uu, 0.0), span)
    cx, cy = dx + ux * t, dy + uy * t
    r = R - GEOM_TOL
    if cx * cx + cy * cy >= r * r:
        return False
    if H == INF:
        return True
    # the smallest vertical gap over the common time: at an end, or 0 where dz crosses 0
    if uz == 0.0:
        return abs(dz) < H - GEOM_TOL
    z_end = dz + uz * span
    if dz * z_end <= 0.0:
        return True
    return min(abs(dz), abs(z_end)) < H - GEOM_TOL


@njit(cache=True)
def candidates(vis, v, t, t_hi):
    """Gather into ``vis.cand`` (rows of uni in ``vis.cand_u``) the visits at the vertices
    of the stencil ``uni`` around v that end after t (no action out of v starting at t or
    later can meet the others): ``vis.n_cand[0]`` of them, the first ``vis.n_cand[1]``
    those starting before ``t_hi`` (the only ones an action ending by then can meet)."""
    head, link, hi, arr, cand, cand_u = vis.head, vis.link, vis.hi, vis.arr, vis.cand, vis.cand_u
    dims, uni, span, blk = vis.dims, vis.uni, vis.span, vis.blk
    n1, n2 = dims[1], dims[2]
    a0, a1, a2 = v // (n1 * n2), (v // n2) % n1, v % n2
    vis.n_cand[0] = 0
    vis.n_cand[1] = 0
    # no visit in the blocks the stencil reaches: nothing to gather
    b1 = (n1 + BLOCK - 1) // BLOCK
    b2 = (n2 + BLOCK - 1) // BLOCK
    any_near = False
    for i in range(max(0, a0 - span[0]) // BLOCK, min(dims[0] - 1, a0 + span[0]) // BLOCK + 1):
        for j in range(max(0, a1 - span[1]) // BLOCK, min(n1 - 1, a1 + span[1]) // BLOCK + 1):
            for k in range(max(0, a2 - span[2]) // BLOCK, min(n2 - 1, a2 + span[2]) // BLOCK + 1):
                if blk[(i * b1 + j) * b2 + k] > 0:
                    any_near = True
    if not any_near:
        return
    inside = (a0 >= span[0] and a0 < dims[0] - span[0] and a1 >= span[1]
              and a1 < n1 - span[1] and a2 >= span[2] and a2 < n2 - span[2])  # fmt: skip
    lin = vis.uni_lin
    n = 0
    for q in range(uni.shape[0]):
        if inside:
            r = head[v + lin[q]]  # no bounds to check away from the lattice's faces
        else:
            c0, c1, c2 = a0 + uni[q, 0], a1 + uni[q, 1], a2 + uni[q, 2]
            if c0 < 0 or c0 >= dims[0] or c1 < 0 or c1 >= n1 or c2 < 0 or c2 >= n2:
                continue
            r = head[(c0 * n1 + c1) * n2 + c2]
        while r >= 0:
            if hi[r] > t or arr[r] > t:
                cand[n] = r
                cand_u[n] = q
                n += 1
            r = link[r]
    vis.n_cand[0] = n
    # the ones starting before t_hi first
    lo = vis.lo
    k = 0
    for c in range(n):
        if lo[cand[c]] < t_hi:
            cand[k], cand[c] = cand[c], cand[k]
            cand_u[k], cand_u[c] = cand_u[c], cand_u[k]
            k += 1
    vis.n_cand[1] = k


@njit(cache=True)
def mid_edge(vis, v, w, g, dep, arr, parked, mask, t_hi):
    """The bits of the paths with an action that comes closer than the visits' reach
    (:func:`_closer`) to one of the move's actions without sharing a vertex with that
    action: the wait at v from g to dep, the move to w from dep to arr, and (``parked``) the
    stay at w from arr for ever; only the visits gathered for v (:func:`candidates`) in the stencil
    of each action are looked at, and paths already in ``mask`` are not tested again."""
    found = np.int64(0)
    # a move ending by t_hi (the gather's horizon) that is not parked meets only the
    # visits starting before it
    n_cand = vis.n_cand[1] if (arr <= t_hi and not parked) else vis.n_cand[0]
    if n_cand == 0:
        return found  # no other agent near v (the common case on a large map)
    coords, cand, cand_u, member = vis.coords, vis.cand, vis.cand_u, vis.member
    rv, lo, hi, nxt, t_arr, bit = vis.v, vis.lo, vis.hi, vis.nxt, vis.arr, vis.bit
    dims, dm, type_of = vis.dims, vis.dm, vis.type_of
    R, H = vis.reach, vis.height
    n1, n2 = dims[1], dims[2]
    wd = 2 * dm + 1
    d0 = w // (n1 * n2) - v // (n1 * n2)
    d1 = (w // n2) % n1 - (v // n2) % n1
    d2 = w % n2 - v % n2
    kind = type_of[((d0 + dm) * wd + d1 + dm) * wd + d2 + dm]
    for part in range(3):
        if part == 0:
            if not dep > g:
                continue
            x0, x1, s0, e0, row, want = v, v, g, dep, 0, 1
        elif part == 1:
            x0, x1, s0, e0, row, want = v, w, dep, arr, kind, 1
        else:
            if not parked:
                continue
            x0, x1, s0, e0, row, want = w, w, arr, INF, kind, 2
        p0, p1 = coords[x0], coords[x1]
        # the action's horizontal box grown by R: nothing outside it comes closer than R
        bx0, bx1 = min(p0[0], p1[0]) - R, max(p0[0], p1[0]) + R
        by0, by1 = min(p0[1], p1[1]) - R, max(p0[1], p1[1]) + R
        for c in range(n_cand):
            if not member[row, cand_u[c]] & want:
                continue
            r = cand[c]
            b = bit[r]
            if (mask | found) & b:
                continue
            x = rv[r]
            if x == x0 or x == x1:
                continue  # the action's own vertex: the proxies' case
            px = coords[x]
            # the stay at x, then the move on from it
            if lo[r] < e0 and hi[r] > s0 and bx0 < px[0] < bx1 and by0 < px[1] < by1:
                if _closer(p0, p1, s0, e0, px, px, lo[r], hi[r], R, H):
                    found |= b
                    continue
            y = nxt[r]
            if y >= 0 and y != x0 and y != x1 and hi[r] < e0 and t_arr[r] > s0:
                py = coords[y]
                if (max(px[0], py[0]) > bx0 and min(px[0], py[0]) < bx1
                        and max(px[1], py[1]) > by0 and min(px[1], py[1]) < by1):  # fmt: skip
                    if _closer(p0, p1, s0, e0, px, py, hi[r], t_arr[r], R, H):
                        found |= b
    return found


@njit(cache=True, inline="always")  # per generated node: no call passing the visits
def meetings(vis, v, w, g, dep, arr, c, parked):
    """The bits (:class:`Visits`) of the paths that a move meets which waits at v from g
    (s), leaves at dep and reaches w at arr, taking c: visits of v during the wait, visits of
    w within ``window`` of the arrival (from then on for ever when the agent is ``parked``
    there), and visits of w that leave for v while this move runs (a head-on swap); with a
    reach, also the actions sharing no vertex with the wait, the move or the stay at the
    goal that come too close (:func:`mid_edge`, over the candidates gathered for v)."""
    head, link, lo, hi, nxt, bit = vis.head, vis.link, vis.lo, vis.hi, vis.nxt, vis.bit
    window = vis.window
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
def popcount(x):
    """The number of set bits of x (>= 0)."""
    n = 0
    while x != 0:
        x &= x - 1
        n += 1
    return n
