"""Ray Tune sweeps CMA-ES's ``sigma0`` over gaitforge training runs (``configs/cmaes.toml``).

Every trial is one ordinary gaitforge run, ``experiments.train.train(cfg, run_dir)``, with
``--set``-style overrides on ``configs/cmaes.toml`` (a tiny budget and short walks by default)
plus the trial's ``algo.cmaes.sigma0``. Tune runs each trial in a Ray actor holding one CPU; the
trial's env starts its own local server and agent worker(s) there (gaitforge's default) and
stops them when training ends. The trial reports the run's best score (the gait task's reward:
forward distance, m, plus the fall penalty) to Tune; the sweep prints the trial table and the
best config::

    .venv/bin/python examples/tune_cmaes.py                           # sigma0 0.05 and 0.1, 2 trials
    .venv/bin/python examples/tune_cmaes.py --sigma0 0.05 0.1 0.2 --budget 16 --walk-time-s 2
    .venv/bin/python examples/tune_cmaes.py --set algo.cmaes.popsize=6 --out runs/tune_cmaes

Each trial's run folder (config, metrics.csv, checkpoint, best_params.toml) is
``OUT/runs/<trial name>``; Tune's own records are in ``OUT/sweep``. Exit status 1 if a trial
failed, reported no finite score, or left a server or worker process behind.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "configs" / "cmaes.toml"


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--sigma0", type=float, nargs="+", default=[0.05, 0.1],
                    help="CMA-ES step sizes to sweep, one trial each (default %(default)s)")
    ap.add_argument("--budget", type=int, default=8, help="evaluations (walks) per trial (default %(default)s)")
    ap.add_argument("--popsize", type=int, default=4, help="CMA-ES population size (default %(default)s)")
    ap.add_argument("--robots", type=int, default=1, help="robots per trial, walks in parallel (default %(default)s)")
    ap.add_argument("--walk-time-s", type=float, default=0.5,
                    help="walk length per evaluation, s (default %(default)s; the config's is 17)")
    ap.add_argument("--settle-s", type=float, default=0.2, help="standing time before each walk, s (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="train.seed of every trial (default %(default)s)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="further overrides of configs/cmaes.toml, as for experiments.train (repeatable)")
    ap.add_argument("--out", metavar="DIR", help="Tune's storage folder (default runs/tune_cmaes-<UTC time>)")
    ap.add_argument("--address", help="Ray cluster to join (e.g. auto); default: a private local Ray instance")
    ap.add_argument("--num-cpus", type=int, default=2,
                    help="CPUs of the private Ray instance; one per trial at a time (default %(default)s)")
    return ap


def run_overrides(args: argparse.Namespace) -> list[str]:
    """The ``--set`` overrides every trial shares (the trial adds its ``algo.cmaes.sigma0``)."""
    return [f"train.budget={args.budget}", f"train.seed={args.seed}", "train.checkpoint_every=0",
            "train.progress=false", f"env.robots={args.robots}", f"algo.cmaes.popsize={args.popsize}",
            f"env.settings.walk_time_s={args.walk_time_s}", f"env.settings.settle_s={args.settle_s}",
            *args.overrides]


def gaitforge_children() -> list[int]:
    """PIDs of this process's live child servers (``-m server``) and agent workers (``-m agent_client``)."""
    import os

    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        state, parent = stat.rsplit(")", 1)[1].split()[:2]
        if int(parent) == os.getpid() and state != "Z" and cmdline[1:3] in ([b"-m", b"server"], [b"-m", b"agent_client"]):
            found.append(int(entry.name))
    return found


def run_trial(trial: dict[str, Any], *, overrides: list[str], runs_dir: str) -> None:
    """One Tune trial: a gaitforge CMA-ES run with ``trial["sigma0"]`` into ``runs_dir/<trial name>``.

    Reports the run's best score (and whether a server or worker outlived it) to Tune.
    """
    from ray import tune

    from experiments.config import load_config
    from experiments.train import train

    cfg = load_config(CONFIG, [*overrides, f"algo.cmaes.sigma0={trial['sigma0']}"])
    result = train(cfg, Path(runs_dir) / tune.get_context().get_trial_name(), progress=False)
    best = math.nan if result.best_score is None else float(result.best_score)
    tune.report({"best_score": best, "evaluations": result.step, "train_wall_s": round(result.wall_s, 2),
                 "left_processes": len(gaitforge_children()), "run_dir": str(result.run_dir)})


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.budget < 1 or args.popsize < 2 or args.robots < 1:
        print("--budget and --robots must be >= 1, --popsize >= 2", file=sys.stderr)
        return 2
    from experiments.config import ConfigError, load_config

    try:  # a bad override is an error here, before Ray starts
        load_config(CONFIG, [*run_overrides(args), f"algo.cmaes.sigma0={args.sigma0[0]}"])
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    import ray
    from ray import tune

    out = Path(args.out or REPO / "runs" / time.strftime("tune_cmaes-%Y%m%d-%H%M%S", time.gmtime())).resolve()
    start = time.monotonic()
    if args.address:
        ray.init(address=args.address)
    else:
        # address "local": a new instance even when another Ray cluster runs on this machine (plain
        # ray.init() would join that one); loopback only, no dashboard.
        ray.init(address="local", num_cpus=args.num_cpus, include_dashboard=False, _node_ip_address="127.0.0.1")
    try:
        tuner = tune.Tuner(
            tune.with_resources(tune.with_parameters(run_trial, overrides=run_overrides(args), runs_dir=str(out / "runs")),
                                {"cpu": 1}),
            param_space={"sigma0": tune.grid_search(args.sigma0)},
            tune_config=tune.TuneConfig(metric="best_score", mode="max"),
            run_config=tune.RunConfig(name="sweep", storage_path=str(out), verbose=1),
        )
        results = tuner.fit()
    finally:
        ray.shutdown()
    print(f"\n{len(results)} trials ({out / 'sweep'}):")
    table = results.get_dataframe()
    columns = [c for c in ("trial_id", "config/sigma0", "best_score", "evaluations", "train_wall_s", "left_processes")
               if c in table.columns]
    print(table[columns].to_string(index=False))
    failed = [r for r in results if r.error is not None]
    scores = [r.metrics.get("best_score", math.nan) for r in results if r.error is None]
    left = sum(int(r.metrics.get("left_processes", 0)) for r in results if r.error is None)
    if not failed and scores and all(math.isfinite(s) for s in scores):
        best = results.get_best_result()
        print(f"best: sigma0 = {best.config['sigma0']}, best_score = {best.metrics['best_score']:.4f} "
              f"({best.metrics['run_dir']})")
    print(f"total wall {time.monotonic() - start:.1f} s; trials failed: {len(failed)}; "
          f"server/worker processes left by trials: {left}")
    for r in failed:
        print(f"trial error: {r.error}", file=sys.stderr)
    ok = not failed and len(scores) == len(args.sigma0) and all(math.isfinite(s) for s in scores) and left == 0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
