"""Test doubles for the fast tier: an in-process agent worker with a toy robot.

:class:`FakeWorld` has the :class:`~gym_bridge.task.World` surface of
:class:`~control_protocol.ControlClient` (``send`` / ``receive`` / ``call`` / ``close``) and
answers the control methods the way an agent worker does (:mod:`agent_client.worker`,
results as in :mod:`control_protocol.types`) from a deterministic toy world: no server, no
worker process, no socket. Params and results go through the real msgpack codec, so what
cannot travel fails here too. It is no physics: the robot slides along its heading while the
walk engine walks, and leans (then falls) when the joint offsets or the walk parameters are
far from home. Enough to test env, task, reward and vector-env logic in milliseconds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from control_protocol import ControlError, RemoteError, WorkerDied
from control_protocol.codec import decode, encode
from control_protocol.schema import DEFAULT_ACTION_JOINTS
from control_protocol.types import ConnectInfo, RewardIngredients, StepResult, WorkerState
from nao.model import CYCLE_S, nao_model
from walk_engine import load_params
from walk_engine.params import PARAM_SPECS

#: Standing torso height, m (the real Nao's is about 0.35 m).
STAND_Z_M = 0.35
#: Forward speed at walk command vx = 1 with the default step size, m/s.
WALK_SPEED_MPS = 0.25
#: Gait period of the toy walk engine, s.
GAIT_PERIOD_S = 0.5
#: Mean |offset| over the action joints above which the robot starts to lean, deg.
OFFSET_TOLERANCE_DEG = 5.0
#: Distance of walk parameters from the default set (fraction of their bounds) above which it leans.
PARAM_TOLERANCE = 0.25
_SPEC_BOUNDS = {s.name: (s.lo, s.hi) for s in PARAM_SPECS}


def _quat_xyzw(yaw_rad: float, lean_rad: float) -> np.ndarray:
    """Torso orientation: model yaw about z, then a forward lean about the robot's x (right) axis."""
    cy, sy = math.cos(yaw_rad / 2), math.sin(yaw_rad / 2)
    cl, sl = math.cos(-lean_rad / 2), math.sin(-lean_rad / 2)
    # q_yaw (0, 0, sy, cy) times q_lean (sl, 0, 0, cl)
    return np.array([cy * sl, sy * sl, sy * cl, cy * cl])


class FakeWorld:
    """One toy robot behind the control calls (see the module docstring).

    ``side``/``unum``: what Connect reports. ``ground_truth=False``: the ground truth fields
    are NaN, as from a server without ``--ground-truth``. :meth:`kill` makes every later
    call raise :class:`~control_protocol.WorkerDied`, as a dead worker process does.
    ``calls`` logs every ``(method, params)`` received.
    """

    def __init__(self, name: str = "fake", *, side: str = "left", unum: int = 1, ground_truth: bool = True) -> None:
        self.name = name
        self.timeout_s = 30.0
        self.side = side
        self.unum = unum
        self.ground_truth = ground_truth
        self.calls: list[tuple[str, dict[str, Any]]] = []
        self.closed = False
        self._pending: tuple[str, dict[str, Any]] | None = None
        self._dead = False
        self._connected = False
        self._time_s = 0.0  # the server clock runs on across resets
        self._default_params = load_params()
        self._set_robot(0)
        self._put_back((-12.0, 0.0, 0.0))

    # -- the World surface -----------------------------------------------------------------------

    def send(self, method: str, params: dict[str, Any] | None = None) -> None:
        if self._pending is not None:
            raise ControlError(f"{self.name}: {self._pending[0]} is still awaiting its reply; receive() first")
        self._pending = (method, decode(encode(params or {})))

    def receive(self, timeout_s: float | None = None) -> Any:
        if self._pending is None:
            raise ControlError(f"{self.name}: nothing sent, nothing to receive")
        method, params = self._pending
        self._pending = None
        if self._dead:
            raise WorkerDied(f"{method}: the worker process behind {self.name} has exited")
        self.calls.append((method, params))
        return decode(encode(self._answer(method, params)))

    def call(self, method: str, params: dict[str, Any] | None = None, timeout_s: float | None = None) -> Any:
        self.send(method, params)
        return self.receive(timeout_s)

    def close(self) -> None:
        self.closed = True
        self._pending = None

    def kill(self) -> None:
        """From now on every call fails as if the worker process had exited."""
        self._dead = True

    # -- the methods -----------------------------------------------------------------------------

    def _answer(self, method: str, params: dict[str, Any]) -> Any:
        if method == "Ping":
            return {"connected": self._connected}
        if method == "Connect":
            return self._connect(params)
        if method == "Close":
            was, self._connected = self._connected, False
            return {"was_connected": was}
        if method not in ("Reset", "Step", "GetState", "GetReward"):
            raise RemoteError("bad_method", f"unknown method {method!r}", method, self.name)
        if not self._connected:
            raise RemoteError("not_connected", f"{method} needs a robot: call Connect first", method, self.name)
        if method == "Reset":
            return self._reset(params)
        if method == "Step":
            return self._step(params)
        self._check_keys(method, params, set())
        return self._state() if method == "GetState" else self._reward_ingredients()

    def _check_keys(self, method: str, params: dict[str, Any], allowed: set[str]) -> None:
        unknown = set(params) - allowed
        if unknown:
            raise RemoteError("bad_params", f"{method}: unknown params {sorted(unknown)}", method, self.name)

    def _connect(self, params: dict[str, Any]) -> ConnectInfo:
        self._check_keys("Connect", params, {"host", "port", "robot_type", "team"})
        self._set_robot(int(params.get("robot_type", self.robot_type)))
        self._connected = True
        return {"robot_type": self.robot_type, "unum": self.unum, "side": self.side,
                "joint_names": list(self.model.joint_names), "frp_names": list(self.model.frp_bodies),
                "cycle_s": CYCLE_S, "reset_modes": ["trainer", "reconnect"]}

    def _reset(self, params: dict[str, Any]) -> WorkerState:
        self._check_keys("Reset", params, {"beam", "walk_params", "base", "command", "action_joints", "settle_cycles",
                                           "reset_mode"})
        joints = [self.model.joint(j).perceptor for j in params.get("action_joints", DEFAULT_ACTION_JOINTS)]
        self._action_index = [self.model.joint_names.index(j) for j in joints]
        self._base = params.get("base", "walk")
        self._walk_params = dict(params.get("walk_params", {}))
        self._put_back(tuple(params.get("beam", (-12.0, 0.0, 0.0))))
        for _ in range(int(params.get("settle_cycles", 50))):
            self._cycle_once()
        self._command = tuple(params.get("command", (0.0, 0.0, 0.0)))
        self._cycle = 0
        self._torso_start = self._pos.copy()
        self._min_z = self._pos[2]
        return self._state()

    def _step(self, params: dict[str, Any]) -> StepResult:
        self._check_keys("Step", params, {"cycles", "offsets_deg", "command", "walk_params", "stop_below_torso_z_m"})
        if "walk_params" in params:  # at once: the toy walk has no steps to finish
            self._walk_params.update(params["walk_params"])
        if "offsets_deg" in params:
            offsets = np.asarray(params["offsets_deg"], float)
            if offsets.shape != (len(self._action_index),):
                raise RemoteError("bad_params", f"offsets_deg must be {len(self._action_index)} numbers",
                                  "Step", self.name)
            self._offsets = offsets
        if "command" in params:
            self._command = tuple(params["command"])
        stop_z = params.get("stop_below_torso_z_m")
        run = 0
        for _ in range(int(params.get("cycles", 1))):
            self._cycle_once()
            run += 1
            if stop_z is not None and self._pos[2] < stop_z:
                break
        return {**self._state(), "cycles_run": run}

    # -- the toy robot ---------------------------------------------------------------------------

    def _set_robot(self, robot_type: int) -> None:
        self.robot_type = robot_type
        self.model = nao_model(robot_type)
        self._action_index = [self.model.joint_names.index(self.model.joint(j).perceptor)
                              for j in DEFAULT_ACTION_JOINTS]
        self._base = "walk"
        self._walk_params: dict[str, Any] = {}

    def _put_back(self, beam: tuple[float, ...]) -> None:
        x, y, rot_deg = (float(v) for v in beam)
        left = self.side != "right"
        self._pos = np.array([x if left else -x, y if left else -y, STAND_Z_M])
        self._heading = math.radians(rot_deg) + (0.0 if left else math.pi)
        self._lean_deg = 0.0
        self._joints = np.zeros(len(self.model.joint_names))
        self._offsets = np.zeros(len(self._action_index))
        self._command: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._engine_t_s = 0.0
        self._cycle = 0
        self._torso_start = self._pos.copy()
        self._min_z = self._pos[2]
        self._prev: tuple[np.ndarray, np.ndarray, np.ndarray, float] | None = None

    @property
    def _walking(self) -> bool:
        return self._base == "walk" and any(abs(c) > 0 for c in self._command)

    def _param_distance(self) -> float:
        """Largest distance of a given walk parameter from the default set, as a fraction of its bounds."""
        far = 0.0
        for name, value in self._walk_params.items():
            if name in _SPEC_BOUNDS:
                lo, hi = _SPEC_BOUNDS[name]
                far = max(far, abs(float(value) - float(getattr(self._default_params, name))) / (hi - lo))
        return far

    def _cycle_once(self) -> None:
        self._prev = (self._joints.copy(), self._pos.copy(), self._feet(), self._lean_deg)
        self._time_s += CYCLE_S
        self._cycle += 1
        targets = np.zeros_like(self._joints)
        targets[self._action_index] = self._offsets
        self._joints += 0.5 * (targets - self._joints)
        push_deg = 0.5 * max(0.0, float(np.mean(np.abs(self._offsets))) - OFFSET_TOLERANCE_DEG)
        if self._walking:
            self._engine_t_s += CYCLE_S
            push_deg += 20.0 * max(0.0, self._param_distance() - PARAM_TOLERANCE)
            step_x = float(self._walk_params.get("max_step_size_x", self._default_params.max_step_size_x))
            speed = WALK_SPEED_MPS * float(self._command[0]) * step_x / self._default_params.max_step_size_x
            if self._lean_deg < 45.0:
                self._pos[:2] += speed * CYCLE_S * np.array([math.cos(self._heading), math.sin(self._heading)])
        if self._lean_deg > 45.0:
            push_deg = max(push_deg, 3.0)  # past the point of no return
        self._lean_deg = min(90.0, self._lean_deg + push_deg) if push_deg > 0 else 0.9 * self._lean_deg
        self._pos[2] = STAND_Z_M * math.cos(math.radians(self._lean_deg))
        self._min_z = min(self._min_z, self._pos[2])

    def _phase(self) -> float:
        return (self._engine_t_s / GAIT_PERIOD_S) % 1.0

    def _feet(self) -> np.ndarray:
        """(2, 3) left and right foot centres, m: 5.5 cm either side, the swing foot lifted up to 2 cm."""
        side = np.array([-math.sin(self._heading), math.cos(self._heading), 0.0])
        lift = 0.02 * math.sin(2.0 * math.pi * self._phase()) if self._walking else 0.0
        ground = self.model.body("lfoot").size_m[2] / 2.0
        left = self._pos * [1, 1, 0] + 0.055 * side + [0, 0, ground + max(0.0, lift)]
        right = self._pos * [1, 1, 0] - 0.055 * side + [0, 0, ground + max(0.0, -lift)]
        return np.stack([left, right])

    def _state(self) -> WorkerState:
        names = self.model.joint_names
        frp_names = list(self.model.frp_bodies)
        prev_joints, prev_pos, prev_feet, prev_lean = self._prev or (self._joints, self._pos, self._feet(),
                                                                     self._lean_deg)
        feet = self._feet()
        weight_n = self.model.total_mass_kg * 9.81
        lifted = feet[:, 2] > feet[:, 2].min() + 1e-9
        forces, centers = np.zeros((len(frp_names), 3)), np.zeros((len(frp_names), 3))
        contact = np.zeros(len(frp_names), dtype=bool)
        for k, name in enumerate(frp_names):
            foot = 0 if name.startswith("l") else 1
            if name in ("lf", "rf") and not lifted[foot]:
                contact[k] = True
                forces[k, 2] = weight_n / (2 - int(lifted.any()))
        lean = math.radians(self._lean_deg)

        def truth(value: np.ndarray) -> np.ndarray:
            return np.asarray(value, float) if self.ground_truth else np.full(np.shape(value), math.nan)

        phase = self._phase()
        targets = np.zeros(len(names))
        targets[self._action_index] = self._offsets
        return {
            "time_s": self._time_s,
            "cycle": self._cycle,
            "joint_deg": self._joints.copy(),
            "joint_vel_dps": (self._joints - prev_joints) / CYCLE_S,
            "targets_deg": targets,
            "gyro_dps": np.array([(self._lean_deg - prev_lean) / CYCLE_S, 0.0, 0.0]),
            "acc_mps2": np.array([0.0, 9.81 * math.sin(lean), 9.81 * math.cos(lean)]),
            "frp_center_m": centers,
            "frp_force_n": forces,
            "frp_contact": contact,
            "has_ground_truth": self.ground_truth,
            "torso_pos_m": truth(self._pos.copy()),
            "torso_quat_xyzw": truth(_quat_xyzw(self._heading - math.pi / 2, lean)),
            "torso_vel_mps": truth((self._pos - prev_pos) / CYCLE_S),
            "com_m": truth(self._pos - [0.0, 0.0, 0.08]),
            "left_foot_m": truth(feet[0]),
            "right_foot_m": truth(feet[1]),
            "left_foot_vel_mps": truth((feet[0] - prev_feet[0]) / CYCLE_S),
            "right_foot_vel_mps": truth((feet[1] - prev_feet[1]) / CYCLE_S),
            "phase": phase,
            "phase_vector": np.array([math.sin(2 * math.pi * phase), math.cos(2 * math.pi * phase)]),
            "support_foot": "both" if not lifted.any() else ("right" if lifted[0] else "left"),
            "walking": self._walking,
            "perception_errors": [],
        }

    def _reward_ingredients(self) -> RewardIngredients:
        start, now = self._torso_start, self._pos.copy()
        if not self.ground_truth:
            start, now = np.full(3, math.nan), np.full(3, math.nan)
        return {"cycles": self._cycle, "torso_start_m": start, "torso_now_m": now, "progress_m": now - start,
                "min_torso_z_m": self._min_z if self.ground_truth else math.nan}
