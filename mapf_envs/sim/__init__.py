"""The simulated Crazyflie fleet: physics backends, firmware emulation, positioning.

``Fleet`` ties them together (see :mod:`mapf_envs.sim.fleet`); its state is the typed
records of :mod:`mapf_envs.sim.state`, advanced by the fused steps of
:mod:`mapf_envs.sim.step`. ``CrazyflieParams`` and
``EffectFlags`` configure the vehicle and the physics effects, ``LpsConfig`` the
positioning model.
"""

from mapf_envs.sim.fleet import Estimate, Fleet, FleetLimits, FleetStatus, State
from mapf_envs.sim.params import CrazyflieParams, EffectFlags
from mapf_envs.sim.positioning import LpsConfig

__all__ = [
    "CrazyflieParams",
    "EffectFlags",
    "Estimate",
    "Fleet",
    "FleetLimits",
    "FleetStatus",
    "LpsConfig",
    "State",
]
