"""The paper's experiments, one command each, resumable: ``python -m experiments.reproduce STAGE``.

* ``train``: every algorithm (``--algorithms``, default all five) with every seed (``--seeds``,
  default 0 1 2) on its shipped config (``configs/<algorithm>.toml``: the four DRL methods on the
  per-cycle task with the paper's 21,000-step budget, CMA-ES on the gait-parameter task), into
  ``OUT/<algorithm>/seed<k>``, one run after the other. A finished run (its checkpoint at the
  budget) is skipped and an interrupted one resumed, so the same command continues where a
  Ctrl-C, a reboot or a session end left it. ``--set`` overrides go to every run.
* ``figure5``: the DRL runs' learning curves over seeds, mean and min-max band, reward every
  300 steps (``experiments.compare --seeds``), and the ranking by final reward with its spread:
  ``OUT/figure5/learning_curves.png``, ``seeds.json``.
* ``table2``: per algorithm, the seed with the best final reward (CMA-ES: the best score) walks
  ``--trials`` straight ``--distance`` m walks (``experiments.evaluate``, the Table 2 test;
  ``--baseline`` for the first, the default walk), all rows in one table:
  ``OUT/table2.json``; each winner's own rows and gait figures (8, 9, 12) in ``RUN/eval/``.

Each stage prints what it did; ``OUT/status.json`` keeps every run's state (step, budget, wall).
A 21,000-step per-cycle run takes about 5 min on this 2-core machine, CMA-ES's default budget a few
minutes; run the stages in the background (``nohup python -m experiments.reproduce train &``).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from experiments.cli import EXIT_OK, add_verbose_flag, run_command, setup_logging
from experiments.compare import binned_means, compare, final_reward, format_ranking
from experiments.config import ConfigError, RunConfig, build_algo_config, load_config
from experiments.evaluate import Table2Row, evaluate_run, format_table2, rows_to_json
from experiments.run_folder import RunFolder, RunFolderError, atomic_write_text

log = logging.getLogger("experiments.reproduce")

REPO = Path(__file__).resolve().parents[1]
#: The paper's four DRL methods (Figure 5) and the parameter search, in the paper's order.
DRL_ALGORITHMS = ("parallel_ddpg", "ddpg", "ppo", "a3c")
ALGORITHMS = (*DRL_ALGORITHMS, "cmaes")
DEFAULT_SEEDS = (0, 1, 2)


def run_dir(out: Path, algorithm: str, seed: int) -> Path:
    return out / algorithm / f"seed{seed}"


def config_path(algorithm: str, configs: Path) -> Path:
    return configs / f"{algorithm}.toml"


def run_state(run: RunFolder, budget: int) -> str:
    """``"done"`` (checkpoint at the budget), ``"partial"`` (a checkpoint short of it) or ``"new"``."""
    info = run.checkpoint_info() if run.config_path.is_file() else None
    if info is None:
        return "new"
    return "done" if int(info.get("step", 0)) >= budget else "partial"


def check_config(cfg: RunConfig) -> None:
    """The algorithm's ``[algo]`` settings and the env's ``env.settings``, checked without starting anything."""
    from experiments.train import algorithm_class, gaitforge_task_config, is_gaitforge_env

    build_algo_config(algorithm_class(cfg.algorithm).Config, cfg.algo, cfg.source, cfg.algorithm)
    if is_gaitforge_env(cfg.env.id):
        gaitforge_task_config(cfg)


def train_all(out: Path, algorithms: Sequence[str], seeds: Sequence[int], overrides: Sequence[str],
              configs: Path) -> dict[str, Any]:
    """Train (or resume, or skip) every algorithm x seed; returns and writes ``OUT/status.json``."""
    from experiments.train import train

    out.mkdir(parents=True, exist_ok=True)
    status: dict[str, Any] = {"runs": {}}
    cfgs = {(a, s): load_config(config_path(a, configs), [f"train.seed={s}", "train.progress=false", *overrides])
            for a in algorithms for s in seeds}
    for cfg in cfgs.values():  # every config error before the first run starts
        check_config(cfg)
    for (algorithm, seed), cfg in cfgs.items():
        path = run_dir(out, algorithm, seed)
        state = run_state(RunFolder(path), cfg.train.budget)
        key = f"{algorithm}/seed{seed}"
        if state == "done":
            log.info("%s: done already (budget %d), skipped", key, cfg.train.budget)
        else:
            log.info("%s: %s", key, "resuming" if state == "partial" else "training")
            start = time.monotonic()
            result = train(cfg, path, resume=state == "partial", progress=False)
            log.info("%s: step %d, %d episodes, best %.4g, %.1f min", key, result.step, result.episodes,
                     result.best_score if result.best_score is not None else math.nan,
                     (time.monotonic() - start) / 60)
            if result.interrupted:
                raise KeyboardInterrupt
        info = RunFolder(path).checkpoint_info() or {}
        status["runs"][key] = {"path": str(path), "step": info.get("step"), "budget": cfg.train.budget,
                               "wall_s": info.get("wall_s")}
        atomic_write_text(out / "status.json", json.dumps(status, indent=2) + "\n")
    return status


def finished_runs(out: Path, algorithm: str) -> list[Path]:
    """The run folders of ``algorithm`` under ``out`` that have a checkpoint, by seed."""
    folder = out / algorithm
    runs = sorted(p for p in folder.glob("seed*") if RunFolder(p).checkpoint_info() is not None) if folder.is_dir() else []
    return sorted(runs, key=lambda p: int(p.name.removeprefix("seed")) if p.name[4:].isdigit() else 0)


def figure5(out: Path, algorithms: Sequence[str], final_steps: int = 3000) -> str:
    """The DRL runs over seeds (mean, band) and the ranking; returns the ranking's text."""
    runs = [p for a in algorithms if a in DRL_ALGORITHMS for p in finished_runs(out, a)]
    if not runs:
        raise RunFolderError(f"{out}: no finished DRL run yet (python -m experiments.reproduce train --out {out})")
    plot, _, summaries = compare(runs, out / "figure5", bin_steps=300, by_seed=True, final_steps=final_steps,
                                 title="Parallel DDPG, DDPG, PPO, A3C over seeds (cf. paper Fig. 5)")
    log.info("wrote %s", plot)
    return format_ranking(summaries, final_steps)


def best_seed_run(out: Path, algorithm: str, final_steps: int = 3000) -> Path | None:
    """The seed whose run did best: DRL by final reward (as in the ranking), CMA-ES by best score."""
    runs = finished_runs(out, algorithm)
    if not runs:
        return None
    if algorithm not in DRL_ALGORITHMS:
        return max(runs, key=lambda p: float((RunFolder(p).best_info() or {}).get("score", -math.inf)))

    def final(path: Path) -> float:
        metrics = RunFolder(path).read_metrics()
        steps, means = binned_means([m.get("step", math.nan) for m in metrics],
                                    [m.get("reward", math.nan) for m in metrics], 300)
        score = final_reward(steps, means, final_steps)
        return score if math.isfinite(score) else -math.inf

    return max(runs, key=final)


def table2(out: Path, algorithms: Sequence[str], *, trials: int, distance_m: float, seed: int) -> list[Table2Row]:
    """Evaluate each algorithm's best seed; the default walk once as the baseline (per task)."""
    rows: list[Table2Row] = []
    baselines: set[str] = set()
    for algorithm in algorithms:
        path = best_seed_run(out, algorithm)
        if path is None:
            log.warning("%s: no finished run under %s, left out", algorithm, out)
            continue
        env_id = str(RunFolder(path).read_config_doc().get("env", {}).get("id"))
        log.info("%s: evaluating %s, %d trials of %g m", algorithm, path, trials, distance_m)
        run_rows, _ = evaluate_run(path, distance_m=distance_m, trials=trials, seed=seed,
                                   baseline=env_id not in baselines)
        baselines.add(env_id)
        for row in run_rows:
            row.label = f"{row.label} [{algorithm}/{path.name}]"
        rows += run_rows
    atomic_write_text(out / "table2.json", json.dumps({"trials": trials, "distance_m": distance_m,
                                                        "rows": rows_to_json(rows)}, indent=2) + "\n")
    return rows


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.reproduce", description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("stage", choices=("train", "figure5", "table2"))
    ap.add_argument("--out", type=Path, default=Path("runs/reproduce"), help="where the runs go (default %(default)s)")
    ap.add_argument("--algorithms", nargs="+", choices=ALGORITHMS, default=list(ALGORITHMS))
    ap.add_argument("--seeds", nargs="+", type=int, default=list(DEFAULT_SEEDS))
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="train: a config override for every run (repeatable), e.g. train.budget=3000")
    ap.add_argument("--configs", type=Path, default=REPO / "configs", help="the configs folder (default: the repo's)")
    ap.add_argument("--trials", type=int, default=100, help="table2: walks per row (default %(default)s)")
    ap.add_argument("--distance", type=float, default=15.0, help="table2: metres per walk (default %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="table2: first trial's seed (default %(default)s)")
    add_verbose_flag(ap)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.trials < 1 or not (math.isfinite(args.distance) and args.distance > 0):
        build_parser().error("--trials must be >= 1 and --distance a positive number of metres")
    setup_logging(args.verbose)

    def work() -> int:
        if args.stage == "train":
            status = train_all(args.out, args.algorithms, args.seeds, args.overrides, args.configs)
            print(json.dumps(status, indent=2))
        elif args.stage == "figure5":
            print(figure5(args.out, args.algorithms))
        else:
            print(format_table2(table2(args.out, args.algorithms, trials=args.trials, distance_m=args.distance,
                                       seed=args.seed)))
        return EXIT_OK

    return run_command(work, usage_errors=(RunFolderError, ConfigError), interrupted="reproduce interrupted",
                       failed="reproduce failed")


if __name__ == "__main__":
    sys.exit(main())
