"""One Nao agent: handshake with the server, then parse -> tilt -> walk engine -> servo -> send, every cycle.

The handshake follows SimSpark clients (UT Austin Villa, FC Portugal):

1. ``(scene rsg/agent/nao/nao_hetero.rsg T)`` (the server sends nothing before it);
2. on the first perception, ``(init (unum N)(teamname NAME))``;
3. wait for the ``GS`` that carries ``unum`` and ``team`` (sent once, about two cycles later);
4. ``(beam x y rot)`` in the team frame;
5. from then on, one reply per perception: every joint velocity plus ``(syn)``.

Every message ends with ``(syn)``, so the agent works in agent-sync mode and is
harmless in real-time mode. The walk command is a :class:`walk_engine.WalkCommand`
(fractions of the maximum step sizes); (0, 0, 0) stands.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent_client.connection import ServerConnection
from agent_client.effectors import SYN, beam_message, init_message, joint_velocity_message, scene_message
from agent_client.gc_pacing import CollectBetweenCycles
from agent_client.getup import GetUp
from agent_client.heading_hold import HeadingHold
from agent_client.localization import VisionLocalizationSource
from agent_client.perception import Perception, parse_perception
from agent_client.position import TorsoPose
from nao.model import CYCLE_S, GRAVITY_MPS2, nao_model
from walk_engine.tilt import TiltEstimator

log = logging.getLogger("agent_client")

#: Accelerometer readings further than this from 1 g (m/s^2) are impacts or teleport spikes,
#: not gravity: the tilt filter runs on the gyro alone for that cycle.
ACC_GATE_MPS2 = 2.0
#: Cycles after a beam in which the walk engine is told the torso is level: the beam sets roll
#: and pitch to exactly 0, and the robot then drops onto its feet, which makes ACC read landing
#: shocks rather than tilt.
BEAM_LANDING_CYCLES = 10


def _finite_or_zero(v: np.ndarray) -> np.ndarray:
    """``v`` itself when all finite (the usual case, cheap), else a copy with NaN/inf set to 0."""
    return v if np.isfinite(v).all() else np.where(np.isfinite(v), v, 0.0)


class HandshakeError(RuntimeError):
    """The server never confirmed our init (unum taken, team full, wrong protocol)."""


def default_beam(unum: int) -> tuple[float, float, float]:
    """A spot in the own half, 3 m behind the halfway line, one per unum 1.5 m apart (x m, y m, rot deg)."""
    k = (max(unum, 1) - 1) % 11
    return (-3.0, 7.5 - 1.5 * k, 0.0)


@dataclass
class AgentConfig:
    """Everything one agent process needs to know; the CLI fills it."""

    host: str = "127.0.0.1"
    port: int = 3100
    team: str = "gaitforge"
    unum: int = 0  # 0: the server picks the next free number
    robot_type: int = 0
    #: Type 0 only: send ``(scene rsg/agent/nao/nao.rsg)`` instead of ``nao_hetero.rsg 0``.
    use_nao_rsg: bool = False
    params_path: str | None = None
    #: The walk mode whose per-type values the walk uses (walk_engine.WALK_MODES): "target" while
    #: walking to a field pose (``--target``, target_test). None: the plain set.
    walk_mode: str | None = None
    command: tuple[float, float, float] = (0.0, 0.0, 0.0)  # vx, vy, turn in [-1, 1]
    #: (x m, y m, rot deg) in the team frame; None: :func:`default_beam` of the confirmed unum.
    beam: tuple[float, float, float] | None = None
    connect_timeout_s: float = 5.0
    recv_timeout_s: float = 30.0
    #: Perceptions to wait for the GS that confirms init before giving up.
    init_timeout_cycles: int = 250
    #: Real-time servers: when several perceptions are already waiting, answer only the newest.
    skip_stale_perceptions: bool = True
    #: Servo P gain, rad/s per degree of error; None: the walk engine's default (UT's 0.15).
    servo_gain: float | None = None
    #: Servo error from the angle predicted after the still-pending previous command (2-cycle delay).
    servo_predict: bool = False
    #: Stand up again after a fall (agent_client/getup.py), then walk on. Off here, so library users
    #: (the gym worker, whose episodes end at a fall, walk_test, benchmarks) keep their behaviour;
    #: ``python -m agent_client`` turns it on (``--no-get-up`` keeps it off).
    get_up: bool = False
    #: Hold the heading (and, forward or backwards, the line) of plain walk commands, on the agent's own
    #: vision localization (agent_client/heading_hold.py): a turn-free command then walks straight. Off
    #: here, so callers that steer themselves (walk_test, target_walk, the gym worker) get no second hold;
    #: ``python -m agent_client --command`` turns it on (``--no-heading-hold`` keeps it off).
    heading_hold: bool = False
    #: Seconds to stand after a beam before walking the command. 0 here (walk_test settles itself, the gym
    #: worker's episodes start at once); ``python -m agent_client`` stands 1 s: walking from the first cycle
    #: after a beam, while the robot still drops onto its feet, fell in 3 of 8 type-0 walks, none after 1 s.
    stand_after_beam_s: float = 0.0
    #: :meth:`NaoAgent.run` collects Python's cyclic garbage right after each answer instead of wherever
    #: allocation crosses a threshold (agent_client/gc_pacing.py): a collection inside a cycle can make
    #: the answer miss a real-time server's step.
    gc_between_cycles: bool = True


@dataclass
class AgentStats:
    """Counters for logging and benchmarks.

    ``compute_s_*`` count parsing plus :meth:`NaoAgent.act` (tilt, walk engine, servo,
    message text), never socket waits; ``compute_s_max`` is the largest ``act``.
    """

    cycles: int = 0
    bad_perceptions: int = 0
    #: Perceptions dropped unanswered because a newer one had already arrived (agent fell behind).
    skipped_perceptions: int = 0
    compute_s_total: float = 0.0
    compute_s_max: float = 0.0
    last_errors: list[str] = field(default_factory=list)

    @property
    def compute_ms_mean(self) -> float:
        return 1000.0 * self.compute_s_total / self.cycles if self.cycles else math.nan


def _load_walk_engine(robot_type: int, params_path: str | None, mode: str | None = None) -> tuple[Any, Any]:
    """Import the walk engine lazily so the parser and CLI work (and fail clearly) without it."""
    from walk_engine import WalkCommand, WalkEngine, load_params

    params = load_params(params_path) if params_path else load_params()
    return WalkEngine(robot_type=robot_type, params=params, mode=mode), WalkCommand


class NaoAgent:
    """A connected Nao: call :meth:`handshake`, then :meth:`run` (or :meth:`receive` + :meth:`act`).

    ``engine`` (with ``reset()``, ``step(command, sensors) -> {perceptor: deg}``),
    ``servo`` (``servo_velocities``-compatible) and ``make_command`` /
    ``make_sensors`` default to :mod:`walk_engine`; tests may pass stand-ins.
    """

    def __init__(
        self,
        config: AgentConfig,
        *,
        engine: Any = None,
        servo: Callable[..., dict[str, float]] | None = None,
        make_command: Callable[[float, float, float], Any] | None = None,
        make_sensors: Callable[..., Any] | None = None,
    ) -> None:
        self.config = config
        self.model = nao_model(config.robot_type)
        if engine is None:
            engine, default_command = _load_walk_engine(config.robot_type, config.params_path, config.walk_mode)
            make_command = make_command or default_command
        # The engine's own servo method (WalkEngine.servo applies the parameter set's servo_gain /
        # servo_prediction, as bench/tune_walk.py does when it tunes them) drives the joints unless a
        # ``servo`` is passed or --servo-gain / --servo-predict override it.
        self._engine_servo = servo is None and callable(getattr(engine, "servo", None))
        if servo is None and self._engine_servo:
            from walk_engine import servo_velocities

            servo = servo_velocities  # for the overrides
        if servo is None or make_command is None:
            raise ValueError("a custom engine needs servo (or a servo method) and make_command too")
        if make_sensors is None:
            from walk_engine import SensorInput

            make_sensors = SensorInput
        self.engine = engine
        self._servo = servo
        self._make_command = make_command
        self._make_sensors = make_sensors
        self._tilt = TiltEstimator(dt_s=CYCLE_S)
        self._level_cycles_left = 0
        #: The get-up behaviour (None when ``config.get_up`` is off).
        self.get_up: GetUp | None = GetUp(config.robot_type) if config.get_up else None
        #: The pose estimate and the hold on it (both None when ``config.heading_hold`` is off).
        self.pose_source: VisionLocalizationSource | None = None
        self.heading_hold: HeadingHold | None = None
        #: The estimate's latest pose (None: hold off, landing from a beam, or not placed yet).
        self.pose_estimate: TorsoPose | None = None
        #: Restart the estimate when the landing after a teleport ends, at this pose (x m, y m, deg; None: unknown).
        self._estimate_restart = True
        self._restart_pose: tuple[float, float, float] | None = None
        self._stand_cycles_left = 0
        self._stand_command = make_command(0.0, 0.0, 0.0)
        if config.heading_hold:
            self.pose_source = VisionLocalizationSource.for_robot_type(config.robot_type)
            self.heading_hold = HeadingHold()
        #: The walk command as set (vx, vy, turn); the engine walks :attr:`command`, or the hold's version of it.
        vx, vy, turn = config.command
        self.command_fractions: tuple[float, float, float] = (vx, vy, turn)
        self.command = make_command(*config.command)
        self.connection: ServerConnection | None = None
        self.unum: int | None = None
        self.side: str | None = None  # "left" or "right"
        self.last_perception: Perception | None = None
        self.stats = AgentStats()
        self._joint_deg: dict[str, float] = dict.fromkeys(self.model.joint_names, 0.0)
        self._effector_order = self.model.effector_names
        #: The joint velocities (effector -> rad/s) of the last action computed.
        self.last_velocities_rps: dict[str, float] = {}

    # --- connection and handshake -------------------------------------------------------------

    def connect(self) -> None:
        """Open the TCP connection (raises :class:`~agent_client.connection.AgentConnectionError`)."""
        self.connection = ServerConnection(
            self.config.host,
            self.config.port,
            connect_timeout_s=self.config.connect_timeout_s,
            recv_timeout_s=self.config.recv_timeout_s,
        )
        log.info("connected to %s:%d", self.config.host, self.config.port)

    def _send(self, message: str) -> None:
        assert self.connection is not None, "connect() first"
        self.connection.send(message)

    def receive(self, skip_stale: bool | None = None) -> Perception:
        """Wait for and parse the next perception; weird content is logged, never raised.

        With ``skip_stale`` (default: ``config.skip_stale_perceptions``) older
        perceptions already buffered are dropped unread, their ``hear`` included.
        """
        assert self.connection is not None, "connect() first"
        if self.config.skip_stale_perceptions if skip_stale is None else skip_stale:
            payload, skipped = self.connection.receive_latest()
            if skipped:
                self.stats.skipped_perceptions += skipped
                log.debug("fell behind: skipped %d stale perceptions", skipped)
        else:
            payload = self.connection.receive()
        start = time.perf_counter()
        perception = parse_perception(payload)
        self.observe(perception)
        self.stats.compute_s_total += time.perf_counter() - start
        return perception

    def observe(self, perception: Perception) -> None:
        """Take in a parsed perception: log oddities, note unum/side, keep the last good joint angles."""
        if perception.errors:
            self.stats.bad_perceptions += 1
            self.stats.last_errors = perception.errors[:5]
            n = self.stats.bad_perceptions
            if n <= 5 or n % 500 == 0:
                log.warning("odd perception #%d (kept going): %s", n, "; ".join(perception.errors[:3]))
        gs = perception.game_state
        if gs is not None and gs.unum is not None and gs.team is not None:
            self.unum, self.side = gs.unum, gs.team
        for name, angle in perception.joint_deg.items():
            if math.isfinite(angle):
                self._joint_deg[name] = angle
        self.last_perception = perception

    def handshake(self) -> Perception:
        """scene -> init -> wait for GS unum/team -> beam. Returns the perception answered with the beam.

        Raises :class:`HandshakeError` when init is not confirmed within
        ``config.init_timeout_cycles`` perceptions.
        """
        cfg = self.config
        self._send(scene_message(cfg.robot_type, cfg.use_nao_rsg) + SYN)
        self.receive(skip_stale=False)
        self._send(init_message(cfg.unum, cfg.team) + SYN)
        for _ in range(cfg.init_timeout_cycles):
            perception = self.receive(skip_stale=False)  # the GS with unum/team comes only once
            if self.unum is not None:
                break
            self._send(SYN)
        else:
            raise HandshakeError(
                f"the server did not confirm (init (unum {cfg.unum})(teamname {cfg.team})) within "
                f"{cfg.init_timeout_cycles} cycles: unum taken, team full, or a third team name?"
            )
        log.info("robot type %d is unum %d of the %s team", cfg.robot_type, self.unum, self.side)
        self.beam(*(cfg.beam if cfg.beam is not None else default_beam(self.unum or 1)), perception=perception)
        return perception

    def beam(self, x_m: float, y_m: float, rot_deg: float, *, perception: Perception | None = None) -> None:
        """Send a beam (team frame) with this cycle's action, and restart the walk from standing.

        SimSpark honours beam only in BeforeKickOff and after goals.
        """
        self.engine.reset()
        self.after_teleport()
        self._restart_pose = (x_m, y_m, rot_deg)
        self._stand_cycles_left = round(self.config.stand_after_beam_s / CYCLE_S)
        action = self.compute_action(perception or self.last_perception or Perception())
        self._send(beam_message(x_m, y_m, rot_deg) + action + SYN)
        log.info("beamed to (%.2f, %.2f, %.1f deg)", x_m, y_m, rot_deg)

    def after_teleport(self) -> None:
        """Note that the robot was just put down upright (a beam or a trainer reset).

        The tilt filter restarts at exactly level, not from the next ACC reading, and the walk
        engine is told the torso is level for :data:`BEAM_LANDING_CYCLES` cycles while the robot
        drops onto its feet. The walk engine itself is not reset here (the caller owns it). With the
        heading hold on, the pose estimate restarts when the landing ends (seeded at the beam spot after
        :meth:`beam`), and the hold captures anew.
        """
        self._tilt.reset(roll_rad=0.0, pitch_rad=0.0)
        self._level_cycles_left = BEAM_LANDING_CYCLES
        if self.get_up is not None:
            self.get_up.reset()
        self._estimate_restart, self._restart_pose = True, None
        if self.heading_hold is not None:
            self.heading_hold.recapture()

    # --- the per-cycle step -------------------------------------------------------------------

    def set_command(self, vx: float, vy: float, turn: float) -> None:
        """Walk command as fractions of the maximum step sizes, each in [-1, 1]; (0, 0, 0) stands.

        With the heading hold on, a new translation command with no turn captures a new heading to hold.
        """
        self.command = self._make_command(vx, vy, turn)
        self.command_fractions = (vx, vy, turn)

    def _walk_command(self, gyro_z_dps: float) -> Any:
        """This cycle's engine command: :attr:`command` (standing, just after a beam, for
        ``config.stand_after_beam_s``), its turn replaced by the heading hold's when that steers."""
        if self._stand_cycles_left > 0:
            self._stand_cycles_left -= 1
            command, (vx, vy, turn) = self._stand_command, (0.0, 0.0, 0.0)
        else:
            command, (vx, vy, turn) = self.command, self.command_fractions
        if self.heading_hold is None:
            return command
        # No pose until vision has corrected the estimate seeded at the beam spot, so the hold captures the
        # heading the robot really has (SimSpark's beam noise turns it by up to 10 deg).
        fixed = self.pose_source is not None and self.pose_source.last_fit is not None
        held_turn = self.heading_hold.turn(self.pose_estimate if fixed else None, vx, vy, turn, gyro_z_dps)
        return command if held_turn == turn else self._make_command(vx, vy, held_turn)

    def _update_pose_estimate(self, perception: Perception) -> None:
        """Feed the pose estimate; while the robot lands after a teleport it is left out and then restarted.

        The first perceptions after a beam still show the old pose, and the landing shocks the IMU: an
        estimate fed from the beam on locked onto the mirrored field (heading off by 180 deg) and tilted
        its lean prior to 75 deg in type 1's walks.
        """
        assert self.pose_source is not None
        if self._level_cycles_left > 0:
            self.pose_estimate = None
            return
        if self._estimate_restart:
            self.pose_source.reset(self._restart_pose)
            self._estimate_restart = False
        self.pose_estimate = self.pose_source.update(perception)

    def compute_action(self, perception: Perception) -> str:
        """Joint velocity effectors for this perception (no ``syn``): tilt, walk engine, servo, text."""
        return joint_velocity_message(self.compute_velocities(perception), self._effector_order)

    def compute_velocities(self, perception: Perception) -> dict[str, float]:
        """Tilt estimate, walk engine step and servo: effector name -> rad/s for this perception.

        With the get-up on, a fall hands the joints to :class:`~agent_client.getup.GetUp` until the
        robot stands still again; then the walk restarts from standing (engine reset, tilt filter
        restarted from the next ACC reading) and goes on with the same command (the heading hold
        captures anew). The pose estimate takes in every perception, the get-up's too.
        """
        if self.pose_source is not None:
            self._update_pose_estimate(perception)
        if self.get_up is not None:
            targets = self.get_up.update(perception.acc_mps2, perception.gyro_dps, self._joint_deg)
            if targets is not None:
                self.last_velocities_rps = self.get_up.velocities(targets, self._joint_deg)
                return self.last_velocities_rps
            if self.get_up.stood_up:
                log.info("stood up again (get-up %d, after %d attempt(s))", self.get_up.successes, self.get_up.attempts)
                self.engine.reset()
                self._tilt.reset()
                self._level_cycles_left = 0
                if self.heading_hold is not None:
                    self.heading_hold.recapture()
        acc = perception.acc_mps2
        if not abs(float(np.linalg.norm(acc)) - GRAVITY_MPS2) < ACC_GATE_MPS2:  # also catches NaN
            acc = np.full(3, math.nan)
        roll_rad, pitch_rad = self._tilt.update(perception.gyro_dps, acc)
        if self._level_cycles_left > 0:
            self._level_cycles_left -= 1
            roll_rad = pitch_rad = 0.0
        left_n = perception.foot_force_n("lf") + perception.foot_force_n("lf1")
        right_n = perception.foot_force_n("rf") + perception.foot_force_n("rf1")
        sensors = self._make_sensors(
            joint_deg=self._joint_deg,
            gyro_dps=_finite_or_zero(perception.gyro_dps),
            acc_mps2=_finite_or_zero(perception.acc_mps2),
            torso_roll_rad=roll_rad,
            torso_pitch_rad=pitch_rad,
            left_force_n=left_n,
            right_force_n=right_n,
        )
        targets_deg = self.engine.step(self._walk_command(float(perception.gyro_dps[2])), sensors)
        if self._engine_servo and self.config.servo_gain is None and not self.config.servo_predict:
            velocities_rps = self.engine.servo(targets_deg, self._joint_deg)
            self.last_velocities_rps = velocities_rps
            return velocities_rps
        servo_options: dict[str, Any] = {}
        if self.config.servo_gain is not None:
            servo_options["gain"] = self.config.servo_gain
        if self.config.servo_predict:
            servo_options["pending_rps"] = self.last_velocities_rps
        velocities_rps = self._servo(targets_deg, self._joint_deg, robot_type=self.config.robot_type,
                                     **servo_options)
        self.last_velocities_rps = velocities_rps
        return velocities_rps

    def act(self, perception: Perception) -> None:
        """Answer one perception: effectors plus ``(syn)``."""
        start = time.perf_counter()
        message = self.compute_action(perception) + SYN
        elapsed = time.perf_counter() - start
        self.stats.cycles += 1
        self.stats.compute_s_total += elapsed
        self.stats.compute_s_max = max(self.stats.compute_s_max, elapsed)
        self._send(message)

    def run(self, max_cycles: int | None = None, on_cycle: Callable[[NaoAgent, Perception], bool] | None = None) -> int:
        """Receive and answer perceptions until ``max_cycles`` or ``on_cycle`` returns False.

        Returns the number of cycles run. Raises
        :class:`~agent_client.connection.ServerDisconnected` when the server goes away.
        """
        cycles = 0
        pacing_context = CollectBetweenCycles() if self.config.gc_between_cycles else contextlib.nullcontext()
        with pacing_context as pacing:
            while max_cycles is None or cycles < max_cycles:
                perception = self.receive()
                if on_cycle is not None and not on_cycle(self, perception):
                    break
                self.act(perception)
                cycles += 1
                if pacing is not None:
                    pacing.collect()  # the answer is out: collect in the slack before the next perception
        return cycles

    def close(self) -> None:
        if self.connection is not None:
            self.connection.close()
            self.connection = None
