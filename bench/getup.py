"""Get-up benchmark: the real agent (NaoAgent with its get-up) against the server's World, in-process.

Each trial lets the agent walk for 10-30 cycles, then lays the robot flat on its front or back
with ``World.reset_robot`` (what ``gfReset (pitch 90)`` / ``(pitch -90)`` does), arms along the
body, joints +-3 deg, at a random spot and yaw from ``--seed``, without telling the agent (as on
the TCP path); the agent, commanded to walk forward, must notice the fall from its own IMU,
stand up and walk on. Like bench/tune_walk.py the server's action delay is emulated (the
command answering perception k acts in step k + 2); ground truth only measures:

* stood: torso tilt under 25 deg and torso z over 0.3 m, held for 0.5 s, within ``--limit`` s
  (time to stand = first cycle of that hold);
* walked on: ``--walk`` m along the facing direction after standing, within ``--walk-time`` s,
  without falling again (tilt over 60 deg).

Usage::

    .venv/bin/python bench/getup.py                      # type 0, 10 face down + 10 face up
    .venv/bin/python bench/getup.py --types 0 1 2 3 4 --trials 10 --seed 3
"""

from __future__ import annotations

import argparse
import math
import statistics
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from agent_client.agent import AgentConfig, NaoAgent
from agent_client.getup import GetUp, Motion, Posture
from agent_client.perception import FootPressure, Perception
from nao.model import BEAM_TORSO_HEIGHT_M, CYCLE_S, nao_model
from nao.spatial import heading_rad, tilt_deg
from server.world import World

#: Joints of the lying start pose: arms along the body, the rest 0.
LYING_DEG = {"raj1": -90.0, "laj1": -90.0}
STAND_TILT_DEG = 25.0
STAND_Z_M = 0.3
STAND_HOLD_S = 0.5
FALL_TILT_DEG = 60.0
#: Spread of the lying start's joint angles around :data:`LYING_DEG`, deg (1 sigma).
JOINT_NOISE_DEG = 3.0


@dataclass
class Trial:
    face: str
    stood_s: float  # NaN: did not stand within the limit
    walked_m: float
    fell_again: bool
    attempts: int
    #: Highest torso centre during the first attempt, m (the tuner's partial credit).
    first_try_height_m: float = 0.0

    @property
    def ok(self) -> bool:
        return math.isfinite(self.stood_s) and not self.fell_again


def perception_of(world: World, robot_id: int) -> Perception:
    """What the agent would parse from this cycle's message (IMU, joints, foot pressure)."""
    s = world.sense(robot_id)
    feet = {name: FootPressure(c, f) for name, (c, f) in s.frp.items()}
    return Perception(time_s=world.time_s, gyro_dps=s.gyro_dps, acc_mps2=s.acc_mps2, joint_deg=dict(s.joint_deg),
                      foot_pressure=feet)


def run_trial(world: World, robot_type: int, face: str, rng: np.random.Generator, limit_s: float,
              walk_m: float, walk_time_s: float, motions: Mapping[Posture, Motion] | None = None,
              first_try_only: bool = False) -> Trial:
    """One fall and get-up, started as on the TCP path (tests/agent_client/test_getup.py).

    The robot first walks upright for a random 10 to 30 cycles; then it is put down lying
    (``World.reset_robot``, as ``gfReset`` does), a small random yaw, spot and joint-angle
    offset from ``rng``, while the agent, not told, keeps answering: the walk's last two
    commands still act after the reset and the walk drives the legs until the fall is confirmed.
    ``motions`` replaces the get-up tables (the tuner's candidates); ``first_try_only`` ends the
    trial at the first retry (bench/tune_getup.py's trials).
    """
    if not world.robot_ids:
        world.add_robot(robot_type, (0.0, 0.0, 0.4), 0.0)
    rid = world.robot_ids[0]
    yaw = float(rng.uniform(-180.0, 180.0))
    x, y = (float(v) for v in rng.uniform(-1.0, 1.0, 2))
    agent = NaoAgent(AgentConfig(robot_type=robot_type, command=(1.0, 0.0, 0.0), get_up=True))
    if motions is not None:
        agent.get_up = GetUp(robot_type, motions=motions)
    assert agent.get_up is not None
    world.reset_robot(rid, (x, y, BEAM_TORSO_HEIGHT_M), yaw, {})
    agent.after_teleport()
    pending: deque[dict[str, float]] = deque()

    def cycle() -> None:
        if len(pending) == 2:
            for eff, v in pending.popleft().items():
                world.set_joint_velocity(rid, eff, v)
        world.step()
        perception = perception_of(world, rid)
        agent.observe(perception)
        pending.append(agent.compute_velocities(perception))

    for _ in range(int(rng.integers(10, 31))):
        cycle()
    lying = {name: deg + float(rng.normal(0.0, JOINT_NOISE_DEG)) for name, deg in lying_deg(robot_type).items()}
    world.reset_robot(rid, (x, y, 0.05), yaw, lying, pitch_deg=90.0 if face == "down" else -90.0)
    hold = 0
    stood_s = math.nan
    start_xy = heading = None
    walk_end_s = math.inf
    walked = 0.0
    fell_again = False
    attempts = 0
    height_m = 0.0
    n = int(round((limit_s + walk_time_s) / CYCLE_S))
    for k in range(n):
        cycle()
        t = (k + 1) * CYCLE_S
        attempts = max(attempts, agent.get_up.attempts)
        pos, quat = world.torso_pose(rid)
        tilt = tilt_deg(quat)
        if attempts <= 1:
            height_m = max(height_m, float(pos[2]))
        elif first_try_only:
            break
        if not math.isfinite(stood_s):
            hold = hold + 1 if tilt < STAND_TILT_DEG and pos[2] > STAND_Z_M else 0
            if hold * CYCLE_S >= STAND_HOLD_S:
                stood_s = t - STAND_HOLD_S + CYCLE_S
                start_xy, heading = pos[:2].copy(), heading_rad(quat)
                walk_end_s = t + walk_time_s
            elif t >= limit_s:
                break
            continue
        assert start_xy is not None and heading is not None
        walked = float((pos[:2] - start_xy) @ np.array([math.cos(heading), math.sin(heading)]))
        if tilt > FALL_TILT_DEG:
            fell_again = True
            break
        if walked >= walk_m or t >= walk_end_s:
            break
    return Trial(face, stood_s, walked, fell_again or (math.isfinite(stood_s) and walked < walk_m), attempts, height_m)


def lying_deg(robot_type: int) -> dict[str, float]:
    """Joint angles of the lying start pose, deg: arms along the body, the rest 0."""
    return {name: LYING_DEG.get(name, 0.0) for name in nao_model(robot_type).joint_names}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--types", type=int, nargs="+", default=[0], choices=range(5), metavar="T")
    ap.add_argument("--trials", type=int, default=10, help="per face and type (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--limit", type=float, default=4.0, help="seconds to stand (default %(default)s)")
    ap.add_argument("--walk", type=float, default=1.0, help="metres to walk on (default %(default)s)")
    ap.add_argument("--walk-time", type=float, default=5.0, help="seconds for it (default %(default)s)")
    ap.add_argument("-v", "--verbose", action="store_true", help="one line per trial")
    args = ap.parse_args(argv)
    print(f"get-up: {args.trials} trials per face, stand within {args.limit:g} s, then walk {args.walk:g} m "
          f"within {args.walk_time:g} s (seed {args.seed})")
    print("type  face   success  stood  median s  max s  retries")
    for robot_type in args.types:
        rng = np.random.default_rng([args.seed, robot_type])
        with World() as world:
            for face in ("down", "up"):
                trials = [run_trial(world, robot_type, face, rng, args.limit, args.walk, args.walk_time)
                          for _ in range(args.trials)]
                if args.verbose:
                    for tr in trials:
                        print(f"    {tr}")
                times = [tr.stood_s for tr in trials if math.isfinite(tr.stood_s)]
                med = f"{statistics.median(times):.2f}" if times else "-"
                mx = f"{max(times):.2f}" if times else "-"
                retries = sum(max(0, tr.attempts - 1) for tr in trials)
                print(f"{robot_type:>4}  {face:<5}  {sum(tr.ok for tr in trials):>3}/{len(trials):<3}  "
                      f"{len(times):>3}/{len(trials):<3} {med:>8}  {mx:>5}  {retries:>7}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
