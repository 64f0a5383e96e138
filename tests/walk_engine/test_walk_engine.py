"""The walk: trajectory continuity, left/right symmetry, engine API, determinism."""

import math

import numpy as np
import pytest

from nao.model import ROBOT_TYPES, nao_model
from walk_engine import SensorInput, WalkCommand, WalkEngine, WalkParams
from walk_engine.gait import StepSize, foot_targets, lipm_k, next_phase_start, shift_fraction
from walk_engine.kinematics import leg_ik

pytestmark = pytest.mark.fast

UT_DEFAULT = WalkParams()  # UT's hand-tuned engine defaults: fg >= 0 and fg + fa <= 1
SINE = WalkParams(swing_profile="sine", sine_h_mm=40.0, sine_dh_mm=-5.0, fraction_moving=0.4)
STEPS = [StepSize(40.0, 0.0, 0.0), StepSize(30.0, 25.0, 0.3), StepSize(-20.0, -30.0, -0.5), StepSize()]


def _pos(f):
    return np.array([f.x_mm, f.y_mm, f.z_mm, f.pitch_rad])


@pytest.mark.parametrize("params", [UT_DEFAULT, SINE], ids=["ut", "sine"])
@pytest.mark.parametrize("step", STEPS)
def test_trajectories_are_continuous_across_the_phase_switch(params, step):
    half_sep = 55.0
    k = lipm_k(params.walk_height)
    for left_swing in (True, False):
        end = 0.5
        l_end, r_end, g_end = foot_targets(end, 1.0, left_swing, step, params, half_sep)
        t_new = next_phase_start(end, k)
        l_new, r_new, g_new = foot_targets(t_new, 0.0, not left_swing, step, params, half_sep)
        np.testing.assert_allclose(_pos(l_end), _pos(l_new), atol=1e-9)
        np.testing.assert_allclose(_pos(r_end), _pos(r_new), atol=1e-9)
        assert g_end == pytest.approx(g_new, abs=1e-12)


@pytest.mark.parametrize("params", [UT_DEFAULT, SINE], ids=["ut", "sine"])
def test_trajectories_are_continuous_within_a_step(params):
    step = StepSize(45.0, 20.0, 0.4)
    ts = np.linspace(0.0, 1.0, 4001)
    prev = None
    for th in ts:
        t = -0.5 + th
        left, right, groin = foot_targets(t, th, True, step, params, 55.0)
        cur = np.concatenate([_pos(left), _pos(right), [groin]])
        if prev is not None:
            assert np.max(np.abs(cur - prev)) < 0.5  # mm (or rad) per 1/4000 of a step
        prev = cur


def test_lipm_sway_matches_at_the_switch():
    k = lipm_k(175.0)
    assert shift_fraction(0.0, k) == -1.0
    t_new = next_phase_start(0.5, k)
    assert -0.5 < t_new < 0.0
    assert shift_fraction(t_new, k) == pytest.approx(-shift_fraction(0.5, k))
    assert next_phase_start(2.0, k) == -0.5  # overshoot: plain reset


def _mirror_foot(f):
    return np.array([f.x_mm, -f.y_mm, f.z_mm, f.pitch_rad])


@pytest.mark.parametrize("params", [UT_DEFAULT, SINE], ids=["ut", "sine"])
def test_left_and_right_steps_mirror_each_other(params):
    step = StepSize(40.0, 0.0, 0.0)
    for th in np.linspace(0.0, 1.0, 11):
        t = -0.5 + th
        l1, r1, _ = foot_targets(t, th, True, step, params, 55.0)
        l2, r2, _ = foot_targets(t, th, False, step, params, 55.0)
        np.testing.assert_allclose(_pos(l1), _mirror_foot(r2), atol=1e-9)
        np.testing.assert_allclose(_pos(r1), _mirror_foot(l2), atol=1e-9)
    # side steps and turns mirror with the sign of the command
    l1, r1, g1 = foot_targets(-0.1, 0.4, True, StepSize(20.0, 30.0, 0.4), params, 55.0)
    l2, r2, g2 = foot_targets(-0.1, 0.4, False, StepSize(20.0, -30.0, -0.4), params, 55.0)
    np.testing.assert_allclose(_pos(l1), _mirror_foot(r2), atol=1e-9)
    assert g1 == pytest.approx(g2)


MIRROR_SIGN = {1: 1, 2: -1, 3: 1, 4: 1, 5: 1, 6: -1}  # joint k of the left leg vs the right leg


@pytest.mark.parametrize("robot_type", ROBOT_TYPES)
def test_leg_ik_is_mirror_symmetric(robot_type):
    left, right = leg_ik(robot_type, "left"), leg_ik(robot_type, "right")
    flip = np.diag([-1.0, 1.0, 1.0])
    rng = np.random.default_rng(7)
    for _ in range(50):
        pos = right.hip_m + np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.05, 0.05), -rng.uniform(0.15, 0.2)])
        a = rng.uniform(-0.2, 0.2, 2)
        rot = np.array([[1, 0, 0], [0, math.cos(a[0]), -math.sin(a[0])], [0, math.sin(a[0]), math.cos(a[0])]])
        groin = rng.uniform(-0.5, 0.0)
        qr = right.solve(pos, rot, groin).angles_rad
        ql = left.solve(flip @ pos, flip @ rot @ flip, groin).angles_rad
        for k in range(1, 7):
            assert ql[k - 1] == pytest.approx(MIRROR_SIGN[k] * qr[k - 1], abs=1e-9)


def _run(engine, cmds, meas=None):
    model = nao_model(engine.robot_type)
    meas = dict(meas or {j.perceptor: 0.0 for j in model.joints})
    outs = []
    for c in cmds:
        out = engine.step(c, SensorInput(meas))
        outs.append(out)
        meas = out  # perfect tracking
    return outs


@pytest.mark.parametrize("robot_type", ROBOT_TYPES)
def test_engine_outputs_every_joint_within_limits(robot_type):
    engine = WalkEngine(robot_type, UT_DEFAULT)
    model = nao_model(robot_type)
    cmds = [WalkCommand()] * 10 + [WalkCommand(1.0, 0.3, -0.5)] * 100
    for out in _run(engine, cmds):
        assert set(out) == set(model.joint_names)
        for j in model.joints:
            assert j.min_deg <= out[j.perceptor] <= j.max_deg
        assert 0.0 <= engine.phase < 1.0
        assert np.linalg.norm(engine.phase_vector) == pytest.approx(1.0)
        assert engine.support_foot in ("left", "right", "both")
    assert engine.walking and engine.step_size.x_mm > 0


def test_engine_phase_support_and_stop():
    engine = WalkEngine(0, UT_DEFAULT)
    assert engine.support_foot == "both"
    supports, phases = [], []
    for _ in range(60):
        _run(engine, [WalkCommand(0.5, 0.0, 0.0)])
        supports.append(engine.support_foot)
        phases.append(engine.phase)
    assert {"left", "right", "both"} <= set(supports)
    # the phase runs forward through the cycle (one wrap per two steps)
    wraps = sum(1 for a, b in zip(phases, phases[1:]) if b < a)
    assert 1 <= wraps <= 2
    # a zero command stops after 0.5 s: 25 cycles walking in place, then standing
    _run(engine, [WalkCommand()] * 24)
    assert engine.walking
    _run(engine, [WalkCommand()] * 2)
    assert not engine.walking and engine.support_foot == "both"


def test_standing_is_symmetric_and_feet_below_hips():
    engine = WalkEngine(0, UT_DEFAULT)
    out = _run(engine, [WalkCommand()] * 30)[-1]
    for k in range(1, 7):
        assert out[f"llj{k}"] == pytest.approx(MIRROR_SIGN[k] * out[f"rlj{k}"], abs=1e-6)
    assert out["rlj4"] < -30.0  # knees bent at walk_height 175 mm on a 220 mm leg


def test_engine_is_deterministic_and_reset_restores_the_start():
    cmds = [WalkCommand()] * 5 + [WalkCommand(1.0, 0.0, 0.2)] * 50
    a = _run(WalkEngine(0, UT_DEFAULT), cmds)
    e = WalkEngine(0, UT_DEFAULT)
    b = _run(e, cmds)
    assert a == b
    e.reset()
    assert _run(e, cmds) == a


def test_changed_params_take_over_at_the_next_step_switch():
    faster = UT_DEFAULT.replace(max_step_size_x=80.0, step_height=35.0, phase_length=0.3)
    ref, changed = WalkEngine(0, UT_DEFAULT), WalkEngine(0, UT_DEFAULT)
    walk = [WalkCommand(1.0, 0.0, 0.0)] * 5
    assert _run(ref, walk) == _run(changed, walk)
    changed.change_params(faster)
    assert changed.params == UT_DEFAULT and changed.next_params == faster  # the step in progress keeps its set
    meas_ref = meas_new = dict.fromkeys(nao_model(0).joint_names, 0.0)
    switched_at = None
    for k in range(40):
        out_ref = ref.step(WalkCommand(1.0, 0.0, 0.0), SensorInput(meas_ref))
        out_new = changed.step(WalkCommand(1.0, 0.0, 0.0), SensorInput(meas_new))
        meas_ref, meas_new = out_ref, out_new
        if switched_at is None and not ref._left_swing:  # the first (left) step has ended
            switched_at = k
        if switched_at is None:
            assert out_new == out_ref and changed.params == UT_DEFAULT
        elif k == switched_at:
            assert changed.params == faster  # the new step took the waiting set
        elif k > switched_at + 2:
            assert out_new != out_ref
    assert switched_at is not None and switched_at > 0
    standing = WalkEngine(0, UT_DEFAULT)
    standing.change_params(faster)  # standing: at once
    assert standing.params == faster and standing.next_params == faster


def test_tilt_feedback_moves_the_feet_forward_when_leaning_forward():
    engine = WalkEngine(0, UT_DEFAULT.replace(pid_tilt=0.5, pid_com_x=0.0, pid_com_y=0.0))
    meas = {j.perceptor: 0.0 for j in nao_model(0).joints}
    level = engine.step(WalkCommand(), SensorInput(meas))
    engine.reset()
    lean = engine.step(WalkCommand(), SensorInput(meas, torso_pitch_rad=0.2))
    assert lean["rlj3"] > level["rlj3"] + 1.0  # hip flexes: the foot goes forward


def test_gyro_rate_terms_add_k_times_the_tilt_rate_to_the_ankles_and_hips():
    # d roll/dt = +w_y, d pitch/dt = -w_x (walk_engine.tilt); k in s, so k x rate is an angle in rad.
    rates = UT_DEFAULT.replace(balance_hip_roll_rate=0.05, balance_ankle_roll_rate=-0.1, balance_ankle_pitch_rate=0.08)
    meas = {j.perceptor: 0.0 for j in nao_model(0).joints}
    gyro_dps = np.array([30.0, -20.0, 5.0])
    plain = WalkEngine(0, UT_DEFAULT).step(WalkCommand(), SensorInput(meas, gyro_dps=gyro_dps))
    damped = WalkEngine(0, rates).step(WalkCommand(), SensorInput(meas, gyro_dps=gyro_dps))
    roll_rate, pitch_rate = math.radians(-20.0), -math.radians(30.0)
    for s in ("l", "r"):
        assert damped[f"{s}lj2"] - plain[f"{s}lj2"] == pytest.approx(math.degrees(0.05 * roll_rate))
        assert damped[f"{s}lj6"] - plain[f"{s}lj6"] == pytest.approx(math.degrees(-0.1 * roll_rate))
        assert damped[f"{s}lj5"] - plain[f"{s}lj5"] == pytest.approx(math.degrees(0.08 * pitch_rate))
    still = WalkEngine(0, rates).step(WalkCommand(), SensorInput(meas, gyro_dps=np.array([math.nan, 0.0, 0.0])))
    assert still == plain  # a bad gyro reading adds nothing
    assert WalkEngine(0, rates).step(WalkCommand(), SensorInput(meas)) == plain  # no rate, no change


def test_bad_commands_are_rejected():
    with pytest.raises(ValueError):
        WalkCommand(1.5, 0.0, 0.0)
    with pytest.raises(ValueError):
        WalkCommand(math.nan, 0.0, 0.0)
    assert WalkCommand(1.0 + 1e-12, 0.0, 0.0).vx == 1.0


def test_engine_servo_uses_the_set_gain_and_remembers_the_pending_command():
    p = UT_DEFAULT.replace(servo_gain=0.3, servo_prediction=1.0)
    engine = WalkEngine(0, p)
    meas = {j.perceptor: 0.0 for j in nao_model(0).joints}
    targets = dict.fromkeys(meas, 0.0)
    targets["rlj3"] = 10.0
    first = engine.servo(targets, meas)
    assert first["rle3"] == pytest.approx(3.0)  # 0.3 (rad/s)/deg x 10 deg
    second = engine.servo(targets, meas)  # the first command (3 rad/s) is still pending
    assert second["rle3"] == pytest.approx(0.3 * (10.0 - math.degrees(3.0) * 0.02))
    assert set(first) == set(nao_model(0).effector_names)


def test_non_finite_sensors_do_not_poison_the_targets():
    engine = WalkEngine(0, UT_DEFAULT)
    meas = {j.perceptor: 0.0 for j in nao_model(0).joints}
    _run(engine, [WalkCommand(0.5, 0.0, 0.0)] * 5)
    bad = dict(meas)
    bad["rlj3"] = math.nan
    out = engine.step(WalkCommand(0.5, 0.0, 0.0), SensorInput(bad, torso_pitch_rad=math.nan))
    assert all(math.isfinite(v) for v in out.values())


def test_line_hold_turn_steers_back_onto_the_line() -> None:
    """The one line-hold law of the walk test and the gait task: toward the line, clipped, NaN-safe."""
    import math

    from walk_engine.steering import line_hold_turn

    kw = {"heading_gain": 1.0, "line_gain_rad_per_m": 0.5, "max_correction_rad": math.radians(20.0)}
    assert line_hold_turn(0.0, 0.0, 0.0, **kw) == 0.0
    assert line_hold_turn(0.2, 0.0, 0.0, **kw) < 0.0  # left of a +x line: turn right
    assert line_hold_turn(-0.2, 0.0, 0.0, **kw) > 0.0
    far = line_hold_turn(10.0, 0.0, 0.0, **kw)
    assert far == pytest.approx(-math.radians(20.0))  # the correction is clipped
    assert line_hold_turn(0.0, 0.0, 3.0, **kw) == 1.0  # a big heading error saturates the command
    assert line_hold_turn(0.0, float("nan"), 0.0, turn0=0.3, **kw) == 0.3
    # A line heading +y, robot on it facing +x: turn left by the 90 deg error, saturated.
    assert line_hold_turn(0.0, 0.0, math.pi / 2, **kw) == 1.0


def test_line_hold_rate_term_damps_and_heading_rate_cancels_one_gait_cycle_of_sway() -> None:
    """The hold's rate term opposes the turning, and HeadingRate averages a window (sway cancelled, wrap-safe)."""
    import math

    from walk_engine.steering import HeadingRate, line_hold_turn

    kw = {"heading_gain": 1.0, "line_gain_rad_per_m": 0.5, "max_correction_rad": math.radians(20.0)}
    assert line_hold_turn(0.0, 0.0, 0.0, heading_rate_rps=0.5, rate_gain_s=0.2, **kw) == pytest.approx(-0.1)
    assert line_hold_turn(0.0, 0.1, 0.0, heading_rate_rps=-0.5, rate_gain_s=0.2, **kw) == pytest.approx(0.0)
    assert line_hold_turn(0.0, 0.0, 0.0, heading_rate_rps=0.5, **kw) == 0.0  # no gain, no rate term
    assert line_hold_turn(0.0, 0.0, 0.0, heading_rate_rps=math.nan, rate_gain_s=0.2, **kw) == 0.0

    rate = HeadingRate(10)
    # 0.3 rad/s of turning plus a 5 Hz, 0.05 rad sway (period: 10 cycles of 20 ms), across +-pi.
    headings = [math.pi - 0.5 + 0.3 * 0.02 * k + 0.05 * math.sin(2 * math.pi * k / 10) for k in range(60)]
    rates = [rate.update(math.remainder(h, 2 * math.pi)) for h in headings]
    assert all(math.isnan(r) for r in rates[:10])
    assert rates[10:] == pytest.approx([0.3] * 50, abs=1e-9)
    assert math.isnan(rate.update(math.nan)) and math.isnan(rate.update(0.0))  # a gap restarts the window
    with pytest.raises(ValueError, match="window_cycles"):
        HeadingRate(0)


def test_late_step_catchup_finds_a_step_on_old_commands_and_makes_it_up():
    from walk_engine.servo import late_step_catchup

    model = nao_model(0)
    dt = 0.02
    rng = np.random.default_rng(0)
    due = {j.effector: float(v) for j, v in zip(model.joints, rng.uniform(-2.0, 2.0, len(model.joints)))}
    stale = {j.effector: float(v) for j, v in zip(model.joints, rng.uniform(-2.0, 2.0, len(model.joints)))}
    before = {j.perceptor: 0.0 for j in model.joints}

    def moved_by(rps: dict[str, float], noise_deg: float = 0.0) -> dict[str, float]:
        return {j.perceptor: math.degrees(rps[j.effector]) * dt + float(rng.normal(0.0, noise_deg)) for j in model.joints}

    # The step ran on time: nothing to make up, even with some motor error.
    assert late_step_catchup(before, moved_by(due, 0.02), due, stale) is None
    # The step ran on the previous command: the difference comes back, per effector.
    catchup = late_step_catchup(before, moved_by(stale, 0.02), due, stale)
    assert catchup is not None
    assert catchup == pytest.approx({e: due[e] - stale[e] for e in due})
    # Two commands too alike to tell apart, or a bad reading: nothing.
    assert late_step_catchup(before, moved_by(due), due, due) is None
    bad = moved_by(stale) | {"hj1": math.nan}
    assert late_step_catchup(before, bad, due, stale) is None


def test_engine_servo_makes_up_a_late_step_only_when_asked():
    joints = nao_model(0).joints
    rest = {j.perceptor: 0.0 for j in joints}
    targets = [rest | {"rlj3": a, "llj3": -a} for a in (10.0, -10.0, 10.0, -10.0)]

    def fourth_command(catchup: float) -> tuple[dict[str, float], list[dict[str, float]], int]:
        engine = WalkEngine(0, UT_DEFAULT.replace(servo_gain=0.2, servo_late_catchup=catchup))
        sent = [engine.servo(t, rest) for t in targets[:3]]
        # The step just measured should have run on sent[1]; it ran on sent[0] (sent[1] came late).
        late = {j.perceptor: math.degrees(sent[0][j.effector]) * 0.02 for j in joints}
        return engine.servo(targets[3], late), sent, engine.late_steps_caught

    plain, sent, caught = fourth_command(0.0)
    assert caught == 0
    made_up, _, caught = fourth_command(1.0)
    assert caught == 1
    vmax = {j.effector: j.max_speed_rps for j in joints}
    for e in ("rle3", "lle3"):  # the difference comes on top, within the joint's speed limit
        assert made_up[e] == pytest.approx(max(-vmax[e], min(vmax[e], plain[e] + sent[1][e] - sent[0][e])))
    assert made_up["rle3"] != pytest.approx(plain["rle3"])
