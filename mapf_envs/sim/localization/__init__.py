"""Positioning from measurements: the Crazyflie's Kalman filter over simulated Loco (UWB
TDoA2, TDoA3, TWR), Lighthouse V2 and motion capture, with the IMU.

One module per concept: :mod:`.anchors` (anchor layouts), :mod:`.loco`, :mod:`.lighthouse`,
:mod:`.mocap`, :mod:`.imu` (measurement models), :mod:`.measurements` (the event record),
:mod:`.kalman` (the firmware's ``kalman_core`` step functions) and :mod:`.estimator`
(predict + updates at their rates for N drones x B worlds).
"""

from __future__ import annotations

from .estimator import SYSTEMS, EstimateBlock, Estimator

LOCALIZATIONS = {
    "loco-tdoa2": "Loco UWB, TDoA2 (TDMA schedule, 500 TDoA/s), firmware EKF",
    "loco-tdoa3": "Loco UWB, TDoA3 (random transmit times, 400 TDoA/s), firmware EKF",
    "loco-twr": "Loco UWB, two-way ranging (250 ranges/s), firmware EKF",
    "lighthouse": "Lighthouse V2, two base stations, sweep angles, firmware EKF",
    "mocap": "motion capture, external position at 100 Hz, 10 ms old, firmware EKF",
    "perfect": "the truth (no estimator)",
    "lps-statistical": "the fast statistical model of the Loco estimate (sim/positioning.py)",
}
"""``localization=`` names: the first five run :class:`Estimator`; ``"perfect"`` and
``"lps-statistical"`` (today's ``"lps"``) are the Fleet's own, without it."""


def estimator_for(localization: str, n_drones: int, n_worlds: int = 1, **kw) -> Estimator | None:
    """The :class:`Estimator` a ``localization=`` name needs (``kw`` go to it: ``anchors``,
    ``loco``, ``lighthouse``, ``mocap``, ``imu``, ``base_stations``...), or None for
    ``"perfect"``, ``"lps-statistical"`` and its alias ``"lps"``; ValueError for others."""
    if localization in ("perfect", "lps-statistical", "lps"):
        return None
    if localization not in SYSTEMS:
        raise ValueError(
            f"localization must be one of {sorted(LOCALIZATIONS)} (or 'lps'), got {localization!r}"
        )
    return Estimator(localization, n_drones, n_worlds, **kw)


__all__ = ["LOCALIZATIONS", "SYSTEMS", "EstimateBlock", "Estimator", "estimator_for"]
