"""walk_engine: the gaitforge Nao walk (pure computation: numpy and the standard library only).

Public API::

    from walk_engine import WalkEngine, WalkCommand, SensorInput, WalkParams, load_params, servo_velocities
"""

from walk_engine.params import PARAM_SPECS, WALK_MODES, WalkParams, load_params, save_params
from walk_engine.servo import servo_velocities
from walk_engine.tilt import TiltEstimator
from walk_engine.walk import SensorInput, WalkCommand, WalkEngine

__all__ = [
    "PARAM_SPECS",
    "WALK_MODES",
    "SensorInput",
    "TiltEstimator",
    "WalkCommand",
    "WalkEngine",
    "WalkParams",
    "load_params",
    "save_params",
    "servo_velocities",
]
