"""Measure (and optionally CMA-tune) the walk engine against the server's World, in-process.

No sockets: the walk engine drives ``server.world.World`` directly, emulating
what an agent sees over the wire:

* the server's action delay: the command computed from the perception after
  step k acts in step k + 2 (simspark-protocol.md 4.2);
* an agent-side tilt estimate from ACC/GYR (walk_engine.tilt.TiltEstimator);
* the UT velocity servo (walk_engine.servo.servo_velocities, gain 0.15).

Beam like the server: torso at z 0.4, model yaw -90 (facing +x), all joints 0;
then ``--settle`` s of the walk's stand pose; then walk with ``--command`` and a
heading hold (turn = -gain x yaw error, ground truth as UT's optimisation uses).
Each trial perturbs the start (beam yaw +-``--yaw-noise`` deg, default 2, settle time
+0..0.3 s) from ``--seed`` so trials differ; same seed + parameters -> same numbers.

Closer to the 15 m walk test (agent_client.walk_test: SimSpark's beam noise of +-10 deg, a line
hold steered on the agent's own estimate): ``--yaw-noise 10``, ``--line-gain 0.5`` (the test's
line hold, walk_engine.steering.line_hold_turn, here on ground truth) and ``--turn-noise`` (std of
a random turn command added every 0.1 s: the jitter of steering on an estimate).

Examples::

    .venv/bin/python bench/tune_walk.py --distance 15 --trials 10
    .venv/bin/python bench/tune_walk.py --params walk_engine/params/default.toml --type 1 --distance 5
    .venv/bin/python bench/tune_walk.py --distance 15 --trials 1 --physics '{"robot_lateral_friction": 1.0}'
    nice -n 10 .venv/bin/python bench/tune_walk.py --cma 120 --cma-seconds 6 --cma-seeds 4 \\
        --cma-physics '[{}, {"robot_lateral_friction": 1.0}]' --cma-out /tmp/tuned.toml
    nice -n 10 .venv/bin/python bench/tune_walk.py --type 3 --cma 150 --cma-seconds 18 --cma-seeds 4 \\
        --yaw-noise 10 --line-gain 0.5 --turn-noise 0.03 --cma-fall-penalty 10 --cma-out /tmp/t3.toml

Walking to a target (the ``[walk.target.typeN]`` values, ``--walk-mode target``): ``--target-walks N``
measures N walks to random poses with the agent's go-to-pose controller (agent_client.target_walk) on
ground truth; ``--cma-target-walks`` puts such walks in the CMA fitness::

    .venv/bin/python bench/tune_walk.py --type 1 --walk-mode target --target-walks 20 --yaw-noise 10 --seed 5000
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from nao.model import BEAM_TORSO_HEIGHT_M
from nao.spatial import heading_rad, normalize_deg, tilt_deg
from server.world import PhysicsSettings, World
from walk_engine import SensorInput, TiltEstimator, WalkCommand, WalkEngine, WalkParams, load_params, servo_velocities
from walk_engine.params import WALK_MODES, param_bounds, save_params
from walk_engine.steering import LINE_HOLD, line_hold_turn

#: The torso counts as fallen below this height, m, or when its up axis tilts more than this, deg.
FALL_HEIGHT_M = 0.25
FALL_TILT_DEG = 60.0
#: How often ``turn_noise`` draws a new turn offset, cycles (0.1 s).
TURN_NOISE_PERIOD_CYCLES = 5
#: The server's action delay: the answer to the perception after step k acts in step k + 2.
ACTION_DELAY_CYCLES = 2


class AnswerQueue:
    """The agent's answers on their way to the server, for one robot (simspark-protocol.md 4.2).

    :meth:`send` the velocities computed from the perception after step ``k``; before step ``j``,
    :meth:`arrived` gives what the server applies then. On time an answer acts in step
    ``k + ACTION_DELAY_CYCLES``; a *late* one (real time: it reached the server after that step began)
    one step later, so that step runs on the previous, sticky velocities. When several answers have
    arrived by a step, the newest wins: the server applied them in order and each overwrote the last.
    """

    def __init__(self) -> None:
        #: (first step it can act in, perception index, effector -> rad/s)
        self._in_flight: list[tuple[int, int, dict[str, float]]] = []

    def send(self, k: int, velocities_rps: dict[str, float], late: bool = False) -> None:
        """Queue the answer to the perception after step ``k``, ``late`` by one step or not."""
        self._in_flight.append((k + ACTION_DELAY_CYCLES + int(late), k, velocities_rps))

    def arrived(self, step: int) -> dict[str, float] | None:
        """The velocities to set before ``step`` (None: nothing new since the step before)."""
        here = [a for a in self._in_flight if a[0] <= step]
        if not here:
            return None
        newest = max(here, key=lambda a: a[1])
        self._in_flight = [a for a in self._in_flight if a[1] > newest[1]]
        return newest[2]


def sensor_input(sense, tilt: TiltEstimator) -> SensorInput:
    """The walk engine's input from one ``World.sense`` reading, the agent's tilt estimate updated."""
    roll, pitch = tilt.update(sense.gyro_dps, sense.acc_mps2)
    lf, rf = sense.frp.get("lf"), sense.frp.get("rf")
    return SensorInput(sense.joint_deg, sense.gyro_dps, sense.acc_mps2, roll, pitch,
                       float(lf[1][2]) if lf else 0.0, float(rf[1][2]) if rf else 0.0)


def step_and_sense(world: World, rid: int, answers: AnswerQueue, k: int, tilt: TiltEstimator):
    """Step ``k``: apply the answers that arrived, step the world, read the robot. Returns (sense, torso
    position (3,), quaternion (4,), walk-engine input), the input None when the robot has fallen."""
    for eff, v in (answers.arrived(k) or {}).items():
        world.set_joint_velocity(rid, eff, v)
    world.step()
    sense = world.sense(rid)
    pos, quat = world.torso_pose(rid)
    if pos[2] < FALL_HEIGHT_M or tilt_deg(quat) > FALL_TILT_DEG:
        return sense, pos, quat, None
    return sense, pos, quat, sensor_input(sense, tilt)


@dataclass
class TrialResult:
    """One straight-walk trial. ``time_s`` is NaN when the distance was not reached."""

    time_s: float
    speed_mps: float
    max_drift_m: float
    fell: bool
    distance_m: float
    walked_s: float
    #: Walking part only, from where the walk started: sideways displacement (+y, m) and the heading
    #: turned (deg, counter-clockwise positive, unwrapped).
    lateral_m: float = 0.0
    turned_deg: float = 0.0


def run_trial(params: WalkParams, robot_type: int = 0, distance_m: float = 15.0, max_time_s: float = 60.0,
              command: tuple[float, float, float] = (1.0, 0.0, 0.0), settle_s: float = 1.0, seed: int = 0,
              heading_gain: float = 1.0, servo_gain: float | None = None, predict: bool = False,
              world: World | None = None, yaw_noise_deg: float = 2.0, line_gain_rad_per_m: float = 0.0,
              turn_noise: float = 0.0, late_p: float = 0.0) -> TrialResult:
    """Beam, stand ``settle_s``, walk until ``distance_m`` along +x, a fall, or ``max_time_s`` of walking.

    ``late_p``: the chance that an answer sent while walking comes one step late (real time on a busy
    machine, :class:`AnswerQueue`), drawn from its own stream of ``seed`` so that 0 changes nothing else.

    Beam yaw -90 +- ``yaw_noise_deg`` (uniform). While walking, turn = the line hold
    (:func:`walk_engine.steering.line_hold_turn` back onto y = start y, heading +x, gain ``heading_gain``,
    ``line_gain_rad_per_m`` 0: heading only) on ground truth, plus N(0, ``turn_noise``) redrawn every 0.1 s.
    """
    rng = np.random.default_rng(seed)
    own_world = world is None
    w = world if world is not None else World()
    try:
        if not w.robot_ids:
            rid = w.add_robot(robot_type, (0.0, 0.0, BEAM_TORSO_HEIGHT_M), -90.0)
        rid = w.robot_ids[0]
        yaw0_deg = -90.0 + yaw_noise_deg * float(rng.uniform(-1.0, 1.0))
        w.reset_robot(rid, (0.0, 0.0, BEAM_TORSO_HEIGHT_M), yaw0_deg)
        engine = WalkEngine(robot_type, params)
        tilt = TiltEstimator()
        answers = AnswerQueue()
        late_rng = np.random.default_rng([seed, 1])
        settle_cycles = int(round((settle_s + float(rng.uniform(0.0, 0.3))) / 0.02))
        max_cycles = settle_cycles + int(round(max_time_s / 0.02))
        turn_offsets = rng.normal(0.0, turn_noise, max_cycles // TURN_NOISE_PERIOD_CYCLES + 1) if turn_noise > 0 \
            else np.zeros(max_cycles // TURN_NOISE_PERIOD_CYCLES + 1)
        start_xy = None
        turned_rad, last_yaw = 0.0, None
        last_sent: dict[str, float] = {}
        max_drift = 0.0
        fell = False
        reach_s = math.nan
        walked = 0
        for k in range(max_cycles):
            sense, pos, quat, sensors = step_and_sense(w, rid, answers, k, tilt)
            yaw = heading_rad(quat)
            if sensors is None:
                fell = True
                break
            if k < settle_cycles:
                cmd = WalkCommand(0.0, 0.0, 0.0)
            else:
                if start_xy is None:
                    start_xy = pos[:2].copy()
                if last_yaw is not None:
                    turned_rad += math.remainder(yaw - last_yaw, math.tau)
                last_yaw = yaw
                walked += 1
                turn0 = command[2] + float(turn_offsets[walked // TURN_NOISE_PERIOD_CYCLES])
                turn = line_hold_turn(float(pos[1] - start_xy[1]), yaw, 0.0, heading_gain=heading_gain,
                                      line_gain_rad_per_m=line_gain_rad_per_m,
                                      max_correction_rad=LINE_HOLD.max_correction_rad, turn0=turn0)
                cmd = WalkCommand(command[0], command[1], turn)
                progress = pos[0] - start_xy[0]
                max_drift = max(max_drift, abs(pos[1] - start_xy[1]))
                if progress >= distance_m:
                    reach_s = walked * 0.02
                    break
            targets = engine.step(cmd, sensors)
            if servo_gain is None:
                cmd_v = engine.servo(targets, sense.joint_deg)
            else:
                cmd_v = servo_velocities(targets, sense.joint_deg, robot_type, gain=servo_gain,
                                         pending_rps=last_sent if predict else None)
            answers.send(k, cmd_v, late=late_p > 0 and k >= settle_cycles and bool(late_rng.random() < late_p))
            last_sent = cmd_v
        pos, _ = w.torso_pose(rid)
        dist = float(pos[0] - start_xy[0]) if start_xy is not None else 0.0
        lateral = float(pos[1] - start_xy[1]) if start_xy is not None else 0.0
        walked_s = walked * 0.02
        speed = distance_m / reach_s if math.isfinite(reach_s) else (dist / walked_s if walked_s else 0.0)
        return TrialResult(reach_s, speed, max_drift, fell, dist, walked_s, lateral, math.degrees(turned_rad))
    finally:
        if own_world:
            w.close()


@dataclass
class TargetTrialResult:
    """One walk to a pose on :class:`agent_client.target_walk.TargetWalkController`, on ground truth."""

    fell: bool
    arrived: bool
    time_s: float  # simulated s of walking until the controller held "at target" (or the end)
    position_error_m: float
    heading_error_deg: float


def random_target_case(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A start pose (x m, y m, heading deg) and a target pose, drawn like the walks to a target the
    agent makes: a short omnidirectional offset (0.3-1.5 m any way round, final heading within 90 deg),
    a turn on the spot (45-135 deg either way) or a far pose (2-4 m, any final heading), one in three
    each. Held-out from agent_client.target_test's ten cases, which measure the result."""
    start_heading = float(rng.uniform(-180.0, 180.0))
    kind = int(rng.integers(3))
    if kind == 1:
        turn = float(rng.uniform(45.0, 135.0)) * (1.0 if rng.random() < 0.5 else -1.0)
        return (0.0, 0.0, start_heading), (0.0, 0.0, normalize_deg(start_heading + turn))
    dist = float(rng.uniform(0.3, 1.5)) if kind == 0 else float(rng.uniform(2.0, 4.0))
    direction = float(rng.uniform(-math.pi, math.pi))
    final = start_heading + float(rng.uniform(-90.0, 90.0)) if kind == 0 else float(rng.uniform(-180.0, 180.0))
    return (0.0, 0.0, start_heading), (dist * math.cos(direction), dist * math.sin(direction), normalize_deg(final))


def run_target_trial(params: WalkParams, robot_type: int, start: tuple[float, float, float],
                     target: tuple[float, float, float], world: World, seed: int = 0, max_time_s: float = 20.0,
                     settle_s: float = 1.0, hold_s: float = 1.0, yaw_noise_deg: float = 2.0) -> TargetTrialResult:
    """Beam at ``start`` (heading +- ``yaw_noise_deg``), stand ``settle_s``, walk to ``target`` with the
    agent's go-to-pose controller steering on ground truth, until it has held "at target" ``hold_s``,
    a fall, or ``max_time_s`` of walking. Same action delay and tilt estimate as :func:`run_trial`."""
    from agent_client.position import TorsoPose
    from agent_client.target_walk import TargetPose, TargetWalkController

    def pose_of(pos: np.ndarray, quat: np.ndarray) -> TorsoPose:  # ground truth, as the controller takes it
        return TorsoPose(np.asarray(pos, dtype=float), tilt_deg(quat), math.degrees(heading_rad(quat)))

    rng = np.random.default_rng(seed)
    if not world.robot_ids:
        world.add_robot(robot_type, (0.0, 0.0, BEAM_TORSO_HEIGHT_M), -90.0)
    rid = world.robot_ids[0]
    heading0 = start[2] + yaw_noise_deg * float(rng.uniform(-1.0, 1.0))
    world.reset_robot(rid, (start[0], start[1], BEAM_TORSO_HEIGHT_M), heading0 - 90.0)
    engine = WalkEngine(robot_type, params)
    tilt = TiltEstimator()
    answers = AnswerQueue()
    controller = TargetWalkController(TargetPose(*target))
    settle_cycles = int(round((settle_s + float(rng.uniform(0.0, 0.3))) / 0.02))
    walked = held = 0
    fell = False
    pos, quat = world.torso_pose(rid)
    for k in range(settle_cycles + int(round(max_time_s / 0.02))):
        sense, pos, quat, sensors = step_and_sense(world, rid, answers, k, tilt)
        if sensors is None:
            fell = True
            break
        if k < settle_cycles:
            cmd = WalkCommand(0.0, 0.0, 0.0)
        else:
            walked += 1
            c = controller.update(pose_of(pos, quat))
            cmd = WalkCommand(c.vx, c.vy, c.turn)
            held = held + 1 if controller.arrived else 0
            if held * 0.02 >= hold_s:
                break
        answers.send(k, engine.servo(engine.step(cmd, sensors), sense.joint_deg))
    dist, heading_err = controller.errors(pose_of(pos, quat))
    return TargetTrialResult(fell, held * 0.02 >= hold_s, walked * 0.02, dist, abs(heading_err or 0.0))


def run_trials(params: WalkParams, trials: int, seed: int = 0, physics: dict | None = None,
               **kw) -> list[TrialResult]:
    """``trials`` trials in one World (the robot is rebuilt by reset_robot each time).

    ``physics`` overrides PhysicsSettings fields (sensitivity checks).
    """
    with World(PhysicsSettings(**(physics or {}))) as w:
        return [run_trial(params, seed=seed + i, world=w, **kw) for i in range(trials)]


def summarize(results: list[TrialResult]) -> dict:
    """Table-2 style summary: time/speed avg/max/min over trials that reached the distance, falls."""
    done = [r for r in results if math.isfinite(r.time_s)]

    def stats(vals: list[float]) -> dict:
        return {"avg": float(np.mean(vals)), "max": float(np.max(vals)), "min": float(np.min(vals))} if vals else {}

    return {
        "trials": len(results),
        "reached": len(done),
        "falls": sum(r.fell for r in results),
        "time_s": stats([r.time_s for r in done]),
        "speed_mps": stats([r.speed_mps for r in done]),
        "max_drift_m": stats([r.max_drift_m for r in results]),
    }


# --------------------------------------------------------------------------- CMA-ES
#: Fitness cost per m that the fault-free walks fall short of ``min_distance_m``.
SHORTFALL_COST = 3.0


#: The walks that ``omni_seconds`` adds to the fitness: (vx, vy, turn) fractions, sideways and turning
#: both ways and a mix, the commands walking to a target gives (agent_client.target_walk).
OMNI_COMMANDS: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.5, 0.0), (0.0, -0.5, 0.0), (0.0, 0.0, 0.5), (0.0, 0.0, -0.5), (0.4, 0.3, 0.3))


def fitness(params: WalkParams, robot_type: int, seconds: float, seeds: list[int],
            physics_variants: list[dict] | None = None, fall_penalty: float = 0.0, min_distance_m: float = 0.0,
            omni_seconds: float = 0.0,
            omni_commands: Sequence[tuple[float, float, float]] = OMNI_COMMANDS, omni_drift_cost: float = 0.0,
            target_walks: int = 0, target_seconds: float = 20.0, **kw) -> float:
    """To minimise: minus mean forward distance in ``seconds`` of walking, with fall and drift penalties.

    A fall costs 2 m + 0.5 m per second not walked, plus ``fall_penalty`` m (so that a late fall is not
    nearly free). Averaged over ``seeds`` x ``physics_variants`` (PhysicsSettings overrides; default: the
    defaults only), so that a gait tuned on one solver setting does not sit on a knife edge.

    ``min_distance_m`` > 0 with timing faults (``late_p`` in ``kw``): each seed also walks without them,
    and every m by which those walks' mean (falls scored as above) falls short of ``min_distance_m`` costs
    ``SHORTFALL_COST``: robustness to late answers must not be bought with speed.

    ``omni_seconds`` > 0: each seed also walks that long with every ``omni_commands`` command, and
    each of those walks that falls costs as a forward fall does (their distance does not count), so a
    set tuned for speed straight ahead still side-steps and turns. ``omni_drift_cost`` > 0: each m an
    omni walk that does not fall ends off its course (:func:`off_course_m`) costs that much, so that
    turning on the spot stays on the spot and a side-step goes sideways.

    ``target_walks`` > 0: each seed also walks to that many poses (:func:`random_target_case`, drawn
    from the seed: every candidate walks the same ones) with the agent's go-to-pose controller on
    ground truth, for at most ``target_seconds``; a fall costs as above, an arrival nothing but 0.02
    per second taken, a miss 1 plus 2 per m and 1 per rad left (:func:`target_cost`).
    """
    def fall_cost(r: TrialResult, horizon_s: float) -> float:
        return 2.0 + 0.5 * (horizon_s - r.walked_s) + fall_penalty if r.fell else 0.0

    def score(r: TrialResult) -> float:
        return r.distance_m - 0.5 * max(0.0, r.max_drift_m - 0.3) - fall_cost(r, seconds)

    # The omni walks take the pure commands, no line hold.
    omni_kw = {k: v for k, v in kw.items() if k != "command"} | {"heading_gain": 0.0, "line_gain_rad_per_m": 0.0}
    scores, clean = [], []
    for variant in physics_variants or [{}]:
        with World(PhysicsSettings(**variant)) as w:
            for s in seeds:
                r = run_trial(params, robot_type, distance_m=1e9, max_time_s=seconds, seed=s, world=w, **kw)
                scores.append(score(r))
                for c in omni_commands if omni_seconds > 0 else ():
                    o = run_trial(params, robot_type, distance_m=1e9, max_time_s=omni_seconds, seed=s, world=w,
                                  command=c, **omni_kw)
                    scores[-1] -= fall_cost(o, omni_seconds) + (0.0 if o.fell else omni_drift_cost * off_course_m(o, c))
                case_rng = np.random.default_rng([s, 7])
                for i in range(target_walks):
                    start, target = random_target_case(case_rng)
                    t = run_target_trial(params, robot_type, start, target, w, seed=1000 * s + i, max_time_s=target_seconds,
                                         settle_s=kw.get("settle_s", 1.0), yaw_noise_deg=kw.get("yaw_noise_deg", 2.0))
                    scores[-1] -= target_cost(t, target_seconds, fall_penalty)
                if min_distance_m > 0 and kw.get("late_p", 0.0) > 0:
                    fault_free = {**kw, "late_p": 0.0}
                    clean.append(score(run_trial(params, robot_type, distance_m=1e9, max_time_s=seconds, seed=s,
                                                 world=w, **fault_free)))
    shortfall = max(0.0, min_distance_m - float(np.mean(clean))) if clean else 0.0
    return -float(np.mean(scores)) + SHORTFALL_COST * shortfall


def target_cost(r: TargetTrialResult, horizon_s: float, fall_penalty: float = 0.0) -> float:
    """Fitness cost of one walk to a pose: a fall 2 + 0.5 per s not walked + ``fall_penalty``; else
    0.02 per s taken, plus, when it did not arrive, 1 + 2 per m and 1 per rad still to go."""
    if r.fell:
        return 2.0 + 0.5 * (horizon_s - r.time_s) + fall_penalty
    cost = 0.02 * r.time_s
    if not r.arrived:
        cost += 1.0 + 2.0 * r.position_error_m + math.radians(r.heading_error_deg)
    return cost


def off_course_m(r: TrialResult, command: tuple[float, float, float]) -> float:
    """How far a walk on a fixed ``command`` ended off its course, m: for a turn on the spot its whole
    displacement, for a straight translation (no turn) its displacement across the commanded direction
    (the walk starts facing +x), for a curved one 0 (no course to compare with)."""
    vx, vy, turn = command
    if vx == 0.0 and vy == 0.0:
        return math.hypot(r.distance_m, r.lateral_m)
    if turn != 0.0:
        return 0.0
    norm = math.hypot(vx, vy)
    return abs(-r.distance_m * vy / norm + r.lateral_m * vx / norm)


def run_cma(base: WalkParams, names: list[str], evals: int, robot_type: int, seconds: float, sigma: float,
            seed: int, out: Path | None, seeds_per_eval: int = 2, **kw) -> WalkParams:
    """CMA-ES over ``names`` in a normalised [0, 1] space; returns the best set found."""
    import cma

    lo, hi = param_bounds(names)
    x0 = np.clip((base.to_vector(names) - lo) / (hi - lo), 0.0, 1.0)
    es = cma.CMAEvolutionStrategy(x0, sigma, {"bounds": [0.0, 1.0], "seed": seed + 1, "verbose": -9})
    seeds = [seed + i for i in range(seeds_per_eval)]
    best = (fitness(base, robot_type, seconds, seeds, **kw), base)
    print(f"start fitness {best[0]:.3f}", flush=True)
    n = 0
    t0 = time.time()
    while n < evals and not es.stop():
        xs = es.ask()
        fs = []
        for x in xs:
            cand = base.from_vector(names, lo + np.asarray(x) * (hi - lo))
            f = fitness(cand, robot_type, seconds, seeds, **kw)
            fs.append(f)
            n += 1
            if f < best[0]:
                best = (f, cand)
                if out is not None:
                    save_params(cand.replace(name=f"cma {n}"), out, f"CMA-ES fitness {f:.3f}")
        es.tell(xs, fs)
        print(f"evals {n} best {best[0]:.3f} gen-best {min(fs):.3f} ({time.time() - t0:.0f} s)", flush=True)
    return best[1]


def measure_target_walks(params: WalkParams, robot_type: int, walks: int, seed: int, physics: dict,
                         max_time_s: float, yaw_noise_deg: float, settle_s: float, json_path: Path | None) -> int:
    """``--target-walks``: walk to ``walks`` random poses (from ``seed``), print each and the counts."""
    rng = np.random.default_rng([seed, 7])
    results = []
    with World(PhysicsSettings(**physics)) as w:
        for i in range(walks):
            start, target = random_target_case(rng)
            r = run_target_trial(params, robot_type, start, target, w, seed=seed + i, max_time_s=max_time_s,
                                 settle_s=settle_s, yaw_noise_deg=yaw_noise_deg)
            results.append({"start": start, "target": target, **asdict(r)})
            print(f"walk {i}: heading {start[2]:+.0f} -> pose ({target[0]:+.2f}, {target[1]:+.2f}, {target[2]:+.0f}): "
                  f"{'FELL' if r.fell else 'arrived' if r.arrived else 'missed'} after {r.time_s:.1f} s, "
                  f"{r.position_error_m:.3f} m and {r.heading_error_deg:.1f} deg off", flush=True)
    summary = {"walks": walks, "arrived": sum(r["arrived"] for r in results), "falls": sum(r["fell"] for r in results),
               "mean_time_s": float(np.mean([r["time_s"] for r in results if r["arrived"]] or [math.nan]))}
    print(json.dumps(summary, indent=1))
    if json_path:
        json_path.write_text(json.dumps({"walks": results, "summary": summary}, indent=1))
    return 0


def parse_commands(text: str | None) -> tuple[tuple[float, float, float], ...]:
    """``"vx,vy,turn;vx,vy,turn"`` as command triples; None gives :data:`OMNI_COMMANDS`."""
    if text is None:
        return OMNI_COMMANDS
    commands = []
    for part in (p for p in text.split(";") if p.strip()):
        values = [float(v) for v in part.split(",")]
        if len(values) != 3 or not all(math.isfinite(v) and -1.0 <= v <= 1.0 for v in values):
            raise ValueError(f"a command is three fractions in [-1, 1], got {part!r}")
        commands.append((values[0], values[1], values[2]))
    if not commands:
        raise ValueError("--cma-omni-commands: no command given")
    return tuple(commands)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=None, help="parameter file (.toml or UT .txt); default set if omitted")
    ap.add_argument("--type", type=int, default=0, dest="robot_type")
    ap.add_argument("--walk-mode", choices=WALK_MODES, default=None,
                    help="tune / measure the set's values for this walk mode ([walk.MODE.typeN] over [walk.typeN])")
    ap.add_argument("--distance", type=float, default=15.0, help="m to walk along +x")
    ap.add_argument("--max-time", type=float, default=60.0, help="s of walking before giving up")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--command", default="1,0,0", help="VX,VY,TURN fractions")
    ap.add_argument("--settle", type=float, default=1.0, help="s of standing before walking")
    ap.add_argument("--heading-gain", type=float, default=1.0, help="turn fraction per rad of heading error (0: off)")
    ap.add_argument("--yaw-noise", type=float, default=2.0, help="beam yaw noise, +-deg (SimSpark's beam noise: 10)")
    ap.add_argument("--line-gain", type=float, default=0.0,
                    help="line hold: heading target per m off the start line, rad/m (walk_test: 0.5; 0: heading only)")
    ap.add_argument("--turn-noise", type=float, default=0.0,
                    help="std of a random turn command added every 0.1 s while walking (0: none)")
    ap.add_argument("--late", type=float, default=0.0,
                    help="chance an answer sent while walking acts one step late (real time on a busy machine)")
    ap.add_argument("--servo-gain", type=float, default=None,
                    help="override: rad/s per degree of error (default: the set's servo_gain/servo_prediction "
                         "through WalkEngine.servo)")
    ap.add_argument("--predict", action="store_true", help="with --servo-gain: predict the pending command's motion")
    ap.add_argument("--target-walks", type=int, default=0, metavar="N",
                    help="measure N walks to random poses (go-to-pose controller on ground truth, "
                         "--cma-target-seconds each) instead of straight trials; with --walk-mode target as the "
                         "agent walks them")
    ap.add_argument("--json", type=Path, default=None, help="write trials and summary here")
    ap.add_argument("--cma", type=int, default=0, help="run CMA-ES for this many evaluations first")
    ap.add_argument("--cma-names", default="phase_length,step_height,max_step_size_x,fwd_offset,fwd_offset_factor,"
                    "pid_tilt,walk_height,fraction_still,fraction_moving,shift_amount,fraction_on_ground,"
                    "fraction_in_air,servo_gain,servo_prediction,target_lead_s",
                    help="comma-separated parameters to tune")
    ap.add_argument("--cma-seconds", type=float, default=8.0, help="s of walking per CMA evaluation")
    ap.add_argument("--cma-sigma", type=float, default=0.15)
    ap.add_argument("--cma-out", type=Path, default=None, help="best set so far is written here (TOML)")
    ap.add_argument("--cma-seeds", type=int, default=2, help="trials per physics variant per evaluation")
    ap.add_argument("--cma-fall-penalty", type=float, default=0.0, help="extra fitness cost per fall, m")
    ap.add_argument("--cma-min-distance", type=float, default=0.0,
                    help="with --late: the same seeds also walk without faults, and each m their mean falls short "
                         "of this costs 3 (keeps the speed while tuning for robustness)")
    ap.add_argument("--cma-omni-seconds", type=float, default=0.0,
                    help="also walk this long sideways, turning and mixed per seed (tune_walk.OMNI_COMMANDS); "
                         "each of those walks that falls costs as a fall")
    ap.add_argument("--cma-omni-drift-cost", type=float, default=0.0,
                    help="fitness cost per m an omni walk ends off its course (turns on the spot that wander, "
                         "side-steps that go diagonally); default 0")
    ap.add_argument("--cma-target-walks", type=int, default=0,
                    help="also walk to this many random poses per seed with the agent's go-to-pose controller "
                         "(on ground truth); misses, falls and time cost (tune_walk.target_cost)")
    ap.add_argument("--cma-target-seconds", type=float, default=20.0, help="s per walk of --cma-target-walks")
    ap.add_argument("--cma-omni-commands", default=None, metavar="VX,VY,TURN;...",
                    help="the commands of --cma-omni-seconds, ';'-separated (default: tune_walk.OMNI_COMMANDS)")
    ap.add_argument("--cma-physics", default="[{}]",
                    help='JSON list of PhysicsSettings overrides averaged per evaluation, e.g. '
                         '\'[{}, {"robot_lateral_friction": 1.0}]\'')
    ap.add_argument("--physics", default="{}", help="JSON PhysicsSettings overrides for the measured trials")
    a = ap.parse_args(argv)
    # the resolved set (type, then mode): a per-type override would otherwise shadow tuned values
    params = load_params(a.params).for_type(a.robot_type, a.walk_mode)
    vx, vy, turn = (float(v) for v in a.command.split(","))
    kw = {"settle_s": a.settle, "heading_gain": a.heading_gain, "servo_gain": a.servo_gain, "predict": a.predict,
          "yaw_noise_deg": a.yaw_noise, "line_gain_rad_per_m": a.line_gain, "turn_noise": a.turn_noise,
          "late_p": a.late}
    if a.cma:
        names = [n.strip() for n in a.cma_names.split(",") if n.strip()]
        params = run_cma(params, names, a.cma, a.robot_type, a.cma_seconds, a.cma_sigma, a.seed, a.cma_out,
                         seeds_per_eval=a.cma_seeds, physics_variants=json.loads(a.cma_physics),
                         fall_penalty=a.cma_fall_penalty, min_distance_m=a.cma_min_distance,
                         omni_seconds=a.cma_omni_seconds, omni_commands=parse_commands(a.cma_omni_commands),
                         omni_drift_cost=a.cma_omni_drift_cost, target_walks=a.cma_target_walks,
                         target_seconds=a.cma_target_seconds,
                         command=(vx, vy, turn), **kw)
    t0 = time.time()
    if a.target_walks:
        return measure_target_walks(params, a.robot_type, a.target_walks, a.seed, json.loads(a.physics),
                                    a.cma_target_seconds, a.yaw_noise, a.settle, a.json)
    results = run_trials(params, a.trials, seed=a.seed, physics=json.loads(a.physics),
                         robot_type=a.robot_type, distance_m=a.distance,
                         max_time_s=a.max_time, command=(vx, vy, turn), **kw)
    for i, r in enumerate(results):
        print(f"trial {i}: time {r.time_s:.2f} s, speed {r.speed_mps:.3f} m/s, drift {r.max_drift_m:.3f} m, "
              f"fell {r.fell}, distance {r.distance_m:.2f} m in {r.walked_s:.1f} s, sideways {r.lateral_m:+.2f} m, "
              f"turned {r.turned_deg:+.1f} deg")
    summary = summarize(results)
    print(json.dumps(summary, indent=1))
    print(f"wall {time.time() - t0:.1f} s", file=sys.stderr)
    if a.json:
        a.json.write_text(json.dumps({"trials": [asdict(r) for r in results], "summary": summary}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
