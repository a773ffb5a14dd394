"""Smoothed plans that stay collision-free.

A CCBS plan is piecewise linear: the velocity jumps at every waypoint, which no quadrotor
can follow. :func:`smooth_plan` filters every agent's planned position with two passes of
a centred moving average of width ``window`` (s): the result is C1 with piecewise-linear
velocity and bounded acceleration, it keeps the plan's timing (a centred filter has no
delay), starts and ends at rest at the plan's start and goal, and stays within
``speed * window / 4`` of the plan at a corner. The smoothed trajectories of all agents
are then checked with the independent validator, cylinders included; if any pair comes
closer than its protection cylinders allow, the window is halved and the check repeated,
down to the plan itself (window 0), which CCBS made collision-free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planners.plan import Plan
from planners.validator import validate


@dataclass(frozen=True)
class SmoothTrajectory:
    """Sampled smoothed motion of one agent: times (T,), positions, velocities and
    accelerations (T, 3); constant at the ends (rest at start and goal)."""

    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray

    def _interp(self, arr: np.ndarray, t) -> np.ndarray:
        tt = np.asarray(t, dtype=float)
        return np.stack([np.interp(tt, self.t, arr[:, k]) for k in range(3)], axis=-1)

    def position(self, t) -> np.ndarray:
        """Smoothed position (m) at time(s) ``t`` (s): (3,) or (T, 3)."""
        return self._interp(self.pos, t)

    def velocity(self, t) -> np.ndarray:
        """Smoothed velocity (m/s) at time(s) ``t`` (s): (3,) or (T, 3)."""
        return self._interp(self.vel, t)

    def acceleration(self, t) -> np.ndarray:
        """Smoothed acceleration (m/s^2) at time(s) ``t`` (s): (3,) or (T, 3)."""
        return self._interp(self.acc, t)


@dataclass(frozen=True)
class SmoothPlan:
    """Smoothed trajectories of every agent of ``plan`` and the window that passed the
    validator (0 means the plan could not be smoothed and is used as it is)."""

    plan: Plan
    window: float
    trajectories: tuple[SmoothTrajectory, ...]

    def __getitem__(self, agent: int | str) -> SmoothTrajectory:
        return self.trajectories[self.plan.index(agent)]


def _box(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over n samples (odd), edges held (rest before and after)."""
    if n <= 1:
        return x
    half = n // 2
    padded = np.concatenate([np.repeat(x[:1], half, 0), x, np.repeat(x[-1:], half, 0)])
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), padded]), axis=0)
    return (c[n:] - c[:-n]) / n


def smooth_trajectories(
    plan: Plan, window: float, dt: float = 0.005, pad: float | None = None
) -> tuple[SmoothTrajectory, ...]:
    """Every agent's plan filtered twice by a centred moving average of ``window`` s,
    sampled every ``dt`` s from ``-pad`` to the makespan + ``pad`` (default: window)."""
    pad = window if pad is None else pad
    t = np.arange(-pad, plan.makespan + pad + dt / 2, dt)
    n = max(1, int(round(window / dt)) | 1)  # odd sample count
    out = []
    for i in range(plan.n_agents):
        p = plan.position(i, t)
        s = _box(_box(p, n), n)
        v = np.gradient(s, dt, axis=0)
        a = np.gradient(v, dt, axis=0)
        out.append(SmoothTrajectory(t, s, v, a))
    return tuple(out)


def sampled_plan(plan: Plan, trajectories: tuple[SmoothTrajectory, ...], dt: float) -> Plan:
    """The smoothed trajectories as a piecewise-linear Plan sampled every ``dt`` s (for the
    validator; the sampling error is at most max acceleration * dt^2 / 8)."""
    wps = []
    for tr in trajectories:
        t = np.arange(0.0, tr.t[-1] + dt / 2, dt)
        wps.append(np.column_stack([t, tr.position(t)]))
    return Plan(plan.agents, tuple(wps), plan.shapes, {"smoothed": True})


def smooth_plan(
    plan: Plan,
    window: float = 1.0,
    min_window: float = 0.05,
    validate_dt: float = 0.02,
    world=None,
) -> SmoothPlan:
    """The widest window <= ``window`` (halving down to ``min_window``) whose smoothed
    trajectories keep every pair outside its protection cylinders (and clear of the
    ``world``'s obstacles, when given); the plan itself if none does."""
    w = window
    while w >= min_window:
        trajs = smooth_trajectories(plan, w)
        if validate(sampled_plan(plan, trajs, validate_dt), world).ok:
            return SmoothPlan(plan, w, trajs)
        w /= 2.0
    return SmoothPlan(plan, 0.0, smooth_trajectories(plan, 0.0))
