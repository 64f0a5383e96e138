"""The UT-style foot trajectories: pure functions of the phase, the step size and the parameters.

Walk frame ("W"): x forward, y left, z up, millimetres, origin at the hip
centre (midpoint of the two hip joints); rotations in radians. Phase state:

* ``t``: UT's phase variable, running from ``phase_start`` (about -0.5) to
  ``phase_end`` (about 0.5) during one step; it drives the LIPM sway;
* ``t_hat = (t - phase_start) / (phase_end - phase_start)`` in [0, 1]: the
  normalised step phase that drives x, side steps, height and yaw, so that
  every trajectory meets itself at a phase switch;
* ``left_swing``: whether the left foot is the swing foot in this step.

Trajectories follow ut-walk.md 1.3-1.4 (see docs/walk_engine.md for the
deliberate differences: normalised phase, a swing sigmoid that always ends
where the next stance starts, and linear stance side-step blends).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from walk_engine.foot_height import raised_cosine_fraction, sine_reference_height
from walk_engine.params import WalkParams

#: Gravity used by UT's pendulum constant k = sqrt(g / walk_height), mm/s^2.
GRAVITY_MMPS2 = 9806.65
_SIGMOID_STEEPNESS = 10.0


@dataclass(frozen=True)
class StepSize:
    """Displacement per step: forward ``x_mm``, left ``y_mm``, counter-clockwise ``turn_rad``."""

    x_mm: float = 0.0
    y_mm: float = 0.0
    turn_rad: float = 0.0


@dataclass(frozen=True)
class FootTarget:
    """One foot's target in the walk frame: ankle point (mm), yaw/pitch (rad), lift above stance (mm)."""

    x_mm: float
    y_mm: float
    z_mm: float
    pitch_rad: float  # > 0: toe up
    lift_mm: float  # commanded height above the stance level (0 = on the ground)


def lipm_k(walk_height_mm: float) -> float:
    """UT's pendulum constant ``sqrt(g / h)`` (1/s, used per phase unit)."""
    return math.sqrt(GRAVITY_MMPS2 / walk_height_mm)


def shift_fraction(t: float, k: float) -> float:
    """LIPM sway fraction ``-1 + 0.5 (cosh(k t / 2) - 1)``: -1 at mid-stance."""
    return -1.0 + 0.5 * (math.cosh(k * t / 2.0) - 1.0)


def next_phase_start(t_end: float, k: float) -> float:
    """Start of the next step so the two pendula meet: ``cosh(k t_new/2) = 6 - cosh(k t_end/2)``."""
    arg = 6.0 - math.cosh(k * t_end / 2.0)
    if arg < 1.0:
        return -0.5
    return -abs(math.acosh(arg)) / (k / 2.0)


def _sigmoid01(u: float) -> float:
    """UT's normalised logistic on [0, 1] (steepness 10), 0 at u = 0 and 1 at u = 1."""
    lo = 1.0 / (1.0 + math.exp(_SIGMOID_STEEPNESS * 0.5))
    hi = 1.0 / (1.0 + math.exp(-_SIGMOID_STEEPNESS * 0.5))
    s = 1.0 / (1.0 + math.exp(-_SIGMOID_STEEPNESS * (u - 0.5)))
    return (s - lo) / (hi - lo)


def _cos_blend(u: float) -> float:
    """0 -> 1 half-cosine blend on u in [0, 1], clamped outside."""
    if u <= 0.0:
        return 0.0
    if u >= 1.0:
        return 1.0
    return 0.5 * (1.0 - math.cos(math.pi * u))


def moving_fraction(t_hat: float, p: WalkParams) -> float:
    """Progress u in [0, 1] of the swing foot through its x/y/yaw moving window."""
    if p.fraction_moving <= 0.0:
        return 1.0 if t_hat >= p.fraction_still else 0.0
    return min(1.0, max(0.0, (t_hat - p.fraction_still) / p.fraction_moving))


def stance_x(t_hat: float, step_x_mm: float, p: WalkParams) -> float:
    """Stance foot x (mm, without the common forward offset): moves back one step per phase."""
    return (1.0 - t_hat + p.fraction_still) * step_x_mm


def swing_x(t_hat: float, step_x_mm: float, p: WalkParams) -> float:
    """Swing foot x (mm): with the ground, then a sigmoid forward, then with the ground again.

    Starts where the last stance ended (``fs * step``) and ends where the next
    stance starts (``(1 + fs) * step``) for any ``fraction_moving``.
    """
    fs, fm = p.fraction_still, p.fraction_moving
    if t_hat < fs:
        return (fs - t_hat) * step_x_mm
    if t_hat >= fs + fm:
        return (2.0 + fs - t_hat) * step_x_mm
    x_end = (2.0 - fm) * step_x_mm  # the after-window value at the window's end
    return x_end * _sigmoid01(moving_fraction(t_hat, p))


def side_offsets(t_hat: float, left_swing: bool, step_y_mm: float, p: WalkParams) -> tuple[float, float]:
    """Side-step offsets (left, right) in mm.

    The foot on the side of travel leads: it steps out during its swing
    (0 -> 1 step) and drifts back during its stance (1 -> 0); the trailing foot
    drifts out during its stance (0 -> -1) and closes during its swing (-1 -> 0).
    The feet therefore never come closer than their nominal separation.
    """
    if step_y_mm == 0.0:
        return 0.0, 0.0
    blend = _cos_blend(moving_fraction(t_hat, p))
    lead_is_left = step_y_mm > 0.0
    lead_swings = left_swing == lead_is_left
    if lead_swings:
        lead, trail = blend, -t_hat
    else:
        lead, trail = 1.0 - t_hat, blend - 1.0
    if lead_is_left:
        return lead * step_y_mm, trail * step_y_mm
    return trail * step_y_mm, lead * step_y_mm


def groin_angle(t_hat: float, left_swing: bool, turn_rad: float, p: WalkParams) -> float:
    """Hip yaw-pitch (rad, <= 0, both legs): opens while the leg on the turning side swings."""
    if turn_rad == 0.0:
        return 0.0
    blend = _cos_blend(moving_fraction(t_hat, p))
    swing_on_turn_side = left_swing == (turn_rad > 0.0)
    amp = abs(turn_rad)
    return -amp * blend if swing_on_turn_side else -amp * (1.0 - blend)


def swing_ankle_pitch(t_hat: float, p: WalkParams) -> float:
    """Swing-foot pitch (rad, > 0 = toe up) over the last ``2 (1 - fg - fa)`` of the phase (UT)."""
    window = 2.0 * (1.0 - p.fraction_on_ground - p.fraction_in_air)
    if window <= 0.0:
        return 0.0
    start = 1.0 - window
    if t_hat <= start:
        return 0.0
    u = (t_hat - start) / window
    return -p.swing_ankle_offset * 0.5 * (1.0 - math.cos(2.0 * math.pi * u))


def cycle_phase(t_hat: float, left_swing: bool) -> float:
    """Gait-cycle phase in [0, 1): the left swing is [0, 0.5), the right swing [0.5, 1)."""
    return (0.5 * t_hat + (0.0 if left_swing else 0.5)) % 1.0


def foot_lifts(t_hat: float, left_swing: bool, p: WalkParams) -> tuple[float, float]:
    """Commanded lift (mm) of (left, right) for the selected swing profile."""
    if p.swing_profile == "sine":
        c = cycle_phase(t_hat, left_swing)
        return (sine_reference_height(c, "left", p.sine_h_mm, p.sine_dh_mm, p.sine_delta_rad),
                sine_reference_height(c, "right", p.sine_h_mm, p.sine_dh_mm, p.sine_delta_rad))
    lift = p.step_height * raised_cosine_fraction(t_hat, p.fraction_on_ground, p.fraction_in_air)
    return (lift, 0.0) if left_swing else (0.0, lift)


def foot_targets(t: float, t_hat: float, left_swing: bool, step: StepSize, p: WalkParams,
                 half_separation_mm: float) -> tuple[FootTarget, FootTarget, float]:
    """(left, right, groin_rad): both feet in the walk frame for one phase instant."""
    k = lipm_k(p.walk_height)
    sway = p.shift_amount * shift_fraction(t, k)
    fwd = p.fwd_offset - step.x_mm * p.fwd_offset_factor
    # Lateral: the stance foot sits at +-sep/2 + sway (mirrored); the swing foot rides along.
    if left_swing:
        y_right = -half_separation_mm - sway
        y_left = y_right + 2.0 * half_separation_mm
        x_left, x_right = swing_x(t_hat, step.x_mm, p), stance_x(t_hat, step.x_mm, p)
    else:
        y_left = half_separation_mm + sway
        y_right = y_left - 2.0 * half_separation_mm
        x_left, x_right = stance_x(t_hat, step.x_mm, p), swing_x(t_hat, step.x_mm, p)
    side_l, side_r = side_offsets(t_hat, left_swing, step.y_mm, p)
    lift_l, lift_r = foot_lifts(t_hat, left_swing, p)
    pitch = swing_ankle_pitch(t_hat, p)
    z0 = -p.walk_height
    left = FootTarget(x_left + fwd, y_left + side_l, z0 + lift_l, pitch if left_swing else 0.0, lift_l)
    right = FootTarget(x_right + fwd, y_right + side_r, z0 + lift_r, 0.0 if left_swing else pitch, lift_r)
    return left, right, groin_angle(t_hat, left_swing, step.turn_rad, p)


def stand_targets(p: WalkParams, half_separation_mm: float) -> tuple[FootTarget, FootTarget, float]:
    """Standing feet: under the hips (plus spread), ``fwd_offset`` forward, ``walk_height`` down."""
    z0 = -p.walk_height
    return (FootTarget(p.fwd_offset, half_separation_mm, z0, 0.0, 0.0),
            FootTarget(p.fwd_offset, -half_separation_mm, z0, 0.0, 0.0), 0.0)
