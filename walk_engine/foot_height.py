"""Swing-foot height profiles and the paper's periodic gait terms.

Two profiles drive the commanded foot height:

* UT's raised cosine (ut-walk.md 1.4): ``h = 0.5 (1 - cos(2 pi (t - fg) / fa))``
  for ``fg < t < fg + fa`` of the normalised step phase ``t`` in [0, 1], else 0,
  scaled by ``step_height``; only the swing foot lifts.
* The paper's sinusoidal reference (Li, Li and Tao 2023, eq. 11-12):
  ``h_left = max(0, h sin(2 pi t / T + delta) - dh)`` and the right foot half a
  period later. ``t / T`` is the gait-cycle phase in [0, 1): the left foot's
  swing is the first half of the cycle.

The periodic penalty of eq. 13, ``a |xi| + b dxi/dt``, and the imitation reward
of eq. 14 are provided for tasks (rewards) to call.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

Side = Literal["left", "right"]


def raised_cosine_fraction(step_phase: float, fraction_on_ground: float, fraction_in_air: float) -> float:
    """UT's swing-lift fraction in [0, 1] at normalised step phase ``step_phase`` in [0, 1]."""
    if fraction_in_air <= 0.0:
        return 0.0
    u = (step_phase - fraction_on_ground) / fraction_in_air
    if u <= 0.0 or u >= 1.0:
        return 0.0
    return 0.5 * (1.0 - math.cos(2.0 * math.pi * u))


def sine_reference_height(cycle_phase: float, side: Side, h: float, dh: float, delta_rad: float = 0.0) -> float:
    """Paper eq. 11 (left) / eq. 12 (right): reference foot height, in the unit of ``h`` and ``dh``.

    ``cycle_phase`` is ``t / T`` (gait-cycle fraction; any real, periodic with 1).
    """
    shift = 0.0 if side == "left" else math.pi
    return max(0.0, h * math.sin(2.0 * math.pi * cycle_phase + delta_rad + shift) - dh)


def sine_reference_heights(t_s: np.ndarray, period_s: float, h: float, dh: float,
                           delta_rad: float = 0.0) -> np.ndarray:
    """Eq. 11-12 over a time array ``t_s`` (n,) in seconds: heights (n, 2), columns [left, right]."""
    arg = 2.0 * np.pi * np.asarray(t_s, dtype=float) / period_s + delta_rad
    left = np.maximum(0.0, h * np.sin(arg) - dh)
    right = np.maximum(0.0, h * np.sin(arg + np.pi) - dh)
    return np.stack([left, right], axis=-1)


def gait_progress(cycle_phase: float, side: Side, delta_rad: float = 0.0) -> float:
    """The relative cycle progress xi in [-1, 1] of one foot used by eq. 13: ``sin(2 pi t/T + delta)``.

    Positive while that foot's reference swings (lifted part of eq. 11/12), negative in its support part.
    """
    shift = 0.0 if side == "left" else math.pi
    return math.sin(2.0 * math.pi * cycle_phase + delta_rad + shift)


def gait_progress_rate(cycle_phase: float, side: Side, period_s: float, delta_rad: float = 0.0) -> float:
    """d(xi)/dt of :func:`gait_progress`, 1/s."""
    shift = 0.0 if side == "left" else math.pi
    return 2.0 * math.pi / period_s * math.cos(2.0 * math.pi * cycle_phase + delta_rad + shift)


def periodic_penalty(xi: float, dxi_dt: float, a: float, b: float) -> float:
    """Paper eq. 13: ``a |xi| + b dxi/dt``.

    Per the paper, raise ``a`` in single support (weights foot speed up, contact
    force down) and ``b`` in double support (weights contact force up).
    """
    return a * abs(xi) + b * dxi_dt


def imitation_reward(ref_heights_m: np.ndarray, foot_heights_m: np.ndarray, scale_m: float = 0.05) -> float:
    """Paper eq. 14, first term: ``exp(-sum((h_ref - h_foot)^2) / scale^2)`` over both feet ((2,) arrays, m)."""
    d = np.asarray(ref_heights_m, float) - np.asarray(foot_heights_m, float)
    return float(np.exp(-float(np.dot(d, d)) / (scale_m * scale_m)))
