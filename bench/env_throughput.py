"""Env throughput of the per-cycle task (gaitforge/WalkControl-v0), layer by layer.

For each robot count N (default 1, 2, 4) it prints, in 20 ms cycles (= env steps) per second:

- ``server only``: ``bench/server_throughput.py``'s figure, a server with N raw agents that
  answer every perception with ``(syn)`` at once (one server, shared world, no ground truth);
- ``worker Step(cycles=100)``: one robot's worker driven over the control protocol, 100
  cycles per request (walk engine + perception parsing + server, little protocol cost);
- ``worker Step(cycles=1)``: the same with one request per cycle (adds the zmq/msgpack round trip);
- ``vector env``: :func:`gym_bridge.make_vector_env` with N robots (N servers + N workers),
  zero actions, observation + eq. 22 reward per step; total env steps/s over all robots;
- ``vector env, 1 server``: the same with all N robots on one server (per-agent worlds).

Usage: ``.venv/bin/python bench/env_throughput.py [--robots 1 2 4] [--steps 300]``.
Prints a table; asserts nothing. Numbers depend on the free cores (each robot is 2 processes).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

BENCH_DIR = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH_DIR.parent))
sys.path.insert(0, str(BENCH_DIR))

import gym_bridge  # noqa: E402
from control_protocol import ControlClient  # noqa: E402
from gym_bridge.launch import LocalStack  # noqa: E402
from server_throughput import bench_server  # noqa: E402


def worker_cycles_per_s(cycles_per_request: int, total_cycles: int) -> float:
    """Cycles/s of one worker stepped over the control protocol (after a reset and a short warm-up)."""
    with LocalStack(1) as stack:
        ep = stack.endpoints[0]
        client = ControlClient(ep.address, timeout_s=120, is_alive=ep.is_alive)
        try:
            client.call("Connect")
            client.call("Reset", {"command": [1.0, 0.0, 0.0], "settle_cycles": 10})
            client.call("Step", {"cycles": 20})
            requests = max(1, total_cycles // cycles_per_request)
            start = time.perf_counter()
            for _ in range(requests):
                client.call("Step", {"cycles": cycles_per_request, "offsets_deg": np.zeros(8)})
            return requests * cycles_per_request / (time.perf_counter() - start)
        finally:
            client.close()


def vector_env_steps_per_s(robots: int, steps: int, robots_per_server: int = 1) -> float:
    """Total env steps/s (all robots) of the per-cycle task's vector env."""
    venv = gym_bridge.make_vector_env(gym_bridge.WALK_CONTROL_ID, robots, settle_s=0.2,
                                      max_episode_steps=10 ** 6, robots_per_server=robots_per_server)
    try:
        venv.reset(seed=0)
        actions = np.zeros((robots, 8), np.float32)
        for _ in range(20):
            venv.step(actions)
        start = time.perf_counter()
        for _ in range(steps):
            venv.step(actions)
        return robots * steps / (time.perf_counter() - start)
    finally:
        venv.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--steps", type=int, default=300, help="measured steps (cycles) per figure")
    args = ap.parse_args()
    print("cycles (env steps) per second; vector env = total over all robots")
    print(f"{'robots':>6} | {'server only':>11} | {'worker Step(100)':>16} | {'worker Step(1)':>14} | "
          f"{'vector env':>10} | {'per robot':>9} | {'vector env, 1 server':>20}")
    print("-" * 105)
    worker_bulk = worker_cycles_per_s(100, max(args.steps, 300))
    worker_single = worker_cycles_per_s(1, args.steps)
    for n in args.robots:
        server = bench_server(n, args.steps, 50)["cycles_per_s"]
        vec = vector_env_steps_per_s(n, args.steps)
        shared = vector_env_steps_per_s(n, args.steps, robots_per_server=n)
        bulk = f"{worker_bulk:>16.0f}" if n == 1 else f"{'':>16}"
        single = f"{worker_single:>14.0f}" if n == 1 else f"{'':>14}"
        print(f"{n:>6} | {server:>11.0f} | {bulk} | {single} | {vec:>10.0f} | {vec / n:>9.0f}", flush=True)


if __name__ == "__main__":
    main()
