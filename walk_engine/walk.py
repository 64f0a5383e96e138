"""The UT-style omnidirectional walk engine: command + sensors -> joint targets every 20 ms.

One :meth:`WalkEngine.step` (ut-walk.md Appendix A, with the differences listed
in docs/walk_engine.md):

1. sensed CoM from FK over the measured joints, rotated into the level frame by
   the agent's tilt estimate; desired CoM from FK over last cycle's commanded
   angles at zero tilt (UT's one-cycle ``com_measurement_delay``), plus
   ``default_com_pos_x``;
2. CoM-error slow-down (mean over 20 frames) and per-frame step-size smoothing;
3. phase clock with the double-LIPM phase reset at each step switch;
4. foot targets (walk.gait), CoM feedback (feet shifted by ``-K * CoM``) and
   tilt feedback (feet rotated against ``pid_tilt * pitch``, ``pid_roll * roll``);
5. closed-form leg IK (walk_engine.kinematics), HTWK joint feedback, type-4 toe
   and ankle cosines, arm pose with CoM-error offsets, head 0; clip to limits.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from nao.model import CYCLE_S, GRAVITY_MPS2
from nao.spatial import lean_matrix, rot_x, rot_z
from walk_engine.gait import FootTarget, StepSize, cycle_phase, foot_targets, lipm_k, next_phase_start, stand_targets
from walk_engine.kinematics import kinematics, leg_ik
from walk_engine.params import WalkParams, load_params
from walk_engine.servo import late_step_catchup, servo_velocities
from walk_engine.tilt import tilt_rates_rps

#: UT's averaging window of the CoM error, frames.
COM_ERROR_FRAMES = 20
#: A zero command turns into standing after this long, s (UT MotionCore).
STOP_DELAY_S = 0.5

SupportFoot = Literal["left", "right", "both"]


@dataclass(frozen=True)
class WalkCommand:
    """Requested walk as fractions of the maximum step sizes, each in [-1, 1].

    ``vx`` forward, ``vy`` to the left, ``turn`` counter-clockwise (to the left).
    """

    vx: float = 0.0
    vy: float = 0.0
    turn: float = 0.0

    def __post_init__(self) -> None:
        for name in ("vx", "vy", "turn"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or abs(v) > 1.0 + 1e-9:
                raise ValueError(f"WalkCommand.{name} must be a finite fraction in [-1, 1], got {v!r}")
            object.__setattr__(self, name, float(min(1.0, max(-1.0, v))))

    @property
    def is_zero(self) -> bool:
        return self.vx == 0.0 and self.vy == 0.0 and self.turn == 0.0


@dataclass
class SensorInput:
    """What the walk needs from one perception.

    ``joint_deg``: perceptor name -> measured angle (deg); ``gyro_dps`` (3,)
    and ``acc_mps2`` (3,) in the torso frame; ``torso_roll_rad`` (> 0 leaning
    right) and ``torso_pitch_rad`` (> 0 leaning forward) from the agent's tilt
    estimate (walk_engine.tilt); FRP force z per foot in N (0 off the ground;
    carried for tasks, the walk itself does not use it, as in UT's). Joints
    missing from ``joint_deg`` count as 0 deg; non-finite angles or tilt only
    switch the CoM / tilt feedback off for that cycle.
    """

    joint_deg: Mapping[str, float]
    gyro_dps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc_mps2: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, GRAVITY_MPS2]))
    torso_roll_rad: float = 0.0
    torso_pitch_rad: float = 0.0
    left_force_n: float = 0.0
    right_force_n: float = 0.0


def _to_torso_m(x_mm: float, y_mm: float, z_mm: float, hip_centre_m: np.ndarray) -> np.ndarray:
    """Walk frame (x fwd, y left, mm, hip origin) -> torso frame (x right, y fwd, m)."""
    return np.array([-y_mm, x_mm, z_mm]) * 1e-3 + hip_centre_m


def _to_walk_mm(v_m: np.ndarray) -> np.ndarray:
    """Torso-frame vector (m) -> walk-frame vector (mm)."""
    return np.array([v_m[1], -v_m[0], v_m[2]]) * 1e3


def trackable_groin_rad(p: WalkParams, hip_yaw_pitch_speed_rps: float) -> float:
    """Groin amplitude (rad) the hip yaw-pitch reaches within one step's moving window at its top speed.

    The groin opens (or closes) by the turn step size over ``fraction_moving``
    of the phase with a half-cosine, whose peak speed is ``pi A / (2 fm T)``.
    A larger turn step asks the joint for more than it can do; with a fast
    shuffle (type 0's set: T = 0.054 s, limit 0.185 rad against UT's 1.22)
    the walk then slows under UT's CoM-error brake and falls (docs/walk_engine.md,
    "Turning").
    """
    window_s = max(p.fraction_moving, CYCLE_S / p.phase_length) * p.phase_length
    return 2.0 * window_s * hip_yaw_pitch_speed_rps / math.pi


class WalkEngine:
    """UT-style walk for SimSpark Nao type ``robot_type`` with parameter set ``params``.

    Call :meth:`step` once per 20 ms cycle. It returns target angles (deg) for
    every joint of the type, keyed by perceptor name; turn them into velocity
    commands with :func:`walk_engine.servo.servo_velocities`.
    """

    def __init__(self, robot_type: int = 0, params: WalkParams | None = None, mode: str | None = None) -> None:
        self.robot_type = robot_type
        #: The walk mode whose per-type values the sets use (walk_engine.params.WALK_MODES; None: plain).
        self.mode = mode
        self._kin = kinematics(robot_type)
        self._model = self._kin.model
        self._legs = {"left": leg_ik(robot_type, "left"), "right": leg_ik(robot_type, "right")}
        self._hip_centre_m = self._kin.hip_centre_m
        self._hip_half_mm = abs(float(self._model.joint("rlj1").anchor_m[0])) * 1e3
        self._limits = {j.perceptor: (j.min_deg, j.max_deg) for j in self._model.joints}
        self._axis1_z = {s: float(leg.axis1[2]) for s, leg in self._legs.items()}
        self._max_speed_rps = {j.effector: j.max_speed_rps for j in self._model.joints}
        #: How many steps on old commands :meth:`servo` found and made up (``servo_late_catchup``).
        self.late_steps_caught = 0
        self._use_params(params if params is not None else load_params())
        self.reset()

    def _use_params(self, params: WalkParams) -> None:
        #: The set in use, with this type's (and mode's) overrides applied (WalkParams.for_type).
        self.params = params.for_type(self.robot_type, self.mode)
        self._next_params: WalkParams | None = None
        self._half_sep_mm = self._hip_half_mm + 0.5 * self.params.foot_spread_mm
        #: Largest turn step (groin amplitude, rad) the hip yaw-pitch can follow (see trackable_groin_rad).
        self.max_turn_rad = min(self.params.max_step_size_angle, trackable_groin_rad(
            self.params, self._model.joint("llj1").max_speed_rps))

    def change_params(self, params: WalkParams) -> None:
        """Walk with ``params`` (this type's and mode's overrides applied) from the next walk-step boundary on.

        Standing, the set is used at once. Walking, the step in progress ends with the set it
        started with and the new one takes over at the phase switch (feet, phase clock, step
        sizes and filters carry on), so the trajectories stay continuous; another call before
        that switch replaces the waiting set. :meth:`reset` uses a waiting set at once.
        """
        if self._walking:
            self._next_params = params.for_type(self.robot_type, self.mode)
        else:
            self._use_params(params)

    @property
    def next_params(self) -> WalkParams:
        """The set the next walk step uses: the one waiting for the phase switch, else the one in use."""
        return self._next_params if self._next_params is not None else self.params

    # -- state ------------------------------------------------------------------
    def reset(self) -> None:
        """Back to standing: phase at the start of a left swing, step sizes 0, filters cleared."""
        if self._next_params is not None:
            self._use_params(self._next_params)
        self._walking = False
        self._t = -0.5
        self._phase_start = -0.5
        self._phase_end = 0.5
        self._left_swing = True
        self._step = StepSize()
        self._zero_since_s = 0.0
        self._com_err: deque[tuple[float, float]] = deque(maxlen=COM_ERROR_FRAMES)
        self._last_out: dict[str, float] | None = None
        #: The last three servo commands, oldest first, and the angles measured with the last one.
        self._sent_history: deque[dict[str, float]] = deque(maxlen=3)
        self._previous_deg: dict[str, float] | None = None
        self._support: SupportFoot = "both"
        self.time_s = 0.0
        #: Last sensed and desired CoM in the level walk frame, mm (for logging/tasks).
        self.com_sensed_mm = np.zeros(3)
        self.com_desired_mm = np.zeros(3)

    @property
    def walking(self) -> bool:
        return self._walking

    @property
    def step_size(self) -> StepSize:
        """The current (smoothed) step size."""
        return self._step

    @property
    def phase(self) -> float:
        """Gait-cycle phase in [0, 1): left swing in [0, 0.5), right swing in [0.5, 1)."""
        return cycle_phase(self._t_hat(), self._left_swing)

    @property
    def phase_vector(self) -> np.ndarray:
        """(2,) [sin(2 pi phase), cos(2 pi phase)], the paper's phase features."""
        a = 2.0 * math.pi * self.phase
        return np.array([math.sin(a), math.cos(a)])

    @property
    def support_foot(self) -> SupportFoot:
        """Foot carrying the robot by the commanded trajectory ("both" when standing or both down)."""
        return self._support

    def _t_hat(self) -> float:
        span = self._phase_end - self._phase_start
        return min(1.0, max(0.0, (self._t - self._phase_start) / span)) if span > 0 else 0.0

    # -- one cycle --------------------------------------------------------------
    def step(self, command: WalkCommand, sensors: SensorInput) -> dict[str, float]:
        """Advance one 20 ms cycle; returns perceptor name -> target angle (deg) for every joint."""
        if self._next_params is not None and not self._walking:  # the walk stopped: no step to finish
            self._use_params(self._next_params)
        p = self.params
        self.time_s += CYCLE_S
        # Non-finite sensor values (a bad perception) disable that feedback for this cycle.
        pitch = sensors.torso_pitch_rad if math.isfinite(sensors.torso_pitch_rad) else 0.0
        roll = sensors.torso_roll_rad if math.isfinite(sensors.torso_roll_rad) else 0.0
        lean = lean_matrix(pitch, roll)

        # 1. sensed and desired CoM in the level walk frame (mm)
        sensed = self._level_com_mm(sensors.joint_deg, lean)
        if not np.all(np.isfinite(sensed)):
            sensed = self.com_desired_mm.copy() if self._last_out is not None else np.zeros(3)
        desired = self._level_com_mm(self._last_out, None) if self._last_out is not None else sensed.copy()
        desired[0] += p.default_com_pos_x
        self.com_sensed_mm, self.com_desired_mm = sensed, desired

        # 2. walk / stand decision, slow-down and step-size smoothing
        if command.is_zero:
            self._zero_since_s += CYCLE_S
        else:
            self._zero_since_s = 0.0
        if not command.is_zero and not self._walking:
            self._start_walk()
        elif self._walking and self._zero_since_s >= STOP_DELAY_S:
            self._walking = False
            self._step = StepSize()
        if self._walking:
            self._com_err.append((sensed[0] - desired[0], sensed[1] - desired[1]))
            self._update_step_size(command)
            self._advance_phase()
            p = self.params  # a new step may have taken a waiting set (change_params)
            lead = p.target_lead_s / p.phase_length
            t = min(self._t + lead, self._phase_end)
            span = self._phase_end - self._phase_start
            t_hat = min(1.0, max(0.0, (t - self._phase_start) / span))
            left, right, groin = foot_targets(t, t_hat, self._left_swing, self._step, p, self._half_sep_mm)
            if left.lift_mm > 0.0 and right.lift_mm > 0.0:
                self._support = "both"  # commanded flight: report both as UT's pendulum does
            elif left.lift_mm > 0.0:
                self._support = "right"
            elif right.lift_mm > 0.0:
                self._support = "left"
            else:
                self._support = "both"
        else:
            left, right, groin = stand_targets(p, self._half_sep_mm)
            self._support = "both"

        # 3. feedback: CoM offset (mm, walk frame) and tilt rotation
        com_offset = np.array([-p.pid_com_x * sensed[0], -p.pid_com_y * sensed[1], -p.pid_com_z * sensed[2]])
        tilt_fb = lean_matrix(p.pid_tilt * pitch, p.pid_roll * roll).T
        out = self._legs_deg(left, right, groin, com_offset, tilt_fb)

        # 4. joint-level extras
        if p.balance_hip_pitch or p.balance_knee_pitch or p.balance_hip_roll or p.balance_ankle_roll:
            for s in ("l", "r"):
                out[f"{s}lj3"] += math.degrees(p.balance_hip_pitch * pitch)
                out[f"{s}lj4"] += math.degrees(p.balance_knee_pitch * pitch)
                out[f"{s}lj2"] += math.degrees(p.balance_hip_roll * roll)
                out[f"{s}lj6"] += math.degrees(p.balance_ankle_roll * roll)
        if p.balance_hip_roll_rate or p.balance_ankle_roll_rate or p.balance_ankle_pitch_rate:
            # Rate (D) terms from the gyro: they damp the sway a perturbation starts (one step on stale
            # velocities in real time grew into a roll oscillation and a fall 1-2 s later). Rates as
            # walk_engine.tilt integrates them; a non-finite reading drops both.
            roll_rate, pitch_rate = tilt_rates_rps(sensors.gyro_dps)
            if not (math.isfinite(roll_rate) and math.isfinite(pitch_rate)):
                roll_rate = pitch_rate = 0.0
            for s in ("l", "r"):
                out[f"{s}lj2"] += math.degrees(p.balance_hip_roll_rate * roll_rate)
                out[f"{s}lj6"] += math.degrees(p.balance_ankle_roll_rate * roll_rate)
                out[f"{s}lj5"] += math.degrees(p.balance_ankle_pitch_rate * pitch_rate)
        if self._model.has_toes:
            self._toes(out)
        self._arms(out, desired - sensed)
        out["hj1"] = 0.0
        out["hj2"] = 0.0
        for name, (lo, hi) in self._limits.items():
            out[name] = min(hi, max(lo, out.get(name, 0.0)))
        self._last_out = out
        return dict(out)

    def servo(self, targets_deg: Mapping[str, float], measured_deg: Mapping[str, float]) -> dict[str, float]:
        """Velocity commands (effector name -> rad/s) for ``targets_deg`` with this set's servo settings.

        Uses ``params.servo_gain`` and, with ``params.servo_prediction`` > 0, the
        previous call's commands as the still-pending ones (the server applies a
        command two cycles after the perception it answers). Call once per cycle
        and send what it returns.
        """
        p = self.params
        v = servo_velocities(targets_deg, measured_deg, self.robot_type, gain=p.servo_gain,
                             pending_rps=(self._sent_history[-1] if self._sent_history else {})
                             if p.servo_prediction > 0.0 else None,
                             prediction=p.servo_prediction)
        # With servo_late_catchup: the step just measured should have run on the command sent two calls
        # ago; if the joints moved as by the one before it (the answer came late), make up the difference.
        sent = self._sent_history
        if p.servo_late_catchup > 0.0 and self._previous_deg is not None and len(sent) == 3:
            catchup = late_step_catchup(self._previous_deg, measured_deg, sent[1], sent[0], self.robot_type)
            if catchup is not None:
                self.late_steps_caught += 1
                vmax = self._max_speed_rps
                v = {e: min(vmax[e], max(-vmax[e], x + p.servo_late_catchup * catchup.get(e, 0.0)))
                     for e, x in v.items()}
        self._previous_deg = dict(measured_deg)
        sent.append(v)
        return v

    # -- pieces -----------------------------------------------------------------
    def _start_walk(self) -> None:
        self._walking = True
        self._t = self._phase_start = -0.5
        self._phase_end = 0.5
        self._left_swing = True
        self._step = StepSize()
        self._com_err.clear()

    def _slow_factor(self) -> float:
        p = self.params
        if not self._com_err or p.max_acceptable_com_error <= p.max_normal_com_error:
            return 1.0
        n = len(self._com_err)
        ex = abs(sum(e[0] for e in self._com_err) / n)
        ey = abs(sum(e[1] for e in self._com_err) / n)
        span = p.max_acceptable_com_error - p.max_normal_com_error
        e = max((ex - p.max_normal_com_error) / span, (ey - p.max_normal_com_error) / span)
        e = min(1.0, max(0.0, e))
        return 1.0 - 2.0 * e / (1.0 + e)

    def _update_step_size(self, command: WalkCommand) -> None:
        p = self.params
        slow = self._slow_factor()
        tx = command.vx * p.max_step_size_x * slow
        ty = command.vy * p.max_step_size_y * slow
        tr = command.turn * p.max_step_size_angle * slow
        s = self._step

        def smooth(last: float, target: float, k: float, lim: float) -> float:
            v = last + k * (target - last)
            return min(lim, max(-lim, v))

        self._step = StepSize(
            smooth(s.x_mm, tx, p.pid_step_size_x, p.max_step_size_x),
            smooth(s.y_mm, ty, p.pid_step_size_y, p.max_step_size_y),
            smooth(s.turn_rad, tr, p.pid_step_size_rot, self.max_turn_rad),
        )

    def _advance_phase(self) -> None:
        p = self.params
        self._t += CYCLE_S / p.phase_length
        if self._t > self._phase_end:
            k = lipm_k(p.walk_height)
            # Match the two pendula at the boundary itself (UT uses the overshot t).
            t_new = next_phase_start(self._phase_end, k)
            if t_new <= -0.5:
                self._phase_end = 0.5
            else:
                self._phase_end = 0.5 * (self._phase_end - t_new)
            self._t = self._phase_start = t_new
            self._left_swing = not self._left_swing
            if self._next_params is not None:  # the new step starts with the waiting set
                self._use_params(self._next_params)

    def _level_com_mm(self, joint_deg: Mapping[str, float], lean: np.ndarray | None) -> np.ndarray:
        """CoM in the walk frame (mm): x, y relative to the hip centre, z above the lowest sole corner."""
        need_z = self.params.pid_com_z != 0.0
        com, sole_z = self._kin.com_and_lowest_sole_m(joint_deg, lean, with_sole=need_z)
        hip = self._hip_centre_m if lean is None else lean @ self._hip_centre_m
        w = _to_walk_mm(com - hip)
        w[2] = (com[2] - sole_z) * 1e3 if need_z else 0.0
        return w

    def _legs_deg(self, left: FootTarget, right: FootTarget, groin_rad: float,
                  com_offset_mm: np.ndarray, tilt_fb: np.ndarray) -> dict[str, float]:
        """IK for both feet (walk frame targets) -> leg angles (deg) by perceptor name."""
        out: dict[str, float] = {}
        for side, foot in (("left", left), ("right", right)):
            leg = self._legs[side]
            pos_w = np.array([foot.x_mm, foot.y_mm, foot.z_mm]) + com_offset_mm
            pos_m = tilt_fb @ (np.array([-pos_w[1], pos_w[0], pos_w[2]]) * 1e-3) + self._hip_centre_m
            # First-order foot yaw produced by the groin; the rest is pitch (toe up) and tilt feedback.
            yaw = self._axis1_z[side] * groin_rad
            rot = tilt_fb @ rot_z(yaw) @ rot_x(foot.pitch_rad)
            q = leg.solve(pos_m, rot, groin_rad).angles_rad
            for name, a in zip(leg.names, q):
                out[name] = math.degrees(a)
        return out

    def _toes(self, out: dict[str, float]) -> None:
        """Type 4: toe pitch (+ = toe up) and the ankle counter-term, as UT's cosines (t' in steps)."""
        p = self.params
        t_prime = self._t + (1.0 if self._left_swing else 0.0)
        if not self._walking:
            out["llj7"] = out["rlj7"] = 0.0
            return
        def cosine(const: float, amp: float, phase_offset: float, t_steps: float) -> float:
            return math.degrees(const + amp * math.cos(math.pi * (t_steps + phase_offset)))

        for s, tp in (("l", t_prime), ("r", t_prime + 1.0)):
            out[f"{s}lj7"] = cosine(p.toe_const_offset, p.toe_amplitude, p.toe_phase_offset, tp)
            # UT's ankle pitch sign is opposite to SimSpark's lj5 (toe up = + lj5 here).
            out[f"{s}lj5"] -= cosine(p.ankle_const_offset, p.ankle_amplitude, p.ankle_phase_offset, tp)

    def _arms(self, out: dict[str, float], com_err_mm: np.ndarray) -> None:
        """Fixed arm pose plus CoM-error offsets (deg per mm of desired - sensed)."""
        p = self.params
        ax = p.pid_arm_x * float(com_err_mm[0])
        ay = p.pid_arm_y * float(com_err_mm[1])
        out["raj1"] = out["laj1"] = p.arm_shoulder_pitch_deg + ax
        out["raj2"] = -p.arm_shoulder_roll_deg + ay
        out["laj2"] = p.arm_shoulder_roll_deg + ay
        out["raj3"] = p.arm_elbow_yaw_deg
        out["laj3"] = -p.arm_elbow_yaw_deg
        out["raj4"] = p.arm_elbow_roll_deg
        out["laj4"] = -p.arm_elbow_roll_deg


