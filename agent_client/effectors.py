"""Text of the messages an agent sends: scene, init, beam, joint velocities, syn.

Hinge effector values are joint motor velocities in rad/s (``protocol.md``,
SimSpark's ``HingeEffector``), written compactly with 4 decimals. Non-finite
values are never sent: SimSpark turns ``nan`` into the negative speed limit.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from simwire.text import check_name

SYN = "(syn)"
#: Highest uniform number (SimSpark: 11 players a team).
MAX_UNUM = 11



def scene_message(robot_type: int, use_nao_rsg: bool = False) -> str:
    """``(scene rsg/agent/nao/nao_hetero.rsg T)``, or ``nao.rsg`` (type 0 only) when asked."""
    if use_nao_rsg:
        if robot_type != 0:
            raise ValueError("rsg/agent/nao/nao.rsg is robot type 0; use nao_hetero.rsg for other types")
        return "(scene rsg/agent/nao/nao.rsg)"
    return f"(scene rsg/agent/nao/nao_hetero.rsg {int(robot_type)})"


def validate_team_name(team: str) -> str:
    """Return ``team`` if the server will take it (:func:`simwire.text.check_name`), else raise ValueError."""
    return check_name(team, "team name")


def init_message(unum: int, team: str) -> str:
    """``(init (unum N)(teamname T))``; unum 0 lets the server choose."""
    if not 0 <= unum <= MAX_UNUM:
        raise ValueError(f"unum must be 0 (server picks) or 1..{MAX_UNUM}, got {unum}")
    return f"(init (unum {int(unum)})(teamname {validate_team_name(team)}))"


def beam_message(x_m: float, y_m: float, rot_deg: float) -> str:
    """``(beam x y rot)`` in the agent's team frame (rot 0 faces the opponent goal)."""
    for name, v in (("x", x_m), ("y", y_m), ("rot", rot_deg)):
        if not math.isfinite(v):
            raise ValueError(f"beam {name} must be finite, got {v}")
    return f"(beam {x_m:.4f} {y_m:.4f} {rot_deg:.4f})"


def _fmt_velocity(value_rps: float) -> str:
    text = f"{value_rps:.4f}"
    # "-0.0000" is legal but wastes a byte and reads oddly in logs.
    return "0.0000" if text == "-0.0000" else text


def joint_velocity_message(velocities_rps: Mapping[str, float], order: Iterable[str] | None = None) -> str:
    """``(he1 v)(he2 v)...`` for every effector in ``order`` (default: the mapping's order).

    Missing or non-finite velocities are sent as 0 so that no joint keeps a stale
    sticky command from a bad computation.
    """
    names = velocities_rps.keys() if order is None else order
    parts = []
    for name in names:
        v = velocities_rps.get(name, 0.0)
        if not math.isfinite(v):
            v = 0.0
        parts.append(f"({name} {_fmt_velocity(v)})")
    return "".join(parts)
