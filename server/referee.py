"""The few automatic soccer rules gaitforge runs after each step (no full referee).

- **Goal** (PlayOn or a kick-off): the ball centre is past a goal line by its radius
  (``|x| > 15 + r``) inside the goal mouth (``|y| < 1.05``, ``z < 0.8``). The ball in
  the right goal is ``Goal_Left`` (the left team scored) and the score goes up.
- **After a goal**, ``RuleGoalPauseTime`` (3 s) later: the ball goes back to the
  centre spot, stopped, and the team that conceded kicks off (``KickOff_Right`` after
  ``Goal_Left``).
- **Kick-off to PlayOn**: in ``KickOff_Left``/``KickOff_Right``, as soon as the ball
  has moved more than 2 cm from where it was when the kick-off began (SimSpark
  switches on the first touch). A kick-off nobody takes within ``RuleDropBallTime``
  (15 s) becomes PlayOn with the ball where it lies, as SimSpark drops the ball.

Out of scope (see protocol.md): fouls, kick-ins, corner and goal kicks, offside,
pass mode, the no-direct-goal-from-kick-off rule, holding the ball in
BeforeKickOff and moving players out of the way. Play modes for all of those
can still be set by a trainer.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from nao import field as fld

#: SimSpark's RuleGoalPauseTime, s.
GOAL_PAUSE_S = 3.0
#: How far the ball must move to end a kick-off, m (stands in for SimSpark's first-touch test).
KICK_OFF_MOVE_M = 0.02
#: SimSpark's RuleDropBallTime: a kick-off not taken this long is dropped (PlayOn), s.
DROP_BALL_S = 15.0
_KICK_OFF_MODES = ("KickOff_Left", "KickOff_Right")


class GameLike(Protocol):
    play_mode: str
    score_left: int
    score_right: int

    def set_play_mode(self, play_mode: str) -> None: ...

    def set_score(self, left: int, right: int) -> None: ...


def goal_scored_by(ball_pos_m: Any) -> str | None:
    """``"left"`` if the ball is in the right goal, ``"right"`` if in the left goal, else None."""
    x, y, z = (float(c) for c in ball_pos_m)
    if abs(y) >= fld.GOAL_WIDTH_M / 2 or z >= fld.GOAL_HEIGHT_M:
        return None
    if x > fld.HALF_LENGTH_M + fld.BALL_RADIUS_M:
        return "left"
    if x < -(fld.HALF_LENGTH_M + fld.BALL_RADIUS_M):
        return "right"
    return None


class BasicReferee:
    """Goals, the goal pause and the end of a kick-off, for one game and one world with a ball."""

    def __init__(self) -> None:
        self._mode: str | None = None
        self._mode_time_s = 0.0
        self._kick_off_ball: np.ndarray | None = None

    def update(self, game: GameLike, world: Any, dt_s: float) -> None:
        """Call once per cycle after the physics step. ``world`` provides ``ball_state``/``set_ball``."""
        if game.play_mode != self._mode:
            self._mode = game.play_mode
            self._mode_time_s = 0.0
            self._kick_off_ball = None
        else:
            self._mode_time_s += dt_s
        mode = game.play_mode
        ball, _ = world.ball_state()
        ball = np.asarray(ball, dtype=float)
        if mode == "PlayOn" or mode in _KICK_OFF_MODES:
            scorer = goal_scored_by(ball)
            if scorer is not None:
                if scorer == "left":
                    game.set_score(game.score_left + 1, game.score_right)
                else:
                    game.set_score(game.score_left, game.score_right + 1)
                game.set_play_mode("Goal_Left" if scorer == "left" else "Goal_Right")
                return
        if mode in _KICK_OFF_MODES:
            if self._kick_off_ball is None:
                self._kick_off_ball = ball.copy()
            elif float(np.linalg.norm(ball - self._kick_off_ball)) > KICK_OFF_MOVE_M:
                game.set_play_mode("PlayOn")
            elif self._mode_time_s >= DROP_BALL_S:
                # The kick-off taker fell or never came: without this the game waits for ever.
                game.set_play_mode("PlayOn")
        elif mode in ("Goal_Left", "Goal_Right") and self._mode_time_s >= GOAL_PAUSE_S:
            world.set_ball(fld.BALL_START_POS_M, (0.0, 0.0, 0.0))
            game.set_play_mode("KickOff_Right" if mode == "Goal_Left" else "KickOff_Left")
