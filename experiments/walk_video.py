"""``python -m experiments.evaluate RUN --video FILE``: straight walks recorded as game logs and rendered side by side.

Each entry (label, walk parameter file) gets one straight walk of
``agent_client.walk_test`` (beam, settle, walk ``distance_m`` along +x with the
heading hold) on its own local server started with ``--game-log``, so the log
holds exactly that walk; :func:`viewer.video.render_video` then draws the logs
as panels of one video. The logs stay next to the video (``<video stem>-<k>.log.gz``)
for RoboViz's log mode or ``viewer``.

Gait-parameter runs only: a policy run's walk happens inside its gym env, whose
server this module does not start.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from agent_client.local_server import LocalServer
from agent_client.walk_test import TrialResult, WalkTestConfig, run_walk_test
from experiments.run_folder import RunFolder
from viewer.video import DEFAULT_FPS, DEFAULT_SIZE, WRITERS, VideoError, VideoStats, render_video

log = logging.getLogger("experiments.walk_video")


@dataclass
class RecordedWalk:
    """One walk of a video: its label, the game log it wrote and the walk test's result."""

    label: str
    log_path: Path
    result: TrialResult


def check_video_path(path: str | Path) -> Path:
    """``path`` as a Path if its suffix is one :func:`render_video` writes; raises VideoError otherwise."""
    p = Path(path)
    if p.suffix.lower() not in WRITERS:
        raise VideoError(f"{p}: a video file must end in {' or '.join(WRITERS)}")
    return p


def record_walk(params_path: str | None, log_path: Path, *, distance_m: float, seed: int, robot_type: int = 0,
                timeout_s: float = 180.0) -> TrialResult:
    """One straight walk with a parameter file (None: engine default) on a fresh server logging to ``log_path``.

    The server is the walk test's own (sync, no real time, ground truth, seeded beam noise);
    it is stopped (which closes the log) before this returns, also on errors.
    """
    log_path.parent.mkdir(parents=True, exist_ok=True)
    log_path.unlink(missing_ok=True)
    extra = ["--ground-truth", "--beam-noise", "--game-log", str(log_path)]
    with LocalServer(sync=True, real_time=False, seed=seed, extra_args=extra) as srv:
        cfg = WalkTestConfig(robot_type=robot_type, distance_m=distance_m, trials=1, params_path=params_path,
                             host=srv.host, port=srv.agent_port, seed=seed, timeout_s=timeout_s)
        trials, _summary = run_walk_test(cfg)
    return trials[0]


def record_walk_video(entries: Sequence[tuple[str, str | None]], out: str | Path, *, distance_m: float, seed: int,
                      robot_type: int = 0, timeout_s: float = 180.0, fps: float = DEFAULT_FPS,
                      size: tuple[int, int] = DEFAULT_SIZE,
                      progress: Callable[[int, int], None] | None = None) -> tuple[list[RecordedWalk], VideoStats]:
    """Record one walk per ``(label, params_path)`` and render them side by side into ``out`` (.mp4 or .gif)."""
    out_path = check_video_path(out)
    walks = []
    for k, (label, params) in enumerate(entries):
        log_path = out_path.with_name(f"{out_path.stem}-{k + 1}-{_slug(label)}.log.gz")
        log.info("video: recording %s (%s) to %s", label, params or "engine default", log_path)
        result = record_walk(params, log_path, distance_m=distance_m, seed=seed, robot_type=robot_type,
                             timeout_s=timeout_s)
        walks.append(RecordedWalk(label, log_path, result))
    stats = render_video([w.log_path for w in walks], out_path, labels=[w.label for w in walks], fps=fps, size=size,
                         progress=progress)
    return walks, stats


def run_walk_entries(run: RunFolder) -> list[tuple[str, str | None]]:
    """``[("best (<run name>)", best_params.toml), ("default", the default the search started from)]``.

    The default is ``RUN/default_params.toml`` (kept by the trainer), else the engine's own (None).
    Raises VideoError for a run without ``best_params.toml`` (a policy run).
    """
    if not run.best_params_path.is_file():
        raise VideoError(f"{run.path}: --video covers gait-parameter runs (RUN/best_params.toml); "
                         "this run has none (a policy run?)")
    default = str(run.default_params_path) if run.default_params_path.is_file() else None
    return [(f"best ({run.path.name})", str(run.best_params_path)), ("default", default)]


def video_of_run(run_path: str | Path, out: str | Path, *, distance_m: float, seed: int,
                 timeout_s: float | None = None, fps: float = DEFAULT_FPS, size: tuple[int, int] = DEFAULT_SIZE,
                 progress: Callable[[int, int], None] | None = None) -> tuple[list[RecordedWalk], VideoStats]:
    """The best and the default walk of a gait-parameter run, side by side in one video (see the module doc)."""
    run = RunFolder(run_path).require()
    entries = run_walk_entries(run)
    robot_type = int(run.read_config_doc().get("env", {}).get("settings", {}).get("robot_type", 0))
    return record_walk_video(entries, out, distance_m=distance_m, seed=seed, robot_type=robot_type,
                             timeout_s=timeout_s if timeout_s is not None else max(60.0, 12.0 * distance_m),
                             fps=fps, size=size, progress=progress)


def _slug(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", label).strip("_")[:40] or "walk"
