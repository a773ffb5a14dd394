"""A multi-agent path-finding problem as every search algorithm reads it.

:func:`build_problem` checks the input (the message names the agent and what is wrong),
refuses a world whose search graph would not fit the memory limit (with the estimate),
builds one search graph per distinct agent shape and the exact distance tables the
heuristics need, and checks the deadline between those steps, so that a time limit covers
the whole call and not only the search.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from planners.geometry import GEOM_TOL, Shape, pair_extent
from planners.graph import Graph, Grid, Roadmap, build_graph
from planners.sipp import AgentSearch, Distances, Workspace

#: default memory limit (bytes) for the search graph and the distance tables of one call;
#: a larger world is refused up front with the estimate (pass ``memory_limit`` to change it)
MEMORY_LIMIT = 4 * 1024**3
#: estimated bytes per candidate move of a grid vertex while the graph is built (the
#: validity table, the edge lists, their sort and the reversed graph of the heuristic)
BYTES_PER_MOVE = 100
#: estimated bytes per vertex besides its moves (coordinates, indices, search scratch)
BYTES_PER_VERTEX = 64


class TimeLimitReached(Exception):
    """Raised between steps of a call (graph build, heuristics, low-level searches) when
    its deadline has passed."""


class MemoryLimitExceeded(ValueError):
    """The search graph of the world would need more memory than the limit allows."""


def candidate_moves(ndim: int, connectedness: int) -> int:
    """Upper bound on the moves per vertex of a grid of ``ndim`` dimensions at this
    connectedness, computed without listing them."""
    if ndim == 2:
        return {2: 4, 3: 8, 4: 16, 5: 32}.get(connectedness, 32)
    if connectedness <= 2:
        return 6
    return (2 * (connectedness - 2) + 1) ** 3 - 1


def estimate_bytes(world: Grid | Roadmap, connectedness: int, n_agents: int) -> int:
    """Estimated peak memory (bytes) of building the search graph of ``world`` and one
    distance table per agent."""
    if isinstance(world, Roadmap):
        v, e = len(world.coords), len(world.edges)
        return int(v * (BYTES_PER_VERTEX + 8 * n_agents) + e * BYTES_PER_MOVE)
    v = int(np.prod(world.shape, dtype=np.int64))
    m = candidate_moves(world.ndim, connectedness)
    return int(v * (BYTES_PER_VERTEX + 8 * n_agents) + v * m * BYTES_PER_MOVE)


class Problem:
    """The agents' graphs (one per distinct shape), distance tables, start and goal vertex
    ids, shapes, speeds (units/s), names and per pair their collision extents."""

    def __init__(self, graphs, starts, goals, shapes, speeds, names, deadline=math.inf):
        self.graphs: list[Graph] = graphs
        self.dists: list[Distances] = []
        self.workspaces: list[Workspace] = []
        cache: dict[int, tuple[Distances, Workspace]] = {}
        for g in graphs:
            if id(g) not in cache:
                cache[id(g)] = (Distances(g), Workspace(g))
            self.dists.append(cache[id(g)][0])
            self.workspaces.append(cache[id(g)][1])
        self.starts: list[int] = starts
        self.goals: list[int] = goals
        self.shapes: list[Shape] = shapes
        self.speeds: list[float] = speeds
        self.names: list[str] = names
        self.n = len(starts)
        self.extent = [[pair_extent(a, b) for b in shapes] for a in shapes]
        ext = np.array(self.extent, dtype=float).reshape(self.n, self.n, 2)
        #: per pair: horizontal and vertical collision extents, as arrays for the kernels
        self.extent_r = np.ascontiguousarray(ext[:, :, 0])
        self.extent_h = np.ascontiguousarray(ext[:, :, 1])
        #: time.perf_counter() value after which the call gives up
        self.deadline = deadline
        self._low_level: list[AgentSearch | None] = [None] * self.n

    def mid_edge_reach(self, on: bool, max_stencil: int) -> list[tuple[float, float]]:
        """Per agent, the collision distances (R, H) of SIPP's mid-edge test, the largest
        over the other agents; R = 0 (off) unless ``on`` and the agent's lattice stencil
        has at most ``max_stencil`` vertices (:class:`planners.result.CCBSConfig`)."""
        out = []
        for a in range(self.n):
            R = float(self.extent_r[a].max())
            H = float(self.extent_h[a].max())
            use = on and self.workspaces[a].stencil_size(R, H) <= max_stencil
            out.append((R if use else 0.0, H))
        return out

    def check_time(self) -> None:
        """Raise TimeLimitReached when the deadline has passed."""
        if time.perf_counter() > self.deadline:
            raise TimeLimitReached

    def distance_to_goal(self, agent: int) -> np.ndarray:
        """Travel distance (graph units) from every vertex to the agent's goal."""
        return self.dists[agent].to(self.goals[agent])

    def low_level(self, agent: int) -> AgentSearch:
        """The agent's SIPP search, bound to its graph, distance table, start, goal and
        speed (built on first use): call it with a constraint array for a path."""
        search = self._low_level[agent]
        if search is None:
            search = AgentSearch(
                self.graphs[agent],
                self.dists[agent],
                self.starts[agent],
                self.goals[agent],
                self.speeds[agent],
                self.workspaces[agent],
            )
            self._low_level[agent] = search
        return search

    def path_lower_bound(self, agent: int) -> float:
        """The agent's shortest travel time without other agents (s)."""
        return float(self.distance_to_goal(agent)[self.starts[agent]]) / self.speeds[agent]


def build_problem(
    world: Grid | Roadmap | Graph,
    starts: Sequence,
    goals: Sequence,
    *,
    shapes: Shape | Sequence[Shape] | None = None,
    speed: float | Sequence[float] = 1.0,
    connectedness: int = 2,
    agents: Sequence[str] | None = None,
    deadline: float = math.inf,
    memory_limit: int | None = MEMORY_LIMIT,
    who: str = "plan",
) -> Problem:
    """Check the input and build the :class:`Problem`; see :func:`planners.solve` for the
    arguments. ``deadline`` is a ``time.perf_counter()`` value (TimeLimitReached after it),
    ``memory_limit`` bytes (None: no limit). Raises ValueError for bad input, naming the
    agent (``who`` prefixes the message)."""
    n = len(starts)
    if len(goals) != n:
        raise ValueError(f"{who}: {n} starts but {len(goals)} goals")
    names = list(agents) if agents is not None else [f"agent_{i}" for i in range(n)]
    if len(names) != n:
        raise ValueError(f"{who}: {n} agents but {len(names)} names")
    if len(set(names)) != n:
        twice = sorted({x for x in names if names.count(x) > 1})
        raise ValueError(f"{who}: agent names must be unique, {', '.join(map(str, twice))} repeat")
    if isinstance(connectedness, bool) or not isinstance(connectedness, (int, np.integer)):
        raise ValueError(f"{who}: connectedness must be an integer, got {connectedness!r}")
    cell = world.cell_size if isinstance(world, Grid) else 1.0
    if shapes is None:
        shape_list = [Shape(math.sqrt(2.0) / 4.0 * cell)] * n
    elif isinstance(shapes, Shape):
        shape_list = [shapes] * n
    else:
        shape_list = list(shapes)
        if len(shape_list) != n:
            raise ValueError(f"{who}: {n} agents but {len(shape_list)} shapes")
    speeds = [float(speed)] * n if np.ndim(speed) == 0 else [float(s) for s in speed]
    if len(speeds) != n:
        raise ValueError(f"{who}: {n} agents but {len(speeds)} speeds")
    for name, s in zip(names, speeds):
        if not (s > 0.0 and math.isfinite(s)):
            raise ValueError(f"{who}: agent {name}: speed must be > 0, got {s}")
    if isinstance(world, Grid):
        if world.ndim == 2 and connectedness not in (2, 3, 4, 5):
            raise ValueError(f"{who}: connectedness of a 2D grid must be 2..5, got {connectedness}")
        if world.ndim == 3 and connectedness < 2:
            raise ValueError(f"{who}: connectedness of a 3D grid must be >= 2, got {connectedness}")
        if world.ndim == 3 and connectedness - 2 >= max(world.shape):
            raise ValueError(
                f"{who}: connectedness {connectedness} reaches {connectedness - 2} cells per "
                f"move, beyond the grid {world.shape}: at most {max(world.shape) + 1} is useful"
            )
    if memory_limit is not None and not isinstance(world, Graph):
        need = estimate_bytes(world, connectedness, len({*shape_list}) + n)
        if need > memory_limit:
            raise MemoryLimitExceeded(
                f"{who}: the search graph of this world needs about {need / 1e9:.1f} GB "
                f"(limit {memory_limit / 1e9:.1f} GB, the memory_limit / --memory-limit "
                "option): use a smaller grid or a lower connectedness"
            )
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
                if time.perf_counter() > deadline:
                    raise TimeLimitReached
            graphs.append(cache[shp])
    start_ids = [_vertex(world, s, names[i], "start", who) for i, s in enumerate(starts)]
    goal_ids = [_vertex(world, g, names[i], "goal", who) for i, g in enumerate(goals)]
    problem = Problem(graphs, start_ids, goal_ids, shape_list, speeds, names, deadline)
    _check_endpoints(problem, who)
    return problem


def _vertex(world, spec, name: str, what: str, who: str) -> int:
    if isinstance(world, Grid):
        idx = tuple(int(v) for v in spec)
        if not world.contains(idx):
            raise ValueError(f"{who}: agent {name}: {what} {idx} is off the grid {world.shape}")
        if world.occupied[idx]:
            raise ValueError(f"{who}: agent {name}: {what} {idx} is on an obstacle")
        return world.vertex_id(idx)
    vid = int(spec)
    n = len(world.coords)
    if not 0 <= vid < n:
        raise ValueError(f"{who}: agent {name}: {what} vertex {vid} does not exist (0..{n - 1})")
    return vid


def _check_goals_apart(problem: Problem, who: str) -> None:
    """Refuse two goals whose shapes overlap there: an agent parks at its goal for ever, so
    no plan exists (the search would only find that out at its time limit)."""
    pos = np.array([g.coords[v] for g, v in zip(problem.graphs, problem.goals)], dtype=float)
    if pos.shape[1] == 2:
        pos = np.column_stack((pos, np.zeros(len(pos))))
    dxy = np.hypot(pos[:, None, 0] - pos[None, :, 0], pos[:, None, 1] - pos[None, :, 1])
    dz = np.abs(pos[:, None, 2] - pos[None, :, 2])
    hit = (dxy < problem.extent_r - GEOM_TOL) & (dz < problem.extent_h - GEOM_TOL)
    for i, j in zip(*np.nonzero(np.triu(hit, 1))):
        a, b = problem.names[i], problem.names[j]
        raise ValueError(
            f"{who}: agents {a} and {b} have overlapping goals (horizontal distance "
            f"{dxy[i, j]:.3g} < {problem.extent_r[i, j]:.3g}, vertical {dz[i, j]:.3g} < "
            f"{problem.extent_h[i, j]:.3g}): parked there they collide for ever, so no "
            "plan exists; move one goal further away"
        )


def overlapping_pair(
    problem: Problem, vertices: Sequence[int], block: int = 512
) -> tuple[int, int] | None:
    """The first pair of agents (i < j) whose protection shapes overlap when agent k is at
    ``vertices[k]`` (|dxy| < r_i + r_j and |dz| < (h_i + h_j) / 2), else None. At the
    starts (time 0) or the goals (where agents stay) such a pair can never be solved. Rows
    of ``block`` agents at a time (memory ``block x n``)."""
    n = problem.n
    pos = np.array([problem.graphs[i].coords[vertices[i]] for i in range(n)], float)
    for lo in range(0, n, block):
        hi = min(lo + block, n)
        d = pos[lo:hi, None, :] - pos[None, :, :]
        dxy = np.hypot(d[..., 0], d[..., 1])
        hit = (dxy < problem.extent_r[lo:hi]) & (np.abs(d[..., 2]) < problem.extent_h[lo:hi])
        hit &= np.arange(n)[None, :] > np.arange(lo, hi)[:, None]  # each pair once, i < j
        if hit.any():
            i, j = np.argwhere(hit)[0]
            return int(lo + i), int(j)
    return None


def _check_endpoints(problem: Problem, who: str) -> None:
    names = problem.names
    for kind, ids in (("start", problem.starts), ("goal", problem.goals)):
        seen: dict[int, str] = {}
        for name, v in zip(names, ids):
            if v in seen:
                raise ValueError(f"{who}: agents {seen[v]} and {name} share the {kind} vertex {v}")
            seen[v] = name
    _check_goals_apart(problem, who)
    for i in range(problem.n):
        problem.check_time()  # each distance table is a Dijkstra over the whole graph
        if not math.isfinite(problem.distance_to_goal(i)[problem.starts[i]]):
            raise ValueError(
                f"{who}: agent {names[i]}: the goal is unreachable from the start "
                f"(no sequence of valid moves connects them)"
            )
