"""``python -m agent_client.target_test``: walk to field poses on the agent's own senses, measured by ground truth.

Per case: a fresh robot (a new agent connection) is beamed to the case's start pose, stands
``--settle-s``, then :class:`agent_client.target_walk.TargetWalkController` walks it to the
case's target, steering on :class:`agent_client.localization.VisionLocalizationSource` (vision
and the gyro; the estimate is seeded with the beam spot, the beam noise is not known to it).
The case ends once the controller has reported "at target" for ``--hold-s`` without a break
(the robot has stopped), at a fall (torso below ``--fall-height-m`` or tilted more than
``--fall-tilt-deg``), or after ``--timeout-s`` simulated seconds.

Reported per case, from the server's ``GT`` perceptor (measuring only, never steering): the
final position error (torso x-y, m) and heading error (deg), the simulated time to arrive, the
estimate's own error at the end, and whether it fell. A case passes when it did not fall and
ends within ``--tolerance-m`` and ``--tolerance-deg``.

With no ``--host`` it starts its own server (``python -m server --sync --no-real-time
--ground-truth --seed S``; SimSpark's beam noise, seeded, unless ``--no-beam-noise``), so a run
is deterministic per seed. ``--case NAME`` runs some of the default cases (one per direction:
``forward``, ``sideways-left``, ``backwards``, ``turn-left``, ...); ``--start`` plus ``--target``
runs one pose of your own.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent_client.__main__ import join_signed_values
from agent_client.agent import AgentConfig, NaoAgent
from agent_client.localization import VisionLocalizationSource
from agent_client.position import GroundTruthSource, TorsoPose
from agent_client.target_walk import TargetPose, TargetWalkController, TargetWalker
from agent_client.walk_test import before_next_robot, measurement_server, run_measurement
from nao.field import HALF_LENGTH_M, HALF_WIDTH_M
from nao.model import CYCLE_S
from nao.spatial import normalize_deg

log = logging.getLogger("agent_client.target_test")


#: Where a beam can put the robot (team frame, m): the server clamps x to the own half and y to the field.
BEAM_X_RANGE_M = (-HALF_LENGTH_M, 0.0)
BEAM_Y_RANGE_M = (-HALF_WIDTH_M, HALF_WIDTH_M)


@dataclass(frozen=True)
class TargetCase:
    """A start pose (beam: x m, y m, heading deg, team frame) and the pose to walk to."""

    name: str
    start: tuple[float, float, float]
    target: TargetPose

    def __post_init__(self) -> None:
        # A start the beam cannot reach would be clamped by the server while the estimate is seeded
        # with the asked-for pose: the case would walk from somewhere else, on a wrong estimate.
        x, y, _ = self.start
        if not (BEAM_X_RANGE_M[0] <= x <= BEAM_X_RANGE_M[1] and BEAM_Y_RANGE_M[0] <= y <= BEAM_Y_RANGE_M[1]):
            raise ValueError(f"case {self.name!r}: start {self.start} is outside the beam's range "
                             f"(x in {list(BEAM_X_RANGE_M)}, y in {list(BEAM_Y_RANGE_M)} m, the own half)")


#: Ten cases spread over the own half (a beam's x is clamped to [-15, 0], as in SimSpark; the target
#: may lie beyond): each direction alone, turns on the spot, and mixes.
DEFAULT_CASES: tuple[TargetCase, ...] = (
    TargetCase("forward", (-12.0, -6.0, 0.0), TargetPose(-9.0, -6.0, 0.0)),
    TargetCase("sideways-left", (-6.0, 2.0, 0.0), TargetPose(-6.0, 3.0, 0.0)),
    TargetCase("backwards", (0.0, -3.0, 0.0), TargetPose(-1.5, -3.0, 0.0)),
    TargetCase("turn-left", (-5.0, 5.0, 0.0), TargetPose(-5.0, 5.0, 90.0)),
    TargetCase("sideways-right", (-9.0, -7.0, 90.0), TargetPose(-8.2, -7.0, 90.0)),
    TargetCase("turn-right", (-3.0, -7.0, 30.0), TargetPose(-3.0, -7.0, -60.0)),
    TargetCase("forward-left-turn", (-12.0, 6.0, 0.0), TargetPose(-10.5, 7.0, 45.0)),
    TargetCase("back-left", (-2.0, 0.5, 0.0), TargetPose(-2.8, 1.2, 0.0)),
    TargetCase("far-turn-end", (-8.0, 0.0, 0.0), TargetPose(-3.0, 3.0, -90.0)),
    TargetCase("far-behind", (-1.0, 2.0, 180.0), TargetPose(-5.0, -1.0, 90.0)),
)


@dataclass
class TargetResult:
    """One case, measured by ground truth. ``time_s`` is None when the robot never arrived."""

    name: str
    start: tuple[float, float, float]
    target: tuple[float, float, float | None]
    arrived: bool
    fell: bool
    time_s: float | None
    elapsed_s: float
    final_pose: tuple[float, float, float]  # x m, y m, heading deg
    position_error_m: float
    heading_error_deg: float | None
    #: The estimate's own error at the end (torso x-y m, heading deg) vs ground truth.
    estimate_error_m: float | None
    estimate_heading_error_deg: float | None
    passed: bool = False


@dataclass
class TargetTestConfig:
    robot_type: int = 0
    cases: tuple[TargetCase, ...] = DEFAULT_CASES
    params_path: str | None = None
    #: The parameter set's walk mode (walk_engine.WALK_MODES): "target", as ``python -m agent_client
    #: --target`` walks; None (``--walk-mode plain``) measures the plain set.
    walk_mode: str | None = "target"
    host: str | None = None
    port: int = 3100
    seed: int = 0
    beam_noise: bool = True
    timeout_s: float = 60.0
    settle_s: float = 1.0
    #: Seconds "at target" without a break that end a case (the walk stops 0.5 s after a zero command).
    hold_s: float = 1.5
    fall_height_m: float = 0.22
    fall_tilt_deg: float = 60.0
    tolerance_m: float = 0.2
    tolerance_deg: float = 10.0
    team: str = "TargetTest"




def run_case(cfg: TargetTestConfig, host: str, port: int, case: TargetCase) -> TargetResult:
    """Beam, settle, walk to the target on the agent's own estimate; measure with ground truth."""
    agent = NaoAgent(AgentConfig(host=host, port=port, team=cfg.team, unum=0, robot_type=cfg.robot_type,
                                 params_path=cfg.params_path, walk_mode=cfg.walk_mode, beam=case.start,
                                 recv_timeout_s=60.0))
    agent.connect()
    try:
        perception = agent.handshake()
        measure = GroundTruthSource(agent.side or "left")
        steer = VisionLocalizationSource.for_robot_type(cfg.robot_type)
        steer.reset(case.start)
        truth: TorsoPose | None = None
        estimate: TorsoPose | None = None
        for _ in range(max(3, round(cfg.settle_s / CYCLE_S))):
            perception = agent.receive()
            truth = measure.update(perception) or truth
            estimate = steer.update(perception) or estimate
            agent.act(perception)
        if truth is None:
            raise RuntimeError("the server sends no GT perceptor (start it with --ground-truth): nothing measures")
        walker = TargetWalker(steer, TargetWalkController(case.target))
        walker.pose = estimate
        hold_cycles = round(cfg.hold_s / CYCLE_S)
        at_target_cycles = 0
        arrive_time_s: float | None = None
        fell = False
        cycles = 0
        while cycles * CYCLE_S < cfg.timeout_s:
            perception = agent.receive()
            cycles += 1
            truth = measure.update(perception) or truth
            walker.on_cycle(agent, perception)
            if truth.pos_m[2] < cfg.fall_height_m or truth.tilt_deg > cfg.fall_tilt_deg:
                fell = True
                break
            if walker.arrived:
                if at_target_cycles == 0:
                    arrive_time_s = cycles * CYCLE_S
                at_target_cycles += 1
                if at_target_cycles >= hold_cycles:
                    break
            else:
                at_target_cycles = 0
                arrive_time_s = None
            agent.act(perception)
        return _result(cfg, case, truth, walker.pose, fell, arrive_time_s, cycles * CYCLE_S)
    finally:
        agent.close()


def _result(cfg: TargetTestConfig, case: TargetCase, truth: TorsoPose, estimate: TorsoPose | None, fell: bool,
            arrive_time_s: float | None, elapsed_s: float) -> TargetResult:
    t = case.target
    pos_err = float(math.hypot(t.x_m - truth.pos_m[0], t.y_m - truth.pos_m[1]))
    head_err = None if t.heading_deg is None else normalize_deg(t.heading_deg - truth.heading_deg)
    est_err = est_head = None
    if estimate is not None:
        est_err = float(np.hypot(*(estimate.pos_m[:2] - truth.pos_m[:2])))
        est_head = normalize_deg(estimate.heading_deg - truth.heading_deg)
    arrived = arrive_time_s is not None
    passed = (not fell and pos_err <= cfg.tolerance_m
              and (head_err is None or abs(head_err) <= cfg.tolerance_deg))
    log.info("%s: %s, error %.3f m%s, %.1f s", case.name, "FELL" if fell else ("arrived" if arrived else "timeout"),
             pos_err, "" if head_err is None else f" {head_err:+.1f} deg", elapsed_s)
    return TargetResult(
        name=case.name, start=case.start, target=(t.x_m, t.y_m, t.heading_deg), arrived=arrived, fell=fell,
        time_s=arrive_time_s, elapsed_s=elapsed_s,
        final_pose=(float(truth.pos_m[0]), float(truth.pos_m[1]), truth.heading_deg),
        position_error_m=pos_err, heading_error_deg=head_err, estimate_error_m=est_err,
        estimate_heading_error_deg=est_head, passed=passed,
    )


def run_target_test(cfg: TargetTestConfig, results: list[TargetResult] | None = None) -> list[TargetResult]:
    """All cases, starting (and always stopping) a local server when ``cfg.host`` is None.

    Finished cases are appended to ``results`` as they end (kept when a later one fails).
    """
    results = [] if results is None else results
    with measurement_server(cfg.host, cfg.port, cfg.seed, cfg.beam_noise) as (host, port, server):
        for case in cfg.cases:
            results.append(run_case(cfg, host, port, case))
            before_next_robot(server)
    return results


def summarize(results: list[TargetResult]) -> dict[str, Any]:
    heading = [abs(r.heading_error_deg) for r in results if r.heading_error_deg is not None]
    return {
        "cases": len(results),
        "passed": sum(r.passed for r in results),
        "falls": sum(r.fell for r in results),
        "arrived": sum(r.arrived for r in results),
        "max_position_error_m": max((r.position_error_m for r in results), default=None),
        "max_heading_error_deg": max(heading, default=None),
        "mean_time_s": (sum(r.time_s for r in results if r.time_s is not None) / max(1, sum(r.arrived for r in results))
                        if any(r.arrived for r in results) else None),
    }


def _fmt(v: float | None, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def format_table(results: list[TargetResult], cfg: TargetTestConfig) -> str:
    lines = [f"{'case':<18} {'start':>17} {'target':>17} {'err_m':>6} {'err_deg':>7} {'time_s':>6} "
             f"{'est_err_m':>9} {'est_deg':>7}  result"]
    for r in results:
        start = ",".join(f"{v:g}" for v in r.start)
        target = ",".join("-" if v is None else f"{v:g}" for v in r.target)
        result = "FELL" if r.fell else ("ok" if r.passed else ("miss" if r.arrived else "timeout"))
        lines.append(f"{r.name:<18} {start:>17} {target:>17} {r.position_error_m:>6.3f} "
                     f"{_fmt(r.heading_error_deg, '+.1f'):>7} {_fmt(r.time_s, '.1f'):>6} "
                     f"{_fmt(r.estimate_error_m, '.3f'):>9} {_fmt(r.estimate_heading_error_deg, '+.1f'):>7}  {result}")
    s = summarize(results)
    lines += [
        "",
        f"Walk to target, robot type {cfg.robot_type}, seed {cfg.seed}, beam noise {'on' if cfg.beam_noise else 'off'}; "
        "steered by the agent's own estimate (vision + gyro), measured by ground truth",
        f"passed {s['passed']}/{s['cases']} (within {cfg.tolerance_m:g} m and {cfg.tolerance_deg:g} deg)   "
        f"falls {s['falls']}   arrived {s['arrived']}   max error {_fmt(s['max_position_error_m'], '.3f')} m "
        f"{_fmt(s['max_heading_error_deg'], '.1f')} deg   mean time {_fmt(s['mean_time_s'], '.1f')} s",
    ]
    return "\n".join(lines)


def _pose(text: str, count: tuple[int, ...], what: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: expected numbers, got {text!r}") from None
    if len(values) not in count or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{what}: expected {' or '.join(map(str, count))} finite numbers, got {text!r}")
    return values


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m agent_client.target_test", description=__doc__.split("\n\n")[0])
    ap.add_argument("--type", dest="robot_type", type=int, choices=range(5), default=0, metavar="{0..4}",
                    help="Nao robot type (default 0); the walk applies its per-type overrides")
    ap.add_argument("--case", action="append", choices=[c.name for c in DEFAULT_CASES], default=None,
                    help="run only this default case (repeatable; default: all ten)")
    ap.add_argument("--start", type=lambda s: _pose(s, (3,), "--start X,Y,HEADING"), default=None,
                    metavar="X,Y,HEADING", help="with --target: beam pose (team frame, m, m, deg)")
    ap.add_argument("--target", type=lambda s: _pose(s, (2, 3), "--target X,Y[,THETA]"), default=None,
                    metavar="X,Y[,THETA]", help="with --start: walk to this pose instead of the default cases")
    ap.add_argument("--params", metavar="FILE", default=None, help="walk parameter file (default: engine default)")
    ap.add_argument("--walk-mode", choices=("target", "plain"), default="target",
                    help="the set's values for walking to a target ([walk.target.typeN], as python -m agent_client "
                         "--target walks; default) or its plain ones")
    ap.add_argument("--host", default=None, help="a running server with --ground-truth instead of starting one")
    ap.add_argument("--port", type=int, default=3100, help="agent port of --host (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the server started here (default %(default)s)")
    ap.add_argument("--beam-noise", action=argparse.BooleanOptionalAction, default=True,
                    help="own server: SimSpark's seeded beam noise (default on)")
    ap.add_argument("--timeout-s", type=float, default=60.0, help="simulated seconds per case (default %(default)s)")
    ap.add_argument("--settle-s", type=float, default=1.0, help="standing time before walking (default %(default)s)")
    ap.add_argument("--hold-s", type=float, default=1.5, help="seconds at target that end a case (default %(default)s)")
    ap.add_argument("--tolerance-m", type=float, default=0.2, help="pass: position error (default %(default)s)")
    ap.add_argument("--tolerance-deg", type=float, default=10.0, help="pass: heading error (default %(default)s)")
    ap.add_argument("--json", metavar="PATH", default=None, help="write the results as JSON")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(join_signed_values(sys.argv[1:] if argv is None else argv, ("--start", "--target")))
    if (args.start is None) != (args.target is None):
        ap.error("--start and --target go together")
    if args.target is not None:
        t = args.target
        try:
            cases: tuple[TargetCase, ...] = (TargetCase("custom", args.start, TargetPose(*t)),)
        except ValueError as exc:
            ap.error(str(exc))
    elif args.case:
        cases = tuple(c for c in DEFAULT_CASES if c.name in args.case)
    else:
        cases = DEFAULT_CASES
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s target_test %(levelname)s %(message)s", stream=sys.stderr)
    cfg = TargetTestConfig(
        robot_type=args.robot_type, cases=cases, params_path=args.params,
        walk_mode=None if args.walk_mode == "plain" else args.walk_mode, host=args.host, port=args.port,
        seed=args.seed, beam_noise=args.beam_noise, timeout_s=args.timeout_s, settle_s=args.settle_s,
        hold_s=args.hold_s, tolerance_m=args.tolerance_m, tolerance_deg=args.tolerance_deg,
    )

    results: list[TargetResult] = []
    error, code = run_measurement(lambda: run_target_test(cfg, results))
    if results:
        print(format_table(results, cfg))
    if error is not None:
        print(f"target test {error} after {len(results)} of {len(cases)} cases", file=sys.stderr)
    if args.json:
        doc = {"results": [asdict(r) for r in results], "summary": summarize(results)}
        if error is not None:
            doc["error"] = error
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    if code == 0 and not all(r.passed for r in results):
        code = 3
    return code


if __name__ == "__main__":
    sys.exit(main())
