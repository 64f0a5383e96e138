"""viewer.scene reads what server/scene_encoder.py writes, and viewer.looks sizes robot parts like the physics."""

from __future__ import annotations

import bz2
import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from nao.model import nao_model
from nao.spatial import rot_z, yaw_quat_xyzw
from server.scene_encoder import MonitorClientView, MonitorGameState, MonitorRobot, MonitorSnapshot
from viewer.looks import look_for
from viewer.scene import SceneError, SceneState, iter_game_log

pytestmark = pytest.mark.fast


def _robot(key: int, robot_type: int, side: str, unum: int, torso_xy: tuple[float, float],
           yaw_rad: float) -> MonitorRobot:
    """A robot in its build pose, turned by ``yaw_rad`` and moved to ``torso_xy`` at 0.4 m."""
    model = nao_model(robot_type)
    rel = np.array([b.pos_m for b in model.bodies])
    pos = rel @ rot_z(yaw_rad).T + np.array([torso_xy[0], torso_xy[1], 0.4])
    quat = np.tile(yaw_quat_xyzw(math.degrees(yaw_rad)), (len(model.bodies), 1))
    return MonitorRobot(key, robot_type, side, unum, pos, quat)


def _snapshot(robots: tuple[MonitorRobot, ...], t: float = 1.5, ball=(1.0, -2.0, 0.042)) -> MonitorSnapshot:
    game = MonitorGameState(t, "Blue", "Red", 1, 2, 1, "PlayOn")
    return MonitorSnapshot(game, ball, robots)


def test_full_state_gives_robots_teams_ball_and_game() -> None:
    view = MonitorClientView()
    robots = (_robot(1, 0, "left", 3, (-2.0, 1.0), 0.5), _robot(2, 4, "right", 7, (3.0, -1.0), math.pi))
    scene = SceneState()
    scene.apply(view.message(_snapshot(robots)))
    assert scene.has_scene and scene.structure_version == 1
    g = scene.game
    assert (g.time_s, g.play_mode, g.team_left, g.team_right, g.score_left, g.score_right) == \
        (1.5, "PlayOn", "Blue", "Red", 2, 1)
    assert g.constants["FieldLength"] == 30 and g.constants["GoalWidth"] == pytest.approx(2.1)
    views = scene.robots()
    assert [(r.side, r.unum, r.robot_type) for r in views] == [("left", 3, 0), ("right", 7, 4)]
    assert views[0].torso_pos_m == pytest.approx((-2.0, 1.0, 0.4))
    # A Nao faces its body's +y: a body turned by 0.5 rad faces 0.5 rad + 90 degrees.
    assert views[0].torso_yaw_deg == pytest.approx(math.degrees(0.5) + 90.0)
    assert views[1].torso_yaw_deg == pytest.approx(-90.0)
    assert scene.ball_pos_m == pytest.approx((1.0, -2.0, 0.042))
    # Every robot body is one visible drawable (the hidden selection marker is not).
    for r, robot in zip(views, robots):
        assert len(r.drawables) == len(nao_model(robot.robot_type).bodies)
        assert all(scene.drawables()[i].robot == r.index for i in r.drawables)


def test_partial_updates_move_the_robot_and_keep_the_structure() -> None:
    view = MonitorClientView()
    scene = SceneState()
    scene.apply(view.message(_snapshot((_robot(1, 0, "left", 1, (0.0, 0.0), 0.0),))))
    moved = view.message(_snapshot((_robot(1, 0, "left", 1, (0.5, 0.2), 0.3),), t=2.0))
    assert "(RDS 0 1)" in moved
    scene.apply(moved)
    r = scene.robots()[0]
    assert r.torso_pos_m == pytest.approx((0.5, 0.2, 0.4), abs=1e-4)
    assert r.torso_yaw_deg == pytest.approx(math.degrees(0.3) + 90.0, abs=0.01)
    assert scene.game.time_s == 2.0 and scene.game.team_left == "Blue"  # header values persist
    assert scene.structure_version == 1


def test_a_partial_update_first_or_a_malformed_message_is_a_scene_error() -> None:
    view = MonitorClientView()
    snap = _snapshot((_robot(1, 0, "left", 1, (0.0, 0.0), 0.0),))
    view.message(snap)
    partial = view.message(snap)
    with pytest.raises(SceneError, match="before any full state"):
        SceneState().apply(partial)
    scene = SceneState()
    scene.apply(view.message(_snapshot(())))  # a scene without robots
    with pytest.raises(SceneError, match="full state is needed"):
        scene.apply(partial)  # a partial of a bigger scene
    for bad in ("((time 1)(RSG 0 1)", "((time x))(RSG 0 1)()", "((time 1))(RSG 0 1)((nd TRF (SLT 1 2)))"):
        with pytest.raises(SceneError):
            SceneState().apply(bad)
    assert scene.robots() == []  # the failed partial changed nothing


def test_looks_have_the_physics_sizes_in_the_world_frame() -> None:
    for robot_type in (0, 3, 4):
        scene = SceneState()
        scene.apply(MonitorClientView().message(_snapshot((_robot(1, robot_type, "right", 2, (0, 0), 0.0),))))
        robot = scene.robots()[0]
        model = nao_model(robot_type)
        assert robot.robot_type == robot_type
        for body, i in zip(model.bodies, robot.drawables):
            d = scene.drawables()[i]
            look = look_for(d, robot.robot_type)
            assert look is not None, d.load
            rot = (d.world @ look.offset)[:3, :3]
            extent = np.abs(rot) @ np.array(look.size_m)
            if body.shape == "box" and body.name not in ("rtoe", "ltoe"):
                assert extent == pytest.approx(body.size_m, abs=1e-6), body.name
                if body.name in ("torso", "rthigh"):
                    assert look.rgba[0] > 0.8 > look.rgba[2]  # team red
            elif body.shape == "sphere":
                assert look.shape == "sphere" and look.size_m[0] == pytest.approx(body.size_m[0])
            elif body.shape == "capsule":
                assert look.shape == "capsule" and look.size_m[2] == pytest.approx(body.size_m[1])
    ball = next(d for d in scene.drawables() if d.load == "models/soccerball.obj")
    assert look_for(ball) is not None
    field_meshes = [d for d in scene.drawables() if d.robot is None and d is not ball]
    assert field_meshes and all(look_for(d) is None for d in field_meshes)


@pytest.mark.parametrize("suffix,opener", [(".log", open), (".log.gz", gzip.open), (".log.bz2", bz2.open)])
def test_iter_game_log_reads_plain_and_compressed_logs(tmp_path: Path, suffix: str, opener) -> None:
    view = MonitorClientView()
    lines = [view.message(_snapshot((_robot(1, 0, "left", 1, (0.1 * k, 0.0), 0.0),), t=0.04 * k))
             for k in range(5)]
    path = tmp_path / f"game{suffix}"
    with opener(path, "wt") as f:
        f.write("\n".join(lines) + "\n\n")
    got = list(iter_game_log(path))
    assert got == lines
    scene = SceneState()
    for message in got:
        scene.apply(message)
    assert scene.robots()[0].torso_pos_m[0] == pytest.approx(0.4, abs=1e-3)


def test_reads_a_real_rcssserver3d_stream() -> None:
    """A full state and a later partial update captured from the reference rcssserver3d (one type-1 robot)."""
    scene = SceneState()
    for message in iter_game_log(Path(__file__).resolve().parents[1] / "data" / "rcssserver3d_monitor_1robot.log"):
        scene.apply(message)
    (robot,) = scene.robots()
    assert (robot.side, robot.unum, robot.robot_type) == ("left", 1, 1)
    assert robot.torso_pos_m[0] == pytest.approx(-14.2, abs=0.05) and 0.3 < robot.torso_pos_m[2] < 0.5
    assert robot.torso_yaw_deg == pytest.approx(0.0, abs=1.0)  # spawned facing the opponent goal
    assert scene.game.team_left == "A" and scene.game.play_mode == "BeforeKickOff"
    looks = [look_for(scene.drawables()[i], robot.robot_type) for i in robot.drawables]
    assert all(look is not None for look in looks) and len(looks) == 23


def test_iter_game_log_reads_a_truncated_gzip_log_up_to_the_cut(tmp_path: Path) -> None:
    view = MonitorClientView()
    lines = [view.message(_snapshot((_robot(1, 0, "left", 1, (0.1 * k, 0.0), 0.0),), t=0.04 * k)) for k in range(40)]
    raw = gzip.compress(("\n".join(lines) + "\n").encode())
    path = tmp_path / "killed.log.gz"
    path.write_bytes(raw[: len(raw) * 2 // 3])  # a server killed mid-write
    got = list(iter_game_log(path))
    assert 0 < len(got) < len(lines) and got[:-1] == lines[: len(got) - 1]
