"""FC Portugal's self-localization error on gaitforge (2 and 3 decimals) and on a reference rcssserver3d.

One FCP agent (FCPCodebase, unmodified) stands 2 s, then walks toward (5, 0) for 10 s; every cycle its
localization is up to date, the x-y distance between FCP's ``loc_head_position`` and the server's
``mypos`` training field is one error sample. Prints median / mean / 95th percentile in mm per server.
gaitforge runs as rcssserver3d (profile) with ``--decimals 2`` (rcssserver3d 0.7.x's number format) and
``--decimals 3`` (the SimSpark-SPL fork's, the reference build's). Measures only; not part of ``make test``::

    .venv/bin/python bench/fcp_localization.py [--reference '/work/ref/run_rcssserver3d.sh {agent_port} {monitor_port}']

The FCP side runs in FCP's own venv (``--fcp-python``) from its folder (``--fcp``): this file re-runs
itself there with ``--driver HOST PORT CYCLES``.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _driver(host: str, port: int, cycles: int) -> None:
    """Runs inside FCP's venv, cwd = FCP's root."""
    sys.path.insert(0, os.getcwd())
    sys.argv = sys.argv[:1]  # FCP's Script parses argv
    import numpy as np
    from agent.Agent import Agent

    agent = Agent(host, port, None, 2, "FCPLoc", False, False, False, False)
    _world, robot = agent.world, agent.world.robot
    errors_m = []
    for i in range(cycles):
        if i < 100:
            agent.behavior.execute("Zero_Bent_Knees")
        else:
            agent.behavior.execute("Walk", (5, 0), True, 0, True, None)
        agent.scom.commit_and_send(robot.get_command())
        agent.scom.receive()
        if robot.loc_is_up_to_date and i > 20:
            errors_m.append(float(np.linalg.norm(robot.loc_head_position[:2] - robot.cheat_abs_pos[:2])))
    e = np.array(errors_m) * 1000.0
    print(f"RESULT n={len(e)} median_mm={np.median(e):.1f} mean_mm={e.mean():.1f} p95_mm={np.percentile(e, 95):.1f}",
          flush=True)
    os._exit(0)  # FCP leaves threads behind


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_listening(port: int, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise RuntimeError(f"no server listening on {port} after {timeout_s:g} s")


def _measure(label: str, server_argv: list[str], agent_port: int, opts: argparse.Namespace) -> str:
    server = subprocess.Popen(server_argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        _wait_listening(agent_port)
        time.sleep(1.0)
        proc = subprocess.run([opts.fcp_python, str(Path(__file__).resolve()), "--driver", "127.0.0.1", str(agent_port),
                               str(opts.cycles)], cwd=opts.fcp, capture_output=True, text=True, timeout=600,
                              env={**os.environ, "OMP_NUM_THREADS": "1"})
        match = re.search(r"RESULT .*", proc.stdout)
        return f"{label:28s} {match.group(0) if match else 'no result: ' + proc.stderr[-300:]}"
    finally:
        os.killpg(server.pid, signal.SIGKILL)  # rcssserver3d ignores SIGTERM
        server.wait()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--driver", nargs=3, metavar=("HOST", "PORT", "CYCLES"), help=argparse.SUPPRESS)
    ap.add_argument("--fcp", default="/work/ref/fcp", help="FCPCodebase root")
    ap.add_argument("--fcp-python", default="/work/ref/fcp-venv/bin/python", help="FCP's venv python")
    ap.add_argument("--reference", default=None, help="command starting a reference server, with {agent_port} "
                    "and {monitor_port} (e.g. '/work/ref/run_rcssserver3d.sh {agent_port} {monitor_port}')")
    ap.add_argument("--cycles", type=int, default=600, help="agent cycles per run (default %(default)s)")
    opts = ap.parse_args()
    if opts.driver:
        host, port, cycles = opts.driver
        _driver(host, int(port), int(cycles))
        return 0
    rows = []
    for decimals in (2, 3):
        port = _free_port()
        argv = [sys.executable, "-m", "server", "--profile", "rcssserver3d", "--agent-port", str(port),
                "--monitor-port", str(_free_port()), "--decimals", str(decimals)]
        rows.append(_measure(f"gaitforge --decimals {decimals}", argv, port, opts))
        print(rows[-1], flush=True)
    if opts.reference:
        port, mport = _free_port(), _free_port()
        argv = shlex.split(opts.reference.format(agent_port=port, monitor_port=mport))
        rows.append(_measure("reference rcssserver3d", argv, port, opts))
        print(rows[-1], flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
