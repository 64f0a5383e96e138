"""Self-localization from ``See``: the agent's own field pose (x, y, heading) with no server help.

The estimator is an iterated extended Kalman filter on the torso's 2-D pose and velocity
``s = (x_m, y_m, heading_rad, v_right_mps, v_forward_mps)`` in the agent's team frame (heading =
direction of the robot's +y axis, 0 = +x, counter-clockwise positive, as :mod:`nao.spatial`
defines it; the velocity in the robot's level frame):

- **Predict, every cycle** (20 ms): constant velocity, the heading turned by the integrated gyro
  (``GYR`` z). Leg odometry is not used for translation: on this simulation the feet slip and it
  sees about a third of the torso's real travel (measured while walking); it gives the torso
  height and the IMU tilt only.
- **Correct, every vision frame** (every 3rd cycle): each ``See`` polar ``(d m, h deg, v deg)``
  becomes a camera-frame vector, is turned by the head joints (``hj1`` about z, ``hj2`` about x,
  :mod:`nao.model`) and the IMU's torso pitch/roll (:class:`walk_engine.tilt.TiltEstimator`) into
  the torso's level frame, and then enters a Gauss-Newton MAP fit together with the prediction
  (the prior) as its residuals:

  - flags and goal posts (:data:`nao.field.STATIC_LANDMARKS`, known by name): horizontal bearing,
    horizontal range and elevation from the camera;
  - field line segments (:data:`nao.field.FIELD_LINES`, anonymous): each seen segment is
    associated to the field line nearest to it under the current estimate (direction and
    distance gated), and both endpoints' distances to that line and heights above the ground are
    residuals;
  - priors on the torso height (leg odometry) and lean (the IMU), which the fit refines with the pose.

  The Gauss-Newton steps use the residuals' analytic Jacobian (:meth:`_Problem.residuals_and_jacobian`);
  a frame typically takes 3 iterations (about 1.5 ms here, bench/localization_cost.py).

  Measurements whose normalised residual exceeds a gate after the fit are dropped and the fit is
  redone (outliers: a wrong line association, a flag seen through an odd pose); a frame whose fit
  contradicts the prior beyond a chi-square gate is rejected as a whole.
- **(Re)initialisation**: with no estimate yet, or after :data:`KIDNAP_FRAMES` consecutive frames
  whose landmark-only fit is self-consistent but far from the estimate (a beam or a trainer
  move the agent did not see), the pose is re-fitted from the flags and posts alone (at least two,
  closed-form 2-D Procrustes, then Gauss-Newton).

The vision noise it is built for is SimSpark's (server/vision.py): distance sigma 0.0965 % of
the distance, angle sigmas 0.148 deg / 0.1225 deg, a fixed calibration offset of up to 5 mm per
axis, numbers rounded to 2 decimals. Everything is deterministic: no random numbers are drawn.

:class:`VisionLocalizationSource` is the :class:`agent_client.position.PositionSource` view of
it (``estimated = True``), with the torso height and tilt from leg odometry and the IMU.

Measured (bench/localization_walk.py, type 0, 15 m straight walks, torso x-y error every cycle
vs the server's ground truth): see docs/localization.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from agent_client.perception import Perception, Vision
from agent_client.position import LegOdometrySource, TorsoPose
from nao import field as fld
from nao.model import CAMERA_REL_TORSO_M, CYCLE_S, nao_model
from nao.spatial import HEADING_OF_ZERO_YAW_RAD, lean_matrix, normalize_rad, rot_x, rot_y, rot_z

#: Consecutive vision frames that must place the robot elsewhere (consistently) before a re-fit.
KIDNAP_FRAMES = 3
#: Chi-square (3 dof) of a landmark-only fit's distance from the estimate that counts toward a kidnap.
KIDNAP_CHI2 = 40.0
#: Normalised residual above which one measurement is an outlier and dropped.
OUTLIER_SIGMAS = 4.0
#: At most this many measurements of one frame are dropped as outliers.
_MAX_OUTLIERS = 8
#: Chi-square (3 dof) of the fit's move away from the prediction above which a frame is rejected.
PRIOR_GATE_CHI2 = 30.0
#: Above this torso tilt (deg, a fall) the camera model is not trusted: no corrections.
MAX_TILT_FOR_VISION_DEG = 40.0

#: Measurement sigmas: the server's noise plus what the IMU's tilt error and the model add.
_BEARING_SIGMA_RAD = math.radians(0.2)
_BEARING_SIGMA_M = 0.01  # a lateral offset error (calibration, head position) seen at range d
_RANGE_SIGMA_M = 0.01
_RANGE_SIGMA_PER_M = 0.0015
_LINE_SIGMA_M = 0.02
_LINE_SIGMA_PER_M = 0.005
_ELEVATION_SIGMA_RAD = math.radians(0.2)
_LINE_HEIGHT_SIGMA_M = 0.02
#: Prior sigmas of the fit's nuisance parameters: torso height m (leg odometry), pitch and roll rad (the IMU).
_NUISANCE_SIGMA = np.array([0.03, math.radians(6.0), math.radians(6.0)])
#: Process noise per cycle: position m (the torso's sway about the constant velocity), heading rad
#: (a floor and a share of the gyro's turn), acceleration m/s^2 (random walk of the velocity).
_Q_POS_M = 0.003
_Q_ACCEL_MPS2 = 1.0
_Q_HEADING_RAD = math.radians(0.05)
_Q_HEADING_PER_RAD = 0.05
#: Covariance of a fresh (re)initialisation before its first fit: position m, heading rad.
_INIT_SIGMA_M = 5.0
_INIT_SIGMA_HEADING_RAD = math.pi
_INIT_SIGMA_SPEED_MPS = 1.0
#: Velocity sigma of a robot known to stand (after a beam), m/s.
_REST_SIGMA_SPEED_MPS = 0.05

_LM_NAMES = tuple(lm.name for lm in fld.STATIC_LANDMARKS)
_LM_POS3 = {lm.name: np.array(lm.pos_m) for lm in fld.STATIC_LANDMARKS}
_LINE_A = np.array([ln.begin_m[:2] for ln in fld.FIELD_LINES])
_LINE_B = np.array([ln.end_m[:2] for ln in fld.FIELD_LINES])
_LINE_LEN = np.linalg.norm(_LINE_B - _LINE_A, axis=1)
_LINE_DIR = (_LINE_B - _LINE_A) / _LINE_LEN[:, None]
_LINE_NORMAL = np.stack([-_LINE_DIR[:, 1], _LINE_DIR[:, 0]], axis=1)


def _rot2(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


def _yaw_rot2(heading_rad: float) -> np.ndarray:
    """Torso level frame (x right, y forward) -> team frame, 2-D, for a robot with this heading."""
    return _rot2(heading_rad - HEADING_OF_ZERO_YAW_RAD)


def polar_to_camera(pol: np.ndarray) -> np.ndarray:
    """Camera-frame vectors (..., 3) m of ``See`` polars (..., 3) = (distance m, h deg, v deg).

    The inverse of server/vision.py's ``polar_of``: h = 0 is the camera's +y (forward), + left; v + up.
    """
    pol = np.asarray(pol, dtype=float)
    d, h, v = pol[..., 0], np.radians(pol[..., 1] + 90.0), np.radians(pol[..., 2])
    return np.stack([d * np.cos(v) * np.cos(h), d * np.cos(v) * np.sin(h), d * np.sin(v)], axis=-1)


def camera_in_torso(hj1_deg: float, hj2_deg: float, robot_type: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The camera's rotation (3, 3) and position (3,) m in the torso frame, from the head joints.

    The head turns about the neck's z (``hj1``) and then about its x (``hj2``), anchors from
    :mod:`nao.model`. A camera vector ``r`` is ``pos + rot @ r`` in the torso frame.
    """
    model = nao_model(robot_type)
    pan = rot_z(math.radians(hj1_deg))
    head_rel_torso = pan @ rot_x(math.radians(hj2_deg))
    tilt_anchor = np.array(model.joint("hj2").anchor_m)
    pan_anchor = np.array(model.joint("hj1").anchor_m)
    camera = np.array(CAMERA_REL_TORSO_M)
    # Chain: the pan joint turns everything above it about its anchor, the tilt joint the head about its own.
    pos_rel_torso = pan_anchor + pan @ (tilt_anchor - pan_anchor) + head_rel_torso @ (camera - tilt_anchor)
    return head_rel_torso, pos_rel_torso


@dataclass
class VisionObservations:
    """One ``See`` as the fit uses it: camera-frame vectors (m) and the priors on the torso's lean and height.

    ``landmark_cam`` (n, 3) are the flags/posts named in ``landmark_names``; ``line_ends_cam``
    (m, 2, 3) the seen line segments' endpoints. ``head_rot`` (3, 3) / ``camera_pos_m`` (3,): the
    camera in the torso frame (:func:`camera_in_torso`). ``pitch_rad`` / ``roll_rad``: the IMU's
    lean (:class:`walk_engine.tilt.TiltEstimator` conventions), ``torso_z_m``: leg odometry's
    torso height; the fit refines all three (the IMU's lean is degrees off while the robot turns).
    """

    landmark_names: list[str] = field(default_factory=list)
    landmark_cam: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    line_ends_cam: np.ndarray = field(default_factory=lambda: np.zeros((0, 2, 3)))
    head_rot: np.ndarray = field(default_factory=lambda: np.eye(3))
    camera_pos_m: np.ndarray = field(default_factory=lambda: np.array(CAMERA_REL_TORSO_M))
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    torso_z_m: float = 0.35

    @property
    def landmark_world(self) -> np.ndarray:
        """Field positions (n, 3) of the seen landmarks, team frame."""
        return np.array([_LM_POS3[n] for n in self.landmark_names]).reshape(-1, 3)

    def level(self, pitch_rad: float, roll_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """With that lean: (landmarks from the camera (n, 3), line ends from the torso (m, 2, 3), camera (3,)),
        in the torso's level, yaw-aligned frame."""
        lean = lean_matrix(pitch_rad, roll_rad)
        cam_rot = lean @ self.head_rot
        cam_pos = lean @ self.camera_pos_m
        return self.landmark_cam @ cam_rot.T, self.line_ends_cam @ cam_rot.T + cam_pos, cam_pos

    def without_landmarks(self) -> VisionObservations:
        """The same frame with the lines only."""
        return VisionObservations([], np.zeros((0, 3)), self.line_ends_cam, self.head_rot, self.camera_pos_m,
                                  self.pitch_rad, self.roll_rad, self.torso_z_m)

    @classmethod
    def from_vision(cls, vision: Vision, hj1_deg: float = 0.0, hj2_deg: float = 0.0, pitch_rad: float = 0.0,
                    roll_rad: float = 0.0, torso_z_m: float = 0.35, robot_type: int = 0) -> VisionObservations:
        """Convert a parsed ``See``; head joints deg, IMU lean rad and torso height m as the priors."""
        seen = vision.objects_pol
        names = [n for n in _LM_NAMES if n in seen and seen[n].shape == (3,)]
        pol = np.array([seen[n] for n in names], dtype=float).reshape(-1, 3)
        finite = np.isfinite(pol).all(axis=1)  # a number the parser could not read is NaN: that one is left out
        names = [n for n, ok in zip(names, finite, strict=True) if ok]
        lm = polar_to_camera(pol[finite])
        segs = np.array([s for s in vision.lines_pol if s.shape == (2, 3)], dtype=float).reshape(-1, 2, 3)
        ends = polar_to_camera(segs[np.isfinite(segs).all(axis=(1, 2))])
        head_rot, cam_pos = camera_in_torso(hj1_deg, hj2_deg, robot_type)
        return cls(names, lm, ends, head_rot, cam_pos, pitch_rad, roll_rad, torso_z_m)


@dataclass
class FitResult:
    """A Gauss-Newton fit: pose (3,) (x m, y m, heading rad) and its covariance (3, 3) (the lean and height
    marginalised out), the refined (torso height m, pitch rad, roll rad), and what it used."""

    pose: np.ndarray
    cov: np.ndarray
    landmarks_used: int
    lines_used: int
    outliers: int
    #: Chi-square of the pose's move away from the prior (0 without a prior).
    prior_chi2: float
    height_lean: np.ndarray = field(default_factory=lambda: np.zeros(3))


#: Fit parameters q (6,): x m, y m, heading rad, torso height m, pitch rad, roll rad.
_N_PARAMS = 6
#: Generators of the rotations about x and y: d rot_x(a)/da = rot_x(a) @ _SKEW_X, d rot_y(a)/da = rot_y(a) @ _SKEW_Y.
_SKEW_X = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_SKEW_Y = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
#: Added to J^T J before the Gauss-Newton solve: keeps a barely determined direction finite.
_GN_DAMPING = 1e-9 * np.eye(_N_PARAMS)
#: d (nuisance prior residuals) / d (height, pitch, roll): constant.
_NUISANCE_JAC = np.diag(1.0 / _NUISANCE_SIGMA)
#: Field line k is the set of points p with p . normal_k = _LINE_NORMAL_OFFSET[k] (m); the offset along it is
#: p . dir_k - _LINE_DIR_OFFSET[k] (m, 0 at its begin point).
_LINE_NORMAL_OFFSET = (_LINE_A * _LINE_NORMAL).sum(axis=1)
_LINE_DIR_OFFSET = (_LINE_A * _LINE_DIR).sum(axis=1)
#: A seen segment matches a field line only within 12 deg of its direction (unless shorter than 0.4 m).
_LINE_COS_GATE = math.cos(math.radians(12.0))


def _lean_and_derivatives(pitch_rad: float, roll_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`nao.spatial.lean_matrix` (3, 3) and its derivatives (2, 3, 3) by (pitch rad, roll rad).

    lean = rot_x(-pitch) @ rot_y(roll), so d lean/d pitch = -rot_x(-pitch) @ S_x @ rot_y(roll) and
    d lean/d roll = lean @ S_y (S: the generators above).
    """
    rx, ry = rot_x(-pitch_rad), rot_y(roll_rad)
    lean = rx @ ry
    d_lean = np.empty((2, 3, 3))
    np.matmul(-rx @ _SKEW_X, ry, out=d_lean[0])
    np.matmul(lean, _SKEW_Y, out=d_lean[1])
    return lean, d_lean


def _polar_and_derivatives(v: np.ndarray, dv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bearing atan2(v_y, v_x) rad, horizontal range h = |v_xy| m and elevation atan2(v_z, h) rad of
    vectors ``v`` (n, 3), as (3, n), and their derivatives (3, n, 6) from ``dv`` (n, 6, 3) = d v / d q:
    d bearing = (v_x dv_y - v_y dv_x) / h^2, d h = (v_x dv_x + v_y dv_y) / h,
    d elevation = (h dv_z - v_z dh) / (h^2 + v_z^2)."""
    vx, vy, vz = v[:, 0], v[:, 1], v[:, 2]  # (n,) each
    dx, dy, dz = dv[..., 0], dv[..., 1], dv[..., 2]  # (n, 6) each
    h2 = vx * vx + vy * vy
    h = np.sqrt(h2)
    values = np.empty((3, len(v)))
    values[0] = np.arctan2(vy, vx)
    values[1] = h
    values[2] = np.arctan2(vz, h)
    grads = np.empty((3, len(v), _N_PARAMS))
    vx, vy, vz, h, h2 = vx[:, None], vy[:, None], vz[:, None], h[:, None], h2[:, None]
    grads[0] = (vx * dy - vy * dx) / h2
    grads[1] = (vx * dx + vy * dy) / h
    grads[2] = (h * dz - vz * grads[1]) / (h2 + vz * vz)
    return values, grads


@dataclass
class _InUse:
    """The measurements the residuals use now (kept landmarks, matched lines), gathered once per change of
    ``key`` (the keep and match arrays' bytes): n landmarks, k lines with 2 ends each."""

    key: bytes
    lm_torso: np.ndarray  # (n, 3) m, see _Problem.lm_torso
    lm_world: np.ndarray  # (n, 3) m, team frame
    lm_sigma: np.ndarray  # (3, n): bearing rad, range m, elevation rad
    line_ends: np.ndarray  # (2k, 3) m, see _Problem.line_torso
    line_normal: np.ndarray  # (2k, 2) the matched field line's normal, per end
    line_offset: np.ndarray  # (2k,) m, its _LINE_NORMAL_OFFSET
    line_sigma: np.ndarray  # (2k,) m, distance sigma
    line_sigma_z: np.ndarray  # (2k,) m, height sigma


class _Problem:
    """The residuals of one frame (each divided by its sigma) and their Jacobian, as functions of the
    6 parameters q (:data:`_N_PARAMS`). The Jacobian is analytic: the chain rule through the lean,
    the yaw and the polar angles (tests/agent_client/test_localization.py checks it against finite
    differences)."""

    def __init__(self, obs: VisionObservations, prior: np.ndarray | None, prior_cov: np.ndarray | None,
                 use_lines: bool) -> None:
        self.obs = obs
        self.lm_world = obs.landmark_world
        #: Landmark vectors (n, 3) m from the camera, turned into the torso frame (the lean not yet applied).
        self.lm_torso = obs.landmark_cam @ obs.head_rot.T
        lm_level, _, _ = obs.level(obs.pitch_rad, obs.roll_rad)
        rng = np.linalg.norm(lm_level, axis=1)
        #: Sigmas (3, n) of the bearing rad, horizontal range m and elevation rad of each landmark.
        self.lm_sigma = np.stack([_BEARING_SIGMA_RAD + _BEARING_SIGMA_M / np.maximum(rng, 0.3),
                                  _RANGE_SIGMA_M + _RANGE_SIGMA_PER_M * rng,
                                  _ELEVATION_SIGMA_RAD + _BEARING_SIGMA_M / np.maximum(rng, 0.3)])
        self.lm_keep = np.ones(len(rng), dtype=bool)
        self.line_cam = obs.line_ends_cam if use_lines else np.zeros((0, 2, 3))
        #: Seen line ends (m, 2, 3) m from the torso centre, torso frame (the lean not yet applied).
        self.line_torso = self.line_cam @ obs.head_rot.T + obs.camera_pos_m
        dist = np.linalg.norm(self.line_cam, axis=2)
        self.line_sigma = _LINE_SIGMA_M + _LINE_SIGMA_PER_M * dist  # (m, 2)
        self.line_sigma_z = _LINE_HEIGHT_SIGMA_M + _LINE_SIGMA_PER_M * dist
        self.line_gate = (0.25 + 0.05 * dist)[:, :, None]  # (m, 2, 1): association distance gate, m
        self.line_match = np.full(len(self.line_cam), -1)
        self.prior = prior
        self.prior_info_sqrt = None if prior_cov is None else np.linalg.cholesky(np.linalg.inv(prior_cov)).T
        self.nuisance_prior = np.array([obs.torso_z_m, obs.pitch_rad, obs.roll_rad])
        self._last: tuple[bytes, np.ndarray, np.ndarray] | None = None
        self._in_use: _InUse | None = None

    def start(self, pose: np.ndarray) -> np.ndarray:
        return np.concatenate([pose, self.nuisance_prior])

    def _gather(self, key: bytes) -> _InUse:
        keep, matched = self.lm_keep, self.line_match >= 0
        line = np.repeat(self.line_match[matched], 2)  # (2k,) the field line of each end
        self._in_use = _InUse(key, self.lm_torso[keep], self.lm_world[keep], self.lm_sigma[:, keep],
                              self.line_torso[matched].reshape(-1, 3), _LINE_NORMAL[line],
                              _LINE_NORMAL_OFFSET[line], self.line_sigma[matched].ravel(),
                              self.line_sigma_z[matched].ravel())
        return self._in_use

    def associate(self, q: np.ndarray) -> None:
        """Match each seen segment to the nearest field line under ``q`` (-1: none fits)."""
        if not len(self.line_cam):
            return
        level = self.line_torso @ lean_matrix(float(q[4]), float(q[5])).T
        w = level[..., :2] @ _yaw_rot2(float(q[2])).T + q[:2]  # (m, 2 ends, 2) team frame
        perp = np.abs(w @ _LINE_NORMAL.T - _LINE_NORMAL_OFFSET)  # (m, 2, L) distance of each end to each line
        along = w @ _LINE_DIR.T - _LINE_DIR_OFFSET  # (m, 2, L)
        seg = w[:, 1] - w[:, 0]
        seg_len = np.hypot(seg[:, 0], seg[:, 1])
        cos_angle = np.abs(seg @ _LINE_DIR.T) / np.maximum(seg_len, 1e-9)[:, None]  # (m, L)
        ok = (perp < self.line_gate).all(axis=1)
        ok &= ((along > -0.3) & (along < _LINE_LEN + 0.3)).all(axis=1)
        ok &= (cos_angle > _LINE_COS_GATE) | (seg_len < 0.4)[:, None]
        cost = np.where(ok, (perp ** 2).sum(axis=1), np.inf)
        best = np.argmin(cost, axis=1)
        self.line_match = np.where(np.isfinite(cost[np.arange(len(best)), best]), best, -1)

    def residuals_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised residuals r (M,) and their Jacobian d r / d q (M, 6) at parameters ``q`` (6,).

        Rows, in blocks: per kept landmark the bearing, then the horizontal range, then the
        elevation (the camera's view minus the map's direction from the camera; 3 blocks of n);
        per matched line both ends' distances to the field line (2k) and both ends' heights above
        the ground (2k); the pose prior (3, when given); the height and lean prior (3). The last
        answer is kept: asked again at the same q and matches (the fit after the outlier test), it
        is not recomputed; the arrays are shared, do not modify them.
        """
        in_use_key = self.lm_keep.tobytes() + self.line_match.tobytes()
        key = q.tobytes() + in_use_key
        if self._last is not None and self._last[0] == key:
            return self._last[1], self._last[2]
        use = self._in_use if self._in_use is not None and self._in_use.key == in_use_key else self._gather(in_use_key)
        x, y, th, z, pitch, roll = q.tolist()
        t = q[:2]
        rot = _yaw_rot2(th)  # level x-y -> team x-y; d rot/d th = rot @ J = J @ rot, J = [[0, -1], [1, 0]]
        lean, d_lean = _lean_and_derivatives(pitch, roll)  # (3, 3), (2, 3, 3)
        d_lean_t = d_lean.transpose(0, 2, 1)
        n, k = len(use.lm_world), len(use.line_ends) // 2
        n_prior = 0 if self.prior is None or self.prior_info_sqrt is None else 3
        r = np.empty(3 * n + 4 * k + n_prior + 3)
        jac = np.zeros((len(r), _N_PARAMS))
        if n:
            # Rows 0..n-1 of v: the seen o = lean @ head_rot @ m, the camera's view in the level frame
            # (only the lean moves it). Rows n..2n-1: the expected u, the map's landmark p from the
            # camera in the level frame: R^T (p_xy - t) - c_xy and p_z - z - c_z, c = lean @ camera_pos.
            torso, world = use.lm_torso, use.lm_world
            cam = lean @ self.obs.camera_pos_m  # (3,)
            d_cam = d_lean @ self.obs.camera_pos_m  # (2, 3) by pitch, roll
            v = np.empty((2 * n, 3))
            dv = np.zeros((2 * n, _N_PARAMS, 3))
            v[:n] = torso @ lean.T
            dv[:n, 4:] = (torso @ d_lean_t).transpose(1, 0, 2)
            g = (world[:, :2] - t) @ rot  # R^T (p_xy - t), rows (n, 2)
            v[n:, :2] = g - cam[:2]
            v[n:, 2] = world[:, 2] - (z + cam[2])
            du = dv[n:]
            du[:, 0, :2] = -rot[0]  # d(R^T t)/dx = R^T e_x = row 0 of R
            du[:, 1, :2] = -rot[1]
            du[:, 2, 0], du[:, 2, 1] = g[:, 1], -g[:, 0]  # d(R^T)/d th = -J R^T
            du[:, 3, 2] = -1.0
            du[:, 4:] = -d_cam
            values, grads = _polar_and_derivatives(v, dv)  # (3, 2n), (3, 2n, 6)
            diff = values[:, :n] - values[:, n:]  # (3, n): bearing rad, range m, elevation rad
            diff[0] = (diff[0] + math.pi) % (2 * math.pi) - math.pi
            sigma = use.lm_sigma
            r[:3 * n] = (diff / sigma).ravel()
            jac[:3 * n] = ((grads[:, :n] - grads[:, n:]) / sigma[..., None]).reshape(3 * n, _N_PARAMS)
        row = 3 * n
        if k:
            # Each seen line end e (from the torso centre, torso frame; 2k of them) in the team frame:
            # w = R (lean @ e)_xy + t at height (lean @ e)_z + z. Residuals: w . normal - offset of
            # its matched field line, and the height.
            ends = use.line_ends
            level = ends @ lean.T  # (2k, 3)
            d_level = ends @ d_lean_t  # (2, 2k, 3) by pitch, roll
            rel = level[:, :2] @ rot.T  # w - t (2k, 2)
            normal = use.line_normal  # (2k, 2)
            normal_level = normal @ rot  # R^T normal: the normal in the level frame
            sigma_d, sigma_z = use.line_sigma, use.line_sigma_z
            r[row:row + 2 * k] = (((rel + t) * normal).sum(axis=1) - use.line_offset) / sigma_d
            j_perp = jac[row:row + 2 * k]
            j_perp[:, :2] = normal
            j_perp[:, 2] = normal[:, 1] * rel[:, 0] - normal[:, 0] * rel[:, 1]  # normal . J (w - t)
            j_perp[:, 4:] = (d_level[..., :2] * normal_level).sum(axis=2).T
            j_perp /= sigma_d[:, None]
            row += 2 * k
            r[row:row + 2 * k] = (level[:, 2] + z) / sigma_z
            j_height = jac[row:row + 2 * k]
            j_height[:, 3] = 1.0
            j_height[:, 4:] = d_level[..., 2].T
            j_height /= sigma_z[:, None]
            row += 2 * k
        if n_prior:
            assert self.prior is not None and self.prior_info_sqrt is not None
            d = q[:3] - self.prior
            d[2] = normalize_rad(float(d[2]))
            r[row:row + 3] = self.prior_info_sqrt @ d
            jac[row:row + 3, :3] = self.prior_info_sqrt
            row += 3
        r[row:] = (q[3:] - self.nuisance_prior) / _NUISANCE_SIGMA
        jac[row:, 3:] = _NUISANCE_JAC
        self._last = (key, r, jac)
        return r, jac

    def residuals(self, q: np.ndarray) -> np.ndarray:
        """The normalised residuals (M,) alone (:meth:`residuals_and_jacobian` says their order)."""
        return self.residuals_and_jacobian(q)[0]

    def measurement_count(self) -> int:
        return 3 * int(self.lm_keep.sum()) + 4 * int((self.line_match >= 0).sum())

    def drop_worst(self, q: np.ndarray) -> bool:
        """Drop the one landmark or line match with the largest normalised residual if it exceeds the gate."""
        r = self.residuals(q)
        n_lm = int(self.lm_keep.sum())
        lm_worst = np.abs(r[:3 * n_lm]).reshape(3, n_lm).max(axis=0) if n_lm else np.zeros(0)
        matched = np.flatnonzero(self.line_match >= 0)
        k = len(matched)
        line_r = r[3 * n_lm:3 * n_lm + 4 * k]
        line_worst = np.maximum(np.abs(line_r[:2 * k]).reshape(k, 2).max(axis=1),
                                np.abs(line_r[2 * k:]).reshape(k, 2).max(axis=1)) if k else np.zeros(0)
        worst_lm = float(lm_worst.max()) if n_lm else 0.0
        worst_line = float(line_worst.max()) if k else 0.0
        if max(worst_lm, worst_line) <= OUTLIER_SIGMAS:
            return False
        if worst_lm >= worst_line:
            self.lm_keep[np.flatnonzero(self.lm_keep)[int(np.argmax(lm_worst))]] = False
        else:
            self.line_match[matched[int(np.argmax(line_worst))]] = -1
        return True


def _gauss_newton(problem: _Problem, q: np.ndarray, iterations: int, reassociate: bool) -> tuple[np.ndarray,
                                                                                                 np.ndarray]:
    """Minimise the problem's squared residuals from parameters ``q`` (6,); returns (q, J^T J at the optimum)."""
    jtj = np.zeros((_N_PARAMS, _N_PARAMS))
    for it in range(iterations):
        if reassociate and it < 3:
            problem.associate(q)
        r, jac = problem.residuals_and_jacobian(q)
        jtj = jac.T @ jac
        try:
            delta = -np.linalg.solve(jtj + _GN_DAMPING, jac.T @ r)
        except np.linalg.LinAlgError:
            break
        q = q + delta
        q[2] = normalize_rad(float(q[2]))
        if abs(delta[0]) + abs(delta[1]) < 1e-5 and abs(delta[2]) < 1e-6:
            break
    return q, jtj


def fit_pose(obs: VisionObservations, prior: np.ndarray | None = None, prior_cov: np.ndarray | None = None,
             use_lines: bool = True, iterations: int = 8) -> FitResult | None:
    """The MAP pose (3,) of one frame, given a prior pose (3,) and covariance (3, 3) or none.

    The torso height, pitch and roll are fitted too, from their priors in ``obs``. Without a pose
    prior the start comes from the landmarks alone (:func:`landmark_pose`; None when fewer than two
    are seen). None when the fit is under-determined (no measurement, or a singular information matrix).
    """
    start = prior
    if start is None:
        start = landmark_pose(obs)
        if start is None:
            return None
    problem = _Problem(obs, prior, prior_cov, use_lines)
    outliers = 0
    q, _ = _gauss_newton(problem, problem.start(np.array(start, dtype=float)), iterations, reassociate=use_lines)
    # Worst first: one gross error drags the fit, and then its honest neighbours look bad too.
    while outliers < _MAX_OUTLIERS and problem.drop_worst(q):
        outliers += 1
        q, _ = _gauss_newton(problem, q, iterations, reassociate=False)
    q, jtj = _gauss_newton(problem, q, 2, reassociate=False)
    if problem.measurement_count() == 0 or np.linalg.cond(jtj) > 1e12:
        return None
    cov = np.linalg.inv(jtj)[:3, :3]
    pose = q[:3].copy()
    chi2 = 0.0
    if prior is not None and prior_cov is not None:
        d = pose - prior
        d[2] = normalize_rad(float(d[2]))
        chi2 = float(d @ np.linalg.solve(prior_cov, d))
    return FitResult(pose, cov, int(problem.lm_keep.sum()), int((problem.line_match >= 0).sum()), outliers, chi2,
                     q[3:].copy())


def landmark_pose(obs: VisionObservations) -> np.ndarray | None:
    """A pose (3,) from two or more flags/posts alone (the IMU's lean): weighted 2-D Procrustes; None with fewer."""
    n = len(obs.landmark_names)
    if n < 2:
        return None
    o, _, cam_level = obs.level(obs.pitch_rad, obs.roll_rad)
    q = o[:, :2] + cam_level[:2]  # torso-relative, level frame
    p = obs.landmark_world[:, :2]
    w = 1.0 / np.maximum(np.linalg.norm(o[:, :2], axis=1), 0.5) ** 2
    qc, pc = (w @ q) / w.sum(), (w @ p) / w.sum()
    dq, dp = q - qc, p - pc
    cross = float(w @ (dq[:, 0] * dp[:, 1] - dq[:, 1] * dp[:, 0]))
    dot = float(w @ (dq * dp).sum(axis=1))
    if cross == 0.0 and dot == 0.0:
        return None
    angle = math.atan2(cross, dot)
    t = pc - _rot2(angle) @ qc
    return np.array([t[0], t[1], normalize_rad(angle + HEADING_OF_ZERO_YAW_RAD)])


@dataclass
class LocalizerStats:
    """Counters of one localizer since its last reset."""

    vision_frames: int = 0
    corrections: int = 0
    rejected: int = 0
    reinitialisations: int = 0
    landmarks_used: int = 0
    lines_used: int = 0


class VisionLocalizer:
    """The iterated EKF. State (5,): x m, y m, heading rad (team frame), velocity (right, forward) m/s
    in the robot's level frame; ``pose`` (3,) is its first three, None until initialised.

    The motion model is constant velocity (random-walk acceleration) plus the gyro's heading change:
    leg odometry here sees about a third of the torso's real travel (the feet slip), so it is
    not used for translation.
    """

    def __init__(self) -> None:
        self.state: np.ndarray | None = None
        self.cov = self._init_cov()
        self.stats = LocalizerStats()
        self._disagreements = 0

    @staticmethod
    def _init_cov(sigma_m: float = _INIT_SIGMA_M, sigma_heading_rad: float = _INIT_SIGMA_HEADING_RAD) -> np.ndarray:
        return np.diag([sigma_m ** 2, sigma_m ** 2, sigma_heading_rad ** 2, _INIT_SIGMA_SPEED_MPS ** 2,
                        _INIT_SIGMA_SPEED_MPS ** 2])

    @property
    def pose(self) -> np.ndarray | None:
        """(x m, y m, heading rad), team frame; None before the first fix."""
        return None if self.state is None else self.state[:3].copy()

    @property
    def velocity_mps(self) -> np.ndarray | None:
        """Torso velocity (right, forward) (2,) m/s in the robot's level frame; None before the first fix."""
        return None if self.state is None else self.state[3:].copy()

    def reset(self, pose: tuple[float, float, float] | None = None,
              sigma: tuple[float, float] = (0.1, math.radians(15.0))) -> None:
        """Forget the estimate; with ``pose`` (x m, y m, heading rad) start there, at rest, with sigmas (m, rad)."""
        self.stats = LocalizerStats()
        self._disagreements = 0
        if pose is None:
            self.state = None
            self.cov = self._init_cov()
        else:
            self.state = np.array([pose[0], pose[1], pose[2], 0.0, 0.0], dtype=float)
            self.cov = self._init_cov(sigma[0], sigma[1])
            self.cov[3:, 3:] = np.eye(2) * _REST_SIGMA_SPEED_MPS ** 2

    def predict(self, dt_s: float, turn_rad: float) -> None:
        """Advance ``dt_s`` seconds at the estimated velocity, turning by ``turn_rad`` (the gyro's)."""
        if self.state is None:
            return
        th = float(self.state[2])
        rot = _yaw_rot2(th)
        v = self.state[3:]
        step = rot @ v * dt_s
        self.state[:2] += step
        self.state[2] = normalize_rad(th + turn_rad)
        # The velocity is robot-relative: turning with the robot keeps it. Jacobian of the motion:
        f = np.eye(5)
        f[0, 2], f[1, 2] = -step[1], step[0]
        f[0:2, 3:5] = rot * dt_s
        q = np.diag([_Q_POS_M ** 2, _Q_POS_M ** 2, (_Q_HEADING_RAD + _Q_HEADING_PER_RAD * abs(turn_rad)) ** 2,
                     (_Q_ACCEL_MPS2 * dt_s) ** 2, (_Q_ACCEL_MPS2 * dt_s) ** 2])
        self.cov = f @ self.cov @ f.T + q

    def correct(self, obs: VisionObservations) -> FitResult | None:
        """Fold in one vision frame; returns the accepted fit or None (nothing usable, or rejected)."""
        self.stats.vision_frames += 1
        if self.state is None:
            return self._initialise(obs)
        prior = self.state[:3].copy()
        p_pp = self.cov[:3, :3]
        fit = fit_pose(obs, prior, p_pp)
        accepted = fit is not None and fit.prior_chi2 <= PRIOR_GATE_CHI2
        if fit is not None and accepted:
            self._condition_on_pose(fit.pose, fit.cov)
            self.stats.corrections += 1
            self.stats.landmarks_used += fit.landmarks_used
            self.stats.lines_used += fit.lines_used
        else:
            self.stats.rejected += int(fit is not None)
        # Kidnap check, when the frame was rejected or the fit dropped a landmark (the named, reliable
        # measurements): a self-consistent landmark-only fit that the estimate cannot explain, several
        # frames in a row, re-initialises (a move the agent did not see, or a wrong lock-in).
        if len(obs.landmark_names) >= 2 and (not accepted or (fit is not None and
                                                              fit.landmarks_used < len(obs.landmark_names))):
            if self._contradicted_by_landmarks(obs, prior, p_pp):
                self._disagreements += 1
                if self._disagreements >= KIDNAP_FRAMES:
                    self.state = None
                    return self._initialise(obs)
            else:
                self._disagreements = 0
        elif accepted:
            self._disagreements = 0
        return fit if accepted else None

    @staticmethod
    def _contradicted_by_landmarks(obs: VisionObservations, prior: np.ndarray, prior_cov: np.ndarray) -> bool:
        alone = fit_pose(obs, use_lines=False)
        if alone is None or alone.landmarks_used < 2 or alone.outliers:
            return False
        d = alone.pose - prior
        d[2] = normalize_rad(float(d[2]))
        return float(d @ np.linalg.solve(prior_cov + alone.cov, d)) > KIDNAP_CHI2

    def _condition_on_pose(self, pose: np.ndarray, pose_cov: np.ndarray) -> None:
        """The whole state given the pose's posterior (mean (3,), cov (3, 3)) from a fit that used the
        pose part of this state as its prior: the velocity follows through its correlation with the pose."""
        assert self.state is not None
        p = self.cov
        gain = p[:, :3] @ np.linalg.inv(p[:3, :3])  # (5, 3)
        d = pose - self.state[:3]
        d[2] = normalize_rad(float(d[2]))
        self.state = self.state + gain @ d
        self.state[2] = normalize_rad(float(self.state[2]))
        self.cov = p - gain @ p[:3, :] + gain @ pose_cov @ gain.T
        self.cov = 0.5 * (self.cov + self.cov.T)

    def _initialise(self, obs: VisionObservations) -> FitResult | None:
        fit = fit_pose(obs)
        if fit is None or fit.landmarks_used < 2:
            return None
        # Lines join once the landmark start is known: fit again with them from there.
        with_lines = fit_pose(obs, fit.pose, fit.cov * 4.0)
        if with_lines is not None:
            fit = with_lines
        self.state = np.concatenate([fit.pose, np.zeros(2)])
        self.cov = self._init_cov()
        self.cov[:3, :3] = fit.cov
        self._disagreements = 0
        self.stats.reinitialisations += 1
        return fit


class VisionLocalizationSource:
    """ESTIMATE of the torso pose from the agent's own senses: the vision EKF with the gyro, plus the IMU.

    Positions m in the team frame; heading from the localizer; height and tilt from leg odometry
    and the IMU. ``update`` returns None until vision has placed the robot once (two flags or
    posts in one frame). Call :meth:`reset` after a beam or any teleport the agent knows of
    (optionally with the pose it was sent to); one it does not know of is found by the kidnap check.
    """

    name = "ESTIMATED (vision localization + gyro)"
    estimated = True

    def __init__(self, odometry: LegOdometrySource, robot_type: int = 0) -> None:
        self.odometry = odometry
        self.robot_type = robot_type
        self.localizer = VisionLocalizer()
        self.last_fit: FitResult | None = None
        self._started = False

    @classmethod
    def for_robot_type(cls, robot_type: int) -> VisionLocalizationSource:
        """The source with leg odometry of that Nao type's kinematics."""
        from agent_client.position import leg_odometry

        return cls(leg_odometry(robot_type), robot_type)

    def reset(self, pose: tuple[float, float, float] | None = None) -> None:
        """Forget everything; ``pose`` (x m, y m, heading deg) seeds the estimate (e.g. the beam spot)."""
        self.localizer.reset(None if pose is None else (pose[0], pose[1], math.radians(pose[2])))
        self.odometry.reset()
        self.last_fit = None
        self._started = False

    def update(self, perception: Perception) -> TorsoPose | None:
        odo = self.odometry.update(perception)
        gyro_z_dps = float(perception.gyro_dps[2])
        if self._started:
            # The gyro's z (torso frame) integrated; not the odometry's heading, which is ill-defined when tilted.
            self.localizer.predict(CYCLE_S, math.radians(gyro_z_dps) * CYCLE_S if math.isfinite(gyro_z_dps) else 0.0)
        self._started = True
        vision = perception.vision
        if vision is not None and odo.tilt_deg <= MAX_TILT_FOR_VISION_DEG:
            roll_rad, pitch_rad = self.odometry.tilt_rad
            obs = VisionObservations.from_vision(vision, perception.joint_deg.get("hj1", 0.0),
                                                 perception.joint_deg.get("hj2", 0.0), pitch_rad, roll_rad,
                                                 float(odo.pos_m[2]), self.robot_type)
            fit = self.localizer.correct(obs)
            if fit is not None:
                self.last_fit = fit
        pose = self.localizer.pose
        if pose is None:
            return None
        return TorsoPose(np.array([pose[0], pose[1], float(odo.pos_m[2])]), odo.tilt_deg,
                         math.degrees(float(pose[2])))

