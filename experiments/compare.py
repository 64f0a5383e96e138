"""``python -m experiments.compare RUN [RUN ...] [--out DIR]``: several runs side by side.

* ``learning_curves.png``: every run's reward over its budget counter (env steps; episodes for
  CMA-ES, see ``Algorithm.progress_unit``) on one plot (paper Fig. 5). With
  ``--bin STEPS`` (default 300, the paper's) each point is the mean reward of the episodes that
  ended in that many steps; ``--bin 0`` plots every episode with a moving average instead.
* The Table 2 rows of every run that ``experiments.evaluate`` has evaluated (``RUN/eval/table.json``),
  printed together and written to ``DIR/table.json``.
* ``--seeds``: runs of one algorithm are seeds of one experiment. The plot then shows each
  algorithm's mean curve over its seeds with the min-max band (the binned curves, on the bins
  every seed reached), and ``DIR/seeds.json`` / the printed ranking give each algorithm's final
  reward (the mean of its last ``--final`` steps' bins) per seed, their mean, spread and range.

The reward of the per-cycle task and of the gait-parameter task are different quantities: put
only runs of the same env on one plot (a warning says when they differ).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.cli import EXIT_OK, run_command, setup_logging
from experiments.config import ConfigError
from experiments.evaluate import Table2Row, format_table2
from experiments.run_folder import RunFolder, RunFolderError, SeedBand, plot_bands, plot_curves
from experiments.train import PROGRESS_AXIS, algorithm_class


def binned_means(steps: Sequence[float], rewards: Sequence[float], bin_steps: int) -> tuple[list[float], list[float]]:
    """Mean reward per ``bin_steps`` window of steps: (bin end steps, means), empty bins left out."""
    sums: dict[int, list[float]] = {}
    for s, r in zip(steps, rewards):
        if math.isfinite(s) and math.isfinite(r):
            k = max(0, math.ceil(s / bin_steps) - 1)
            sums.setdefault(k, []).append(r)
    keys = sorted(sums)
    return [float((k + 1) * bin_steps) for k in keys], [sum(sums[k]) / len(sums[k]) for k in keys]


def run_label(run: RunFolder, doc: dict[str, Any]) -> str:
    seed = doc.get("train", {}).get("seed")
    return f"{doc.get('algorithm', '?')} ({run.path.name}{'' if seed is None else f', seed {seed}'})"


def load_rows(run: RunFolder) -> list[Table2Row]:
    path = run.eval_dir / "table.json"
    if not path.is_file():
        return []
    data = json.loads(path.read_text())
    rows = []
    for r in data.get("rows", []):
        rows.append(Table2Row(r["label"], r["distance_m"], r["trials"], r["reached"], r["falls"], r["time_s"],
                              r["speed_mps"], {}))
    return rows


@dataclass
class SeedSummary:
    """One algorithm's final reward over its seeds (the ranking line of ``--seeds``)."""

    algorithm: str
    seeds: list[int | None]
    final_rewards: list[float]  # per seed: mean of the last ``final_steps`` of binned rewards

    @property
    def mean(self) -> float:
        return statistics.fmean(self.final_rewards)

    @property
    def std(self) -> float:
        return statistics.stdev(self.final_rewards) if len(self.final_rewards) > 1 else 0.0


def seed_band(label: str, curves: Sequence[tuple[Sequence[float], Sequence[float]]]) -> SeedBand:
    """Mean and min-max across ``curves`` ((bin ends, means) per seed) on the bins all of them have."""
    common = sorted(set.intersection(*(set(steps) for steps, _ in curves))) if curves else []
    per_seed = [dict(zip(steps, values)) for steps, values in curves]
    columns = [[s[x] for s in per_seed] for x in common]
    return SeedBand(label, common, [statistics.fmean(c) for c in columns], [min(c) for c in columns],
                    [max(c) for c in columns], len(curves))


def final_reward(steps: Sequence[float], values: Sequence[float], final_steps: int) -> float:
    """Mean of the binned rewards whose bin ends within the last ``final_steps`` of the curve."""
    if not steps:
        return math.nan
    last = max(steps)
    tail = [v for s, v in zip(steps, values) if s > last - final_steps]
    return statistics.fmean(tail) if tail else math.nan


def format_ranking(summaries: Sequence[SeedSummary], final_steps: int) -> str:
    """The algorithms by their mean final reward over seeds, with spread and range."""
    lines = [f"final reward (mean of the last {final_steps} steps' bins), by algorithm over seeds:",
             f"{'rank':>4}  {'algorithm':<16} {'seeds':>5} {'mean':>9} {'std':>8} {'min':>9} {'max':>9}"]
    ranked = sorted(summaries, key=lambda s: -s.mean if math.isfinite(s.mean) else math.inf)
    for k, s in enumerate(ranked, 1):
        lines.append(f"{k:>4}  {s.algorithm:<16} {len(s.final_rewards):>5} {s.mean:>9.3f} {s.std:>8.3f} "
                     f"{min(s.final_rewards):>9.3f} {max(s.final_rewards):>9.3f}")
    return "\n".join(lines)


def compare(run_paths: Sequence[str | Path], out_dir: str | Path, *, bin_steps: int = 300,
            title: str | None = None, by_seed: bool = False,
            final_steps: int = 3000) -> tuple[Path, list[Table2Row], list[SeedSummary]]:
    """Write ``out_dir/learning_curves.png`` and ``out_dir/table.json`` (and ``seeds.json`` with ``by_seed``).

    Returns the plot, the Table 2 rows, and with ``by_seed`` each algorithm's :class:`SeedSummary`.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    curves = []
    rows: list[Table2Row] = []
    env_ids = set()
    axes = set()
    groups: dict[str, list[tuple[int | None, list[float], list[float]]]] = {}
    for p in run_paths:
        run = RunFolder(p).require()
        doc = run.read_config_doc()
        env_ids.add(doc.get("env", {}).get("id"))
        try:
            axes.add(PROGRESS_AXIS[algorithm_class(str(doc.get("algorithm"))).progress_unit])
        except ConfigError as exc:
            raise RunFolderError(f"{run.path}: {exc}") from None
        metrics = run.read_metrics()
        steps = [m.get("step", math.nan) for m in metrics]
        rewards = [m.get("reward", math.nan) for m in metrics]
        label = run_label(run, doc)
        if bin_steps > 0:
            steps, rewards = binned_means(steps, rewards, bin_steps)
        curves.append((label, steps, rewards))
        groups.setdefault(str(doc.get("algorithm", "?")), []).append((doc.get("train", {}).get("seed"), steps, rewards))
        for row in load_rows(run):
            row.label = f"{row.label} [{run.path.name}]"
            rows.append(row)
    if len(env_ids) > 1:
        print(f"warning: the runs use different envs ({', '.join(sorted(map(str, env_ids)))}); their rewards "
              "are not comparable", file=sys.stderr)
    x_label = " or ".join(sorted(axes)) + (" (each run's budget counter)" if len(axes) > 1 else "")
    y_label = f"mean reward per {bin_steps} steps" if bin_steps > 0 else "episode reward"
    summaries: list[SeedSummary] = []
    if by_seed:
        if bin_steps <= 0:
            raise ValueError("comparing seeds needs binned curves (bin_steps > 0)")
        bands = [seed_band(name, [(s, r) for _, s, r in runs]) for name, runs in groups.items()]
        plot = plot_bands(bands, out / "learning_curves.png", x_label=x_label, y_label=y_label,
                          title=title or "learning curves over seeds (cf. paper Fig. 5)")
        summaries = [SeedSummary(name, [seed for seed, _, _ in runs],
                                 [final_reward(s, r, final_steps) for _, s, r in runs]) for name, runs in groups.items()]
        (out / "seeds.json").write_text(json.dumps({
            "final_steps": final_steps, "bin_steps": bin_steps,
            "algorithms": [{"algorithm": s.algorithm, "seeds": s.seeds, "final_rewards": s.final_rewards,
                            "mean": s.mean, "std": s.std} for s in summaries]}, indent=2) + "\n")
    else:
        plot = plot_curves(curves, out / "learning_curves.png", x_label=x_label, y_label=y_label,
                           title=title or "learning curves (cf. paper Fig. 5)", window=1 if bin_steps > 0 else 10)
    (out / "table.json").write_text(json.dumps({"runs": [str(p) for p in run_paths],
                                                 "rows": [r.__dict__ for r in rows]}, indent=2) + "\n")
    return plot, rows, summaries


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.compare", description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("runs", nargs="+", metavar="RUN", help="run folders")
    ap.add_argument("--out", metavar="DIR", default="runs/compare", help="output folder (default %(default)s)")
    ap.add_argument("--bin", type=int, default=300, metavar="STEPS",
                    help="average the reward over windows of this many steps (default %(default)s; 0: per episode)")
    ap.add_argument("--title", default=None)
    ap.add_argument("--seeds", action="store_true",
                    help="runs of one algorithm are seeds: plot mean and min-max band, rank by final reward")
    ap.add_argument("--final", type=int, default=3000, metavar="STEPS",
                    help="with --seeds: the final reward is the mean over the last STEPS (default %(default)s)")
    args = ap.parse_args(argv)
    if args.bin < 0:
        ap.error("--bin must be >= 0")
    if args.seeds and args.bin == 0:
        ap.error("--seeds needs binned curves (--bin > 0)")
    if args.final < 1:
        ap.error("--final must be >= 1")
    setup_logging()

    def work() -> int:
        plot, rows, summaries = compare(args.runs, args.out, bin_steps=args.bin, title=args.title,
                                        by_seed=args.seeds, final_steps=args.final)
        if summaries:
            print(format_ranking(summaries, args.final))
        if rows:
            print(format_table2(rows))
        else:
            print("(no run has been evaluated yet: python -m experiments.evaluate RUN)")
        print(f"wrote {plot}", file=sys.stderr)
        return EXIT_OK

    return run_command(work, usage_errors=(RunFolderError,), interrupted="compare interrupted",
                       failed="compare failed")


if __name__ == "__main__":
    sys.exit(main())
