"""Real-time walk next to CPU hogs: does a forward walk survive missed cycles?

Each trial starts a real-time, no-sync server (``--ground-truth``, which only measures)
and one type-``--type`` agent walking the forward command ``(1, 0, 0)``, while ``--hogs``
processes spin (``while True: pass``) on the same cores. The agent runs
:meth:`NaoAgent.run` as ``python -m agent_client`` does (newest perception only); the
bench only watches each perception:

* **fell**: the GT torso lower than 0.22 m or tilted more than 60 deg (walk_test's limits);
* **distance**: GT torso travel in the plane from the start of the walk, m;
* **missed cycles**: server steps the agent did not answer in time, from the server time
  ``time (now t)`` of consecutive answered perceptions (a gap of k cycles is k - 1 missed);
  the largest gap too;
* **compute**: the agent's own parse + act time per cycle (mean and max, ms);
* **steps on old commands**: from the server's log line when the agent disconnects, the robot's
  physics steps that had no new message since the step before: an answer that came after the step
  it was meant for acts a cycle late, though no perception went unanswered.

``--emulate`` replays the two real-time faults deterministically, in-process (the server's
World, the walk engine and servo as the agent runs them, the command answering perception k
acting in step k + 2 as on the server): with probability ``--late`` an answer comes after the
next step began, so that step runs on the previous, sticky velocities; with probability
``--skip`` the agent misses a perception altogether (fell behind, answers only the newer one).
``--single-drop`` drops exactly one answer at each of a range of cycles instead.

Finding (docs/walk_engine.md, "Real time"): the tuned gaits step every 2.2-3.9 cycles
(``phase_length`` 45-78 ms), and one cycle of stale velocities at some phases of the step is
enough to fall 1-2 s later; a real-time walk next to two hogs missed 5-20 % of cycles before the
agent's vision fit got 3.4x cheaper (2026-12-18: none missed).

Usage::

    .venv/bin/python bench/realtime_walk.py                        # 3 trials, 60 s, 2 hogs
    .venv/bin/python bench/realtime_walk.py --trials 5 --hogs 2 --seconds 60 --json out.json
    .venv/bin/python bench/realtime_walk.py --hogs 0 --trials 1   # the same walk on idle cores
    .venv/bin/python bench/realtime_walk.py --emulate --late 0.05 --trials 4 --seconds 30
    .venv/bin/python bench/realtime_walk.py --emulate --single-drop 150 176 --seconds 15
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from agent_client.agent import AgentConfig, NaoAgent
from agent_client.launcher import die_with_parent
from agent_client.local_server import LocalServer
from agent_client.perception import Perception
from agent_client.position import GroundTruthSource
from nao.model import BEAM_TORSO_HEIGHT_M, CYCLE_S
from nao.spatial import tilt_deg
from server.world import World
from walk_engine import SensorInput, WalkCommand, WalkEngine, load_params
from walk_engine.tilt import TiltEstimator

sys.path.insert(0, str(Path(__file__).resolve().parent))
from server_throughput import process_cpu_s
from tune_walk import AnswerQueue

FALL_HEIGHT_M = 0.22
FALL_TILT_DEG = 60.0
#: Standing still after the beam before the walk command, s of server time.
SETTLE_S = 1.0
#: Own half, away from the ball and the other robots' default spots; the plane goes on past the field.
START = (-12.0, 4.0, 0.0)
HOG_CODE = "while True: pass"


@dataclass
class TrialResult:
    trial: int
    hogs: int
    fell: bool
    fell_at_s: float | None
    walked_s: float
    distance_m: float
    answered_cycles: int
    missed_cycles: int
    largest_gap_cycles: int
    #: Perceptions the agent dropped unread because a newer one was buffered.
    skipped_perceptions: int
    compute_ms_mean: float
    compute_ms_max: float
    gaps: dict[int, int] = field(default_factory=dict)  # gap in cycles -> how often
    #: From the server's log: physics steps of the robot, and of those the ones on old commands (the
    #: answer came after the step it was meant for: late, though every perception was answered).
    server_steps: int | None = None
    stale_steps: int | None = None
    #: CPU time the hogs got during the trial, s in all.
    hog_cpu_s: float = 0.0
    #: Steps on old commands the agent's walk engine found and made up (WalkParams.servo_late_catchup).
    late_steps_caught: int | None = None


_STALE_LINE = re.compile(r": (\d+) of its robot's (\d+) physics steps ran on old commands")


def stale_steps_from_log(server: LocalServer, wait_s: float = 3.0) -> tuple[int, int] | None:
    """(stale steps, steps) from the server's disconnect line for the agent, or None if it did not come."""
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        m = _STALE_LINE.search(server.log_tail(50))
        if m:
            return int(m.group(1)), int(m.group(2))
        time.sleep(0.1)
    return None


def start_hogs(n: int) -> list[subprocess.Popen[bytes]]:
    """``n`` busy-looping Python processes (they die with this one)."""
    return [subprocess.Popen([sys.executable, "-c", HOG_CODE], preexec_fn=die_with_parent) for _ in range(n)]


def stop_hogs(hogs: Sequence[subprocess.Popen[bytes]]) -> float:
    """Stop the hogs; returns the CPU time they got in all, s (so a run can show they really ran)."""
    cpu_s = 0.0
    for h in hogs:
        try:
            cpu_s += process_cpu_s(h.pid)
        except (OSError, IndexError, ValueError):
            pass  # already gone
        h.terminate()
    for h in hogs:
        try:
            h.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            h.kill()
            h.wait()
    return cpu_s


class WalkWatch:
    """The ``on_cycle`` hook: GT pose, server-time gaps and the stop rule of one trial."""

    def __init__(self, walk_s: float, command: tuple[float, float, float]) -> None:
        self.walk_s = walk_s
        self.command = command
        self.gt = GroundTruthSource()
        self.start_time_s: float | None = None
        self.walk_start_s: float | None = None
        self.walk_start_xy: np.ndarray | None = None
        self.last_time_s: float | None = None
        self.last_xy: np.ndarray | None = None
        self.gaps: dict[int, int] = {}
        self.answered = 0
        self.fell_at_s: float | None = None
        self.now_s = 0.0

    def __call__(self, agent: NaoAgent, perception: Perception) -> bool:
        t = perception.time_s
        if t is None:
            return True
        if self.start_time_s is None:
            self.start_time_s = t
        if self.last_time_s is not None and self.walk_start_s is not None:
            gap = max(1, round((t - self.last_time_s) / CYCLE_S))
            self.gaps[gap] = self.gaps.get(gap, 0) + 1
            self.answered += 1
        self.last_time_s = t
        self.now_s = t
        pose = self.gt.update(perception)
        if pose is None:
            return True
        if self.walk_start_s is None:
            if t - self.start_time_s >= SETTLE_S:
                self.walk_start_s, self.walk_start_xy = t, pose.pos_m[:2].copy()
                agent.set_command(*self.command)
            return True
        self.last_xy = pose.pos_m[:2].copy()
        if pose.pos_m[2] < FALL_HEIGHT_M or pose.tilt_deg > FALL_TILT_DEG:
            self.fell_at_s = t - self.walk_start_s
            return False
        return t - self.walk_start_s < self.walk_s

    @property
    def distance_m(self) -> float:
        if self.walk_start_xy is None or self.last_xy is None:
            return 0.0
        return float(np.hypot(*(self.last_xy - self.walk_start_xy)))


def run_trial(trial: int, args: argparse.Namespace) -> TrialResult:
    """One server, one agent, ``args.hogs`` hogs, ``args.seconds`` of walking (or until a fall)."""
    server = LocalServer(sync=False, real_time=True, seed=args.seed + trial, extra_args=["--ground-truth"])
    hogs: list[subprocess.Popen[bytes]] = []
    with server:
        agent = NaoAgent(AgentConfig(port=server.agent_port, robot_type=args.type, beam=START,
                                     params_path=args.params))
        agent.connect()
        try:
            agent.handshake()
            hogs = start_hogs(args.hogs)
            watch = WalkWatch(args.seconds, (1.0, 0.0, 0.0))
            agent.run(on_cycle=watch)
        finally:
            agent.close()
            hog_cpu_s = stop_hogs(hogs)
        stale = stale_steps_from_log(server)
    s = agent.stats
    missed = sum((g - 1) * n for g, n in watch.gaps.items())
    walked_s = (watch.now_s - watch.walk_start_s) if watch.walk_start_s is not None else 0.0
    return TrialResult(
        trial=trial, hogs=args.hogs, fell=watch.fell_at_s is not None, fell_at_s=watch.fell_at_s,
        walked_s=walked_s, distance_m=watch.distance_m, answered_cycles=watch.answered, missed_cycles=missed,
        largest_gap_cycles=max(watch.gaps, default=0), skipped_perceptions=s.skipped_perceptions,
        compute_ms_mean=s.compute_ms_mean, compute_ms_max=1000.0 * s.compute_s_max, gaps=dict(sorted(watch.gaps.items())),
        stale_steps=stale[0] if stale else None, server_steps=stale[1] if stale else None, hog_cpu_s=hog_cpu_s,
        late_steps_caught=getattr(agent.engine, "late_steps_caught", None),
    )


def emulated_trial(world: World, robot_type: int, seconds: float, rng: np.random.Generator, late_p: float,
                   skip_p: float, drop_cycle: int | None = None, params_path: str | None = None) -> tuple[float | None, float]:
    """One emulated real-time walk; returns (fall time after the walk started in s or None, distance m)."""
    rid = world.robot_ids[0]
    world.reset_robot(rid, (0.0, 0.0, BEAM_TORSO_HEIGHT_M), -90.0)
    engine = WalkEngine(robot_type, load_params(params_path) if params_path else load_params())
    tilt = TiltEstimator()
    settle = round(SETTLE_S / CYCLE_S)
    answers = AnswerQueue()
    start_xy: np.ndarray | None = None
    pos = np.zeros(3)
    for k in range(settle + round(seconds / CYCLE_S)):
        for effector, v in (answers.arrived(k) or {}).items():
            world.set_joint_velocity(rid, effector, v)
        world.step()
        sense = world.sense(rid)
        pos, quat = world.torso_pose(rid)
        walking = k >= settle
        if walking and start_xy is None:
            start_xy = pos[:2].copy()
        if pos[2] < FALL_HEIGHT_M or tilt_deg(quat) > FALL_TILT_DEG:
            return (k - settle) * CYCLE_S, float(np.hypot(*(pos[:2] - start_xy))) if start_xy is not None else 0.0
        if walking and rng.random() < skip_p:
            continue
        roll, pitch = tilt.update(sense.gyro_dps, sense.acc_mps2)
        targets = engine.step(WalkCommand(1.0, 0.0, 0.0) if walking else WalkCommand(),
                              SensorInput(sense.joint_deg, sense.gyro_dps, sense.acc_mps2, roll, pitch))
        velocities = engine.servo(targets, sense.joint_deg)
        if drop_cycle is not None and k == settle + drop_cycle:
            continue  # this one answer never acts
        answers.send(k, velocities, late=walking and rng.random() < late_p)
    return None, float(np.hypot(*(pos[:2] - start_xy))) if start_xy is not None else 0.0


def run_emulated(args: argparse.Namespace) -> int:
    """``--emulate``: trials with random late/skipped answers, or one dropped answer per ``--single-drop`` cycle."""
    falls = 0
    with World() as world:
        world.add_robot(args.type, (0.0, 0.0, BEAM_TORSO_HEIGHT_M), -90.0)
        emulated_trial(world, args.type, 1.0, np.random.default_rng(0), 0.0, 0.0)  # the first reset settles the World
        if args.single_drop:
            first, last = args.single_drop
            for c in range(first, last):
                fell_at, dist = emulated_trial(world, args.type, args.seconds, np.random.default_rng(0), 0.0, 0.0,
                                               drop_cycle=c, params_path=args.params)
                falls += fell_at is not None
                print(f"answer of walk cycle {c} dropped: "
                      f"{f'FELL at {fell_at:.2f} s' if fell_at is not None else 'no fall'}, {dist:.1f} m", flush=True)
            print(f"{last - first} single drops: {falls} falls")
            return 0
        for k in range(args.trials):
            fell_at, dist = emulated_trial(world, args.type, args.seconds, np.random.default_rng(args.seed + k),
                                           args.late, args.skip, params_path=args.params)
            falls += fell_at is not None
            print(f"emulated trial {k} (late {args.late:g}, skip {args.skip:g}): "
                  f"{f'FELL at {fell_at:.2f} s' if fell_at is not None else 'no fall'}, {dist:.1f} m", flush=True)
    print(f"{args.trials} emulated trials: {falls} falls")
    return 1 if falls else 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=60.0, help="server time of walking per trial (s)")
    ap.add_argument("--hogs", type=int, default=2, help="busy processes beside the server and agent")
    ap.add_argument("--type", type=int, default=0, choices=range(5))
    ap.add_argument("--params", default=None, help="walk parameter file (default: the shipped one)")
    ap.add_argument("--seed", type=int, default=0, help="server seed of trial 0 (trial k: seed + k)")
    ap.add_argument("--json", default=None, help="write the trials as JSON here")
    ap.add_argument("--emulate", action="store_true", help="in-process, deterministic: random late/skipped answers")
    ap.add_argument("--late", type=float, default=0.05, help="--emulate: chance an answer misses its step")
    ap.add_argument("--skip", type=float, default=0.0, help="--emulate: chance a perception goes unanswered")
    ap.add_argument("--single-drop", type=int, nargs=2, metavar=("FIRST", "LAST"), default=None,
                    help="--emulate: one trial per walk cycle in [FIRST, LAST) whose answer alone is dropped")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.emulate:
        return run_emulated(args)
    results: list[TrialResult] = []
    for k in range(args.trials):
        wall = time.monotonic()
        r = run_trial(k, args)
        results.append(r)
        missed_pct = 100.0 * r.missed_cycles / max(1, r.missed_cycles + r.answered_cycles)
        print(f"trial {k}: {f'FELL at {r.fell_at_s:.1f} s' if r.fell else 'no fall'}, walked {r.walked_s:.1f} s "
              f"{r.distance_m:.1f} m; missed {r.missed_cycles} cycles ({missed_pct:.1f} %), largest gap "
              f"{r.largest_gap_cycles} cycles, skipped {r.skipped_perceptions}; compute {r.compute_ms_mean:.2f} ms "
              f"mean, {r.compute_ms_max:.1f} max; gaps {r.gaps}; steps on old commands "
              f"{r.stale_steps if r.stale_steps is not None else '?'} of {r.server_steps or '?'} "
              f"(made up by the agent: {r.late_steps_caught if r.late_steps_caught is not None else '?'}); "
              f"hogs got {r.hog_cpu_s:.0f} s CPU; "
              f"wall {time.monotonic() - wall:.0f} s", flush=True)
    falls = sum(r.fell for r in results)
    print(f"{len(results)} trials, {args.hogs} hogs, type {args.type}: {falls} falls; "
          f"missed cycles {sum(r.missed_cycles for r in results)} in total, "
          f"distance mean {sum(r.distance_m for r in results) / max(1, len(results)):.1f} m")
    if args.json:
        with open(args.json, "w") as f:
            json.dump([asdict(r) for r in results], f, indent=1)
    return 1 if falls else 0


if __name__ == "__main__":
    sys.exit(main())
