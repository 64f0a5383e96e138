"""Build one pybullet multibody from the Nao description (no URDF).

Frame layout (why the hinge angle equals SimSpark's HJ angle):

* The base is the torso; its link frame and inertial frame are the torso box centre.
* Every other body is one pybullet link whose parent joint is the hinge that has
  this body as child. The **link frame sits on the hinge anchor**, aligned with the
  torso frame in the build pose, so pybullet's revolute joint rotates the body
  about the anchor, about ``Joint.axis`` (right-hand rule), with angle 0 in the
  build pose. That is exactly ODE's hinge angle of body1 (child) relative to
  body2 (parent) -- times ``BuiltRobot.joint_sign``: joints whose upper stop is the
  nearer one are built about ``-Joint.axis`` (see ``pybullet_joint_sign``), and the
  World converts every angle, velocity and motor target it exchanges with pybullet.
* The inertial frame and the collision shape of a link are offset from its link
  frame by ``body centre - anchor`` (collision shapes are placed relative to the
  link frame, the inertia relative to the link frame too), with identity
  orientation, so the centre-of-mass frame of a link is the body's centre frame.
  ``getLinkState(...)[0:2]`` therefore gives body centre and body orientation.

pybullet link index ``i`` is ``model.bodies[i + 1]`` and the joint index of a link
is its link index.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from nao.model import MAX_MOTOR_TORQUE_NM, Body, NaoModel
from server.physics_settings import PhysicsSettings

Vec3 = tuple[float, float, float]
TORSO_LINK = -1
#: pybullet upper joint limit that never binds, rad (see pybullet_joint_sign).
_NO_UPPER_LIMIT_RAD = 1000.0


@dataclass(frozen=True)
class BuiltRobot:
    """Handles of one robot inside one pybullet client."""

    body_id: int
    model: NaoModel
    #: Body name -> pybullet link index (torso = -1).
    link_of_body: dict[str, int]
    #: pybullet joint index of every ``model.joints`` entry, same order, shape (n_joints,).
    joint_indices: tuple[int, ...]
    #: Every link index, torso first: (-1, 0, 1, ..., n_links - 1).
    all_links: tuple[int, ...]
    #: Joint lower/upper limits in model.joints order, rad, shape (n_joints,) each.
    joint_min_rad: np.ndarray
    joint_max_rad: np.ndarray
    #: Where pybullet's stops sit (the limits moved inward by settings.joint_stop_inset_deg), rad, (n_joints,).
    stop_min_rad: np.ndarray
    stop_max_rad: np.ndarray
    #: Joint speed limits in model.joints order, rad/s, shape (n_joints,).
    joint_max_speed_rps: np.ndarray
    #: +1 or -1 per joint, model.joints order: pybullet's joint angle is ``joint_sign * HJ angle`` (the
    #: pybullet axis is ``joint_sign * Joint.axis``). See ``pybullet_joint_sign``.
    joint_sign: np.ndarray
    #: True where a joint's far stop (the one pybullet does not hold) is its max, (n_joints,) bool.
    far_stop_is_max: np.ndarray


def _sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def pybullet_joint_sign(min_rad: float, max_rad: float) -> int:
    """-1 when a joint's upper stop is nearer its build pose (0) than its lower stop, else +1.

    pybullet's joint-limit constraint holds its lower bound exactly but loses its upper bound
    against a motor or an impact (a joint driven at 3 rad/s runs 30 deg through it). Turning the
    joint's axis round turns its nearer stop, the one walking and standing press against (the
    knee's 1 deg, the hips' 1 deg), into a lower bound.
    """
    return -1 if abs(max_rad) < abs(min_rad) else 1


def _collision_shape(client: int, body: Body, frame_offset_m: Vec3) -> int:
    """A pybullet collision shape for ``body`` (or -1 when it does not collide)."""
    if not body.collides:
        return -1
    if body.shape == "box":
        half = [s / 2 for s in body.size_m]
        return pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, collisionFramePosition=frame_offset_m,
                                       physicsClientId=client)
    if body.shape == "sphere":
        return pb.createCollisionShape(pb.GEOM_SPHERE, radius=body.size_m[0], collisionFramePosition=frame_offset_m,
                                       physicsClientId=client)
    if body.shape == "capsule":
        radius, length = body.size_m
        # pybullet capsules are along the local z axis, like ODE's capsule direction 3.
        return pb.createCollisionShape(pb.GEOM_CAPSULE, radius=radius, height=length,
                                       collisionFramePosition=frame_offset_m, physicsClientId=client)
    raise ValueError(f"unsupported body shape {body.shape!r} of {body.name}")


def build_robot(client: int, model: NaoModel, torso_pos_m: Vec3, torso_orn_xyzw: tuple[float, float, float, float],
                settings: PhysicsSettings, shape_cache: dict[tuple[int, str], int] | None = None) -> BuiltRobot:
    """Create the multibody of ``model`` in pybullet client ``client``.

    The robot starts with every joint at 0 (the build pose), torso centre at
    ``torso_pos_m`` (world, m) with orientation ``torso_orn_xyzw``; every joint
    motor is a velocity motor with target 0 and ``MAX_MOTOR_TORQUE_NM``.
    ``shape_cache`` ((robot type, body name) -> collision shape id, per client) lets
    rebuilt and further robots reuse their collision shapes instead of creating new ones.
    """
    cache = shape_cache if shape_cache is not None else {}

    def shape(body: Body, offset: Vec3) -> int:
        key = (model.robot_type, body.name)
        if key not in cache:
            cache[key] = _collision_shape(client, body, offset)
        return cache[key]

    joint_of_child = {j.child: j for j in model.joints}
    link_of_body = {b.name: i - 1 for i, b in enumerate(model.bodies)}
    torso = model.bodies[0]
    # Where each body's link frame sits in the build pose (torso-relative): torso centre or its hinge anchor.
    frame_pos = {torso.name: torso.pos_m}
    for b in model.bodies[1:]:
        frame_pos[b.name] = joint_of_child[b.name].anchor_m

    # pybullet angle = sign x HJ angle, per joint (pybullet_joint_sign), by the child body's name.
    sign_of_child = {j.child: pybullet_joint_sign(j.min_rad, j.max_rad) for j in model.joints}
    masses, shapes, positions, inertial_pos, parents, axes = [], [], [], [], [], []
    for b in model.bodies[1:]:
        j = joint_of_child[b.name]
        offset = _sub(b.pos_m, frame_pos[b.name])
        masses.append(b.mass_kg)
        shapes.append(shape(b, offset))
        positions.append(_sub(frame_pos[b.name], frame_pos[j.parent]))
        inertial_pos.append(offset)
        # pybullet parent index: 0 = base, k = link k-1.
        parents.append(link_of_body[j.parent] + 1)
        axes.append(tuple(sign_of_child[b.name] * a for a in j.axis))
    n_links = len(masses)
    identity = [(0.0, 0.0, 0.0, 1.0)] * n_links
    body_id = pb.createMultiBody(
        baseMass=torso.mass_kg,
        baseCollisionShapeIndex=shape(torso, (0.0, 0.0, 0.0)),
        baseVisualShapeIndex=-1,
        basePosition=torso_pos_m,
        baseOrientation=torso_orn_xyzw,
        baseInertialFramePosition=(0.0, 0.0, 0.0),
        baseInertialFrameOrientation=(0.0, 0.0, 0.0, 1.0),
        linkMasses=masses,
        linkCollisionShapeIndices=shapes,
        linkVisualShapeIndices=[-1] * n_links,
        linkPositions=positions,
        linkOrientations=identity,
        linkInertialFramePositions=inertial_pos,
        linkInertialFrameOrientations=identity,
        linkParentIndices=parents,
        linkJointTypes=[pb.JOINT_REVOLUTE] * n_links,
        linkJointAxis=axes,
        physicsClientId=client,
    )

    joint_indices = tuple(link_of_body[j.child] for j in model.joints)
    contact = {}
    if settings.robot_contact_stiffness_npm > 0:
        contact = {"contactStiffness": settings.robot_contact_stiffness_npm,
                   "contactDamping": settings.robot_contact_damping_nspm}
    for b in model.bodies:
        link = link_of_body[b.name]
        # pybullet derives inertia from the collision shape; SimSpark uses the body's uniform solid.
        inertia = tuple(max(i, settings.min_inertia_kgm2) for i in b.inertia_diag_kgm2())
        pb.changeDynamics(body_id, link, localInertiaDiagonal=inertia,
                          lateralFriction=settings.robot_lateral_friction,
                          spinningFriction=settings.robot_spinning_friction,
                          rollingFriction=0.0, restitution=0.0, frictionAnchor=settings.friction_anchor, **contact,
                          physicsClientId=client)
    # Damping is per multibody in pybullet (default 0.04); drag is applied per body by the World instead.
    pb.changeDynamics(body_id, TORSO_LINK, linearDamping=0.0, angularDamping=0.0,
                      activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=client)
    inset_rad = math.radians(settings.joint_stop_inset_deg)
    for j, idx in zip(model.joints, joint_indices):
        # Separate call: joint limits combined with other options in one call are ignored (bullet3 #4133).
        # The stop sits a little inside the range: a joint driven into it rests strictly inside (SimSpark's
        # bouncing ODE stop does the same), so the "ignore commands at the stop" rule cannot lock it forever.
        sign = sign_of_child[j.child]
        lower = min(sign * (j.min_rad + inset_rad), sign * (j.max_rad - inset_rad))  # the nearer stop
        pb.changeDynamics(body_id, idx, jointLowerLimit=lower, jointUpperLimit=_NO_UPPER_LIMIT_RAD,
                          physicsClientId=client)
        if settings.joint_limit_torque_nm > 0:
            pb.changeDynamics(body_id, idx, jointLimitForce=settings.joint_limit_torque_nm, physicsClientId=client)
    n_joints = len(joint_indices)
    signs = np.array([float(sign_of_child[j.child]) for j in model.joints])
    pb.setJointMotorControlArray(body_id, list(joint_indices), pb.VELOCITY_CONTROL,
                                 targetVelocities=[0.0] * n_joints, forces=[MAX_MOTOR_TORQUE_NM] * n_joints,
                                 physicsClientId=client)
    return BuiltRobot(
        body_id=body_id,
        model=model,
        link_of_body=link_of_body,
        joint_indices=joint_indices,
        all_links=tuple(range(-1, n_links)),
        joint_min_rad=np.array([j.min_rad for j in model.joints]),
        joint_max_rad=np.array([j.max_rad for j in model.joints]),
        stop_min_rad=np.array([j.min_rad + inset_rad for j in model.joints]),
        stop_max_rad=np.array([j.max_rad - inset_rad for j in model.joints]),
        joint_max_speed_rps=np.array([j.max_speed_rps for j in model.joints]),
        joint_sign=signs,
        far_stop_is_max=signs > 0,
    )
