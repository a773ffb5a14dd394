"""What a plan-tracking controller is: a policy built from the plan and one agent.

A controller maps an observation of its agent and the plan time (s) to an action of its
command type, in SI units (the env's ``normalize_actions=False`` convention; the
benchmark converts when an env is normalised). It keeps whatever state it needs between
calls and forgets it in :meth:`Controller.reset`.

Observations are the env's flat Box or its Dict variant; controllers read only the fields
at the fixed front of the flat layout (estimated position and velocity, the reference),
so they work for any ``k_nearest``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np

from mapf_envs.observations import observation_layout
from planners.plan import Plan

_LAYOUT = observation_layout(0)


def field(obs, name: str) -> np.ndarray:
    """Field ``name`` (e.g. ``"est_pos"``) of a flat or Dict observation, as float64."""
    if isinstance(obs, dict):
        return np.asarray(obs[name], dtype=float)
    return np.asarray(obs, dtype=float)[_LAYOUT[name]]


def check_params(owner: str, positive: bool = False, **values: float) -> None:
    """Raise ValueError naming ``owner.<name>`` unless every value is finite and >= 0
    (> 0 with ``positive``)."""
    for k, v in values.items():
        if not (math.isfinite(v) and (v > 0.0 if positive else v >= 0.0)):
            raise ValueError(f"{owner}.{k} must be {'>' if positive else '>='} 0, got {v}")


class Controller(ABC):
    """A policy tracking ``plan`` for ``agent`` (name or index)."""

    #: the env action type this controller emits
    action_type: ClassVar[str]
    #: short name used by the benchmark and the CLI
    name: ClassVar[str]

    def __init__(self, plan: Plan, agent: int | str) -> None:
        self.plan = plan
        self.agent = plan.agents[plan.index(agent)]
        self.index = plan.index(agent)
        self.waypoints = plan.waypoints[self.index]

    def reset(self) -> None:  # noqa: B027 - stateless controllers need nothing
        """Forget the state of the previous episode."""

    @abstractmethod
    def act(self, obs, t: float) -> np.ndarray:
        """The SI action for plan time ``t`` (s) given the agent's observation."""
