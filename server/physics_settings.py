"""Tunable numbers of the server's pybullet world (one dataclass, no pybullet import).

The defaults are the tuned choice documented in ``docs/physics.md``; every field
carries its unit in the name or the comment. The Nao itself (sizes, masses,
joints, motor torque, drag) is not here: it lives in ``walk_engine.nao_model``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class PhysicsSettings:
    """Simulation constants of one :class:`server.world.World`."""

    #: One server cycle, s (SimSpark's simulation step). ``time_s`` advances by this per ``step()``.
    cycle_s: float = 0.02
    #: pybullet steps per cycle; pybullet's fixed time step is ``cycle_s / substeps``.
    substeps: int = 5
    #: Constraint solver iterations per pybullet step (contacts, joint limits, motors).
    solver_iterations: int = 50
    #: Gravity magnitude, m/s^2 (acts along world -z).
    gravity_mps2: float = 9.81

    #: Coulomb friction coefficient of every robot body; pybullet multiplies the two surfaces'
    #: coefficients, and the ground's is 1, so this is the foot-ground mu (SimSpark: infinite).
    robot_lateral_friction: float = 1.5
    #: Torsional friction coefficient of robot bodies, m (resists a foot spinning about the normal).
    robot_spinning_friction: float = 0.02
    #: Contact spring of every robot body, N/m per contact point; 0 = rigid contact with contact_erp.
    #: SimSpark's foot-ground ERP 0.4 / CFM 1e-4 at 20 ms is k = ERP / (dt CFM) = 2e5 N/m.
    robot_contact_stiffness_npm: float = 2e4
    #: Contact damper of every robot body, N*s/m per point; SimSpark's (1 - ERP) / CFM = 6000.
    robot_contact_damping_nspm: float = 1000.0
    #: Contact error reduction parameter, 0..1 (SimSpark foot-ground soft ERP is 0.4 per 20 ms step).
    contact_erp: float = 0.2
    #: Friction anchor / friction error reduction, 0..1 (keeps standing feet from creeping).
    friction_erp: float = 0.2
    #: Penetration allowed before contact forces push back, m (SimSpark surface layer 0.001).
    contact_slop_m: float = 0.001
    #: Bullet's collision margin is the reason contacts appear slightly before touching, m.
    contact_breaking_threshold_m: float = 0.002

    #: Ground as a static box (top face z = 0) instead of an infinite plane: box-box collision gives
    #: the foot its full set of corner contacts every step (the plane adds them one per step).
    ground_box: bool = True
    #: Half the side of the square ground box, m (the field with border walls spans +-25 m).
    ground_half_size_m: float = 30.0
    #: Coulomb friction of the ground plane (multiplied with the other body's coefficient).
    ground_lateral_friction: float = 1.0
    #: Restitution of the ground; pybullet multiplies restitutions, robots have 0, the ball 0.8.
    ground_restitution: float = 1.0
    #: Ball bounce coefficient (SimSpark ball.rsg bounce 0.8).
    ball_restitution: float = 0.8
    #: Impact speed below which nothing bounces, m/s (SimSpark ball minimum bounce velocity 0.8).
    restitution_velocity_threshold_mps: float = 0.8
    #: Ball rolling friction coefficient (ODE has none; SimSpark only drags the ball).
    ball_rolling_friction: float = 0.0
    #: Ball linear drag, N per m/s, and angular drag, N*m per rad/s (SimSpark ball.rsg).
    ball_linear_drag: float = 0.01
    ball_angular_drag: float = 5e-5

    #: Motor drift correction: share of the angle error to the integrated reference removed per pybullet step
    #: (pybullet's POSITION_CONTROL positionGain; 0 = pure velocity motor, which creeps under load).
    motor_position_gain: float = 0.1
    #: The most the tracked reference angle may run ahead of / behind the actual angle, degrees.
    motor_max_lag_deg: float = 0.5

    #: Lower bound on every principal moment of inertia, kg*m^2 (0 = SimSpark's uniform solids).
    min_inertia_kgm2: float = 0.0

    #: Apply the per-body drag force -k*v and torque -k*w (k = nao_model.BODY_DRAG).
    body_drag: bool = True
    #: Joint-limit constraint strength: the most force/torque the stop may use, N*m.
    joint_limit_torque_nm: float = 1000.0

    def __post_init__(self) -> None:
        if not (self.cycle_s > 0 and math.isfinite(self.cycle_s)):
            raise ValueError(f"cycle_s must be a positive finite number of seconds, got {self.cycle_s!r}")
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ValueError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        if int(self.solver_iterations) != self.solver_iterations or self.solver_iterations < 1:
            raise ValueError(f"solver_iterations must be an integer >= 1, got {self.solver_iterations!r}")

    @property
    def time_step_s(self) -> float:
        """pybullet's fixed time step, s."""
        return self.cycle_s / self.substeps
