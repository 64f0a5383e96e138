"""``experiments.evaluate`` and ``experiments.compare``: Table 2 rows, traces and their math, CLIs."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from experiments.compare import SeedSummary, binned_means, compare, final_reward, format_ranking, seed_band
from experiments.config import load_config
from experiments.evaluate import (
    Table2Row,
    com_sway_m,
    format_table2,
    make_sample,
    row_from_summary,
)
from experiments.run_folder import RunFolder, moving_average
from experiments.train import train

REPO = Path(__file__).resolve().parents[2]
TESTS = Path(__file__).resolve().parents[1]
FACING_X = np.array([0.0, 0.0, -math.sqrt(0.5), math.sqrt(0.5)])  # model yaw -90 deg: the robot faces +x


def test_zmp_is_the_force_weighted_centre_of_pressure_in_the_field_frame() -> None:
    lf, rf = np.array([1.0, 0.05, 0.02]), np.array([1.0, -0.05, 0.02])
    # Foot frame x right / y forward; facing +x, foot +y (forward) is field +x, foot +x (right) is field -y.
    feet = {"lf": (np.array([0.0, 0.02, -0.01]), np.array([0.0, 0.0, 30.0])),
            "rf": (np.array([0.01, 0.0, -0.01]), np.array([0.0, 0.0, 10.0]))}
    s = make_sample(0.5, {"rlj3": 12.0, "llj3": -3.0}, [1.0, 0.0, 0.3], lf, rf, FACING_X, feet)
    assert s is not None
    left_point = np.array([1.02, 0.05])
    right_point = np.array([1.0, -0.06])
    assert np.allclose(s.zmp_m, (30 * left_point + 10 * right_point) / 40, atol=1e-9)
    assert s.heading_deg == pytest.approx(0.0, abs=1e-9)
    assert (s.hip_pitch_r_deg, s.hip_pitch_l_deg) == (12.0, -3.0)
    assert (s.left_force_n, s.right_force_n) == (30.0, 10.0)
    # No contact: no ZMP; no ground truth: no sample.
    airborne = make_sample(0.5, {}, [1.0, 0.0, 0.3], lf, rf, FACING_X, {})
    assert airborne is not None and np.isnan(airborne.zmp_m).all()
    assert make_sample(0.5, {}, None, lf, rf, FACING_X, feet) is None


def test_com_sway_is_com_minus_feet_midpoint_in_the_heading_frame() -> None:
    lf, rf = np.array([0.0, 0.1, 0.0]), np.array([0.2, -0.1, 0.0])
    s = make_sample(0.0, {}, [0.13, 0.04, 0.3], lf, rf, FACING_X, {})
    lateral, forward = com_sway_m([s])
    assert lateral[0] == pytest.approx(0.04) and forward[0] == pytest.approx(0.03)


def test_table2_text_and_binning() -> None:
    row = row_from_summary("cmaes (best)", 15.0, {"trials": 3, "reached": 2, "falls": 1,
                                                  "time_s": {"avg": 20.0, "max": 21.0, "min": 19.0},
                                                  "speed_mps": {"avg": 0.75, "max": 0.79, "min": 0.71}})
    empty = Table2Row("default", 15.0, 2, 0, 2, {"avg": None, "max": None, "min": None},
                      {"avg": None, "max": None, "min": None})
    text = format_table2([row, empty])
    assert "cmaes (best)" in text and "20.00" in text and "0.790" in text and "1/3" in text and "2/2" in text
    assert binned_means([100, 250, 301, 900], [1.0, 3.0, 5.0, 7.0], 300) == ([300.0, 600.0, 900.0], [2.0, 5.0, 7.0])
    assert moving_average([1.0, math.nan, 3.0, 5.0], 2) == [1.0, 1.0, 2.0, 4.0]


def test_evaluate_a_parameter_set_run_with_baseline(tmp_path: Path) -> None:
    from helpers_train import make_params_run

    run = make_params_run(tmp_path / "run")
    out = tmp_path / "table.json"
    proc = subprocess.run([sys.executable, "-m", "experiments.evaluate", str(run), "--distance", "1", "--trials", "1",
                           "--baseline", "--json", str(out)], cwd=REPO, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "cmaes (best)" in proc.stdout and "default params" in proc.stdout
    rows = json.loads(out.read_text())["rows"]
    assert [r["trials"] for r in rows] == [1, 1]
    # Same parameters, same seeded trials: the two rows agree.
    assert rows[0]["time_s"] == rows[1]["time_s"] and rows[0]["reached"] + rows[0]["falls"] <= 1
    for name in ("hip_angle.png", "com_sway.png", "zmp.png"):
        assert (run / "eval" / name).read_bytes()[:4] == b"\x89PNG"
    trace = (run / "eval" / "trace_cmaes_best.csv").read_text().splitlines()
    assert trace[0].startswith("time_s,hip_pitch_r_deg") and len(trace) > 100


def test_evaluate_rejects_what_is_not_a_run(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "experiments.evaluate", str(tmp_path)], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "not a run folder" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "experiments.evaluate", str(tmp_path), "--trials", "0"], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2


def test_compare_plots_several_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(TESTS))
    config = tmp_path / "toy.toml"
    config.write_text('algorithm = "helpers_train:HillClimb"\n[env]\nid = "Pendulum-v1"\n'
                      "[train]\nbudget = 300\nprogress = false\n")
    runs = [train(load_config(config, [f"train.seed={s}"]), tmp_path / f"r{s}", progress=False).run_dir
            for s in (1, 2)]
    plot, rows, _ = compare(runs, tmp_path / "cmp", bin_steps=100)
    assert plot.read_bytes()[:4] == b"\x89PNG" and rows == []
    assert json.loads((tmp_path / "cmp" / "table.json").read_text())["runs"] == [str(r) for r in runs]

    # The two runs as seeds of one experiment: a band, and the final reward of each seed.
    plot, _, (summary,) = compare(runs, tmp_path / "seeds", bin_steps=100, by_seed=True, final_steps=100)
    assert plot.read_bytes()[:4] == b"\x89PNG" and summary.seeds == [1, 2] and len(summary.final_rewards) == 2
    for run, final in zip(runs, summary.final_rewards):
        steps, means = binned_means(*zip(*[(m["step"], m["reward"]) for m in RunFolder(run).read_metrics()]), 100)
        assert final == pytest.approx(means[-1])  # the last bin: the last 100 steps
    saved = json.loads((tmp_path / "seeds" / "seeds.json").read_text())["algorithms"]
    assert saved[0]["mean"] == pytest.approx(sum(summary.final_rewards) / 2)


def test_seed_band_is_the_mean_and_range_on_the_common_bins() -> None:
    band = seed_band("a", [([300.0, 600.0, 900.0], [1.0, 2.0, 5.0]), ([300.0, 600.0], [3.0, -2.0])])
    assert band.steps == [300.0, 600.0] and band.mean == [2.0, 0.0]
    assert band.low == [1.0, -2.0] and band.high == [3.0, 2.0] and band.seeds == 2
    assert final_reward([300.0, 600.0, 900.0], [1.0, 2.0, 5.0], 600) == pytest.approx(3.5)
    ranking = format_ranking([SeedSummary("ppo", [0, 1], [1.0, 3.0]), SeedSummary("ddpg", [0, 1], [5.0, 7.0])], 600)
    assert ranking.index("ddpg") < ranking.index("ppo") and "2.000" in ranking and "1.414" in ranking
