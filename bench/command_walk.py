"""``python -m agent_client --command 1,0,0`` with and without its heading hold, measured by ground truth.

Per robot type and trial: the CLI's own agent (``agent_client.__main__.agent_config``: get-up on, heading
hold on, or off with ``--no-heading-hold``) is beamed at (-14, -3) facing +x on a server started here
(sync, no real time, ``--ground-truth`` and SimSpark's seeded beam noise: x, y +-5 cm, rot +-10 deg),
and walks the command until it has covered ``--distance`` m along +x or ``--seconds`` simulated
seconds have passed. The hold steers on the agent's own vision localization; the server's GT
perceptor only measures, against the start line (the GT pose at cycle :data:`START_CYCLE`, when the beam
has put the robot down: beam noise turns it up to 10 deg off +x, and it is the line it then faces that a
walk should keep): lateral offset from it, heading error from its heading, distance covered along
it, and falls (tilt > 45 deg; a get-up follows, and the hold captures anew, so a fall shows in the offsets).
Measures only; not part of ``make test``::

    .venv/bin/python bench/command_walk.py --types 0,1,2,3,4 --trials 3 [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from agent_client.__main__ import agent_config, build_parser
from agent_client.agent import NaoAgent
from agent_client.position import GroundTruthSource, TorsoPose
from agent_client.target_walk import FALLEN_TILT_DEG
from agent_client.walk_test import before_next_robot, measurement_server
from nao.model import CYCLE_S
from nao.spatial import normalize_deg

START = (-14.0, -3.0, 0.0)
#: The cycle after the beam whose GT pose is the start line (the first still shows the pose before the beam).
START_CYCLE = 2


def walk(host: str, port: int, robot_type: int, hold: bool, distance_m: float, seconds: float,
         command: str = "1,0,0") -> dict[str, Any]:
    """One CLI-style agent walking ``command`` from :data:`START`; ground-truth measurements."""
    argv = ["--host", host, "--port", str(port), "--type", str(robot_type), f"--command={command}",
            "--beam=" + ",".join(str(v) for v in START)] + ([] if hold else ["--no-heading-hold"])
    agent = NaoAgent(agent_config(build_parser().parse_args(argv)))
    gt = GroundTruthSource()
    first: TorsoPose | None = None
    last: TorsoPose | None = None
    along_m = lateral_m = heading_err_deg = 0.0
    max_lateral_m = max_heading_err_deg = 0.0
    falls = 0
    fallen = False
    cycles = 0
    agent.connect()
    try:
        agent.handshake()
        for cycles in range(1, round(seconds / CYCLE_S) + 1):
            perception = agent.receive()
            pose = gt.update(perception)
            agent.act(perception)
            if pose is None or cycles < START_CYCLE:
                continue
            if first is None:
                first = pose
            last = pose
            along_m, lateral_m = _in_line_frame(pose, first)
            heading_err_deg = normalize_deg(pose.heading_deg - first.heading_deg)
            if pose.tilt_deg > FALLEN_TILT_DEG:
                falls += int(not fallen)
                fallen = True
                continue
            fallen = False
            max_lateral_m = max(max_lateral_m, abs(lateral_m))
            max_heading_err_deg = max(max_heading_err_deg, abs(heading_err_deg))
            if along_m >= distance_m:
                break
    finally:
        agent.close()
    assert first is not None and last is not None, "the server sent no GT perceptor"
    return {
        "type": robot_type, "hold": hold, "seconds": cycles * CYCLE_S,
        "covered_m": along_m, "lateral_end_m": lateral_m, "lateral_max_m": max_lateral_m,
        "start_heading_deg": first.heading_deg, "heading_end_deg": heading_err_deg,
        "heading_max_deg": max_heading_err_deg,
        "falls": falls,
    }


def _in_line_frame(pose: TorsoPose, start: TorsoPose) -> tuple[float, float]:
    """(along m, left m) of ``pose`` from ``start``, along ``start``'s heading."""
    h = math.radians(start.heading_deg)
    dx, dy = float(pose.pos_m[0] - start.pos_m[0]), float(pose.pos_m[1] - start.pos_m[1])
    return math.cos(h) * dx + math.sin(h) * dy, -math.sin(h) * dx + math.cos(h) * dy


def _mean(rows: list[dict[str, Any]], key: str, absolute: bool = True) -> float:
    return statistics.fmean(abs(r[key]) if absolute else r[key] for r in rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--types", default="0,1,2,3,4", help="comma-separated robot types (default %(default)s)")
    ap.add_argument("--trials", type=int, default=3, help="walks per type and setting (default %(default)s)")
    ap.add_argument("--distance", type=float, default=15.0, help="metres along +x (default %(default)s)")
    ap.add_argument("--seconds", type=float, default=40.0, help="simulated seconds at most (default %(default)s)")
    ap.add_argument("--command", default="1,0,0", help="the --command VX,VY,TURN (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="server seed: the beam noise (default %(default)s)")
    ap.add_argument("--no-beam-noise", action="store_true", help="every trial starts exactly at the beam pose")
    ap.add_argument("--json", metavar="PATH", default=None, help="write every walk as JSON")
    opts = ap.parse_args()
    types = [int(t) for t in opts.types.split(",") if t.strip()]
    rows: list[dict[str, Any]] = []
    print(f"--command {opts.command}, {opts.distance:g} m or {opts.seconds:g} s, {opts.trials} trials, seed {opts.seed}, "
          f"beam noise {'off' if opts.no_beam_noise else 'on'}; hold on the agent's estimate, measured by GT")
    print(f"{'type':>4} {'hold':>4} {'covered_m':>9} {'s':>5} {'|lat_end|':>9} {'|lat|max':>9} {'|hdg_end|':>9} "
          f"{'|hdg|max':>9} {'falls':>5}  wall_s")
    with measurement_server(None, 0, opts.seed, not opts.no_beam_noise) as (host, port, server):
        for robot_type in types:
            for hold in (False, True):
                t0 = time.monotonic()
                done = []
                for _ in range(opts.trials):
                    done.append(walk(host, port, robot_type, hold, opts.distance, opts.seconds, opts.command))
                    before_next_robot(server)
                rows += done
                print(f"{robot_type:>4} {'on' if hold else 'off':>4} {_mean(done, 'covered_m', False):>9.2f} "
                      f"{_mean(done, 'seconds'):>5.1f} {_mean(done, 'lateral_end_m'):>9.2f} "
                      f"{max(r['lateral_max_m'] for r in done):>9.2f} {_mean(done, 'heading_end_deg'):>9.1f} "
                      f"{max(r['heading_max_deg'] for r in done):>9.1f} {sum(r['falls'] for r in done):>5}  "
                      f"{time.monotonic() - t0:.0f}", flush=True)
    print("(means over trials of |end values|; max: the largest over all trials; lateral and heading from the start "
          "line: GT just after the beam)")
    if opts.json:
        Path(opts.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
