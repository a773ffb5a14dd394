"""Our controllers: feed-forward along a smoothed plan.

Why the paper's methods lag: the firmware's position loop is a proportional controller
(Kp = 2 1/s on x, y and z) whose output is the velocity setpoint. To fly at the plan's
speed v it needs a position error of v / Kp: 0.25 m at 0.5 m/s, which is most of the
paper's 0.22-0.28 m average error. The firmware's PID controller ignores the velocity
and acceleration of full-state and high-level setpoints (only its Mellinger controller
uses them), so the feed-forward has to go through the position setpoint itself:

    p_sp(t) = s(t + advance) + lead * s'(t + advance)

with s the smoothed plan (:mod:`controllers.smoothing`, validated collision-free with the
protection cylinders), ``lead`` = 1 / Kp = 0.5 s cancelling the proportional lag, and
``advance`` (s) covering the inner loops' delay (velocity PID, attitude, motors). The
smoothing matters: a corner of the raw plan would make the lead term jump by
lead * dv.

* :class:`LeadPosition` streams that setpoint (action type ``position``);
* :class:`FullStateFF` streams a full-state setpoint with the same position and the
  smoothed velocity and acceleration as feed-forward fields, so that a firmware
  controller which uses them (Mellinger, INDI) gets them too (action ``fullstate``).
"""

from __future__ import annotations

import numpy as np

from controllers.base import Controller, check_params
from controllers.smoothing import SmoothPlan, smooth_plan
from planners.plan import Plan

#: The firmware's position-loop gain (1/s): default lead = 1 / Kp.
FIRMWARE_POS_KP = 2.0

_SMOOTH_CACHE: dict[int, tuple[Plan, float, SmoothPlan]] = {}


def shared_smooth_plan(plan: Plan, window: float) -> SmoothPlan:
    """:func:`smooth_plan` once per plan and window (controllers of all agents share it)."""
    key = id(plan)
    hit = _SMOOTH_CACHE.get(key)
    if hit is None or hit[0] is not plan or hit[1] != window:
        if len(_SMOOTH_CACHE) > 32:
            _SMOOTH_CACHE.clear()
        hit = (plan, window, smooth_plan(plan, window))
        _SMOOTH_CACHE[key] = hit
    return hit[2]


class LeadPosition(Controller):
    """Lead-compensated position setpoints along the smoothed plan."""

    action_type = "position"
    name = "lead"

    def __init__(
        self,
        plan: Plan,
        agent: int | str,
        window: float = 1.0,
        lead: float = 1.0 / FIRMWARE_POS_KP,
        advance: float = 0.1,
        smooth: SmoothPlan | None = None,
    ) -> None:
        super().__init__(plan, agent)
        check_params(type(self).__name__, window=window, lead=lead, advance=advance)
        self.lead, self.advance = lead, advance
        self.smooth = smooth or shared_smooth_plan(plan, window)
        self.trajectory = self.smooth[self.index]

    def setpoint(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(position setpoint, smoothed velocity, smoothed acceleration) at plan time t."""
        ta = t + self.advance
        v = self.trajectory.velocity(ta)
        return self.trajectory.position(ta) + self.lead * v, v, self.trajectory.acceleration(ta)

    def act(self, obs, t: float) -> np.ndarray:
        """Position action: the lead-compensated setpoint x, y, z (m), yaw 0 rad."""
        p, _, _ = self.setpoint(t)
        return np.array([*p, 0.0])


class FullStateFF(LeadPosition):
    """Full-state setpoints: the lead-compensated position, smoothed velocity and
    acceleration."""

    action_type = "fullstate"
    name = "fullstate"

    def act(self, obs, t: float) -> np.ndarray:
        """Full-state action: lead-compensated position (m), smoothed velocity (m/s, clipped to +-1)
        and acceleration (m/s^2, clipped to +-2), yaw 0 rad."""
        p, v, a = self.setpoint(t)
        return np.array([*p, *np.clip(v, -1.0, 1.0), *np.clip(a, -2.0, 2.0), 0.0])
