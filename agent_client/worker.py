"""An agent worker: one robot driven by a trainer over the control protocol.

``python -m agent_client --control tcp://127.0.0.1:PORT`` (``PORT`` 0 picks a free
one) serves the paper's Table 1 calls on a pyzmq REP socket (see protocol.md,
"Control protocol"). The worker knows robots, not tasks: it resets, applies joint
offsets on top of a base pose for a number of 20 ms cycles, and returns the raw
state. Rewards are computed by the trainer (:mod:`gym_bridge`) from that state and
from ``GetReward``'s raw ingredients.

Methods (params -> result; the results are typed in :mod:`control_protocol.types`, the one
home of their keys, units and shapes):

``Connect {host?, port?, robot_type?, team?}``
    Connect to the simulation server and do the handshake (again if connected).
    -> :class:`~control_protocol.types.ConnectInfo`.
``Reset {beam?: [x_m, y_m, rot_deg], walk_params?: {name: value}, base?: "walk"|"bias",
command?: [vx, vy, turn], action_joints?: [names], settle_cycles?: int, reset_mode?: str}``
    A clean start: the robot put back at ``beam`` (team frame) with all joints at 0 and
    zero velocities, the walk engine rebuilt with ``walk_params`` (over the worker's
    parameter set for this robot type, its type overrides applied first) and reset, then
    ``settle_cycles`` cycles standing (base pose, no offsets).
    -> :class:`~control_protocol.types.WorkerState`.
``Step {cycles?: int = 1, offsets_deg?: (k,) for action_joints, command?: [vx, vy, turn],
walk_params?: {name: value}, stop_below_torso_z_m?: float}``
    Targets = base (the walk engine's output for ``command``, or the fixed bias pose)
    + offsets; servoed for ``cycles`` cycles (stops early once the ground-truth torso
    is lower than ``stop_below_torso_z_m``). ``walk_params`` changes the walk's set (over the
    newest one) from the next walk-step boundary on (:meth:`walk_engine.WalkEngine.change_params`).
    -> :class:`~control_protocol.types.StepResult`.
``GetState {}`` -> :class:`~control_protocol.types.WorkerState` (the last one, no cycle run).
``GetReward {}`` -> :class:`~control_protocol.types.RewardIngredients` since the last Reset.
``Close {exit?: bool}``
    Disconnect from the server; with ``exit`` the worker process ends after replying.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import signal
import socket
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from agent_client.agent import CYCLE_S, AgentConfig, HandshakeError, NaoAgent
from agent_client.connection import AgentConnectionError, ServerDisconnected
from agent_client.control import ControlEndpoint, SimError
from agent_client.effectors import SYN, validate_team_name
from agent_client.perception import Perception
from control_protocol.schema import DEFAULT_ACTION_JOINTS, READY_PREFIX, ErrorKind, RequestError
from control_protocol.types import ConnectInfo, RewardIngredients, StepResult, WorkerState
from nao.model import BEAM_TORSO_HEIGHT_M, nao_model
from nao.spatial import beam_model_yaw_offset_deg
from simwire import encode_frame
from simwire.framing import FrameDecoder, FrameTooLarge
from walk_engine import SensorInput, WalkCommand, WalkEngine, WalkParams, load_params
from walk_engine.params import PARAM_SPECS

log = logging.getLogger("agent_client.worker")

RESET_MODES = ("auto", "trainer", "reconnect")
BASES = ("walk", "bias")
#: Default beam for Reset: UT's walk-forward start (-12, 0) facing the opponent goal.
DEFAULT_BEAM = (-12.0, 0.0, 0.0)
DEFAULT_SETTLE_CYCLES = 50
#: Most cycles one Step (or one Reset's settling) may run.
MAX_STEP_CYCLES = 5000
#: Seconds to wait for the server's answer to a trainer (monitor port) reset.
TRAINER_REPLY_TIMEOUT_S = 2.0
#: After a trainer reset the torso must be this close (x, y) to the requested spot, m.
RESET_CHECK_XY_M = 0.3

_PARAM_NAMES = frozenset(s.name for s in PARAM_SPECS) | {"swing_profile"}


def _bad(message: str) -> RequestError:
    return RequestError(ErrorKind.BAD_PARAMS, message)


def _finite_float(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _bad(f"{what} must be a finite number, got {value!r}")
    return float(value)


def _int(value: Any, what: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise _bad(f"{what} must be an integer in {lo}..{hi}, got {value!r}")
    return value


def _triple(value: Any, what: str) -> tuple[float, float, float]:
    seq = value.tolist() if isinstance(value, np.ndarray) else value
    if not isinstance(seq, (list, tuple)) or len(seq) != 3:
        raise _bad(f"{what} must be 3 numbers, got {value!r}")
    return tuple(_finite_float(v, what) for v in seq)  # type: ignore[return-value]


def _command(value: Any) -> WalkCommand:
    vx, vy, turn = _triple(value, "command")
    try:
        return WalkCommand(vx, vy, turn)
    except ValueError as exc:
        raise _bad(str(exc)) from None


def _walk_params(value: Any, over: WalkParams) -> WalkParams:
    """A request's ``walk_params`` map applied over the set ``over``; bad names or values: BAD_PARAMS."""
    if not isinstance(value, dict):
        raise _bad("walk_params must be a map name -> value")
    unknown = set(value) - _PARAM_NAMES
    if unknown:
        raise _bad(f"unknown walk parameters {sorted(map(str, unknown))}")
    try:
        changes = {k: (float(v) if k != "swing_profile" and isinstance(v, (int, float))
                       and not isinstance(v, bool) else v) for k, v in value.items()}
        return over.replace(**changes)
    except (TypeError, ValueError) as exc:
        raise _bad(f"walk_params: {exc}") from None


def _check_keys(params: dict[str, Any], allowed: set[str], method: str) -> None:
    unknown = set(params) - allowed
    if unknown:
        raise _bad(f"{method}: unknown params {sorted(map(str, unknown))}; allowed: {sorted(allowed)}")


class ActionEngine:
    """The walk engine with the trainer's action on top: targets = base + offsets (deg).

    Plugs into :class:`~agent_client.agent.NaoAgent` as its ``engine``. ``base``
    ``"walk"``: the walk engine's targets for the command; ``"bias"``: the fixed
    stand (semi-sitting) pose of the engine's parameters, the same every cycle.
    """

    def __init__(self, robot_type: int, params: WalkParams | None = None) -> None:
        self.robot_type = robot_type
        self.base = "walk"
        self.offsets_deg: dict[str, float] = {}
        self.last_targets_deg: dict[str, float] = {}
        self.set_params(params or WalkParams())

    def set_params(self, params: WalkParams) -> None:
        self.params = params
        self.engine = WalkEngine(self.robot_type, params)
        # The bias pose: the stand targets of a fresh engine for level, zero sensors.
        probe = WalkEngine(self.robot_type, params)
        zeros = dict.fromkeys(nao_model(self.robot_type).joint_names, 0.0)
        self.bias_deg = dict(probe.step(WalkCommand(), SensorInput(joint_deg=zeros)))

    def reset(self) -> None:
        self.engine.reset()

    def servo(self, targets_deg: Mapping[str, float], measured_deg: Mapping[str, float]) -> dict[str, float]:
        """Joint velocities, rad/s, with the parameter set's servo (WalkEngine.servo)."""
        return self.engine.servo(targets_deg, measured_deg)

    def step(self, command: WalkCommand, sensors: SensorInput) -> dict[str, float]:
        walk_targets = self.engine.step(command, sensors)  # keeps the phase clock running in both bases
        targets = dict(walk_targets if self.base == "walk" else self.bias_deg)
        for name, offset in self.offsets_deg.items():
            targets[name] = targets.get(name, 0.0) + offset
        self.last_targets_deg = targets
        return targets


@dataclass
class WorkerSettings:
    """What a worker process is told on its command line."""

    agent: AgentConfig
    #: The server's monitor (trainer) port for ``gfReset``; None: resets reconnect.
    monitor_port: int | None = None
    reset_mode: str = "auto"

    def __post_init__(self) -> None:
        if self.reset_mode not in RESET_MODES:
            raise ValueError(f"reset_mode must be one of {RESET_MODES}, got {self.reset_mode!r}")


class RobotWorker:
    """The state behind the control endpoint: one NaoAgent, its ActionEngine, episode bookkeeping."""

    def __init__(self, settings: WorkerSettings) -> None:
        self.settings = settings
        self.agent: NaoAgent | None = None
        self.engine: ActionEngine | None = None
        self._config = dataclasses.replace(settings.agent, skip_stale_perceptions=False)
        self._perception: Perception | None = None  # the newest one, not answered yet
        self._prev_perception: Perception | None = None
        self._trainer_ok: bool | None = None  # None: not tried yet
        self._monitor: socket.socket | None = None
        self._monitor_decoder = FrameDecoder()
        self._action_joints: tuple[str, ...] = DEFAULT_ACTION_JOINTS
        self._command = WalkCommand()
        self._cycle = 0
        self._torso_start = np.full(3, math.nan)
        self._min_torso_z = math.inf
        self.exit_requested = False
        self._base_params: WalkParams = WalkParams()

    # -- dispatch ------------------------------------------------------------------------------

    def handle(self, method: str, params: dict[str, Any]) -> Any:
        try:
            if method == "Ping":
                return {"connected": self.agent is not None}
            if method == "Connect":
                return self.connect(params)
            if method == "Close":
                return self.close(params)
            if self.agent is None:
                raise RequestError(ErrorKind.NOT_CONNECTED, f"{method} needs a robot: call Connect first")
            if method == "Reset":
                return self.reset(params)
            if method == "Step":
                return self.step(params)
            if method == "GetState":
                _check_keys(params, set(), "GetState")
                return self.state()
            if method == "GetReward":
                _check_keys(params, set(), "GetReward")
                return self.reward_ingredients()
        except (ServerDisconnected, AgentConnectionError, HandshakeError) as exc:
            self._drop_agent()
            raise SimError(f"{type(exc).__name__}: {exc}") from None
        raise RequestError(ErrorKind.BAD_METHOD, f"unknown method {method!r}")  # pragma: no cover

    # -- Connect / Close -----------------------------------------------------------------------

    def connect(self, params: dict[str, Any]) -> ConnectInfo:
        _check_keys(params, {"host", "port", "robot_type", "team"}, "Connect")
        changes: dict[str, Any] = {}
        if "host" in params:
            if not isinstance(params["host"], str) or not params["host"]:
                raise _bad(f"host must be a non-empty string, got {params['host']!r}")
            changes["host"] = params["host"]
        if "port" in params:
            changes["port"] = _int(params["port"], "port", 1, 65535)
        if "robot_type" in params:
            changes["robot_type"] = _int(params["robot_type"], "robot_type", 0, 4)
        if "team" in params:
            try:
                changes["team"] = validate_team_name(params["team"]) if isinstance(params["team"], str) else None
            except ValueError as exc:
                raise _bad(str(exc)) from None
            if changes["team"] is None:
                raise _bad("team must be a string")
        self._drop_agent()
        config = dataclasses.replace(self._config, **changes)
        base_params = load_params(config.params_path) if config.params_path else load_params()
        old_engine, self.engine = self.engine, ActionEngine(config.robot_type, base_params)
        try:
            self._start_agent(config)
        except BaseException:
            # A failed Connect changes nothing: the next Connect {} uses the settings that worked before.
            self._drop_agent()
            self.engine = old_engine
            raise
        self._config, self._base_params = config, base_params
        model = nao_model(self._config.robot_type)
        agent = self.agent
        assert agent is not None and agent.unum is not None and agent.side is not None  # set by the handshake
        return {
            "robot_type": self._config.robot_type, "unum": agent.unum, "side": agent.side,
            "joint_names": list(model.joint_names), "frp_names": list(model.frp_bodies), "cycle_s": CYCLE_S,
            "reset_modes": ["trainer", "reconnect"] if self.settings.monitor_port else ["reconnect"],
        }

    def _start_agent(self, config: AgentConfig) -> None:
        """Connect, handshake (beam included) and receive the first perception to answer."""
        assert self.engine is not None
        agent = NaoAgent(config, engine=self.engine, make_command=WalkCommand)  # the engine's own servo
        self.agent = agent
        agent.connect()
        agent.handshake()
        self._prev_perception = None
        self._perception = agent.receive(skip_stale=False)

    def _drop_agent(self) -> None:
        if self.agent is not None:
            self.agent.close()
        self.agent = None
        self._perception = self._prev_perception = None
        if self._monitor is not None:
            self._monitor.close()
            self._monitor = None

    def close(self, params: dict[str, Any]) -> dict[str, Any]:
        _check_keys(params, {"exit"}, "Close")
        was_connected = self.agent is not None
        self._drop_agent()
        if params.get("exit", False):
            self.exit_requested = True
        return {"was_connected": was_connected}

    # -- Reset ---------------------------------------------------------------------------------

    def reset(self, params: dict[str, Any]) -> WorkerState:
        _check_keys(params, {"beam", "walk_params", "base", "command", "action_joints", "settle_cycles",
                             "reset_mode"}, "Reset")
        assert self.engine is not None and self.agent is not None
        beam = _triple(params.get("beam", DEFAULT_BEAM), "beam")
        base = params.get("base", "walk")
        if base not in BASES:
            raise _bad(f"base must be one of {BASES}, got {base!r}")
        command = _command(params.get("command", (0.0, 0.0, 0.0)))
        settle = _int(params.get("settle_cycles", DEFAULT_SETTLE_CYCLES), "settle_cycles", 0, MAX_STEP_CYCLES)
        joints = params.get("action_joints", list(DEFAULT_ACTION_JOINTS))
        model = nao_model(self._config.robot_type)
        if not isinstance(joints, list) or not all(isinstance(j, str) for j in joints):
            raise _bad("action_joints must be a list of joint names")
        try:
            joints = [model.joint(j).perceptor for j in joints]
        except KeyError as exc:
            raise _bad(f"unknown joint {exc.args[0]!r} for robot type {model.robot_type}") from None
        if len(set(joints)) != len(joints):
            raise _bad(f"action_joints must not repeat a joint: {joints}")
        # Resolved for this robot type first, so the given values win over the set's type overrides.
        wp = _walk_params(params.get("walk_params", {}), self._base_params.for_type(model.robot_type))
        mode = params.get("reset_mode", self.settings.reset_mode)
        if mode not in RESET_MODES:
            raise _bad(f"reset_mode must be one of {RESET_MODES}, got {mode!r}")

        self.engine.set_params(wp)
        self.engine.base = base
        self.engine.offsets_deg = {}
        self._action_joints = tuple(joints)
        self._command = WalkCommand()
        self._put_back(beam, mode)
        for _ in range(settle):
            self._cycle_once()
        self._command = command
        self._cycle = 0
        gt = self._perception.ground_truth if self._perception else None
        self._torso_start = (np.array(gt.torso_pos_m, float) if gt is not None and gt.torso_pos_m is not None
                             else np.full(3, math.nan))
        self._min_torso_z = float(self._torso_start[2]) if np.isfinite(self._torso_start[2]) else math.inf
        return self.state()

    def _put_back(self, beam: tuple[float, float, float], mode: str) -> None:
        """Robot at ``beam`` with joints 0 and no motion: a trainer gfReset, or a fresh connection."""
        assert self.agent is not None and self.engine is not None
        use_trainer = mode == "trainer" or (mode == "auto" and self.settings.monitor_port is not None
                                            and self._trainer_ok is not False)
        if use_trainer:
            if self.settings.monitor_port is None:
                raise _bad("reset_mode 'trainer' needs the worker started with --monitor-port")
            if self._trainer_reset(beam):
                self._trainer_ok = True
                return
            if mode == "trainer":
                raise SimError("the server did not carry out the gfReset trainer command")
            log.warning("trainer reset unavailable on this server: resets reconnect from now on")
            self._trainer_ok = False
        self._drop_agent()
        self._start_agent(dataclasses.replace(self._config, beam=beam))

    def _trainer_reset(self, beam: tuple[float, float, float]) -> bool:
        """gfReset over the monitor port; True when the robot is verified to be at the spot."""
        agent = self.agent
        assert agent is not None and self.engine is not None
        x, y, rot = beam
        left = agent.side != "right"
        field_x, field_y = (x, y) if left else (-x, -y)
        yaw = rot + beam_model_yaw_offset_deg("left" if left else "right")
        team = "Left" if left else "Right"
        try:
            if self._monitor is None:
                self._monitor = socket.create_connection((self._config.host, self.settings.monitor_port),
                                                         timeout=TRAINER_REPLY_TIMEOUT_S)
                self._monitor_decoder = FrameDecoder()
            self._read_monitor(block=False)  # updates that piled up are not the answer
            cmd = (f"(gfReset (unum {agent.unum}) (team {team}) (pos {field_x:.4f} {field_y:.4f} "
                   f"{BEAM_TORSO_HEIGHT_M:.4f}) (yaw {yaw:.4f}))(reqfullstate)")
            self._monitor.sendall(encode_frame(cmd))
            # (reqfullstate) is answered at once with a full state (RSG), after the gfReset before it ran.
            deadline = time.monotonic() + TRAINER_REPLY_TIMEOUT_S
            while not any(b"(RSG " in frame for frame in self._read_monitor(block=True)):
                if time.monotonic() > deadline:
                    raise TimeoutError("no full state after (reqfullstate)")
        except (OSError, FrameTooLarge) as exc:
            log.warning("trainer reset failed: %s", exc)
            if self._monitor is not None:
                self._monitor.close()
                self._monitor = None
            return False
        # Two perceptions built before the reset was seen are still due (the one the server is
        # sending now and the one it built last): answer them with (syn) alone, so the motors keep
        # the zero command of the reset, then start from the first post-reset perception with a
        # fresh agent (tilt filter, joint memory, walk engine) on the same connection.
        assert agent.connection is not None
        perception = self._perception
        for _ in range(2):
            agent.connection.send(SYN)
            perception = agent.receive(skip_stale=False)
        assert perception is not None
        fresh = NaoAgent(self._config, engine=self.engine, make_command=WalkCommand)
        fresh.connection, fresh.unum, fresh.side = agent.connection, agent.unum, agent.side
        agent.connection = None
        self.agent = fresh
        fresh.observe(perception)
        fresh.after_teleport()  # as after a beam (NaoAgent.beam)
        self.engine.reset()
        self._prev_perception, self._perception = None, perception
        gt = perception.ground_truth
        if gt is None or gt.torso_pos_m is None:
            return True  # nothing to verify with; trust the server
        return bool(np.hypot(gt.torso_pos_m[0] - field_x, gt.torso_pos_m[1] - field_y) < RESET_CHECK_XY_M)

    def _read_monitor(self, block: bool) -> list[bytes]:
        """Complete monitor frames available now (``block``: wait up to the reply timeout for data)."""
        mon = self._monitor
        assert mon is not None
        frames: list[bytes] = []
        mon.settimeout(TRAINER_REPLY_TIMEOUT_S if block else 0.0)
        try:
            while True:
                data = mon.recv(1 << 16)
                if not data:
                    raise ConnectionError("the server closed the monitor connection")
                frames += self._monitor_decoder.feed(data)
                if block:
                    break
        except (BlockingIOError, InterruptedError):
            pass
        return frames

    # -- Step ----------------------------------------------------------------------------------

    def step(self, params: dict[str, Any]) -> StepResult:
        _check_keys(params, {"cycles", "offsets_deg", "command", "walk_params", "stop_below_torso_z_m"}, "Step")
        assert self.engine is not None
        cycles = _int(params.get("cycles", 1), "cycles", 1, MAX_STEP_CYCLES)
        next_params = (_walk_params(params["walk_params"], self.engine.engine.next_params)
                       if "walk_params" in params else None)
        offsets_deg = self.engine.offsets_deg
        if "offsets_deg" in params:
            try:
                offsets = np.asarray(params["offsets_deg"])
            except (ValueError, TypeError) as exc:  # ragged or odd nesting: the trainer's mistake
                raise _bad(f"offsets_deg must be {len(self._action_joints)} numbers: {exc}") from None
            if offsets.shape != (len(self._action_joints),) or offsets.dtype.kind not in "fiu":
                raise _bad(f"offsets_deg must be {len(self._action_joints)} numbers (for {list(self._action_joints)}), "
                           f"got shape {offsets.shape} dtype {offsets.dtype}")
            if not np.isfinite(offsets).all():
                raise _bad("offsets_deg must be finite")
            offsets_deg = dict(zip(self._action_joints, offsets.astype(float).tolist()))
        command = _command(params["command"]) if "command" in params else self._command
        stop_z = params.get("stop_below_torso_z_m")
        if stop_z is not None:
            stop_z = _finite_float(stop_z, "stop_below_torso_z_m")
        # Every param checked: a refused Step changes nothing.
        self.engine.offsets_deg, self._command = offsets_deg, command
        if next_params is not None:
            self.engine.engine.change_params(next_params)
        run = 0
        for _ in range(cycles):
            self._cycle_once()
            run += 1
            gt = self._perception.ground_truth if self._perception else None
            if (stop_z is not None and gt is not None and gt.torso_pos_m is not None
                    and gt.torso_pos_m[2] < stop_z):
                break
        return {**self.state(), "cycles_run": run}

    def _cycle_once(self) -> None:
        """Answer the pending perception with this cycle's action and wait for the next one."""
        agent = self.agent
        assert agent is not None and self._perception is not None
        agent.command = self._command
        agent.act(self._perception)
        self._prev_perception = self._perception
        self._perception = agent.receive(skip_stale=False)
        self._cycle += 1
        gt = self._perception.ground_truth
        if gt is not None and gt.torso_pos_m is not None and math.isfinite(gt.torso_pos_m[2]):
            self._min_torso_z = min(self._min_torso_z, float(gt.torso_pos_m[2]))

    # -- state ---------------------------------------------------------------------------------

    def state(self) -> WorkerState:
        """The raw state of the newest perception."""
        assert self._perception is not None and self.engine is not None
        p, prev = self._perception, self._prev_perception
        model = nao_model(self._config.robot_type)
        names = model.joint_names
        q = p.joint_array_deg(names)
        q_prev = prev.joint_array_deg(names) if prev is not None else q
        frp_names = list(model.frp_bodies)
        centers = np.full((len(frp_names), 3), 0.0)
        forces = np.zeros((len(frp_names), 3))
        contact = np.zeros(len(frp_names), dtype=bool)
        for k, name in enumerate(frp_names):
            fp = p.foot_pressure.get(name)
            if fp is not None:
                centers[k], forces[k], contact[k] = fp.center_m, fp.force_n, True
        nan3 = np.full(3, math.nan)
        gt = p.ground_truth
        gt_prev = prev.ground_truth if prev is not None else None

        def gt_field(g: Any, attr: str, size: int = 3) -> np.ndarray:
            value = getattr(g, attr) if g is not None else None
            return np.array(value, float) if value is not None else np.full(size, math.nan)

        def foot_vel(attr: str) -> np.ndarray:
            if gt_prev is None:
                return np.zeros(3) if gt is not None else nan3
            return (gt_field(gt, attr) - gt_field(gt_prev, attr)) / CYCLE_S

        targets = self.engine.last_targets_deg
        return {
            "time_s": float(p.time_s) if p.time_s is not None else math.nan,
            "cycle": self._cycle,
            "joint_deg": q,
            "joint_vel_dps": (q - q_prev) / CYCLE_S,
            "targets_deg": np.array([targets.get(n, math.nan) for n in names]),
            "gyro_dps": np.array(p.gyro_dps, float),
            "acc_mps2": np.array(p.acc_mps2, float),
            "frp_center_m": centers,
            "frp_force_n": forces,
            "frp_contact": contact,
            "has_ground_truth": gt is not None,
            "torso_pos_m": gt_field(gt, "torso_pos_m"),
            "torso_quat_xyzw": gt_field(gt, "torso_quat_xyzw", 4),
            "torso_vel_mps": gt_field(gt, "torso_vel_mps"),
            "com_m": gt_field(gt, "com_m"),
            "left_foot_m": gt_field(gt, "left_foot_m"),
            "right_foot_m": gt_field(gt, "right_foot_m"),
            "left_foot_vel_mps": foot_vel("left_foot_m"),
            "right_foot_vel_mps": foot_vel("right_foot_m"),
            "phase": float(self.engine.engine.phase),
            "phase_vector": np.array(self.engine.engine.phase_vector, float),
            "support_foot": str(self.engine.engine.support_foot),
            "walking": bool(self.engine.engine.walking),
            "perception_errors": list(p.errors[:5]),
        }

    def reward_ingredients(self) -> RewardIngredients:
        """Raw facts a task's reward is built from, since the last Reset."""
        assert self._perception is not None
        gt = self._perception.ground_truth
        now = np.array(gt.torso_pos_m, float) if gt is not None and gt.torso_pos_m is not None \
            else np.full(3, math.nan)
        return {
            "cycles": self._cycle,
            "torso_start_m": self._torso_start,
            "torso_now_m": now,
            "progress_m": now - self._torso_start,
            "min_torso_z_m": self._min_torso_z if math.isfinite(self._min_torso_z) else math.nan,
        }

    def shutdown(self) -> None:
        self._drop_agent()


def run_worker(config: AgentConfig, control_address: str, *, monitor_port: int | None = None,
               reset_mode: str = "auto", connect_now: bool = False) -> int:
    """Serve the control endpoint until ``Close {exit: true}`` or SIGTERM/SIGINT. Returns an exit code.

    Prints ``gaitforge worker control listening: tcp://HOST:PORT`` on stdout once bound.
    """
    worker = RobotWorker(WorkerSettings(config, monitor_port=monitor_port, reset_mode=reset_mode))
    try:
        endpoint = ControlEndpoint(control_address, worker.handle)
    except OSError as exc:
        log.error("%s", exc)
        return 3
    stop = {"flag": False}

    def on_signal(_signum: int, _frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    print(f"{READY_PREFIX} {endpoint.address}", flush=True)
    log.info("control endpoint %s (server %s:%d)", endpoint.address, config.host, config.port)
    try:
        if connect_now:
            worker.connect({})
        endpoint.serve(lambda: stop["flag"] or worker.exit_requested)
    finally:
        worker.shutdown()
        endpoint.close(linger_ms=1000)  # let zmq deliver the last reply (Close {exit})
    log.info("worker stopped after %d requests", endpoint.requests_served)
    return 0


__all__ = ["ActionEngine", "RobotWorker", "WorkerSettings", "run_worker"]
