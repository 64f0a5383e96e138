"""Position target -> joint velocity command, the SimSpark/UT way (ut-walk.md 1.9)."""

from __future__ import annotations

import math
from collections.abc import Mapping

from nao.model import nao_model

#: UT's P gain: rad/s of command per degree of error (k1 = 0.15).
UT_GAIN = 0.15
#: UT's D gain: rad/s per degree of error change per cycle (k3 = 0.01).
UT_D_GAIN = 0.01


def servo_velocities(
    targets_deg: Mapping[str, float],
    measured_deg: Mapping[str, float],
    robot_type: int = 0,
    gain: float = UT_GAIN,
    d_gain: float = 0.0,
    prev_error_deg: Mapping[str, float] | None = None,
    pending_rps: Mapping[str, float] | None = None,
    dt_s: float = 0.02,
    speed_scale: float = 1.0,
    prediction: float = 1.0,
) -> dict[str, float]:
    """Joint velocity commands (EFFECTOR name -> rad/s) that drive joints to ``targets_deg``.

    ``v = gain * err + d_gain * (err - prev_err)``, ``err = target - angle`` in
    degrees (``gain`` in rad/s per degree, UT uses 0.15), clamped to
    ``speed_scale`` x the joint's max speed from the model. Targets are clipped
    to the joint limits first. Keys of ``targets_deg``/``measured_deg`` are
    perceptor names (``rlj3``); a joint missing from ``measured_deg`` is an error.

    Delay compensation (optional): the server applies a command two cycles
    after the perception it answers, so the command sent one cycle earlier will
    still move the joint before this one acts. Pass those earlier commands as
    ``pending_rps`` (effector or perceptor name -> rad/s) and the error is taken
    from the predicted angle ``measured + prediction * pending * dt_s`` instead.
    """
    model = nao_model(robot_type)
    out: dict[str, float] = {}
    for name, target in targets_deg.items():
        joint = model.joint(name)
        try:
            angle = measured_deg[joint.perceptor]
        except KeyError:
            raise KeyError(f"servo_velocities: no measured angle for joint {joint.perceptor!r}") from None
        if pending_rps is not None:
            pending = pending_rps.get(joint.effector, pending_rps.get(joint.perceptor, 0.0))
            angle = angle + prediction * math.degrees(pending) * dt_s
        target = min(joint.max_deg, max(joint.min_deg, target))
        err = target - angle
        v = gain * err
        if d_gain and prev_error_deg is not None and joint.perceptor in prev_error_deg:
            v += d_gain * (err - prev_error_deg[joint.perceptor])
        vmax = joint.max_speed_rps * speed_scale
        out[joint.effector] = min(vmax, max(-vmax, v))
    return out
