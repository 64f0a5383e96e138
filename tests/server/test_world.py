"""The server's pybullet World: build, motors, perceptors, teleports, determinism."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest

from nao.model import BEAM_TORSO_HEIGHT_M, ROBOT_TYPES, nao_model
from server.physics_settings import _damping_for_erp_nspm, preset_settings
from server.world import PhysicsSettings, RobotSense, World

CYCLES_PER_S = 50
#: Somewhere away from the ball at the centre spot.
SPOT = (0.0, -1.0, BEAM_TORSO_HEIGHT_M)
AIR = (0.0, -1.0, 3.0)


@pytest.fixture
def world():
    w = World()
    try:
        yield w
    finally:
        w.close()


def run(w: World, cycles: int) -> None:
    for _ in range(cycles):
        w.step()


def rot(orn) -> np.ndarray:
    return np.asarray(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)


def full_state(w: World, rid: int) -> tuple:
    """Everything observable about one robot, as exact floats."""
    s = w.sense(rid)
    pos, orn = w.torso_pose(rid)
    lin, ang = w.torso_velocity(rid)
    frp = tuple((k, tuple(c), tuple(f)) for k, (c, f) in sorted(s.frp.items()))
    return (tuple(pos), tuple(orn), tuple(lin), tuple(ang), tuple(s.joint_deg.values()), tuple(s.gyro_dps),
            tuple(s.acc_mps2), frp, tuple(w.center_of_mass(rid)))


# ----------------------------------------------------------------------------- standing


def test_standing_type0_feet_carry_half_the_weight_and_imu_reads_rest(world):
    rid = world.add_robot(0, SPOT, 0.0)
    run(world, 2 * CYCLES_PER_S)
    s = world.sense(rid)
    half_weight_n = nao_model(0).total_mass_kg * 9.81 / 2  # 22.6 N
    assert set(s.frp) == {"rf", "lf"}
    for name in ("rf", "lf"):
        c_m, f_n = s.frp[name]
        assert f_n[2] == pytest.approx(half_weight_n, rel=0.10), name
        assert c_m[2] == pytest.approx(-0.01, abs=2e-3), name  # sole = half the foot thickness below the centre
    total = s.frp["rf"][1] + s.frp["lf"][1]
    assert total[2] == pytest.approx(2 * half_weight_n, rel=0.01)
    assert s.acc_mps2 == pytest.approx([0.0, 0.0, 9.81], abs=0.15)
    assert np.abs(s.gyro_dps).max() < 1.0
    pos, _ = world.torso_pose(rid)
    assert pos[2] == pytest.approx(-nao_model(0).sole_z_m, abs=0.005)


@pytest.mark.parametrize("robot_type", ROBOT_TYPES)
@pytest.mark.parametrize("model_yaw_deg", [0.0, -90.0, -37.0])
def test_at_rest_joints_hold_and_feet_split_the_weight_evenly(world, robot_type, model_yaw_deg):
    # rcssserver3d at rest with zero commands: joints 0.000, both feet 22.593 N (type 0). The direct
    # solver gives the same at any yaw; the old iterative one split 21.4 / 23.8 N and let joints sag.
    rid = world.add_robot(robot_type, SPOT, model_yaw_deg)
    run(world, 3 * CYCLES_PER_S)
    s = world.sense(rid)
    assert max(abs(v) for v in s.joint_deg.values()) < 0.05
    right, left = s.frp["rf"][1][2], s.frp["lf"][1][2]
    assert abs(right - left) < 0.02 * max(right, left)
    assert np.abs(s.gyro_dps).max() < 0.05
    assert s.acc_mps2 == pytest.approx([0.0, 0.0, 9.81], abs=0.01)


@pytest.mark.parametrize("joint, effector, start_deg, velocity_rps", [
    ("rlj4", "rle4", -10.0, 3.0),   # the knee into its 1 deg upper stop (pybullet's upper limit row would lose)
    ("rlj4", "rle4", -120.0, -3.0),  # and into its -130 deg far stop
    ("llj1", "lle1", -40.0, 3.0),   # hip yaw-pitch into its 1 deg stop
    ("laj2", "lae2", 80.0, 3.0),    # a +-(-1, 95) arm joint into its far stop
])
def test_motors_never_drive_a_joint_through_a_stop(world, joint, effector, start_deg, velocity_rps):
    rid = world.add_robot(0, AIR, 0.0)
    world.reset_robot(rid, AIR, 0.0, {joint: start_deg})
    world.set_joint_velocity(rid, effector, velocity_rps)
    j = world.robot_model(rid).joint(effector)
    for _ in range(20):
        world.step()
        angle = world.sense(rid).joint_deg[joint]
        assert j.min_deg - 0.01 < angle < j.max_deg + 0.01
    assert angle == pytest.approx(j.max_deg - 0.1 if velocity_rps > 0 else j.min_deg + 0.1, abs=0.05)


@pytest.mark.parametrize("robot_type", ROBOT_TYPES)
def test_every_type_builds_and_stands_two_seconds(world, robot_type):
    rid = world.add_robot(robot_type, SPOT, 0.0)
    model = world.robot_model(rid)
    assert model.robot_type == robot_type
    run(world, 2 * CYCLES_PER_S)
    s = world.sense(rid)
    pos, orn = world.torso_pose(rid)
    values = np.concatenate([pos, orn, s.gyro_dps, s.acc_mps2, list(s.joint_deg.values())])
    assert np.isfinite(values).all()
    assert list(s.joint_deg) == list(model.joint_names)
    assert rot(orn)[2, 2] > math.cos(math.radians(3))  # still upright
    assert pos[2] == pytest.approx(-model.sole_z_m, abs=0.01)  # types 1/3 were pushed up out of the ground
    weight_n = model.total_mass_kg * 9.81
    assert sum(f[2] for _, f in s.frp.values()) == pytest.approx(weight_n, rel=0.02)
    assert set(s.frp) == set(model.frp_bodies)


def test_frp_only_while_touching_and_first_acc_is_zero(world):
    rid = world.add_robot(0, AIR, 0.0)
    s = world.sense(rid)
    assert s.frp == {}
    assert list(s.acc_mps2) == [0.0, 0.0, 0.0]  # SimSpark's very first reading
    world.step()
    s = world.sense(rid)
    assert s.frp == {}
    # In free fall the first update sees no velocity yet: at-rest reading, then ~0 (free fall).
    assert s.acc_mps2 == pytest.approx([0.0, 0.0, 9.81], abs=1e-6)
    run(world, 3)
    assert np.abs(world.sense(rid).acc_mps2).max() < 0.05


# ----------------------------------------------------------------------------- motors


def test_he1_at_half_rad_per_s_turns_hj1_0573_deg_per_cycle(world):
    rid = world.add_robot(0, SPOT, 0.0)
    run(world, 10)
    before = world.sense(rid).joint_deg["hj1"]
    world.set_joint_velocity(rid, "he1", 0.5)
    steps = []
    for _ in range(10):
        world.step()
        now = world.sense(rid).joint_deg["hj1"]
        steps.append(now - before)
        before = now
    assert np.mean(steps) == pytest.approx(math.degrees(0.5 * 0.02), abs=0.01)  # 0.573 deg
    assert max(abs(d - 0.573) for d in steps) < 0.05


def test_velocity_is_clamped_to_the_joint_max_speed(world):
    rid = world.add_robot(0, AIR, 0.0)
    world.set_joint_velocity(rid, "he1", 100.0)
    world.set_joint_velocity(rid, "rle6", -100.0)
    assert world.joint_velocity_command(rid)["he1"] == pytest.approx(nao_model(0).joint("he1").max_speed_rps)
    assert world.joint_velocity_command(rid)["rle6"] == pytest.approx(-nao_model(0).joint("rle6").max_speed_rps)
    t2 = World()
    try:
        rid2 = t2.add_robot(2, AIR, 0.0)
        t2.set_joint_velocity(rid2, "lle6", 100.0)
        assert t2.joint_velocity_command(rid2)["lle6"] == pytest.approx(3.47234)
    finally:
        t2.close()
    start = world.sense(rid).joint_deg["hj1"]
    run(world, 5)
    moved = world.sense(rid).joint_deg["hj1"] - start
    assert moved == pytest.approx(math.degrees(6.1395 * 0.1), rel=0.03)  # 35.2 deg in 5 cycles


def test_velocities_are_sticky(world):
    rid = world.add_robot(0, AIR, 0.0)
    world.set_joint_velocity(rid, "lae1", -1.0)
    angles = []
    for _ in range(20):
        world.step()
        angles.append(world.sense(rid).joint_deg["laj1"])
    per_cycle = np.diff(angles)
    assert per_cycle == pytest.approx(np.full(19, -math.degrees(0.02)), abs=0.02)


def test_commands_are_ignored_at_or_beyond_a_stop(world):
    rid = world.add_robot(0, AIR, 0.0)
    world.set_joint_velocity(rid, "he1", 2.0)
    world.reset_robot(rid, AIR, 0.0, {"hj1": 120.0, "rlj4": -131.0})  # at hj1's stop, past rlj4's; commands 0
    world.set_joint_velocity(rid, "he1", -1.0)
    world.set_joint_velocity(rid, "rle4", 1.0)
    assert world.joint_velocity_command(rid)["he1"] == 0.0
    assert world.joint_velocity_command(rid)["rle4"] == 0.0
    world.set_joint_velocity(rid, "he2", 0.3)  # strictly inside: taken
    assert world.joint_velocity_command(rid)["he2"] == pytest.approx(0.3)
    # Driving into a stop: the stop holds against the 10 N*m motor, just inside the range, so the
    # joint can be driven out again (SimSpark's bouncing stop behaves alike).
    world.reset_robot(rid, AIR, 0.0, {"hj1": 110.0})
    world.set_joint_velocity(rid, "he1", 3.0)
    run(world, 15)
    hj1 = world.sense(rid).joint_deg["hj1"]
    assert 119.5 < hj1 < 120.0
    world.set_joint_velocity(rid, "he1", -3.0)
    assert world.joint_velocity_command(rid)["he1"] == -3.0
    run(world, 2)
    assert world.sense(rid).joint_deg["hj1"] < hj1 - 5.0


def test_non_finite_command_keeps_the_previous_and_unknown_effector_raises(world):
    rid = world.add_robot(0, AIR, 0.0)
    world.set_joint_velocity(rid, "rae2", -0.4)
    world.set_joint_velocity(rid, "rae2", float("nan"))
    world.set_joint_velocity(rid, "rae2", float("inf"))
    assert world.joint_velocity_command(rid)["rae2"] == pytest.approx(-0.4)
    with pytest.raises(KeyError):
        world.set_joint_velocity(rid, "rle7", 1.0)  # type 0 has no toe
    with pytest.raises(KeyError):
        world.set_joint_velocity(rid, "rlj3", 1.0)  # a perceptor name is not an effector
    with pytest.raises(KeyError):
        world.set_joint_velocity(99, "he1", 1.0)


# ----------------------------------------------------------------------------- geometry


def _rel(world: World, rid: int, body: str) -> np.ndarray:
    """Body centre in the torso frame (x right, y forward, z up), m."""
    pos, orn = world.torso_pose(rid)
    p, _ = world.body_pose(rid, body)
    return rot(orn).T @ (p - pos)


def test_build_pose_matches_the_description(world):
    rid = world.add_robot(3, AIR, 0.0)
    for b in nao_model(3).bodies:
        assert _rel(world, rid, b.name) == pytest.approx(b.pos_m, abs=1e-9), b.name
    com = world.center_of_mass(rid)
    model = nao_model(3)
    expected = sum(np.asarray(b.pos_m) * b.mass_kg for b in model.bodies) / model.total_mass_kg
    assert com == pytest.approx(np.asarray(AIR) + expected, abs=1e-9)


def test_joint_sign_conventions(world):
    rid = world.add_robot(0, AIR, 0.0)
    foot0, shank0, arm0 = (_rel(world, rid, n) for n in ("rfoot", "lshank", "rlowerarm"))
    world.reset_robot(rid, AIR, 0.0, {"rlj3": 30.0, "llj4": -60.0, "raj1": 45.0})
    s = world.sense(rid)
    assert s.joint_deg["rlj3"] == pytest.approx(30.0, abs=1e-6)
    assert s.joint_deg["llj4"] == pytest.approx(-60.0, abs=1e-6)
    foot, shank, arm = (_rel(world, rid, n) for n in ("rfoot", "lshank", "rlowerarm"))
    assert foot[1] > foot0[1] + 0.1  # +lj3 swings the leg forward
    assert shank[1] < shank0[1] - 0.02  # lj4 < 0 bends the knee: the shank swings back
    assert arm[2] > arm0[2] + 0.05  # +aj1 raises the arm
    world.reset_robot(rid, AIR, 0.0, {"laj1": -90.0})
    low = _rel(world, rid, "llowerarm")
    assert low[2] < -0.05 and abs(low[1]) < 0.03  # -90 = arm hanging down


def test_hinge_rotates_about_its_anchor(world):
    rid = world.add_robot(0, AIR, 0.0)
    model = nao_model(0)
    joint = model.joint("rlj4")
    world.reset_robot(rid, AIR, 0.0, {"rlj4": -90.0})
    anchor = np.asarray(joint.anchor_m)
    shank = model.body("rshank")
    before = np.asarray(shank.pos_m) - anchor
    after = _rel(world, rid, "rshank") - anchor
    assert np.linalg.norm(after) == pytest.approx(np.linalg.norm(before), abs=1e-9)
    # Rotation by -90 deg about +x: (y, z) -> (z, -y).
    assert after == pytest.approx([before[0], before[2], -before[1]], abs=1e-9)


# ----------------------------------------------------------------------------- teleports


def test_teleport_faces_plus_x_at_minus_90_keeps_joints_and_stops_motion(world):
    rid = world.add_robot(0, AIR, 0.0)
    world.reset_robot(rid, AIR, 0.0, {"rlj3": 20.0, "laj1": -80.0, "hj1": 15.0})
    run(world, 10)  # falling, tumbling a little
    joints = world.sense(rid).joint_deg
    world.teleport(rid, (2.0, 3.0, 0.4), -90.0)
    pos, orn = world.torso_pose(rid)
    assert pos == pytest.approx([2.0, 3.0, 0.4])
    r = rot(orn)
    assert r[:, 1] == pytest.approx([1.0, 0.0, 0.0], abs=1e-9)  # robot forward axis -> world +x
    assert r[:, 2] == pytest.approx([0.0, 0.0, 1.0], abs=1e-9)  # pure yaw
    assert world.sense(rid).joint_deg == pytest.approx(joints, abs=1e-9)
    lin, ang = world.torso_velocity(rid)
    assert np.abs(lin).max() == 0.0 and np.abs(ang).max() == 0.0
    world.teleport(rid, (2.0, 3.0, 0.4), 0.0)
    assert rot(world.torso_pose(rid)[1])[:, 1] == pytest.approx([0.0, 1.0, 0.0], abs=1e-9)


def test_teleport_spike_then_translate_keeps_orientation(world):
    rid = world.add_robot(0, AIR, 30.0)
    run(world, 20)  # free fall: about -0.4 m/s^2 ... -7.6 m/s
    lin, _ = world.torso_velocity(rid)
    world.teleport(rid, AIR, 30.0)
    world.step()
    # SimSpark's spike: the velocity jumps from falling to 0 in one cycle.
    assert world.sense(rid).acc_mps2[2] == pytest.approx(-lin[2] / 0.02 + 9.81, rel=0.05)
    _, orn = world.torso_pose(rid)
    world.translate(rid, (1.0, 1.0, 2.0))
    pos, orn2 = world.torso_pose(rid)
    assert pos == pytest.approx([1.0, 1.0, 2.0])
    assert orn2 == pytest.approx(orn, abs=1e-12)
    assert np.abs(world.torso_velocity(rid)[0]).max() == 0.0


def test_reset_robot_restores_exact_state(world):
    rid = world.add_robot(0, SPOT, 0.0)
    pose = {"rlj3": 10.0, "llj3": 10.0, "rlj4": -20.0, "llj4": -20.0, "rlj5": 10.0, "llj5": 10.0}

    def episode() -> list[tuple]:
        world.reset_robot(rid, SPOT, 0.0, pose)
        first = world.sense(rid)
        assert first.acc_mps2 == pytest.approx([0.0, 0.0, 9.81])  # reads as at rest
        assert all(v == 0.0 for v in world.joint_velocity_command(rid).values())
        out = [full_state(world, rid)]
        for k in range(30):
            world.set_joint_velocity(rid, "rle1", 0.5 * math.sin(k / 3))
            world.set_joint_velocity(rid, "lae1", -1.0)
            world.step()
            out.append(full_state(world, rid))
        return out

    a = episode()
    world.set_joint_velocity(rid, "rle3", 3.0)
    run(world, 40)  # something else happens in between
    b = episode()
    assert a == b


# ----------------------------------------------------------------------------- worlds


def _scripted(w: World, rid: int, cycles: int) -> list[tuple]:
    out = []
    for k in range(cycles):
        w.set_joint_velocity(rid, "rle3", math.sin(k / 5))
        w.set_joint_velocity(rid, "lle3", -math.sin(k / 5))
        w.set_joint_velocity(rid, "he1", 1.0)
        w.step()
        out.append(full_state(w, rid))
    return out


def test_determinism_same_seed_same_commands_bit_identical():
    runs = []
    for _ in range(2):
        with World(seed=7) as w:
            rid = w.add_robot(0, SPOT, 0.0)
            w.add_robot(4, (0.5, -1.0, 0.4), 90.0)
            w.set_ball(vel_mps=(1.0, 0.0, 0.0))
            runs.append((_scripted(w, rid, 60), w.ball_state()[0].tolist(), w.time_s))
    assert runs[0] == runs[1]
    assert runs[0][2] == pytest.approx(60 * 0.02)


def test_two_worlds_are_independent():
    with World() as solo:
        rid = solo.add_robot(0, SPOT, 0.0)
        expected = _scripted(solo, rid, 30)
    a, b = World(), World()
    try:
        ra = a.add_robot(0, SPOT, 0.0)
        rb = b.add_robot(1, SPOT, 0.0)  # a different robot in the other world
        b_start = full_state(b, rb)
        got = []
        for k in range(30):
            a.set_joint_velocity(ra, "rle3", math.sin(k / 5))
            a.set_joint_velocity(ra, "lle3", -math.sin(k / 5))
            a.set_joint_velocity(ra, "he1", 1.0)
            b.set_joint_velocity(rb, "he1", -1.0)
            a.step()
            got.append(full_state(a, ra))
        assert got == expected  # stepping a never touched b, and b's commands never reached a
        assert full_state(b, rb) == b_start  # b was never stepped
        assert b.time_s == 0.0 and a.time_s == pytest.approx(0.6)
    finally:
        a.close()
        b.close()


def test_add_remove_and_bad_input(world):
    r0 = world.add_robot(0, SPOT, 0.0)
    r1 = world.add_robot(4, (1.0, -1.0, 0.4), 0.0)
    assert world.robot_ids == (r0, r1)
    assert "rlj7" in world.sense(r1).joint_deg
    world.remove_robot(r0)
    assert world.robot_ids == (r1,)
    with pytest.raises(KeyError):
        world.sense(r0)
    with pytest.raises(ValueError):
        world.add_robot(5)
    with pytest.raises(ValueError):
        world.add_robot(0, (0.0, float("nan"), 0.4))
    with pytest.raises(ValueError):
        world.teleport(r1, (0.0, 0.0), 0.0)
    with pytest.raises(KeyError):
        world.reset_robot(r1, SPOT, 0.0, {"nope": 1.0})
    with pytest.raises(KeyError):
        world.body_pose(r1, "tail")
    assert world.robot_ids == (r1,)  # nothing was lost
    with pytest.raises(ValueError):
        PhysicsSettings(substeps=0)
    with pytest.raises(ValueError):
        PhysicsSettings(cycle_s=float("nan"))
    with pytest.raises(ValueError):
        PhysicsSettings(robot_lateral_friction=-1.0)
    with pytest.raises(ValueError):
        PhysicsSettings(contact_erp=1.5)


def test_ball_starts_at_centre_rolls_and_can_be_placed(world):
    pos, vel = world.ball_state()
    assert pos == pytest.approx([0.0, 0.0, 0.042])
    assert vel == pytest.approx([0.0, 0.0, 0.0])
    world.set_ball(vel_mps=(2.0, 0.0, 0.0))
    run(world, 25)
    pos, vel = world.ball_state()
    assert 0.5 < pos[0] < 1.0 and pos[2] == pytest.approx(0.042, abs=2e-3)
    world.set_ball(pos_m=(3.0, 2.0, 0.042))
    pos, vel = world.ball_state()
    assert pos == pytest.approx([3.0, 2.0, 0.042]) and np.abs(vel).max() == 0.0


def test_robots_collide_with_each_other_but_not_with_themselves(world):
    # Arms swung into the legs: a robot's own parts pass through each other.
    rid = world.add_robot(0, SPOT, 0.0)
    world.reset_robot(rid, SPOT, 0.0, {"raj1": -90.0, "laj1": -90.0, "raj2": 10.0, "laj2": -10.0})
    run(world, 10)
    cid = world._cid  # white-box: ask pybullet directly
    body = world._robots[rid].built.body_id
    assert pb.getContactPoints(bodyA=body, bodyB=body, physicsClientId=cid) == ()
    other = world.add_robot(0, (0.0, -0.92, 0.4), 180.0)  # facing it, arms overlapping
    world.step()
    other_body = world._robots[other].built.body_id
    assert len(pb.getContactPoints(bodyA=body, bodyB=other_body, physicsClientId=cid)) > 0


def test_sense_type(world):
    rid = world.add_robot(0, SPOT, 0.0)
    s = world.sense(rid)
    assert isinstance(s, RobotSense)
    assert s.gyro_dps.shape == (3,) and s.acc_mps2.shape == (3,)


def test_frp_friction_is_the_force_on_the_foot():
    """Tilted gravity pulls the robot along +x/-y: the feet's friction must read the opposite."""
    with World(PhysicsSettings(auto_disable=False)) as world:  # asleep, it would not feel the new gravity
        rid = world.add_robot(0, SPOT, 0.0)
        run(world, 25)
        g_xy = (1.0, -0.5)
        pb.setGravity(g_xy[0], g_xy[1], -9.81, physicsClientId=world._cid)  # white-box: tilt gravity only
        run(world, 50)
        s = world.sense(rid)
    mass = nao_model(0).total_mass_kg
    total = s.frp["rf"][1] + s.frp["lf"][1]  # yaw 0: foot frame axes = world axes
    assert total[0] == pytest.approx(-mass * g_xy[0], rel=0.1)
    assert total[1] == pytest.approx(-mass * g_xy[1], rel=0.1)
    assert total[2] == pytest.approx(mass * 9.81, rel=0.02)


def test_loaded_joints_track_velocity_commands(world):
    """A squat by velocity commands: knees follow the integrated command and the torso stays level."""
    rid = world.add_robot(0, SPOT, 0.0)
    run(world, 25)
    knee_rad = 0.0
    for k in range(75):
        v = 0.75 * math.sin(2 * math.pi * k / 150)
        for side in "rl":
            world.set_joint_velocity(rid, f"{side}le3", v / 2)
            world.set_joint_velocity(rid, f"{side}le4", -v)
            world.set_joint_velocity(rid, f"{side}le5", v / 2)
        world.step()
        knee_rad -= v * 0.02
    s = world.sense(rid)
    assert knee_rad == pytest.approx(math.radians(-41.0), abs=math.radians(1))
    for side in "rl":
        assert s.joint_deg[f"{side}lj4"] == pytest.approx(math.degrees(knee_rad), abs=0.5)
    assert rot(world.torso_pose(rid)[1])[2, 2] > math.cos(math.radians(1.0))
    assert set(s.frp) == {"rf", "lf"}


@pytest.mark.parametrize("robot_type", ROBOT_TYPES)
def test_random_commands_never_explode(world, robot_type):
    """Flailing (random velocities, falls, limbs hitting the ground): finite, bounded, above ground."""
    rid = world.add_robot(robot_type, SPOT, 0.0)
    rng = np.random.default_rng(robot_type)
    effectors = world.robot_model(rid).effector_names
    for k in range(150):
        if k % 5 == 0:
            for e in effectors:
                world.set_joint_velocity(rid, e, rng.uniform(-7.0, 7.0))
        world.step()
        s = world.sense(rid)
        pos, _ = world.torso_pose(rid)
        lin, ang = world.torso_velocity(rid)
        assert np.isfinite(np.concatenate([pos, lin, ang, s.acc_mps2, list(s.joint_deg.values())])).all()
        assert np.linalg.norm(lin) < 10.0 and np.linalg.norm(ang) < 60.0
        assert pos[2] > 0.03  # never through the floor
        for j in world.robot_model(rid).joints:
            # Hard impacts may push a joint briefly past its stop (pybullet's stop acts only once a joint
            # is past it; measured up to ~13 deg in falls), never far and never for long.
            assert j.min_deg - 20.0 < s.joint_deg[j.perceptor] < j.max_deg + 20.0, j.perceptor
    for e in effectors:
        world.set_joint_velocity(rid, e, 0.0)
    run(world, 25)
    s = world.sense(rid)
    for j in world.robot_model(rid).joints:
        assert j.min_deg - 0.5 < s.joint_deg[j.perceptor] < j.max_deg + 0.5, j.perceptor


def _ramp(w: World, rid: int, start: dict[str, float], end: dict[str, float], cycles: int) -> None:
    """Drive joints along a straight line from ``start`` to ``end`` (degrees) by velocity commands."""
    for k in range(cycles):
        a = (k + 1) / cycles
        q = w.sense(rid).joint_deg
        for name, goal in end.items():
            target = start.get(name, 0.0) * (1 - a) + goal * a
            w.set_joint_velocity(rid, name.replace("j", "e", 1), math.radians(target - q[name]) / 0.02 * 0.5)
        w.step()


def test_single_support_carries_the_weight_without_creeping(world):
    """Shift the weight onto the right foot (hip/ankle roll), lift the left foot and hold."""
    rid = world.add_robot(0, SPOT, 0.0)
    run(world, 25)
    shift = {"rlj2": 14.0, "llj2": 14.0, "rlj6": -14.0, "llj6": -14.0}
    _ramp(world, rid, {}, shift, 100)
    lift = dict(shift, llj3=30.0, llj4=-60.0, llj5=30.0)
    _ramp(world, rid, shift, lift, 100)
    foot0, _ = world.body_pose(rid, "rfoot")
    _ramp(world, rid, lift, lift, 50)
    s = world.sense(rid)
    assert set(s.frp) == {"rf"}
    assert s.frp["rf"][1][2] == pytest.approx(nao_model(0).total_mass_kg * 9.81, rel=0.02)
    assert world.body_pose(rid, "lfoot")[0][2] > 0.03  # lifted about 3 cm
    assert np.linalg.norm(world.body_pose(rid, "rfoot")[0] - foot0) < 1e-4  # the stance foot stays put
    assert rot(world.torso_pose(rid)[1])[2, 2] > math.cos(math.radians(4))


# -- auto-disable (SimSpark's world.setAutoDisableFlag(true)) --------------------------------------

def _settled_asleep(world: World, rid: int, max_cycles: int = 200) -> int:
    """Step until the robot sleeps, and one step more (Bullet still steps a body the step after it is put
    to sleep); returns the cycles it took (fails if it never does)."""
    for k in range(max_cycles):
        world.step()
        if world.is_asleep(rid):
            world.step()
            return k + 2
    raise AssertionError(f"robot {rid} still awake after {max_cycles} cycles of zero commands")


def test_a_robot_at_rest_with_zero_commands_sleeps_and_reads_as_at_rest(world):
    rid = world.add_robot(0, SPOT, 0.0)
    _settled_asleep(world, rid)
    before = world.sense(rid)
    pos0, orn0 = world.torso_pose(rid)
    run(world, 50)
    assert world.is_asleep(rid)
    after = world.sense(rid)
    np.testing.assert_array_equal(world.torso_pose(rid)[0], pos0)
    np.testing.assert_array_equal(world.torso_pose(rid)[1], orn0)
    assert after.joint_deg == before.joint_deg
    np.testing.assert_allclose(after.acc_mps2, before.acc_mps2)
    weight_n = nao_model(0).total_mass_kg * 9.81
    for foot in ("rf", "lf"):  # the feet still carry the robot while it sleeps
        assert after.frp[foot][1][2] == pytest.approx(weight_n / 2, rel=0.01)
    # The readings kept while it sleeps are what pybullet gives (white-box: drop the kept copy).
    after.joint_deg["hj1"] = 99.0
    after.frp["rf"][1][2] = 0.0
    world._robots[rid].sense_cache = None
    fresh = world.sense(rid)
    assert fresh.joint_deg == world.sense(rid).joint_deg == before.joint_deg
    for foot in ("rf", "lf"):
        np.testing.assert_allclose(world.sense(rid).frp[foot][1], fresh.frp[foot][1])
        np.testing.assert_allclose(fresh.frp[foot][1], before.frp[foot][1], atol=1e-9)
    np.testing.assert_allclose(fresh.gyro_dps, before.gyro_dps, atol=0.01)  # under 0.01 deg/s: at rest


def test_a_non_zero_command_wakes_a_sleeping_robot_and_moves_the_joint(world):
    rid = world.add_robot(0, SPOT, 0.0)
    _settled_asleep(world, rid)
    a0 = world.sense(rid).joint_deg["hj1"]
    world.set_joint_velocity(rid, "he1", 0.5)
    world.step()
    assert not world.is_asleep(rid)
    per_cycle_deg = math.degrees(0.5 * world.settings.cycle_s)
    # It moves in the very step after the command, as in ODE (no cycle lost to waking).
    assert world.sense(rid).joint_deg["hj1"] - a0 == pytest.approx(per_cycle_deg, rel=0.02)
    run(world, 4)
    assert world.sense(rid).joint_deg["hj1"] - a0 == pytest.approx(5 * per_cycle_deg, rel=0.02)
    world.set_joint_velocity(rid, "he1", 0.0)
    _settled_asleep(world, rid)  # still again: asleep again


def test_a_beam_or_a_moving_body_wakes_a_sleeping_robot(world):
    rid = world.add_robot(0, SPOT, 0.0)
    _settled_asleep(world, rid)
    world.teleport(rid, (1.0, -1.0, BEAM_TORSO_HEIGHT_M + 0.05), 0.0)  # a little above the ground
    assert not world.is_asleep(rid)
    world.step()
    assert world.torso_pose(rid)[0][2] < BEAM_TORSO_HEIGHT_M + 0.05 - 1e-3, "it did not fall in the first step"
    _settled_asleep(world, rid)
    pos0 = world.torso_pose(rid)[0]
    world.set_ball((1.0, -0.4, 0.3), (0.0, -6.0, 0.0))  # thrown at its chest from in front
    run(world, 10)
    assert not world.is_asleep(rid)
    assert np.linalg.norm(world.torso_pose(rid)[0] - pos0) > 1e-3, "the sleeping robot did not feel the ball"


def test_a_robot_held_in_the_air_by_repeated_moves_does_not_sleep(world):
    # FC Portugal's gym reset holds a robot floating by moving it every cycle; each move zeroes its
    # velocities, but the step after it falls again, and the step's result is what counts (as in ODE).
    rid = world.add_robot(0, AIR, 0.0)
    for _ in range(40):
        world.teleport(rid, AIR, 0.0)
        world.step()
        assert not world.is_asleep(rid)


def test_auto_disable_off_never_sleeps() -> None:
    with World(PhysicsSettings(auto_disable=False)) as world:
        rid = world.add_robot(0, SPOT, 0.0)
        run(world, 200)
        assert not world.is_asleep(rid)


# -- SimSpark's contact slip (the "simspark" physics preset) ----------------------------------------


def _pushed_foot_travel_m(settings: PhysicsSettings, force_n: float = 5.0, cycles: int = 100) -> float:
    """Push a standing type 0 sideways at the torso for ``cycles``; how far its right foot moved, m."""
    with World(settings) as w:
        rid = w.add_robot(0, SPOT, 0.0)
        run(w, 50)
        foot0, _ = w.body_pose(rid, "rfoot")
        body = w._robot(rid).built.body_id
        for _ in range(cycles):
            pos, _ = w.torso_pose(rid)
            pb.applyExternalForce(body, -1, (force_n, 0.0, 0.0), tuple(pos), pb.WORLD_FRAME,
                                  physicsClientId=w._cid)
            w.step()
        return float(np.linalg.norm(w.body_pose(rid, "rfoot")[0][:2] - foot0[:2]))


def test_contact_slip_lets_a_pushed_robot_creep_where_coulomb_friction_holds_it():
    # 5 N over 8 foot contacts is 0.6 N each: with SimSpark's 5e-3 m/s per N the feet slide about 3 mm/s.
    slipping = _pushed_foot_travel_m(preset_settings("simspark", auto_disable=False))
    held = _pushed_foot_travel_m(preset_settings("gaitforge", auto_disable=False))
    assert 0.002 < slipping < 0.02
    assert held < 0.0005


def _standing_drift(settings: PhysicsSettings, robot_type: int = 0) -> tuple[float, RobotSense, float]:
    """Stand 1 s, then 5 s more: the largest joint drift over those 5 s (deg), the last readings and the
    torso's height then (m)."""
    with World(settings) as w:
        rid = w.add_robot(robot_type, SPOT, -90.0)
        run(w, 50)
        start = w.sense(rid).joint_deg
        run(w, 250)
        s = w.sense(rid)
        return max(abs(s.joint_deg[k] - start[k]) for k in start), s, float(w.torso_pose(rid)[0][2])


@pytest.mark.parametrize("robot_type", [0, 4])
def test_simspark_preset_at_rest_joints_hold_exactly_and_feet_split_the_weight(robot_type):
    # The slip's CFM softens the motors too; World.step adds cfm x torque to each motor's target.
    drift_deg, s, _ = _standing_drift(preset_settings("simspark", auto_disable=False), robot_type)
    assert drift_deg < 0.005
    assert s.frp["rf"][1][2] == pytest.approx(s.frp["lf"][1][2], rel=0.01)


def test_without_the_motor_compensation_the_same_cfm_lets_loaded_joints_sag():
    # The same solver CFM given as global_cfm (no slip, so nothing is compensated): a standing robot sags.
    soft = preset_settings("simspark", auto_disable=False, contact_slip_mps_per_n=0.0, global_cfm=5e-3)
    assert not soft.motor_cfm_compensation
    assert _standing_drift(soft)[0] > 0.1


def test_the_slips_cfm_softens_the_contact_normals_in_proportion():
    # Bullet's direct solver has one CFM: the slip's is the normals' too, so a standing robot sinks by about
    # cfm x its weight per contact: 0.65 mm with the preset's 5e-3, 0.13 mm with 7e-4 at ERP 0.6, nothing
    # with the stiff gaitforge contacts. (Not what FC Portugal's get-up trips on: docs/physics.md.)
    stiff = _standing_drift(preset_settings("gaitforge", auto_disable=False))[2]
    preset = _standing_drift(preset_settings("simspark", auto_disable=False))[2]
    small = _standing_drift(preset_settings("simspark", auto_disable=False, contact_slip_mps_per_n=7e-4,
                                            robot_contact_damping_nspm=_damping_for_erp_nspm(0.6)))[2]
    assert 0.0004 < stiff - preset < 0.001
    assert abs(stiff - small) < 0.0002


def test_contact_slip_settings_are_checked():
    assert preset_settings("simspark").solver_cfm == pytest.approx(5e-3)
    assert preset_settings("gaitforge").solver_cfm == pytest.approx(1e-5)
    with pytest.raises(ValueError, match="needs solver=dantzig"):
        PhysicsSettings(solver="pgs", contact_slip_mps_per_n=5e-3)
    with pytest.raises(ValueError, match="unknown physics preset"):
        preset_settings("ode")


# -- gaitforge's pybullet build: friction above Bullet's cap of 10 (scripts/install_pybullet.sh) -------


def _plate_slide_m(mu: float, push_n: float) -> float:
    """A 1 kg plate (0.4 x 0.4 x 0.01 m, too flat to tip) on the ground pushed sideways for 1 s; how far it slid."""
    c = pb.connect(pb.DIRECT)
    try:
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=0.02, constraintSolverType=pb.CONSTRAINT_SOLVER_LCP_DANTZIG,
                                     globalCFM=1e-5, physicsClientId=c)
        ground = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=(5.0, 5.0, 0.5), physicsClientId=c)
        pb.createMultiBody(0.0, ground, basePosition=(0.0, 0.0, -0.5), physicsClientId=c)
        plate = pb.createMultiBody(1.0, pb.createCollisionShape(pb.GEOM_BOX, halfExtents=(0.2, 0.2, 0.005),
                                                                physicsClientId=c),
                                   basePosition=(0.0, 0.0, 0.005), physicsClientId=c)
        pb.changeDynamics(plate, -1, lateralFriction=mu, physicsClientId=c)
        for _ in range(20):
            pb.stepSimulation(physicsClientId=c)
        x0 = pb.getBasePositionAndOrientation(plate, physicsClientId=c)[0][0]
        for _ in range(50):
            pos = pb.getBasePositionAndOrientation(plate, physicsClientId=c)[0]
            pb.applyExternalForce(plate, -1, (push_n, 0.0, 0.0), pos, pb.WORLD_FRAME, physicsClientId=c)
            pb.stepSimulation(physicsClientId=c)
        return abs(pb.getBasePositionAndOrientation(plate, physicsClientId=c)[0][0] - x0)
    finally:
        pb.disconnect(c)


def test_the_installed_pybullet_is_gaitforges_build_whose_friction_may_exceed_10():
    # 150 N against 9.81 N of weight: mu 10 (stock Bullet's cap) lets it slide, mu 100 holds it.
    assert getattr(pb, "GAITFORGE_FRICTION_CAP", 0) == 10000, "run scripts/install_pybullet.sh (make install does)"
    # (Held: under 5 mm of creep, the solver's CFM; slid: metres.)
    assert _plate_slide_m(100.0, 150.0) < 0.005
    assert _plate_slide_m(10.0, 150.0) > 1.0
    assert _plate_slide_m(5.0, 30.0) > 1.0 and _plate_slide_m(5.0, 20.0) < 0.005  # Coulomb below the cap as before


def test_settings_whose_friction_the_installed_pybullet_would_cut_are_refused(monkeypatch):
    from server import world as world_module

    monkeypatch.delattr(pb, "GAITFORGE_FRICTION_CAP", raising=False)  # as with stock pybullet
    assert world_module.friction_cap() == 10.0
    with pytest.raises(world_module.PhysicsBuildError, match="install_pybullet.sh"):
        World(preset_settings("simspark"))
    World(preset_settings("gaitforge")).close()  # mu 1.5: any pybullet runs it
    # The drop-in server says so before binding anything (python -m server then exits 2 with the message).
    from server.app import SimServer
    from server.config import load_settings

    server = SimServer(load_settings(["--profile", "rcssserver3d", "--agent-port", "0", "--monitor-port", "0"], env={}))
    with pytest.raises(world_module.PhysicsBuildError):
        server.bind()
    assert not server._listeners


def _plate_depth_mm(surface_layer: bool, drop_mm: float) -> float:
    """A 1 kg plate dropped from ``drop_mm`` above the ground (1 mm slop); how deep it rests, mm."""
    from server import world as world_module

    c = pb.connect(pb.DIRECT)
    try:
        world_module._use_surface_layer(surface_layer)
        pb.setGravity(0.0, 0.0, -9.81, physicsClientId=c)
        pb.setPhysicsEngineParameter(fixedTimeStep=0.02, constraintSolverType=pb.CONSTRAINT_SOLVER_LCP_DANTZIG,
                                     globalCFM=1e-7, contactSlop=0.001, physicsClientId=c)
        ground = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=(5.0, 5.0, 0.5), physicsClientId=c)
        pb.createMultiBody(0.0, ground, basePosition=(0.0, 0.0, -0.5), physicsClientId=c)
        plate = pb.createMultiBody(1.0, pb.createCollisionShape(pb.GEOM_BOX, halfExtents=(0.2, 0.2, 0.005),
                                                                physicsClientId=c),
                                   basePosition=(0.0, 0.0, 0.005 + drop_mm / 1000.0), physicsClientId=c)
        for _ in range(50):
            pb.stepSimulation(physicsClientId=c)
        return 1000.0 * (0.005 - pb.getBasePositionAndOrientation(plate, physicsClientId=c)[0][2])
    finally:
        world_module._use_surface_layer(False)
        pb.disconnect(c)


def test_the_surface_layer_holds_a_contact_at_its_depth_as_ode_does():
    """Bullet lets a touching body sink to the slop's depth; ODE's surface layer holds it where it
    touched (and corrects only what lies deeper). gaitforge's build switches between the two."""
    from server import world as world_module

    assert world_module.has_ode_surface_layer(), "run scripts/install_pybullet.sh (make install does)"
    bullet, ode = _plate_depth_mm(False, 0.0), _plate_depth_mm(True, 0.0)
    assert 0.8 < bullet < 1.1  # sank to the slop
    assert ode < 0.1  # held where it touched
    # A drop goes deeper than the layer in its landing step in both (ODE makes contacts only once they
    # penetrate), and both correct it back to the layer.
    assert _plate_depth_mm(True, 5.0) == pytest.approx(_plate_depth_mm(False, 5.0), abs=0.01)


def test_ode_surface_layer_needs_gaitforges_build(monkeypatch):
    from server import world as world_module

    monkeypatch.delattr(pb, "gaitforgeSetOdeSurfaceLayer", raising=False)
    with pytest.raises(world_module.PhysicsBuildError, match="surface-layer"):
        World(PhysicsSettings(ode_surface_layer=True))
