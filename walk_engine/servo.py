"""Position target -> joint velocity command, the SimSpark/UT way (ut-walk.md 1.9)."""

from __future__ import annotations

import math
from collections.abc import Mapping

from nao.model import CYCLE_S, nao_model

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


#: A step counts as run on the stale command only if the two commands would have moved the joints
#: apart by more than this (deg, root of the summed squares): else the two cases cannot be told apart.
LATE_STEP_MIN_GAP_DEG = 1.0
#: ... and the measured motion must be this much closer to the stale command than to the due one
#: (ratio of the distances). 0 false detections in 400 s of fault-free walking, all 80 of 80 late
#: steps found (bench/realtime_walk.py's emulation, 2026-12-18).
LATE_STEP_MATCH_RATIO = 0.35


def late_step_catchup(
    previous_deg: Mapping[str, float],
    measured_deg: Mapping[str, float],
    due_rps: Mapping[str, float],
    stale_rps: Mapping[str, float],
    robot_type: int = 0,
    dt_s: float = CYCLE_S,
) -> dict[str, float] | None:
    """The velocity (effector -> rad/s) that makes up one step run on old commands, or None.

    In real time an answer that reaches the server after its step began acts a step late, and that
    step runs on the previous (sticky) velocities. The joints then moved by ``stale_rps * dt`` instead
    of ``due_rps * dt`` between ``previous_deg`` and ``measured_deg`` (perceptor name -> deg, two
    consecutive perceptions). When the measured motion matches the stale command (see the two
    constants above), the returned ``due - stale`` added to the next command for one cycle restores
    the lost motion; else None.
    """
    joints = nao_model(robot_type).joints
    miss_due = miss_stale = gap = 0.0
    for j in joints:
        if j.perceptor not in measured_deg or j.perceptor not in previous_deg:
            return None
        moved = measured_deg[j.perceptor] - previous_deg[j.perceptor]
        due = math.degrees(due_rps.get(j.effector, 0.0)) * dt_s
        stale = math.degrees(stale_rps.get(j.effector, 0.0)) * dt_s
        miss_due += (moved - due) ** 2
        miss_stale += (moved - stale) ** 2
        gap += (due - stale) ** 2
    if not (math.isfinite(miss_due) and math.isfinite(miss_stale)):
        return None
    if gap <= LATE_STEP_MIN_GAP_DEG**2 or miss_stale >= LATE_STEP_MATCH_RATIO**2 * miss_due:
        return None
    return {j.effector: due_rps.get(j.effector, 0.0) - stale_rps.get(j.effector, 0.0) for j in joints}
