"""The basic automatic rules (server/referee.py): goals, goal pause, kick-off to PlayOn."""

from __future__ import annotations

import random

import numpy as np
import pytest

from server.game_state import GameState
from server.referee import DROP_BALL_S, GOAL_PAUSE_S, BasicReferee, goal_scored_by

pytestmark = pytest.mark.fast

DT = 0.02


class BallWorld:
    def __init__(self) -> None:
        self.ball = np.array([0.0, 0.0, 0.042])

    def ball_state(self):
        return self.ball.copy(), np.zeros(3)

    def set_ball(self, pos_m=None, vel_mps=None) -> None:
        if pos_m is not None:
            self.ball = np.asarray(pos_m, dtype=float)


def test_goal_geometry() -> None:
    assert goal_scored_by((15.05, 0.0, 0.042)) == "left"
    assert goal_scored_by((-15.05, 1.0, 0.3)) == "right"
    assert goal_scored_by((15.03, 0.0, 0.042)) is None  # not yet over the line by the radius
    assert goal_scored_by((15.5, 1.2, 0.042)) is None  # beside the post
    assert goal_scored_by((15.5, 0.0, 0.85)) is None  # over the bar


def test_goal_pause_then_kick_off_then_play_on() -> None:
    game, world, ref = GameState(random.Random(0)), BallWorld(), BasicReferee()
    game.set_play_mode("PlayOn")
    ref.update(game, world, DT)
    world.ball = np.array([15.2, 0.3, 0.042])
    ref.update(game, world, DT)
    assert (game.play_mode, game.score_left, game.score_right) == ("Goal_Left", 1, 0)
    for _ in range(int(GOAL_PAUSE_S / DT) - 2):
        ref.update(game, world, DT)
    assert game.play_mode == "Goal_Left"  # still pausing, and no second goal counted
    for _ in range(3):
        ref.update(game, world, DT)
    assert game.play_mode == "KickOff_Right" and game.score_left == 1
    assert np.allclose(world.ball, [0.0, 0.0, 0.042])
    ref.update(game, world, DT)
    assert game.play_mode == "KickOff_Right"
    world.ball = np.array([0.1, 0.0, 0.042])  # kicked
    ref.update(game, world, DT)
    assert game.play_mode == "PlayOn"


def test_no_goals_outside_play() -> None:
    game, world, ref = GameState(random.Random(0)), BallWorld(), BasicReferee()
    world.ball = np.array([-15.3, 0.0, 0.042])
    for _ in range(5):
        ref.update(game, world, DT)
    assert game.play_mode == "BeforeKickOff" and game.score_right == 0


def test_a_kick_off_nobody_takes_is_dropped_after_rule_drop_ball_time() -> None:
    game, world, ref = GameState(random.Random(0)), BallWorld(), BasicReferee()
    game.set_play_mode("KickOff_Left")
    for _ in range(int(DROP_BALL_S / DT) - 2):
        ref.update(game, world, DT)
    assert game.play_mode == "KickOff_Left"  # still waiting for the kick
    for _ in range(4):
        ref.update(game, world, DT)
    assert game.play_mode == "PlayOn" and np.allclose(world.ball, [0.0, 0.0, 0.042])
