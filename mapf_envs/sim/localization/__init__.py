"""Positioning from measurements: the Crazyflie's Kalman filter over simulated Loco (UWB
TDoA2, TDoA3, TWR), Lighthouse V2 and motion capture, with the IMU.

One module per concept: :mod:`.anchors` (anchor layouts), :mod:`.loco`, :mod:`.lighthouse`,
:mod:`.mocap`, :mod:`.imu` (measurement models), :mod:`.measurements` (the event record),
:mod:`.kalman` (the firmware's ``kalman_core`` step functions) and :mod:`.estimator`
(predict + updates at their rates for N drones x B worlds).
"""

from .estimator import SYSTEMS, EstimateBlock, Estimator

__all__ = ["SYSTEMS", "EstimateBlock", "Estimator"]
