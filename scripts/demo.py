"""``make demo`` / ``python scripts/demo.py``: optimize the walk, then compare it with the default on 15 m.

1. Trains CMA-ES on the gait-parameter task (``configs/cmaes.toml``, starting at the default
   walk parameters) with a short budget: local servers and agent workers, one per robot, are
   started by the gym bridge and stopped at the end. Each candidate is scored as the 15 m test
   will judge it: a 17 s walk from a noisy beam, steered back onto the start line with a
   jittery turn command (the config's ``env.settings``), so the best set found is one that
   stays up under that steering. About 6 minutes on a 2-core machine with the defaults below.
2. Runs the 15 m straight-walk test (``agent_client.walk_test``, a fresh robot per trial,
   seeded beam noise) for the best parameter set found and for the default parameters, and
   prints the two Table 2 rows.
3. Leaves the run folder (default ``runs/demo-<UTC time>``): config, metrics, checkpoint,
   ``best_params.toml``, ``learning_curve.png`` and ``eval/`` with the table and the gait
   traces (``hip_angle.png``, ``com_sway.png``, ``zmp.png``).

Ctrl-C stops at the next generation, every server and worker is stopped, and the run folder
stays (continue the training with ``python -m experiments.train --out RUN --resume``).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:  # run as a script from a checkout
    sys.path.insert(0, str(REPO))

from agent_client.local_server import on_server_start  # noqa: E402
from experiments.cli import (  # noqa: E402
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    log_to_file,
    setup_logging,
    sigterm_as_interrupt,
    usage_error,
)
from experiments.config import ConfigError, RunConfig, load_config  # noqa: E402
from experiments.evaluate import evaluate_run, format_table2, rows_to_json  # noqa: E402
from experiments.run_folder import default_run_dir  # noqa: E402
from experiments.train import train  # noqa: E402

if TYPE_CHECKING:
    from viewer.web import ViewerThread

log = logging.getLogger("demo")

#: Defaults sized for under 10 minutes on 2 cores: ~5 min of CMA-ES, ~1 min of 15 m walks.
DEFAULT_BUDGET = 130  # evaluations: 10 generations of 13 candidates (27 parameters)
DEFAULT_TRIALS = 5
DEFAULT_ROBOTS = 2


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python scripts/demo.py", description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--config", default=str(REPO / "configs" / "cmaes.toml"), help="run config (default CMA-ES)")
    ap.add_argument("--budget", type=int, default=DEFAULT_BUDGET, help="evaluations (default %(default)s)")
    ap.add_argument("--robots", type=int, default=DEFAULT_ROBOTS, help="robots evaluating in parallel "
                    "(default %(default)s)")
    ap.add_argument("--trials", type=int, default=DEFAULT_TRIALS, help="15 m trials per row (default %(default)s)")
    ap.add_argument("--distance", type=float, default=15.0, help="straight-walk distance, m (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="more config overrides (see python -m experiments.train --help)")
    ap.add_argument("--out", default=None, help="run folder (default runs/demo-<UTC time>)")
    ap.add_argument("--viewer-port", type=int, default=8080, help="port of the browser viewer that shows the "
                    "run's robots (default %(default)s, taken if free; 0: any free port; -1: no viewer)")
    return ap


def start_viewer(http_port: int) -> ViewerThread | None:
    """The browser viewer (``python -m viewer``) on the servers this demo starts; prints its URL.

    The servers start deep inside training and evaluation (``LocalServer``), so each one is offered
    to the viewer as it starts: the viewer stays on one while it runs, then moves to the next.
    """
    if http_port < 0:
        return None
    try:
        from viewer.web import LiveSource, ViewerThread
    except ModuleNotFoundError:
        print("(no browser viewer: it needs pip install 'gaitforge[viewer]')", file=sys.stderr)
        return None
    try:
        viewer = ViewerThread(LiveSource("127.0.0.1", 0), http_port=http_port)
    except OSError:
        viewer = ViewerThread(LiveSource("127.0.0.1", 0), http_port=0)  # the port is taken
    on_server_start(lambda server: viewer.offer(server.host, server.monitor_port))
    print(f"watch the robots in a browser: {viewer.url}  (from another machine: ssh -L {viewer.port}:127.0.0.1:"
          f"{viewer.port} <this host>, then http://localhost:{viewer.port}/)", file=sys.stderr, flush=True)
    return viewer


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging()
    for noisy in ("agent_client", "agent_client.walk_test", "websockets"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
    if args.budget < 1 or args.trials < 1 or args.robots < 1:
        return usage_error("--budget, --trials and --robots must be >= 1")
    overrides = [f"train.budget={args.budget}", f"train.seed={args.seed}", f"env.robots={args.robots}",
                 *args.overrides]
    try:
        cfg = load_config(args.config, overrides)
    except ConfigError as exc:
        return usage_error(exc)
    run_dir = Path(args.out) if args.out else default_run_dir("demo", REPO / "runs")
    run_dir.mkdir(parents=True, exist_ok=True)
    with sigterm_as_interrupt(), log_to_file(run_dir / "train.log", logging.DEBUG) as handler:
        return _demo(args, cfg, run_dir, handler)


def _demo(args: argparse.Namespace, cfg: RunConfig, run_dir: Path, handler: logging.Handler) -> int:
    """Train, evaluate, print the table (see the module doc); ``handler`` writes RUN/train.log."""
    started = time.monotonic()
    viewer = start_viewer(args.viewer_port)
    print(f"gaitforge demo: {cfg.algorithm} on {cfg.env.id}, {cfg.env.robots} robots, {cfg.train.budget} "
          f"evaluations -> {run_dir}", file=sys.stderr)
    try:
        result = train(cfg, run_dir)
        if result.interrupted:
            print(f"interrupted after {result.step} evaluations; run folder {run_dir} kept "
                  f"(continue: python -m experiments.train --out {run_dir} --resume)", file=sys.stderr)
            return EXIT_INTERRUPTED
        train_s = time.monotonic() - started
        walk_s = float(cfg.env.settings.get("walk_time_s", 10.0))
        print(f"training done in {train_s / 60:.1f} min: best {walk_s:g} s walk {result.best_score:.2f} m; now "
              f"{args.trials} x {args.distance:g} m for the best and the default parameters", file=sys.stderr)
        rows, files = evaluate_run(run_dir, distance_m=args.distance, trials=args.trials, seed=args.seed,
                                   baseline=True)
    except KeyboardInterrupt:
        print(f"interrupted; every server and worker stopped; run folder {run_dir} kept", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:
        trace_log = logging.getLogger("demo.failure")  # the traceback goes to RUN/train.log only
        trace_log.propagate = False
        trace_log.addHandler(handler)
        trace_log.error("demo failed", exc_info=True)
        print(f"demo failed: {type(exc).__name__}: {exc}\n(every server and worker was stopped; details in "
              f"{run_dir / 'train.log'})", file=sys.stderr)
        return EXIT_FAILED
    finally:
        if viewer is not None:
            viewer.stop()
    (run_dir / "eval" / "table.json").write_text(
        json.dumps({"rows": rows_to_json(rows), "files": [str(p) for p in files]}, indent=2, default=str) + "\n")
    print()
    print(f"Table 2 ({args.trials} trials, {args.distance:g} m straight walk; run {run_dir}):")
    print(format_table2(rows))
    print()
    print(f"plots: {run_dir / 'learning_curve.png'}, " + ", ".join(str(p) for p in files if p.suffix == ".png"))
    print(f"best parameters: {run_dir / 'best_params.toml'}   (total {(time.monotonic() - started) / 60:.1f} min)")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
