"""The soccer game state: teams, uniform numbers, init placement, beam rules, clock and score.

Follows SimSpark's ``GameStateAspect`` / ``BeamEffector`` (simspark-protocol.md sections 2.3,
2.4, 7.2, 7.3). Positions are field-frame metres (origin at the centre spot, x toward the
right goal), yaws are model yaws in degrees (0 = facing +y, -90 = facing +x). Pure logic:
no sockets, no physics; randomness only from the RNG handed in.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from nao.field import HALF_LENGTH_M, HALF_WIDTH_M
from nao.model import BEAM_TORSO_HEIGHT_M
from nao.spatial import beam_model_yaw_offset_deg

#: Play-mode strings in SimSpark's index order (soccertypes.h).
PLAY_MODES: tuple[str, ...] = (
    "BeforeKickOff", "KickOff_Left", "KickOff_Right", "PlayOn", "KickIn_Left", "KickIn_Right",
    "corner_kick_left", "corner_kick_right", "goal_kick_left", "goal_kick_right", "offside_left",
    "offside_right", "GameOver", "Goal_Left", "Goal_Right", "free_kick_left", "free_kick_right",
    "direct_free_kick_left", "direct_free_kick_right", "pass_left", "pass_right",
)
#: Play modes in which (beam) works.
BEAM_PLAY_MODES = frozenset({"BeforeKickOff", "Goal_Left", "Goal_Right"})
#: Play modes in which the game clock stands still.
CLOCK_STOPPED_PLAY_MODES = frozenset({"BeforeKickOff", "GameOver"})

SIDES = ("left", "right")
MAX_PLAYERS_PER_TEAM = 11
RULE_HALF_TIME_S = 300.0
#: Distance between init positions along a column, m (3 * AgentRadius).
INIT_SPACING_Y_M = 3 * BEAM_TORSO_HEIGHT_M
#: Distance between init columns, m (2 * AgentRadius).
INIT_COLUMN_STEP_X_M = 2 * BEAM_TORSO_HEIGHT_M
BEAM_NOISE_XY_M = 0.05
BEAM_NOISE_ANGLE_DEG = 10.0
#: Model yaw added to a beam's rot, and the init yaw: both teams face the opponent goal.
TEAM_YAW_OFFSET_DEG = {side: beam_model_yaw_offset_deg(side) for side in ("left", "right")}
#: SimSpark's robot-type rules per team (naosoccersim.rb).
MAX_ROBOT_TYPE_COUNT = 7
MAX_SUM_TWO_ROBOT_TYPES = 9
MIN_ROBOT_TYPES_COUNT = 3


class InitRejected(ValueError):
    """An init request that SimSpark would refuse; the message says why."""


class BeamRejected(ValueError):
    """A beam that is not carried out; the message says why."""


@dataclass(frozen=True)
class Uniform:
    """A granted team membership and where the robot is placed."""

    side: str
    team_name: str
    unum: int
    torso_pos_m: tuple[float, float, float]
    model_yaw_deg: float


@dataclass
class Team:
    name: str
    side: str
    #: unum -> robot type of every player.
    players: dict[int, int] = field(default_factory=dict)
    #: Next init position (team frame column cursor), field frame x, y in metres.
    next_init_xy_m: tuple[float, float] = (0.0, 0.0)


class GameState:
    """Teams, play mode, game time and score of one server."""

    def __init__(self, rng: random.Random, *, beam_noise: bool = True, robot_type_limits: bool = True,
                 start_any_field_position: bool = False, decimals: int = 2) -> None:
        self._rng = rng
        #: Decimals of the GS game time (server setting ``decimals``).
        self.decimals = decimals
        self.beam_noise = beam_noise
        self.robot_type_limits = robot_type_limits
        self.start_any_field_position = start_any_field_position
        self.teams: dict[str, Team] = {}  # side -> team
        self.play_mode = "BeforeKickOff"
        self.game_time_s = 0.0
        self.half = 1
        self.score_left = 0
        self.score_right = 0
        self._gs_tail: str | None = None

    # -- teams ---------------------------------------------------------------------------------

    def team_side(self, team_name: str) -> str | None:
        for side, team in self.teams.items():
            if team.name == team_name:
                return side
        return None

    def request_uniform(self, team_name: str | None, unum: int, robot_type: int) -> Uniform:
        """Grant ``unum`` (0 = next free) in team ``team_name``; raise InitRejected otherwise."""
        if not team_name:
            raise InitRejected("init without (teamname NAME)")
        if not 0 <= unum <= MAX_PLAYERS_PER_TEAM:
            raise InitRejected(f"invalid unum {unum} (1..{MAX_PLAYERS_PER_TEAM}, 0 = next free)")
        side = self.team_side(team_name)
        if side is None:
            free = [s for s in SIDES if s not in self.teams]
            if not free:
                names = ", ".join(f"{t.name} ({s})" for s, t in self.teams.items())
                raise InitRejected(f"invalid teamname {team_name!r}: both sides are taken by {names}")
            side = free[0]
            team = Team(team_name, side, next_init_xy_m=self._first_init_xy(side))
        else:
            team = self.teams[side]
        if len(team.players) >= MAX_PLAYERS_PER_TEAM:
            raise InitRejected(f"team {team_name!r} already has {MAX_PLAYERS_PER_TEAM} players")
        if unum == 0:
            unum = next((n for n in range(1, MAX_PLAYERS_PER_TEAM + 1) if n not in team.players), 0)
            if unum == 0:
                raise InitRejected(f"team {team_name!r} has no free uniform number")
        elif unum in team.players:
            raise InitRejected(f"uniform number {unum} of team {team_name!r} is already taken")
        if self.robot_type_limits:
            self._check_robot_type(team, robot_type)
        team.players[unum] = robot_type
        self.teams[side] = team
        x, y = self._take_init_xy(team)
        return Uniform(side, team_name, unum, (x, y, BEAM_TORSO_HEIGHT_M), TEAM_YAW_OFFSET_DEG[side])

    def release(self, side: str, unum: int) -> None:
        """Give a uniform back (agent gone); an empty team frees its side."""
        team = self.teams.get(side)
        if team is None:
            return
        team.players.pop(unum, None)
        if not team.players:
            del self.teams[side]

    def _check_robot_type(self, team: Team, robot_type: int) -> None:
        counts: dict[int, int] = {}
        for t in team.players.values():
            counts[t] = counts.get(t, 0) + 1
        if counts.get(robot_type, 0) + 1 > MAX_ROBOT_TYPE_COUNT:
            raise InitRejected(f"team {team.name!r} already has {MAX_ROBOT_TYPE_COUNT} robots of type {robot_type}")
        new_count = counts.get(robot_type, 0) + 1
        for other, n in counts.items():
            if other != robot_type and new_count + n > MAX_SUM_TWO_ROBOT_TYPES:
                raise InitRejected(
                    f"team {team.name!r}: types {robot_type} and {other} would exceed {MAX_SUM_TWO_ROBOT_TYPES} robots")
        if robot_type in counts:
            distinct = len(counts)
            slots_left = MAX_PLAYERS_PER_TEAM - (len(team.players) + 1)
            if slots_left < MIN_ROBOT_TYPES_COUNT - distinct:
                raise InitRejected(
                    f"team {team.name!r} must field at least {MIN_ROBOT_TYPES_COUNT} robot types: "
                    f"another type {robot_type} is refused")

    @staticmethod
    def _first_init_xy(side: str) -> tuple[float, float]:
        x = HALF_LENGTH_M - 2 * BEAM_TORSO_HEIGHT_M  # 14.2
        y = HALF_WIDTH_M - 2 * BEAM_TORSO_HEIGHT_M  # 9.2
        return (-x if side == "left" else x, y)

    @staticmethod
    def _take_init_xy(team: Team) -> tuple[float, float]:
        """Return the team's next init position and advance the cursor (RequestInitPosition)."""
        x, y = team.next_init_xy_m
        nx, ny = x, y - INIT_SPACING_Y_M
        if ny < -HALF_WIDTH_M:
            toward_centre = 1.0 if team.side == "left" else -1.0
            nx, ny = x + toward_centre * INIT_COLUMN_STEP_X_M, HALF_WIDTH_M - 2 * BEAM_TORSO_HEIGHT_M
        team.next_init_xy_m = (nx, ny)
        return (x, y)

    # -- beam ----------------------------------------------------------------------------------

    def beam_target(self, side: str, x_m: float, y_m: float, rot_deg: float) -> tuple[tuple[float, float, float], float]:
        """Where a ``(beam x y rot)`` in ``side``'s team frame puts the torso: (pos_m, model_yaw_deg).

        Raises BeamRejected outside BeforeKickOff/Goal_* or for non-finite values.
        """
        if self.play_mode not in BEAM_PLAY_MODES:
            raise BeamRejected(f"beam ignored in play mode {self.play_mode}")
        if not all(math.isfinite(v) for v in (x_m, y_m, rot_deg)):
            raise BeamRejected(f"beam with a non-finite value ({x_m}, {y_m}, {rot_deg}) dropped")
        if self.beam_noise:
            x_m += BEAM_NOISE_XY_M * self._rng.uniform(-1.0, 1.0)
            y_m += BEAM_NOISE_XY_M * self._rng.uniform(-1.0, 1.0)
            rot_deg += BEAM_NOISE_ANGLE_DEG * self._rng.uniform(-1.0, 1.0)
        if not self.start_any_field_position:
            x_m = min(max(x_m, -HALF_LENGTH_M), 0.0)
            y_m = min(max(y_m, -HALF_WIDTH_M), HALF_WIDTH_M)
        if side == "right":
            x_m, y_m = -x_m, -y_m
        return (x_m, y_m, BEAM_TORSO_HEIGHT_M), rot_deg + TEAM_YAW_OFFSET_DEG[side]

    # -- clock, play mode, score ---------------------------------------------------------------

    def set_play_mode(self, play_mode: str) -> None:
        if play_mode not in PLAY_MODES:
            raise ValueError(f"unknown play mode {play_mode!r}")
        self.play_mode = play_mode
        self._gs_tail = None

    def set_score(self, left: int, right: int) -> None:
        self.score_left, self.score_right = left, right
        self._gs_tail = None

    def set_game_time(self, game_time_s: float) -> None:
        """Trainer ``(time T)``: set the game clock, s (>= 0)."""
        if not (math.isfinite(game_time_s) and game_time_s >= 0):
            raise ValueError(f"game time must be a finite number >= 0, got {game_time_s!r}")
        self.game_time_s = float(game_time_s)
        self._gs_tail = None

    def advance(self, dt_s: float) -> None:
        """One cycle of the game clock (CheckTime: half time at 300 s, game over at 600 s)."""
        if self.play_mode in CLOCK_STOPPED_PLAY_MODES:
            return
        self.game_time_s += dt_s
        self._gs_tail = None
        if self.half == 1 and self.game_time_s >= RULE_HALF_TIME_S:
            self.half = 2
            self.play_mode = "BeforeKickOff"
        elif self.half == 2 and self.game_time_s >= 2 * RULE_HALF_TIME_S:
            self.play_mode = "GameOver"

    def gs_tail(self) -> str:
        """The shared part of every GS perceptor: ``(sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))``."""
        if self._gs_tail is None:
            self._gs_tail = (f"(sl {self.score_left:d}) (sr {self.score_right:d}) "
                             f"(t {self.game_time_s:.{self.decimals}f}) (pm {self.play_mode}))")
        return self._gs_tail
