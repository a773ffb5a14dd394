"""The plan: per agent an ordered list of timed waypoints.

Between consecutive waypoints an agent moves in a straight line at constant speed; a wait
is two waypoints at the same position. Before its first waypoint an agent is at its first
position, after its last waypoint it stays at its goal forever. Times are seconds from the
start of the plan, positions metres in the world frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from planners.geometry import Shape


def _as_waypoints(name: str, array: np.ndarray) -> np.ndarray:
    wp = np.array(array, dtype=float, copy=True)
    if wp.ndim != 2 or wp.shape[1] != 4 or wp.shape[0] < 1:
        raise ValueError(f"plan: agent {name!r}: waypoints must have shape (K, 4), got {wp.shape}")
    if not np.all(np.isfinite(wp)):
        raise ValueError(f"plan: agent {name!r}: waypoints must be finite")
    if np.any(np.diff(wp[:, 0]) < 0.0):
        raise ValueError(f"plan: agent {name!r}: waypoint times must not decrease")
    wp.setflags(write=False)
    return wp


@dataclass(frozen=True, eq=False)
class Plan:
    """Timed waypoints ``(t, x, y, z)`` per agent, with the agents' shapes.

    ``waypoints[i]`` is an array of shape (K_i, 4). ``shapes[i]`` is the protection
    shape the plan was made for (disk radius, cylinder height; height is inf in 2D).
    """

    agents: tuple[str, ...]
    waypoints: tuple[np.ndarray, ...]
    shapes: tuple[Shape, ...]
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if len(self.agents) != len(self.waypoints) or len(self.agents) != len(self.shapes):
            raise ValueError(
                f"plan: {len(self.agents)} agents, {len(self.waypoints)} waypoint arrays and "
                f"{len(self.shapes)} shapes: they must be equal"
            )
        if len(set(self.agents)) != len(self.agents):
            raise ValueError("plan: agent names must be unique")
        wps = tuple(_as_waypoints(n, w) for n, w in zip(self.agents, self.waypoints))
        object.__setattr__(self, "waypoints", wps)
        object.__setattr__(self, "agents", tuple(self.agents))
        object.__setattr__(self, "shapes", tuple(self.shapes))

    @classmethod
    def from_search(
        cls, agents: tuple[str, ...], waypoints: tuple[np.ndarray, ...], shapes: tuple[Shape, ...]
    ) -> Plan:
        """A plan from arrays a search built itself: (K_i, 4) float ``(t, x, y, z)``
        waypoints (s, m), finite and in time order by construction, so they are taken as
        they are (made read-only, not copied or checked again). Anything read from outside
        goes through the checking constructor."""
        if not len(agents) == len(waypoints) == len(shapes):
            raise ValueError(
                f"plan: {len(agents)} agents, {len(waypoints)} waypoint arrays and "
                f"{len(shapes)} shapes: they must be equal"
            )
        plan = object.__new__(cls)
        for wp in waypoints:
            wp.setflags(write=False)
        object.__setattr__(plan, "agents", tuple(agents))
        object.__setattr__(plan, "waypoints", tuple(waypoints))
        object.__setattr__(plan, "shapes", tuple(shapes))
        object.__setattr__(plan, "meta", {})
        return plan

    @classmethod
    def from_arrays(
        cls,
        waypoints: Sequence[np.ndarray],
        shapes: Sequence[Shape] | Shape,
        agents: Sequence[str] | None = None,
        meta: dict | None = None,
    ) -> Plan:
        """A plan from (K_i, 4) ``(t, x, y, z)`` waypoint arrays (s, m), one shape or one per agent;
        agents default to ``agent_0 ...``."""
        n = len(waypoints)
        names = tuple(agents) if agents is not None else tuple(f"agent_{i}" for i in range(n))
        shp = tuple(shapes) if not isinstance(shapes, Shape) else (shapes,) * n
        return cls(names, tuple(waypoints), shp, dict(meta or {}))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Plan):
            return NotImplemented
        return (
            self.agents == other.agents
            and self.shapes == other.shapes
            and all(np.array_equal(a, b) for a, b in zip(self.waypoints, other.waypoints))
        )

    __hash__ = None  # type: ignore[assignment]

    # ----------------------------------------------------------------------- json
    def to_dict(self) -> dict:
        """A JSON-ready dict: agents, shapes (radius, height; null height = 2D disk),
        waypoints [[t, x, y, z], ...] per agent, sum of costs, makespan and meta."""
        return {
            "format": "mapf-envs-plan/1",
            "agents": list(self.agents),
            "shapes": [
                {"radius": s.radius, "height": None if math.isinf(s.height) else s.height}
                for s in self.shapes
            ],
            "waypoints": [wp.tolist() for wp in self.waypoints],
            "sum_of_costs": self.sum_of_costs,
            "makespan": self.makespan,
            "meta": self.meta,
        }

    @classmethod
    def from_dict(cls, d: dict, source: str = "plan") -> Plan:
        """Inverse of :meth:`to_dict`; errors name ``source`` and the field."""
        if d.get("format") != "mapf-envs-plan/1":
            raise ValueError(
                f"{source}: 'format' must be 'mapf-envs-plan/1', got {d.get('format')!r}"
            )
        try:
            shapes = [
                Shape(float(s["radius"]), math.inf if s["height"] is None else float(s["height"]))
                for s in d["shapes"]
            ]
            return cls(
                tuple(d["agents"]),
                tuple(np.asarray(w, dtype=float) for w in d["waypoints"]),
                tuple(shapes),
                dict(d.get("meta", {})),
            )
        except KeyError as e:
            raise ValueError(f"{source}: missing field {e.args[0]!r}") from None

    # ----------------------------------------------------------------- lookup
    @property
    def n_agents(self) -> int:
        """Number of agents."""
        return len(self.agents)

    def index(self, agent: int | str) -> int:
        """Index of ``agent`` given by name or index; a clear error for unknown agents."""
        if isinstance(agent, (int, np.integer)):
            if not 0 <= int(agent) < self.n_agents:
                raise KeyError(f"plan has no agent index {agent} (it has {self.n_agents})")
            return int(agent)
        try:
            return self.agents.index(agent)
        except ValueError:
            raise KeyError(f"plan has no agent {agent!r}; agents: {list(self.agents)}") from None

    # ----------------------------------------------------------------- motion
    def position(self, agent: int | str, t: float | np.ndarray) -> np.ndarray:
        """Planned position (m) at time(s) ``t`` (s): shape (3,) for a scalar, (T, 3) else."""
        wp = self.waypoints[self.index(agent)]
        tt = np.asarray(t, dtype=float)
        out = np.stack([np.interp(tt, wp[:, 0], wp[:, k]) for k in (1, 2, 3)], axis=-1)
        return out

    def velocity(self, agent: int | str, t: float | np.ndarray) -> np.ndarray:
        """Planned velocity (m/s) at time(s) ``t``: the segment that contains t (right-
        continuous at waypoints), zero before the start, during waits and after arrival."""
        wp = self.waypoints[self.index(agent)]
        tt = np.asarray(t, dtype=float)
        seg_v = np.zeros((wp.shape[0], 3))
        if wp.shape[0] > 1:
            dt = np.diff(wp[:, 0])
            dp = np.diff(wp[:, 1:], axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):
                v = np.where(dt[:, None] > 0.0, dp / np.where(dt > 0, dt, 1.0)[:, None], 0.0)
            seg_v[:-1] = v
        idx = np.searchsorted(wp[:, 0], tt, side="right") - 1
        vel = np.where((idx >= 0)[..., None], seg_v[np.clip(idx, 0, None)], 0.0)
        return vel

    def arrival_time(self, agent: int | str) -> float:
        """Time (s) of the agent's last waypoint: from then on it stays at its goal."""
        return float(self.waypoints[self.index(agent)][-1, 0])

    def start(self, agent: int | str) -> np.ndarray:
        """The agent's first waypoint position (3,) m (a copy)."""
        return self.waypoints[self.index(agent)][0, 1:].copy()

    def goal(self, agent: int | str) -> np.ndarray:
        """The agent's last waypoint position (3,) m (a copy)."""
        return self.waypoints[self.index(agent)][-1, 1:].copy()

    # ------------------------------------------------------------------ costs
    @property
    def sum_of_costs(self) -> float:
        """Sum over agents of the arrival time at the goal (s): the 'flowtime'."""
        return float(sum(self.arrival_time(i) for i in range(self.n_agents)))

    @property
    def makespan(self) -> float:
        """Largest arrival time (s)."""
        return float(max((self.arrival_time(i) for i in range(self.n_agents)), default=0.0))

    def times(self, dt: float) -> np.ndarray:
        """A uniform time grid from 0 to the makespan with step ``dt`` (s), end included."""
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0 s, got {dt}")
        n = int(np.floor(self.makespan / dt + 1e-9)) + 1
        t = np.arange(n) * dt
        if t[-1] < self.makespan:
            t = np.append(t, self.makespan)
        return t

    def scaled(self, time_scale: float = 1.0, offset: np.ndarray | None = None) -> Plan:
        """A copy with all times multiplied by ``time_scale`` and positions shifted."""
        shift = np.zeros(3) if offset is None else np.asarray(offset, dtype=float)
        wps = []
        for wp in self.waypoints:
            w = wp.copy()
            w[:, 0] *= time_scale
            w[:, 1:] += shift
            wps.append(w)
        return Plan(self.agents, tuple(wps), self.shapes, dict(self.meta))
