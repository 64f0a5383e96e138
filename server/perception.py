"""One robot's perception as SimSpark's exact text (simspark-protocol.md section 3).

Order: ``time``, ``GS``, [gaitforge ``GT``], ``hear``..., ``GYR``, ``ACC``, then the joint and
foot-pressure perceptors in ``NaoModel.sense_order`` with ``See`` at its ("See", "") slot.
Numbers are ``%.2f`` as rcssserver3d 0.7.x writes them, or ``%.3f`` as the SimSpark-SPL fork does
(``decimals``; the same format as ``simwire.fmt_fixed``; ``nan`` stays ``nan``), integers are
integers, single spaces inside a predicate, none between predicates.

Speed: this runs for every agent every cycle, so each robot type's text is one ``%``
template per combination of feet in contact, built once and cached.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from operator import itemgetter
from typing import Any

from nao.model import NaoModel

Vec3 = Sequence[float]

_HJ = "(HJ (n {name}) (ax %.Df))"
_FRP = "(FRP (n {name}) (c %.Df %.Df %.Df) (f %.Df %.Df %.Df))"
_IMU = "(GYR (n torso) (rt %.Df %.Df %.Df))(ACC (n torso) (a %.Df %.Df %.Df))"


def _getter(names: list[str]) -> Callable[[Mapping[str, float]], tuple[float, ...]]:
    """``f(joint_deg)`` -> the angles of ``names`` as a tuple (one C-level lookup for the whole run)."""
    get = itemgetter(*names)
    return get if len(names) > 1 else (lambda joint_deg: (get(joint_deg),))


def _with_decimals(template: str, decimals: int) -> str:
    """A ``%.Df`` template with its number format fixed to ``decimals``."""
    return template.replace("%.Df", f"%.{int(decimals)}f")


def format_time(time_s: float, decimals: int = 2) -> str:
    """``(time (now 104.36))``: simulation time since server start, s."""
    return f"(time (now {time_s:.{decimals}f}))"


def format_gs(game_tail: str, unum: int | None = None, side: str | None = None) -> str:
    """``(GS (unum 1) (team left) (sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))``.

    ``game_tail`` is :meth:`server.game_state.GameState.gs_tail`; pass ``unum``/``side``
    only for the one GS right after a successful init.
    """
    if unum is not None and side is not None:
        return f"(GS (unum {unum:d}) (team {side}) {game_tail}"
    return "(GS " + game_tail


@dataclass(frozen=True)
class GroundTruth:
    """Field-frame truth for the gaitforge ``GT`` perceptor: metres, m/s, quaternion x y z w."""

    torso_pos_m: Vec3
    torso_quat_xyzw: Sequence[float]
    torso_vel_mps: Vec3
    com_m: Vec3
    lfoot_pos_m: Vec3
    rfoot_pos_m: Vec3


def format_ground_truth(gt: GroundTruth) -> str:
    """``(GT (pos x y z) (rot qx qy qz qw) (vel vx vy vz) (com x y z) (lf x y z) (rf x y z))``, 3 decimals."""
    p, q, v, c, lf, rf = gt.torso_pos_m, gt.torso_quat_xyzw, gt.torso_vel_mps, gt.com_m, gt.lfoot_pos_m, gt.rfoot_pos_m
    return (f"(GT (pos {p[0]:.3f} {p[1]:.3f} {p[2]:.3f}) (rot {q[0]:.3f} {q[1]:.3f} {q[2]:.3f} {q[3]:.3f}) "
            f"(vel {v[0]:.3f} {v[1]:.3f} {v[2]:.3f}) (com {c[0]:.3f} {c[1]:.3f} {c[2]:.3f}) "
            f"(lf {lf[0]:.3f} {lf[1]:.3f} {lf[2]:.3f}) (rf {rf[0]:.3f} {rf[1]:.3f} {rf[2]:.3f}))")


class PerceptionFormatter:
    """Formats the body perceptors of one robot type (everything from ``GYR`` on)."""

    def __init__(self, model: NaoModel, decimals: int = 2) -> None:
        self.model = model
        self._hj, self._frp, self._imu = (_with_decimals(t, decimals) for t in (_HJ, _FRP, _IMU))
        order = list(model.sense_order)
        see_at = order.index(("See", "")) if ("See", "") in order else len(order)
        #: Perceptors before and after the vision slot, as (kind, name).
        self._before_see = order[:see_at]
        self._after_see = order[see_at + 1:]
        self._frp_names = tuple(name for kind, name in order if kind == "FRP")
        #: Contact combination -> (text before See, text after See, how to read the values of each).
        self._templates: dict[tuple[bool, ...], tuple[str, str, list[tuple[str, Any]], list[tuple[str, Any]]]] = {}

    def _template(self, in_contact: tuple[bool, ...]) -> tuple[str, str, list[tuple[str, Any]], list[tuple[str, Any]]]:
        tpl = self._templates.get(in_contact)
        if tpl is None:
            touching = {n for n, on in zip(self._frp_names, in_contact) if on}

            def part(items: list[tuple[str, str]]) -> str:
                pieces = []
                for kind, name in items:
                    if kind == "HJ":
                        pieces.append(self._hj.format(name=name))
                    elif kind == "FRP" and name in touching:
                        pieces.append(self._frp.format(name=name))
                return "".join(pieces)

            tpl = (self._imu + part(self._before_see), part(self._after_see),
                   self._plan(self._before_see, touching), self._plan(self._after_see, touching))
            self._templates[in_contact] = tpl
        return tpl

    @staticmethod
    def _plan(items: list[tuple[str, str]], touching: set[str]) -> list[tuple[str, Any]]:
        """How to read one template's values: runs of joint names (one itemgetter each) and feet."""
        plan: list[tuple[str, Any]] = []
        run: list[str] = []
        for kind, name in items:
            if kind == "HJ":
                run.append(name)
            elif kind == "FRP" and name in touching:
                if run:
                    plan.append(("HJ", _getter(run)))
                    run = []
                plan.append(("FRP", name))
        if run:
            plan.append(("HJ", _getter(run)))
        return plan

    @staticmethod
    def _values(plan: list[tuple[str, Any]], joint_deg: Mapping[str, float],
                frp: Mapping[str, tuple[Vec3, Vec3]], out: list[float]) -> None:
        for kind, what in plan:
            if kind == "HJ":
                out += what(joint_deg)
            else:
                c, f = frp[what]
                out += (c[0], c[1], c[2], f[0], f[1], f[2])

    def body(self, gyro_dps: Vec3, acc_mps2: Vec3, joint_deg: Mapping[str, float],
             frp: Mapping[str, tuple[Vec3, Vec3]], vision: str = "") -> str:
        """``(GYR ...)(ACC ...)(HJ ...)...[vision](HJ ...)...(FRP ...)...`` in sense order.

        ``gyro_dps``: torso angular velocity (3,), deg/s; ``acc_mps2``: proper acceleration (3,),
        m/s^2; ``joint_deg``: perceptor name -> angle, deg; ``frp``: name -> (centre of pressure
        (3,) m, force (3,) N) for the feet in contact only; ``vision``: a ready ``(See ...)``.
        """
        key = tuple(name in frp for name in self._frp_names)
        before, after, plan_before, plan_after = self._template(key)
        v1: list[float] = [gyro_dps[0], gyro_dps[1], gyro_dps[2], acc_mps2[0], acc_mps2[1], acc_mps2[2]]
        self._values(plan_before, joint_deg, frp, v1)
        v2: list[float] = []
        self._values(plan_after, joint_deg, frp, v2)
        return (before % tuple(v1)) + vision + (after % tuple(v2))
