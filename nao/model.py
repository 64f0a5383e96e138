"""The SimSpark Nao robot, types 0-4, as one declarative description.

This module is the single definition of the robot: the server's pybullet model
builder and the walk engine's kinematics both read it. Values come from the
rcssserver3d 0.7.3 RSG files (``nao_hetero.rsg``, ``naoleg.rsg``,
``naolegtoe.rsg``, ``naoarm.rsg``, ``naoneckhead.rsg``, ``naorobottypes.rb``).

Frames: every position is torso-relative in metres, with the robot in its build
pose (all joints 0): x = robot's right, y = forward, z = up. All body frames are
aligned with the torso frame in the build pose, so joint axes are torso-frame
vectors as well. A joint angle is the child body's rotation relative to its
parent about ``axis`` (right-hand rule), in degrees on the wire.

Pure data plus a few formulas: imports nothing else of gaitforge. The ``nao``
package is the one home of the robot's facts; the server, the agent, the walk
engine and the tasks all import it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache
from typing import Literal

#: One simulation cycle, s (SimSpark's 20 ms step; every perception is one cycle).
CYCLE_S = 0.02
#: Standard gravity of SimSpark's world, m/s^2 (the accelerometer reads about +this on z at rest).
GRAVITY_MPS2 = 9.81
#: SimSpark's default joint speed limit, pi * 351.77 / 180 rad/s.
MAX_JOINT_SPEED_RPS = math.pi * 351.77 / 180.0
#: Maximum motor torque of every hinge, N*m (hingejoint.rsg setMaxMotorForce).
MAX_MOTOR_TORQUE_NM = 10.0
#: Linear and angular drag coefficient of every body (dragcontroller.rsg).
BODY_DRAG = 0.01
#: Height of the torso centre after beam/init, m (SimSpark's AgentRadius).
BEAM_TORSO_HEIGHT_M = 0.4
#: Camera position relative to the torso centre, m (head sphere centre).
CAMERA_REL_TORSO_M = (0.0, 0.0, 0.155)

ROBOT_TYPES = (0, 1, 2, 3, 4)

Shape = Literal["box", "sphere", "capsule"]


@dataclass(frozen=True)
class TypeParams:
    """The values that differ between the heterogeneous types (naorobottypes.rb)."""

    hip1_rel_torso_x_m: float
    hip1_rel_torso_z_m: float
    thigh_rel_hip2_z_m: float
    ankle_rel_shank_z_m: float
    elbow_rel_upperarm_y_m: float
    lj5_max_speed_rps: float
    lj6_max_speed_rps: float
    toe_length_m: float | None  # None: no toe joint


TYPE_PARAMS: dict[int, TypeParams] = {
    0: TypeParams(0.055, -0.115, -0.04, -0.055, 0.07, MAX_JOINT_SPEED_RPS, MAX_JOINT_SPEED_RPS, None),
    1: TypeParams(0.055, -0.115, -0.05832, -0.07332, 0.10664, MAX_JOINT_SPEED_RPS, MAX_JOINT_SPEED_RPS, None),
    2: TypeParams(0.055, -0.115, -0.04, -0.055, 0.07, 8.80667, 3.47234, None),
    3: TypeParams(0.072954143, -0.115, -0.067868424, -0.082868424, 0.125736848,
                  MAX_JOINT_SPEED_RPS, MAX_JOINT_SPEED_RPS, None),
    4: TypeParams(0.055, -0.115, -0.04, -0.055, 0.07, MAX_JOINT_SPEED_RPS, MAX_JOINT_SPEED_RPS, 0.035517656),
}


@dataclass(frozen=True)
class Body:
    """One rigid body of the robot.

    ``size_m`` is ``(lx, ly, lz)`` for a box, ``(radius,)`` for a sphere and
    ``(radius, cylinder_length)`` for a capsule along z.
    """

    name: str
    shape: Shape
    size_m: tuple[float, ...]
    mass_kg: float
    pos_m: tuple[float, float, float]
    collides: bool
    #: Name of the SimSpark ObjectState marker on this body (seen by vision), if any.
    marker: str | None = None

    def inertia_diag_kgm2(self) -> tuple[float, float, float]:
        """Principal moments of inertia of the uniform solid, kg*m^2 (ODE's dMass*Total)."""
        m = self.mass_kg
        if self.shape == "box":
            lx, ly, lz = self.size_m
            return (m / 12 * (ly**2 + lz**2), m / 12 * (lx**2 + lz**2), m / 12 * (lx**2 + ly**2))
        if self.shape == "sphere":
            (r,) = self.size_m
            i = 0.4 * m * r * r
            return (i, i, i)
        r, length = self.size_m
        # dMassSetCapsule with unit density, then scaled to the total mass.
        m_cyl = math.pi * r * r * length
        m_caps = 4.0 / 3.0 * math.pi * r**3
        i_xy = (m_cyl * (0.25 * r * r + length * length / 12.0)
                + m_caps * (0.4 * r * r + 0.375 * r * length + 0.25 * length * length))
        i_z = (0.5 * m_cyl + 0.4 * m_caps) * r * r
        scale = m / (m_cyl + m_caps)
        return (i_xy * scale, i_xy * scale, i_z * scale)


@dataclass(frozen=True)
class Joint:
    """One hinge joint: child body rotating relative to its parent."""

    perceptor: str  # e.g. "rlj3", the HJ name
    effector: str  # e.g. "rle3"
    child: str
    parent: str
    anchor_m: tuple[float, float, float]
    axis: tuple[float, float, float]
    min_deg: float
    max_deg: float
    max_speed_rps: float

    @property
    def min_rad(self) -> float:
        return math.radians(self.min_deg)

    @property
    def max_rad(self) -> float:
        return math.radians(self.max_deg)


@dataclass(frozen=True)
class NaoModel:
    """The complete description of one robot type.

    ``bodies`` lists the torso first, then every body after its parent.
    ``joints`` is in SimSpark's perceptor order (HJ order of the scene graph).
    ``sense_order`` is the full order of joint and foot-pressure perceptors as
    SimSpark emits them after ``ACC``: entries ``("HJ", perceptor)``,
    ``("FRP", frp_name)`` and ``("See", "")`` where vision goes.
    """

    robot_type: int
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]
    #: FRP perceptor name -> body it sits on ("rf" -> "rfoot", "rf1" -> "rtoe").
    frp_bodies: dict[str, str]
    sense_order: tuple[tuple[str, str], ...]

    def body(self, name: str) -> Body:
        for b in self.bodies:
            if b.name == name:
                return b
        raise KeyError(name)

    def joint(self, name: str) -> Joint:
        """Look a joint up by perceptor (``rlj3``) or effector (``rle3``) name."""
        for j in self.joints:
            if j.perceptor == name or j.effector == name:
                return j
        raise KeyError(name)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Perceptor names in order: hj1, hj2, raj1..raj4, laj1..laj4, rlj1.., llj1.."""
        return tuple(j.perceptor for j in self.joints)

    @property
    def effector_names(self) -> tuple[str, ...]:
        return tuple(j.effector for j in self.joints)

    @property
    def total_mass_kg(self) -> float:
        return sum(b.mass_kg for b in self.bodies)

    @property
    def sole_z_m(self) -> float:
        """Torso-relative height of the sole (bottom of the foot box) in the build pose."""
        foot = self.body("rfoot")
        return foot.pos_m[2] - foot.size_m[2] / 2

    @property
    def has_toes(self) -> bool:
        return any(b.name == "rtoe" for b in self.bodies)


def _add(a: tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _side(lr: float, right: tuple[float, float], left: tuple[float, float]) -> tuple[float, float]:
    return right if lr > 0 else left


@cache
def nao_model(robot_type: int = 0) -> NaoModel:
    """Build the description of Nao type ``robot_type`` (0-4)."""
    if robot_type not in TYPE_PARAMS:
        raise ValueError(f"unknown Nao robot type {robot_type!r}; expected one of {ROBOT_TYPES}")
    p = TYPE_PARAMS[robot_type]
    vmax = MAX_JOINT_SPEED_RPS
    bodies: list[Body] = [
        Body("torso", "box", (0.1, 0.1, 0.18), 1.2171, (0.0, 0.0, 0.0), True),
        Body("neck", "capsule", (0.015, 0.08), 0.05, (0.0, 0.0, 0.09), True),
        Body("head", "sphere", (0.065,), 0.35, CAMERA_REL_TORSO_M, True, marker="head"),
    ]
    joints: list[Joint] = [
        Joint("hj1", "he1", "neck", "torso", (0.0, 0.0, 0.09), (0.0, 0.0, 1.0), -120, 120, vmax),
        Joint("hj2", "he2", "head", "neck", (0.0, 0.0, 0.15), (1.0, 0.0, 0.0), -45, 45, vmax),
    ]
    sense: list[tuple[str, str]] = [("HJ", "hj1"), ("HJ", "hj2"), ("See", "")]

    # Arms (naoarm.rsg): right first, then left.
    for lr, s in ((1.0, "r"), (-1.0, "l")):
        shoulder = (lr * 0.098, 0.0, 0.075)
        upperarm = _add(shoulder, (lr * 0.01, 0.02, 0.0))
        elbow = _add(upperarm, (lr * -0.01, p.elbow_rel_upperarm_y_m, 0.009))
        lowerarm = _add(elbow, (0.0, 0.05, 0.0))
        bodies += [
            Body(f"{s}shoulder", "sphere", (0.01,), 0.07, shoulder, False),
            Body(f"{s}upperarm", "box", (0.07, 0.08, 0.06), 0.15, upperarm, True),
            Body(f"{s}elbow", "sphere", (0.01,), 0.035, elbow, False),
            Body(f"{s}lowerarm", "box", (0.05, 0.11, 0.05), 0.2, lowerarm, True, marker=f"{s}lowerarm"),
        ]
        aj2 = _side(lr, (-95, 1), (-1, 95))
        aj4 = _side(lr, (-1, 90), (-90, 1))
        joints += [
            Joint(f"{s}aj1", f"{s}ae1", f"{s}shoulder", "torso", shoulder, (1.0, 0.0, 0.0), -120, 120, vmax),
            Joint(f"{s}aj2", f"{s}ae2", f"{s}upperarm", f"{s}shoulder", shoulder, (0.0, 0.0, 1.0), *aj2, vmax),
            Joint(f"{s}aj3", f"{s}ae3", f"{s}elbow", f"{s}upperarm", elbow, (0.0, 1.0, 0.0), -120, 120, vmax),
            Joint(f"{s}aj4", f"{s}ae4", f"{s}lowerarm", f"{s}elbow", elbow, (0.0, 0.0, 1.0), *aj4, vmax),
        ]
        sense += [("HJ", f"{s}aj{k}") for k in range(1, 5)]

    # Legs (naoleg.rsg / naolegtoe.rsg): right first, then left.
    frp_bodies: dict[str, str] = {}
    for lr, s in ((1.0, "r"), (-1.0, "l")):
        hip = (lr * p.hip1_rel_torso_x_m, -0.01, p.hip1_rel_torso_z_m)
        thigh = _add(hip, (0.0, 0.01, p.thigh_rel_hip2_z_m))
        shank = _add(thigh, (0.0, 0.005, -0.125))
        ankle = _add(shank, (0.0, -0.01, p.ankle_rel_shank_z_m))
        knee_anchor = _add(shank, (0.0, -0.01, 0.045))
        bodies += [
            Body(f"{s}hip1", "sphere", (0.01,), 0.09, hip, False),
            Body(f"{s}hip2", "sphere", (0.01,), 0.125, hip, False),
            Body(f"{s}thigh", "box", (0.07, 0.07, 0.14), 0.275, thigh, True),
            Body(f"{s}shank", "box", (0.08, 0.07, 0.11), 0.225, shank, True),
            Body(f"{s}ankle", "sphere", (0.01,), 0.125, ankle, False),
        ]
        if p.toe_length_m is None:
            foot = _add(ankle, (0.0, 0.03, -0.04))
            bodies.append(Body(f"{s}foot", "box", (0.08, 0.16, 0.02), 0.2, foot, True, marker=f"{s}foot"))
        else:
            toe_len = p.toe_length_m
            foot_len = 0.16 - toe_len
            toe_mass_ratio = toe_len / 0.16 * 0.5
            foot = _add(ankle, (0.0, foot_len * 0.5 - 0.05, -0.04))
            toe = _add(foot, (0.0, 0.08, -0.005))
            bodies += [
                Body(f"{s}foot", "box", (0.08, foot_len, 0.02), (1 - toe_mass_ratio) * 0.2, foot, True,
                     marker=f"{s}foot"),
                Body(f"{s}toe", "box", (0.08, toe_len, 0.01), toe_mass_ratio * 0.2, toe, True),
            ]
        ankle_roll_anchor = _add(foot, (0.0, -0.03, 0.035))
        lj2 = _side(lr, (-45, 25), (-25, 45))
        lj6 = _side(lr, (-25, 45), (-45, 25))
        joints += [
            Joint(f"{s}lj1", f"{s}le1", f"{s}hip1", "torso", hip, (-0.7071, 0.0, lr * 0.7071), -90, 1, vmax),
            Joint(f"{s}lj2", f"{s}le2", f"{s}hip2", f"{s}hip1", hip, (0.0, 1.0, 0.0), *lj2, vmax),
            Joint(f"{s}lj3", f"{s}le3", f"{s}thigh", f"{s}hip2", hip, (1.0, 0.0, 0.0), -25, 100, vmax),
            Joint(f"{s}lj4", f"{s}le4", f"{s}shank", f"{s}thigh", knee_anchor, (1.0, 0.0, 0.0), -130, 1, vmax),
            Joint(f"{s}lj5", f"{s}le5", f"{s}ankle", f"{s}shank", ankle, (1.0, 0.0, 0.0), -45, 75,
                  p.lj5_max_speed_rps),
            Joint(f"{s}lj6", f"{s}le6", f"{s}foot", f"{s}ankle", ankle_roll_anchor, (0.0, 1.0, 0.0), *lj6,
                  p.lj6_max_speed_rps),
        ]
        frp_bodies[f"{s}f"] = f"{s}foot"
        sense += [("HJ", f"{s}lj{k}") for k in range(1, 6)]
        sense += [("FRP", f"{s}f"), ("HJ", f"{s}lj6")]
        if p.toe_length_m is not None:
            toe_anchor = _add(toe, (0.0, -0.5 * p.toe_length_m, -0.005))
            joints.append(Joint(f"{s}lj7", f"{s}le7", f"{s}toe", f"{s}foot", toe_anchor, (1.0, 0.0, 0.0), -1, 70, vmax))
            frp_bodies[f"{s}f1"] = f"{s}toe"
            sense += [("FRP", f"{s}f1"), ("HJ", f"{s}lj7")]

    return NaoModel(robot_type, tuple(bodies), tuple(joints), frp_bodies, tuple(sense))
