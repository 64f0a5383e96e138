"""``python -m experiments.reproduce``: every algorithm x seed trained, skipped when done, resumed when not;
Figure 5 over seeds; Table 2 from each algorithm's best seed. Tiny budgets on the real per-cycle env."""

from __future__ import annotations

import json
from pathlib import Path

from experiments.reproduce import main, run_dir, run_state
from experiments.run_folder import RunFolder

TINY = ["env.settings.max_episode_steps=20", "env.settings.settle_s=0.2", "train.checkpoint_every=0", "env.robots=2",
        "algo.parallel_ddpg.learning_starts=20", "algo.parallel_ddpg.batch_size=8",
        "algo.parallel_ddpg.hidden_sizes=[16, 16]", "algo.ppo.n_steps=20", "algo.ppo.minibatch_size=20",
        "algo.ppo.update_epochs=2", "algo.ppo.hidden_sizes=[16, 16]"]


def _train(out: Path, budget: int) -> int:
    sets = [a for s in [*TINY, f"train.budget={budget}"] for a in ("--set", s)]
    return main(["train", "--out", str(out), "--algorithms", "parallel_ddpg", "ppo", "--seeds", "0", "1", *sets])


def test_train_resumes_skips_and_the_figure_and_table_follow(tmp_path: Path, capsys) -> None:
    out = tmp_path / "repro"
    assert _train(out, 40) == 0
    first = (run_dir(out, "ppo", 1) / "metrics.csv").read_text().splitlines()
    assert run_state(RunFolder(run_dir(out, "ppo", 1)), 80) == "partial"
    assert _train(out, 80) == 0  # the same command, a larger budget: every run resumed to it
    status = json.loads((out / "status.json").read_text())["runs"]
    assert sorted(status) == ["parallel_ddpg/seed0", "parallel_ddpg/seed1", "ppo/seed0", "ppo/seed1"]
    assert all(r["step"] >= 80 for r in status.values())
    resumed = (run_dir(out, "ppo", 1) / "metrics.csv").read_text().splitlines()
    assert len(resumed) > len(first) and resumed[:len(first)] == first  # resuming kept the first part
    before = (run_dir(out, "ppo", 0) / "metrics.csv").read_text()
    assert _train(out, 80) == 0  # done: nothing retrained
    assert (run_dir(out, "ppo", 0) / "metrics.csv").read_text() == before
    capsys.readouterr()

    assert main(["figure5", "--out", str(out), "--algorithms", "parallel_ddpg", "ppo"]) == 0
    ranking = capsys.readouterr().out
    assert "parallel_ddpg" in ranking and "ppo" in ranking and "std" in ranking
    assert (out / "figure5" / "learning_curves.png").read_bytes()[:4] == b"\x89PNG"
    seeds = json.loads((out / "figure5" / "seeds.json").read_text())["algorithms"]
    assert {s["algorithm"]: s["seeds"] for s in seeds} == {"parallel_ddpg": [0, 1], "ppo": [0, 1]}

    assert main(["table2", "--out", str(out), "--algorithms", "ppo", "--trials", "1", "--distance", "0.3"]) == 0
    rows = json.loads((out / "table2.json").read_text())["rows"]
    assert len(rows) == 2 and "ppo" in rows[0]["label"] and "zero offsets" in rows[1]["label"]
    assert all(r["trials"] == 1 for r in rows)


def test_a_broken_override_stops_before_any_run(tmp_path: Path) -> None:
    code = main(["train", "--out", str(tmp_path / "r"), "--algorithms", "ppo", "--set", "algo.ppo.no_such_key=1"])
    assert code == 2 and not (tmp_path / "r" / "ppo").exists()
