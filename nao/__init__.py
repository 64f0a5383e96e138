"""nao: the one home of the simulated Nao's facts and of the SimSpark world it stands in (pure data
and formulas, no I/O).

The server's model builder, the agent, the walk engine and the gym tasks all read the robot from
here, so a number such as the 20 ms cycle or a joint limit is written once::

    from nao import CYCLE_S, nao_model

- :mod:`nao.model`: the bodies, joints and perceptors of types 0-4, and the robot's constants.
- :mod:`nao.spatial`: frames, rotations, quaternions, heading, tilt and team frames.
- :mod:`nao.cop`: the feet's centre of pressure (the ZMP) from the FRP foot-force readings.
- :mod:`nao.field`: the soccer field (dimensions, landmarks, lines, walls) in the field frame.
"""

from nao.model import (
    BEAM_TORSO_HEIGHT_M,
    BODY_DRAG,
    CAMERA_REL_TORSO_M,
    CYCLE_S,
    GRAVITY_MPS2,
    MAX_JOINT_SPEED_RPS,
    MAX_MOTOR_TORQUE_NM,
    ROBOT_TYPES,
    Body,
    Joint,
    NaoModel,
    TypeParams,
    nao_model,
)

__all__ = [
    "BEAM_TORSO_HEIGHT_M",
    "BODY_DRAG",
    "CAMERA_REL_TORSO_M",
    "CYCLE_S",
    "GRAVITY_MPS2",
    "MAX_JOINT_SPEED_RPS",
    "MAX_MOTOR_TORQUE_NM",
    "ROBOT_TYPES",
    "Body",
    "Joint",
    "NaoModel",
    "TypeParams",
    "nao_model",
]
