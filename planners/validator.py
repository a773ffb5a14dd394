"""An independent plan validator: timing, speed, obstacle clearance, pairwise separation.

It shares no collision code with the planner (nothing from :mod:`planners.geometry` is used)
so that it can catch the planner's mistakes. Conventions (the same as the planner's):

* An agent is a vertical cylinder of radius r and full height h centred on its position
  (a 2D disk has h = inf). Two agents collide when ``|dxy| < r_a + r_b - tol`` and
  ``|dz| < (h_a + h_b) / 2 - tol``: touching (within ``tol``) is not a collision.
* Motion between waypoints is linear in time; before its first waypoint an agent is at its
  first position, after its last one it stays at its goal forever.
* An obstacle cell of a :class:`~planners.graph.Grid` is the open cube of side
  ``cell_size`` centred on its vertex (``origin + cell_size * idx``); on 2D grids it is an
  infinite vertical prism. An agent hits it when its cylinder overlaps it by more than
  ``tol`` in both the horizontal and the vertical direction. Roadmaps have no obstacles.

Method. Agents: every pair of segments of two agents whose time windows overlap is a piece
on which both move linearly; the horizontal squared distance is a quadratic in t and the
vertical distance is linear, so the first instant of violation on the piece has a closed
form. The pieces are enumerated with a sort-and-sweep over segment start times, and
evaluated with numpy in chunks. Obstacles: each segment is cut into sub-segments no longer
than a cell, the occupied cells near each sub-segment are gathered, and the first entry of
the centre into the cell grown by the cylinder (a rounded box: two slabs and four corner
disks horizontally, a slab vertically) is found in closed form.

Units: metres and seconds (or cells and unit speed for the reference benchmarks).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from planners.graph import Grid, Roadmap
from planners.plan import Plan

#: Upper bound on the number of segment pairs evaluated at once (memory ~ 40 arrays of this).
CHUNK = 200_000


@dataclass(frozen=True)
class Violation:
    """One violation. ``time`` (s) is its first instant; ``distance_xy`` and ``distance_z``
    (m) are the horizontal and vertical distances at ``closest_time`` (s), the deepest
    point of the violating piece (for 'plan' violations: the length of the offending move
    and 0). ``cell`` is the obstacle cell for kind 'obstacle'."""

    kind: str  # 'agents' | 'obstacle' | 'plan'
    agents: tuple[int, ...]
    names: tuple[str, ...]
    time: float
    distance_xy: float
    distance_z: float
    message: str
    closest_time: float = math.nan
    cell: tuple[int, ...] | None = None


@dataclass(frozen=True)
class ValidationReport:
    """``ok`` when no violation was found; ``first`` the earliest violation in time;
    ``violations`` all found, sorted by time: one per agent pair, one per agent and obstacle
    cell, one per offending segment."""

    ok: bool
    first: Violation | None
    violations: tuple[Violation, ...]

    def __bool__(self) -> bool:
        return self.ok


# ============================================================================ segments
@dataclass
class _Segments:
    """All agents' linear pieces covering [t_lo, t_hi] (positive durations only)."""

    agent: np.ndarray  # (S,) int
    ts: np.ndarray  # (S,) start time
    te: np.ndarray  # (S,) end time
    p0: np.ndarray  # (S, 3) position at ts
    v: np.ndarray  # (S, 3) velocity


def _segments(plan: Plan) -> _Segments:
    firsts = [float(w[0, 0]) for w in plan.waypoints]
    lasts = [float(w[-1, 0]) for w in plan.waypoints]
    t_lo, t_hi = min(firsts), max(lasts)
    if t_hi <= t_lo:  # nobody moves: one static piece
        t_hi = t_lo + 1.0
    agent, ts, te, p0, p1 = [], [], [], [], []
    for a, wp in enumerate(plan.waypoints):
        t = np.concatenate([[t_lo], wp[:, 0], [t_hi]])
        p = np.concatenate([wp[:1, 1:], wp[:, 1:], wp[-1:, 1:]])
        keep = np.diff(t) > 0.0
        agent.append(np.full(int(keep.sum()), a))
        ts.append(t[:-1][keep])
        te.append(t[1:][keep])
        p0.append(p[:-1][keep])
        p1.append(p[1:][keep])
    ts_a = np.concatenate(ts)
    te_a = np.concatenate(te)
    p0_a = np.concatenate(p0)
    v = (np.concatenate(p1) - p0_a) / (te_a - ts_a)[:, None]
    return _Segments(np.concatenate(agent), ts_a, te_a, p0_a, v)


# ============================================================================ plan checks
def _plan_violations(plan: Plan, max_speed: float | None, speed_tol: float) -> list[Violation]:
    out = []
    for a, wp in enumerate(plan.waypoints):
        name = plan.agents[a]
        dt = np.diff(wp[:, 0])
        dist = np.linalg.norm(np.diff(wp[:, 1:], axis=0), axis=1)
        for k in np.flatnonzero(dt < 0.0):
            out.append(
                Violation(
                    "plan",
                    (a,),
                    (name,),
                    float(wp[k, 0]),
                    float(dist[k]),
                    0.0,
                    f"agent {name!r}: waypoint {k + 1} at t = {wp[k + 1, 0]} s is "
                    f"earlier than waypoint {k} at t = {wp[k, 0]} s",
                )
            )
        for k in np.flatnonzero((dt == 0.0) & (dist > 0.0)):
            out.append(
                Violation(
                    "plan",
                    (a,),
                    (name,),
                    float(wp[k, 0]),
                    float(dist[k]),
                    0.0,
                    f"agent {name!r}: a jump of {dist[k]:.6g} m in zero time at "
                    f"t = {wp[k, 0]} s (waypoints {k}, {k + 1})",
                )
            )
        if max_speed is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                speed = np.where(dt > 0.0, dist / np.where(dt > 0.0, dt, 1.0), 0.0)
            for k in np.flatnonzero(speed > max_speed * (1.0 + speed_tol)):
                out.append(
                    Violation(
                        "plan",
                        (a,),
                        (name,),
                        float(wp[k, 0]),
                        float(dist[k]),
                        0.0,
                        f"agent {name!r}: speed {speed[k]:.9g} m/s > max "
                        f"{max_speed:.9g} m/s on t = [{wp[k, 0]}, {wp[k + 1, 0]}] s",
                    )
                )
    return out


# ============================================================================ agent pairs
def _piece_pairs(seg: _Segments) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) of segments of different agents whose time windows overlap with
    positive length, each pair once, with ts[i] <= ts[j]."""
    order = np.argsort(seg.ts, kind="stable")
    ts = seg.ts[order]
    te = seg.te[order]
    hi = np.searchsorted(ts, te, side="left")  # j with ts_j < te_i
    idx = np.arange(len(ts))
    count = np.maximum(hi - idx - 1, 0)
    total = int(count.sum())
    i_rep = np.repeat(idx, count)
    starts = np.cumsum(count) - count
    j_rep = i_rep + 1 + (np.arange(total) - np.repeat(starts, count))
    i_seg, j_seg = order[i_rep], order[j_rep]
    keep = seg.agent[i_seg] != seg.agent[j_seg]
    return i_seg[keep], j_seg[keep]


def _pair_pieces(
    seg: _Segments, i: np.ndarray, j: np.ndarray, rad: np.ndarray, hgt: np.ndarray, tol: float
) -> tuple[np.ndarray, ...]:
    """Evaluate pieces (i, j) in closed form. Returns (colliding mask, entry time, closest
    time, horizontal distance, vertical distance at the closest time)."""
    lo = np.maximum(seg.ts[i], seg.ts[j])
    length = np.minimum(seg.te[i], seg.te[j]) - lo
    d0 = (seg.p0[i] + seg.v[i] * (lo - seg.ts[i])[:, None]) - (
        seg.p0[j] + seg.v[j] * (lo - seg.ts[j])[:, None]
    )
    w = seg.v[i] - seg.v[j]
    ai, aj = seg.agent[i], seg.agent[j]
    thr_xy = rad[ai] + rad[aj] - tol
    thr_z = 0.5 * (hgt[ai] + hgt[aj]) - tol
    # vertical window (open) in s = t - lo, intersected with [0, length]; a vertical speed
    # so small that the quotient overflows is a window of infinite extent, as it should be
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        z1 = (-thr_z - d0[:, 2]) / w[:, 2]
        z2 = (thr_z - d0[:, 2]) / w[:, 2]
    flat = w[:, 2] == 0.0
    inside_flat = np.abs(d0[:, 2]) < thr_z
    s_lo = np.where(flat, np.where(inside_flat, -np.inf, np.inf), np.minimum(z1, z2))
    s_hi = np.where(flat, np.where(inside_flat, np.inf, -np.inf), np.maximum(z1, z2))
    infinite = np.isinf(thr_z)
    s_lo = np.where(infinite, -np.inf, s_lo)
    s_hi = np.where(infinite, np.inf, s_hi)
    vert_ok = (s_lo < length) & (s_hi > 0.0) & (thr_z > 0.0) & (thr_xy > 0.0)
    lower = np.where(vert_ok, np.maximum(s_lo, 0.0), 0.0)
    upper = np.where(vert_ok, np.minimum(s_hi, length), 0.0)
    # horizontal: f(s) = a s^2 + 2 b s + c < 0
    a = w[:, 0] ** 2 + w[:, 1] ** 2
    b = d0[:, 0] * w[:, 0] + d0[:, 1] * w[:, 1]
    c = d0[:, 0] ** 2 + d0[:, 1] ** 2 - thr_xy**2
    moving = a > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        s_star = np.where(moving, -b / np.where(moving, a, 1.0), 0.0)
    s_close = np.clip(s_star, lower, np.maximum(lower, upper))
    f_min = (a * s_close + 2.0 * b) * s_close + c
    hit = vert_ok & (f_min < 0.0)
    disc = np.maximum(b * b - a * c, 0.0)
    sq = np.sqrt(disc)
    with np.errstate(divide="ignore", invalid="ignore"):
        # smaller root of a s^2 + 2 b s + c, in the cancellation-free form
        r1 = np.where(b >= 0.0, (-b - sq) / np.where(moving, a, 1.0), c / (-b + sq))
    r1 = np.where(moving, r1, -np.inf)
    entry = np.maximum(lower, np.nan_to_num(r1, nan=-np.inf))
    entry = np.minimum(entry, s_close)  # the root is never past the deepest point
    dxy = np.hypot(d0[:, 0] + w[:, 0] * s_close, d0[:, 1] + w[:, 1] * s_close)
    dz = np.abs(d0[:, 2] + w[:, 2] * s_close)
    return hit, lo + entry, lo + s_close, dxy, dz


def _agent_violations(plan: Plan, seg: _Segments, shapes, tol: float) -> list[Violation]:
    rad = np.array([s.radius for s in shapes], dtype=float)
    hgt = np.array([s.height for s in shapes], dtype=float)
    i_all, j_all = _piece_pairs(seg)
    found = []
    for k0 in range(0, len(i_all), CHUNK):
        i, j = i_all[k0 : k0 + CHUNK], j_all[k0 : k0 + CHUNK]
        hit, t_in, t_close, dxy, dz = _pair_pieces(seg, i, j, rad, hgt, tol)
        if hit.any():
            a, b = seg.agent[i[hit]], seg.agent[j[hit]]
            key = np.minimum(a, b) * plan.n_agents + np.maximum(a, b)
            found.append(np.stack([key, t_in[hit], t_close[hit], dxy[hit], dz[hit]], axis=1))
    best: dict[tuple[int, int], tuple] = {}
    if found:
        rows = np.concatenate(found)
        rows = rows[np.lexsort((rows[:, 1], rows[:, 0]))]
        first = np.concatenate([[True], rows[1:, 0] != rows[:-1, 0]])
        for key, t_in, t_close, dxy, dz in rows[first]:
            a, b = divmod(int(key), plan.n_agents)
            best[(a, b)] = (float(t_in), float(t_close), float(dxy), float(dz))
    out = []
    for (a, b), (t_in, t_close, dxy, dz) in best.items():
        na, nb = plan.agents[a], plan.agents[b]
        r = shapes[a].radius + shapes[b].radius
        h = 0.5 * (shapes[a].height + shapes[b].height)
        out.append(
            Violation(
                "agents",
                (a, b),
                (na, nb),
                t_in,
                dxy,
                dz,
                f"agents {na!r} and {nb!r} collide from t = {t_in:.9g} s: at "
                f"t = {t_close:.9g} s |dxy| = {dxy:.9g} < {r:.9g} m and |dz| = "
                f"{dz:.9g} < {h:.9g} m",
                t_close,
            )
        )
    return out


# ============================================================================ obstacles
def _interval_entry(a_lo, a_hi, lo, hi):
    """First point of the open interval (a_lo, a_hi) within [lo, hi]; inf when empty."""
    ok = (a_lo < hi) & (a_hi > lo) & (a_lo < a_hi)
    return np.where(ok, np.maximum(a_lo, lo), np.inf)


def _slab(x0, vx, lo_b, hi_b):
    """Open parameter interval where x0 + vx s lies in (lo_b, hi_b)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s1 = (lo_b - x0) / vx
        s2 = (hi_b - x0) / vx
    flat = vx == 0.0
    inside = (x0 > lo_b) & (x0 < hi_b)
    a = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(s1, s2))
    b = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(s1, s2))
    return a, b


def _disk(x0, y0, vx, vy, cx, cy, r):
    """Open parameter interval where (x0 + vx s, y0 + vy s) is within r of (cx, cy)."""
    dx, dy = x0 - cx, y0 - cy
    a = vx * vx + vy * vy
    b = dx * vx + dy * vy
    c = dx * dx + dy * dy - r * r
    disc = b * b - a * c
    moving = a > 0.0
    sq = np.sqrt(np.maximum(disc, 0.0))
    safe_a = np.where(moving, a, 1.0)
    lo = np.where(moving & (disc > 0.0), (-b - sq) / safe_a, np.inf)
    hi = np.where(moving & (disc > 0.0), (-b + sq) / safe_a, -np.inf)
    lo = np.where(moving, lo, np.where(c < 0.0, -np.inf, np.inf))
    hi = np.where(moving, hi, np.where(c < 0.0, np.inf, -np.inf))
    return lo, hi


def _obstacle_violations(
    plan: Plan, seg: _Segments, grid: Grid, shapes, tol: float
) -> list[Violation]:
    occ = grid.occupied
    nd = grid.ndim
    cs = grid.cell_size
    origin = np.array(grid.origin)
    rad = np.array([s.radius for s in shapes], dtype=float)
    hgt = np.array([s.height for s in shapes], dtype=float)
    # sub-segments no longer than one cell in any axis
    dur = seg.te - seg.ts
    span = np.abs(seg.v) * dur[:, None]
    n_sub = np.maximum(1, np.ceil(span.max(axis=1) / cs)).astype(np.int64)
    sid = np.repeat(np.arange(len(seg.ts)), n_sub)
    k = np.arange(len(sid)) - np.repeat(np.cumsum(n_sub) - n_sub, n_sub)
    frac = dur[sid] / n_sub[sid]
    s_a = k * frac  # sub-segment parameter range in s = t - ts
    s_b = np.where(k == n_sub[sid] - 1, dur[sid], (k + 1) * frac)
    q0 = seg.p0[sid] + seg.v[sid] * s_a[:, None]
    q1 = seg.p0[sid] + seg.v[sid] * s_b[:, None]
    grow = np.stack([rad[seg.agent[sid]]] * 2 + [0.5 * hgt[seg.agent[sid]]], axis=1)
    grow = np.minimum(grow, cs * (max(occ.shape) + 2.0))  # infinite heights: the whole grid
    lo_idx = np.floor((np.minimum(q0, q1) - grow - origin) / cs - 0.5).astype(np.int64)
    hi_idx = np.ceil((np.maximum(q0, q1) + grow - origin) / cs + 0.5).astype(np.int64)
    shape = np.array(occ.shape)
    lo_idx = np.maximum(lo_idx[:, :nd], 0)
    hi_idx = np.minimum(hi_idx[:, :nd], shape - 1)
    counts_ax = np.maximum(hi_idx - lo_idx + 1, 0)
    counts = counts_ax.prod(axis=1)
    sub = np.repeat(np.arange(len(sid)), counts)
    local = np.arange(len(sub)) - np.repeat(np.cumsum(counts) - counts, counts)
    cells = np.empty((len(sub), nd), dtype=np.int64)
    rest = local
    for ax in range(nd - 1, -1, -1):
        n_ax = counts_ax[sub, ax]
        cells[:, ax] = lo_idx[sub, ax] + rest % n_ax
        rest = rest // n_ax
    on = occ[tuple(cells.T)] if len(sub) else np.zeros(0, dtype=bool)
    sub, cells = sub[on], cells[on]
    if not len(sub):
        return []
    s_id = sid[sub]
    ag = seg.agent[s_id]
    r = rad[ag] - tol
    centre = origin + cs * np.pad(cells.astype(float), ((0, 0), (0, 3 - nd)))
    half = 0.5 * cs
    p0 = seg.p0[s_id] + seg.v[s_id] * s_a[sub][:, None]  # position at the sub-segment start
    v = seg.v[s_id]
    lo, hi = np.zeros(len(sub)), s_b[sub] - s_a[sub]
    # vertical window
    if nd == 3:
        hz = half + 0.5 * hgt[ag] - tol
        za, zb = _slab(p0[:, 2], v[:, 2], centre[:, 2] - hz, centre[:, 2] + hz)
        za, zb = np.where(hz > 0.0, za, np.inf), np.where(hz > 0.0, zb, -np.inf)
    else:
        za, zb = np.full(len(sub), -np.inf), np.full(len(sub), np.inf)
    lo2, hi2 = np.maximum(lo, za), np.minimum(hi, zb)
    x0, y0, vx, vy = p0[:, 0], p0[:, 1], v[:, 0], v[:, 1]
    xl, xh = centre[:, 0] - half, centre[:, 0] + half
    yl, yh = centre[:, 1] - half, centre[:, 1] + half
    entry = np.full(len(sub), np.inf)
    rpos = np.maximum(r, 0.0)
    for gx, gy in ((rpos, 0.0), (0.0, rpos)):  # the two slabs of the rounded box
        ax_, bx_ = _slab(x0, vx, xl - gx, xh + gx)
        ay_, by_ = _slab(y0, vy, yl - gy, yh + gy)
        entry = np.minimum(
            entry, _interval_entry(np.maximum(ax_, ay_), np.minimum(bx_, by_), lo2, hi2)
        )
    for cx, cy in ((xl, yl), (xl, yh), (xh, yl), (xh, yh)):  # its four corner disks
        a_, b_ = _disk(x0, y0, vx, vy, cx, cy, rpos)
        entry = np.minimum(entry, _interval_entry(a_, b_, lo2, hi2))
    hit = np.isfinite(entry) & (r > 0.0) & (lo2 < hi2)
    hits = np.flatnonzero(hit)
    t_hit = seg.ts[s_id[hits]] + s_a[sub[hits]] + entry[hits]
    cell_id = np.ravel_multi_index(tuple(cells[hits].T), occ.shape)
    order = np.lexsort((t_hit, cell_id, ag[hits]))
    hits, t_hit, cell_id = hits[order], t_hit[order], cell_id[order]
    keys = ag[hits] * occ.size + cell_id
    first = np.concatenate([[True], keys[1:] != keys[:-1]]) if len(keys) else keys.astype(bool)
    best: dict[tuple, tuple] = {}
    for m, t_in in zip(hits[first], t_hit[first], strict=True):
        best[(int(ag[m]), tuple(int(c) for c in cells[m]))] = (float(t_in), int(m))
    out = []
    for (a, cell), (t_in, m) in best.items():
        # report the deepest point: the closest horizontal approach on the vertical window
        s_c, dxy = _closest_to_rect(
            x0[m], y0[m], vx[m], vy[m], lo2[m], hi2[m], xl[m], xh[m], yl[m], yh[m]
        )
        zc = p0[m, 2] + v[m, 2] * s_c
        dz = max(abs(zc - centre[m, 2]) - half, 0.0) if nd == 3 else 0.0
        t_c = float(seg.ts[s_id[m]] + s_a[sub[m]] + s_c)
        name = plan.agents[a]
        out.append(
            Violation(
                "obstacle",
                (a,),
                (name,),
                t_in,
                dxy,
                dz,
                f"agent {name!r} hits obstacle cell {cell} from t = {t_in:.9g} s: "
                f"at t = {t_c:.9g} s its centre is {dxy:.9g} m from the cell "
                f"horizontally (radius {shapes[a].radius:.9g} m) and {dz:.9g} m "
                f"vertically (half height {0.5 * shapes[a].height:.9g} m)",
                t_c,
                cell,
            )
        )
    return out


def _closest_to_rect(x0, y0, vx, vy, s0, s1, xl, xh, yl, yh) -> tuple[float, float]:
    """Parameter in [s0, s1] and distance of the closest approach of the moving point to the
    rectangle (distance to a box is convex along a line: golden-section search, exact to
    ~1e-12 of the interval, used for reporting only)."""

    def dist(s: float) -> float:
        x, y = x0 + vx * s, y0 + vy * s
        return math.hypot(max(xl - x, 0.0, x - xh), max(yl - y, 0.0, y - yh))

    a, b = float(s0), float(s1)
    g = (math.sqrt(5.0) - 1.0) / 2.0
    for _ in range(80):
        c, d = b - g * (b - a), a + g * (b - a)
        if dist(c) <= dist(d):
            b = d
        else:
            a = c
    s = 0.5 * (a + b)
    return s, dist(s)


# ============================================================================ entry point
def _per_agent(shapes, n: int) -> list:
    """A single shape (anything with ``radius`` and ``height``) or one per agent."""
    return [shapes] * n if hasattr(shapes, "radius") else list(shapes)


def validate(
    plan: Plan,
    world: Grid | Roadmap | None = None,
    obstacle_shapes: Sequence | None = None,
    max_speed: float | None = None,
    tol: float = 1e-6,
    shapes: Sequence | None = None,
    speed_tol: float = 1e-9,
    check_agents: bool = True,
) -> ValidationReport:
    """Check ``plan``: waypoint times nondecreasing and no jumps, speed <= ``max_speed`` (m/s,
    relative tolerance ``speed_tol``) if given, obstacle clearance on a :class:`Grid` (with
    ``obstacle_shapes``, default the plan's shapes; roadmaps and ``world=None`` skip it), and
    the continuous-time separation of every pair of agents (with ``shapes``, default the
    plan's; ``check_agents=False`` skips it). ``tol`` (m): overlaps up to ``tol`` count as
    touching. ``shapes`` and ``obstacle_shapes`` take one shape or one per agent."""
    if plan.n_agents == 0:
        return ValidationReport(True, None, ())
    n = plan.n_agents
    shapes_ = _per_agent(plan.shapes if shapes is None else shapes, n)
    obs_shapes = _per_agent(shapes_ if obstacle_shapes is None else obstacle_shapes, n)
    if len(obs_shapes) != n or len(shapes_) != n:
        raise ValueError(f"validate: need one shape per agent ({n})")
    if max_speed is not None and not max_speed > 0.0:
        raise ValueError(f"validate: max_speed must be > 0 m/s, got {max_speed}")
    violations = _plan_violations(plan, max_speed, speed_tol)
    seg = _segments(plan)
    if n > 1 and check_agents:
        violations += _agent_violations(plan, seg, shapes_, tol)
    if isinstance(world, Grid) and world.occupied.any():
        violations += _obstacle_violations(plan, seg, world, obs_shapes, tol)
    kind_rank = {"plan": 0, "obstacle": 1, "agents": 2}
    violations.sort(key=lambda v: (v.time, kind_rank[v.kind], v.agents))
    first = violations[0] if violations else None
    return ValidationReport(not violations, first, tuple(violations))
