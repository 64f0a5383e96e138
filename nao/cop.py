"""Centre of pressure of the feet (the ZMP on flat ground) from the FRP foot-force readings.

SimSpark's force resistance perceptor (``FRP``) reports, for each foot body in contact (and
each toe, robot type 4), the contact point ``c`` (m) and the summed contact force ``f`` (N),
both in that body's frame, ``c`` relative to the body's box centre. On level ground the zero
moment point is the centre of pressure of the ground reaction (Vukobratovic), so one formula
serves the reward's ZMP term and the evaluation plots::

    CoP = sum_k f_z,k p_k / sum_k f_z,k      p_k = foot_pos + R_z(model yaw) (offset_k + c_k)

over the FRP readings ``k`` of the feet that carry more than ``min_force_n``, with ``offset_k``
the reading body's centre in its foot's frame (0 for the foot, the toe's place in front of it
for a toe). Approximations, both fine while walking: the soles are level and turned like the
torso (only the model yaw turns a foot-frame point into the field frame), and the toe joint is
at 0. It is computed in two steps, per foot (:func:`foot_pressure`) and over the feet
(:func:`centre_of_pressure_m`); the force-weighted mean of the per-foot means is the mean over
all readings. Feet are ordered ``[left, right]``.

Pure numpy and the standard library; imports nothing of gaitforge outside :mod:`nao`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import cache

import numpy as np

from nao.model import ROBOT_TYPES, nao_model
from nao.spatial import rot_z

#: FRP reading: (contact point (3,) m, force (3,) N), both in the reading body's frame.
FrpReading = tuple[Sequence[float] | np.ndarray, Sequence[float] | np.ndarray]

#: Foot-frame prefixes of the FRP names, in the ``[left, right]`` order of the rows.
FOOT_PREFIXES = ("l", "r")
#: A foot presses on the ground above this vertical force, N (below: read as lifted).
CONTACT_FORCE_N = 1.0


@cache
def _frp_offsets_m() -> dict[str, tuple[float, float, float]]:
    """FRP name -> centre of its body in its foot's frame, m, the same for every type that has it."""
    offsets: dict[str, tuple[float, float, float]] = {}
    for robot_type in ROBOT_TYPES:
        model = nao_model(robot_type)
        for name, body in model.frp_bodies.items():
            at = model.body(body).pos_m
            foot = model.body(f"{name[0]}foot").pos_m
            offset = (at[0] - foot[0], at[1] - foot[1], at[2] - foot[2])
            if offsets.setdefault(name, offset) != offset:
                raise RuntimeError(f"FRP {name} sits at different places on different robot types")
    return offsets


def frp_offset_in_foot_m(frp_name: str) -> np.ndarray:
    """Centre of FRP ``frp_name``'s body in its foot's frame (3,), m: 0 for ``lf``/``rf``, the toe for ``lf1``/``rf1``."""
    try:
        return np.array(_frp_offsets_m()[frp_name])
    except KeyError:
        raise ValueError(f"unknown FRP name {frp_name!r}; expected one of {sorted(_frp_offsets_m())}") from None


def foot_pressure(readings: Mapping[str, FrpReading]) -> tuple[np.ndarray, np.ndarray]:
    """Per foot ``[left, right]``: centre of pressure in the foot frame (2, 3), m, and vertical force (2,), N.

    ``readings``: FRP name (``lf``, ``rf``, ``lf1``, ``rf1``) -> (contact point, force) in that
    body's frame; a foot's toe adds to the foot. Only pressing readings count: a negative
    vertical force (a tipped foot) or a non-finite value weighs 0. A foot without pressure has
    force 0 and its centre of pressure at the foot centre (0, 0, 0).
    """
    cop = np.zeros((2, 3))
    force = np.zeros(2)
    for name, (centre, frp_force) in readings.items():
        offset = frp_offset_in_foot_m(name)
        c = np.asarray(centre, dtype=float)
        fz = float(np.asarray(frp_force, dtype=float)[2])
        if not (fz > 0.0 and math.isfinite(fz) and np.all(np.isfinite(c))):
            continue
        row = FOOT_PREFIXES.index(name[0])
        cop[row] += fz * (offset + c)
        force[row] += fz
    pressed = force > 0.0
    cop[pressed] /= force[pressed, None]
    return cop, force


def centre_of_pressure_m(foot_pos_m: np.ndarray, foot_cop_local_m: np.ndarray, foot_force_n: np.ndarray,
                         model_yaw_rad: float, min_force_n: float = CONTACT_FORCE_N) -> np.ndarray | None:
    """Field-frame centre of pressure (3,), m, of the feet carrying more than ``min_force_n``; None when none does.

    ``foot_pos_m`` (N, 3): foot box centres in the field frame; ``foot_cop_local_m`` (N, 3)
    and ``foot_force_n`` (N,): :func:`foot_pressure`'s rows; ``model_yaw_rad``: the torso's
    model yaw (:func:`nao.spatial.model_yaw_rad`), which turns a foot-frame point into the field.
    """
    force = np.asarray(foot_force_n, dtype=float)
    contact = force > min_force_n
    if not contact.any():
        return None
    points = (np.asarray(foot_pos_m, dtype=float)[contact]
              + np.asarray(foot_cop_local_m, dtype=float)[contact] @ rot_z(model_yaw_rad).T)
    weight = force[contact]
    return (weight[:, None] * points).sum(axis=0) / weight.sum()
