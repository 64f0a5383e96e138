"""A training run's folder: resolved config, metrics CSV, checkpoints, best result, plots.

Layout (``RUN`` is ``runs/<config name>-<UTC time>`` unless ``--out`` names it)::

    RUN/config.toml             the resolved config (every hyperparameter spelled out)
    RUN/metrics.csv             one row per callback: step, episodes, reward, time_s, wall_s, extras
    RUN/checkpoint.pt           the algorithm's full state (Algorithm.save), replaced atomically
    RUN/checkpoint.json         {"step", "episodes", ...} of that checkpoint
    RUN/best.pt                 Algorithm.best() (policy weights or parameter vector + score)
    RUN/best.json               the best result's scalar fields (score, step) and small vectors
    RUN/best_params.toml        gait-parameter task: the best parameter set as a walk parameter file
    RUN/default_params.toml     gaitforge envs: the engine's default walk parameters when training started
                                (the gait-parameter search starts there; the per-cycle task walks on it)
    RUN/learning_curve.png      reward over steps
    RUN/train.log               the training log
    RUN/eval/                   experiments.evaluate output (table.json, traces)

Nothing here knows about algorithms or environments.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiments.config import dump_toml, read_toml

#: Columns every metrics CSV starts with; scalar extras of the first row follow.
CORE_COLUMNS = ("step", "episodes", "reward", "time_s", "wall_s")


class RunFolderError(RuntimeError):
    """The folder is not a run folder, or a file in it is broken."""


def default_run_dir(config_path: str | Path, root: str | Path = "runs") -> Path:
    """``runs/<config stem>-<UTC yyyymmdd-HHMMSS>`` (a suffix keeps it unique)."""
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(config_path).stem) or "run"
    base = Path(root) / f"{stem}-{time.strftime('%Y%m%d-%H%M%S', time.gmtime())}"
    path, k = base, 1
    while path.exists():
        k += 1
        path = base.with_name(f"{base.name}-{k}")
    return path


def _scalar(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) or isinstance(v, bool)


class RunFolder:
    """Paths and files of one run folder (see the module doc)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._columns: list[str] | None = None

    # paths
    @property
    def config_path(self) -> Path:
        return self.path / "config.toml"

    @property
    def metrics_path(self) -> Path:
        return self.path / "metrics.csv"

    @property
    def checkpoint_path(self) -> Path:
        return self.path / "checkpoint.pt"

    @property
    def checkpoint_info_path(self) -> Path:
        return self.path / "checkpoint.json"

    @property
    def best_path(self) -> Path:
        return self.path / "best.pt"

    @property
    def best_info_path(self) -> Path:
        return self.path / "best.json"

    @property
    def best_params_path(self) -> Path:
        return self.path / "best_params.toml"

    @property
    def default_params_path(self) -> Path:
        return self.path / "default_params.toml"

    @property
    def curve_path(self) -> Path:
        return self.path / "learning_curve.png"

    @property
    def log_path(self) -> Path:
        return self.path / "train.log"

    @property
    def eval_dir(self) -> Path:
        return self.path / "eval"

    def create(self) -> RunFolder:
        self.path.mkdir(parents=True, exist_ok=True)
        return self

    def require(self) -> RunFolder:
        """Raise :class:`RunFolderError` unless this looks like a run folder (has config.toml)."""
        if not self.config_path.is_file():
            raise RunFolderError(f"{self.path}: not a run folder (no config.toml); train one with "
                                 "python -m experiments.train --config configs/NAME.toml --out DIR")
        return self

    # config
    def write_config(self, doc: Mapping[str, Any]) -> None:
        header = "# Resolved run config written by experiments.train (re-run with --config this file).\n"
        atomic_write_text(self.config_path, header + dump_toml(doc))

    def read_config_doc(self) -> dict[str, Any]:
        return read_toml(self.require().config_path)

    # metrics
    def read_metrics(self) -> list[dict[str, float]]:
        """All metrics rows as floats (empty cells NaN); [] when there is no CSV yet."""
        if not self.metrics_path.is_file():
            return []
        with self.metrics_path.open(newline="") as f:
            rows = []
            for row in csv.DictReader(f):
                rows.append({k: _float(v) for k, v in row.items() if k is not None})
            return rows

    def truncate_metrics(self, max_step: float) -> int:
        """Drop rows after ``max_step`` (written after the checkpoint a resume starts from). Returns rows kept."""
        if not self.metrics_path.is_file():
            return 0
        with self.metrics_path.open(newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            rows = list(reader)
        if header is None:
            self.metrics_path.unlink()
            return 0
        step_col = header.index("step") if "step" in header else 0
        kept = [r for r in rows if r and _float(r[step_col]) <= max_step]
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(header)
        w.writerows(kept)
        atomic_write_text(self.metrics_path, buf.getvalue())
        self._columns = header
        return len(kept)

    def append_metrics(self, metrics: Mapping[str, Any]) -> None:
        """Append one row; the first row fixes the columns (core + its scalar extras, sorted)."""
        if self._columns is None:
            if self.metrics_path.is_file() and self.metrics_path.stat().st_size > 0:
                with self.metrics_path.open(newline="") as f:
                    self._columns = next(csv.reader(f), None) or list(CORE_COLUMNS)
            else:
                extras = sorted(k for k, v in metrics.items() if k not in CORE_COLUMNS and _scalar(v))
                self._columns = [*CORE_COLUMNS, *extras]
                with self.metrics_path.open("w", newline="") as f:
                    csv.writer(f).writerow(self._columns)
        row = [_cell(metrics.get(c)) for c in self._columns]
        with self.metrics_path.open("a", newline="") as f:
            csv.writer(f).writerow(row)

    # checkpoints
    def save_checkpoint(self, save: Callable[[Path], None], info: Mapping[str, Any]) -> None:
        """``save(tmp_path)`` then rename over checkpoint.pt, so a crash never leaves a half file."""
        tmp = self.checkpoint_path.with_suffix(".pt.tmp")
        save(tmp)
        os.replace(tmp, self.checkpoint_path)
        atomic_write_text(self.checkpoint_info_path, json.dumps(dict(info), indent=2) + "\n")

    def checkpoint_info(self) -> dict[str, Any] | None:
        if not (self.checkpoint_path.is_file() and self.checkpoint_info_path.is_file()):
            return None
        try:
            return json.loads(self.checkpoint_info_path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise RunFolderError(f"{self.checkpoint_info_path}: unreadable ({exc})") from None

    # best result
    def write_best_info(self, info: Mapping[str, Any]) -> None:
        atomic_write_text(self.best_info_path, json.dumps(dict(info), indent=2, default=_json_default) + "\n")

    def best_info(self) -> dict[str, Any] | None:
        if not self.best_info_path.is_file():
            return None
        return json.loads(self.best_info_path.read_text())


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def _float(v: str | None) -> float:
    try:
        return float(v) if v not in (None, "") else math.nan
    except ValueError:
        return math.nan


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return str(int(v))
    if isinstance(v, float):
        return repr(v)
    try:
        return repr(float(v)) if not isinstance(v, int) else str(v)
    except (TypeError, ValueError):
        return ""


def _json_default(v: Any) -> Any:
    if hasattr(v, "tolist"):
        return v.tolist()
    return str(v)


# --- plots -----------------------------------------------------------------------------------------


def moving_average(values: Sequence[float], window: int) -> list[float]:
    """Mean of the last ``window`` finite values at each index (fewer at the start), length len(values)."""
    out: list[float] = []
    buf: list[float] = []
    for v in values:
        if math.isfinite(v):
            buf.append(v)
            if len(buf) > window:
                buf.pop(0)
        out.append(sum(buf) / len(buf) if buf else math.nan)
    return out


def _finish_plot(fig: Any, ax: Any, path: Path, x_label: str, y_label: str, title: str) -> Path:
    """Labels, grid, legend; save the figure to ``path`` and close it."""
    import matplotlib.pyplot as plt

    ax.set_xlabel(x_label)
    ax.set_ylabel(y_label)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_curves(curves: Iterable[tuple[str, Sequence[float], Sequence[float]]], path: Path, *,
                x_label: str = "env steps", y_label: str = "reward", title: str = "learning curve",
                window: int = 10) -> Path:
    """One PNG with each (label, steps, rewards) curve: raw points faint, a moving average solid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=110)
    for k, (label, steps, rewards) in enumerate(curves):
        color = f"C{k % 10}"
        ax.plot(steps, rewards, ".", color=color, alpha=0.25, markersize=3)
        ax.plot(steps, moving_average(rewards, window), "-", color=color,
                label=label if window <= 1 else f"{label} (mean of {window})")
    return _finish_plot(fig, ax, path, x_label, y_label, title)


@dataclass(frozen=True)
class SeedBand:
    """One algorithm's learning curve over several seeds: the mean and the min-max band per step bin."""

    label: str
    steps: list[float]
    mean: list[float]
    low: list[float]
    high: list[float]
    seeds: int


def plot_bands(bands: Iterable[SeedBand], path: Path, *, x_label: str = "env steps", y_label: str = "reward",
               title: str = "learning curves") -> Path:
    """One PNG with each band's mean (solid) and its min-max across seeds (shaded), as the paper's Fig. 5."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=110)
    for k, band in enumerate(bands):
        color = f"C{k % 10}"
        ax.fill_between(band.steps, band.low, band.high, color=color, alpha=0.2, linewidth=0)
        ax.plot(band.steps, band.mean, "-", color=color, label=f"{band.label} (mean of {band.seeds} seeds, min-max)")
    return _finish_plot(fig, ax, path, x_label, y_label, title)
