"""The monitor / trainer port of the server: scene updates out, trainer commands in.

- Every connected monitor gets a full state (``RSG``) when it connects, on any
  structural change (a robot added, removed or given a team) and on
  ``(reqfullstate)`` (answered at once), then partial updates (``RDS``) every
  2nd cycle. Each monitor has its own diff baseline (server/scene_encoder.py).
- A monitor that has not taken the previous message yet (bytes still queued)
  skips updates until it has: a slow monitor never stalls the simulation nor
  piles up memory, and because its baseline is its own, it misses nothing once
  it reads again. A dead one is dropped by the server loop.
- Trainer commands (server/trainer_commands.py) from any monitor are applied at once, to
  whichever world the addressed robot lives in; ``ball`` commands go to every
  world (``--world per-agent`` gives each robot its own ball).

What the monitor shows with ``--world per-agent``: every robot (each posed in
its own world, drawn together on one field), the ball of the oldest robot's world
and the shared game state.
"""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Callable
from typing import Any

import numpy as np

from nao import field as fld
from nao.model import BEAM_TORSO_HEIGHT_M
from server import bounds
from server.effectors import Problem
from server.game_log import GameLog, GameLogError
from server.game_state import TEAM_YAW_OFFSET_DEG
from server.scene_encoder import MonitorClientView, MonitorGameState, MonitorRobot, MonitorSnapshot
from server.trainer_commands import (
    TRAINER_COMMAND_NAMES,
    AgentCommand,
    BallCommand,
    DropBallCommand,
    GetAckCommand,
    KickOffCommand,
    KillCommand,
    KillSimCommand,
    LogCutCommand,
    PlayerRef,
    PlayModeCommand,
    ReposCommand,
    ReqFullStateCommand,
    ResetRobotCommand,
    ScoreCommand,
    SelectCommand,
    TimeCommand,
    TrainerCommand,
    TrainerCommandError,
    parse_trainer_command,
)
from simwire import encode_frame, format_sexp
from simwire.text import clip

log = logging.getLogger("server.monitor")

#: Players are kept this far from a dropped ball, m (SimSpark's FreeKickDistance).
DROP_BALL_CLEAR_M = fld.FREE_KICK_DISTANCE_M


class MonitorPort:
    """Monitor views and trainer command handling for one :class:`server.app.SimServer`.

    ``server`` provides ``agents`` (id -> AgentSession), ``monitors`` (id -> MonitorSession),
    ``game`` (GameState), ``_shared_world`` (the shared World or None) and ``request_stop()``;
    ``send(conn, frame)`` queues an encoded frame for a connection; ``drop_agent(a, reason)``
    disconnects an agent (its robot goes with it).
    """

    def __init__(self, server: Any, send: Callable[[Any, bytes], None], drop_agent: Callable[[Any, str], None],
                 seed: int = 0) -> None:
        self.server = server
        self._send = send
        self._drop_agent = drop_agent
        self._views: dict[int, MonitorClientView] = {}
        #: Agent id of the selected player (``select``), if any.
        self.selected: int | None = None
        #: Agent id -> battery value set by ``(agent ... (battery B))`` (no perceptor reports it).
        self.battery: dict[int, float] = {}
        self._rng = random.Random(seed)
        #: Halves in which the first kick-off has been taken (``kickOff None`` tosses a coin after it).
        self._kicked_off_halves: set[int] = set()
        #: The game log (``--game-log``), written with every monitor cycle; None: off.
        self.game_log: GameLog | None = None
        #: Cut the game log at every ``gfReset`` (``--game-log-per-episode``).
        self.cut_log_per_episode = False

    # -- monitor output ----------------------------------------------------------------------------

    def connected(self, m: Any) -> None:
        """A monitor connected: it gets a full state right away."""
        self._views[m.id] = MonitorClientView()
        self._send_to(m, self.snapshot())

    def disconnected(self, m: Any) -> None:
        self._views.pop(m.id, None)

    def robot_removed(self, agent_id: int) -> None:
        """Forget what the trainer set for a robot that is gone (selection, battery)."""
        if self.selected == agent_id:
            self.selected = None
        self.battery.pop(agent_id, None)

    def send_updates(self) -> None:
        """One monitor cycle: the next message to every monitor that has taken the previous one, and the game log."""
        monitors = [m for m in self.server.monitors.values() if not m.closed]
        logging_on = self.game_log is not None and self.game_log.active
        if not monitors and not logging_on:
            return
        snap = self.snapshot()
        if logging_on:
            assert self.game_log is not None
            self.game_log.write(snap)
        for m in monitors:
            if m.outbuf:
                continue  # still sending the last one: skip, never stall or pile up
            self._send_to(m, snap)

    def _send_to(self, m: Any, snap: MonitorSnapshot) -> None:
        view = self._views.get(m.id)
        if view is None:
            view = self._views[m.id] = MonitorClientView()
        # Names that reach a monitor passed the text rule (ASCII); "replace" keeps a slip from crashing.
        self._send(m, encode_frame(view.message(snap).encode("ascii", errors="replace")))

    def snapshot(self) -> MonitorSnapshot:
        """The current scene: game state, ball and every robot's body poses."""
        game = self.server.game
        left, right = game.teams.get("left"), game.teams.get("right")
        state = MonitorGameState(game.game_time_s, left.name if left else None, right.name if right else None,
                                 game.half, game.score_left, game.score_right, game.play_mode)
        robots = []
        ball_world = None
        for a in sorted(self._agents_with_robot(), key=lambda x: x.id):
            robot, uniform = a.robot, a.uniform
            if ball_world is None:
                ball_world = robot.world
            pos, quat = _body_poses(robot.world, robot.robot_id, robot.model)
            side, unum = (uniform.side, uniform.unum) if uniform is not None else ("none", 0)
            robots.append(MonitorRobot(a.id, robot.robot_type, side, unum, pos, quat, a.id == self.selected))
        if ball_world is None:
            ball_world = getattr(self.server, "_shared_world", None)
        ball = ball_world.ball_state()[0] if ball_world is not None else fld.BALL_START_POS_M
        return MonitorSnapshot(state, tuple(float(c) for c in ball), tuple(robots))

    def _agents_with_robot(self) -> list[Any]:
        return [a for a in self.server.agents.values() if a.robot is not None and not a.closed]

    # -- trainer commands --------------------------------------------------------------------------

    def handle_command(self, m: Any, expr: Any) -> None:
        """Parse and apply one trainer command S-expression from monitor ``m``; problems are reported."""
        try:
            cmd = parse_trainer_command(expr)
            self.apply(m, cmd)
        except (TrainerCommandError, KeyError, ValueError) as exc:
            text = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
            name = expr[0] if isinstance(expr, list) and expr and isinstance(expr[0], str) else "?"
            # One log budget per known command; every unknown name shares one (a client picks names).
            key = f"trainer:{name}" if name in TRAINER_COMMAND_NAMES else "trainer:unknown"
            m.report(Problem(key, f"trainer command {clip(format_sexp(expr), 120)} ignored: {clip(str(text), 200)}"))

    def apply(self, m: Any, cmd: TrainerCommand) -> None:
        """Carry out one parsed command (raises ValueError/KeyError with a reason)."""
        game = self.server.game
        if isinstance(cmd, AgentCommand):
            self._agent(cmd)
        elif isinstance(cmd, BallCommand):
            for world in self._all_worlds():
                vel = cmd.vel_mps
                if cmd.pos_m is not None and vel is None:
                    vel = tuple(world.ball_state()[1])  # pos alone keeps the ball's velocity, as in SimSpark
                world.set_ball(cmd.pos_m, vel)
        elif isinstance(cmd, PlayModeCommand):
            game.set_play_mode(cmd.play_mode)
        elif isinstance(cmd, KickOffCommand):
            self._kick_off(cmd.side)
        elif isinstance(cmd, DropBallCommand):
            self._drop_ball()
        elif isinstance(cmd, SelectCommand):
            self._select(cmd)
        elif isinstance(cmd, KillCommand):
            a = self._player_or_selected(cmd.player)
            self._drop_agent(a, "killed by a trainer (kill)")
        elif isinstance(cmd, ReposCommand):
            self._repos(self._player_or_selected(cmd.player))
        elif isinstance(cmd, TimeCommand):
            game.set_game_time(cmd.game_time_s)
        elif isinstance(cmd, ScoreCommand):
            game.set_score(cmd.left, cmd.right)
        elif isinstance(cmd, ReqFullStateCommand):
            view = self._views.setdefault(m.id, MonitorClientView())
            view.request_full_state()
            self._send_to(m, self.snapshot())
        elif isinstance(cmd, KillSimCommand):
            log.info("killsim from %s", m.label())
            self.server.request_stop()
        elif isinstance(cmd, ResetRobotCommand):
            robot = self._player(cmd.player).robot
            joints: dict[str, float] = {}
            for name, deg in cmd.joint_deg.items():
                try:
                    joint = robot.model.joint(name)
                except KeyError:
                    raise ValueError(f"unknown joint {clip(name, 20)!r} for robot type {robot.robot_type}") from None
                joints[joint.perceptor] = bounds.joint_deg(deg, f"joint {joint.perceptor}", joint.min_deg,
                                                           joint.max_deg)
            robot.world.reset_robot(robot.robot_id, cmd.pos_m, cmd.model_yaw_deg, joints,
                                    pitch_deg=cmd.pitch_deg, roll_deg=cmd.roll_deg)
            if self.cut_log_per_episode and self.game_log is not None and self.game_log.active:
                try:
                    self.game_log.cut()  # a new episode, a new file
                except GameLogError:
                    pass  # logged by the game log, which has stopped; the reset stands
        elif isinstance(cmd, LogCutCommand):
            if self.game_log is None:
                raise ValueError("no game log: the server runs without --game-log")
            try:
                path = self.game_log.cut(cmd.keep, cmd.discard)
            except GameLogError as exc:
                raise ValueError(str(exc)) from None
            log.info("game log cut by %s: now writing %s", m.label(), path.name)
        elif isinstance(cmd, GetAckCommand):
            pass
        else:  # pragma: no cover - the parser only makes the types above
            raise ValueError(f"unsupported command {cmd!r}")

    def _player(self, ref: PlayerRef) -> Any:
        """The agent with a robot wearing ``ref``'s uniform (raises ValueError when there is none)."""
        for a in self._agents_with_robot():
            if a.uniform is not None and a.uniform.unum == ref.unum and a.uniform.side == ref.side:
                return a
        raise ValueError(f"no player {ref.unum} on team {ref.side.capitalize()}")

    def _player_or_selected(self, ref: PlayerRef | None) -> Any:
        if ref is not None:
            return self._player(ref)
        a = self.server.agents.get(self.selected) if self.selected is not None else None
        if a is None or a.robot is None:
            raise ValueError("no player given and none selected")
        return a

    def _agent(self, cmd: AgentCommand) -> None:
        if cmd.player is None:
            self._clear_selected()
            return
        a = self._player(cmd.player)
        robot = a.robot
        if cmd.pos_m is not None:
            robot.world.translate(robot.robot_id, cmd.pos_m)
        if cmd.move is not None:
            x, y, z, yaw = cmd.move
            robot.world.teleport(robot.robot_id, (x, y, z), yaw)
        for value in (cmd.battery, cmd.temperature):  # UP: temperature sets the battery too
            if value is not None:
                self.battery[a.id] = value

    def _clear_selected(self) -> None:
        """SimSpark's ClearSelectedPlayers: the selected player goes 2.5 m toward its own goal."""
        if self.selected is None:
            return
        a = self.server.agents.get(self.selected)
        if a is None or a.robot is None:
            return
        robot = a.robot
        pos, _ = robot.world.torso_pose(robot.robot_id)
        toward_own_goal = 1.0 if _side(a) == "right" else -1.0
        x = float(pos[0]) + toward_own_goal * fld.FREE_KICK_MOVE_DIST_M
        y = float(pos[1])
        if abs(x) > fld.HALF_LENGTH_M:  # near its goal line: sideways instead, toward the centre line
            x = float(pos[0])
            y -= math.copysign(fld.FREE_KICK_MOVE_DIST_M, y if y != 0 else 1.0)
        robot.world.translate(robot.robot_id, (x, y, float(pos[2])))

    def _select(self, cmd: SelectCommand) -> None:
        if cmd.clear:
            self.selected = None
        elif cmd.player is not None:
            self.selected = self._player(cmd.player).id
        else:
            players = sorted((a for a in self._agents_with_robot() if a.uniform is not None),
                             key=lambda a: (a.uniform.side != "left", a.uniform.unum))
            if not players:
                self.selected = None
                return
            ids = [a.id for a in players]
            nxt = 0 if self.selected not in ids else (ids.index(self.selected) + 1) % len(ids)
            self.selected = ids[nxt]

    def _repos(self, a: Any) -> None:
        """Move the player off the pitch on its own half, beyond the -y touch line, facing the opponent goal."""
        side, unum = (a.uniform.side, a.uniform.unum) if a.uniform is not None else ("left", 0)
        x_team = -(1.0 + 1.2 * unum)
        y_team = -(fld.HALF_WIDTH_M + 0.6)
        x, y = (x_team, y_team) if side == "left" else (-x_team, -y_team)
        a.robot.world.teleport(a.robot.robot_id, (x, y, BEAM_TORSO_HEIGHT_M), TEAM_YAW_OFFSET_DEG.get(side, 0.0))

    def _kick_off(self, side: str) -> None:
        game = self.server.game
        if side == "none":
            if game.half not in self._kicked_off_halves:
                side = "left" if game.half == 1 else "right"
            else:
                side = self._rng.choice(("left", "right"))
        self._kicked_off_halves.add(game.half)
        game.set_play_mode("KickOff_Left" if side == "left" else "KickOff_Right")

    def _drop_ball(self) -> None:
        """SimSpark's DropBall: the ball stays (moved out of a penalty area), players cleared to 2 m, PlayOn."""
        for world in self._all_worlds():
            pos, _ = world.ball_state()
            x, y = _out_of_penalty_area(float(pos[0]), float(pos[1]))
            world.set_ball((x, y, fld.BALL_RADIUS_M), (0.0, 0.0, 0.0))
        for a in self._agents_with_robot():
            robot = a.robot
            ball, _ = robot.world.ball_state()
            torso, _ = robot.world.torso_pose(robot.robot_id)
            d = np.asarray(torso[:2], dtype=float) - np.asarray(ball[:2], dtype=float)
            dist = float(np.hypot(*d))
            if dist < DROP_BALL_CLEAR_M:
                direction = d / dist if dist > 1e-9 else np.array([-1.0 if _side(a) != "right" else 1.0, 0.0])
                target = np.asarray(ball[:2], dtype=float) + direction * DROP_BALL_CLEAR_M
                robot.world.translate(robot.robot_id, (float(target[0]), float(target[1]), float(torso[2])))
        self.server.game.set_play_mode("PlayOn")

    def _all_worlds(self) -> list[Any]:
        worlds: list[Any] = []
        shared = getattr(self.server, "_shared_world", None)
        if shared is not None:
            worlds.append(shared)
        for a in self._agents_with_robot():
            if all(a.robot.world is not w for w in worlds):
                worlds.append(a.robot.world)
        return worlds


def _side(a: Any) -> str:
    """The agent's team side, ``"none"`` before init."""
    return a.uniform.side if a.uniform is not None else "none"


def _out_of_penalty_area(x_m: float, y_m: float) -> tuple[float, float]:
    """A ball inside a penalty area moves to the nearest point of the area's border on the field side."""
    area = fld.in_penalty_area(x_m, y_m)
    if area is None:
        return x_m, y_m
    front_x = -fld.PENALTY_X_M if area == "left" else fld.PENALTY_X_M
    to_front = abs(x_m - front_x)
    to_side = fld.PENALTY_HALF_WIDTH_M - abs(y_m)
    if to_front <= to_side:
        return front_x, y_m
    return x_m, math.copysign(fld.PENALTY_HALF_WIDTH_M, y_m if y_m != 0 else 1.0)


def _body_poses(world: Any, robot_id: int, model: Any) -> tuple[np.ndarray, np.ndarray]:
    """World poses of every body in ``model.bodies`` order: positions ``(n, 3)``, quaternions ``(n, 4)``."""
    batch = getattr(world, "body_poses", None)
    if batch is not None:
        pos, quat = batch(robot_id)
        return np.asarray(pos, dtype=float), np.asarray(quat, dtype=float)
    poses = [world.body_pose(robot_id, b.name) for b in model.bodies]
    return np.array([p for p, _ in poses], dtype=float), np.array([q for _, q in poses], dtype=float)
