"""``python -m experiments.compare RUN [RUN ...] [--out DIR]``: several runs side by side.

* ``learning_curves.png``: every run's reward over its budget counter (env steps; episodes for
  CMA-ES, see ``Algorithm.progress_unit``) on one plot (paper Fig. 5). With
  ``--bin STEPS`` (default 300, the paper's) each point is the mean reward of the episodes that
  ended in that many steps; ``--bin 0`` plots every episode with a moving average instead.
* The Table 2 rows of every run that ``experiments.evaluate`` has evaluated (``RUN/eval/table.json``),
  printed together and written to ``DIR/table.json``.

The reward of the per-cycle task and of the gait-parameter task are different quantities: put
only runs of the same env on one plot (a warning says when they differ).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from experiments.cli import EXIT_OK, run_command, setup_logging
from experiments.config import ConfigError
from experiments.evaluate import Table2Row, format_table2
from experiments.run_folder import RunFolder, RunFolderError, plot_curves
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


def compare(run_paths: Sequence[str | Path], out_dir: str | Path, *, bin_steps: int = 300,
            title: str | None = None) -> tuple[Path, list[Table2Row]]:
    """Write ``out_dir/learning_curves.png`` and ``out_dir/table.json``; return the plot and the rows."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    curves = []
    rows: list[Table2Row] = []
    env_ids = set()
    axes = set()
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
        for row in load_rows(run):
            row.label = f"{row.label} [{run.path.name}]"
            rows.append(row)
    if len(env_ids) > 1:
        print(f"warning: the runs use different envs ({', '.join(sorted(map(str, env_ids)))}); their rewards "
              "are not comparable", file=sys.stderr)
    x_label = " or ".join(sorted(axes)) + (" (each run's budget counter)" if len(axes) > 1 else "")
    y_label = f"mean reward per {bin_steps} steps" if bin_steps > 0 else "episode reward"
    plot = plot_curves(curves, out / "learning_curves.png", x_label=x_label, y_label=y_label,
                       title=title or "learning curves (cf. paper Fig. 5)", window=1 if bin_steps > 0 else 10)
    (out / "table.json").write_text(json.dumps({"runs": [str(p) for p in run_paths],
                                                 "rows": [r.__dict__ for r in rows]}, indent=2) + "\n")
    return plot, rows


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.compare", description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("runs", nargs="+", metavar="RUN", help="run folders")
    ap.add_argument("--out", metavar="DIR", default="runs/compare", help="output folder (default %(default)s)")
    ap.add_argument("--bin", type=int, default=300, metavar="STEPS",
                    help="average the reward over windows of this many steps (default %(default)s; 0: per episode)")
    ap.add_argument("--title", default=None)
    args = ap.parse_args(argv)
    if args.bin < 0:
        ap.error("--bin must be >= 0")
    setup_logging()

    def work() -> int:
        plot, rows = compare(args.runs, args.out, bin_steps=args.bin, title=args.title)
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
