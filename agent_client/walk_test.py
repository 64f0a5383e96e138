"""``python -m agent_client.walk_test``: the straight-walk test of the paper's Table 2.

Per trial: a fresh robot (a new agent connection, so the server builds a new
one) is beamed facing +x, stands for ``--settle-s`` to settle, then walks at full
forward command (1, 0, 0), with a turn command that holds the start line
(``--heading-hold GAIN``, 0 for none; ``--line-gain``), damped by the heading's
rate (``--heading-rate-gain``). The trial ends when the torso has covered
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
the real one, over TCP.

Two position sources, reported separately:

- **steering** (what the heading hold reads): by default the agent's own estimate,
  :class:`agent_client.localization.VisionLocalizationSource` (vision EKF with leg
  odometry and the gyro), or leg odometry alone when the server sends no ``See``;
  ``--steer-ground-truth`` steers on the server's ground truth instead (a
  comparison, not something a real agent has).
- **measuring** (distance, drift, speed, falls): the server's ``GT`` perceptor;
  against a server without it (``--host``) See's ``mypos`` training switch, and
  without that the steering estimate itself, labelled ``ESTIMATED`` in the output.

With ground truth present and an estimate steering, each trial also reports the
localization error (torso x-y distance, estimate vs ground truth, every cycle).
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
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from agent_client.__main__ import join_signed_values
from agent_client.agent import AgentConfig, NaoAgent
from agent_client.connection import AgentConnectionError, ServerDisconnected
from agent_client.local_server import LocalServer, ServerStartError
from agent_client.localization import VisionLocalizationSource
from agent_client.perception import Perception
from agent_client.position import (
    GroundTruthSource,
    LegOdometrySource,
    PositionSource,
    TorsoPose,
    VisionTruthSource,
    leg_odometry,
)
from nao.model import CAMERA_REL_TORSO_M, CYCLE_S
from simwire.framing import encode_frame
from walk_engine import steering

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
    #: The source that measured (distance, drift, falls) and whether it is an estimate.
    position_source: str
    estimated: bool
    #: The source the heading hold steered on and whether it is an estimate.
    steering_source: str = ""
    steering_estimated: bool = False
    #: Localization error of the steering estimate vs ground truth, torso x-y, m (None: not measured).
    loc_error_median_m: float | None = None
    loc_error_p95_m: float | None = None
    #: Every cycle's localization error, m (left out of the JSON).
    loc_errors_m: list[float] = field(default_factory=list, repr=False)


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
    #: Turn command per radian of heading error, heading from the steering source (0: pure forward command).
    heading_hold_gain: float = steering.LINE_HOLD.heading_gain
    #: Heading target per metre of lateral offset from the start line, rad/m: steers back to the line.
    line_gain_rad_per_m: float = steering.LINE_HOLD.line_gain_rad_per_m
    #: The largest heading target the line hold asks for, rad.
    line_max_heading_rad: float = steering.LINE_HOLD.max_correction_rad
    #: Turn command per rad/s of heading rate (the hold's damping; 0: heading and line terms only). Without it
    #: type 1's heading swung at 0.6 Hz and grew until it fell (4 of 20); 0.1-0.2 held it (0 of 60, issue 11).
    heading_rate_gain_s: float = steering.LINE_HOLD.rate_gain_s
    #: Cycles over which that rate is measured (one gait cycle cancels the per-step yaw sway).
    heading_rate_window_cycles: int = steering.LINE_HOLD.rate_window_cycles
    #: Steer on the server's ground truth instead of the agent's own estimate (for comparisons).
    steer_ground_truth: bool = False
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


def run_measurement(run: Callable[[], object]) -> tuple[str | None, int]:
    """Run a measurement CLI's loop with SIGTERM as Ctrl-C; ``(error text or None, exit code)``.

    Interrupted: ("interrupted", 130). A server or connection failure: ("failed: ...", 1). The
    caller prints what was measured so far either way (walk_test, target_test).
    """

    def on_term(_signum: int, _frame: object) -> None:
        raise _Stop()

    signal.signal(signal.SIGTERM, on_term)
    # Ctrl-C as KeyboardInterrupt even when started with SIGINT ignored (a `cmd &` of a script does that).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        run()
    except (KeyboardInterrupt, _Stop):
        return "interrupted", 130
    except (AgentConnectionError, ServerDisconnected, ServerStartError, RuntimeError, OSError, ValueError) as exc:
        return f"failed: {exc}", 1
    return None, 0


#: Cycles to wait for a PlayOn sent to the trainer port to show in GS before sending it again.
_PLAY_ON_RESEND_CYCLES = 10
#: Perceptions looked at before choosing a position source: See (with mypos) comes every 3rd.
_SOURCE_PROBE_CYCLES = 3


def _has_gt(p: Perception) -> bool:
    return p.ground_truth is not None and p.ground_truth.torso_pos_m is not None


def _has_mypos(p: Perception) -> bool:
    return p.vision is not None and p.vision.mypos_m is not None


def _has_landmarks(p: Perception) -> bool:
    return p.vision is not None and bool(p.vision.objects_pol or p.vision.lines_pol)


def _choose_source(seen: list[Perception], robot_type: int, side: str) -> PositionSource:
    """The measuring source: ground truth when the stream carries it, else an estimate (labelled)."""
    if any(_has_gt(p) for p in seen):
        return GroundTruthSource(side)
    if any(_has_mypos(p) for p in seen):
        return VisionTruthSource(CAMERA_REL_TORSO_M[2])
    return leg_odometry(robot_type)


def _choose_steering(seen: list[Perception], robot_type: int) -> PositionSource:
    """The agent's own estimate: vision localization when See shows landmarks or lines, else leg odometry."""
    if any(_has_landmarks(p) for p in seen):
        return VisionLocalizationSource.for_robot_type(robot_type)
    return leg_odometry(robot_type)


def line_hold_turn(pose: TorsoPose, line_y_m: float, cfg: WalkTestConfig, heading_rate_rps: float = 0.0) -> float:
    """Turn command that steers back onto the line y = ``line_y_m`` heading +x, in [-1, 1].

    The law is :func:`walk_engine.steering.line_hold_turn` (heading target
    ``-clip(line_gain * (y - line_y), +-line_max_heading)``, gain ``heading_hold_gain``, minus
    ``heading_rate_gain_s`` x ``heading_rate_rps``).
    """
    return steering.line_hold_turn(
        float(pose.pos_m[1]) - line_y_m, math.radians(pose.heading_deg), 0.0, heading_gain=cfg.heading_hold_gain,
        line_gain_rad_per_m=cfg.line_gain_rad_per_m, max_correction_rad=cfg.line_max_heading_rad,
        turn0=cfg.command[2], heading_rate_rps=heading_rate_rps, rate_gain_s=cfg.heading_rate_gain_s)


def run_trial(cfg: WalkTestConfig, host: str, port: int, trial: int, trace: TextIO | None = None) -> TrialResult:
    """Connect a fresh agent, beam, settle, walk; return the measurements.

    With ``cfg.heading_hold_gain`` > 0 the turn command steers back onto the start
    line (:func:`line_hold_turn`), on the agent's own estimate unless
    ``cfg.steer_ground_truth``; the measuring source never steers then.
    """
    agent = NaoAgent(AgentConfig(
        host=host, port=port, team=cfg.team, unum=0, robot_type=cfg.robot_type, params_path=cfg.params_path,
        command=(0.0, 0.0, 0.0), beam=(cfg.start_xy_m[0], cfg.start_xy_m[1], 0.0), recv_timeout_s=60.0,
        servo_gain=cfg.servo_gain, servo_predict=cfg.servo_predict,
    ))
    agent.connect()
    try:
        perception = agent.handshake()
        measure: PositionSource | None = None
        steer: PositionSource | None = None
        pose: TorsoPose | None = None
        steer_pose: TorsoPose | None = None
        # Settle: stand for settle_s; the first cycles after the beam still show the old pose.
        seen: list[Perception] = []
        for _ in range(max(2 * _SOURCE_PROBE_CYCLES, round(cfg.settle_s / CYCLE_S))):
            perception = agent.receive()
            if measure is None:
                seen.append(perception)
                if len(seen) >= _SOURCE_PROBE_CYCLES:
                    measure = _choose_source(seen, cfg.robot_type, agent.side or "left")
                    steer = measure if cfg.steer_ground_truth else _choose_steering(seen, cfg.robot_type)
                    if cfg.steer_ground_truth and not isinstance(measure, GroundTruthSource):
                        raise RuntimeError("--steer-ground-truth: the server sends no GT perceptor "
                                           "(start it with --ground-truth)")
                    _reset_at_beam(measure, cfg)
                    if steer is not measure:
                        _reset_at_beam(steer, cfg)
            if measure is not None and steer is not None:
                pose = measure.update(perception) or pose
                steer_pose = (pose if steer is measure else steer.update(perception)) or steer_pose
            agent.act(perception)
        assert measure is not None and steer is not None
        if pose is None or steer_pose is None:
            raise RuntimeError(f"{measure.name} / {steer.name}: no torso pose during the settle phase")
        start: TorsoPose = pose
        line_y_m = float(steer_pose.pos_m[1])
        compare = not measure.estimated and steer.estimated
        loc_errors_m: list[float] = []
        start_time_s: float | None = None
        keep_play_on = cfg.host is not None and cfg.monitor_port is not None
        if keep_play_on:
            set_play_mode(cfg.host, cfg.monitor_port, "PlayOn", game_time_s=0.0)  # type: ignore[arg-type]
        play_on_sent_cycle = 0
        agent.set_command(*cfg.command)
        turn = cfg.command[2]
        heading_rate = steering.HeadingRate(cfg.heading_rate_window_cycles)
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
            new_pose = measure.update(perception)
            if new_pose is not None:
                pose = new_pose
            new_steer = new_pose if steer is measure else steer.update(perception)
            if new_steer is not None:
                steer_pose = new_steer
            if compare and new_pose is not None and new_steer is not None:
                loc_errors_m.append(float(np.hypot(*(new_steer.pos_m[:2] - new_pose.pos_m[:2]))))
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
                            f"{pose.heading_deg:.2f},{pose.tilt_deg:.2f},{turn:.3f},{steer_pose.pos_m[0]:.4f},"
                            f"{steer_pose.pos_m[1]:.4f},{steer_pose.heading_deg:.2f}\n")
            if elapsed_s >= cfg.timeout_s:
                break
            rate_rps = heading_rate.update(math.radians(steer_pose.heading_deg))
            if cfg.heading_hold_gain > 0.0 and math.isfinite(steer_pose.heading_deg):
                turn = line_hold_turn(steer_pose, line_y_m, cfg, rate_rps)
                agent.set_command(cfg.command[0], cfg.command[1], turn)
            agent.act(perception)
        loc_median = loc_p95 = None
        if loc_errors_m:
            loc_median, loc_p95 = (float(v) for v in np.percentile(loc_errors_m, [50, 95]))
        log.info("trial %d: %s after %.2f s sim, %.2f m, drift %.2f m%s", trial,
                 "reached" if reached else ("FELL" if fell else "timeout"), elapsed_s, progress_m, max_drift_m,
                 f", localization error median {loc_median:.3f} m p95 {loc_p95:.3f} m" if loc_errors_m else "")
        return TrialResult(
            time_s=elapsed_s if reached else None,
            speed_mps=progress_m / elapsed_s if reached and elapsed_s > 0 else None,
            max_drift_m=max_drift_m, fell=fell, reached=reached, distance_m=progress_m, elapsed_s=elapsed_s,
            start_heading_deg=start.heading_deg, position_source=measure.name, estimated=measure.estimated,
            steering_source=steer.name, steering_estimated=steer.estimated,
            loc_error_median_m=loc_median, loc_error_p95_m=loc_p95, loc_errors_m=loc_errors_m,
        )
    finally:
        agent.close()


def _reset_at_beam(source: PositionSource, cfg: WalkTestConfig) -> None:
    """Estimates start at the beam spot (the agent knows where it sent itself; beam noise is not known)."""
    if isinstance(source, VisionLocalizationSource):
        source.reset((cfg.start_xy_m[0], cfg.start_xy_m[1], 0.0))
    elif isinstance(source, LegOdometrySource):
        source.reset(start_xy_m=cfg.start_xy_m, start_heading_deg=0.0)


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
        "localization_error_m": _percentiles([e for t in trials for e in t.loc_errors_m]),
    }


def _percentiles(errors_m: list[float]) -> dict[str, float | None]:
    """Median and 95th percentile of localization errors (m) and their count; None without samples."""
    if not errors_m:
        return {"median": None, "p95": None, "samples": 0}
    median, p95 = (float(v) for v in np.percentile(errors_m, [50, 95]))
    return {"median": median, "p95": p95, "samples": len(errors_m)}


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
        f"(line hold {cfg.heading_hold_gain:g} turn/rad, {cfg.line_gain_rad_per_m:g} rad/m; "
        f"params {cfg.params_path or 'engine default'})",
        f"steered by: {trials[0].steering_source if trials else '-'}"
        f"{'' if cfg.heading_hold_gain > 0 else ' (heading hold off: nothing steered)'}",
        f"measured by: {trials[0].position_source if trials else '-'}",
        f"{'':>10} {'avg':>8} {'max':>8} {'min':>8}",
        f"{'time_s':>10} {_fmt(ts['avg']):>8} {_fmt(ts['max']):>8} {_fmt(ts['min']):>8}",
        f"{'speed_mps':>10} {_fmt(sp['avg'], '.3f'):>8} {_fmt(sp['max'], '.3f'):>8} {_fmt(sp['min'], '.3f'):>8}",
        f"falls: {summary['falls']}/{len(trials)}   reached: {summary['reached']}/{len(trials)}   "
        f"max drift: {_fmt(summary['max_drift_m'])} m",
    ]
    loc = summary.get("localization_error_m") or {}
    if loc.get("samples"):
        lines.append(f"localization error (steering estimate vs ground truth, torso x-y, every cycle): "
                     f"median {loc['median']:.3f} m, p95 {loc['p95']:.3f} m, {loc['samples']} samples")
    if any(t.estimated for t in trials):
        lines.append("NOTE: positions are ESTIMATED (the server sent no ground truth)")
    return "\n".join(lines)


@contextmanager
def measurement_server(host: str | None, port: int, seed: int,
                       beam_noise: bool) -> Iterator[tuple[str, int, LocalServer | None]]:
    """``(host, port, server)`` of the server a measurement CLI runs against.

    The given ``host:port`` (server None), or, when ``host`` is None, a local sync server with
    ground truth (which only measures) and SimSpark's seeded beam noise, started here and always
    stopped.
    """
    if host is not None:
        yield host, port, None
        return
    with LocalServer(sync=True, real_time=False, seed=seed,
                     extra_args=["--ground-truth", "--beam-noise" if beam_noise else "--no-beam-noise"]) as server:
        log.info("started server: %s", server.ready_line)
        yield server.host, server.agent_port, server


def before_next_robot(server: LocalServer | None) -> None:
    """Between two runs on one server: fail if the local server died, then let it remove the last robot."""
    if server is not None and not server.running:
        raise ServerDisconnected(f"the server process died:\n{server.log_tail()}")
    time.sleep(0.05)  # lets the server remove the previous robot before the next init


def run_walk_test(
    cfg: WalkTestConfig, trials: list[TrialResult] | None = None
) -> tuple[list[TrialResult], dict[str, Any]]:
    """All trials, starting (and always stopping) a local server when ``cfg.host`` is None.

    Finished trials are appended to ``trials`` as they end, so a caller keeps them
    when a later trial fails or the run is interrupted.
    """
    trials = [] if trials is None else trials
    with measurement_server(cfg.host, cfg.port, cfg.seed, cfg.beam_noise) as (host, port, server):
        trace = open(cfg.trace_path, "w") if cfg.trace_path else None
        if trace is not None:
            trace.write("trial,time_s,x_m,y_m,z_m,heading_deg,tilt_deg,turn,steer_x_m,steer_y_m,steer_heading_deg\n")
        try:
            for k in range(cfg.trials):
                trials.append(run_trial(cfg, host, port, k + 1, trace))
                before_next_robot(server)
        finally:
            if trace is not None:
                trace.close()
        return trials, summarize(trials)


def _pair(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in metres, got {text!r}") from None
    return x, y


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m agent_client.walk_test", description=__doc__.split("\n\n")[0])
    ap.add_argument("--type", dest="robot_type", type=int, choices=range(5), default=0, metavar="{0..4}",
                    help="Nao robot type (default 0); the walk applies its per-type overrides")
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
                    help="steer back onto the start line: turn = GAIN * (target - heading_rad), pose from the "
                         "agent's own estimate (default %(default)s; 0: pure forward command)")
    ap.add_argument("--line-gain", type=float, default=0.5, metavar="RAD_PER_M",
                    help="heading target per metre off the start line (default %(default)s; 0: heading only)")
    ap.add_argument("--heading-rate-gain", type=float, default=WalkTestConfig.heading_rate_gain_s, metavar="S",
                    help="the hold's damping: turn -= S * heading rate (rad/s) (default %(default)s; 0: none)")
    ap.add_argument("--heading-rate-window", type=int, default=WalkTestConfig.heading_rate_window_cycles,
                    metavar="CYCLES", help="cycles the heading rate is measured over (default %(default)s)")
    ap.add_argument("--steer-ground-truth", action="store_true",
                    help="steer on the server's GT perceptor instead of the agent's estimate (comparisons only)")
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
        line_gain_rad_per_m=args.line_gain, steer_ground_truth=args.steer_ground_truth,
        heading_rate_gain_s=args.heading_rate_gain, heading_rate_window_cycles=args.heading_rate_window,
    )
    if args.monitor_port is not None and args.host is None:
        ap.error("--monitor-port needs --host (the server started here needs no play mode)")
    if args.heading_hold < 0:
        ap.error("--heading-hold must be >= 0")
    if args.heading_rate_gain < 0:
        ap.error("--heading-rate-gain must be >= 0")
    if args.heading_rate_window < 1:
        ap.error("--heading-rate-window must be >= 1 cycle")

    trials: list[TrialResult] = []
    error, code = run_measurement(lambda: run_walk_test(cfg, trials))
    summary = summarize(trials)
    if trials:
        print(format_table(trials, summary, cfg))
    if error is not None:
        print(f"walk test {error} after {len(trials)} of {cfg.trials} trials"
              f"{' (server stopped)' if cfg.host is None else ''}", file=sys.stderr)
    if args.json and (trials or error is None):
        doc: dict[str, Any] = {
            "trials": [{k: v for k, v in asdict(t).items() if k != "loc_errors_m"} for t in trials],
            "summary": summary,
            "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()},
        }
        if error is not None:
            doc["error"] = error
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    return code


if __name__ == "__main__":
    sys.exit(main())
