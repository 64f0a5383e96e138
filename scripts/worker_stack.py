"""``python scripts/worker_stack.py --control tcp://0.0.0.0:5600``: one trainable robot on this host.

A training robot is a pair: a private simulation server (agent sync, no real time, ground
truth, per-agent world: the flags of ``gym_bridge.launch``) and an agent worker serving the
control protocol. The server is private because a sync server runs every robot on one clock,
and a worker only runs cycles inside a ``Step``: two workers on one server would wait for each
other. This script starts both, prints the worker's ready line (its control address), and
stops both when either ends or on SIGINT/SIGTERM. It is the ``worker`` service of
``docker-compose.yml`` and what docs/multi_host.md runs on each robot host.

Only the control port must be reachable from the trainer; the server listens on
``--server-host`` (127.0.0.1 by default: nothing else needs it).
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from agent_client.launcher import die_with_parent  # noqa: E402
from agent_client.local_server import LocalServer, ServerStartError  # noqa: E402
from control_protocol.schema import READY_PREFIX  # noqa: E402
from gym_bridge.launch import TRAINING_SERVER_ARGS  # noqa: E402

log = logging.getLogger("worker_stack")


class _Stop(Exception):
    pass


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python scripts/worker_stack.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--control", default=os.environ.get("GAITFORGE_WORKER_CONTROL", "tcp://127.0.0.1:5600"),
                    help="control endpoint to serve (default $GAITFORGE_WORKER_CONTROL or %(default)s; "
                         "tcp://0.0.0.0:PORT to accept trainers on other hosts)")
    ap.add_argument("--type", dest="robot_type", type=int, choices=range(5),
                    default=int(os.environ.get("GAITFORGE_ROBOT_TYPE", "0")), metavar="{0..4}")
    ap.add_argument("--seed", type=int, default=int(os.environ.get("GAITFORGE_SERVER_SEED", "0")),
                    help="seed of the private server")
    ap.add_argument("--server-host", default="127.0.0.1", help="address the private server binds")
    ap.add_argument("--reset-mode", default="auto", choices=("auto", "trainer", "reconnect"))
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker_stack %(levelname)s %(message)s",
                        stream=sys.stderr)

    def on_signal(signum: int, _frame: object) -> None:
        raise _Stop(signal.Signals(signum).name)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    server = LocalServer(sync=True, real_time=False, seed=args.seed, host=args.server_host,
                         extra_args=list(TRAINING_SERVER_ARGS))
    worker: subprocess.Popen[str] | None = None
    try:
        server.start()
        log.info("private server: %s", server.ready_line)
        worker = subprocess.Popen(
            [sys.executable, "-m", "agent_client", "--host", server.host, "--port", str(server.agent_port),
             "--monitor-port", str(server.monitor_port), "--type", str(args.robot_type),
             "--reset-mode", args.reset_mode, "--control", args.control],
            stdout=subprocess.PIPE, text=True, cwd=REPO, preexec_fn=die_with_parent)
        assert worker.stdout is not None
        for line in worker.stdout:
            if line.startswith(READY_PREFIX):
                print(line.strip(), flush=True)
                break
        while worker.poll() is None and server.running:
            time.sleep(0.2)
        log.error("%s ended; stopping", "the worker" if worker.poll() is not None else "the server")
        return 1
    except _Stop as stop:
        log.info("%s: stopping the worker and the server", stop)
        return 0
    except ServerStartError as exc:
        log.error("%s", exc)
        return 1
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if worker is not None and worker.poll() is None:
            worker.terminate()
            try:
                worker.wait(5)
            except subprocess.TimeoutExpired:
                worker.kill()
                worker.wait()
        server.stop()


if __name__ == "__main__":
    sys.exit(main())
