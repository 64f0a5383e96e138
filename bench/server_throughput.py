"""Server throughput: cycles/s and server CPU per cycle for 1, 4 and 11 agents, vs. in-process stepping.

For each agent count the bench starts ``python -m server --sync --no-real-time`` on free
ports, connects that many raw agents (robot types 0..4 in turn, one team) that answer every
perception at once with a velocity for every joint (0 rad/s: the robots stand) and ``(syn)``,
the loop of a real agent, and measures over a window of cycles:

- server cycles/s (wall clock) and server CPU ms/cycle (utime + stime of the server process
  from /proc, so it includes pybullet);
- the same World stepped in-process with no sockets: ``step()`` alone, and ``step()`` plus
  ``sense()`` of every robot (the physics work the server cannot avoid);
- the difference, i.e. what sockets, parsing and perception text cost the server.

``--reference CMD`` runs the same agent loop against another SimSpark server in the same run,
for each agent count, right after gaitforge's, and prints both CPU figures and their ratio.
``CMD`` is a shell command with ``{agent_port}`` and ``{monitor_port}`` placeholders that
starts that server in sync mode without real time, in the foreground (its process, or the
process it ``exec``s, is the one measured), e.g. a reference rcssserver3d build's wrapper:
``--reference '/path/run_rcssserver3d.sh {agent_port} {monitor_port}'``.

Standing robots sleep on both servers (SimSpark switches ODE's auto-disable on; gaitforge's
``PhysicsSettings.auto_disable`` does the same), so the 0 rad/s loop mostly measures the servers
around the physics. ``--moving`` commands every joint +-0.5 rad/s in turn instead: nobody sleeps,
and the physics is measured too.

Usage: ``.venv/bin/python bench/server_throughput.py [--agents 1 4 11] [--cycles 400] [--repeat 3]
[--reference CMD]`` (Linux only: it reads /proc/PID/stat). Prints tables; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import re
import selectors
import socket
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO_ROOT))

from agent_client.launcher import die_with_parent  # noqa: E402
from server.game_state import GameState  # noqa: E402
from simwire import FrameDecoder, encode_frame  # noqa: E402

READY_RE = re.compile(r"listening: agents (\S+):(\d+),")
SYN = encode_frame(b"(syn)")


def agent_reply(robot_type: int, velocity_rps: float = 0.0) -> bytes:
    """One cycle of an agent: every joint's velocity (default 0 rad/s: it stands) and ``(syn)``, framed."""
    from nao.model import nao_model

    return encode_frame(("".join(f"({j.effector} {velocity_rps:.2f})" for j in nao_model(robot_type).joints)
                         + "(syn)").encode())


#: ``--moving``: every joint jitters at +-this velocity, the sign flipping every cycle (rad/s). Any
#: non-zero command keeps a robot awake on both servers (SimSpark's auto-disable, PhysicsSettings.auto_disable).
MOVING_RPS = 0.5
CLK_TCK = os.sysconf("SC_CLK_TCK")


def process_cpu_s(pid: int) -> float:
    """utime + stime of a process, s (from /proc/PID/stat)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


SERVER_ARGS = ["--sync", "--no-real-time", "--no-beam-noise", "--agent-port", "0", "--monitor-port", "0",
               "--log-level", "WARNING"]


class NullWorld:
    """The World API with no physics: constant readings (both feet in contact), free steps.

    Serving it measures what the server itself costs per cycle: sockets, parsing, perception text.
    """

    def __init__(self, seed: int = 0) -> None:
        from nao.model import nao_model
        from server.world import RobotSense

        self._sense = {t: RobotSense(gyro_dps=(0.1, -0.2, 0.3), acc_mps2=(0.0, 0.1, 9.81),
                                     joint_deg=dict.fromkeys(nao_model(t).joint_names, 1.234),
                                     frp=dict.fromkeys(nao_model(t).frp_bodies, ((0.01, -0.01, -0.01), (0.1, 0.2, 22.6))))
                       for t in range(5)}
        self._types: dict[int, int] = {}

    def add_robot(self, robot_type: int, torso_pos_m=(0, 0, 0), model_yaw_deg: float = 0.0) -> int:
        rid = len(self._types)
        self._types[rid] = robot_type
        return rid

    def remove_robot(self, robot_id: int) -> None:
        self._types.pop(robot_id, None)

    def set_joint_velocities(self, robot_id: int, commands) -> None:
        pass

    def teleport(self, robot_id: int, torso_pos_m, model_yaw_deg: float) -> None:
        pass

    # Poses for vision, hearing and the monitor: every body of a robot at one fixed spot.
    def body_pose(self, robot_id: int, body_name: str):
        return (-5.0 + robot_id, 0.0, 0.5), (0.0, 0.0, 0.0, 1.0)

    def body_positions(self, robot_id: int, body_names):
        return np.array([self.body_pose(robot_id, n)[0] for n in body_names], dtype=float)

    def torso_pose(self, robot_id: int):
        return self.body_pose(robot_id, "torso")

    def ball_state(self):
        return (0.0, 0.0, 0.042), (0.0, 0.0, 0.0)

    def step(self) -> None:
        pass

    def sense(self, robot_id: int):
        return self._sense[self._types[robot_id]]

    def close(self) -> None:
        pass


def serve_null_world() -> None:
    """Run a real SimServer over a NullWorld (the bench starts this in a subprocess)."""
    from server.app import SimServer
    from server.config import load_settings

    server = SimServer(load_settings(SERVER_ARGS, env={}), world_factory=NullWorld)
    server.bind()
    print(server.listening_line(), flush=True)
    import signal

    signal.signal(signal.SIGTERM, lambda *_: server.request_stop())
    server.serve_forever()


def start_server(null_world: bool = False, extra_args: tuple[str, ...] = ()) -> tuple[subprocess.Popen, int]:
    cmd = [sys.executable, __file__, "--serve-null-world"] if null_world else \
        [sys.executable, "-m", "server", *SERVER_ARGS, *extra_args]
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            preexec_fn=die_with_parent)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    m = READY_RE.search(line)
    if m is None:
        proc.kill()
        raise RuntimeError(f"server did not start: {line!r}")
    return proc, int(m.group(2))


class BenchAgents:
    """Raw agents of one server: every agent answers each perception at once (joint velocities + syn).

    Each socket keeps its frame decoder (no partial frame is lost between calls), the frames read
    ahead while it joined (rcssserver3d sends two perceptions after ``(scene)``), and whether its
    last perception is still unanswered.
    """

    def __init__(self, moving: bool = False) -> None:
        self.socks: list[socket.socket] = []
        #: Per socket, the replies sent in turn (one: standing; +v and -v: ``moving``).
        self._replies: dict[socket.socket, list[bytes]] = {}
        self._sent: dict[socket.socket, int] = {}
        self.moving = moving
        self._decoders: dict[socket.socket, FrameDecoder] = {}
        self._owes_reply: set[socket.socket] = set()

    def join(self, port: int, n: int) -> BenchAgents:
        """n agents with robots and uniforms, joined one by one (each got one perception per message)."""
        for _ in range(n):
            k = len(self.socks)
            s = socket.create_connection(("127.0.0.1", port), timeout=30)
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._replies[s] = ([agent_reply(k % 5, MOVING_RPS), agent_reply(k % 5, -MOVING_RPS)] if self.moving
                                else [agent_reply(k % 5)])
            self._sent[s] = 0
            self._decoders[s] = FrameDecoder()
            backlog: list[bytes] = []
            for msg in (f"(scene rsg/agent/nao/nao_hetero.rsg {k % 5})", "(init (unum 0)(teamname Bench))"):
                s.sendall(encode_frame(msg.encode()))
                if backlog:
                    backlog.pop(0)
                else:
                    backlog = self._wait_frame(s)[1:]
            self._owes_reply.add(s)  # frames read ahead are answered by that one reply
            self.socks.append(s)
        return self

    def _wait_frame(self, new: socket.socket, timeout_s: float = 30.0) -> list[bytes]:
        """The first frames from ``new`` while the joined agents keep answering theirs.

        A SimSpark server in sync mode steps only when every connected agent sent (syn), so it may
        answer a joining agent's message only after the others went on playing.
        """
        self._answer_owed()
        sel = selectors.DefaultSelector()
        for s in [new, *self.socks]:
            s.setblocking(False)
            sel.register(s, selectors.EVENT_READ)
        try:
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline:
                for key, _ in sel.select(1.0):
                    s = key.fileobj
                    frames = self._read(s)
                    if s is new and frames:
                        return frames
                    for _ in frames:
                        self._reply(s)
            raise TimeoutError(f"no answer to a joining agent in {timeout_s:.0f} s")
        finally:
            sel.close()
            for s in [new, *self.socks]:
                s.setblocking(True)

    def _reply(self, s: socket.socket) -> None:
        replies = self._replies[s]
        s.sendall(replies[self._sent[s] % len(replies)])
        self._sent[s] += 1

    def _read(self, s: socket.socket) -> list[bytes]:
        data = s.recv(1 << 16)
        if not data:
            raise ConnectionError("the server closed an agent connection")
        return self._decoders[s].feed(data)

    def _answer_owed(self) -> None:
        for s in self._owes_reply:
            self._reply(s)
        self._owes_reply.clear()

    def run(self, cycles: int, count_all: bool = False) -> float:
        """Answer perceptions until ``cycles`` were seen; the wall time in s.

        ``count_all=False``: until agent 0 saw ``cycles`` perceptions (a lockstep server). ``count_all=True``:
        until all agents together saw ``cycles`` robot-cycles; nobody waits for agent 0, so with
        ``--world per-agent`` each agent runs at its own pace.
        """
        sel = selectors.DefaultSelector()
        for s in self.socks:
            s.setblocking(False)
            sel.register(s, selectors.EVENT_READ)
        seen = 0
        t0 = time.perf_counter()
        self._answer_owed()
        while seen < cycles:
            events = sel.select(30.0)
            if not events:
                raise TimeoutError("no perception for 30 s")
            for key, _ in events:
                s = key.fileobj
                frames = self._read(s)
                for _ in frames:
                    self._reply(s)
                if count_all or s is self.socks[0]:
                    seen += len(frames)
        wall = time.perf_counter() - t0
        sel.close()
        for s in self.socks:
            s.setblocking(True)
        return wall

    def close(self) -> None:
        for s in self.socks:
            s.close()


def connect_agents(port: int, n: int) -> list[socket.socket]:
    """The sockets of ``n`` joined agents (see BenchAgents.join); the caller answers their perceptions."""
    return BenchAgents().join(port, n).socks


def bench_server(n: int, cycles: int, warmup: int, null_world: bool = False, moving: bool = False) -> dict[str, float]:
    proc, port = start_server(null_world)
    try:
        agents = BenchAgents(moving).join(port, n)
        agents.run(warmup)
        cpu0 = process_cpu_s(proc.pid)
        me0 = time.process_time()
        wall = agents.run(cycles)
        cpu = process_cpu_s(proc.pid) - cpu0
        me = time.process_time() - me0
        agents.close()
    finally:
        proc.terminate()
        proc.wait(10)
    return {"cycles_per_s": cycles / wall, "server_cpu_ms": 1000 * cpu / cycles, "client_cpu_ms": 1000 * me / cycles}


def bench_in_process(n: int, cycles: int, warmup: int) -> dict[str, float]:
    import random

    from server.world import World

    world = World(seed=0)
    game = GameState(random.Random(0), robot_type_limits=False)
    ids = []
    for i in range(n):
        u = game.request_uniform("Bench", 0, i % 5)
        ids.append(world.add_robot(i % 5, torso_pos_m=u.torso_pos_m, model_yaw_deg=u.model_yaw_deg))
    for _ in range(warmup):
        world.step()
    t0 = time.process_time()
    for _ in range(cycles):
        world.step()
    step_only = time.process_time() - t0
    t0 = time.process_time()
    for _ in range(cycles):
        world.step()
        for rid in ids:
            world.sense(rid)
    with_sense = time.process_time() - t0
    world.close()
    return {"step_ms": 1000 * step_only / cycles, "step_sense_ms": 1000 * with_sense / cycles}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_reference(cmd: str) -> tuple[subprocess.Popen, int]:
    """Start ``cmd`` (placeholders {agent_port}, {monitor_port}); wait until its agent port accepts."""
    agent_port, monitor_port = free_port(), free_port()
    proc = subprocess.Popen(cmd.format(agent_port=agent_port, monitor_port=monitor_port), shell=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                            preexec_fn=_sigkill_with_parent)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"reference server exited with {proc.returncode}: {cmd}")
        try:
            socket.create_connection(("127.0.0.1", agent_port), timeout=1.0).close()
            time.sleep(0.5)  # the probe connection must be gone before the agents join
            return proc, agent_port
        except OSError:
            time.sleep(0.2)
    stop_reference(proc)
    raise RuntimeError(f"reference server did not open port {agent_port} in 60 s: {cmd}")


def _sigkill_with_parent() -> None:
    """``preexec_fn``: SIGKILL the reference when the bench dies (rcssserver3d ignores SIGTERM).

    The rule survives the wrapper's ``exec``; a child the wrapper forks instead does not get it.
    """
    import ctypes
    import signal

    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def stop_reference(proc: subprocess.Popen) -> None:
    """SIGKILL the reference's process group (rcssserver3d ignores SIGTERM)."""
    import signal

    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(10)


def server_pid(proc: subprocess.Popen) -> int:
    """The process to measure: ``proc`` itself, or its only child when ``proc`` is a shell that did not exec."""
    try:
        with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as f:
            children = [int(c) for c in f.read().split()]
    except OSError:
        children = []
    return children[0] if len(children) == 1 else proc.pid


def bench_reference(cmd: str, n: int, cycles: int, warmup: int, moving: bool = False) -> dict[str, float]:
    """The agent loop of bench_server against the reference server started by ``cmd``."""
    proc, port = start_reference(cmd)
    try:
        agents = BenchAgents(moving).join(port, n)
        agents.run(warmup)
        pid = server_pid(proc)
        cpu0 = process_cpu_s(pid)
        wall = agents.run(cycles)
        cpu = process_cpu_s(pid) - cpu0
        agents.close()
    finally:
        stop_reference(proc)
    return {"cycles_per_s": cycles / wall, "server_cpu_ms": 1000 * cpu / cycles}


def print_reference(cmd: str, agent_counts: list[int], cycles: int, warmup: int, repeat: int,
                    moving: bool = False) -> None:
    """Table: gaitforge and the reference, same agent loop, one after the other per agent count."""
    what = f"joints jittering at +-{MOVING_RPS} rad/s (awake)" if moving else "robots standing, 0 rad/s"
    print(f"\nside by side with the reference ({cmd}); sync mode, no real time, shared world, {what}; "
          "ms CPU per cycle")
    print(f"{'agents':>6} | {'gaitforge CPU':>13} | {'reference CPU':>13} | {'ratio':>6} | "
          f"{'gaitforge cyc/s':>15} | {'reference cyc/s':>15}")
    print("-" * 84)
    for n in agent_counts:
        ours = median_of(repeat, lambda n=n: bench_server(n, cycles, warmup, moving=moving))
        ref = median_of(repeat, lambda n=n: bench_reference(cmd, n, cycles, warmup, moving))
        print(f"{n:>6} | {ours['server_cpu_ms']:>13.2f} | {ref['server_cpu_ms']:>13.2f} | "
              f"{ours['server_cpu_ms'] / max(ref['server_cpu_ms'], 1e-9):>5.1f}x | {ours['cycles_per_s']:>15.0f} | "
              f"{ref['cycles_per_s']:>15.0f}", flush=True)


def median_of(repeat: int, run: Callable[[], dict[str, float]]) -> dict[str, float]:
    """Run ``repeat`` times; the median of every measured value."""
    results = [run() for _ in range(max(1, repeat))]
    return {key: statistics.median(r[key] for r in results) for key in results[0]}


def bench_world_mode(n: int, cycles: int, warmup: int, world_mode: str) -> dict[str, float]:
    """Robot-cycles/s (all agents together) and server CPU per robot-cycle, ``--world world_mode``, sync mode."""
    proc, port = start_server(extra_args=("--world", world_mode))
    try:
        agents = BenchAgents().join(port, n)
        agents.run(warmup * n, count_all=True)
        cpu0 = process_cpu_s(proc.pid)
        wall = agents.run(cycles * n, count_all=True)
        cpu = process_cpu_s(proc.pid) - cpu0
        agents.close()
    finally:
        proc.terminate()
        proc.wait(10)
    return {"robot_cycles_per_s": cycles * n / wall, "cpu_ms_per_robot_cycle": 1000 * cpu / (cycles * n)}


def print_world_modes(agent_counts: list[int], cycles: int, warmup: int) -> None:
    """Table: --world shared versus per-agent, robot-cycles/s and server CPU per robot-cycle."""
    print("\n--world shared vs per-agent (sync mode, no real time, vision and hearing on)")
    print(f"{'agents':>6} | {'shared robot-cyc/s':>18} | {'per-agent robot-cyc/s':>21} | "
          f"{'shared CPU ms/robot-cyc':>23} | {'per-agent CPU ms/robot-cyc':>26}")
    print("-" * 108)
    for n in agent_counts:
        shared = bench_world_mode(n, cycles, warmup, "shared")
        isolated = bench_world_mode(n, cycles, warmup, "per-agent")
        print(f"{n:>6} | {shared['robot_cycles_per_s']:>18.0f} | {isolated['robot_cycles_per_s']:>21.0f} | "
              f"{shared['cpu_ms_per_robot_cycle']:>23.2f} | {isolated['cpu_ms_per_robot_cycle']:>26.2f}",
              flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", type=int, nargs="+", default=[1, 4, 11])
    ap.add_argument("--cycles", type=int, default=400, help="measured cycles per agent count")
    ap.add_argument("--warmup", type=int, default=50)
    ap.add_argument("--repeat", type=int, default=1, help="runs per measurement; the table shows medians")
    ap.add_argument("--serve-null-world", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--world-modes-only", action="store_true", help="only the shared vs per-agent table")
    ap.add_argument("--reference", metavar="CMD", help="also run the agent loop against this server command "
                    "({agent_port}/{monitor_port} placeholders) and print the CPU ratios")
    ap.add_argument("--reference-only", action="store_true", help="only the side-by-side table (needs --reference)")
    ap.add_argument("--moving", action="store_true",
                    help=f"side by side: every joint commanded +-{MOVING_RPS} rad/s in turn, so no robot sleeps "
                         "(auto-disable) on either server")
    args = ap.parse_args()
    if args.reference_only:
        if not args.reference:
            ap.error("--reference-only needs --reference CMD")
        print_reference(args.reference, args.agents, args.cycles, args.warmup, args.repeat, args.moving)
        return
    if args.serve_null_world:
        serve_null_world()
        return
    if args.world_modes_only:
        print_world_modes(args.agents, args.cycles, args.warmup)
        return
    print("sync mode, no real time; CPU = utime+stime of the server process; ms per cycle")
    print(f"{'agents':>6} | {'server cyc/s':>12} | {'server CPU':>10} | {'in-proc step':>12} | "
          f"{'in-proc step+sense':>18} | {'null-world server cyc/s':>23} | {'null-world server CPU':>21} | "
          f"{'bench client CPU':>16}")
    print("-" * 140)
    for n in args.agents:
        srv = median_of(args.repeat, lambda n=n: bench_server(n, args.cycles, args.warmup))
        inp = median_of(args.repeat, lambda n=n: bench_in_process(n, args.cycles, args.warmup))
        null = median_of(args.repeat, lambda n=n: bench_server(n, 4 * args.cycles, args.warmup, null_world=True))
        print(f"{n:>6} | {srv['cycles_per_s']:>12.0f} | {srv['server_cpu_ms']:>10.2f} | {inp['step_ms']:>12.2f} | "
              f"{inp['step_sense_ms']:>18.2f} | {null['cycles_per_s']:>23.0f} | {null['server_cpu_ms']:>21.3f} | "
              f"{srv['client_cpu_ms']:>16.2f}", flush=True)
    print_world_modes(args.agents, args.cycles, args.warmup)
    if args.reference:
        print_reference(args.reference, args.agents, args.cycles, args.warmup, args.repeat, args.moving)


if __name__ == "__main__":
    main()
