"""viewer.video: a real game log (a short walk on a real server) rendered to MP4 and GIF and read back."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiments.walk_video import check_video_path, record_walk
from viewer.video import (
    Camera,
    PanelRenderer,
    VideoError,
    parse_size,
    read_log,
    read_video_frames,
    render_video,
    walked_distance_m,
)

REPO = Path(__file__).resolve().parents[2]


def robot_mask(image: np.ndarray) -> np.ndarray:
    """Pixels of a left-team (blue) robot: saturated blue, unlike the paler sky and the green field."""
    r, g, b = (image[..., k].astype(int) for k in range(3))
    return (b > 120) & (b - g > 90) & (r < 90)


@pytest.fixture(scope="module")
def walk_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real game log: the walk test's robot (engine default) beamed, settling 1 s, walking 1 m."""
    path = tmp_path_factory.mktemp("video") / "walk.log.gz"
    result = record_walk(None, path, distance_m=1.0, seed=0)
    assert result.reached, result
    return path


def test_log_reads_into_frames_with_the_walked_distance(walk_log: Path) -> None:
    track = read_log(walk_log, fps=25)
    frames = list(track.frames())
    assert len(frames) == track.n_frames == len(track.cameras) > 50  # >= 1 s settle + > 1 s walk at 25 Hz
    assert track.field.length_m == 30.0 and track.field.goal_width_m == 2.1  # from the log's header
    assert frames[-1].torso_m is not None  # the empty frames after the robot left are dropped
    assert frames[-1].parts and frames[-1].time_s == pytest.approx(frames[-2].time_s + 0.04)
    # The robot is beamed to (-14, -3) and walks 1 m along +x; the walked distance restarts at the beam.
    assert frames[-1].torso_m[0] == pytest.approx(-13.0, abs=0.3)
    assert 0.95 < track.walked_m[-1] < 1.4
    assert track.walked_m[track.n_frames // 4] < 0.2  # still settling
    half = read_log(walk_log, fps=12.5)
    assert abs(half.n_frames - track.n_frames / 2) <= 2
    assert abs(len(list(half.frames())) - track.n_frames / 2) <= 2


def test_walked_distance_restarts_where_the_robot_is_placed() -> None:
    torso = np.array([[0, 0, 0.3], [0.1, 0, 0.3], [5.0, 5.0, 0.3], [5.0, 5.3, 0.3], [np.nan] * 3, [1.0, 1.0, 0.3]])
    assert walked_distance_m(torso) == pytest.approx([0.0, 0.1, 0.0, 0.3, 0.0, 0.0])


def test_renderer_draws_the_robot_where_the_log_puts_it(walk_log: Path) -> None:
    """A fixed side camera: the robot's blue pixels sit at its projected torso and move with it along +x."""
    track = read_log(walk_log, fps=25)
    frames = list(track.frames())
    a = next(k for k, f in enumerate(frames) if f.torso_m is not None and track.walked_m[k] < 0.05
             and f.time_s > 0.5)
    b = len(frames) - 1
    mid = 0.5 * (frames[a].torso_m + frames[b].torso_m)
    cam = Camera(np.array([mid[0], mid[1] - 3.0, 0.6]), np.array([mid[0], mid[1], 0.3]))
    width, height = 320, 240
    renderer = PanelRenderer(width, height, track.field)
    try:
        cols = []
        for k in (a, b):
            image = renderer.render(frames[k], cam)
            assert image.shape == (height, width, 3) and image.dtype == np.uint8
            mask = robot_mask(image)
            assert mask.sum() > 150, f"frame {k}: no robot drawn"
            expected = cam.project(frames[k].torso_m, width, height)[0][0]
            cols.append(np.nonzero(mask)[1].mean())
            assert abs(cols[-1] - expected[0]) < 12, (cols[-1], expected)
    finally:
        renderer.close()
    # ~1 m along +x at 3 m with a 40 deg view: about 100 px to the right.
    assert cols[1] - cols[0] > 60


def test_mp4_and_gif_play_back(walk_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "walk.mp4"
    stats = render_video([walk_log, walk_log], out, labels=["A", "B"], fps=25, size=(320, 180))
    assert stats.frames > 50 and stats.size == (320, 180) and stats.bytes == out.stat().st_size > 10_000
    frames = list(read_video_frames(out))
    assert len(frames) == stats.frames
    assert all(f.shape == (180, 320, 3) for f in frames)
    first, last = frames[5], frames[-1]
    assert np.abs(first.astype(int) - last).mean() > 5  # the camera followed the robot: the ground moved
    for frame in (first, last):  # one robot in each panel
        assert robot_mask(frame[:, :160]).sum() > 40 and robot_mask(frame[:, 160:]).sum() > 40
    assert (robot_mask(first) != robot_mask(last)).sum() > 40  # its pose changed (the camera keeps it centred)

    gif = tmp_path / "walk.gif"
    stats = render_video([walk_log], gif, fps=12.5, size=(160, 120))
    from PIL import Image

    with Image.open(gif) as im:
        assert im.size == (160, 120) and im.format == "GIF"
        # Pillow merges identical consecutive frames into one (their delays added): count the time.
        total_ms = 0
        for k in range(im.n_frames):
            im.seek(k)
            total_ms += im.info["duration"]
        assert im.n_frames > 0.8 * stats.frames
    assert total_ms == pytest.approx(stats.frames * 80, abs=40)


def test_bad_input_is_a_clear_error(walk_log: Path, tmp_path: Path) -> None:
    junk = tmp_path / "junk.log"
    junk.write_text("this is not a monitor message\n")
    with pytest.raises(VideoError, match="line 1"):
        render_video([junk], tmp_path / "x.mp4")
    assert not (tmp_path / "x.mp4").exists()
    with pytest.raises(VideoError, match="no such game log"):
        render_video([tmp_path / "missing.log"], tmp_path / "x.mp4")
    with pytest.raises(VideoError, match=r"\.mp4 or \.gif"):
        render_video([walk_log], tmp_path / "x.avi")
    with pytest.raises(VideoError, match="labels"):
        render_video([walk_log], tmp_path / "x.mp4", labels=["a", "b"])
    for text in ("960", "961x540", "10x10", "axb"):
        with pytest.raises(VideoError):
            parse_size(text)
    assert parse_size("640x360") == (640, 360)
    proc = subprocess.run([sys.executable, "-m", "viewer.video", str(junk), "--out", str(tmp_path / "y.mp4")],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "error:" in proc.stderr and "line 1" in proc.stderr


def test_evaluate_video_records_best_and_default_side_by_side(tmp_path: Path) -> None:
    from helpers_train import make_params_run

    run = make_params_run(tmp_path / "myrun")
    out = tmp_path / "walks.mp4"
    proc = subprocess.run([sys.executable, "-m", "experiments.evaluate", str(run), "--distance", "0.5", "--trials", "1",
                           "--no-traces", "--video", str(out)], cwd=REPO, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    logs = sorted(tmp_path.glob("walks-*.log.gz"))
    assert [p.name for p in logs] == ["walks-1-best_myrun.log.gz", "walks-2-default.log.gz"]
    frames = list(read_video_frames(out))
    assert len(frames) > 25 and frames[0].shape == (540, 960, 3)
    last = frames[-1]
    assert robot_mask(last[:, :480]).sum() > 200 and robot_mask(last[:, 480:]).sum() > 200
    assert f"wrote {out}" in proc.stderr


def test_evaluate_video_refuses_a_policy_run_before_evaluating(tmp_path: Path) -> None:
    run = tmp_path / "policy"
    run.mkdir()
    (run / "config.toml").write_text('algorithm = "ppo"\n[env]\nid = "gaitforge/WalkControl-v0"\n')
    proc = subprocess.run([sys.executable, "-m", "experiments.evaluate", str(run), "--video", str(tmp_path / "v.mp4")],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "gait-parameter runs" in proc.stderr
    with pytest.raises(VideoError, match=r"\.mp4 or \.gif"):
        check_video_path(tmp_path / "v.avi")
