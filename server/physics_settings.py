"""Tunable numbers of the server's pybullet world (one dataclass, no pybullet import).

The defaults are the tuned choice documented in ``docs/physics.md``; every field
carries its unit in the name or the comment. The Nao itself (sizes, masses,
joints, motor torque, drag) is not here: it lives in ``nao.model``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from nao.model import CYCLE_S, GRAVITY_MPS2

#: Names of the constraint solvers ``PhysicsSettings.solver`` accepts.
SOLVERS = ("dantzig", "pgs")


@dataclass
class PhysicsSettings:
    """Simulation constants of one :class:`server.world.World`."""

    #: One server cycle, s (SimSpark's simulation step). ``time_s`` advances by this per ``step()``.
    cycle_s: float = CYCLE_S
    #: Constraint solver: "dantzig" solves motors, stops and contacts exactly as one LCP (SimSpark's
    #: ``dWorldStep`` is ODE's big-matrix solver too); "pgs" is Bullet's iterative sequential impulse,
    #: which needs substeps and the motor drift correction below to hold a standing robot.
    solver: str = "dantzig"
    #: pybullet steps per cycle; pybullet's fixed time step is ``cycle_s / substeps``. SimSpark: 1.
    substeps: int = 1
    #: Iterations of the iterative solver per pybullet step: the whole solve for "pgs", the fallback
    #: Bullet uses for "dantzig" when the direct solve fails.
    solver_iterations: int = 10
    #: Constraint force mixing of joints, motors and friction rows (ODE's world CFM, SimSpark 1e-5).
    #: It regularises the redundant contact rows of two flat feet: with 0 the direct solver fails.
    global_cfm: float = 1e-5
    #: SimSpark's force-dependent slip (ODE ``slip1``/``slip2``, 5e-3 in SimSpark's contact handler):
    #: a contact's tangential velocity grows by this many m/s per N of its friction force, with no
    #: stiction, so a loaded foot creeps and a foot pushed sideways slides slowly (0 = off: Coulomb
    #: friction only). Bullet's direct (MLCP) solver honours one CFM for all its rows, so with
    #: "dantzig" the slip becomes the solver's CFM (:attr:`solver_cfm`); the motors' share of that
    #: softness is undone in World.step (each motor's target gets ``solver_cfm`` times its last torque
    #: added), the contact normals keep it (see docs/physics.md). "pgs" cannot model it.
    contact_slip_mps_per_n: float = 0.0
    #: Gravity magnitude, m/s^2 (acts along world -z).
    gravity_mps2: float = GRAVITY_MPS2

    #: Coulomb friction coefficient of every robot body; pybullet multiplies the two surfaces'
    #: coefficients, and the ground's is 1, so this is the foot-ground mu (SimSpark: infinite). Stock
    #: Bullet caps the product at 10; gaitforge's build of pybullet (scripts/install_pybullet.sh) at
    #: 1e4, and World refuses a product above 10 without it.
    robot_lateral_friction: float = 1.5
    #: Torsional friction coefficient of robot bodies, m (resists a foot spinning about the normal).
    robot_spinning_friction: float = 0.0
    #: Contact spring of every robot body, N/m per contact point; 0 = rigid contact with contact_erp.
    #: SimSpark's foot-ground ERP 0.4 / CFM 1e-4 at 20 ms is k = ERP / (dt CFM) = 2e5 N/m
    #: (Bullet turns k and d back into the same ERP and CFM at a 20 ms step).
    robot_contact_stiffness_npm: float = 2e5
    #: Contact damper of every robot body, N*s/m per point; SimSpark's (1 - ERP) / CFM = 6000.
    robot_contact_damping_nspm: float = 6000.0
    #: Contact error reduction per pybullet step, 0..1, for contacts without a spring (the ball).
    contact_erp: float = 0.2
    #: Friction anchors: a contact remembers where it started and friction pulls it back there, so a
    #: loaded foot does not creep (pybullet's plain friction is velocity-only and drifts).
    friction_anchor: bool = True
    #: Friction anchor error reduction, 0..1.
    friction_erp: float = 0.2
    #: Penetration allowed before contact forces push back, m (SimSpark surface layer 0.001).
    contact_slop_m: float = 0.001
    #: ODE's surface-layer semantics for that penetration (gaitforge's build of pybullet): a contact
    #: shallower than ``contact_slop_m`` holds its depth. Bullet's own rule lets a touching body sink
    #: to the slop's depth in one step, a free give of up to 1 mm on every impact that ODE has not.
    ode_surface_layer: bool = False
    #: Distance at which Bullet drops a cached contact point, m (its default 0.02 keeps stale points
    #: of a rocking foot). Process-global in Bullet: every World sets it.
    contact_breaking_threshold_m: float = 0.002

    #: Ground as a static box (top face z = 0) instead of an infinite plane: box-box collision gives
    #: the foot its full set of corner contacts every step (the plane adds them one per step).
    ground_box: bool = True
    #: Half the side of the square ground box, m. SimSpark's ground is an endless plane; 60 m leaves a
    #: robot walking a minute straight from its own half (about 53 m) on the ground.
    ground_half_size_m: float = 60.0
    #: Coulomb friction of the ground (multiplied with the other body's coefficient).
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

    #: Motor drift correction for the iterative solver: share of the error to the integrated reference
    #: angle removed per pybullet step (POSITION_CONTROL positionGain). 0 = SimSpark's pure velocity
    #: motor, exact with "dantzig"; with "pgs" it creeps under load unless this is about 0.1.
    motor_position_gain: float = 0.0
    #: The most solver error the motor undoes: the tracked reference angle stays within this of the
    #: actual angle, degrees.
    motor_max_lag_deg: float = 5.0
    #: A motor whose torque reached this share of MAX_MOTOR_TORQUE_NM in the last pybullet step is
    #: saturated: its lag is physical (ODE's motor lags the same way), so the reference follows the joint.
    motor_saturation_share: float = 0.99

    #: Lower bound on every principal moment of inertia, kg*m^2 (0 = SimSpark's uniform solids).
    min_inertia_kgm2: float = 0.0

    #: Apply the per-body drag force -k*v and torque -k*w (k = nao_model.BODY_DRAG).
    body_drag: bool = True
    #: pybullet's joint stops sit this far inside each joint's (min, max), degrees. A motor pushing
    #: into a stop leaves the joint about 0.02 deg past it; without the inset the joint would read
    #: "at or beyond the stop" forever and ignore every later command.
    joint_stop_inset_deg: float = 0.1
    #: Share of a joint's overshoot past its stop corrected per pybullet step (ODE StopERP 0.8).
    joint_stop_erp: float = 0.8
    #: Most torque a joint stop may apply, N*m (pybullet jointLimitForce; ODE's stops are unbounded).
    joint_limit_torque_nm: float = 1000.0

    #: ODE's auto-disable, which SimSpark switches on (``world.setAutoDisableFlag(true)`` in spark.rb):
    #: a robot whose joints are all commanded 0 rad/s and that stays slower than the two thresholds
    #: below for ``auto_disable_cycles`` cycles sleeps (pybullet skips it) until a joint command is not
    #: 0, it is moved (beam, trainer) or an awake body touches it. Pure velocity motors only.
    auto_disable: bool = True
    #: Sleep threshold of the torso's linear speed, m/s (ODE's default 0.01).
    auto_disable_linear_mps: float = 0.01
    #: Sleep threshold of the torso's angular speed and of every joint rate, rad/s (ODE's default 0.01).
    auto_disable_angular_rps: float = 0.01
    #: Cycles a robot must stay idle before it sleeps (ODE's default 10 steps).
    auto_disable_cycles: int = 10

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (bool, str)):
                continue
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{f.name} must be a finite number >= 0, got {value!r}")
        if not self.cycle_s > 0:
            raise ValueError(f"cycle_s must be > 0 s, got {self.cycle_s!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
        for name in ("substeps", "solver_iterations", "auto_disable_cycles"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        for name in ("contact_erp", "friction_erp", "joint_stop_erp", "motor_position_gain", "motor_saturation_share"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be within 0..1, got {getattr(self, name)!r}")
        if self.contact_slip_mps_per_n > 0 and self.solver != "dantzig":
            raise ValueError("contact_slip_mps_per_n needs solver=dantzig (pybullet gives the iterative "
                             "solver no friction-only CFM)")

    @property
    def solver_cfm(self) -> float:
        """The CFM the solver applies to every row: ``global_cfm``, or the contact slip when larger."""
        return max(self.global_cfm, self.contact_slip_mps_per_n)

    @property
    def motor_cfm_compensation(self) -> bool:
        """Whether World.step undoes the solver CFM on the motor rows (only when the slip raised it)."""
        return self.contact_slip_mps_per_n > self.global_cfm

    @property
    def combined_friction(self) -> float:
        """The foot-ground friction coefficient pybullet uses: the product of the two bodies' (uncapped)."""
        return self.robot_lateral_friction * self.ground_lateral_friction

    @property
    def tracked_motors(self) -> bool:
        """Whether motors track an integrated reference angle (drift correction) instead of pure velocity."""
        return self.motor_position_gain > 0

    @property
    def time_step_s(self) -> float:
        """pybullet's fixed time step, s."""
        return self.cycle_s / self.substeps


def _damping_for_erp_nspm(erp: float, stiffness_npm: float = 2e5, dt_s: float = CYCLE_S) -> float:
    """The contact damper that gives error reduction ``erp`` with spring ``stiffness_npm`` at step ``dt_s``.

    Bullet turns a contact spring k and damper d into ERP = dt k / (dt k + d).
    """
    return dt_s * stiffness_npm * (1.0 / erp - 1.0)


#: Named starting points for :class:`PhysicsSettings` (the server's ``--physics-preset``;
#: ``--physics NAME=VALUE`` overrides apply on top). docs/physics.md measures both.
PHYSICS_PRESETS: dict[str, dict[str, float | bool]] = {
    # Coulomb friction (mu 1.5) with friction anchors, no slip: the contacts gaitforge's own walk,
    # get-up and learning results were tuned and measured on.
    "gaitforge": {},
    # SimSpark's contacts as far as pybullet's direct solver allows: its force-dependent slip
    # (5e-3 m/s per N), no friction anchors (ODE has none: the slip is what lets a loaded foot move),
    # friction mu 1000 (SimSpark's is infinite; stock Bullet's cap of 10 failed half of FC Portugal's
    # front get-ups, so this needs gaitforge's build of pybullet). The slip's CFM softens the contact
    # normals as well (the solver has one CFM); ERP 0.9 instead of SimSpark's 0.4 keeps them as stiff
    # as that allows. ODE's surface layer: a contact inside the 1 mm slop holds its depth instead of
    # sinking through it (gaitforge's build again). FC Portugal's skills, tuned on rcssserver3d, are
    # the yardstick (docs/physics.md).
    "simspark": {
        "ode_surface_layer": True,
        "contact_slip_mps_per_n": 5e-3,
        "robot_lateral_friction": 1000.0,
        "friction_anchor": False,
        "robot_contact_damping_nspm": _damping_for_erp_nspm(0.9),
    },
}


def preset_settings(preset: str = "gaitforge", **overrides: object) -> PhysicsSettings:
    """:class:`PhysicsSettings` of the named preset (:data:`PHYSICS_PRESETS`) with ``overrides`` applied."""
    if preset not in PHYSICS_PRESETS:
        raise ValueError(f"unknown physics preset {preset!r}; known: {', '.join(PHYSICS_PRESETS)}")
    # The preset and overrides map field names to values; mypy cannot check a ** of mixed types.
    return PhysicsSettings(**{**PHYSICS_PRESETS[preset], **overrides})  # type: ignore[arg-type]
