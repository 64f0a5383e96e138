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
* ``winners``: the same best seed of each algorithm, copied with the files its evaluation needs
  (:data:`WINNER_FILES`: config, best policy or parameter set, the default walk, the metrics; no
  checkpoint) into ``DEST/<algorithm>/`` (``--dest``, default ``results``) with ``winner.json``
  (where it came from: run, seed, the score it won by, the code's git commit, UTC date). Then
  ``python -m experiments.evaluate DEST/<algorithm> --distance 15 --trials 100 --baseline``
  repeats its Table 2 row without training (docs/results.md, "The winners, committed").

Each stage prints what it did; ``OUT/status.json`` keeps every run's state (step, budget, wall).
A 21,000-step per-cycle run takes about 5 min on this 2-core machine, CMA-ES's default budget a few
minutes; run the stages in the background (``nohup python -m experiments.reproduce train &``).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import shutil
import subprocess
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
#: What a winner folder keeps of its run: enough to evaluate it (config, best policy or parameter set,
#: the default walk the baseline uses) and to see how it learned (metrics, if small). Not the
#: checkpoint (13 MB and more: the replay buffer and optimizer state, which evaluation does not need).
WINNER_FILES = ("config.toml", "best.pt", "best.json", "best_params.toml", "default_params.toml", "metrics.csv")
#: A metrics CSV larger than this stays behind (bytes); the reproduce runs write about 7 KB.
MAX_METRICS_BYTES = 256 * 1024
#: A winner folder's provenance file, and what it may hold besides :data:`WINNER_FILES`.
WINNER_INFO = "winner.json"
#: The ranking's final reward: the mean over the last this many env steps.
FINAL_STEPS = 3000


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


def figure5(out: Path, algorithms: Sequence[str], final_steps: int = FINAL_STEPS) -> str:
    """The DRL runs over seeds (mean, band) and the ranking; returns the ranking's text."""
    runs = [p for a in algorithms if a in DRL_ALGORITHMS for p in finished_runs(out, a)]
    if not runs:
        raise RunFolderError(f"{out}: no finished DRL run yet (python -m experiments.reproduce train --out {out})")
    plot, _, summaries = compare(runs, out / "figure5", bin_steps=300, by_seed=True, final_steps=final_steps,
                                 title="Parallel DDPG, DDPG, PPO, A3C over seeds (cf. paper Fig. 5)")
    log.info("wrote %s", plot)
    return format_ranking(summaries, final_steps)


def seed_score(path: Path, algorithm: str, final_steps: int = FINAL_STEPS) -> float:
    """What a seed's run is ranked by: DRL its final reward (the mean of the 300-step bins of the
    last ``final_steps``, as in the ranking), CMA-ES its best score; -inf when it has none."""
    run = RunFolder(path)
    if algorithm not in DRL_ALGORITHMS:
        return float((run.best_info() or {}).get("score", -math.inf))
    metrics = run.read_metrics()
    steps, means = binned_means([m.get("step", math.nan) for m in metrics],
                                [m.get("reward", math.nan) for m in metrics], 300)
    score = final_reward(steps, means, final_steps)
    return score if math.isfinite(score) else -math.inf


def best_seed_run(out: Path, algorithm: str, final_steps: int = FINAL_STEPS) -> Path | None:
    """The seed whose run did best (:func:`seed_score`); None without a finished run."""
    runs = finished_runs(out, algorithm)
    return max(runs, key=lambda p: seed_score(p, algorithm, final_steps)) if runs else None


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


def git_commit(repo: Path = REPO, before_utc: str | None = None) -> str | None:
    """The checked-out commit of ``repo``, or with ``before_utc`` the last one committed before that
    ISO time; None outside a git checkout (or without such a commit)."""
    cmd = ["git", "-C", str(repo), "log", "-1", "--format=%H", *([f"--before={before_utc}"] if before_utc else [])]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=30, check=True)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout.strip() or None


def copy_winner(run_path: Path, algorithm: str, dest: Path) -> dict[str, Any]:
    """Copy ``run_path``'s :data:`WINNER_FILES` into ``dest`` and write ``dest/winner.json``; returns that info.

    The folder is built next to ``dest`` and swapped in, so an earlier winner's files (and its
    ``eval/``) never mix with this one's; a ``dest`` that holds anything else is refused.
    """
    run = RunFolder(run_path).require()
    if not (run.best_path.is_file() or run.best_params_path.is_file()):
        raise RunFolderError(f"{run.path}: no best result ({run.best_path.name} or {run.best_params_path.name})")
    if dest.exists():
        foreign = sorted(p.name for p in dest.iterdir() if p.name not in (*WINNER_FILES, WINNER_INFO, "eval"))
        if foreign:
            raise RunFolderError(f"{dest}: not a winner folder ({', '.join(foreign)}); refusing to replace it")
    files: dict[str, int] = {}
    tmp = dest.with_name(f".{dest.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name in WINNER_FILES:
        src = run.path / name
        if not src.is_file():
            continue
        if name == "metrics.csv" and src.stat().st_size > MAX_METRICS_BYTES:
            log.warning("%s: %d bytes, over %d: left out", src, src.stat().st_size, MAX_METRICS_BYTES)
            continue
        shutil.copyfile(src, tmp / name)
        files[name] = src.stat().st_size
    doc = run.read_config_doc()
    best = run.best_info() or {}
    score = seed_score(run.path, algorithm)
    checkpoint = run.checkpoint_info() or {}
    trained_utc = checkpoint.get("saved_utc")
    info: dict[str, Any] = {
        "algorithm": algorithm,
        "source": str(run.path),
        "seed": doc.get("train", {}).get("seed"),
        "env": doc.get("env", {}).get("id"),
        "selected_by": ("best score (the search's fitness)" if algorithm not in DRL_ALGORITHMS else
                        f"final reward (mean of the 300-step bins of the last {FINAL_STEPS} steps)"),
        "score": score if math.isfinite(score) else None,
        "best_score": best.get("score"),
        "best_step": best.get("step"),
        "trained_step": checkpoint.get("step"),
        "trained_utc": trained_utc,
        # The code that copied it (and that evaluates it, unless later commits change the walk), and
        # the last commit before training ended (by date: the trainer's working tree may have differed).
        "code_commit": git_commit(),
        "code_commit_when_trained": git_commit(before_utc=trained_utc) if trained_utc else None,
        "copied_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "files": files,
        "evaluate": f"python -m experiments.evaluate {dest} --distance 15 --trials 100 --baseline",
    }
    atomic_write_text(tmp / WINNER_INFO, json.dumps(info, indent=2) + "\n")
    if dest.exists():
        shutil.rmtree(dest)
    tmp.rename(dest)
    return info


def winners(out: Path, algorithms: Sequence[str], dest: Path) -> dict[str, dict[str, Any]]:
    """Each algorithm's best seed under ``out`` copied to ``dest/<algorithm>`` (:func:`copy_winner`)."""
    done: dict[str, dict[str, Any]] = {}
    for algorithm in algorithms:
        path = best_seed_run(out, algorithm)
        if path is None:
            log.warning("%s: no finished run under %s, left out", algorithm, out)
            continue
        done[algorithm] = copy_winner(path, algorithm, dest / algorithm)
        log.info("%s: %s -> %s (%d bytes)", algorithm, path, dest / algorithm, sum(done[algorithm]["files"].values()))
    if not done:
        raise RunFolderError(f"{out}: no finished run of {', '.join(algorithms)}")
    return done


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.reproduce", description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("stage", choices=("train", "figure5", "table2", "winners"))
    ap.add_argument("--out", type=Path, default=Path("runs/reproduce"), help="where the runs go (default %(default)s)")
    ap.add_argument("--algorithms", nargs="+", choices=ALGORITHMS, default=list(ALGORITHMS))
    ap.add_argument("--seeds", nargs="+", type=int, default=list(DEFAULT_SEEDS))
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="train: a config override for every run (repeatable), e.g. train.budget=3000")
    ap.add_argument("--configs", type=Path, default=REPO / "configs", help="the configs folder (default: the repo's)")
    ap.add_argument("--dest", type=Path, default=Path("results"),
                    help="winners: where each algorithm's winner folder goes (default %(default)s)")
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
        elif args.stage == "winners":
            print(json.dumps(winners(args.out, args.algorithms, args.dest), indent=2))
        else:
            print(format_table2(table2(args.out, args.algorithms, trials=args.trials, distance_m=args.distance,
                                       seed=args.seed)))
        return EXIT_OK

    return run_command(work, usage_errors=(RunFolderError, ConfigError), interrupted="reproduce interrupted",
                       failed="reproduce failed")


if __name__ == "__main__":
    sys.exit(main())
