"""``python -m experiments.reproduce winners``: each algorithm's best seed copied, without its checkpoint, into
``DEST/<algorithm>`` with ``winner.json``; ``experiments.evaluate`` loads such a folder's ``best.pt`` alone.
Fake run folders (no training, no server)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest
import torch

from experiments.evaluate import evaluate_run, policy_to_evaluate
from experiments.reproduce import WINNER_FILES, git_commit, main
from experiments.run_folder import RunFolder, RunFolderError

POLICY_CONFIG = 'algorithm = "{algo}"\n[env]\nid = "gaitforge/WalkControl-v0"\n[train]\nbudget = 600\nseed = {seed}\n'
REPO = Path(__file__).resolve().parents[2]
PARAMS_CONFIG = 'algorithm = "cmaes"\n[env]\nid = "gaitforge/GaitParams-v0"\n[train]\nbudget = 10\nseed = {seed}\n'


def _fake_run(path: Path, config: str, *, rewards: list[float] | None = None, score: float = 0.0,
              params: bool = False) -> Path:
    """A finished run folder as experiments.train leaves it: config, metrics, checkpoint, best result."""
    path.mkdir(parents=True)
    (path / "config.toml").write_text(config)
    (path / "checkpoint.pt").write_bytes(b"big state" * 100)
    (path / "checkpoint.json").write_text(json.dumps({"step": 600, "episodes": 3, "saved_utc": "2026-12-18T13:00:00Z"}))
    torch.save({"policy": {"w": torch.full((2, 2), score)}, "score": score}, path / "best.pt")
    (path / "best.json").write_text(json.dumps({"score": score, "step": 300}))
    (path / "default_params.toml").write_text("# default walk\n")
    (path / "learning_curve.png").write_bytes(b"\x89PNG")
    (path / "eval").mkdir()
    (path / "eval" / "table.json").write_text("{}")
    lines = ["step,episodes,reward,time_s,wall_s"]
    lines += [f"{300 * (k + 1)},{k + 1},{r},{k},{k}" for k, r in enumerate(rewards or [score])]
    (path / "metrics.csv").write_text("\n".join(lines) + "\n")
    if params:
        (path / "best_params.toml").write_text(f"# best set, score {score}\n")
    return path


def test_winners_copies_the_best_seed_without_its_checkpoint(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out, dest = tmp_path / "repro", tmp_path / "results"
    # ppo: seed 1 ends higher (final reward over the last 3000 steps), though seed 0 has the better best episode.
    _fake_run(out / "ppo" / "seed0", POLICY_CONFIG.format(algo="ppo", seed=0), rewards=[400.0, 100.0], score=500.0)
    _fake_run(out / "ppo" / "seed1", POLICY_CONFIG.format(algo="ppo", seed=1), rewards=[200.0, 400.0], score=310.0)
    _fake_run(out / "cmaes" / "seed0", PARAMS_CONFIG.format(seed=0), score=14.0, params=True)
    _fake_run(out / "cmaes" / "seed1", PARAMS_CONFIG.format(seed=1), score=15.5, params=True)
    unfinished = _fake_run(out / "cmaes" / "seed2", PARAMS_CONFIG.format(seed=2), score=99.0, params=True)
    (unfinished / "checkpoint.pt").unlink()  # no checkpoint: not a finished run, never a winner

    assert main(["winners", "--out", str(out), "--dest", str(dest), "--algorithms", "ppo", "cmaes", "ddpg"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in dest.iterdir()) == ["cmaes", "ppo"]  # ddpg has no run: left out

    ppo = json.loads((dest / "ppo" / "winner.json").read_text())
    assert printed["ppo"] == ppo
    assert ppo["source"] == str(out / "ppo" / "seed1") and ppo["seed"] == 1 and ppo["score"] == pytest.approx(300.0)
    assert ppo["best_score"] == 310.0 and ppo["trained_step"] == 600 and ppo["env"] == "gaitforge/WalkControl-v0"
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True).stdout
    assert ppo["code_commit"] == head.strip() and ppo["copied_utc"].endswith("Z")
    assert ppo["trained_utc"] == "2026-12-18T13:00:00Z"
    assert ppo["code_commit_when_trained"] == git_commit(before_utc="2026-12-18T13:00:00Z")
    assert sorted(p.name for p in (dest / "ppo").iterdir()) == sorted(
        ["config.toml", "best.pt", "best.json", "default_params.toml", "metrics.csv", "winner.json"])
    for name in ppo["files"]:
        assert (dest / "ppo" / name).read_bytes() == (out / "ppo" / "seed1" / name).read_bytes()

    cmaes = json.loads((dest / "cmaes" / "winner.json").read_text())
    assert cmaes["seed"] == 1 and cmaes["score"] == 15.5 and "best score" in cmaes["selected_by"]
    assert sorted(cmaes["files"]) == sorted(WINNER_FILES)  # best_params.toml too
    assert not any((dest / a / "checkpoint.pt").exists() for a in ("ppo", "cmaes"))

    # A later winner replaces the folder whole: no file or eval/ of the earlier one stays.
    (dest / "cmaes" / "eval").mkdir()
    (out / "cmaes" / "seed0" / "best_params.toml").unlink()
    (out / "cmaes" / "seed0" / "best.json").write_text(json.dumps({"score": 16.0, "step": 5}))
    assert main(["winners", "--out", str(out), "--dest", str(dest), "--algorithms", "cmaes"]) == 0
    assert json.loads((dest / "cmaes" / "winner.json").read_text())["seed"] == 0
    assert not (dest / "cmaes" / "best_params.toml").exists() and not (dest / "cmaes" / "eval").exists()

    # A folder that is not a winner's is never replaced.
    (dest / "cmaes" / "notes.txt").write_text("mine")
    assert main(["winners", "--out", str(out), "--dest", str(dest), "--algorithms", "cmaes"]) == 2
    assert "not a winner folder (notes.txt)" in capsys.readouterr().err
    assert (dest / "cmaes" / "notes.txt").exists()


def test_evaluate_loads_best_pt_alone_and_refuses_a_folder_without_a_policy(tmp_path: Path) -> None:
    run = _fake_run(tmp_path / "winner", POLICY_CONFIG.format(algo="ddpg", seed=0), score=2.0)
    (run / "checkpoint.pt").unlink()
    (run / "checkpoint.json").unlink()
    policy = policy_to_evaluate(RunFolder(run), "best")
    assert policy is not None and torch.equal(policy["w"], torch.full((2, 2), 2.0))
    with pytest.raises(RunFolderError, match="no last checkpoint .*--policy best"):
        policy_to_evaluate(RunFolder(run), "last")

    (run / "best.pt").unlink()  # nothing left to evaluate: refused before any server starts, no eval/ made
    shutil.rmtree(run / "eval")
    for which in ("best", "last"):
        with pytest.raises(RunFolderError, match="no best episode's policy|no last checkpoint"):
            evaluate_run(run, distance_m=1.0, trials=1, which=which)
    with pytest.raises(RunFolderError, match=r"nothing to evaluate: no best episode's policy \(best.pt\) and no "
                                             r"checkpoint \(checkpoint.pt \+ checkpoint.json\)"):
        policy_to_evaluate(RunFolder(run), "best")
    assert not (run / "eval").exists()
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(RunFolderError, match="not a run folder"):
        evaluate_run(empty, distance_m=1.0, trials=1)
