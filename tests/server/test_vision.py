"""Vision (server/vision.py): geometry, cone, clipping, noise, training fields, wire text."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nao import field as fld
from nao.model import CAMERA_REL_TORSO_M, nao_model
from nao.spatial import quat_xyzw_to_matrix, yaw_quat_xyzw
from server.vision import (
    ROBOT_MARKERS,
    RobotMarkers,
    VisionConfig,
    VisionPerceptor,
    clip_segment_to_cone,
    polar_of,
)
from simwire import parse_sexp

pytestmark = pytest.mark.fast

NO_NOISE = VisionConfig(add_noise=False)


def facing(model_yaw_deg: float) -> np.ndarray:
    return quat_xyzw_to_matrix(yaw_quat_xyzw(model_yaw_deg))


def markers_of(robot_id: int, team: str | None, unum: int, torso: tuple[float, float, float],
               model_yaw_deg: float) -> RobotMarkers:
    """Marker positions of a robot standing in its build pose."""
    m = nao_model(0)
    rot = facing(model_yaw_deg)
    pts = tuple((n, tuple(np.asarray(torso) + rot @ np.asarray(m.body(n).pos_m))) for n in ROBOT_MARKERS)
    return RobotMarkers(robot_id, team, unum, pts)  # type: ignore[arg-type]


def expected_polar(head: np.ndarray, rot: np.ndarray, point: tuple[float, float, float]) -> tuple[float, float, float]:
    """Independent formula: world -> head frame by projecting on the head axes."""
    rel = np.asarray(point) - head
    x, y, z = rel @ rot[:, 0], rel @ rot[:, 1], rel @ rot[:, 2]
    d = math.sqrt(x * x + y * y + z * z)
    h = math.degrees(math.atan2(y, x)) - 90.0
    h = (h + 180.0) % 360.0 - 180.0
    v = math.degrees(math.asin(z / d))
    return d, h, v


def test_flag_is_seen_where_the_geometry_puts_it_with_noise_off() -> None:
    head = np.array([-3.0, 2.0, 0.55])
    rot = facing(-90.0 + 20.0)  # facing +x, turned 20 deg to the left
    p = VisionPerceptor(NO_NOISE, np.random.default_rng(1)).percept(head, rot, "left", fld.BALL_START_POS_M)
    for name in ("F1R", "G1R", "G2R"):
        seen = p.object(name)
        assert seen is not None, name
        d, h, v = expected_polar(head, rot, fld.landmark(name).pos_m)
        assert seen.dist_m == pytest.approx(d, abs=1e-9)
        assert seen.h_deg == pytest.approx(h, abs=1e-9)
        assert seen.v_deg == pytest.approx(v, abs=1e-9)
    # The left goal and flags are behind the robot.
    assert p.object("F1L") is None and p.object("G1L") is None


def test_reference_example_message_is_reproduced() -> None:
    """simspark-protocol.md 3.8: torso at (-1, 0, 0.4) facing +x, teammate 2 at (1, 1.5)."""
    torso = (-1.0, 0.0, 0.4)
    head = np.asarray(torso) + np.asarray(CAMERA_REL_TORSO_M)
    robots = [markers_of(2, "MyTeam", 2, (1.0, 1.5, 0.4), -90.0), markers_of(1, "MyTeam", 1, torso, -90.0)]
    text = VisionPerceptor(NO_NOISE, np.random.default_rng(0)).percept(head, facing(-90.0), "left",
                                                                       fld.BALL_START_POS_M, robots).sexp()
    for fragment in ("(G2R (pol 16.04 -3.75 0.88))", "(G1R (pol 16.04 3.75 0.88))", "(F1R (pol 18.88 32.01 -1.68))",
                     "(B (pol 1.12 ", "(P (team MyTeam) (id 2) (head (pol 2.50 36.87 0.00)) "
                     "(rlowerarm (pol 2.56 33.23 -1.59)) (llowerarm (pol 2.67 36.75 -1.52)) "
                     "(rfoot (pol 2.54 35.51 -12.03)) (lfoot (pol 2.61 37.52 -11.73)))",
                     "(P (team MyTeam) (id 1) (rlowerarm (pol 0.19 -34.99 -22.56)) (llowerarm (pol 0.19 34.99 -22.56)))",
                     "(L (pol 2.08 -60.00 -15.51) (pol 2.08 60.00 -15.51))",
                     "(L (pol 18.88 -32.01 -1.68) (pol 18.88 32.01 -1.68))",
                     "(L (pol 14.52 11.93 -2.19) (pol 14.52 -11.93 -2.19))",
                     "(L (pol 18.88 32.01 -1.68) (pol 11.56 60.00 -2.75))"):
        assert fragment in text, fragment
    # The own head (d = 0) is never reported.
    assert "(id 1) (head" not in text
    assert text.startswith("(See (G2R") and parse_sexp(text)[0][0] == "See"


def test_static_objects_come_in_scene_order_then_players_then_lines() -> None:
    cfg = VisionConfig(add_noise=False, view_cone_h_deg=360, view_cone_v_deg=360)
    head = np.array([0.0, 0.0, 0.55])
    p = VisionPerceptor(cfg, np.random.default_rng(0)).percept(
        head, facing(-90), "left", (0.5, 0.5, 0.042), [markers_of(3, "T", 7, (2.0, 0.0, 0.4), 0.0)])
    assert [n for n, _ in p.objects] == ["G1L", "G2L", "G2R", "G1R", "F1L", "F2L", "F1R", "F2R", "B"]
    assert len(p.lines) == 21
    expr = parse_sexp(p.sexp())[0]
    kinds = [e[0] for e in expr[1:]]
    first_p, first_l = kinds.index("P"), kinds.index("L")
    assert kinds[:first_p] == [n for n, _ in p.objects] and first_p < first_l
    assert set(kinds[first_l:]) == {"L"}


def test_view_cone_limits_and_near_objects() -> None:
    vp = VisionPerceptor(NO_NOISE, np.random.default_rng(0))
    head = np.array([0.0, 0.0, 0.0])
    rot = np.eye(3)  # facing world +y
    ball_at = {  # ball position -> seen?
        (math.sin(math.radians(59)) * -5, math.cos(math.radians(59)) * 5, 0.0): True,  # 59 deg left
        (math.sin(math.radians(61)) * 5, math.cos(math.radians(61)) * 5, 0.0): False,  # 61 deg right
        (0.0, 5 * math.cos(math.radians(59)), 5 * math.sin(math.radians(59))): True,  # 59 deg up
        (0.0, 5 * math.cos(math.radians(61)), -5 * math.sin(math.radians(61))): False,  # 61 deg down
        (0.0, 0.09, 0.0): False,  # closer than 0.1 m
        (0.0, 0.11, 0.0): True,
    }
    for ball, seen in ball_at.items():
        assert (vp.percept(head, rot, "left", ball).object("B") is not None) == seen, ball


def test_team_less_robots_are_never_seen() -> None:
    vp = VisionPerceptor(NO_NOISE, np.random.default_rng(0))
    robots = [markers_of(1, None, 0, (0.0, 2.0, 0.4), 0.0), markers_of(2, "Them", 4, (0.5, 3.0, 0.4), 0.0)]
    p = vp.percept(np.array([0.0, 0.0, 0.55]), np.eye(3), "left", (0, 0, 0.042), robots)
    assert [(pl.team_name, pl.unum) for pl in p.players] == [("Them", 4)]
    assert [part for part, _ in p.players[0].parts] == list(ROBOT_MARKERS)


@pytest.mark.parametrize("yaw_deg", [-90.0, -60.0, 0.0, 37.0, 145.0])
def test_clipped_line_endpoints_lie_on_the_cone_border(yaw_deg: float) -> None:
    head = np.array([1.0, -2.0, 0.55])
    rot = facing(yaw_deg)
    p = VisionPerceptor(NO_NOISE, np.random.default_rng(0)).percept(head, rot, "left", (0, 0, 0.042))
    assert p.lines
    ends_inside = 0
    true_polars = [expected_polar(head, rot, e) for ln in fld.FIELD_LINES for e in (ln.begin_m, ln.end_m)]
    for a, b in p.lines:
        for end in (a, b):
            assert abs(end.h_deg) <= 60.0 + 1e-6 and abs(end.v_deg) <= 60.0 + 1e-6
            on_border = abs(abs(end.h_deg) - 60.0) < 1e-6 or abs(abs(end.v_deg) - 60.0) < 1e-6
            is_true_end = any(abs(end.dist_m - d) < 1e-6 and abs(end.h_deg - h) < 1e-6 for d, h, _ in true_polars)
            assert on_border or is_true_end, end
            ends_inside += is_true_end
    assert ends_inside >= 1


def test_clip_handles_vertical_cone_below_the_camera() -> None:
    # A line passing right below the camera (head 0.5 m up): the part under the feet is hidden.
    a, b = np.array([0.0, -0.01, -0.5]), np.array([0.0, 3.0, -0.5])
    t0, t1 = clip_segment_to_cone(a, b, 60.0, 60.0)  # type: ignore[misc]
    start = polar_of(a + t0 * (b - a))
    assert start.v_deg == pytest.approx(-60.0, abs=1e-9) and t1 == 1.0
    assert clip_segment_to_cone(np.array([0, -1.0, 0]), np.array([0, -3.0, 0]), 60, 60) is None


def test_noise_is_seeded_and_small() -> None:
    head, rot = np.array([0.0, 0.0, 0.55]), facing(-90)
    truth = VisionPerceptor(NO_NOISE, np.random.default_rng(0)).percept(head, rot, "left", (2.0, 0.0, 0.042))
    noisy_a = VisionPerceptor(VisionConfig(), np.random.default_rng(42)).percept(head, rot, "left", (2.0, 0.0, 0.042))
    noisy_b = VisionPerceptor(VisionConfig(), np.random.default_rng(42)).percept(head, rot, "left", (2.0, 0.0, 0.042))
    other = VisionPerceptor(VisionConfig(), np.random.default_rng(43)).percept(head, rot, "left", (2.0, 0.0, 0.042))
    assert noisy_a.sexp() == noisy_b.sexp()
    assert noisy_a.sexp() != other.sexp() and noisy_a.sexp() != truth.sexp()
    for (name, t), (_, n) in zip(truth.objects, noisy_a.objects):
        # Calibration offset <= 0.0087 m plus ~5 sigma of the measure noise.
        assert abs(n.dist_m - t.dist_m) < 0.01 + 5 * 0.000965 * t.dist_m, name
        assert abs(n.h_deg - t.h_deg) < 5 * 0.148 + 1.0, name


def test_noise_statistics_match_simspark_sigmas() -> None:
    cfg = VisionConfig(calibration_error_m=0.0)  # isolate the per-measure noise
    vp = VisionPerceptor(cfg, np.random.default_rng(7))
    head, rot = np.array([0.0, 0.0, 0.55]), facing(-90)
    truth = polar_of(np.array([0.0, 10.0, 0.042 - 0.55]))
    samples = np.array([[o.dist_m, o.h_deg, o.v_deg] for o in
                        (vp.percept(head, rot, "left", (10.0, 0.0, 0.042)).object("B") for _ in range(3000))])
    assert np.std(samples[:, 0]) == pytest.approx(0.000965 * truth.dist_m, rel=0.1)
    assert np.std(samples[:, 1]) == pytest.approx(0.1480, rel=0.1)
    assert np.std(samples[:, 2]) == pytest.approx(0.1225, rel=0.1)
    assert np.mean(samples[:, 1]) == pytest.approx(truth.h_deg, abs=0.02)


def test_training_fields_are_in_the_team_frame() -> None:
    cfg = VisionConfig(add_noise=False, sense_my_pos=True, sense_my_orien=True, sense_ball_pos=True)
    head = np.array([3.0, -1.0, 0.55])
    left = VisionPerceptor(cfg, np.random.default_rng(0)).percept(head, facing(-90), "left", (1.0, 2.0, 0.042))
    assert left.my_pos_m == pytest.approx((3.0, -1.0, 0.55))
    assert left.my_orien_deg == pytest.approx(0.0, abs=1e-9)  # facing +x = toward the opponent goal
    assert left.ball_pos_m == pytest.approx((1.0, 2.0, 0.042))
    right = VisionPerceptor(cfg, np.random.default_rng(0)).percept(head, facing(90), "right", (1.0, 2.0, 0.042))
    assert right.my_pos_m == pytest.approx((-3.0, 1.0, 0.55))
    assert right.my_orien_deg == pytest.approx(0.0, abs=1e-9)  # facing -x = the right team's attack direction
    assert right.ball_pos_m == pytest.approx((-1.0, -2.0, 0.042))
    text = right.sexp()
    assert "(mypos -3.00 1.00 0.55) (myorien " in text and ") (ballpos -1.00 -2.00 0.04)" in text
    assert text.index("(ballpos") < text.index("(L ")
    assert "mypos" not in VisionPerceptor(NO_NOISE, np.random.default_rng(0)).percept(
        head, facing(-90), "left", (1, 2, 0.042)).sexp()


def test_wide_cone_setting_sees_everything() -> None:
    cfg = VisionConfig(add_noise=False, view_cone_h_deg=360, view_cone_v_deg=360)
    p = VisionPerceptor(cfg, np.random.default_rng(0)).percept(np.array([0, 0, 0.55]), np.eye(3), "left", (0, 0, 0.042))
    assert len(p.objects) == 9 and len(p.lines) == 21
    for ln, (a, b) in zip(fld.FIELD_LINES, p.lines):  # unclipped: the true endpoints
        assert a.dist_m == pytest.approx(float(np.linalg.norm(np.asarray(ln.begin_m) - [0, 0, 0.55])))
        assert b.dist_m == pytest.approx(float(np.linalg.norm(np.asarray(ln.end_m) - [0, 0, 0.55])))


def test_bad_settings_and_inputs_are_rejected() -> None:
    with pytest.raises(ValueError, match="view_cone_h_deg"):
        VisionConfig(view_cone_h_deg=400)
    with pytest.raises(ValueError, match="head_rot"):
        VisionPerceptor(NO_NOISE, np.random.default_rng(0)).percept([0, 0, 0.5], np.eye(2), "left", (0, 0, 0))


def test_quaternion_head_rotation_is_accepted() -> None:
    vp = VisionPerceptor(NO_NOISE, np.random.default_rng(0))
    a = vp.percept([0, 0, 0.55], yaw_quat_xyzw(30.0), "left", (0, 0, 0.042)).sexp()
    b = vp.percept([0, 0, 0.55], facing(30.0), "left", (0, 0, 0.042)).sexp()
    assert a == b


def reference_see(head: np.ndarray, rot: np.ndarray, cfg: VisionConfig, ball: tuple[float, float, float],
                  robots: list[RobotMarkers]) -> str:
    """A noise-free See written the plain way: every point through polar_of, every line through
    clip_segment_to_cone (the perceptor takes shortcuts for speed; this is what they must equal)."""
    def seen(p: np.ndarray):
        pol = polar_of((p - head) @ rot)
        ok = pol.dist_m > cfg.min_dist_m and abs(pol.h_deg) <= cfg.half_h_deg and abs(pol.v_deg) <= cfg.half_v_deg
        return pol if ok else None

    def text(pol) -> str:
        return f"(pol {pol.dist_m:.2f} {pol.h_deg:.2f} {pol.v_deg:.2f})"

    parts = []
    for name, pos in [*((lm.name, lm.pos_m) for lm in fld.STATIC_LANDMARKS), ("B", ball)]:
        pol = seen(np.asarray(pos, dtype=float))
        if pol is not None:
            parts.append(f"({name} {text(pol)})")
    for r in sorted(robots, key=lambda r: r.robot_id):
        body = [f"({n} {text(pol)})" for n, p in r.markers if (pol := seen(np.asarray(p, dtype=float))) is not None]
        if body and r.team_name is not None:
            parts.append(f"(P (team {r.team_name}) (id {r.unum}) {' '.join(body)})")
    for ln in fld.FIELD_LINES:
        a, b = (np.asarray(ln.begin_m) - head) @ rot, (np.asarray(ln.end_m) - head) @ rot
        clip = clip_segment_to_cone(a, b, cfg.half_h_deg, cfg.half_v_deg)
        if clip is not None:
            parts.append(f"(L {text(polar_of(a + clip[0] * (b - a)))} {text(polar_of(a + clip[1] * (b - a)))})")
    return "(See" + "".join(" " + p for p in parts) + ")"


@pytest.mark.parametrize("cone_deg", [120.0, 60.0, 180.0, 360.0])
def test_see_text_matches_the_plain_computation(cone_deg):
    """Random poses all over the field: the perceptor's text equals the plain per-point computation."""
    rng = np.random.default_rng(int(cone_deg))
    cfg = VisionConfig(add_noise=False, view_cone_h_deg=cone_deg, view_cone_v_deg=min(cone_deg, 179.0))
    vp = VisionPerceptor(cfg, np.random.default_rng(0))
    for _ in range(150):
        head = np.array([rng.uniform(-16, 16), rng.uniform(-11, 11), rng.uniform(0.05, 0.6)])
        q = rng.normal(size=4)
        rot = quat_xyzw_to_matrix(q / np.linalg.norm(q))
        ball = (rng.uniform(-15, 15), rng.uniform(-10, 10), 0.042)
        robots = [markers_of(k, "T", k + 1, (rng.uniform(-15, 15), rng.uniform(-10, 10), 0.35), rng.uniform(-180, 180))
                  for k in range(3)]
        expected = reference_see(head, rot, cfg, ball, robots)
        assert vp.percept_sexp(head, rot, "left", ball, robots) == expected
        assert vp.percept(head, rot, "left", ball, robots).sexp() == expected


def test_see_text_and_percept_draw_the_same_noise():
    """percept_sexp (the server's path) and percept().sexp() give the same noisy text from the same seed."""
    head, rot = np.array([-3.0, 1.0, 0.5]), facing(-70.0)
    robots = [markers_of(1, "T", 1, (-1.0, 1.5, 0.35), 10.0)]
    a = VisionPerceptor(VisionConfig(), np.random.default_rng(9))
    b = VisionPerceptor(VisionConfig(), np.random.default_rng(9))
    for _ in range(5):
        assert a.percept_sexp(head, rot, "left", (0.0, 0.0, 0.042), robots, 3) == \
            b.percept(head, rot, "left", (0.0, 0.0, 0.042), robots).sexp(3)
