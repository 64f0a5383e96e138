"""Probe the walk engine's omnidirectional commands in-process: speed, turn rate and falls per command.

The walk engine drives ``server.world.World`` directly, the way
``bench/tune_walk.py`` does (the server's 2-cycle action delay, the agent-side
``TiltEstimator``, the set's own servo via ``WalkEngine.servo``), but with no
heading hold: each command is held open loop for ``--seconds`` after
``--settle`` s of standing. Measured on ground truth: forward and lateral
speed along the robot's own heading (m/s), turn rate (deg/s, > 0 = counter-
clockwise, unwrapped), fall (torso below 0.25 m or tilted beyond 60 deg).
Seeds perturb the beam yaw (+-2 deg) and the settle time, as in tune_walk.

Examples::

    .venv/bin/python bench/walk_turning.py                       # the default command list, seeds 0-1
    .venv/bin/python bench/walk_turning.py --commands '0,0,0.3;1,0,-0.1' --seeds 0 1 2
    .venv/bin/python bench/walk_turning.py --type 1 --params walk_engine/params/default.toml --json /tmp/turn.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from nao.model import BEAM_TORSO_HEIGHT_M, CYCLE_S
from nao.spatial import heading_rad, tilt_deg
from server.world import World
from walk_engine import SensorInput, TiltEstimator, WalkCommand, WalkEngine, WalkParams, load_params

#: The torso counts as fallen below this height, m, or when its up axis tilts more than this, deg.
FALL_HEIGHT_M = 0.25
FALL_TILT_DEG = 60.0

#: (vx, vy, turn) fractions probed by default: turns on the spot, turns mixed with steps,
#: backwards, sideways and diagonals (the cases of issue #11's turning finding).
DEFAULT_COMMANDS: tuple[tuple[float, float, float], ...] = (
    (1.0, 0.0, 0.0),
    (0.0, 0.0, 0.3), (0.0, 0.0, -0.3), (0.0, 0.0, 0.5), (0.0, 0.0, -0.5), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0),
    (1.0, 0.0, 0.05), (1.0, 0.0, 0.1), (1.0, 0.0, -0.1), (1.0, 0.0, 0.2), (1.0, 0.0, -0.2),
    (0.5, 0.0, 0.15), (0.5, 0.0, -0.15),
    (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, -1.0, 0.0),
    (0.6, 0.6, 0.0), (-0.6, -0.6, 0.0), (-0.4, -0.4, 0.0), (-0.5, 0.5, 0.0),
)


@dataclass
class CommandResult:
    """One command held open loop.

    Speeds (m/s) integrate each cycle's torso displacement in the robot's
    heading of that cycle, so a turning walk's speed is its speed along its
    own axes (a start-frame displacement would measure the chord of the arc);
    the turn rate (deg/s, > 0 = left) is unwrapped, so fast turns do not alias.
    """

    command: tuple[float, float, float]
    seed: int
    fwd_mps: float
    left_mps: float
    turn_dps: float
    fell: bool
    walked_s: float


def run_command(params: WalkParams, command: tuple[float, float, float], seconds: float = 10.0,
                settle_s: float = 1.0, seed: int = 0, robot_type: int = 0,
                world: World | None = None) -> CommandResult:
    """Beam facing +x, stand ``settle_s`` (+0..0.3 s), then hold ``command`` for ``seconds`` or until a fall."""
    rng = np.random.default_rng(seed)
    own_world = world is None
    w = world if world is not None else World()
    try:
        if not w.robot_ids:
            w.add_robot(robot_type, (0.0, 0.0, BEAM_TORSO_HEIGHT_M), -90.0)
        rid = w.robot_ids[0]
        w.reset_robot(rid, (0.0, 0.0, BEAM_TORSO_HEIGHT_M), -90.0 + float(rng.uniform(-2.0, 2.0)))
        engine = WalkEngine(robot_type, params)
        tilt = TiltEstimator()
        pending: deque[dict[str, float]] = deque()
        settle_cycles = int(round((settle_s + float(rng.uniform(0.0, 0.3))) / CYCLE_S))
        walk_cycles = int(round(seconds / CYCLE_S))
        start: tuple[np.ndarray, float] | None = None
        unwrapped_yaw = last_yaw = 0.0
        last_xy = np.zeros(2)
        body_fwd_m = body_left_m = 0.0  # path integrated in the robot's own heading frame
        fell = False
        walked = 0
        for k in range(settle_cycles + walk_cycles):
            if len(pending) == 2:  # the command answered to perception k-2 acts in this step
                for eff, v in pending.popleft().items():
                    w.set_joint_velocity(rid, eff, v)
            w.step()
            sense = w.sense(rid)
            pos, quat = w.torso_pose(rid)
            yaw = heading_rad(quat)
            unwrapped_yaw += math.remainder(yaw - last_yaw, 2.0 * math.pi)  # turns of any size, no wrap
            last_yaw = yaw
            if start is not None:
                d = pos[:2] - last_xy
                body_fwd_m += d[0] * math.cos(yaw) + d[1] * math.sin(yaw)
                body_left_m += -d[0] * math.sin(yaw) + d[1] * math.cos(yaw)
            last_xy = pos[:2].copy()
            if pos[2] < FALL_HEIGHT_M or tilt_deg(quat) > FALL_TILT_DEG:
                fell = True
                break
            roll, pitch = tilt.update(sense.gyro_dps, sense.acc_mps2)
            if k < settle_cycles:
                cmd = WalkCommand()
            else:
                if start is None:
                    start = (pos[:2].copy(), unwrapped_yaw)
                walked += 1
                cmd = WalkCommand(*command)
            targets = engine.step(cmd, SensorInput(sense.joint_deg, sense.gyro_dps, sense.acc_mps2, roll, pitch))
            pending.append(engine.servo(targets, sense.joint_deg))
        pos, _ = w.torso_pose(rid)
        walked_s = walked * CYCLE_S
        if start is None or walked_s == 0.0:
            return CommandResult(command, seed, 0.0, 0.0, 0.0, fell, 0.0)
        return CommandResult(command, seed, body_fwd_m / walked_s, body_left_m / walked_s,
                             math.degrees(unwrapped_yaw - start[1]) / walked_s, fell, walked_s)
    finally:
        if own_world:
            w.close()


def _parse_commands(text: str) -> list[tuple[float, float, float]]:
    """``"vx,vy,turn;vx,vy,turn;..."`` -> commands (one string, so negative values need no escaping)."""
    out = []
    for item in text.split(";"):
        parts = [float(v) for v in item.split(",")]
        if len(parts) != 3:
            raise argparse.ArgumentTypeError(f"a command is vx,vy,turn, got {item!r}")
        WalkCommand(*parts)  # range check
        out.append((parts[0], parts[1], parts[2]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--params", type=Path, default=None, help="parameter file (default: the default set)")
    ap.add_argument("--type", type=int, default=0, help="robot type 0-4")
    ap.add_argument("--commands", type=_parse_commands, default=list(DEFAULT_COMMANDS),
                    help="'vx,vy,turn;vx,vy,turn;...' fractions (default: the issue #11 list)")
    ap.add_argument("--seconds", type=float, default=10.0, help="walk time per command, s")
    ap.add_argument("--settle", type=float, default=1.0, help="standing time before walking, s")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--json", type=Path, default=None, help="write every result here")
    a = ap.parse_args(argv)
    params = load_params(a.params) if a.params else load_params()
    results: list[CommandResult] = []
    print(f"type {a.type}, {a.seconds:g} s per command, seeds {a.seeds}")
    print("| command (vx, vy, turn) | fwd m/s | left m/s | turn deg/s | falls |")
    print("|---|---|---|---|---|")
    with World() as w:
        for command in a.commands:
            rows = [run_command(params, command, a.seconds, a.settle, s, a.type, w) for s in a.seeds]
            results += rows
            falls = [r for r in rows if r.fell]
            fall_txt = f"{len(falls)}/{len(rows)}" + (
                f" (at {', '.join(f'{r.walked_s:.1f}' for r in falls)} s)" if falls else "")
            print(f"| {command} | {np.mean([r.fwd_mps for r in rows]):+.3f} | "
                  f"{np.mean([r.left_mps for r in rows]):+.3f} | {np.mean([r.turn_dps for r in rows]):+.1f} | "
                  f"{fall_txt} |", flush=True)
    if a.json:
        a.json.write_text(json.dumps([asdict(r) for r in results], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
