"""agent_client.localization: the vision EKF on synthetic See frames (the server's own vision code makes
them, noise included), and while walking over localhost against ground truth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent_client import localization
from agent_client.localization import (
    KIDNAP_FRAMES,
    VisionLocalizationSource,
    VisionLocalizer,
    VisionObservations,
    fit_pose,
    landmark_pose,
    polar_to_camera,
)
from agent_client.perception import Vision, parse_perception
from agent_client.walk_test import WalkTestConfig, run_trial
from nao.spatial import lean_matrix, rot_x, rot_z
from server.vision import VisionConfig, VisionPerceptor, polar_of


def _see(x: float, y: float, heading_deg: float, *, pitch_rad: float = 0.0, roll_rad: float = 0.0,
         hj1_deg: float = 0.0, hj2_deg: float = 0.0, seed: int = 0, noise: bool = True) -> Vision:
    """What the server's vision reports for a torso at (x, y, 0.35) with that heading, lean and head."""
    torso_rot = rot_z(math.radians(heading_deg) - math.pi / 2) @ lean_matrix(pitch_rad, roll_rad)
    head_rot = torso_rot @ rot_z(math.radians(hj1_deg)) @ rot_x(math.radians(hj2_deg))
    head_pos = np.array([x, y, 0.35]) + torso_rot @ np.array([0.0, 0.0, 0.15]) + head_rot @ np.array([0, 0, 0.005])
    percept = VisionPerceptor(VisionConfig(add_noise=noise), np.random.default_rng(seed)).percept(
        head_pos, head_rot, "left", (0.0, 0.0, 0.042))
    vision = parse_perception(percept.sexp(2)).vision
    assert vision is not None
    return vision


def _obs(vision: Vision, pitch_rad: float = 0.0, roll_rad: float = 0.0, hj1_deg: float = 0.0,
         hj2_deg: float = 0.0) -> VisionObservations:
    return VisionObservations.from_vision(vision, hj1_deg, hj2_deg, pitch_rad, roll_rad, torso_z_m=0.35)


def _pose_error(pose: np.ndarray, x: float, y: float, heading_deg: float) -> tuple[float, float]:
    """(x-y distance m, |heading error| deg)."""
    dh = (math.degrees(pose[2]) - heading_deg + 180.0) % 360.0 - 180.0
    return math.hypot(pose[0] - x, pose[1] - y), abs(dh)


CASES = [  # x, y, heading deg, pitch rad, roll rad, hj1 deg, hj2 deg
    (-14.0, -3.0, 0.0, 0.1, 0.02, 0.0, 0.0),
    (-5.0, 2.0, 30.0, 0.05, -0.03, 20.0, 10.0),
    (3.0, -7.0, 170.0, 0.0, 0.0, -40.0, -20.0),
    (0.5, 0.5, 90.0, 0.1, 0.0, 0.0, 0.0),
    (10.0, 6.0, -120.0, -0.05, 0.04, 60.0, 30.0),
]


@pytest.mark.fast
def test_polar_to_camera_inverts_the_servers_polar():
    for rel in ([0.3, 2.0, -0.4], [-5.0, 1.0, 0.2], [0.0, -3.0, 1.0], [4.0, 0.0, -0.5]):
        pol = polar_of(np.array(rel))
        np.testing.assert_allclose(polar_to_camera(np.array([pol.dist_m, pol.h_deg, pol.v_deg])), rel, atol=1e-9)


@pytest.mark.fast
@pytest.mark.parametrize("case", CASES)
def test_fit_from_one_noisy_frame_is_within_centimetres(case):
    x, y, heading, pitch, roll, hj1, hj2 = case
    obs = _obs(_see(x, y, heading, pitch_rad=pitch, roll_rad=roll, hj1_deg=hj1, hj2_deg=hj2), pitch, roll, hj1, hj2)
    assert len(obs.landmark_names) >= 2
    fit = fit_pose(obs)  # no prior: landmarks start it, lines join
    assert fit is not None
    dist_m, dh_deg = _pose_error(fit.pose, x, y, heading)
    assert dist_m < 0.03 and dh_deg < 0.5
    # A prior 0.4 m and 6 deg off is pulled in; the lines are associated.
    prior = np.array([x + 0.3, y - 0.25, math.radians(heading + 6.0)])
    fit = fit_pose(obs, prior, np.diag([0.25, 0.25, 0.05]))
    assert fit is not None and fit.lines_used >= 3
    dist_m, dh_deg = _pose_error(fit.pose, x, y, heading)
    assert dist_m < 0.03 and dh_deg < 0.5


@pytest.mark.fast
def test_a_wrong_imu_lean_and_height_are_fitted_away():
    """The IMU's lean is degrees off while the robot turns; the fit refines it from the lines and elevations."""
    x, y, heading, pitch, roll = -5.0, 0.0, 40.0, 0.08, -0.04
    vision = _see(x, y, heading, pitch_rad=pitch, roll_rad=roll)
    obs = _obs(vision, pitch + math.radians(6.0), roll - math.radians(5.0))
    obs.torso_z_m = 0.39
    fit = fit_pose(obs, np.array([x + 0.1, y - 0.1, math.radians(heading + 2.0)]), np.diag([0.04, 0.04, 0.005]))
    assert fit is not None
    dist_m, dh_deg = _pose_error(fit.pose, x, y, heading)
    assert dist_m < 0.03 and dh_deg < 0.5
    height_m, pitch_fit, roll_fit = fit.height_lean
    assert height_m == pytest.approx(0.35, abs=0.02)
    assert pitch_fit == pytest.approx(pitch, abs=math.radians(1.0)) and roll_fit == pytest.approx(roll, abs=math.radians(1.0))


@pytest.mark.fast
def test_geometry_errors_break_the_fit():
    """The head joints and the lean matter: ignoring them gives a clearly wrong pose (the test can fail)."""
    x, y, heading, pitch, roll, hj1, hj2 = CASES[4]
    vision = _see(x, y, heading, pitch_rad=pitch, roll_rad=roll, hj1_deg=hj1, hj2_deg=hj2, noise=False)
    fit = fit_pose(_obs(vision))  # head turned 60 deg, taken as straight
    assert fit is None or _pose_error(fit.pose, x, y, heading)[1] > 30.0


@pytest.mark.fast
def test_lines_alone_hold_the_pose_given_a_prior_and_one_landmark_is_not_enough_to_start():
    x, y, heading = -5.0, 2.0, 30.0
    obs = _obs(_see(x, y, heading))
    lines_only = obs.without_landmarks()
    assert landmark_pose(lines_only) is None and fit_pose(lines_only) is None
    fit = fit_pose(lines_only, np.array([x + 0.2, y + 0.1, math.radians(heading - 3.0)]),
                   np.diag([0.1, 0.1, 0.01]))
    assert fit is not None and fit.landmarks_used == 0
    dist_m, dh_deg = _pose_error(fit.pose, x, y, heading)
    assert dist_m < 0.05 and dh_deg < 1.0
    one = VisionObservations(obs.landmark_names[:1], obs.landmark_cam[:1])
    assert landmark_pose(one) is None


@pytest.mark.fast
def test_a_wrong_landmark_is_dropped_as_an_outlier():
    x, y, heading = -14.0, -3.0, 0.0
    obs = _obs(_see(x, y, heading))
    assert len(obs.landmark_names) == 4
    obs.landmark_cam[1] = obs.landmark_cam[1] * 1.3  # 30 % too far: a bad reading
    fit = fit_pose(obs, np.array([x, y, 0.0]), np.diag([0.04, 0.04, 0.01]))
    assert fit is not None and fit.outliers >= 1 and fit.landmarks_used == 3
    assert _pose_error(fit.pose, x, y, heading)[0] < 0.03


def _random_frames(count: int, seed: int) -> list[tuple[VisionObservations, np.ndarray]]:
    """``count`` noisy frames of random poses, leans and head angles that show two or more landmarks and
    three or more lines, each with its true parameters (6,) (x m, y m, heading rad, height m, pitch rad, roll rad)."""
    rng = np.random.default_rng(seed)
    frames: list[tuple[VisionObservations, np.ndarray]] = []
    while len(frames) < count:
        x, y, heading = rng.uniform(-13.0, 13.0), rng.uniform(-9.0, 9.0), rng.uniform(-180.0, 180.0)
        pitch, roll = rng.uniform(-0.12, 0.12), rng.uniform(-0.06, 0.06)
        hj1, hj2 = rng.uniform(-60.0, 60.0), rng.uniform(-20.0, 20.0)
        obs = _obs(_see(x, y, heading, pitch_rad=pitch, roll_rad=roll, hj1_deg=hj1, hj2_deg=hj2,
                        seed=len(frames)), pitch, roll, hj1, hj2)
        if len(obs.landmark_names) >= 2 and len(obs.line_ends_cam) >= 3:
            frames.append((obs, np.array([x, y, math.radians(heading), 0.35, pitch, roll])))
    return frames


@pytest.mark.fast
def test_analytic_jacobian_matches_finite_differences():
    """The fit's Jacobian (bearing/range/elevation of landmarks, line distances and heights, priors) equals
    central differences of its residuals, away from the optimum too (a wrong sign or frame fails this)."""
    rng = np.random.default_rng(5)
    for obs, truth in _random_frames(4, seed=11):
        pitch, roll = truth[4], truth[5]
        lean, d_lean = localization._lean_and_derivatives(pitch, roll)
        np.testing.assert_allclose(lean, lean_matrix(pitch, roll), atol=1e-15)
        problem = localization._Problem(obs, truth[:3] + [0.1, -0.1, 0.05], np.diag([0.04, 0.04, 0.01]), True)
        problem.associate(problem.start(truth[:3]))
        assert (problem.line_match >= 0).sum() >= 2
        for _ in range(3):
            q = truth + rng.normal(0.0, [0.05, 0.05, 0.02, 0.01, 0.02, 0.02])
            r, jac = problem.residuals_and_jacobian(q)
            assert jac.shape == (len(r), 6)
            numeric = np.empty_like(jac)
            for k in range(6):
                step = np.zeros(6)
                step[k] = 1e-6
                numeric[:, k] = (problem.residuals(q + step) - problem.residuals(q - step)) / 2e-6
            np.testing.assert_allclose(jac, numeric, rtol=1e-5, atol=1e-6 * np.abs(numeric).max())


class _NumericJacobianProblem(localization._Problem):
    """The fit's problem with the Jacobian by forward differences of its residuals (the implementation before
    the analytic one): the reference the analytic fit is compared with."""

    def residuals_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = super().residuals_and_jacobian(q)[0].copy()
        jac = np.empty((len(r), 6))
        for k, h in enumerate([1e-5, 1e-5, 1e-6, 1e-5, 1e-6, 1e-6]):
            step = np.zeros(6)
            step[k] = h
            jac[:, k] = (super().residuals_and_jacobian(q + step)[0] - r) / h
        return r, jac


@pytest.mark.fast
def test_fit_with_analytic_jacobian_equals_the_numeric_jacobian_fit(monkeypatch):
    """Same frames, same priors: the analytic-Jacobian fit lands where the finite-difference one does, with the
    same covariance, matches and outliers."""
    cases = []
    for obs, truth in _random_frames(4, seed=23):
        prior = truth[:3] + [0.2, -0.15, math.radians(4.0)]
        cases += [(obs, None, None, True), (obs, prior, np.diag([0.09, 0.09, 0.01]), True), (obs, None, None, False)]
    fast = [fit_pose(obs, prior, cov, use_lines=lines) for obs, prior, cov, lines in cases]
    monkeypatch.setattr(localization, "_Problem", _NumericJacobianProblem)
    reference = [fit_pose(obs, prior, cov, use_lines=lines) for obs, prior, cov, lines in cases]
    for a, b in zip(fast, reference, strict=True):
        assert a is not None and b is not None
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-6)
        np.testing.assert_allclose(a.height_lean, b.height_lean, atol=1e-6)
        np.testing.assert_allclose(a.cov, b.cov, rtol=1e-3, atol=1e-12)
        assert (a.landmarks_used, a.lines_used, a.outliers) == (b.landmarks_used, b.lines_used, b.outliers)
        assert a.prior_chi2 == pytest.approx(b.prior_chi2, rel=1e-4, abs=1e-6)


@pytest.mark.fast
def test_filter_follows_a_walk_coasts_without_vision_and_refinds_itself_after_a_teleport():
    loc = VisionLocalizer()
    assert loc.pose is None
    loc.correct(_obs(_see(-14.0, -3.0, 0.0)))  # no estimate yet: the frame initialises it
    assert loc.pose is not None and _pose_error(loc.pose, -14.0, -3.0, 0.0)[0] < 0.03
    # Walk +x at 0.9 m/s: a vision frame every 3rd cycle, the gyro says no turn.
    x = -14.0
    for k in range(150):
        x += 0.9 * 0.02
        loc.predict(0.02, 0.0)
        if k % 3 == 2:
            loc.correct(_obs(_see(x, -3.0, 0.0, seed=k)))
    assert _pose_error(loc.pose, x, -3.0, 0.0)[0] < 0.03
    assert loc.velocity_mps is not None and loc.velocity_mps[1] == pytest.approx(0.9, abs=0.1)
    # No vision for 0.5 s: it coasts on the velocity, less sure.
    sigma_before = math.sqrt(loc.cov[0, 0])
    for _ in range(25):
        x += 0.9 * 0.02
        loc.predict(0.02, 0.0)
    assert _pose_error(loc.pose, x, -3.0, 0.0)[0] < 0.1 and math.sqrt(loc.cov[0, 0]) > sigma_before
    # Teleported 5 m away without being told: after a few frames it is back on the true pose.
    for k in range(KIDNAP_FRAMES + 1):
        loc.predict(0.06, 0.0)
        loc.correct(_obs(_see(2.0, 4.0, -20.0, seed=100 + k)))
    assert loc.stats.reinitialisations == 2
    assert _pose_error(loc.pose, 2.0, 4.0, -20.0)[0] < 0.1


@pytest.mark.fast
def test_a_confident_wrong_start_is_corrected_by_the_landmarks():
    """Told it stands 0.2 m and 20 deg from where it does (a bad beam guess), with a tight sigma."""
    loc = VisionLocalizer()
    loc.reset((-13.8, -3.2, math.radians(20.0)), sigma=(0.05, math.radians(3.0)))
    for k in range(3 * (KIDNAP_FRAMES + 2)):
        loc.predict(0.02, 0.0)
        if k % 3 == 2:
            loc.correct(_obs(_see(-14.0, -3.0, 0.0, seed=k)))
    assert loc.pose is not None
    dist_m, dh_deg = _pose_error(loc.pose, -14.0, -3.0, 0.0)
    assert dist_m < 0.03 and dh_deg < 0.5


@pytest.mark.fast
def test_source_from_wire_perceptions_is_deterministic():
    def frame(k: int) -> str:
        see = _see(-10.0 + 0.01 * k, 1.0, 10.0, seed=k).objects_pol
        body = " ".join(f"({n} (pol {p[0]:.2f} {p[1]:.2f} {p[2]:.2f}))" for n, p in see.items())
        return (f"(time (now {k * 0.02:.2f}))(GYR (n torso) (rt 0 0 0))(ACC (n torso) (a 0 0 9.81))"
                f"(HJ (n hj1) (ax 0))(HJ (n hj2) (ax 0))(See {body})")

    runs = []
    for _ in range(2):
        src = VisionLocalizationSource.for_robot_type(0)
        assert src.estimated
        poses = [src.update(parse_perception(frame(k))) for k in range(0, 30, 3)]
        runs.append(np.array([[*p.pos_m[:2], p.heading_deg] for p in poses if p is not None]))
    assert len(runs[0]) == 10
    np.testing.assert_array_equal(runs[0], runs[1])
    x_m, y_m, heading_deg = runs[0][-1]
    assert _pose_error(np.array([x_m, y_m, math.radians(heading_deg)]), -9.73, 1.0, 10.0)[0] < 0.05


def test_estimate_while_walking_matches_ground_truth(server_factory):
    """A 4 m walk over localhost, steered on the estimate; every cycle compared to the GT perceptor.

    Bounds are looser than issue 11's targets (median 0.1 m, p95 0.25 m; measured about 0.01 / 0.02 m),
    so the test is not flaky, but a broken estimator (a wrong frame, a lag, a lost fix) fails them.
    """
    srv = server_factory("--sync", "--no-real-time", "--ground-truth", "--beam-noise", "--seed", "3")
    result = run_trial(WalkTestConfig(distance_m=4.0, timeout_s=30.0), srv.host, srv.agent_port, 1)
    assert result.steering_estimated and "vision" in result.steering_source
    assert not result.estimated and "GT" in result.position_source
    assert not result.fell and result.reached
    assert len(result.loc_errors_m) > 150
    assert result.loc_error_median_m is not None and result.loc_error_median_m < 0.05
    assert result.loc_error_p95_m is not None and result.loc_error_p95_m < 0.12
    assert result.max_drift_m < 0.3


@pytest.mark.fast
def test_shaking_accelerometer_does_not_tilt_the_estimate():
    """Type 2's walk shakes ACC (30-40 m/s^2, or 7 m/s^2 sideways); the gated tilt filter keeps an upright robot upright."""
    src = VisionLocalizationSource.for_robot_type(2)
    for k in range(300):
        acc = "0 0 9.81" if k % 3 == 0 else ("2.0 7.3 31.8" if k % 3 == 1 else "0 -5.7 3.7")
        gyro = "0 0 200" if k % 2 else "0 0 -200"  # a yaw jitter that integrates to nothing
        src.update(parse_perception(f"(GYR (n torso) (rt 0 0 {gyro.split()[2]}))(ACC (n torso) (a {acc}))"))
    roll_rad, pitch_rad = src.odometry.tilt_rad
    assert abs(math.degrees(roll_rad)) < 2.0 and abs(math.degrees(pitch_rad)) < 2.0
