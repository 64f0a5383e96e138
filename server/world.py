"""The server's physics world: ground, ball and Nao robots in one pybullet DIRECT client.

One :class:`World` owns its own pybullet client, so several worlds coexist in one
process without sharing anything (the "per-agent worlds" mode). Each ``step()``
advances ``settings.cycle_s`` (one SimSpark cycle) in ``settings.substeps``
pybullet steps.

Motor model (SimSpark hinge effector, see docs/physics.md): a joint's command is
a sticky angular velocity in rad/s, clamped to the joint's speed limit, applied
only while the joint is strictly inside its limits, driven with at most
``MAX_MOTOR_TORQUE_NM``. ODE solves this exactly; pybullet's iterative solver
leaves a small velocity error every step that would make joints creep under
load, so the motor also tracks a reference angle integrated from the
commanded velocity. The reference stays within ``settings.motor_max_lag_deg``
of the actual angle and follows it while the motor is at its torque limit (a
blocked joint does not wind up), and it never runs past a stop. Without load
the joint moves ``velocity * cycle_s`` per cycle.

Note: Bullet's contact breaking threshold is process-global; every World sets
the same value from its settings.
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np
import pybullet as pb

from nao.field import BALL_MASS_KG, BALL_RADIUS_M
from nao.model import BODY_DRAG, MAX_MOTOR_TORQUE_NM, NaoModel, nao_model
from nao.spatial import yaw_quat_xyzw
from server.physics_settings import PhysicsSettings
from server.robot_builder import TORSO_LINK, BuiltRobot, build_robot

__all__ = ["BALL_MASS_KG", "BALL_RADIUS_M", "PhysicsSettings", "RobotSense", "World"]

#: Drag is not applied to a body whose every velocity component is below this, m/s and rad/s
#: (the force would be under BODY_DRAG * 1e-3 = 1e-5 N).
_DRAG_MIN_SPEED = 1e-3

#: PhysicsSettings.solver -> pybullet constraint solver.
_SOLVER_TYPES = {"dantzig": pb.CONSTRAINT_SOLVER_LCP_DANTZIG, "pgs": pb.CONSTRAINT_SOLVER_LCP_SI}



@dataclass
class RobotSense:
    """What one robot's perceptors read after the last step."""

    #: (3,) torso angular velocity in the torso frame, deg/s.
    gyro_dps: np.ndarray
    #: (3,) proper acceleration in the torso frame, m/s^2 (about +9.81 on z at rest).
    acc_mps2: np.ndarray
    #: Perceptor name -> hinge angle, degrees, in ``model.joints`` order.
    joint_deg: dict[str, float]
    #: FRP name -> (c_m (3,), f_n (3,)) in that foot body's frame, c relative to the box centre, m and N.
    #: Only names whose body currently touches something.
    frp: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence C-level stdout for a moment: pybullet prints "switched solver" there when the solver
    changes, and the server's stdout carries its one ready line for the tools that start it."""
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # no real stdout (e.g. captured): nothing to guard
        yield
        return
    libc = ctypes.CDLL(None)
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
            try:
                yield
            finally:
                libc.fflush(None)
                os.dup2(saved, fd)
    finally:
        os.close(saved)


#: The combined friction coefficient stock Bullet allows (btManifoldResult::calculateCombinedFriction).
STOCK_FRICTION_CAP = 10.0


def friction_cap() -> float:
    """The largest combined friction coefficient the installed pybullet honours: 1e4 for gaitforge's
    build (scripts/install_pybullet.sh), 10 for a stock one."""
    return float(getattr(pb, "GAITFORGE_FRICTION_CAP", STOCK_FRICTION_CAP))


def has_ode_surface_layer() -> bool:
    """Whether the installed pybullet offers ODE's surface-layer contacts (gaitforge's build, patch 2)."""
    return hasattr(pb, "gaitforgeSetOdeSurfaceLayer")


#: The surface-layer switch as last set in this process (Bullet's is process-wide; None: never set).
_surface_layer_set: bool | None = None


def _use_surface_layer(on: bool) -> None:
    """Set Bullet's process-wide surface-layer switch for the next step, if it differs (several
    Worlds in one process may want different ones)."""
    global _surface_layer_set
    if on is _surface_layer_set or (not on and _surface_layer_set is None):
        return
    if has_ode_surface_layer():
        pb.gaitforgeSetOdeSurfaceLayer(int(on))
    _surface_layer_set = on


class PhysicsBuildError(RuntimeError):
    """The settings need a pybullet build other than the one installed."""


def check_physics_build(settings: PhysicsSettings) -> None:
    """Raise :class:`PhysicsBuildError`, saying what to do, for a friction the installed pybullet would
    silently cut."""
    if settings.ode_surface_layer and not has_ode_surface_layer():
        raise PhysicsBuildError(
            "ode_surface_layer needs gaitforge's build of pybullet (its surface-layer patch): run "
            "scripts/install_pybullet.sh (make install does) (docs/physics.md)")
    cap = friction_cap()
    if settings.combined_friction > cap:
        build = "gaitforge's build" if cap > STOCK_FRICTION_CAP else "stock pybullet"
        raise PhysicsBuildError(
            f"robot_lateral_friction x ground_lateral_friction = {settings.combined_friction:g}, but {build} caps "
            f"friction at {cap:g}. The simspark physics preset (the rcssserver3d drop-in) needs gaitforge's build "
            "of pybullet: run scripts/install_pybullet.sh (make install does), or lower robot_lateral_friction "
            "(docs/physics.md)")


def _vec3(value: Iterable[float], what: str) -> tuple[float, float, float]:
    """Validate a finite 3-vector (bad input gets a clear error)."""
    try:
        x, y, z = (float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what} must be three numbers, got {value!r}") from exc
    if not all(math.isfinite(v) for v in (x, y, z)):
        raise ValueError(f"{what} must be finite, got {(x, y, z)!r}")
    return (x, y, z)


def _finite(value: float, what: str) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{what} must be finite, got {value!r}")
    return v


def _lean_quat_xyzw(model_yaw_deg: float, pitch_deg: float, roll_deg: float) -> tuple[float, float, float, float]:
    """Quaternion of ``rot_z(yaw) @ lean_matrix(pitch, roll)``: yaw about world z, then the lean (deg)."""
    if pitch_deg == 0.0 and roll_deg == 0.0:
        return yaw_quat_xyzw(model_yaw_deg)
    half_p, half_r = math.radians(-pitch_deg) / 2.0, math.radians(roll_deg) / 2.0
    q_pitch = (math.sin(half_p), 0.0, 0.0, math.cos(half_p))
    q_roll = (0.0, math.sin(half_r), 0.0, math.cos(half_r))
    _, lean = pb.multiplyTransforms((0.0, 0.0, 0.0), q_pitch, (0.0, 0.0, 0.0), q_roll)
    _, orn = pb.multiplyTransforms((0.0, 0.0, 0.0), yaw_quat_xyzw(model_yaw_deg), (0.0, 0.0, 0.0), lean)
    x, y, z, w = orn
    return (float(x), float(y), float(z), float(w))


def _rot(orn_xyzw: Sequence[float], client: int) -> np.ndarray:
    """(3, 3) rotation matrix body -> world of a quaternion xyzw."""
    return np.asarray(pb.getMatrixFromQuaternion(orn_xyzw, physicsClientId=client)).reshape(3, 3)


def _to_body(m: Sequence[float], x: float, y: float, z: float) -> tuple[float, float, float]:
    """World vector (x, y, z) in a body's frame; ``m`` is ``pb.getMatrixFromQuaternion`` of the body's
    orientation (row-major body -> world), so this is its transpose times the vector, in plain floats."""
    return (m[0] * x + m[3] * y + m[6] * z, m[1] * x + m[4] * y + m[7] * z, m[2] * x + m[5] * y + m[8] * z)


def _copy_sense(sense: RobotSense) -> RobotSense:
    """A copy the caller may change without touching ``sense``."""
    return RobotSense(gyro_dps=sense.gyro_dps.copy(), acc_mps2=sense.acc_mps2.copy(), joint_deg=dict(sense.joint_deg),
                      frp={name: (c.copy(), f.copy()) for name, (c, f) in sense.frp.items()})


def _foot_force(points: list, foot_pos_m: Sequence[float], foot_orn_xyzw: Sequence[float]
                ) -> tuple[np.ndarray, np.ndarray]:
    """(c_m (3,), f_n (3,)) of one FRP body in its own frame from its contact points (pybullet tuples).

    ``foot_pos_m`` / ``foot_orn_xyzw``: the body's world frame. Plain float arithmetic: with 1-8
    points per foot, numpy's per-call overhead dominated.
    """
    # Force on A (the foot): normal along contactNormalOnB (B -> A); pybullet's friction
    # directions are those of the force on B, hence the minus (checked by a test on a tilted gravity).
    fx = fy = fz = 0.0
    wx = wy = wz = 0.0
    mx = my = mz = 0.0
    total = 0.0
    for cp in points:
        n, f1, f2 = cp[7], cp[11], cp[13]
        pn, p1, p2 = cp[9], cp[10], cp[12]
        ix = pn * n[0] - p1 * f1[0] - p2 * f2[0]
        iy = pn * n[1] - p1 * f1[1] - p2 * f2[1]
        iz = pn * n[2] - p1 * f1[2] - p2 * f2[2]
        fx += ix
        fy += iy
        fz += iz
        weight = math.sqrt(ix * ix + iy * iy + iz * iz)
        at = cp[5]
        total += weight
        wx += weight * at[0]
        wy += weight * at[1]
        wz += weight * at[2]
        mx += at[0]
        my += at[1]
        mz += at[2]
    if total > 0.0:
        cx, cy, cz = wx / total, wy / total, wz / total
    else:
        cx, cy, cz = mx / len(points), my / len(points), mz / len(points)
    cx, cy, cz = cx - foot_pos_m[0], cy - foot_pos_m[1], cz - foot_pos_m[2]
    m = pb.getMatrixFromQuaternion(foot_orn_xyzw)
    return np.array(_to_body(m, cx, cy, cz)), np.array(_to_body(m, fx, fy, fz))


class _Robot:
    """Mutable per-robot state kept by the World next to pybullet's."""

    def __init__(self, built: BuiltRobot, settings: PhysicsSettings) -> None:
        self.built = built
        n = len(built.joint_indices)
        self.effector_index = {j.effector: k for k, j in enumerate(built.model.joints)}
        #: Commanded joint velocities, rad/s, (n,); sticky until changed.
        self.cmd_rps = np.zeros(n)
        #: What pybullet's motors hold now: the bytes of (target velocity rad/s (n,), strong-stop mask (n,));
        #: None = resend.
        self.motor_sent: bytes | None = None
        #: Reference angles the tracked motors follow, rad, (n,) (see module docstring).
        self.ref_rad = np.zeros(n)
        #: Joint angles after the last step, rad, (n,); None = must be read from pybullet.
        self.q_cache: np.ndarray | None = None
        #: Joint velocities read with q_cache, rad/s, (n,); None when q_cache was set otherwise.
        self.qd_cache: np.ndarray | None = None
        #: Motor torques of the last step, N*m, (n,), read with q_cache (zero after a placement).
        self.tau_nm = np.zeros(n)
        #: Torso (position m, orientation xyzw, linear m/s, angular rad/s velocity) as pybullet gave them
        #: since the last step or placement; None = must be read. Sense, drag, the accelerometer, the
        #: health check and the poses all read this one copy.
        self.torso_state: tuple[Sequence[float], Sequence[float], Sequence[float], Sequence[float]] | None = None
        #: Torso linear velocity seen at the previous ACC update, world m/s.
        self.acc_prev_vel_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)
        #: Last ACC value, torso frame m/s^2, (3,). SimSpark's very first reading is (0, 0, 0).
        self.acc_mps2 = np.zeros(3)
        masses = [b.mass_kg for b in built.model.bodies]
        self.masses_kg = np.asarray(masses)
        self.frp_links = {name: built.link_of_body[body] for name, body in built.model.frp_bodies.items()}
        self.frp_link_set = frozenset(self.frp_links.values())
        self.links = list(built.all_links[1:])
        self.joint_list = list(built.joint_indices)
        self.position_gains = [settings.motor_position_gain] * n
        self.velocity_gains = [1.0] * n
        self.max_torques_nm = [MAX_MOTOR_TORQUE_NM] * n
        # Plain-float copies for the per-command checks (numpy scalars are slow one at a time).
        self.joint_min_rad: list[float] = built.joint_min_rad.tolist()
        self.joint_max_rad: list[float] = built.joint_max_rad.tolist()
        self.joint_max_speed_rps: list[float] = built.joint_max_speed_rps.tolist()
        self.perceptor_names = [j.perceptor for j in built.model.joints]
        # Overshoot past the far stop = far_sign * q - far_offset_rad: q - stop_max or stop_min - q.
        #: Auto-disable (PhysicsSettings.auto_disable): consecutive idle cycles, whether pybullet skips the
        #: robot now, and whether a command since the last step asks it to wake (any non-zero velocity,
        #: as SimSpark's HingeEffector enables its body).
        self.idle_cycles = 0
        self.asleep = False
        self.wake_requested = False
        #: While asleep: the perceptor readings, which cannot change until it wakes.
        self.sense_cache: RobotSense | None = None
        self.far_sign = np.where(built.far_stop_is_max, 1.0, -1.0)
        self.far_offset_rad = np.where(built.far_stop_is_max, built.stop_max_rad, -built.stop_min_rad)


class World:
    """Ground (top face z = 0), the ball and any number of Nao robots, in one pybullet DIRECT client."""

    def __init__(self, settings: PhysicsSettings | None = None, seed: int = 0) -> None:
        self.settings = settings if settings is not None else PhysicsSettings()
        #: Seed of the world's random generator (the physics itself is deterministic; noise users draw here).
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        #: Simulated seconds since start (cycles * cycle_s, so it does not drift).
        self.time_s = 0.0
        #: Number of step() calls so far.
        self.cycle = 0
        self._robots: dict[int, _Robot] = {}
        #: Collision shapes shared by all robots of a type: (robot type, body name) -> shape id.
        self._shapes: dict[tuple[int, str], int] = {}
        self._next_id = 0
        self._closed = False
        #: The ball's (position, orientation, linear, angular velocity) since the last step or move; None = read.
        self._ball_cache: tuple[Sequence[float], Sequence[float], Sequence[float], Sequence[float]] | None = None
        #: Forceless constraints (id, robot body id) that carry robots woken since the last step through it
        #: (World._wake).
        self._wake_links: list[tuple[int, int]] = []
        s = self.settings
        check_physics_build(s)
        self._cid = pb.connect(pb.DIRECT)
        c = self._cid
        pb.setGravity(0.0, 0.0, -s.gravity_mps2, physicsClientId=c)
        # Pure velocity motors hold still over a cycle, so pybullet substeps internally (one call per
        # cycle); tracked motors move their reference every substep, so World.step loops instead.
        tracked = s.tracked_motors
        with _quiet_stdout():
            pb.setPhysicsEngineParameter(
                fixedTimeStep=s.time_step_s if tracked else s.cycle_s,
                numSubSteps=0 if tracked else s.substeps,
                numSolverIterations=s.solver_iterations,
                constraintSolverType=_SOLVER_TYPES[s.solver],
                globalCFM=s.solver_cfm,
                erp=s.joint_stop_erp,
                contactERP=s.contact_erp,
                frictionERP=s.friction_erp,
                contactSlop=s.contact_slop_m,
                contactBreakingThreshold=s.contact_breaking_threshold_m,
                restitutionVelocityThreshold=s.restitution_velocity_threshold_mps,
                deterministicOverlappingPairs=1,
                physicsClientId=c,
            )
        if s.ground_box:
            half = s.ground_half_size_m
            ground = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=(half, half, 0.5), physicsClientId=c)
            self._ground = pb.createMultiBody(0.0, ground, basePosition=(0.0, 0.0, -0.5), physicsClientId=c)
        else:
            plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
            self._ground = pb.createMultiBody(0.0, plane, physicsClientId=c)
        pb.changeDynamics(self._ground, -1, lateralFriction=s.ground_lateral_friction,
                          restitution=s.ground_restitution, physicsClientId=c)
        self._add_field()
        sphere = pb.createCollisionShape(pb.GEOM_SPHERE, radius=BALL_RADIUS_M, physicsClientId=c)
        self._ball = pb.createMultiBody(BALL_MASS_KG, sphere, basePosition=(0.0, 0.0, BALL_RADIUS_M),
                                        physicsClientId=c)
        i_ball = 0.4 * BALL_MASS_KG * BALL_RADIUS_M**2
        pb.changeDynamics(self._ball, -1, restitution=s.ball_restitution, rollingFriction=s.ball_rolling_friction,
                          linearDamping=0.0, angularDamping=0.0, localInertiaDiagonal=(i_ball, i_ball, i_ball),
                          activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=c)

    # ------------------------------------------------------------------ scene
    def _add_field(self) -> None:
        """Static field solids beyond the ground (goals, walls). None yet: this is the place to add them."""

    # ----------------------------------------------------------------- robots
    @property
    def robot_ids(self) -> tuple[int, ...]:
        """Ids of the robots in the world, in creation order."""
        return tuple(self._robots)

    def _robot(self, robot_id: int) -> _Robot:
        try:
            return self._robots[robot_id]
        except KeyError:
            raise KeyError(f"no robot with id {robot_id!r} in this world (have {list(self._robots)})") from None

    def add_robot(self, robot_type: int, torso_pos_m: Sequence[float] = (0.0, -1.0, 1.5),
                  model_yaw_deg: float = 0.0) -> int:
        """Create a Nao of ``robot_type`` (0-4) in its build pose; return its id.

        ``torso_pos_m`` is the torso centre in world metres; ``model_yaw_deg`` the pure yaw
        (0 = facing world +y, -90 = facing +x). All joints 0, all velocities and commands 0.
        """
        model = nao_model(robot_type)
        pos = _vec3(torso_pos_m, "torso_pos_m")
        yaw = _finite(model_yaw_deg, "model_yaw_deg")
        self._check_open()
        built = build_robot(self._cid, model, pos, yaw_quat_xyzw(yaw), self.settings, self._shapes)
        robot_id = self._next_id
        self._next_id += 1
        self._robots[robot_id] = _Robot(built, self.settings)
        return robot_id

    def remove_robot(self, robot_id: int) -> None:
        """Delete a robot from the world."""
        robot = self._robot(robot_id)
        self._drop_wake_links(robot.built.body_id)
        pb.removeBody(robot.built.body_id, physicsClientId=self._cid)
        del self._robots[robot_id]

    def _drop_wake_links(self, body_id: int) -> None:
        """Remove the wake constraints of a body about to be removed."""
        for link, body in [w for w in self._wake_links if w[1] == body_id]:
            pb.removeConstraint(link, physicsClientId=self._cid)
            self._wake_links.remove((link, body))

    def robot_model(self, robot_id: int) -> NaoModel:
        """The Nao description the robot was built from."""
        return self._robot(robot_id).built.model

    # ----------------------------------------------------------------- motors
    def set_joint_velocity(self, robot_id: int, effector: str, velocity_rps: float) -> None:
        """SimSpark hinge effector: command a sticky joint velocity, rad/s.

        The value is clamped to +-the joint's max speed. A non-finite value is ignored
        (the previous command stays; SimSpark itself would apply -max for NaN). The
        command is applied only when the current angle is strictly inside the joint's
        (min, max); otherwise the previous velocity stays. Unknown effector -> KeyError.
        """
        self.set_joint_velocities(robot_id, ((effector, velocity_rps),))

    def set_joint_velocities(self, robot_id: int, commands: Iterable[tuple[str, float]]) -> None:
        """:meth:`set_joint_velocity` for each ``(effector, velocity rad/s)`` in order (one agent message).

        An unknown effector raises KeyError there; the commands before it stay applied.
        """
        robot = self._robot(robot_id)
        index = robot.effector_index
        q = self._joint_rad(robot).tolist()
        lo, hi, vmax_rps, cmd = robot.joint_min_rad, robot.joint_max_rad, robot.joint_max_speed_rps, robot.cmd_rps
        for effector, velocity_rps in commands:
            k = index.get(effector)
            if k is None:
                raise KeyError(f"unknown effector {effector!r} for robot type {robot.built.model.robot_type}")
            v = float(velocity_rps)
            if v != 0.0 and math.isfinite(v):
                robot.wake_requested = True  # even at a stop, as SimSpark enables the body for any such command
            if not math.isfinite(v) or not (lo[k] < q[k] < hi[k]):
                continue
            vmax = vmax_rps[k]
            cmd[k] = min(max(v, -vmax), vmax)

    def joint_velocity_command(self, robot_id: int) -> dict[str, float]:
        """Effector name -> the sticky velocity command currently applied, rad/s."""
        robot = self._robot(robot_id)
        return {e: float(robot.cmd_rps[k]) for e, k in robot.effector_index.items()}

    # --------------------------------------------------------------- teleport
    def teleport(self, robot_id: int, torso_pos_m: Sequence[float], model_yaw_deg: float) -> None:
        """Beam / trainer move: torso to ``torso_pos_m`` with pure yaw, joint angles kept, all velocities 0.

        Motor commands stay (they are sticky in SimSpark too); the next ACC shows the
        velocity jump, as in SimSpark.
        """
        robot = self._robot(robot_id)
        pos = _vec3(torso_pos_m, "torso_pos_m")
        yaw = _finite(model_yaw_deg, "model_yaw_deg")
        self._place(robot, pos, yaw_quat_xyzw(yaw), self._joint_rad(robot))

    def translate(self, robot_id: int, torso_pos_m: Sequence[float]) -> None:
        """Trainer ``(agent (pos ..))``: torso to ``torso_pos_m``, orientation and joints kept, velocities 0."""
        robot = self._robot(robot_id)
        pos = _vec3(torso_pos_m, "torso_pos_m")
        self._place(robot, pos, self._torso(robot)[1], self._joint_rad(robot))

    def reset_robot(self, robot_id: int, torso_pos_m: Sequence[float], model_yaw_deg: float,
                    joint_deg: dict[str, float] | None = None, *, pitch_deg: float = 0.0,
                    roll_deg: float = 0.0) -> None:
        """Clean start state in one call.

        Torso at ``torso_pos_m`` turned by ``model_yaw_deg`` about world z, then leaned by
        ``pitch_deg`` (> 0 forward: 90 lies face down, -90 face up) and ``roll_deg`` (> 0 onto
        the robot's right side) about its own axes, the angles of
        :class:`walk_engine.tilt.TiltEstimator` (:func:`nao.spatial.lean_matrix`); joint angles
        from ``joint_deg`` (perceptor name -> degrees; missing joints 0; unknown name ->
        KeyError); every velocity and motor command 0; the ACC reads as at rest next. A leaned
        robot (pitch or roll not 0) that would start with a part below the ground (a lying
        torso at a standing height's z, say) is raised until its lowest point is on the
        ground; an upright one keeps ``torso_pos_m`` exactly. The multibody is rebuilt,
        so no contact or solver state survives from before.
        """
        robot = self._robot(robot_id)
        model = robot.built.model
        pos = _vec3(torso_pos_m, "torso_pos_m")
        yaw = _finite(model_yaw_deg, "model_yaw_deg")
        pitch = _finite(pitch_deg, "pitch_deg")
        roll = _finite(roll_deg, "roll_deg")
        q = np.zeros(len(model.joints))
        if joint_deg:
            names = {j.perceptor: k for k, j in enumerate(model.joints)}
            for name, deg in joint_deg.items():
                if name not in names:
                    raise KeyError(f"unknown joint {name!r} for robot type {model.robot_type}")
                q[names[name]] = math.radians(_finite(deg, f"joint_deg[{name!r}]"))
        orn = _lean_quat_xyzw(yaw, pitch, roll)
        fresh = _Robot(build_robot(self._cid, model, pos, orn, self.settings, self._shapes), self.settings)
        self._drop_wake_links(robot.built.body_id)
        pb.removeBody(robot.built.body_id, physicsClientId=self._cid)
        self._robots[robot_id] = fresh
        self._place(fresh, pos, orn, q)
        # Only a leaned robot is raised: an upright reset keeps its z exactly (the gym's resets).
        below_m = -self._lowest_point_z_m(fresh) if (pitch or roll) else 0.0
        if below_m > 0.0:
            self._place(fresh, (pos[0], pos[1], pos[2] + below_m), orn, q)
        # As at rest: the next ACC update sees no velocity change.
        fresh.acc_mps2 = _rot(orn, self._cid).T @ np.array([0.0, 0.0, self.settings.gravity_mps2])

    def _lowest_point_z_m(self, robot: _Robot) -> float:
        """World z of the lowest point of the robot's collision shapes, m (after a placement)."""
        c = self._cid
        b = robot.built.body_id
        lowest = math.inf
        for body in robot.built.model.bodies:
            if not body.collides:
                continue
            link = robot.built.link_of_body[body.name]
            if link == TORSO_LINK:
                centre, orn = pb.getBasePositionAndOrientation(b, physicsClientId=c)
            else:
                centre, orn = pb.getLinkState(b, link, computeForwardKinematics=1, physicsClientId=c)[:2]
            rot_z_row = _rot(orn, c)[2]  # world z of each body axis
            if body.shape == "box":
                reach = 0.5 * float(np.abs(rot_z_row) @ np.asarray(body.size_m))
            elif body.shape == "sphere":
                reach = body.size_m[0]
            else:  # capsule along the body's z
                reach = body.size_m[0] + 0.5 * body.size_m[1] * abs(float(rot_z_row[2]))
            lowest = min(lowest, centre[2] - reach)
        return lowest

    def _place(self, robot: _Robot, pos: tuple[float, float, float], orn: Sequence[float], q_rad: np.ndarray) -> None:
        """Set torso pose and joint angles, zero every velocity (bodies and joints); wakes the robot."""
        c = self._cid
        b = robot.built.body_id
        self._wake(robot)
        pb.resetBasePositionAndOrientation(b, pos, orn, physicsClientId=c)
        pb.resetBaseVelocity(b, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=c)
        pb.resetJointStatesMultiDof(b, robot.joint_list, [[float(x)] for x in robot.built.joint_sign * q_rad],
                                    targetVelocities=[[0.0]] * len(robot.joint_list), physicsClientId=c)
        robot.q_cache = np.array(q_rad, dtype=float)
        robot.qd_cache = np.zeros_like(robot.q_cache)
        robot.tau_nm = np.zeros_like(robot.q_cache)
        robot.ref_rad = robot.q_cache.copy()
        robot.torso_state = None

    # ------------------------------------------------------------------- step
    def step(self) -> None:
        """Advance one cycle (``settings.cycle_s``) in ``settings.substeps`` pybullet steps, with drag."""
        self._check_open()
        drag = self.settings.body_drag
        auto_disable = self.settings.auto_disable and not self.settings.tracked_motors
        for robot in self._robots.values():
            pos, orn, lin, ang = self._torso(robot)
            if robot.asleep:
                # A command, or a touch (Bullet wakes a body that something moving hits; the torso shows it).
                if robot.wake_requested or self._moving(robot, lin, ang, joints=False):
                    self._wake(robot)
                else:
                    continue  # nothing moves: the ACC keeps its at-rest reading, no drag
            self._update_acc(robot, lin, orn)
            if drag:
                self._apply_robot_drag(robot, pos, lin, ang)
        if drag:
            self._apply_ball_drag()
        _use_surface_layer(self.settings.ode_surface_layer)
        if self.settings.tracked_motors:
            self._step_tracked_motors()
        else:
            self._step_velocity_motors()
        for link, _ in self._wake_links:
            pb.removeConstraint(link, physicsClientId=self._cid)
        self._wake_links.clear()
        for robot in self._robots.values():
            robot.torso_state = None
        self._ball_cache = None
        if auto_disable:
            # On the state the step left (as ODE judges it after its step), not on the next cycle's: a beam
            # in between zeroes every velocity, and a robot held in the air by the trainer would seem idle.
            for robot in self._robots.values():
                if not robot.asleep:
                    _, _, lin, ang = self._torso(robot)
                    self._count_idle(robot, lin, ang)
        self.cycle += 1
        self.time_s = self.cycle * self.settings.cycle_s

    def _step_velocity_motors(self) -> None:
        """SimSpark's motor: the sticky velocity command, at most MAX_MOTOR_TORQUE_NM, solved with the step.

        Stops: pybullet holds only a joint's lower limit (see ``pybullet_joint_sign``), so the
        builder gives it each joint's nearer stop. Both stops are also kept in the motor: the
        velocity sent is cut so that the joint ends the cycle at a stop rather than past it, and
        a joint pushed past its far stop (by an impact) is driven back like an ODE stop, with
        ``joint_stop_erp`` of the overshoot per cycle and up to ``joint_limit_torque_nm``.
        pybullet keeps a motor's target until it changes, so only changed targets are sent.
        """
        s = self.settings
        c = self._cid
        dt = s.cycle_s
        compensate, cfm = s.motor_cfm_compensation, s.solver_cfm
        for robot in self._robots.values():
            if robot.asleep:
                continue  # its joint cache stays: it does not move (a touch is caught by the torso check)
            b = robot.built
            q = self._joint_rad(robot)
            # np.clip's own overhead is several microseconds; this is the same min(max()).
            target_rps = np.minimum(np.maximum(robot.cmd_rps, (b.stop_min_rad - q) / dt), (b.stop_max_rad - q) / dt)
            if compensate:
                # The solver's CFM lets a motor row run slower than its target by cfm x its torque; ask for
                # that much more, from the last step's torque: a loaded joint at rest holds exactly.
                target_rps = target_rps + cfm * np.minimum(np.maximum(robot.tau_nm, -MAX_MOTOR_TORQUE_NM),
                                                           MAX_MOTOR_TORQUE_NM)
            # How far past its far stop each joint is: q - max where the far stop is the max, min - q elsewhere.
            over_rad = robot.far_sign * q - robot.far_offset_rad
            past_far = over_rad > 0
            forces_nm: list[float] | np.ndarray = robot.max_torques_nm
            if over_rad.max() > 0:
                # Back into the range at least this fast (a command inward that is faster stays).
                back_rps = s.joint_stop_erp * over_rad / dt
                target_rps = np.where(past_far & b.far_stop_is_max, np.minimum(target_rps, -back_rps), target_rps)
                target_rps = np.where(past_far & ~b.far_stop_is_max, np.maximum(target_rps, back_rps), target_rps)
                forces_nm = np.where(past_far, max(s.joint_limit_torque_nm, MAX_MOTOR_TORQUE_NM), forces_nm)
            sent = target_rps.tobytes() + past_far.tobytes()  # bytes compare far cheaper than array_equal
            if sent != robot.motor_sent:
                pb.setJointMotorControlArray(b.body_id, robot.joint_list, pb.VELOCITY_CONTROL,
                                             targetVelocities=b.joint_sign * target_rps, forces=forces_nm,
                                             physicsClientId=c)
                robot.motor_sent = sent
            robot.q_cache = None
        pb.stepSimulation(physicsClientId=c)

    def _step_tracked_motors(self) -> None:
        """The iterative solver's motor: velocity plus a drift-correcting reference angle, per substep."""
        s = self.settings
        c = self._cid
        dt = s.time_step_s
        lag = math.radians(s.motor_max_lag_deg)
        saturated_nm = s.motor_saturation_share * MAX_MOTOR_TORQUE_NM
        for robot in self._robots.values():
            states = pb.getJointStates(robot.built.body_id, robot.joint_list, physicsClientId=c)
            q = robot.built.joint_sign * np.fromiter((st[0] for st in states), float, len(states))
            torque_nm = np.fromiter((st[3] for st in states), float, len(states))
            # A motor at its torque limit really lags (ODE's would too): its reference follows the joint.
            # Otherwise the reference only undoes solver error, at most motor_max_lag_deg of it.
            ref = robot.ref_rad
            np.copyto(ref, q, where=np.abs(torque_nm) >= saturated_nm)
            np.clip(ref, q - lag, q + lag, out=ref)
            robot.q_cache = None
            robot.motor_sent = None
        for _ in range(s.substeps):
            for robot in self._robots.values():
                b = robot.built
                ref = robot.ref_rad
                # The motor never drives past a stop (pybullet's stop only acts once a joint is past it,
                # and loses against motors in fast motion); at the stop it holds, like ODE's hard stop.
                np.clip(ref, b.stop_min_rad, b.stop_max_rad, out=ref)
                pushing_out = ((ref >= b.stop_max_rad) & (robot.cmd_rps > 0)) | (
                    (ref <= b.stop_min_rad) & (robot.cmd_rps < 0))
                target_rps = np.where(pushing_out, 0.0, robot.cmd_rps)
                pb.setJointMotorControlArray(
                    b.body_id, robot.joint_list, pb.POSITION_CONTROL,
                    targetPositions=b.joint_sign * ref, targetVelocities=b.joint_sign * target_rps,
                    positionGains=robot.position_gains, velocityGains=robot.velocity_gains,
                    forces=robot.max_torques_nm, physicsClientId=c)
                # pybullet's target velocity is v + gain * (target - q) / dt: the target is where the
                # joint should be now, so it advances after the step.
                ref += target_rps * dt
            pb.stepSimulation(physicsClientId=c)

    # ------------------------------------------------------------ auto-disable
    def _moving(self, robot: _Robot, lin: Sequence[float], ang: Sequence[float], joints: bool = True) -> bool:
        """Whether the torso (or, with ``joints``, any joint) moves faster than the auto-disable thresholds."""
        s = self.settings
        if max(abs(lin[0]), abs(lin[1]), abs(lin[2])) >= s.auto_disable_linear_mps:
            return True
        if max(abs(ang[0]), abs(ang[1]), abs(ang[2])) >= s.auto_disable_angular_rps:
            return True
        if not joints:
            return False
        self._joint_rad(robot)  # fills qd_cache
        return robot.qd_cache is None or float(np.abs(robot.qd_cache).max()) >= s.auto_disable_angular_rps

    def _count_idle(self, robot: _Robot, lin: Sequence[float], ang: Sequence[float]) -> None:
        """ODE's auto-disable rule, per robot: idle (every command 0, nothing moving) for
        ``auto_disable_cycles`` cycles in a row -> asleep. The torso and the joint rates stand for ODE's
        per-body speeds (a body's speed is the torso's plus the joint rates times lever arms under 0.3 m)."""
        if robot.wake_requested or robot.cmd_rps.any() or self._moving(robot, lin, ang):
            robot.wake_requested = False
            robot.idle_cycles = 0
            return
        robot.idle_cycles += 1
        if robot.idle_cycles >= self.settings.auto_disable_cycles:
            c, b = self._cid, robot.built.body_id
            # Bullet's own sleeping rule (2 s under 0.2 m/s) stays off; only this one puts it to sleep.
            pb.changeDynamics(b, TORSO_LINK, activationState=pb.ACTIVATION_STATE_ENABLE_SLEEPING, physicsClientId=c)
            pb.changeDynamics(b, TORSO_LINK, activationState=pb.ACTIVATION_STATE_SLEEP, physicsClientId=c)
            robot.asleep = True
            robot.q_cache = robot.qd_cache = None  # Bullet may still step it once: read after that step

    def _wake(self, robot: _Robot) -> None:
        """Back into the simulation (a no-op for an awake robot)."""
        robot.wake_requested = False
        robot.idle_cycles = 0
        if robot.asleep:
            c, b = self._cid, robot.built.body_id
            pb.changeDynamics(b, TORSO_LINK, activationState=pb.ACTIVATION_STATE_WAKE_UP, physicsClientId=c)
            pb.changeDynamics(b, TORSO_LINK, activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING, physicsClientId=c)
            # Bullet takes a woken multibody back only at the end of a step, so the next step would not move
            # it. A constraint without force to the ball (never asleep) puts both in one island for that
            # step, which Bullet then steps in full: the robot moves at once, as in ODE. Removed after it.
            link = pb.createConstraint(b, TORSO_LINK, self._ball, -1, pb.JOINT_POINT2POINT, (0.0, 0.0, 0.0),
                                       (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=c)
            pb.changeConstraint(link, maxForce=0.0, physicsClientId=c)
            self._wake_links.append((link, b))
            robot.asleep = False
            robot.motor_sent = None  # resend the motor targets
            robot.sense_cache = None
            robot.q_cache = robot.qd_cache = None  # a touch may have moved its joints while it slept

    def is_asleep(self, robot_id: int) -> bool:
        """Whether the robot sleeps now (``PhysicsSettings.auto_disable``; pybullet skips it)."""
        return self._robot(robot_id).asleep

    def _update_acc(self, robot: _Robot, torso_vel_mps: Sequence[float], torso_orn_xyzw: Sequence[float]) -> None:
        """SimSpark accelerometer: (v_now - v_prev) / cycle - g, in the torso frame, before the physics step."""
        vx, vy, vz = torso_vel_mps
        px, py, pz = robot.acc_prev_vel_mps
        dt = self.settings.cycle_s
        ax, ay, az = (vx - px) / dt, (vy - py) / dt, (vz - pz) / dt + self.settings.gravity_mps2
        robot.acc_mps2 = np.array(_to_body(pb.getMatrixFromQuaternion(torso_orn_xyzw), ax, ay, az))
        robot.acc_prev_vel_mps = (float(vx), float(vy), float(vz))

    def _drag_scale(self) -> int:
        """Drag is one constant force over the whole cycle, as SimSpark adds it once before its single
        20 ms step. pybullet keeps an external force over the substeps of one ``stepSimulation`` call
        and clears it after; when World.step loops over substeps itself (tracked motors) the force is
        applied in the first one, scaled by ``substeps``: the same impulse over the cycle."""
        return self.settings.substeps if self.settings.tracked_motors else 1

    def _apply_robot_drag(self, robot: _Robot, torso_pos_m: Sequence[float], lin: Sequence[float],
                          ang: Sequence[float]) -> None:
        """Drag force -k v and torque -k w on every body of one robot (k = BODY_DRAG).

        A body slower than _DRAG_MIN_SPEED would get under 1e-5 N and is skipped; a robot whose
        torso and joints are all that slow (at rest) skips the link query too (its links then
        move under 0.02 m/s: under 2e-4 N of drag).
        """
        c = self._cid
        k = BODY_DRAG * self._drag_scale()
        slow = _DRAG_MIN_SPEED
        b = robot.built.body_id
        bodies = [(TORSO_LINK, torso_pos_m, lin, ang)]
        self._joint_rad(robot)  # fills qd_cache too
        at_rest = (max(abs(lin[0]), abs(lin[1]), abs(lin[2]), abs(ang[0]), abs(ang[1]), abs(ang[2])) <= slow
                   and robot.qd_cache is not None and float(np.abs(robot.qd_cache).max()) <= slow)
        if not at_rest:
            states = pb.getLinkStates(b, robot.links, computeLinkVelocity=1, physicsClientId=c)
            bodies += [(link, st[0], st[6], st[7]) for link, st in zip(robot.links, states)]
        for link, where, v, w in bodies:
            if abs(v[0]) > slow or abs(v[1]) > slow or abs(v[2]) > slow:
                pb.applyExternalForce(b, link, (-k * v[0], -k * v[1], -k * v[2]), where, pb.WORLD_FRAME,
                                      physicsClientId=c)
            if abs(w[0]) > slow or abs(w[1]) > slow or abs(w[2]) > slow:
                pb.applyExternalTorque(b, link, (-k * w[0], -k * w[1], -k * w[2]), pb.WORLD_FRAME,
                                       physicsClientId=c)

    def _apply_ball_drag(self) -> None:
        """The ball's drag (SimSpark ball.rsg): -ball_linear_drag v and -ball_angular_drag w."""
        c = self._cid
        s = self.settings
        scale = self._drag_scale()
        pos, _, lin, ang = self._ball_state()
        kl = s.ball_linear_drag * scale
        ka = s.ball_angular_drag * scale
        pb.applyExternalForce(self._ball, -1, (-kl * lin[0], -kl * lin[1], -kl * lin[2]), pos, pb.WORLD_FRAME,
                              physicsClientId=c)
        pb.applyExternalTorque(self._ball, -1, (-ka * ang[0], -ka * ang[1], -ka * ang[2]), pb.WORLD_FRAME,
                               physicsClientId=c)

    # ------------------------------------------------------------------ sense
    def _joint_rad(self, robot: _Robot) -> np.ndarray:
        """(n,) joint angles in model.joints order, rad (cached until the next step)."""
        if robot.q_cache is None:
            states = pb.getJointStates(robot.built.body_id, robot.joint_list, physicsClientId=self._cid)
            robot.q_cache = robot.built.joint_sign * np.fromiter((st[0] for st in states), float, len(states))
            robot.qd_cache = robot.built.joint_sign * np.fromiter((st[1] for st in states), float, len(states))
            if self.settings.motor_cfm_compensation:  # only the compensation reads them
                robot.tau_nm = robot.built.joint_sign * np.fromiter((st[3] for st in states), float, len(states))
        return robot.q_cache

    def sense(self, robot_id: int) -> RobotSense:
        """Perceptor readings of one robot after the last step (GYR, ACC, HJ, FRP)."""
        robot = self._robot(robot_id)
        if robot.asleep and robot.sense_cache is not None:
            return _copy_sense(robot.sense_cache)
        c = self._cid
        b = robot.built.body_id
        _, orn, _, (wx, wy, wz) = self._torso(robot)
        gyro_dps = np.degrees(_to_body(pb.getMatrixFromQuaternion(orn), wx, wy, wz))
        joint_deg = dict(zip(robot.perceptor_names, np.degrees(self._joint_rad(robot)).tolist()))
        frp: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        touching: dict[int, list] = {}
        # One query for the whole robot, sorted by link: cheaper than one query per foot.
        for cp in pb.getContactPoints(bodyA=b, physicsClientId=c):
            if cp[3] in robot.frp_link_set and (cp[8] <= 0.0 or cp[9] > 0.0):
                touching.setdefault(cp[3], []).append(cp)
        feet = [(name, link) for name, link in robot.frp_links.items() if link in touching]
        if feet:
            # Both feet's frames in one query.
            frames = pb.getLinkStates(b, [link for _, link in feet], computeForwardKinematics=1, physicsClientId=c)
            for (name, link), st in zip(feet, frames):
                frp[name] = _foot_force(touching[link], st[0], st[1])
        sensed = RobotSense(gyro_dps=gyro_dps, acc_mps2=robot.acc_mps2.copy(), joint_deg=joint_deg, frp=frp)
        if robot.asleep:
            robot.sense_cache = _copy_sense(sensed)
        return sensed

    # ------------------------------------------------------------------ poses
    def torso_pose(self, robot_id: int) -> tuple[np.ndarray, np.ndarray]:
        """Torso centre, world m (3,), and orientation quaternion xyzw (4,)."""
        pos, orn, _, _ = self._torso(self._robot(robot_id))
        return np.asarray(pos), np.asarray(orn)

    def torso_states(self, robot_ids: Iterable[int]) -> dict[int, tuple[Sequence[float], ...]]:
        """Robot id -> torso (position m, orientation xyzw, linear m/s, angular rad/s velocity), world
        frame, as pybullet gives them (tuples), for many robots at once (the server's health check)."""
        return {rid: self._torso(self._robot(rid)) for rid in robot_ids}

    def torso_velocity(self, robot_id: int) -> tuple[np.ndarray, np.ndarray]:
        """Torso linear velocity m/s (3,) and angular velocity rad/s (3,), world frame."""
        _, _, lin, ang = self._torso(self._robot(robot_id))
        return np.asarray(lin), np.asarray(ang)

    def body_pose(self, robot_id: int, body_name: str) -> tuple[np.ndarray, np.ndarray]:
        """Centre, world m (3,), and orientation xyzw (4,) of any Nao body by name ("rfoot", "head", ...)."""
        robot = self._robot(robot_id)
        try:
            link = robot.built.link_of_body[body_name]
        except KeyError:
            raise KeyError(f"unknown body {body_name!r} for robot type {robot.built.model.robot_type}") from None
        if link == TORSO_LINK:
            return self.torso_pose(robot_id)
        st = pb.getLinkState(robot.built.body_id, link, computeForwardKinematics=1, physicsClientId=self._cid)
        return np.asarray(st[0]), np.asarray(st[1])

    def body_positions(self, robot_id: int, body_names: Sequence[str]) -> np.ndarray:
        """Centres, world m ``(n, 3)``, of the named bodies, in one pybullet query (vision's markers).

        The same values as ``body_pose(robot_id, name)[0]`` for each name.
        """
        robot = self._robot(robot_id)
        try:
            links = [robot.built.link_of_body[name] for name in body_names]
        except KeyError as exc:
            raise KeyError(f"unknown body {exc.args[0]!r} for robot type {robot.built.model.robot_type}") from None
        c = self._cid
        b = robot.built.body_id
        out = np.empty((len(links), 3))
        moving = [k for k, link in enumerate(links) if link != TORSO_LINK]
        if moving:
            states = pb.getLinkStates(b, [links[k] for k in moving], computeForwardKinematics=1, physicsClientId=c)
            for k, st in zip(moving, states):
                out[k] = st[0]
        if len(moving) < len(links):
            base = self._torso(robot)[0]
            for k, link in enumerate(links):
                if link == TORSO_LINK:
                    out[k] = base
        return out

    def center_of_mass(self, robot_id: int) -> np.ndarray:
        """Whole-robot centre of mass, world m (3,)."""
        robot = self._robot(robot_id)
        b = robot.built.body_id
        c = self._cid
        base, _ = pb.getBasePositionAndOrientation(b, physicsClientId=c)
        states = pb.getLinkStates(b, robot.links, computeForwardKinematics=1, physicsClientId=c)
        centres = np.array([base] + [st[0] for st in states])
        return robot.masses_kg @ centres / robot.masses_kg.sum()

    # ------------------------------------------------------------------- ball
    def ball_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Ball centre, world m (3,), and linear velocity m/s (3,)."""
        pos, _, lin, _ = self._ball_state()
        return np.asarray(pos), np.asarray(lin)

    def _base_state(self, body_id: int) -> tuple[Sequence[float], Sequence[float], Sequence[float], Sequence[float]]:
        """A body's base (position m, orientation xyzw, linear m/s, angular rad/s velocity), from pybullet."""
        pos, orn = pb.getBasePositionAndOrientation(body_id, physicsClientId=self._cid)
        lin, ang = pb.getBaseVelocity(body_id, physicsClientId=self._cid)
        return pos, orn, lin, ang

    def _ball_state(self) -> tuple[Sequence[float], Sequence[float], Sequence[float], Sequence[float]]:
        """The ball's :meth:`_base_state`, read once per step."""
        if self._ball_cache is None:
            self._ball_cache = self._base_state(self._ball)
        return self._ball_cache

    def _torso(self, robot: _Robot) -> tuple[Sequence[float], Sequence[float], Sequence[float], Sequence[float]]:
        """The robot's torso :meth:`_base_state`, read once per step."""
        if robot.torso_state is None:
            robot.torso_state = self._base_state(robot.built.body_id)
        return robot.torso_state

    def set_ball(self, pos_m: Sequence[float] | None = None, vel_mps: Sequence[float] | None = None) -> None:
        """Move the ball (world m) and/or set its linear velocity (m/s).

        A move without ``vel_mps`` stops the ball; any call zeroes its spin.
        """
        c = self._cid
        if pos_m is None and vel_mps is None:
            return
        pos = _vec3(pos_m, "pos_m") if pos_m is not None else None
        vel = _vec3(vel_mps, "vel_mps") if vel_mps is not None else (0.0, 0.0, 0.0)
        self._ball_cache = None
        if pos is not None:
            pb.resetBasePositionAndOrientation(self._ball, pos, (0.0, 0.0, 0.0, 1.0), physicsClientId=c)
        pb.resetBaseVelocity(self._ball, vel, (0.0, 0.0, 0.0), physicsClientId=c)

    # -------------------------------------------------------------- lifetime
    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("this World is closed")

    def close(self) -> None:
        """Disconnect the pybullet client (idempotent)."""
        if not self._closed:
            self._closed = True
            pb.disconnect(physicsClientId=self._cid)

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
