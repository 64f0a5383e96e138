"""Agent per-cycle compute: parse + tilt/walk engine/servo + encode, without sockets.

Feeds the agent a SimSpark-format perception per cycle (section 3.8 of the
reference: every joint, both FRPs, IMU; vision every 3rd cycle) and times each
stage with ``time.perf_counter``. Prints milliseconds per cycle.

    .venv/bin/python bench/agent_cycle.py [--type T] [--cycles N] [--command VX,VY,TURN]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

from agent_client.agent import AgentConfig, NaoAgent
from agent_client.effectors import SYN, joint_velocity_message
from agent_client.perception import parse_perception
from nao.model import nao_model
from simwire import encode_frame, fmt2

VISION = (
    "(See (G2R (pol 16.04 -3.75 0.88)) (G1R (pol 16.04 3.75 0.88)) (F1R (pol 18.88 32.01 -1.68))"
    " (F2R (pol 18.88 -32.01 -1.68)) (B (pol 1.12 0.00 -27.16))"
    " (P (team MyTeam) (id 1) (rlowerarm (pol 0.19 -34.99 -22.56)) (llowerarm (pol 0.19 34.99 -22.56)))"
    " (L (pol 2.08 -60.00 -15.51) (pol 2.08 60.00 -15.51)) (L (pol 18.88 -32.01 -1.68) (pol 18.88 32.01 -1.68))"
    " (L (pol 14.52 11.93 -2.19) (pol 14.52 -11.93 -2.19)) (L (pol 18.88 32.01 -1.68) (pol 11.56 60.00 -2.75)))"
)


def perception_text(robot_type: int, k: int, joint_deg: dict[str, float]) -> str:
    """One perception in SimSpark order for cycle ``k`` with the given joint angles."""
    model = nao_model(robot_type)
    parts = [f"(time (now {fmt2(k * 0.02)}))(GS (sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))",
             f"(GYR (n torso) (rt {fmt2(math.sin(k / 7))} 0.00 0.00))(ACC (n torso) (a 0.00 0.00 9.81))"]
    for kind, name in model.sense_order:
        if kind == "HJ":
            parts.append(f"(HJ (n {name}) (ax {fmt2(joint_deg.get(name, 0.0))}))")
        elif kind == "FRP":
            parts.append(f"(FRP (n {name}) (c 0.00 -0.01 -0.01) (f 0.00 0.00 22.60))")
        elif kind == "See" and k % 3 == 0:
            parts.append(VISION)
    return "".join(parts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--type", dest="robot_type", type=int, default=0)
    ap.add_argument("--cycles", type=int, default=3000)
    ap.add_argument("--command", default="1,0,0")
    args = ap.parse_args()
    command = tuple(float(v) for v in args.command.split(","))
    agent = NaoAgent(AgentConfig(robot_type=args.robot_type, command=command))
    agent.engine.reset()
    joint_deg: dict[str, float] = {}
    t_parse, t_action, t_encode, t_total, sizes = [], [], [], [], []
    for k in range(args.cycles):
        payload = perception_text(args.robot_type, k, joint_deg).encode("ascii")
        sizes.append(len(payload))
        t0 = time.perf_counter()
        perception = parse_perception(payload)
        agent.observe(perception)
        t1 = time.perf_counter()
        velocities = agent.compute_velocities(perception)
        t2 = time.perf_counter()
        frame = encode_frame(joint_velocity_message(velocities, agent.model.effector_names) + SYN)
        t3 = time.perf_counter()
        t_parse.append(t1 - t0)
        t_action.append(t2 - t1)
        t_encode.append(t3 - t2)
        t_total.append(t3 - t0)
        # let the "server" follow the commanded velocities so the walk sees plausible angles
        for j in agent.model.joints:
            joint_deg[j.perceptor] = joint_deg.get(j.perceptor, 0.0) + math.degrees(agent.last_velocities_rps.get(
                j.effector, 0.0) * 0.02)
        assert frame
    skip = min(100, args.cycles // 10)  # warm-up

    def row(name: str, xs: list[float]) -> str:
        xs = sorted(xs[skip:])
        p99 = xs[min(len(xs) - 1, int(0.99 * len(xs)))]
        return f"{name:<28} {1000 * statistics.fmean(xs):8.3f} {1000 * statistics.median(xs):8.3f} {1000 * p99:8.3f}"

    print(f"agent per-cycle compute, robot type {args.robot_type}, command {command}, {args.cycles} cycles, "
          f"perception {statistics.fmean(sizes):.0f} bytes mean (vision every 3rd)")
    print(f"{'stage (ms per cycle)':<28} {'mean':>8} {'median':>8} {'p99':>8}")
    print(row("parse_perception", t_parse))
    print(row("tilt + walk engine + servo", t_action))
    print(row("encode effectors + frame", t_encode))
    print(row("total", t_total))


if __name__ == "__main__":
    main()
