"""Walking to a field pose: a go-to-pose controller from the agent's pose estimate to walk commands.

A small state machine in the style of UT Austin Villa's and FC Portugal's "go to" skills:

- **far** (farther than :attr:`TargetWalkConfig.near_enter_m`): face the target and walk
  forward; while the heading error is large, turn on the spot first (hysteresis between
  :attr:`~TargetWalkConfig.walk_below_deg` and :attr:`~TargetWalkConfig.turn_above_deg`).
- **near**: omnidirectional approach. The translation is a P controller on the target's offset
  in the robot's frame (forward, sideways, backwards or a mix); the heading target blends from
  the heading the robot had when it came near (facing the target, when it came from far) to the
  final heading as the distance shrinks. Large heading errors are turned out on the spot.
- **at target**: stand (command 0) once position and heading are inside the arrive tolerances;
  the robot walks again only when the estimate leaves the larger leave tolerances (hysteresis:
  no dithering at the edge).

Limits that keep the walk engine's default parameters on their feet (measured on gaitforge's
server, type 0, docs/walk_engine.md "Walking to a target"):

- the turn command is small (:attr:`~TargetWalkConfig.max_turn`), and only a little of it
  (:attr:`~TargetWalkConfig.max_turn_while_walking`) is mixed with translation: turning while
  stepping forward or backwards slips, turns the wrong way and, from about 0.2, falls;
- backwards and sideways steps are capped below full command, and their mix is kept inside an
  ellipse (backwards plus sideways at 0.6 each fell);
- every command component moves at most :attr:`~TargetWalkConfig.ramp_per_cycle` per 20 ms cycle.

Poses come from any :class:`agent_client.position.PositionSource` (the agent's own estimate,
:class:`agent_client.localization.VisionLocalizationSource`, in normal use); commands are
fractions of the walk engine's maximum step sizes, as :class:`walk_engine.WalkCommand` takes.
Headings are the team frame's: 0 = +x, counter-clockwise positive (:mod:`nao.spatial`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from agent_client.position import PositionSource, TorsoPose
from nao.spatial import normalize_deg
from walk_engine.steering import LINE_HOLD, HeadingRate, damped_turn

if TYPE_CHECKING:
    from agent_client.agent import NaoAgent
    from agent_client.perception import Perception


@dataclass(frozen=True)
class TargetPose:
    """A field pose to walk to, team frame: metres, and the final heading in deg (None: any)."""

    x_m: float
    y_m: float
    heading_deg: float | None = None

    def __post_init__(self) -> None:
        values = (self.x_m, self.y_m) + (() if self.heading_deg is None else (self.heading_deg,))
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"target pose values must be finite, got {self}")


class Phase(enum.Enum):
    FAR = "far"
    NEAR = "near"
    AT_TARGET = "at_target"


@dataclass(frozen=True)
class TargetWalkConfig:
    """Gains, limits and tolerances of :class:`TargetWalkController` (units in the names)."""

    #: Ground speed per unit of command (measured, type 0 defaults): turns desired speeds into commands.
    forward_mps_per_command: float = 0.78
    backward_mps_per_command: float = 0.79
    side_mps_per_command: float = 0.27
    turn_dps_per_command: float = 33.0
    #: Command limits (fractions of the maximum step sizes).
    max_forward: float = 1.0
    max_backward: float = 0.6
    max_side: float = 0.8
    max_turn: float = 0.3
    #: The turn mixed with any translation (heading hold), and the translation below which turning is free.
    max_turn_while_walking: float = 0.05
    turning_on_spot_below: float = 0.05
    #: Largest change of each command component per cycle (acceleration limit).
    ramp_per_cycle: float = 0.03
    #: Far <-> near hysteresis, m.
    near_enter_m: float = 1.5
    far_enter_m: float = 2.0
    #: Far: walk forward while the heading error to the target is below walk_below_deg, turn on the
    #: spot once it exceeds turn_above_deg.
    walk_below_deg: float = 10.0
    turn_above_deg: float = 25.0
    #: Near: turn on the spot (no translation) while the heading error exceeds this.
    near_turn_first_deg: float = 20.0
    #: Near: desired speed per metre of offset (m/s per m), and its cap (m/s).
    position_gain_per_s: float = 1.2
    max_approach_mps: float = 0.5
    #: Turn command per radian of heading error.
    heading_gain_per_rad: float = 1.0
    #: Near: the heading blends from the approach heading to the final one over at least this
    #: distance, m. Over the robot's own few cm (a turn on the spot) the blend weight jumped between
    #: 0 and 1 with every step's sway, and the wanted heading with it, between start and final.
    heading_blend_min_m: float = 0.5
    #: Rate damping of the heading control: turn -= gain x heading rate (rad/s), the rate measured over
    #: a window of cycles (walk_engine.steering.HeadingRate). The walk turns through a lag (the engine's
    #: turn-step smoothing, about 0.7 s) at up to 60 deg/s, so the heading term alone overshoots.
    heading_rate_gain_s: float = LINE_HOLD.rate_gain_s
    heading_rate_window_cycles: int = LINE_HOLD.rate_window_cycles
    #: At target: entered inside arrive_*, left outside leave_*.
    arrive_m: float = 0.07
    arrive_deg: float = 3.0
    leave_m: float = 0.15
    leave_deg: float = 6.0


@dataclass(frozen=True)
class WalkCommandFractions:
    """(vx forward, vy left, turn counter-clockwise), each in [-1, 1]."""

    vx: float = 0.0
    vy: float = 0.0
    turn: float = 0.0


def _clip(v: float, lo: float, hi: float) -> float:
    return min(hi, max(lo, v))


class TargetWalkController:
    """Pose estimate in, walk command out, once per cycle: :meth:`update`.

    ``target`` may be changed with :meth:`set_target`; :meth:`reset` forgets the state (after a
    beam or a fall). Without a pose (not localized yet) the command is to stand.
    """

    def __init__(self, target: TargetPose, config: TargetWalkConfig | None = None) -> None:
        self.config = config or TargetWalkConfig()
        self.target = target
        self.reset()

    def reset(self) -> None:
        self.phase: Phase | None = None
        self._heading_rate = HeadingRate(self.config.heading_rate_window_cycles)
        self._heading_rate_rps = math.nan
        self._turning_on_spot = True
        self._approach_heading_deg: float | None = None
        self._approach_distance_m = 0.0
        self.command = WalkCommandFractions()

    def set_target(self, target: TargetPose) -> None:
        self.target = target
        self.reset()

    @property
    def arrived(self) -> bool:
        return self.phase is Phase.AT_TARGET

    def errors(self, pose: TorsoPose) -> tuple[float, float | None]:
        """(distance m, final heading error deg or None) of ``pose`` from the target."""
        dist = math.hypot(self.target.x_m - float(pose.pos_m[0]), self.target.y_m - float(pose.pos_m[1]))
        if self.target.heading_deg is None:
            return dist, None
        return dist, normalize_deg(self.target.heading_deg - pose.heading_deg)

    def update(self, pose: TorsoPose | None) -> WalkCommandFractions:
        """The ramped command for this cycle's pose estimate."""
        if pose is None or not math.isfinite(pose.heading_deg):
            return self._ramp(WalkCommandFractions())
        self._heading_rate_rps = self._heading_rate.update(math.radians(pose.heading_deg))
        self._next_phase(pose)
        if self.phase is Phase.FAR:
            wanted = self._far(pose)
        elif self.phase is Phase.NEAR:
            wanted = self._near(pose)
        else:
            wanted = WalkCommandFractions()
        return self._ramp(wanted)

    # -- states ---------------------------------------------------------------------------------
    def _next_phase(self, pose: TorsoPose) -> None:
        c = self.config
        dist, heading_err = self.errors(pose)
        heading_off = 0.0 if heading_err is None else abs(heading_err)
        previous = self.phase
        if self.phase is None:
            self.phase = Phase.FAR if dist > c.near_enter_m else Phase.NEAR
        elif self.phase is Phase.FAR and dist < c.near_enter_m:
            self.phase = Phase.NEAR
        elif self.phase is Phase.NEAR and dist > c.far_enter_m:
            self.phase = Phase.FAR
        if self.phase is Phase.NEAR and dist < c.arrive_m and heading_off < c.arrive_deg:
            self.phase = Phase.AT_TARGET
        elif self.phase is Phase.AT_TARGET and (dist > c.leave_m or heading_off > c.leave_deg):
            self.phase = Phase.NEAR if dist < c.far_enter_m else Phase.FAR
        if self.phase is Phase.NEAR and previous is not Phase.NEAR:
            # The heading to blend from: the one the robot has now (facing the target, from far).
            self._approach_heading_deg = pose.heading_deg
            self._approach_distance_m = max(dist, c.arrive_m)
        if self.phase is not previous:
            self._turning_on_spot = True

    def _far(self, pose: TorsoPose) -> WalkCommandFractions:
        c = self.config
        dx, dy = self.target.x_m - float(pose.pos_m[0]), self.target.y_m - float(pose.pos_m[1])
        error_deg = normalize_deg(math.degrees(math.atan2(dy, dx)) - pose.heading_deg)
        if self._turning_on_spot and abs(error_deg) < c.walk_below_deg:
            self._turning_on_spot = False
        elif not self._turning_on_spot and abs(error_deg) > c.turn_above_deg:
            self._turning_on_spot = True
        turn = self._turn(error_deg)
        if self._turning_on_spot:
            return WalkCommandFractions(0.0, 0.0, turn)
        speed_mps = min(c.position_gain_per_s * math.hypot(dx, dy), c.max_forward * c.forward_mps_per_command)
        return WalkCommandFractions(speed_mps / c.forward_mps_per_command, 0.0, turn)

    def _near(self, pose: TorsoPose) -> WalkCommandFractions:
        c = self.config
        dist, _ = self.errors(pose)
        start = self._approach_heading_deg if self._approach_heading_deg is not None else pose.heading_deg
        final = self.target.heading_deg if self.target.heading_deg is not None else start
        # 1 at the distance where the robot came near, 0 at the target.
        weight = _clip(dist / max(self._approach_distance_m, c.heading_blend_min_m), 0.0, 1.0)
        wanted_heading = final + weight * normalize_deg(start - final)
        error_deg = normalize_deg(wanted_heading - pose.heading_deg)
        turn = self._turn(error_deg)
        if self._turning_on_spot and abs(error_deg) < 0.5 * c.near_turn_first_deg:
            self._turning_on_spot = False
        elif not self._turning_on_spot and abs(error_deg) > c.near_turn_first_deg:
            self._turning_on_spot = True
        if self._turning_on_spot and dist < c.near_enter_m:
            return WalkCommandFractions(0.0, 0.0, turn)
        # Offset in the robot's frame: forward along the heading, left 90 deg from it.
        h = math.radians(pose.heading_deg)
        dx, dy = self.target.x_m - float(pose.pos_m[0]), self.target.y_m - float(pose.pos_m[1])
        forward_m = dx * math.cos(h) + dy * math.sin(h)
        left_m = -dx * math.sin(h) + dy * math.cos(h)
        speed_mps = min(c.position_gain_per_s * dist, c.max_approach_mps)
        scale = speed_mps / dist if dist > 1e-9 else 0.0
        per_fwd = c.forward_mps_per_command if forward_m >= 0 else c.backward_mps_per_command
        vx = forward_m * scale / per_fwd
        vy = left_m * scale / c.side_mps_per_command
        return WalkCommandFractions(vx, vy, turn)

    def _turn(self, error_deg: float) -> float:
        """Turn command for a heading error (deg): proportional, damped by the heading rate."""
        c = self.config
        return damped_turn(math.radians(error_deg), c.heading_gain_per_rad, self._heading_rate_rps, c.heading_rate_gain_s)

    # -- limits ---------------------------------------------------------------------------------
    def limit(self, wanted: WalkCommandFractions) -> WalkCommandFractions:
        """The safe command nearest ``wanted``: per-axis caps (direction kept), the backwards-sideways
        ellipse, and the turn allowed with that much translation."""
        c = self.config
        vx_cap = c.max_forward if wanted.vx >= 0 else c.max_backward
        scale = min(1.0, vx_cap / abs(wanted.vx) if wanted.vx else 1.0,
                    c.max_side / abs(wanted.vy) if wanted.vy else 1.0)
        vx, vy = wanted.vx * scale, wanted.vy * scale
        norm = math.hypot(vx / vx_cap, vy / c.max_side)
        if norm > 1.0:
            vx, vy = vx / norm, vy / norm
        translation = max(abs(vx), abs(vy))
        turn_cap = c.max_turn if translation < c.turning_on_spot_below else c.max_turn_while_walking
        return WalkCommandFractions(vx, vy, _clip(wanted.turn, -turn_cap, turn_cap))

    def _ramp(self, wanted: WalkCommandFractions) -> WalkCommandFractions:
        target = self.limit(wanted)
        step = self.config.ramp_per_cycle
        last = self.command
        self.command = self.limit(WalkCommandFractions(
            last.vx + _clip(target.vx - last.vx, -step, step),
            last.vy + _clip(target.vy - last.vy, -step, step),
            last.turn + _clip(target.turn - last.turn, -step, step),
        ))
        return self.command


#: Above this torso tilt (deg) the robot is falling or down: the controller restarts from standing.
FALLEN_TILT_DEG = 45.0


class TargetWalker:
    """Glue for :meth:`agent_client.agent.NaoAgent.run`: pose estimate -> controller -> ``set_command``.

    ``on_cycle(agent, perception)`` updates ``source`` with every perception, steers, and returns
    True (keep running); :attr:`pose` is the latest estimate, :attr:`arrived` the controller's.
    """

    def __init__(self, source: PositionSource, controller: TargetWalkController) -> None:
        self.source = source
        self.controller = controller
        self.pose: TorsoPose | None = None

    @property
    def arrived(self) -> bool:
        return self.controller.arrived

    def on_cycle(self, agent: NaoAgent, perception: Perception) -> bool:
        pose = self.source.update(perception)
        if pose is not None:
            self.pose = pose
        if self.pose is not None and self.pose.tilt_deg > FALLEN_TILT_DEG:
            self.controller.reset()
            agent.set_command(0.0, 0.0, 0.0)
            return True
        cmd = self.controller.update(self.pose)
        agent.set_command(cmd.vx, cmd.vy, cmd.turn)
        return True
