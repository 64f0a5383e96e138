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
        return _SeenPoints.of(self).sexp(decimals)

    def object(self, name: str) -> Polar | None:
        """The polar coordinates of a static object or the ball (``"B"``), if seen."""
        for n, pol in self.objects:
            if n == name:
                return pol
        return None


@dataclass
class _SeenPoints:
    """One ``See`` as the perceptor computes it: names in output order and every point's noisy polar.

    ``polar``: (distance m, horizontal and vertical angle deg) of every reported
    point in this order: ``object_names``, then each player's ``part names``, then two rows (start,
    end) per line. :meth:`sexp` writes the wire text straight from it (the server's path, every
    vision cycle of every robot); :meth:`percept` builds the :class:`VisionPercept` objects.
    """

    object_names: list[str]
    #: (team name, unum, part names) of every robot with at least one part seen.
    players: list[tuple[str, int, list[str]]]
    n_lines: int
    polar: list[tuple[float, float, float]]
    my_pos_m: Vec3 | None = None
    my_orien_deg: float | None = None
    ball_pos_m: Vec3 | None = None

    def sexp(self, decimals: int = 2) -> str:
        """The same text as ``self.percept().sexp(decimals)``, written with one ``%`` per point."""
        pol = "(pol %.{0}f %.{0}f %.{0}f)".format(int(decimals))
        texts = [pol % p for p in self.polar]
        parts = [f"({name} {texts[k]})" for k, name in enumerate(self.object_names)]
        k = len(self.object_names)
        for team_name, unum, names in self.players:
            body = " ".join(f"({part} {texts[k + i]})" for i, part in enumerate(names))
            k += len(names)
            parts.append(f"(P (team {team_name}) (id {unum}) {body})")
        d = decimals
        if self.my_pos_m is not None:
            parts.append("(mypos " + " ".join(fmt_fixed(c, d) for c in self.my_pos_m) + ")")
        if self.my_orien_deg is not None:
            parts.append(f"(myorien {fmt_fixed(self.my_orien_deg, d)})")
        if self.ball_pos_m is not None:
            parts.append("(ballpos " + " ".join(fmt_fixed(c, d) for c in self.ball_pos_m) + ")")
        parts += [f"(L {texts[k + 2 * i]} {texts[k + 2 * i + 1]})" for i in range(self.n_lines)]
        return "(See" + "".join(" " + p for p in parts) + ")"

    @classmethod
    def of(cls, percept: VisionPercept) -> _SeenPoints:
        """The points of a :class:`VisionPercept` (so both write their text one way)."""
        pols = [pol for _, pol in percept.objects]
        pols += [pol for p in percept.players for _, pol in p.parts]
        pols += [pol for line in percept.lines for pol in line]
        return cls([name for name, _ in percept.objects],
                   [(p.team_name, p.unum, [part for part, _ in p.parts]) for p in percept.players],
                   len(percept.lines), [(pol.dist_m, pol.h_deg, pol.v_deg) for pol in pols],
                   percept.my_pos_m, percept.my_orien_deg, percept.ball_pos_m)

    def percept(self) -> VisionPercept:
        polars = [Polar(d, h, v) for d, h, v in self.polar]
        out = VisionPercept(my_pos_m=self.my_pos_m, my_orien_deg=self.my_orien_deg, ball_pos_m=self.ball_pos_m)
        out.objects = list(zip(self.object_names, polars))
        k = len(self.object_names)
        for team_name, unum, names in self.players:
            out.players.append(SeenPlayer(team_name, unum, list(zip(names, polars[k:k + len(names)]))))
            k += len(names)
        out.lines = [(polars[k + 2 * i], polars[k + 2 * i + 1]) for i in range(self.n_lines)]
        return out


def polar_of(rel: np.ndarray) -> Polar:
    """Polar coordinates of a camera-frame vector ``rel`` (3,), m."""
    return Polar(*_polar(float(rel[0]), float(rel[1]), float(rel[2])))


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
        self._static_names_and_ball = [lm.name for lm in fld.STATIC_LANDMARKS] + [fld.BALL_PERCEPT_NAME]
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
        return self._see(head_pos_m, head_rot, team_side, ball_pos_m, robots).percept()

    def percept_sexp(self, head_pos_m: Sequence[float], head_rot: np.ndarray | Sequence[float], team_side: str,
                     ball_pos_m: Sequence[float], robots: Sequence[RobotMarkers] = (), decimals: int = 2) -> str:
        """``self.percept(...).sexp(decimals)``, the same text and noise draws, without the objects.

        The server's path: it runs every vision cycle for every robot.
        """
        return self._see(head_pos_m, head_rot, team_side, ball_pos_m, robots).sexp(decimals)

    def _see(self, head_pos_m: Sequence[float], head_rot: np.ndarray | Sequence[float], team_side: str,
             ball_pos_m: Sequence[float], robots: Sequence[RobotMarkers]) -> _SeenPoints:
        """The geometry, cone tests and noise of one ``See`` (arguments as :meth:`percept`).

        One array pass transforms every point into the camera frame and gives its polar
        coordinates; the cone tests, line clips and text then work on plain floats.
        """
        cfg = self.config
        head = np.asarray(head_pos_m, dtype=float)
        rot = np.asarray(head_rot, dtype=float)
        if rot.shape == (4,):
            rot = quat_xyzw_to_matrix(rot)
        if rot.shape != (3, 3):
            raise ValueError(f"head_rot must be a (3, 3) matrix or an xyzw quaternion, got shape {rot.shape}")
        ball = np.asarray(ball_pos_m, dtype=float)
        seen_robots = [r for r in sorted(robots, key=lambda r: r.robot_id) if r.team_name is not None and r.markers]
        world_points = [self._static_pos, ball[None, :]]
        if seen_robots:
            world_points.append(np.array([pos for r in seen_robots for _, pos in r.markers], dtype=float))
        n_points = sum(len(w) for w in world_points)
        if cfg.sense_lines:
            world_points += [self._line_begin, self._line_end]
        # Row-vector form of R^T (p - head) for all points at once, plus the calibration offset; then
        # their polar coordinates in one array pass (about 70 points: plain floats per point cost more).
        rel_array = (np.vstack(world_points) - head) @ rot + self.calibration_error_m
        x, y, z = rel_array[:, 0], rel_array[:, 1], rel_array[:, 2]
        h_arr = np.degrees(np.arctan2(y, x)) - 90.0  # in (-270, 90]
        polars: list[tuple[float, float, float]] = list(zip(
            np.sqrt(x * x + y * y + z * z).tolist(), np.where(h_arr <= -180.0, h_arr + 360.0, h_arr).tolist(),
            np.degrees(np.arctan2(z, np.hypot(x, y))).tolist()))
        rel = rel_array.tolist()

        half_h, half_v, min_d = cfg.half_h_deg, cfg.half_v_deg, cfg.min_dist_m
        polar: list[tuple[float, float, float]] = []  # every reported point, in output order
        object_names = []
        for name, pol in zip(self._static_names_and_ball, polars):
            if pol[0] > min_d and abs(pol[1]) <= half_h and abs(pol[2]) <= half_v:
                object_names.append(name)
                polar.append(pol)
        players: list[tuple[str, int, list[str]]] = []
        k = len(self._static_names_and_ball)
        for robot in seen_robots:
            names = []
            for part, _ in robot.markers:
                pol = polars[k]
                k += 1
                if pol[0] > min_d and abs(pol[1]) <= half_h and abs(pol[2]) <= half_v:
                    names.append(part)
                    polar.append(pol)
            if names:
                players.append((robot.team_name, robot.unum, names))  # type: ignore[arg-type]

        n_lines = 0
        if cfg.sense_lines:
            n = len(self._line_begin)
            inner_h, inner_v = half_h - _INSIDE_MARGIN_DEG, half_v - _INSIDE_MARGIN_DEG
            narrow = half_h < 90.0
            sin_h, cos_h = math.sin(math.radians(half_h)), math.cos(math.radians(half_h))
            for i in range(n_points, n_points + n):
                a, b = rel[i], rel[i + n]
                # Cheap reject: |h| <= half_h <=> sin(half_h) y +- cos(half_h) x >= 0; a line with both
                # ends beyond the same side plane of a narrow cone is out of sight.
                if narrow and ((sin_h * a[1] + cos_h * a[0] < 0 and sin_h * b[1] + cos_h * b[0] < 0)
                               or (sin_h * a[1] - cos_h * a[0] < 0 and sin_h * b[1] - cos_h * b[0] < 0)):
                    continue
                pa, pb = polars[i], polars[i + n]
                if abs(pa[1]) < inner_h and abs(pa[2]) < inner_v and abs(pb[1]) < inner_h and abs(pb[2]) < inner_v:
                    # Both ends well inside: the first and the last visible points are the ends
                    # (the cone's |v| part is not convex, but the ends' pieces are visible).
                    polar += (pa, pb)
                    n_lines += 1
                    continue
                clip = clip_segment_to_cone(a, b, half_h, half_v)
                if clip is None:
                    continue
                t0, t1 = clip
                ax, ay, az = a
                dx, dy, dz = b[0] - ax, b[1] - ay, b[2] - az
                polar.append(_polar(ax + t0 * dx, ay + t0 * dy, az + t0 * dz))
                polar.append(pb if t1 == 1.0 else _polar(ax + t1 * dx, ay + t1 * dy, az + t1 * dz))
                n_lines += 1

        if cfg.add_noise and polar:
            sd, sh, sv = cfg.sigma_dist_pct, cfg.sigma_h_deg, cfg.sigma_v_deg
            noise = self._rng.standard_normal((len(polar), 3)).tolist()
            polar = [(d + nd * sd * d / 100.0, h + nh * sh, v + nv * sv)
                     for (d, h, v), (nd, nh, nv) in zip(polar, noise)]
        out = _SeenPoints(object_names, players, n_lines, polar)
        if cfg.sense_my_pos:
            out.my_pos_m = _vec3(to_team_frame(head, team_side))
        if cfg.sense_my_orien:
            out.my_orien_deg = to_team_heading_deg(math.degrees(matrix_heading_rad(rot)), team_side)
        if cfg.sense_ball_pos:
            out.ball_pos_m = _vec3(to_team_frame(ball, team_side))
        return out


#: A line end this far inside the cone's borders, deg, is inside however its segment is clipped.
_INSIDE_MARGIN_DEG = 1e-6


def _polar(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Distance m, horizontal and vertical angle deg of one camera-frame point (as :func:`polar_of`)."""
    h = math.degrees(math.atan2(y, x)) - 90.0  # in (-270, 90]
    return (math.sqrt(x * x + y * y + z * z), h + 360.0 if h <= -180.0 else h,
            math.degrees(math.atan2(z, math.hypot(x, y))))


def _vec3(v: np.ndarray) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))
