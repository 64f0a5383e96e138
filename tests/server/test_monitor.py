"""Monitor scene description (server/scene_encoder.py) and trainer commands (server/trainer_commands.py)."""

from __future__ import annotations

import random
from types import SimpleNamespace

import numpy as np
import pytest
from helpers_monitor import MonitorModel

from nao.model import nao_model
from nao.spatial import pose_matrix4, yaw_quat_xyzw
from server.game_state import GameState
from server.monitor_port import MonitorPort
from server.scene_encoder import (
    MonitorClientView,
    MonitorGameState,
    MonitorRobot,
    MonitorSnapshot,
    body_matrices,
    fmt_g,
)
from server.trainer_commands import (
    AgentCommand,
    BallCommand,
    DropBallCommand,
    GetAckCommand,
    KickOffCommand,
    KillCommand,
    KillSimCommand,
    PlayerRef,
    PlayModeCommand,
    ReposCommand,
    ReqFullStateCommand,
    ResetRobotCommand,
    ScoreCommand,
    SelectCommand,
    TimeCommand,
    parse_trainer_commands,
)

pytestmark = pytest.mark.fast


def robot(key: object, torso: tuple[float, float, float], yaw_deg: float = 0.0, robot_type: int = 0,
          side: str = "left", unum: int = 1, selected: bool = False) -> MonitorRobot:
    """A robot in its build pose with the torso at ``torso``, turned by model yaw ``yaw_deg``."""
    model = nao_model(robot_type)
    q = yaw_quat_xyzw(yaw_deg)
    rot = pose_matrix4((0, 0, 0), q)[:3, :3]
    pos = np.array([np.asarray(torso) + rot @ np.asarray(b.pos_m) for b in model.bodies])
    return MonitorRobot(key, robot_type, side, unum, pos, np.tile(q, (len(model.bodies), 1)), selected)


def snapshot(*robots: MonitorRobot, ball: tuple[float, float, float] = (0.0, 0.0, 0.042), time_s: float = 0.0,
             play_mode: str = "BeforeKickOff") -> MonitorSnapshot:
    return MonitorSnapshot(MonitorGameState(time_s, "Alpha", None, 1, 0, 0, play_mode), ball, tuple(robots))


def test_number_format_is_cpp_default() -> None:
    assert [fmt_g(v) for v in (30.0, 0.042, 2.1, 1e-5, 123.4567891, -0.0)] == ["30", "0.042", "2.1", "1e-05",
                                                                               "123.457", "-0"]


def test_body_matrices_match_homogeneous_transform() -> None:
    q = np.array([0.1, -0.3, 0.5, 0.8])
    q /= np.linalg.norm(q)
    m16 = body_matrices(np.array([[1.0, 2.0, 3.0]]), q[None, :])[0]
    assert np.allclose(m16.reshape(4, 4, order="F"), pose_matrix4((1, 2, 3), q))


def test_full_state_header_and_scene_parse() -> None:
    view = MonitorClientView()
    text = view.message(snapshot(robot(("w", 0), (-14.2, 9.2, 0.4), -90.0, unum=9)))
    assert text.startswith("((FieldLength 30)(FieldWidth 20)(FieldHeight 40)(GoalWidth 2.1)")
    assert "(play_modes BeforeKickOff KickOff_Left KickOff_Right PlayOn " in text
    assert "(time 0)(team_left Alpha)(half 1)(score_left 0)(score_right 0)(play_mode 0))(RSG 0 1)(" in text
    mon = MonitorModel()
    mon.feed(text)
    assert mon.full_states == 1
    # Field, goals, ball and every robot mesh with SimSpark's names.
    for mesh in ("models/naosoccerfield.obj", "models/leftgoal.obj", "models/rightgoal.obj", "models/soccerball.obj",
                 "models/naobody0.obj", "models/naohead.obj", "models/rupperarm0.obj", "models/llowerarm.obj",
                 "models/rthigh.obj", "models/lshank0.obj", "models/rfoot.obj", "models/lfoot.obj"):
        assert len(mon.meshes(mesh)) == 1, mesh
    assert mon.body_position("naobody0.obj") == pytest.approx([-14.2, 9.2, 0.4])
    assert mon.body_position("soccerball.obj") == pytest.approx([0.0, 0.0, 0.042])
    head = mon.body_position("naohead.obj")
    assert head == pytest.approx([-14.2, 9.2, 0.4 + 0.155])
    # Team and number materials.
    assert mon.meshes("naobody0.obj")[0].options["resetMaterials"][:2] == ["matNum9", "matLeft"]


def test_partial_updates_follow_a_moving_body_and_skip_small_changes() -> None:
    view, mon = MonitorClientView(), MonitorModel()
    mon.feed(view.message(snapshot(robot("a", (0.0, 0.0, 0.4)), robot("b", (1.0, 1.0, 0.4), side="right"))))
    for k in range(1, 6):
        text = view.message(snapshot(robot("a", (0.1 * k, 0.0, 0.4)), robot("b", (1.0, 1.0, 0.4), side="right"),
                                     time_s=0.04 * k))
        assert "(RDS 0 1)" in text and "FieldLength" not in text
        mon.feed(text)
        assert mon.body_position("naobody0.obj", 0) == pytest.approx([0.1 * k, 0.0, 0.4])
        assert mon.body_position("naobody0.obj", 1) == pytest.approx([1.0, 1.0, 0.4])
    assert mon.header["time"] == ["0.2"]
    # A change below the 0.005 threshold is not resent; the sum of small changes eventually is.
    before = view.message(snapshot(robot("a", (0.5, 0.0, 0.4)), robot("b", (1.0, 1.0, 0.4), side="right")))
    small = view.message(snapshot(robot("a", (0.504, 0.0, 0.4)), robot("b", (1.0, 1.0, 0.4), side="right")))
    assert small == before  # nothing moved enough: identical partial texts
    mon.feed(small)
    assert mon.body_position("naobody0.obj", 0)[0] == pytest.approx(0.5)
    mon.feed(view.message(snapshot(robot("a", (0.508, 0.0, 0.4)), robot("b", (1.0, 1.0, 0.4), side="right"))))
    assert mon.body_position("naobody0.obj", 0)[0] == pytest.approx(0.508)


def test_rotation_is_carried_by_the_transform() -> None:
    view, mon = MonitorClientView(), MonitorModel()
    mon.feed(view.message(snapshot(robot("a", (0.0, 0.0, 0.4), 0.0))))
    mon.feed(view.message(snapshot(robot("a", (0.0, 0.0, 0.4), -90.0))))
    # The right lower arm of a robot facing +x is at torso + (0.14, -0.098, 0.084).
    assert mon.body_position("rlowerarm.obj") == pytest.approx([0.14, -0.098, 0.084 + 0.4])


def test_structure_change_and_request_send_a_full_state() -> None:
    view, mon = MonitorClientView(), MonitorModel()
    mon.feed(view.message(snapshot(robot("a", (0.0, 0.0, 0.4)))))
    mon.feed(view.message(snapshot(robot("a", (0.0, 0.0, 0.4)), robot("b", (2.0, 0.0, 0.4), robot_type=4))))
    assert mon.full_states == 2
    assert len(mon.meshes("naobody4.obj")) == 1
    assert len(mon.meshes("rfoot.obj")) == 3  # type 0 foot, type 4 foot and toe
    mon.feed(view.message(snapshot(robot("a", (0.0, 0.0, 0.4)), robot("b", (2.0, 0.0, 0.4), robot_type=4))))
    assert mon.partial_updates == 1
    view.request_full_state()
    mon.feed(view.message(snapshot(robot("a", (0.0, 0.0, 0.4)), robot("b", (2.0, 0.0, 0.4), robot_type=4))))
    assert mon.full_states == 3
    # A team change (init) is structural too.
    mon.feed(view.message(snapshot(robot("a", (0.0, 0.0, 0.4), side="right"), robot("b", (2.0, 0.0, 0.4),
                                                                                     robot_type=4))))
    assert mon.full_states == 4


def test_header_values_are_sent_when_they_change() -> None:
    view = MonitorClientView()
    view.message(snapshot())
    assert view.message(snapshot(time_s=1.0)).startswith("((time 1))(RDS 0 1)")
    changed = view.message(snapshot(time_s=1.04, play_mode="PlayOn"))
    assert changed.startswith("((time 1.04)(play_mode 3))(RDS")
    assert view.message(snapshot(time_s=1.08, play_mode="PlayOn")).startswith("((time 1.08))(RDS")


def test_selection_marker_visibility_toggles_in_partial_updates() -> None:
    view, mon = MonitorClientView(), MonitorModel()
    mon.feed(view.message(snapshot(robot("a", (0, 0, 0.4)))))
    (marker,) = mon.meshes("StdUnitCylinder")
    assert marker.options["setVisible"] == ["0"]
    mon.feed(view.message(snapshot(robot("a", (0, 0, 0.4), selected=True))))
    assert marker.options["setVisible"] == ["1"]


def test_clients_have_independent_baselines() -> None:
    a, b = MonitorClientView(), MonitorClientView()
    ma, mb = MonitorModel(), MonitorModel()
    ma.feed(a.message(snapshot(robot("r", (0, 0, 0.4)))))
    ma.feed(a.message(snapshot(robot("r", (1, 0, 0.4)))))
    mb.feed(b.message(snapshot(robot("r", (1, 0, 0.4)))))  # b connects late: full state
    ma.feed(a.message(snapshot(robot("r", (1, 0, 0.4)))))
    mb.feed(b.message(snapshot(robot("r", (1, 0, 0.4)))))
    assert ma.body_position("naobody0.obj")[0] == pytest.approx(1.0)
    assert mb.body_position("naobody0.obj")[0] == pytest.approx(1.0)


# ----------------------------------------------------------------------------- trainer commands


def test_every_simspark_trainer_command_parses() -> None:
    text = ("(agent (unum 3) (team Left) (pos 1 2 0.4))(agent (unum 3) (team Right) (move 1 2 0.4 -90))"
            "(agent (unum 3) (team Left) (battery 50))(agent (unum 2) (team Left) (temperature 40))(agent)"
            "(ball (pos 1 2 0.042))(ball (vel 1 0 0))(ball (pos 0 0 0.1) (vel 0 1 0))"
            "(playMode PlayOn)(kickOff Left)(kickOff None)(dropBall)"
            "(select (unum 3) (team Left))(select)(select (unum -1))"
            "(kill (unum 3) (team Left))(kill)(repos (unum 3) (team Right))(repos)"
            "(time 123.4)(score (left 1) (right 2))(reqfullstate)(killsim)(getAck)")
    commands, errors = parse_trainer_commands(text)
    assert errors == []
    left3, right3 = PlayerRef(3, "left"), PlayerRef(3, "right")
    assert commands == [
        AgentCommand(left3, pos_m=(1.0, 2.0, 0.4)),
        AgentCommand(right3, move=(1.0, 2.0, 0.4, -90.0)),
        AgentCommand(left3, battery=50.0),
        AgentCommand(PlayerRef(2, "left"), temperature=40.0),
        AgentCommand(None),
        BallCommand(pos_m=(1.0, 2.0, 0.042)),
        BallCommand(vel_mps=(1.0, 0.0, 0.0)),
        BallCommand((0.0, 0.0, 0.1), (0.0, 1.0, 0.0)),
        PlayModeCommand("PlayOn"),
        KickOffCommand("left"),
        KickOffCommand("none"),
        DropBallCommand(),
        SelectCommand(left3),
        SelectCommand(),
        SelectCommand(clear=True),
        KillCommand(left3),
        KillCommand(),
        ReposCommand(right3),
        ReposCommand(),
        TimeCommand(123.4),
        ScoreCommand(1, 2),
        ReqFullStateCommand(),
        KillSimCommand(),
        GetAckCommand(),
    ]


def test_reset_extension_parses() -> None:
    (cmd,), errors = parse_trainer_commands(
        "(gfReset (unum 1) (team Left) (pos -3 0 0.4) (yaw -90) (joints (rlj3 10) (llj3 10.5) (rle4 -20)))")
    assert errors == []
    assert cmd == ResetRobotCommand(PlayerRef(1, "left"), (-3.0, 0.0, 0.4), -90.0,
                                    {"rlj3": 10.0, "llj3": 10.5, "rle4": -20.0})
    (cmd,), _ = parse_trainer_commands("(gfReset (unum 2) (team right) (pos 1 1 0.4))")
    assert cmd == ResetRobotCommand(PlayerRef(2, "right"), (1.0, 1.0, 0.4), 0.0, {})


@pytest.mark.parametrize("text,reason", [
    ("(agent (unum 3) (pos 1 2 3))", "both"),
    ("(agent (unum 3) (team Middle) (pos 1 2 3))", "unknown team"),
    ("(agent (unum 3) (team Left) (pos 1 2))", "3 numbers"),
    ("(agent (unum 3) (team Left) (pos 1 2 abc))", "number"),
    ("(agent (unum 3) (team Left) (pos 1 2 nan))", "finite"),
    ("(ball)", "pos"),
    ("(playMode Halftime)", "unknown play mode"),
    ("(time -1)", "outside [0,"),
    ("(score (left 1))", "both"),
    ("(score (left 1.5) (right 2))", "integer"),
    ("(dance)", "unknown trainer command"),
    ("(gfReset (unum 1) (team Left))", "pos"),
    ("(gfReset (unum 1) (team Left) (pos 0 0 0.4) (joints rlj3 10))", "joints"),
])
def test_bad_commands_are_reported_and_the_rest_still_runs(text: str, reason: str) -> None:
    commands, errors = parse_trainer_commands(text + "(reqfullstate)")
    assert commands == [ReqFullStateCommand()]
    assert len(errors) == 1 and reason in errors[0], errors


def test_malformed_text_keeps_what_came_before() -> None:
    commands, errors = parse_trainer_commands("(reqfullstate))(killsim)")
    assert commands == [ReqFullStateCommand()]
    assert errors and "badly formed" in errors[0]


# ----------------------------------------------------------------------------- the port's send policy


class _FakeMonitor:
    def __init__(self, conn_id: int) -> None:
        self.id = conn_id
        self.closed = False
        self.outbuf = bytearray()
        self.frames: list[str] = []
        self.problems: list[str] = []

    def report(self, problem) -> None:
        self.problems.append(problem.text)

    def label(self) -> str:
        return f"monitor #{self.id}"


class _FakeWorld:
    def __init__(self) -> None:
        self.torso = np.array([0.0, 0.0, 0.4])

    def body_pose(self, robot_id: int, name: str):
        return self.torso + np.asarray(nao_model(0).body(name).pos_m), np.array([0.0, 0.0, 0.0, 1.0])

    def body_positions(self, robot_id, names):
        return np.array([self.body_pose(robot_id, n)[0] for n in names], dtype=float)

    def ball_state(self):
        return np.array([0.0, 0.0, 0.042]), np.zeros(3)

    def teleport(self, robot_id, pos, yaw) -> None:
        self.torso = np.asarray(pos, dtype=float)


def _port_with_one_robot():
    world = _FakeWorld()
    robot = SimpleNamespace(robot_id=0, world=world, model=nao_model(0), robot_type=0)
    agent = SimpleNamespace(id=1, robot=robot, uniform=SimpleNamespace(side="left", team_name="T", unum=1),
                            closed=False)
    server = SimpleNamespace(agents={1: agent}, monitors={}, game=GameState(random.Random(0)), _shared_world=world)

    def send(m, frame: bytes) -> None:
        m.frames.append(frame[4:].decode())

    return MonitorPort(server, send, lambda a, reason: None), server, world


def test_a_backed_up_monitor_is_skipped_and_then_catches_up_from_its_own_baseline() -> None:
    port, server, world = _port_with_one_robot()
    fast, slow = _FakeMonitor(1), _FakeMonitor(2)
    server.monitors = {1: fast, 2: slow}
    port.connected(fast), port.connected(slow)
    slow.outbuf += b"x"  # the slow monitor has not taken its last message yet
    world.teleport(0, (3.0, 0.0, 0.4), 0.0)
    port.send_updates()
    assert len(fast.frames) == 2 and len(slow.frames) == 1  # skipped, not queued
    slow.outbuf.clear()
    port.send_updates()
    fast_model, slow_model = MonitorModel(), MonitorModel()
    for text in fast.frames:
        fast_model.feed(text)
    for text in slow.frames:
        slow_model.feed(text)
    # The move happened while the slow one was skipped; its partial update still carries it.
    assert slow_model.body_position("naobody0.obj") == pytest.approx([3.0, 0.0, 0.4])
    assert fast_model.body_position("naobody0.obj") == pytest.approx([3.0, 0.0, 0.4])


def test_trainer_commands_through_the_port() -> None:
    port, server, world = _port_with_one_robot()
    m = _FakeMonitor(1)
    port.handle_command(m, ["agent", ["unum", "1"], ["team", "Left"], ["move", "1", "2", "0.4", "-90"]])
    assert world.torso == pytest.approx([1.0, 2.0, 0.4])
    port.handle_command(m, ["playMode", "PlayOn"])
    assert server.game.play_mode == "PlayOn"
    port.handle_command(m, ["kickOff", "None"])  # the first kick-off of the first half: Left
    assert server.game.play_mode == "KickOff_Left"
    port.handle_command(m, ["agent", ["unum", "7"], ["team", "Left"], ["pos", "0", "0", "0.4"]])
    assert m.problems and "no player 7 on team Left" in m.problems[-1]
    port.handle_command(m, ["reqfullstate"])
    assert m.frames and "(RSG 0 1)" in m.frames[-1]


def test_reset_with_an_unknown_joint_is_reported() -> None:
    port, _, _ = _port_with_one_robot()
    m = _FakeMonitor(1)
    port.handle_command(m, ["gfReset", ["unum", "1"], ["team", "Left"], ["pos", "0", "0", "0.4"],
                            ["joints", ["rlj9", "10"]]])
    assert "unknown joint 'rlj9' for robot type 0" in m.problems[-1]


# ----------------------------------------------------------------------------- appearance from SimSpark's files


def _mesh_options(robot_type: int, side: str = "left", unum: int = 3) -> dict[str, dict[str, list]]:
    """load name -> options of every robot mesh in a full state (the first of each name)."""
    mon = MonitorModel()
    mon.feed(MonitorClientView().message(snapshot(robot(("w", 0), (0.0, 0.0, 0.4), robot_type=robot_type,
                                                        side=side, unum=unum))))
    out: dict[str, dict[str, list]] = {}
    for node in mon.meshes(".obj"):
        out.setdefault(str(node.options["load"][0]), node.options)
    return out


def test_type4_foot_and_toe_mesh_scales_follow_naolegtoe_rsg() -> None:
    # rcssserver3d/data/rsg/agent/nao/naolegtoe.rsg: $FootSizeX 0.08, $TotalFootLength 0.16,
    # $FootSizeZ 0.02, $ToeSizeZ 0.01, $FootSizeY = $TotalFootLength - $ToeLength, $ToeSizeY = $ToeLength;
    # rcssserver3d/naorobottypes.rb: NaoType[4]['ToeLength'] 0.035517656.
    foot_x, total, foot_z, toe_z, toe_len = 0.08, 0.16, 0.02, 0.01, 0.035517656
    foot_y = total - toe_len
    # Foot: (setScale $FootSizeX (eval $FootSizeX * (eval $FootSizeY / $TotalFootLength)) $FootSizeX)
    foot = (foot_x, foot_x * foot_y / total, foot_x)
    # Toe: (setScale $FootSizeX (eval $FootSizeX * (eval $ToeSizeY / $FootSizeY))
    #                          (eval $FootSizeX * (eval $ToeSizeZ / $FootSizeZ)))
    toe = (foot_x, foot_x * toe_len / foot_y, foot_x * toe_z / foot_z)
    assert toe[1] == pytest.approx(0.0228258, abs=1e-7)  # not 0.0177588 (ToeSizeY / TotalFootLength)
    mon = MonitorModel()
    mon.feed(MonitorClientView().message(snapshot(robot(("w", 0), (0.0, 0.0, 0.4), robot_type=4))))
    for mesh in ("rfoot.obj", "lfoot.obj"):
        scales = [[float(v) for v in n.options["sSc"]] for n in mon.meshes(mesh)]
        assert len(scales) == 2  # the foot and the toe reuse the one mesh
        assert scales[0] == pytest.approx(foot, rel=1e-5)
        assert scales[1] == pytest.approx(toe, rel=1e-5)


@pytest.mark.parametrize("robot_type", [0, 1, 2, 3, 4])
def test_mesh_materials_follow_simspark_obj_files(robot_type: int) -> None:
    # The usemtl names of rcssserver3d/data/models/naobody<t>.obj, <l|r>upperarm<t>.obj, <l|r>shank<t>.obj
    # (type 4's have no matType<t>), naohead.obj, <l|r>lowerarm.obj, <l|r>thigh.obj, <l|r>foot.obj;
    # SimSpark lists them sorted by name (objimporter.cpp's std::map), then renames matTeam -> matLeft
    # and matNum -> matNum<unum> (staticmeshiniteffector.cpp).
    t = robot_type
    typed = [f"matType{t}"] if t != 4 else []
    expected = {
        f"models/naobody{t}.obj": ["matNum3", "matLeft", *typed, "naowhite"],
        "models/naohead.obj": ["matLeft", "naoblack", "naogrey", "naowhite"],
        f"models/rupperarm{t}.obj": ["matLeft", *typed, "naowhite"],
        f"models/lupperarm{t}.obj": ["matLeft", *typed, "naowhite"],
        "models/rlowerarm.obj": ["matLeft", "naowhite"],
        "models/llowerarm.obj": ["matLeft", "naowhite"],
        "models/rthigh.obj": ["matNum3", "matLeft", "naowhite"],
        "models/lthigh.obj": ["matLeft", "naowhite"],
        f"models/rshank{t}.obj": ["matLeft", *typed, "naowhite"],
        f"models/lshank{t}.obj": ["matLeft", *typed, "naowhite"],
        "models/rfoot.obj": ["matLeft", "naowhite"],
        "models/lfoot.obj": ["matLeft", "naowhite"],
    }
    got = {load: opts["resetMaterials"] for load, opts in _mesh_options(t).items() if load in expected}
    assert got == expected
    assert all("naoblack" not in m for load, m in got.items() if load != "models/naohead.obj")


def test_mesh_materials_before_init_keep_simspark_placeholders() -> None:
    # Before init SimSpark's init effector has renamed nothing: the OBJ files' matTeam / matNum stay.
    opts = _mesh_options(0, side="none", unum=0)
    assert opts["models/naobody0.obj"]["resetMaterials"] == ["matNum", "matTeam", "matType0", "naowhite"]
    assert opts["models/rthigh.obj"]["resetMaterials"] == ["matNum", "matTeam", "naowhite"]
