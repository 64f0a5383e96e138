"""Cost of the agent's vision localization per cycle, on recorded perceptions of a walking robot.

The first run records: a local server (sync, no real time, ``--ground-truth``, beam noise, seeded)
for ``--seconds`` simulated seconds of one type-``--type`` robot beamed to ``--start`` and walking on
``--command`` (no steering), every raw perception kept in ``--perceptions`` (gzip, one per line).
Later runs only replay that file, single-process, no server: each perception is parsed once (not
timed), then :meth:`VisionLocalizationSource.update` is timed with ``time.perf_counter`` on every
cycle, ``--repeat`` times over. Prints ms per update on the vision cycles (every 3rd: the Gauss-Newton
fit) and on the others (odometry + the EKF predict), mean / median / p99 / max, and the estimate's
torso x-y error against the recording's GT perceptor while walking (median / p95 / max m) as a check that a cheaper
fit estimates the same thing. ``--poses-out`` saves the estimated poses (n, 3) (x m, y m, heading rad;
NaN before the first fix) to compare two implementations on the same perceptions. Measures only::

    .venv/bin/python bench/localization_cost.py [--record] [--repeat 3] [--poses-out poses.npy]
"""

from __future__ import annotations

import argparse
import gzip
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from agent_client.agent import AgentConfig, NaoAgent
from agent_client.local_server import LocalServer
from agent_client.localization import VisionLocalizationSource
from agent_client.perception import Perception, parse_perception
from agent_client.position import GroundTruthSource
from nao.model import CYCLE_S

#: Cycles the robot stands after the beam before it walks (the first ones still show where it was built).
_SETTLE_CYCLES = round(1.0 / CYCLE_S)


def record(path: Path, robot_type: int, seconds: float, command: tuple[float, float, float],
           start_xy_m: tuple[float, float], seed: int) -> int:
    """Walk one robot on its own server and write every raw perception after the beam to ``path``."""
    payloads: list[bytes] = []
    with LocalServer(sync=True, real_time=False, seed=seed, extra_args=["--ground-truth", "--beam-noise"]) as server:
        agent = NaoAgent(AgentConfig(host=server.host, port=server.agent_port, team="LocCost", robot_type=robot_type,
                                     beam=(start_xy_m[0], start_xy_m[1], 0.0), skip_stale_perceptions=False))
        agent.connect()
        try:
            agent.handshake()
            assert agent.connection is not None
            conn = agent.connection
            raw_receive = conn.receive

            def receive_and_keep() -> bytes:
                payload = raw_receive()
                payloads.append(payload)
                return payload

            conn.receive = receive_and_keep  # type: ignore[method-assign]  # a recording tap, this bench only
            for k in range(round(seconds / CYCLE_S)):
                if k == _SETTLE_CYCLES:  # stand after the beam, then walk
                    agent.set_command(*command)
                agent.act(agent.receive())
        finally:
            agent.close()
    if any(b"\n" in p for p in payloads):
        raise RuntimeError("a perception holds a newline: the one-per-line file cannot keep it")
    path.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(path, "wb") as f:
        f.write(b"\n".join(payloads) + b"\n")
    return len(payloads)


def load(path: Path) -> list[Perception]:
    with gzip.open(path, "rb") as f:
        return [parse_perception(line) for line in f.read().splitlines() if line]


def replay(perceptions: list[Perception], robot_type: int, start_xy_m: tuple[float, float],
           side: str) -> tuple[list[float], list[float], list[float], np.ndarray]:
    """(vision-cycle update s, other-cycle update s, x-y errors m vs GT, poses (n, 3)) of one pass."""
    source = VisionLocalizationSource.for_robot_type(robot_type)
    source.reset((start_xy_m[0], start_xy_m[1], 0.0))  # the beam spot, as walk_test does (noise unknown)
    truth = GroundTruthSource(side)
    t_vision: list[float] = []
    t_other: list[float] = []
    errors_m: list[float] = []
    poses = np.full((len(perceptions), 3), np.nan)
    for k, p in enumerate(perceptions):
        t0 = time.perf_counter()
        pose = source.update(p)
        dt = time.perf_counter() - t0
        (t_vision if p.vision is not None else t_other).append(dt)
        gt = truth.update(p)
        if pose is not None:
            poses[k] = (pose.pos_m[0], pose.pos_m[1], np.radians(pose.heading_deg))
            if gt is not None and k >= _SETTLE_CYCLES:
                errors_m.append(float(np.hypot(*(pose.pos_m[:2] - gt.pos_m[:2]))))
    return t_vision, t_other, errors_m, poses


def _ms_row(name: str, xs: list[float]) -> str:
    s = sorted(xs)
    p99 = s[min(len(s) - 1, int(0.99 * len(s)))]
    return (f"{name:<34} {len(s):>6} {1000 * statistics.fmean(s):8.3f} {1000 * statistics.median(s):8.3f} "
            f"{1000 * p99:8.3f} {1000 * s[-1]:8.3f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--type", dest="robot_type", type=int, default=0)
    ap.add_argument("--seconds", type=float, default=15.0, help="simulated seconds to record (default %(default)s)")
    ap.add_argument("--command", default="0.6,0,0.2", help="walk command vx,vy,turn (default %(default)s)")
    ap.add_argument("--start", default="-5,0", help="beam spot x,y m, heading +x (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="server seed: the beam and vision noise (default %(default)s)")
    ap.add_argument("--perceptions", type=Path, default=None,
                    help="recording file (default: one per type/seed/command/seconds in the temp dir)")
    ap.add_argument("--record", action="store_true", help="record again even if the file exists")
    ap.add_argument("--repeat", type=int, default=3, help="replay passes, all timed (default %(default)s)")
    ap.add_argument("--poses-out", type=Path, default=None, help="save the first pass's poses (.npy)")
    args = ap.parse_args()
    command_v = [float(v) for v in args.command.split(",")]
    start_v = [float(v) for v in args.start.split(",")]
    if len(command_v) != 3 or len(start_v) != 2:
        ap.error("--command needs vx,vy,turn and --start x,y")
    command = (command_v[0], command_v[1], command_v[2])
    start = (start_v[0], start_v[1])
    path = args.perceptions or Path(tempfile.gettempdir()) / (
        f"gaitforge_loc_t{args.robot_type}_s{args.seed}_{args.command.replace(',', '_')}_{args.seconds:g}s"
        f"_{args.start.replace(',', '_')}.txt.gz")
    if args.record or not path.exists():
        t0 = time.monotonic()
        n = record(path, args.robot_type, args.seconds, command, start, args.seed)
        print(f"recorded {n} perceptions to {path} in {time.monotonic() - t0:.1f} s")
    perceptions = load(path)
    t_vision: list[float] = []
    t_other: list[float] = []
    errors_m: list[float] = []
    for k in range(args.repeat):
        tv, to, errors_m, poses = replay(perceptions, args.robot_type, start, "left")
        if k == 0 and args.poses_out is not None:
            np.save(args.poses_out, poses)
        if k > 0 or args.repeat == 1:  # the first pass warms caches up
            t_vision += tv
            t_other += to
    print(f"VisionLocalizationSource.update on {path.name}: {len(perceptions)} perceptions, robot type "
          f"{args.robot_type}, {args.repeat} passes (the first not timed when more than one)")
    print(f"{'ms per update':<34} {'n':>6} {'mean':>8} {'median':>8} {'p99':>8} {'max':>8}")
    print(_ms_row("vision cycles (predict + fit)", t_vision))
    print(_ms_row("other cycles (predict)", t_other))
    if errors_m:
        med, p95 = np.percentile(errors_m, [50, 95])
        print(f"x-y error vs GT: median {med:.4f} m, p95 {p95:.4f} m, max {max(errors_m):.4f} m "
              f"({len(errors_m)} cycles)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
