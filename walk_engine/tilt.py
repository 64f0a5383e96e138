"""Torso tilt estimate from the ACC and GYR perceptors: a complementary filter.

Conventions (torso frame of the model: x right, y forward, z up):

* ``pitch_rad`` > 0: leaning forward (head ahead of the hips);
* ``roll_rad`` > 0: leaning to the robot's right.

The accelerometer reads the specific force (about +9.81 on z when upright), so
the gravity direction gives ``pitch = atan2(-a_y, a_z)`` and
``roll = atan2(-a_x, a_z)``; the gyro rates (deg/s, right-hand about the torso
axes) integrate as ``d pitch/dt = -w_x`` and ``d roll/dt = +w_y``. The filter
trusts the gyro at high frequency and the accelerometer at low frequency.
"""

from __future__ import annotations

import math

import numpy as np


def tilt_rates_rps(gyro_dps: np.ndarray) -> tuple[float, float]:
    """(roll rate, pitch rate), rad/s, from the gyro (3,) deg/s: ``d roll/dt = +w_y``, ``d pitch/dt = -w_x``.

    A non-finite reading stays non-finite; the caller decides what it means.
    """
    return math.radians(float(gyro_dps[1])), -math.radians(float(gyro_dps[0]))


class TiltEstimator:
    """Complementary filter: ``angle = a (angle + rate dt) + (1 - a) angle_acc``.

    ``time_constant_s`` sets ``a = tau / (tau + dt)``; 0.2 s suits a 50 Hz loop.
    Readings whose magnitude is far from 1 g (impacts) lean on the gyro only.
    """

    def __init__(self, time_constant_s: float = 0.2, dt_s: float = 0.02) -> None:
        if time_constant_s < 0 or dt_s <= 0:
            raise ValueError("time_constant_s must be >= 0 and dt_s > 0")
        self.dt_s = dt_s
        self.alpha = time_constant_s / (time_constant_s + dt_s)
        self.roll_rad = 0.0
        self.pitch_rad = 0.0
        self._started = False

    def reset(self, roll_rad: float | None = None, pitch_rad: float | None = None) -> None:
        """Forget the history and restart the filter.

        With angles (rad; one given, the other defaults to 0): start at exactly that tilt, e.g.
        ``reset(0.0, 0.0)`` after a beam, which leaves the torso level. Without: start from the
        next usable ACC reading (reported angles stay 0 until one arrives).
        """
        if roll_rad is None and pitch_rad is None:
            self.roll_rad = self.pitch_rad = 0.0
            self._started = False
            return
        roll, pitch = float(roll_rad or 0.0), float(pitch_rad or 0.0)
        if not (math.isfinite(roll) and math.isfinite(pitch)):
            raise ValueError(f"reset angles must be finite, got roll {roll_rad!r} rad, pitch {pitch_rad!r} rad")
        self.roll_rad, self.pitch_rad = roll, pitch
        self._started = True

    def update(self, gyro_dps: np.ndarray, acc_mps2: np.ndarray) -> tuple[float, float]:
        """Fold in one perception (gyro (3,) deg/s, acc (3,) m/s^2); returns (roll_rad, pitch_rad)."""
        ax, ay, az = (float(v) for v in acc_mps2)
        roll_rate, pitch_rate = tilt_rates_rps(gyro_dps)
        g = math.sqrt(ax * ax + ay * ay + az * az)
        acc_ok = math.isfinite(g) and 4.0 < g < 16.0
        if acc_ok:
            pitch_acc = math.atan2(-ay, az)
            roll_acc = math.atan2(-ax, az)
        if not self._started:
            if acc_ok:
                self.pitch_rad, self.roll_rad = pitch_acc, roll_acc
                self._started = True
            return self.roll_rad, self.pitch_rad
        pitch_pred = self.pitch_rad + pitch_rate * self.dt_s if math.isfinite(pitch_rate) else self.pitch_rad
        roll_pred = self.roll_rad + roll_rate * self.dt_s if math.isfinite(roll_rate) else self.roll_rad
        if acc_ok:
            a = self.alpha
            self.pitch_rad = a * pitch_pred + (1.0 - a) * pitch_acc
            self.roll_rad = a * roll_pred + (1.0 - a) * roll_acc
        else:
            self.pitch_rad, self.roll_rad = pitch_pred, roll_pred
        return self.roll_rad, self.pitch_rad
