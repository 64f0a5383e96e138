"""``python -m agent_client.walk_test``: the straight-walk test of the paper's Table 2.

Per trial: a fresh robot (a new agent connection, so the server builds a new
one) is beamed facing +x, stands for ``--settle-s`` to settle, then walks at full
forward command (1, 0, 0), with a proportional turn command that holds heading
+x (``--heading-hold GAIN``, 0 for none). The trial ends when the torso has covered
``--distance`` metres along +x from where it stood, when it falls (torso below
``--fall-height-m`` or its up axis tilted more than ``--fall-tilt-deg``), or at
``--timeout-s`` simulated seconds.

Reported per trial: time to cover the distance (simulated s, from the first
perception answered with the walk command), average speed (distance / time),
maximum lateral drift (largest |y - y_start|), and whether it fell. The summary
averages time and speed over the trials that reached the distance, like Table 2.

With no ``--host`` it starts its own server (``python -m server --sync
--no-real-time --ground-truth --seed S`` on free ports) and stops it afterwards,
also on Ctrl-C. SimSpark's beam noise (seeded: the run is reproducible) makes
the trials differ; ``--no-beam-noise`` makes them identical. The agent code is
the real one, over TCP. The torso position comes from the server's ``GT``
ground-truth perceptor; against a server without it (``--host`` to another
server) it falls back to See's ``mypos`` training switch, and then to leg
odometry, which is an estimate and is labelled as such in the output.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import signal
import socket
import statistics
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

from agent_client.__main__ import join_signed_values
from agent_client.agent import AgentConfig, NaoAgent
from agent_client.connection import AgentConnectionError, ServerDisconnected
from agent_client.local_server import LocalServer, ServerStartError
from agent_client.perception import Perception
from agent_client.position import (
    GroundTruthSource,
    LegOdometrySource,
    PositionSource,
    TorsoPose,
    VisionTruthSource,
)
from nao.model import CAMERA_REL_TORSO_M, CYCLE_S
from simwire.framing import encode_frame

log = logging.getLogger("agent_client.walk_test")


@dataclass
class TrialResult:
    """One trial. ``time_s``/``speed_mps`` are None when the distance was not reached."""

    time_s: float | None
    speed_mps: float | None
    max_drift_m: float
    fell: bool
    reached: bool
    distance_m: float  # covered along +x when the trial ended
    elapsed_s: float  # simulated seconds walked
    start_heading_deg: float
    position_source: str
    estimated: bool


@dataclass
class WalkTestConfig:
    robot_type: int = 0
    distance_m: float = 15.0
    trials: int = 1
    params_path: str | None = None
    host: str | None = None
    port: int = 3100
    seed: int = 0
    timeout_s: float = 180.0
    settle_s: float = 1.0
    start_xy_m: tuple[float, float] = (-14.0, -3.0)
    fall_height_m: float = 0.22
    fall_tilt_deg: float = 60.0
    team: str = "WalkTest"
    command: tuple[float, float, float] = (1.0, 0.0, 0.0)
    #: Turn command per radian of heading error, heading from the position source (0: pure forward command).
    heading_hold_gain: float = 1.0
    servo_gain: float | None = None
    servo_predict: bool = False
    #: Own server only: SimSpark's beam noise (x, y +-5 cm, rot +-10 deg), seeded by ``seed``, so trials differ.
    beam_noise: bool = True
    #: Write a per-cycle CSV (trial, time, x, y, z, heading, tilt, turn) here.
    trace_path: str | None = None
    #: With ``host``: that server's monitor/trainer port. Each trial sets the game time to 0 and the
    #: play mode to PlayOn there before walking (and PlayOn again if the referee leaves it), because
    #: SimSpark's rules move a robot that crosses the halfway line before kick-off back into its own
    #: half (gaitforge's own server does not).
    monitor_port: int | None = None


class _Stop(Exception):
    pass


#: Cycles to wait for a PlayOn sent to the trainer port to show in GS before sending it again.
_PLAY_ON_RESEND_CYCLES = 10
#: Perceptions looked at before choosing a position source: See (with mypos) comes every 3rd.
_SOURCE_PROBE_CYCLES = 3


def _has_gt(p: Perception) -> bool:
    return p.ground_truth is not None and p.ground_truth.torso_pos_m is not None


def _has_mypos(p: Perception) -> bool:
    return p.vision is not None and p.vision.mypos_m is not None


def _choose_source(seen: list[Perception], robot_type: int, side: str) -> PositionSource:
    """Ground truth when the stream carries it, else an estimate (labelled)."""
    if any(_has_gt(p) for p in seen):
        return GroundTruthSource(side)
    if any(_has_mypos(p) for p in seen):
        return VisionTruthSource(CAMERA_REL_TORSO_M[2])
    from walk_engine.kinematics import kinematics

    kin = kinematics(robot_type)
    return LegOdometrySource(kin.foot_pose, sole_below_ankle_m=_ankle_to_sole_m(robot_type))


def _ankle_to_sole_m(robot_type: int) -> float:
    from nao.model import nao_model
    from walk_engine.kinematics import leg_ik

    model = nao_model(robot_type)
    ankle = leg_ik(robot_type, "right").ankle_point_build_m
    return float(ankle[2] - model.sole_z_m)


def run_trial(cfg: WalkTestConfig, host: str, port: int, trial: int, trace: TextIO | None = None) -> TrialResult:
    """Connect a fresh agent, beam, settle, walk; return the measurements.

    With ``cfg.heading_hold_gain`` > 0 the turn command steers back to heading
    0 (+x): ``turn = clip(turn0 - gain * heading_rad, -1, 1)``, with the heading
    from the position source (ground truth when the server sends it, like UT's
    optimization harness; the gyro-integrated estimate under leg odometry).
    """
    agent = NaoAgent(AgentConfig(
        host=host, port=port, team=cfg.team, unum=0, robot_type=cfg.robot_type, params_path=cfg.params_path,
        command=(0.0, 0.0, 0.0), beam=(cfg.start_xy_m[0], cfg.start_xy_m[1], 0.0), recv_timeout_s=60.0,
        servo_gain=cfg.servo_gain, servo_predict=cfg.servo_predict,
    ))
    agent.connect()
    try:
        perception = agent.handshake()
        source: PositionSource | None = None
        pose: TorsoPose | None = None
        # Settle: stand for settle_s; the first cycles after the beam still show the old pose.
        seen: list[Perception] = []
        for _ in range(max(2 * _SOURCE_PROBE_CYCLES, round(cfg.settle_s / CYCLE_S))):
            perception = agent.receive()
            if source is None:
                seen.append(perception)
                if _has_gt(perception) or len(seen) >= _SOURCE_PROBE_CYCLES:
                    source = _choose_source(seen, cfg.robot_type, agent.side or "left")
                    if isinstance(source, LegOdometrySource):
                        source.reset(start_xy_m=cfg.start_xy_m, start_heading_deg=0.0)
            if source is not None:
                pose = source.update(perception) or pose
            agent.act(perception)
        assert source is not None
        if pose is None:
            raise RuntimeError(f"{source.name}: no torso pose during the settle phase")
        start: TorsoPose = pose
        start_time_s: float | None = None
        keep_play_on = cfg.host is not None and cfg.monitor_port is not None
        if keep_play_on:
            set_play_mode(cfg.host, cfg.monitor_port, "PlayOn", game_time_s=0.0)  # type: ignore[arg-type]
        play_on_sent_cycle = 0
        agent.set_command(*cfg.command)
        turn = cfg.command[2]
        fell = reached = False
        max_drift_m = 0.0
        progress_m = 0.0
        cycles = 0
        elapsed_s = 0.0
        while True:
            perception = agent.receive()
            cycles += 1
            gs = perception.game_state
            if keep_play_on and gs is not None and gs.play_mode not in (None, "PlayOn") \
                    and cycles - play_on_sent_cycle > _PLAY_ON_RESEND_CYCLES:
                # The referee left PlayOn (half time, a goal, ...): its rules would move the robot.
                log.info("trial %d: play mode %s; setting PlayOn again", trial, gs.play_mode)
                set_play_mode(cfg.host, cfg.monitor_port, "PlayOn")  # type: ignore[arg-type]
                play_on_sent_cycle = cycles
            new_pose = source.update(perception)
            if new_pose is not None:
                pose = new_pose
            t = perception.time_s
            if cycles == 1:  # the clock and the start line: the first perception answered with the walk command
                start, start_time_s = pose, t
            elapsed_s = (t - start_time_s) if (t is not None and start_time_s is not None) else (cycles - 1) * CYCLE_S
            progress_m = float(pose.pos_m[0] - start.pos_m[0])
            max_drift_m = max(max_drift_m, abs(float(pose.pos_m[1] - start.pos_m[1])))
            if pose.pos_m[2] < cfg.fall_height_m or pose.tilt_deg > cfg.fall_tilt_deg:
                fell = True
                break
            if progress_m >= cfg.distance_m:
                reached = True
                break
            if trace is not None:
                trace.write(f"{trial},{elapsed_s:.2f},{pose.pos_m[0]:.4f},{pose.pos_m[1]:.4f},{pose.pos_m[2]:.4f},"
                            f"{pose.heading_deg:.2f},{pose.tilt_deg:.2f},{turn:.3f}\n")
            if elapsed_s >= cfg.timeout_s:
                break
            if cfg.heading_hold_gain > 0.0 and math.isfinite(pose.heading_deg):
                turn = max(-1.0, min(1.0, cfg.command[2] - cfg.heading_hold_gain * math.radians(pose.heading_deg)))
                agent.set_command(cfg.command[0], cfg.command[1], turn)
            agent.act(perception)
        log.info("trial %d: %s after %.2f s sim, %.2f m, drift %.2f m", trial,
                 "reached" if reached else ("FELL" if fell else "timeout"), elapsed_s, progress_m, max_drift_m)
        return TrialResult(
            time_s=elapsed_s if reached else None,
            speed_mps=progress_m / elapsed_s if reached and elapsed_s > 0 else None,
            max_drift_m=max_drift_m, fell=fell, reached=reached, distance_m=progress_m, elapsed_s=elapsed_s,
            start_heading_deg=start.heading_deg, position_source=source.name, estimated=source.estimated,
        )
    finally:
        agent.close()


def set_play_mode(host: str, monitor_port: int, play_mode: str, game_time_s: float | None = None) -> None:
    """Send the trainer commands ``[(time <game_time_s>)] (playMode <play_mode>)`` to a server's monitor port.

    Setting the game time back keeps a long series of trials away from half time and game over
    (SimSpark's halves are 300 s, and it ignores play-mode changes after GameOver).
    """
    with socket.create_connection((host, monitor_port), timeout=10.0) as sock:
        if game_time_s is not None:
            sock.sendall(encode_frame(f"(time {game_time_s:g})"))
        sock.sendall(encode_frame(f"(playMode {play_mode})"))


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"avg": None, "max": None, "min": None}
    return {"avg": statistics.fmean(values), "max": max(values), "min": min(values)}


def summarize(trials: list[TrialResult]) -> dict[str, Any]:
    """Table 2's summary: avg/max/min time and speed over the trials that reached the distance."""
    done = [t for t in trials if t.reached]
    return {
        "time_s": _stats([t.time_s for t in done if t.time_s is not None]),
        "speed_mps": _stats([t.speed_mps for t in done if t.speed_mps is not None]),
        "falls": sum(t.fell for t in trials),
        "reached": len(done),
        "trials": len(trials),
        "max_drift_m": max((t.max_drift_m for t in trials), default=None),
    }


def _fmt(v: float | None, spec: str = ".2f") -> str:
    return "-" if v is None else format(v, spec)


def format_table(trials: list[TrialResult], summary: dict[str, Any], cfg: WalkTestConfig) -> str:
    lines = [f"{'trial':>5} {'time_s':>8} {'speed_mps':>9} {'drift_m':>8} {'covered_m':>9}  result"]
    for i, t in enumerate(trials, 1):
        result = "reached" if t.reached else ("fell" if t.fell else "timeout")
        lines.append(f"{i:>5} {_fmt(t.time_s):>8} {_fmt(t.speed_mps, '.3f'):>9} {t.max_drift_m:>8.2f} "
                     f"{t.distance_m:>9.2f}  {result}")
    ts, sp = summary["time_s"], summary["speed_mps"]
    lines += [
        "",
        f"Straight walk, {cfg.distance_m:g} m, robot type {cfg.robot_type}, {len(trials)} trials "
        f"(position: {trials[0].position_source if trials else '-'}; heading hold "
        f"{cfg.heading_hold_gain:g} turn/rad; params {cfg.params_path or 'engine default'})",
        f"{'':>10} {'avg':>8} {'max':>8} {'min':>8}",
        f"{'time_s':>10} {_fmt(ts['avg']):>8} {_fmt(ts['max']):>8} {_fmt(ts['min']):>8}",
        f"{'speed_mps':>10} {_fmt(sp['avg'], '.3f'):>8} {_fmt(sp['max'], '.3f'):>8} {_fmt(sp['min'], '.3f'):>8}",
        f"falls: {summary['falls']}/{len(trials)}   reached: {summary['reached']}/{len(trials)}",
    ]
    if any(t.estimated for t in trials):
        lines.append("NOTE: positions are ESTIMATED by leg odometry (the server sent no ground truth)")
    return "\n".join(lines)


def run_walk_test(
    cfg: WalkTestConfig, trials: list[TrialResult] | None = None
) -> tuple[list[TrialResult], dict[str, Any]]:
    """All trials, starting (and always stopping) a local server when ``cfg.host`` is None.

    Finished trials are appended to ``trials`` as they end, so a caller keeps them
    when a later trial fails or the run is interrupted.
    """
    trials = [] if trials is None else trials
    server: LocalServer | None = None
    try:
        if cfg.host is None:
            server = LocalServer(sync=True, real_time=False, seed=cfg.seed,
                                 extra_args=["--ground-truth", "--beam-noise" if cfg.beam_noise else "--no-beam-noise"])
            server.start()
            log.info("started server: %s", server.ready_line)
            host, port = server.host, server.agent_port
        else:
            host, port = cfg.host, cfg.port
        trace = open(cfg.trace_path, "w") if cfg.trace_path else None
        if trace is not None:
            trace.write("trial,time_s,x_m,y_m,z_m,heading_deg,tilt_deg,turn\n")
        try:
            for k in range(cfg.trials):
                trials.append(run_trial(cfg, host, port, k + 1, trace))
                if server is not None and not server.running:
                    raise ServerDisconnected(f"the server process died:\n{server.log_tail()}")
                time.sleep(0.05)  # lets the server remove the previous robot before the next init
        finally:
            if trace is not None:
                trace.close()
        return trials, summarize(trials)
    finally:
        if server is not None:
            server.stop()


def _pair(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    return x, y


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m agent_client.walk_test", description=__doc__.split("\n\n")[0])
    ap.add_argument("--type", dest="robot_type", type=int, choices=range(5), default=0, metavar="{0..4}")
    ap.add_argument("--distance", type=float, default=15.0, help="metres along +x (default %(default)s)")
    ap.add_argument("--trials", type=int, default=1, help="number of trials (default %(default)s)")
    ap.add_argument("--params", metavar="FILE", default=None, help="walk parameter file (default: engine default)")
    ap.add_argument("--json", metavar="PATH", default=None, help="write trials and summary as JSON")
    ap.add_argument("--host", default=None, help="use a running server instead of starting one")
    ap.add_argument("--port", type=int, default=3100, help="agent port of --host (default %(default)s)")
    ap.add_argument("--monitor-port", type=int, default=None, metavar="PORT",
                    help="monitor/trainer port of --host: each trial sets PlayOn there before walking "
                         "(rcssserver3d moves a robot that crosses the halfway line before kick-off back)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the server started here (default %(default)s)")
    ap.add_argument("--timeout-s", type=float, default=180.0,
                    help="simulated seconds of walking per trial (default %(default)s)")
    ap.add_argument("--settle-s", type=float, default=1.0, help="standing time before walking (default %(default)s)")
    ap.add_argument("--start", type=_pair, default=(-14.0, -3.0), metavar="X,Y",
                    help="beam spot in the team frame (default -14,-3: 15 m fit before x = +1, off the ball line)")
    ap.add_argument("--fall-height-m", type=float, default=0.22, help="torso below this is a fall")
    ap.add_argument("--fall-tilt-deg", type=float, default=60.0, help="torso up-axis tilt above this is a fall")
    ap.add_argument("--heading-hold", type=float, default=1.0, metavar="GAIN",
                    help="steer back to heading +x: turn = -GAIN * heading_rad, heading from the position source "
                         "(default %(default)s; 0: pure forward command)")
    ap.add_argument("--servo-gain", type=float, default=None, metavar="K",
                    help="servo P gain, rad/s per degree (default: the walk engine's)")
    ap.add_argument("--servo-predict", action="store_true", help="servo predicts the pending command's motion")
    ap.add_argument("--beam-noise", action=argparse.BooleanOptionalAction, default=True,
                    help="own server: SimSpark's seeded beam noise, so trials differ (default on)")
    ap.add_argument("--trace", metavar="CSV", default=None, help="write the per-cycle torso trajectory here")
    ap.add_argument("-v", "--verbose", action="store_true")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(join_signed_values(sys.argv[1:] if argv is None else argv, ("--start",)))
    if args.trials < 1:
        ap.error("--trials must be >= 1")
    if not (math.isfinite(args.distance) and args.distance > 0):
        ap.error("--distance must be a positive number of metres")
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s walk_test %(levelname)s %(message)s", stream=sys.stderr)
    cfg = WalkTestConfig(
        robot_type=args.robot_type, distance_m=args.distance, trials=args.trials, params_path=args.params,
        host=args.host, port=args.port, seed=args.seed, timeout_s=args.timeout_s, settle_s=args.settle_s,
        start_xy_m=args.start, fall_height_m=args.fall_height_m, fall_tilt_deg=args.fall_tilt_deg,
        heading_hold_gain=args.heading_hold, trace_path=args.trace, servo_gain=args.servo_gain,
        servo_predict=args.servo_predict, beam_noise=args.beam_noise, monitor_port=args.monitor_port,
    )
    if args.monitor_port is not None and args.host is None:
        ap.error("--monitor-port needs --host (the server started here needs no play mode)")
    if args.heading_hold < 0:
        ap.error("--heading-hold must be >= 0")

    def on_term(_signum: int, _frame: object) -> None:
        raise _Stop()

    signal.signal(signal.SIGTERM, on_term)
    trials: list[TrialResult] = []
    error: str | None = None
    code = 0
    try:
        run_walk_test(cfg, trials)
    except (KeyboardInterrupt, _Stop):
        error, code = "interrupted", 130
    except (AgentConnectionError, ServerDisconnected, ServerStartError, RuntimeError, OSError, ValueError) as exc:
        error, code = f"failed: {exc}", 1
    summary = summarize(trials)
    if trials:
        print(format_table(trials, summary, cfg))
    if error is not None:
        print(f"walk test {error} after {len(trials)} of {cfg.trials} trials"
              f"{' (server stopped)' if cfg.host is None else ''}", file=sys.stderr)
    if args.json and (trials or error is None):
        doc: dict[str, Any] = {
            "trials": [asdict(t) for t in trials],
            "summary": summary,
            "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
        }
        if error is not None:
            doc["error"] = error
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    return code


if __name__ == "__main__":
    sys.exit(main())
