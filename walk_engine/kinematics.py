"""Forward kinematics, centre of mass and closed-form leg IK of the SimSpark Nao.

Every number comes from :func:`nao.model.nao_model`; nothing here
re-types a dimension. Frames follow the model: torso frame, x = robot's right,
y = forward, z = up, origin at the torso centre, metres. A joint angle rotates
the child about the joint axis (right-hand rule), expressed in the build pose
(all joints 0), so forward kinematics is a product of rotations about fixed
build-pose anchors.

Leg IK ("foot pose -> 6 leg angles") is closed form for a fixed hip yaw-pitch
(lj1, the "groin", shared by both legs as on UT's walk). The foot is located by
its *ankle point*: the point of the foot body that coincides with the ankle
pitch (lj5) anchor in the build pose. The ankle roll axis (lj6) sits a few
millimetres from the pitch axis; the roll angle is solved first (the hip point
must lie in the ankle body's leg plane), which makes the rest a planar 2-link
problem.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Literal

import numpy as np

from nao.model import NaoModel, nao_model
from nao.spatial import rot_x, rot_y

Side = Literal["left", "right"]

#: Secant steps and residual tolerance of the foot-yaw search in LegIK.solve.
_YAW_ITERATIONS = 8
_YAW_TOLERANCE = 1e-13


def rotation_matrix(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Right-hand rotation about unit ``axis`` (3,) by ``angle_rad``; returns (3, 3)."""
    x, y, z = axis
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    cc = 1.0 - c
    return np.array(
        [
            [c + x * x * cc, x * y * cc - z * s, x * z * cc + y * s],
            [y * x * cc + z * s, c + y * y * cc, y * z * cc - x * s],
            [z * x * cc - y * s, z * y * cc + x * s, c + z * z * cc],
        ]
    )


def _unit(v: tuple[float, float, float]) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return a / np.linalg.norm(a)


class Kinematics:
    """FK and centre of mass of one robot type.

    Angles are SimSpark perceptor names -> degrees; missing joints count as 0.
    The chain is evaluated level by level (all limbs at once) with numpy.
    """

    def __init__(self, robot_type: int = 0) -> None:
        self.model: NaoModel = nao_model(robot_type)
        joints = self.model.joints
        self._names = tuple(j.perceptor for j in joints)
        child_index = {j.child: k for k, j in enumerate(joints)}
        self._parent = np.array([child_index.get(j.parent, -1) for j in joints])  # -1: the torso
        depth = [0] * len(joints)
        for k, _j in enumerate(joints):  # parents come first (the model guarantees it)
            depth[k] = 0 if self._parent[k] < 0 else depth[self._parent[k]] + 1
        axes = np.array([_unit(j.axis) for j in joints])  # (n, 3)
        self._anchor = np.array([j.anchor_m for j in joints], dtype=float)  # (n, 3)
        kx = np.zeros((len(joints), 3, 3))
        kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -axes[:, 2], axes[:, 1], -axes[:, 0]
        kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = axes[:, 2], -axes[:, 1], axes[:, 0]
        self._k = kx  # cross-product matrices of the axes
        self._k2 = kx @ kx
        self._local_template = np.broadcast_to(np.eye(4), (len(joints), 4, 4)).copy()
        roots = [k for k in range(len(joints)) if self._parent[k] < 0]
        limb = [0] * len(joints)
        for k in range(len(joints)):
            limb[k] = roots.index(k) if self._parent[k] < 0 else limb[self._parent[k]]
        children = [int(np.sum(self._parent == k)) for k in range(len(joints))]
        if max(children) > 1:
            raise ValueError("every limb must be a chain (one child joint per joint)")
        self._limb = np.array(limb)
        self._depth = np.array(depth)
        self._grid_template = np.broadcast_to(np.eye(4), (len(roots), max(depth) + 1, 4, 4)).copy()
        bodies = {b.name: b for b in self.model.bodies}
        self._child_names = tuple(j.child for j in joints)
        self._child_pos = np.array([bodies[j.child].pos_m for j in joints], dtype=float)  # (n, 3)
        self._child_mass = np.array([bodies[j.child].mass_kg for j in joints])  # (n,)
        torso = bodies["torso"]
        self._torso_moment = torso.mass_kg * np.asarray(torso.pos_m, float)
        self.total_mass_kg = self.model.total_mass_kg
        self._foot_joint = {f"{s}foot": child_index[f"{s}foot"] for s in ("r", "l")}
        corners = []
        for side in ("r", "l"):
            foot = bodies[f"{side}foot"]
            c = np.asarray(foot.pos_m, float)
            hx, hy, hz = (v / 2 for v in foot.size_m)
            corners.append([c + (dx, dy, -hz) for dx in (-hx, hx) for dy in (-hy, hy)])
        self._sole_corners = np.array(corners)  # (2, 4, 3): right, left; build pose
        hip_r = np.asarray(self.model.joint("rlj1").anchor_m, float)
        hip_l = np.asarray(self.model.joint("llj1").anchor_m, float)
        #: Midpoint of the two hip joints, torso frame, m: the walk's origin.
        self.hip_centre_m: np.ndarray = 0.5 * (hip_r + hip_l)

    def _chain(self, joint_deg: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray]:
        """Per joint child body: rotations (n, 3, 3) and translations (n, 3), build pose -> torso frame."""
        q = np.radians(np.fromiter((joint_deg.get(n, 0.0) for n in self._names), float, len(self._names)))
        s, c = np.sin(q)[:, None, None], np.cos(q)[:, None, None]
        local = self._local_template.copy()  # (n, 4, 4) homogeneous
        r_local = local[:, :3, :3]
        r_local += s * self._k + (1.0 - c) * self._k2  # Rodrigues on top of the identity
        # child maps p -> a + R (p - a): translation a - R a
        local[:, :3, 3] = self._anchor - (r_local @ self._anchor[:, :, None])[:, :, 0]
        # Limbs are plain chains: compose along the depth axis of a padded (limbs, depth) grid.
        grid = self._grid_template.copy()
        grid[self._limb, self._depth] = local
        for d in range(1, grid.shape[1]):
            grid[:, d] = grid[:, d - 1] @ grid[:, d]
        world = grid[self._limb, self._depth]
        return world[:, :3, :3], world[:, :3, 3]

    def body_transforms(self, joint_deg: Mapping[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Body name -> (R (3, 3), t (3,)) mapping build-pose points to the torso frame.

        A point ``p`` of body ``b`` given in build-pose torso coordinates is at
        ``R @ p + t`` for the joint angles ``joint_deg`` (degrees).
        """
        r_w, t_w = self._chain(joint_deg)
        poses = {"torso": (np.eye(3), np.zeros(3))}
        for k, name in enumerate(self._child_names):
            poses[name] = (r_w[k], t_w[k])
        return poses

    def com_m(self, joint_deg: Mapping[str, float]) -> np.ndarray:
        """Centre of mass (3,), torso frame, metres, for ``joint_deg`` (degrees)."""
        return self.com_and_lowest_sole_m(joint_deg, with_sole=False)[0]

    def com_and_lowest_sole_m(self, joint_deg: Mapping[str, float], lean: np.ndarray | None = None,
                              with_sole: bool = True) -> tuple[np.ndarray, float]:
        """(CoM (3,) m, lowest sole z m) in the torso frame, or in a level frame if ``lean`` (3, 3) is given.

        The lowest sole point is the lowest of the four bottom corners of both
        foot boxes (``nan`` when ``with_sole`` is False).
        """
        r_w, t_w = self._chain(joint_deg)
        pos = (r_w @ self._child_pos[:, :, None])[:, :, 0] + t_w  # (n, 3) body centres
        com = (self._child_mass @ pos + self._torso_moment) / self.total_mass_kg
        lowest = math.nan
        if with_sole:
            idx = [self._foot_joint["rfoot"], self._foot_joint["lfoot"]]
            pts = np.einsum("fij,fcj->fci", r_w[idx], self._sole_corners) + t_w[idx][:, None, :]  # (2, 4, 3)
            if lean is not None:
                pts = pts @ lean.T
            lowest = float(pts[..., 2].min())
        if lean is not None:
            com = lean @ com
        return com, lowest

    def foot_pose(self, joint_deg: Mapping[str, float], side: Side) -> tuple[np.ndarray, np.ndarray]:
        """(ankle point (3,) m, foot rotation (3, 3)) of one foot, torso frame."""
        leg = leg_ik(self.model.robot_type, side)
        r, t = self.body_transforms(joint_deg)[f"{side[0]}foot"]
        return r @ leg.ankle_point_build_m + t, r


@dataclass(frozen=True)
class IKResult:
    """Leg angles, radians, in joint order lj1..lj6, and whether the pose was reachable."""

    angles_rad: np.ndarray  # (6,)
    reachable: bool


class LegIK:
    """Closed-form IK of one SimSpark Nao leg for a given hip yaw-pitch angle.

    The chain is lj1 (hip yaw-pitch, tilted axis) -> lj2 (hip roll, y) -> lj3
    (hip pitch, x) -> lj4 (knee, x) -> lj5 (ankle pitch, x) -> lj6 (ankle roll, y),
    with lj1-lj3 meeting in one hip point; the thigh, shank and ankle offsets are
    read from the model and must lie in the y-z plane (checked at construction).
    """

    def __init__(self, robot_type: int, side: Side) -> None:
        m = nao_model(robot_type)
        s = side[0]
        j = [m.joint(f"{s}lj{k}") for k in range(1, 7)]
        hip = np.asarray(j[0].anchor_m, float)
        for k in (1, 2):
            if not np.allclose(j[k].anchor_m, hip):
                raise ValueError(f"{j[k].perceptor}: hip joints must share one anchor for the closed-form IK")
        expect_axes = [(0, 1, 0), (1, 0, 0), (1, 0, 0), (1, 0, 0), (0, 1, 0)]
        for jj, ax in zip(j[1:], expect_axes):
            if not np.allclose(_unit(jj.axis), ax):
                raise ValueError(f"{jj.perceptor}: axis {jj.axis} does not fit the closed-form IK")
        knee = np.asarray(j[3].anchor_m, float)
        ankle = np.asarray(j[4].anchor_m, float)
        roll = np.asarray(j[5].anchor_m, float)
        self.side: Side = side
        self.hip_m = hip
        self.axis1 = _unit(j[0].axis)
        self.thigh_m = knee - hip  # (3,) hip -> knee in the build pose
        self.shank_m = ankle - knee  # (3,) knee -> ankle pitch
        self.roll_to_ankle_m = ankle - roll  # (3,) ankle roll anchor -> ankle point
        for name, v in (("thigh", self.thigh_m), ("shank", self.shank_m), ("ankle", self.roll_to_ankle_m)):
            if abs(v[0]) > 1e-12:
                raise ValueError(f"{name} offset {v} leaves the leg plane")
        #: The ankle point in build-pose coordinates (= the lj5 anchor), m.
        self.ankle_point_build_m = ankle
        self.roll_anchor_build_m = roll
        self.limits_rad = np.array([(jj.min_rad, jj.max_rad) for jj in j])  # (6, 2)
        self.names = tuple(jj.perceptor for jj in j)
        ty, tz = self.thigh_m[1], self.thigh_m[2]
        sy, sz = self.shank_m[1], self.shank_m[2]
        self._l1_sq = ty * ty + tz * tz
        self._l2_sq = sy * sy + sz * sz
        self._knee_r = math.sqrt(self._l1_sq * self._l2_sq)
        self._knee_phi = math.atan2(tz * sy - ty * sz, ty * sy + tz * sz)
        #: Hip-to-ankle distance with the knee straight, m.
        self.max_reach_m = math.sqrt(self._l1_sq) + math.sqrt(self._l2_sq)

    def solve(self, ankle_point_m: np.ndarray, foot_rot: np.ndarray, hip_yaw_pitch_rad: float) -> IKResult:
        """Leg angles for a foot at ``ankle_point_m`` (3,) with rotation ``foot_rot`` (3, 3).

        Both in the torso frame. With lj1 fixed at ``hip_yaw_pitch_rad`` the
        leg has five free joints for a six-number pose: the foot's yaw (about
        its sole normal) is the one the chain reaches, not the one asked; the
        ankle point and the sole normal ``foot_rot[:, 2]`` are met exactly.
        Unreachable distances straighten (or fully fold) the knee.
        """
        # Rotating the request about its own sole normal keeps what must hold (the
        # sole's tilt) and changes only the yaw; the chain can take the pose when
        # the residual after hip and knee is Rot_x(q5) Rot_y(q6), i.e. its [0, 1]
        # entry is 0. A secant search on that yaw (1-4 closed-form solves) finds it.
        normal = foot_rot[:, 2]
        yaw0, yaw1 = 0.0, 1e-3
        q, reachable, r0 = self._solve_fixed_rot(ankle_point_m, foot_rot, hip_yaw_pitch_rad)
        for _ in range(_YAW_ITERATIONS):
            if abs(r0) < _YAW_TOLERANCE:
                break
            rot1 = rotation_matrix(normal, yaw1) @ foot_rot
            q1, reachable1, r1 = self._solve_fixed_rot(ankle_point_m, rot1, hip_yaw_pitch_rad)
            if abs(r1) < _YAW_TOLERANCE or r1 == r0:
                q, reachable = q1, reachable1
                break
            yaw0, yaw1, r0 = yaw1, yaw1 - r1 * (yaw1 - yaw0) / (r1 - r0), r1
            q, reachable = q1, reachable1
        return IKResult(q, reachable)

    def _solve_fixed_rot(self, ankle_point_m: np.ndarray, foot_rot: np.ndarray,
                         hip_yaw_pitch_rad: float) -> tuple[np.ndarray, bool, float]:
        """(angles (6,), reachable, yaw residual) for ``foot_rot`` taken as asked.

        The residual is 0 when the chain reaches ``foot_rot`` itself; otherwise
        the angles miss the sole's tilt and (via the ankle offsets) the ankle point.
        """
        q1 = hip_yaw_pitch_rad
        r1 = rotation_matrix(self.axis1, q1)
        r1_t = r1.T
        roll_point = ankle_point_m - foot_rot @ self.roll_to_ankle_m
        ty, tz = self.thigh_m[1], self.thigh_m[2]
        sy, sz = self.shank_m[1], self.shank_m[2]
        # The hip point lies in the ankle body's leg plane (x = 0 relative to the
        # roll anchor): that fixes the ankle roll before anything else.
        h = foot_rot.T @ (self.hip_m - roll_point)
        q6 = math.atan(-h[0] / h[2]) if h[2] != 0.0 else math.copysign(math.pi / 2, -h[0])
        ankle = roll_point + foot_rot @ (rot_y(-q6) @ self.roll_to_ankle_m)
        v = r1_t @ (ankle - self.hip_m)
        # tan(q2) = vx / vz on both branches; the hip roll range (|q2| < 90 deg) picks this one
        q2 = math.atan(v[0] / v[2]) if v[2] != 0.0 else math.copysign(math.pi / 2, v[0])
        c2, s2 = math.cos(q2), math.sin(q2)
        wy = v[1]
        wz = s2 * v[0] + c2 * v[2]  # z of Rot_y(-q2) v; its x is 0 by construction
        cos_arg = (wy * wy + wz * wz - self._l1_sq - self._l2_sq) / (2.0 * self._knee_r)
        reachable = -1.0 <= cos_arg <= 1.0
        cos_arg = min(1.0, max(-1.0, cos_arg))
        q4 = self._knee_phi - math.acos(cos_arg)
        c4, s4 = math.cos(q4), math.sin(q4)
        uy = ty + sy * c4 - sz * s4
        uz = tz + sy * s4 + sz * c4
        q3 = _wrap(math.atan2(wz, wy) - math.atan2(uz, uy))
        m = (r1 @ rot_y(q2) @ rot_x(q3 + q4)).T @ foot_rot  # = Rot_x(q5) Rot_y(q6) when reachable
        q5 = math.atan2(m[2, 1], m[1, 1])
        return np.array([q1, q2, q3, q4, q5, q6]), reachable, float(m[0, 1])


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@cache
def leg_ik(robot_type: int, side: Side) -> LegIK:
    """The (cached) IK solver of one leg."""
    return LegIK(robot_type, side)


@cache
def kinematics(robot_type: int = 0) -> Kinematics:
    """The (cached) FK/CoM model of one robot type."""
    return Kinematics(robot_type)
