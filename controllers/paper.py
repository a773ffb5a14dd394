"""The three plan-execution methods of Kulhan and Surynek (the seed paper).

* :class:`BHL` - the high-level commander does the work: one ``go_to`` per plan segment,
  to the segment's end waypoint, with the segment's duration, sent when the segment
  starts (``lead`` seconds earlier if asked). A wait (a segment that does not move) sends
  nothing: the previous go_to ended at rest at that very waypoint and the commander holds
  it. Collinear segments are sent one by one by default, as in the paper (each go_to
  ends at rest, so the drone briefly stops at every waypoint); ``merge_collinear=True``
  sends one go_to over a run of collinear segments of equal speed instead.
  ``linear=True`` uses the firmware's constant-velocity go_to (a variant of ours).
* :class:`BLL` - the paper's Algorithm 1: position setpoints linearly interpolated along
  the plan, p_l + v (now - t_l), recomputed ``rate_hz`` times per second and streamed.
  Default 20 Hz: ten times inside the firmware's 500 ms setpoint watchdog, a third of a
  Crazyradio's share per drone when six drones stream, and fine enough that the
  interpolation step (speed / rate = 2.5 cm at 0.5 m/s) is small against the Loco noise.
* :class:`VLL` - velocity commands: when the estimate is outside an axis-aligned box of
  half-size ``box`` (m) around the planned position, fly toward it at
  ``min(max_speed, gain * distance)`` (a proportional law that saturates); inside the
  box, fly the plan's own velocity.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.base import Controller, check_params, field
from planners.plan import Plan


def _segments(wp: np.ndarray, merge_collinear: bool, tol: float = 1e-9) -> list[tuple[int, int]]:
    """(first, last) waypoint indices of the go_to segments: moving segments only, merged
    over collinear equal-velocity runs when asked."""
    segs: list[tuple[int, int]] = []
    for i in range(len(wp) - 1):
        if np.linalg.norm(wp[i + 1, 1:] - wp[i, 1:]) <= tol:
            continue  # a wait
        if merge_collinear and segs and segs[-1][1] == i:
            a, b = segs[-1]
            v_prev = (wp[b, 1:] - wp[a, 1:]) / (wp[b, 0] - wp[a, 0])
            v_new = (wp[i + 1, 1:] - wp[i, 1:]) / (wp[i + 1, 0] - wp[i, 0])
            if np.linalg.norm(v_prev - v_new) <= 1e-6:
                segs[-1] = (a, i + 1)
                continue
        segs.append((i, i + 1))
    return segs


class BHL(Controller):
    """High-level ``go_to`` per plan segment (action type ``goto``)."""

    action_type = "goto"
    name = "bhl"

    def __init__(
        self,
        plan: Plan,
        agent: int | str,
        lead: float = 0.0,
        merge_collinear: bool = False,
        linear: bool = False,
    ) -> None:
        super().__init__(plan, agent)
        if not (math.isfinite(lead) and lead >= 0.0):
            raise ValueError(f"BHL.lead must be >= 0 s, got {lead}")
        self.lead = lead
        self.linear = linear
        self.segments = _segments(self.waypoints, merge_collinear)
        self.reset()

    def reset(self) -> None:
        """Start again from the first go_to segment."""
        self._next = 0

    def act(self, obs, t: float) -> np.ndarray:
        """Goto action (x, y, z m, yaw rad, duration s, trigger): the next segment's end once it
        starts (``lead`` s early), else trigger -1."""
        wp = self.waypoints
        if self._next < len(self.segments):
            a, b = self.segments[self._next]
            if t + self.lead >= wp[a, 0]:
                self._next += 1
                duration = wp[b, 0] - wp[a, 0]
                return np.array([*wp[b, 1:], 0.0, duration, 1.0])
        # nothing to send: trigger off (the other fields are ignored, keep them valid)
        last = self.segments[self._next - 1][1] if self._next else 0
        return np.array([*wp[last, 1:], 0.0, 1.0, -1.0])


class BLL(Controller):
    """Streamed position setpoints interpolated along the plan (action type ``position``)."""

    action_type = "position"
    name = "bll"

    def __init__(self, plan: Plan, agent: int | str, rate_hz: float = 20.0) -> None:
        super().__init__(plan, agent)
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"BLL.rate_hz must be > 0, got {rate_hz}")
        self.rate_hz = rate_hz

    def setpoint_time(self, t: float) -> float:
        """The time the streamed setpoint was last recomputed at (s)."""
        return math.floor(t * self.rate_hz + 1e-9) / self.rate_hz

    def act(self, obs, t: float) -> np.ndarray:
        """Position action: the plan's position (m) at the last setpoint time, yaw 0 rad."""
        p = self.plan.position(self.index, self.setpoint_time(t))
        return np.array([*p, 0.0])


class VLL(Controller):
    """Velocity toward the plan when outside a box around it (action type ``velocity``)."""

    action_type = "velocity"
    name = "vll"

    def __init__(
        self,
        plan: Plan,
        agent: int | str,
        box: float = 0.1,
        gain: float = 1.5,
        max_speed: float = 0.6,
    ) -> None:
        super().__init__(plan, agent)
        check_params("VLL", positive=True, box=box, gain=gain, max_speed=max_speed)
        self.box, self.gain, self.max_speed = box, gain, max_speed

    def act(self, obs, t: float) -> np.ndarray:
        """Velocity action (m/s, yaw rate 0 rad/s): the plan's velocity inside the box, else toward
        the plan at min(max_speed, gain * distance)."""
        desired = self.plan.position(self.index, t)
        err = desired - field(obs, "est_pos")
        if np.all(np.abs(err) <= self.box):
            v = self.plan.velocity(self.index, t)
        else:
            dist = float(np.linalg.norm(err))
            v = err / dist * min(self.max_speed, self.gain * dist)
        return np.array([*v, 0.0])
