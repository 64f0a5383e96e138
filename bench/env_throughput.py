"""Env throughput of the per-cycle task (gaitforge/WalkControl-v0), layer by layer.

For each robot count N (default 1, 2, 4), in 20 ms cycles (= env steps) per second and in CPU
milliseconds per cycle summed over every process involved (wall-clock rates depend on how many
cores are free; the CPU figures much less):

- ``server only``: ``bench/server_throughput.py``'s figure, one server with N raw agents that
  answer every perception with ``(syn)`` at once (shared world, no ground truth); CPU = server
  + bench client;
- ``worker Step(100)`` / ``Step(1)`` (N = 1 only): one worker driven over the control protocol
  with 100 or 1 cycles per request: walk engine + perception parsing + server, then plus the
  zmq/msgpack round trip; CPU = server + worker + this process;
- ``vector env``: :func:`gym_bridge.make_vector_env` with N robots (N servers + N workers),
  zero actions, observation + eq. 22 reward per step, steps/s summed over the robots;
  CPU = servers + workers + this process, per env step;
- ``1 server``: the same vector env with all N robots on one server (per-agent worlds).

``--backends local ray`` instead compares the vector env's two backends side by side in one run:
the local one (servers and workers started here) and the Ray one (each robot a Ray actor on a
private local Ray instance, :mod:`gym_bridge.ray_backend`), ``--repeats`` times each in
alternating order (this machine is noisy), with the ratio of the medians. Its CPU column is the
robots' servers and workers plus this process; Ray's own processes (raylet, GCS, the actors)
are shown apart.

Usage: ``.venv/bin/python bench/env_throughput.py [--robots 1 2 4] [--steps 300]`` or
``... --backends local ray [--robots 4] [--repeats 3]`` (Linux: reads /proc). Prints a table;
asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

BENCH_DIR = Path(__file__).resolve().parent
sys.path.insert(0, str(BENCH_DIR.parent))
sys.path.insert(0, str(BENCH_DIR))

from server_throughput import bench_server, process_cpu_s  # noqa: E402

import gym_bridge  # noqa: E402
from control_protocol import ControlClient  # noqa: E402
from gym_bridge.launch import LocalStack  # noqa: E402


def _cpu_s(stack: LocalStack) -> float:
    """CPU seconds so far of the stack's servers and workers plus this process."""
    pids = stack.pids
    return sum(process_cpu_s(pid) for pid in pids["servers"] + pids["workers"]) + time.process_time()


def worker_rate(cycles_per_request: int, total_cycles: int) -> tuple[float, float]:
    """(cycles/s, CPU ms/cycle) of one worker stepped over the control protocol."""
    with LocalStack(1) as stack:
        ep = stack.endpoints[0]
        client = ControlClient(ep.address, timeout_s=120, is_alive=ep.is_alive)
        try:
            client.call("Connect")
            client.call("Reset", {"command": [1.0, 0.0, 0.0], "settle_cycles": 10})
            client.call("Step", {"cycles": 20})
            requests = max(1, total_cycles // cycles_per_request)
            cpu0, start = _cpu_s(stack), time.perf_counter()
            for _ in range(requests):
                client.call("Step", {"cycles": cycles_per_request, "offsets_deg": np.zeros(8)})
            wall, cpu = time.perf_counter() - start, _cpu_s(stack) - cpu0
            cycles = requests * cycles_per_request
            return cycles / wall, 1000.0 * cpu / cycles
        finally:
            client.close()


def _ray_system_cpu_s() -> float:
    """CPU seconds so far of Ray's own processes on this machine (raylet, GCS, workers, actors)."""
    total = 0.0
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
            if cmd.startswith(b"ray::") or b"raylet" in cmd or b"gcs_server" in cmd or b"ray/_private" in cmd:
                total += process_cpu_s(int(entry))
        except (OSError, ValueError):
            continue
    return total


def _robot_pids(venv: gym_bridge.GaitforgeVectorEnv) -> list[int]:
    """The servers and workers behind the env's robots, whichever backend started them."""
    from gym_bridge.ray_backend import RayWorld

    if venv.local_stack is not None:
        return venv.local_stack.pids["servers"] + venv.local_stack.pids["workers"]
    pids: list[int] = []
    for world in venv.worlds:
        assert isinstance(world, RayWorld)
        found = world.pids()
        pids += found["servers"] + found["workers"]
    return pids


def vector_env_rate(robots: int, steps: int, robots_per_server: int = 1,
                    backend: str = "local") -> tuple[float, float, float]:
    """(total env steps/s, CPU ms per env step of servers + workers + this process, of Ray's processes)."""
    venv = gym_bridge.make_vector_env(gym_bridge.WALK_CONTROL_ID, robots, settle_s=0.2, backend=backend,
                                      max_episode_steps=10 ** 6, robots_per_server=robots_per_server)
    try:
        venv.reset(seed=0)
        actions = np.zeros((robots, 8), np.float32)
        for _ in range(20):
            venv.step(actions)
        pids = _robot_pids(venv)

        def cpu_s() -> tuple[float, float]:
            robots_s = sum(process_cpu_s(pid) for pid in pids) + time.process_time()
            return robots_s, (_ray_system_cpu_s() if backend == "ray" else 0.0)

        (cpu0, ray0), start = cpu_s(), time.perf_counter()
        for _ in range(steps):
            venv.step(actions)
        wall = time.perf_counter() - start
        cpu1, ray1 = cpu_s()
        n = robots * steps
        return n / wall, 1000.0 * (cpu1 - cpu0) / n, 1000.0 * (ray1 - ray0) / n
    finally:
        venv.close()


def compare_backends(backends: list[str], robot_counts: list[int], steps: int, repeats: int) -> None:
    """The vector env's backends side by side: median steps/s over ``repeats`` alternating runs."""
    print(f"vector env backends, {steps} steps per run, {repeats} runs each in alternating order; "
          "steps/s summed over robots; CPU ms per env step")
    print(f"{'robots':>6} | {'backend':>7} | {'steps/s (median)':>16} | {'runs':>20} | {'CPU ms':>6} | "
          f"{'Ray procs CPU ms':>16} | {'vs ' + backends[0]:>8}")
    print("-" * 96)
    for n in robot_counts:
        results: dict[str, list[tuple[float, float, float]]] = {b: [] for b in backends}
        for k in range(repeats):
            for backend in backends if k % 2 == 0 else backends[::-1]:
                results[backend].append(vector_env_rate(n, steps, backend=backend))
        base = statistics.median(r[0] for r in results[backends[0]])
        for backend in backends:
            rates = [r[0] for r in results[backend]]
            med = statistics.median(rates)
            print(f"{n:>6} | {backend:>7} | {med:>16.0f} | {' '.join(f'{r:.0f}' for r in rates):>20} | "
                  f"{statistics.median(r[1] for r in results[backend]):>6.2f} | "
                  f"{statistics.median(r[2] for r in results[backend]):>16.2f} | {med / base:>8.3f}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--steps", type=int, default=300, help="measured steps (cycles) per figure")
    ap.add_argument("--backends", nargs="+", choices=("local", "ray"), default=None,
                    help="compare the vector env's backends side by side instead (e.g. local ray)")
    ap.add_argument("--repeats", type=int, default=3, help="runs per backend with --backends (default 3)")
    args = ap.parse_args()
    if args.backends:
        compare_backends(args.backends, args.robots, args.steps, args.repeats)
        return
    bulk = worker_rate(100, max(args.steps, 300))
    single = worker_rate(1, args.steps)
    print(f"one worker, Step(cycles=100): {bulk[0]:.0f} cycles/s, {bulk[1]:.2f} CPU ms/cycle")
    print(f"one worker, Step(cycles=1):   {single[0]:.0f} cycles/s, {single[1]:.2f} CPU ms/cycle")
    print("rates in cycles = env steps per second (summed over robots); CPU in ms per cycle, all processes")
    print(f"{'robots':>6} | {'server only /s':>14} | {'CPU ms':>6} | {'vector env /s':>13} | {'CPU ms':>6} | "
          f"{'1 server /s':>11} | {'CPU ms':>6}")
    print("-" * 82)
    for n in args.robots:
        srv = bench_server(n, args.steps, 50)
        # one server cycle steps all n robots: per robot step, rates x n and CPU / n
        srv_cpu = (srv["server_cpu_ms"] + srv["client_cpu_ms"]) / n
        vec = vector_env_rate(n, args.steps)[:2]
        shared = vector_env_rate(n, args.steps, robots_per_server=n)[:2]
        print(f"{n:>6} | {srv['cycles_per_s'] * n:>14.0f} | {srv_cpu:>6.2f} | {vec[0]:>13.0f} | {vec[1]:>6.2f} | "
              f"{shared[0]:>11.0f} | {shared[1]:>6.2f}", flush=True)


if __name__ == "__main__":
    main()
