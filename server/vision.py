"""SimSpark's RestrictedVisionPerceptor: what one robot's camera reports in ``See``.

Geometry (reference section 3.5): a world point ``p`` is seen from the head
(camera at the head body's centre) as ``rel = R_head^T (p - head_pos) + e``,
where ``e`` is the perceptor's calibration error (drawn once per perceptor from
U(-0.005, 0.005) m per axis, added in the head frame as UP SimSpark does). Then

- ``d = |rel|`` in m,
- ``h = atan2(rel.y, rel.x) - 90`` in degrees, (-180, 180], 0 = straight ahead, + = left,
- ``v = atan2(rel.z, |rel.xy|)`` in degrees, + = up.

An object is reported when ``|h| <= cone_h/2``, ``|v| <= cone_v/2`` and ``d > 0.1``.
Noise (after the cone test): ``d += N(0, 0.0965) * d / 100``, ``h += N(0, 0.1480)``,
``v += N(0, 0.1225)``. With noise off, the calibration error is off too, so a
noise-free ``See`` is exactly the geometry.

Field lines are clipped to the view cone: the reported endpoints are the first
and the last visible point along the segment (on the cone border when the true
endpoint is outside it). gaitforge computes the clip analytically and never
emits ``nan`` (SimSpark's ``acos`` based clip can).

Entry order: the static objects (G1L G2L G2R G1R F1L F2L F1R F2R, then B), one
``P`` group per robot (increasing robot id; SimSpark's order is by memory
address, i.e. arbitrary), then the optional ``mypos``/``myorien``/``ballpos``
training fields, then the lines in field.py order.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from nao import field as fld
from nao.spatial import matrix_heading_rad, normalize_deg, quat_xyzw_to_matrix, to_team_frame, to_team_heading_deg
from simwire.sexp import fmt_fixed

Vec3 = tuple[float, float, float]

#: Marker bodies of a robot that vision reports, in the order SimSpark lists them.
ROBOT_MARKERS: tuple[str, ...] = ("head", "rlowerarm", "llowerarm", "rfoot", "lfoot")


@dataclass(frozen=True)
class VisionConfig:
    """Settings of one vision perceptor (SimSpark's RestrictedVisionPerceptor options)."""

    #: Full horizontal / vertical opening of the view cone in degrees (setViewCones), up to 360.
    view_cone_h_deg: float = 120.0
    view_cone_v_deg: float = 120.0
    #: SimSpark's ``addNoise``: per-measure noise and the calibration offset.
    add_noise: bool = True
    #: Training switches (setSenseMyPos / setSenseMyOrien / setSenseBallPos).
    sense_my_pos: bool = False
    sense_my_orien: bool = False
    sense_ball_pos: bool = False
    #: Report the field lines (``setSenseLine``).
    sense_lines: bool = True
    #: Distance noise sigma in percent of the distance.
    sigma_dist_pct: float = 0.0965
    sigma_h_deg: float = 0.1480
    sigma_v_deg: float = 0.1225
    #: Half-width of the uniform calibration offset per axis, m.
    calibration_error_m: float = 0.005
    #: Objects at this distance or closer are dropped, m.
    min_dist_m: float = 0.1

    def __post_init__(self) -> None:
        for name in ("view_cone_h_deg", "view_cone_v_deg"):
            value = getattr(self, name)
            if not (0.0 < value <= 360.0):
                raise ValueError(f"{name} must be in (0, 360] degrees, got {value!r}")
        for name in ("sigma_dist_pct", "sigma_h_deg", "sigma_v_deg", "calibration_error_m", "min_dist_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")

    @property
    def half_h_deg(self) -> float:
        return self.view_cone_h_deg / 2.0

    @property
    def half_v_deg(self) -> float:
        return self.view_cone_v_deg / 2.0


@dataclass(frozen=True)
class RobotMarkers:
    """One robot as vision sees it: team, number and the world positions of its marker bodies."""

    robot_id: int
    #: Team name from ``init``; ``None`` for a robot without a team (never seen by anybody).
    team_name: str | None
    unum: int
    #: ``(marker name, world position in m)`` in ROBOT_MARKERS order.
    markers: tuple[tuple[str, Vec3], ...]


@dataclass(frozen=True)
class Polar:
    """A point in the camera's polar coordinates: distance m, horizontal and vertical angle deg."""

    dist_m: float
    h_deg: float
    v_deg: float

    def sexp(self, decimals: int = 2) -> str:
        d = decimals
        return f"(pol {fmt_fixed(self.dist_m, d)} {fmt_fixed(self.h_deg, d)} {fmt_fixed(self.v_deg, d)})"


@dataclass
class SeenPlayer:
    team_name: str
    unum: int
    parts: list[tuple[str, Polar]] = field(default_factory=list)


@dataclass
class VisionPercept:
    """Everything one ``See`` reports, already noisy; ``sexp()`` gives the wire text."""

    objects: list[tuple[str, Polar]] = field(default_factory=list)
    players: list[SeenPlayer] = field(default_factory=list)
    my_pos_m: Vec3 | None = None
    my_orien_deg: float | None = None
    ball_pos_m: Vec3 | None = None
    lines: list[tuple[Polar, Polar]] = field(default_factory=list)

    def sexp(self, decimals: int = 2) -> str:
        """``(See (G1L (pol ..)) ... (P (team T) (id N) (head (pol ..)) ..) .. (L (pol ..) (pol ..)) ..)``."""
        d = decimals
        parts: list[str] = [f"({name} {pol.sexp(d)})" for name, pol in self.objects]
        for p in self.players:
            body = " ".join(f"({part} {pol.sexp(d)})" for part, pol in p.parts)
            parts.append(f"(P (team {p.team_name}) (id {p.unum}) {body})")
        if self.my_pos_m is not None:
            parts.append("(mypos " + " ".join(fmt_fixed(c, d) for c in self.my_pos_m) + ")")
        if self.my_orien_deg is not None:
            parts.append(f"(myorien {fmt_fixed(self.my_orien_deg, d)})")
        if self.ball_pos_m is not None:
            parts.append("(ballpos " + " ".join(fmt_fixed(c, d) for c in self.ball_pos_m) + ")")
        parts += [f"(L {a.sexp(d)} {b.sexp(d)})" for a, b in self.lines]
        return "(See" + "".join(" " + p for p in parts) + ")"

    def object(self, name: str) -> Polar | None:
        """The polar coordinates of a static object or the ball (``"B"``), if seen."""
        for n, pol in self.objects:
            if n == name:
                return pol
        return None


def polar_of(rel: np.ndarray) -> Polar:
    """Polar coordinates of a camera-frame vector ``rel`` (3,), m."""
    x, y, z = float(rel[0]), float(rel[1]), float(rel[2])
    d = math.sqrt(x * x + y * y + z * z)
    h = normalize_deg(math.degrees(math.atan2(y, x)) - 90.0)
    v = math.degrees(math.atan2(z, math.hypot(x, y)))
    return Polar(d, h, v)


# Slack on the cone test of clipped points, which lie on the border up to rounding.
_BORDER_EPS_DEG = 1e-6


def clip_segment_to_cone(
    a: np.ndarray, b: np.ndarray, half_h_deg: float, half_v_deg: float
) -> tuple[float, float] | None:
    """Parameters ``(t0, t1)`` in [0, 1] of the first and last visible point of ``a + t (b - a)``.

    ``a`` and ``b`` are camera-frame points (3,), m. Returns ``None`` when no part of
    the segment lies inside the cone. The visible set is found exactly: every root
    of a cone-border equation along the segment (the two planes ``h = +-half_h``,
    the quadric ``|v| = half_v``) splits it into pieces whose midpoints are tested.
    """
    ax, ay, az = float(a[0]), float(a[1]), float(a[2])
    dx, dy, dz = float(b[0]) - ax, float(b[1]) - ay, float(b[2]) - az
    cuts = [0.0, 1.0]
    if half_h_deg < 180.0:
        for phi_deg in (half_h_deg, -half_h_deg):
            # Plane through the z axis at horizontal angle phi: normal (cos phi, sin phi, 0).
            phi = math.radians(phi_deg)
            nx, ny = math.cos(phi), math.sin(phi)
            denom = nx * dx + ny * dy
            if denom != 0.0:
                t = -(nx * ax + ny * ay) / denom
                if 0.0 < t < 1.0:
                    cuts.append(t)
    if half_v_deg < 90.0:
        # |v| = half_v  <=>  tan^2(half_v) (x^2 + y^2) - z^2 = 0, quadratic in t.
        tan2 = math.tan(math.radians(half_v_deg)) ** 2
        qa = tan2 * (dx * dx + dy * dy) - dz * dz
        qb = 2.0 * (tan2 * (ax * dx + ay * dy) - az * dz)
        qc = tan2 * (ax * ax + ay * ay) - az * az
        for t in _quadratic_roots(qa, qb, qc):
            if 0.0 < t < 1.0:
                cuts.append(t)
    cuts.sort()
    limit_h, limit_v = half_h_deg + _BORDER_EPS_DEG, half_v_deg + _BORDER_EPS_DEG
    first: float | None = None
    last = 0.0
    for t0, t1 in zip(cuts, cuts[1:]):
        if t1 - t0 <= 1e-12:
            continue
        tm = 0.5 * (t0 + t1)
        x, y, z = ax + tm * dx, ay + tm * dy, az + tm * dz
        if x == 0.0 and y == 0.0 and z == 0.0:
            continue
        h = normalize_deg(math.degrees(math.atan2(y, x)) - 90.0)
        v = math.degrees(math.atan2(z, math.hypot(x, y)))
        if abs(h) <= limit_h and abs(v) <= limit_v:
            if first is None:
                first = t0
            last = t1
    if first is None:
        return None
    return first, last


def _quadratic_roots(a: float, b: float, c: float) -> list[float]:
    """Real roots of ``a t^2 + b t + c = 0`` (degenerate cases included)."""
    if abs(a) < 1e-15:
        return [] if b == 0.0 else [-c / b]
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return []
    sq = math.sqrt(disc)
    # Numerically stable form.
    q = -0.5 * (b + math.copysign(sq, b))
    roots = [q / a]
    if q != 0.0:
        roots.append(c / q)
    return roots


class VisionPerceptor:
    """The vision perceptor of one robot; keeps its calibration error and noise stream.

    ``rng`` is the perceptor's own numpy Generator: same seed and same calls give
    the same percepts. The calibration error is drawn from it at construction.
    """

    def __init__(self, config: VisionConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        e = config.calibration_error_m
        self.calibration_error_m: np.ndarray = (
            rng.uniform(-e, e, size=3) if config.add_noise else np.zeros(3)
        )
        self._static_names = [lm.name for lm in fld.STATIC_LANDMARKS]
        self._static_pos = np.array([lm.pos_m for lm in fld.STATIC_LANDMARKS], dtype=float)
        self._line_begin = np.array([ln.begin_m for ln in fld.FIELD_LINES], dtype=float)
        self._line_end = np.array([ln.end_m for ln in fld.FIELD_LINES], dtype=float)

    def percept(
        self,
        head_pos_m: Sequence[float],
        head_rot: np.ndarray | Sequence[float],
        team_side: str,
        ball_pos_m: Sequence[float],
        robots: Sequence[RobotMarkers] = (),
    ) -> VisionPercept:
        """Compute one ``See``.

        ``head_pos_m``: camera world position (3,). ``head_rot``: the head body's
        world rotation, a ``(3, 3)`` matrix (columns = head x/y/z axes in the world)
        or an ``(x, y, z, w)`` quaternion. ``team_side``: ``"left"``, ``"right"`` or
        ``"none"`` (flips the training fields for the right team). ``robots``: every
        robot in the observer's world, the observer included (its own parts are seen).
        """
        cfg = self.config
        head = np.asarray(head_pos_m, dtype=float)
        rot = np.asarray(head_rot, dtype=float)
        if rot.shape == (4,):
            rot = quat_xyzw_to_matrix(rot)
        if rot.shape != (3, 3):
            raise ValueError(f"head_rot must be a (3, 3) matrix or an xyzw quaternion, got shape {rot.shape}")
        ball = np.asarray(ball_pos_m, dtype=float)
        out = VisionPercept()

        def to_camera(points: np.ndarray) -> np.ndarray:
            # Row-vector form of R^T (p - head) for an (n, 3) array, plus the calibration offset.
            return (points - head) @ rot + self.calibration_error_m

        # Every reported point is collected first (camera-frame vectors, in output order) so the
        # polar coordinates and the noise are computed in one vectorised pass.
        points: list[np.ndarray] = []

        static_rel = to_camera(np.vstack([self._static_pos, ball[None, :]]))
        for name, rel, seen in zip(self._static_names + [fld.BALL_PERCEPT_NAME], static_rel,
                                   self._visible(static_rel)):
            if seen:
                out.objects.append((name, _PENDING))
                points.append(rel)

        players = [r for r in sorted(robots, key=lambda r: r.robot_id) if r.team_name is not None and r.markers]
        if players:
            marker_rel = to_camera(np.array([pos for r in players for _, pos in r.markers], dtype=float))
            marker_seen = self._visible(marker_rel)
            k = 0
            for robot in players:
                player = SeenPlayer(robot.team_name, robot.unum)  # type: ignore[arg-type]
                for part, _ in robot.markers:
                    if marker_seen[k]:
                        player.parts.append((part, _PENDING))
                        points.append(marker_rel[k])
                    k += 1
                if player.parts:
                    out.players.append(player)

        if cfg.sense_my_pos:
            out.my_pos_m = _vec3(to_team_frame(head, team_side))
        if cfg.sense_my_orien:
            out.my_orien_deg = to_team_heading_deg(math.degrees(matrix_heading_rad(rot)), team_side)
        if cfg.sense_ball_pos:
            out.ball_pos_m = _vec3(to_team_frame(ball, team_side))

        n_lines = 0
        if cfg.sense_lines:
            begins = to_camera(self._line_begin)
            ends = to_camera(self._line_end)
            candidates = self._may_see_lines(begins, ends)
            for a, b in zip(begins[candidates], ends[candidates]):
                clip = clip_segment_to_cone(a, b, cfg.half_h_deg, cfg.half_v_deg)
                if clip is None:
                    continue
                t0, t1 = clip
                points += [a + t0 * (b - a), b if t1 == 1.0 else a + t1 * (b - a)]
                n_lines += 1

        if not points:
            return out
        d, h, v = _polar_arrays(np.array(points))
        if cfg.add_noise:
            noise = self._rng.standard_normal((len(d), 3))
            d = d + noise[:, 0] * cfg.sigma_dist_pct * d / 100.0
            h = h + noise[:, 1] * cfg.sigma_h_deg
            v = v + noise[:, 2] * cfg.sigma_v_deg
        polars = [Polar(float(dd), float(hh), float(vv)) for dd, hh, vv in zip(d, h, v)]
        k = 0
        for i, (name, _) in enumerate(out.objects):
            out.objects[i] = (name, polars[k])
            k += 1
        for player in out.players:
            for i, (part, _) in enumerate(player.parts):
                player.parts[i] = (part, polars[k])
                k += 1
        for _ in range(n_lines):
            out.lines.append((polars[k], polars[k + 1]))
            k += 2
        return out

    def _visible(self, rel: np.ndarray) -> np.ndarray:
        """Boolean mask ``(n,)``: which camera-frame points ``(n, 3)`` are reported (cone and distance)."""
        d, h, v = _polar_arrays(rel)
        cfg = self.config
        return (d > cfg.min_dist_m) & (np.abs(h) <= cfg.half_h_deg) & (np.abs(v) <= cfg.half_v_deg)

    def _may_see_lines(self, begins: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """Cheap reject ``(n,)``: False for lines with both ends beyond the same side plane of a narrow cone."""
        half_h = self.config.half_h_deg
        keep = np.ones(len(begins), dtype=bool)
        if half_h < 90.0:
            sin_h, cos_h = math.sin(math.radians(half_h)), math.cos(math.radians(half_h))
            for sign in (1.0, -1.0):
                # |h| <= half_h  <=>  sin(half_h) y + sign cos(half_h) x >= 0 for both signs.
                fb = sin_h * begins[:, 1] + sign * cos_h * begins[:, 0]
                fe = sin_h * ends[:, 1] + sign * cos_h * ends[:, 0]
                keep &= ~((fb < 0) & (fe < 0))
        return keep


_PENDING = Polar(math.nan, math.nan, math.nan)


def _polar_arrays(rel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance (m), horizontal and vertical angle (deg) of camera-frame points ``(n, 3)``; arrays ``(n,)``."""
    x, y, z = rel[:, 0], rel[:, 1], rel[:, 2]
    d = np.sqrt(x * x + y * y + z * z)
    h = np.degrees(np.arctan2(y, x)) - 90.0  # in (-270, 90]
    h = np.where(h <= -180.0, h + 360.0, h)
    v = np.degrees(np.arctan2(z, np.hypot(x, y)))
    return d, h, v


def _vec3(v: np.ndarray) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))
