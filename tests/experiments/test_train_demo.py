"""``scripts/demo.py`` (``make demo``) end to end with a tiny budget, and its cleanup on Ctrl-C.

The real demo budget takes ~10 minutes; here CMA-ES gets 4 one-second walks and the straight-walk
test one 1 m trial per row, which still runs every stage: servers + workers, training, run
folder, best-vs-default Table 2, plots. The Ctrl-C test sends SIGINT to the demo's whole process
group (what a terminal does) and checks that no process of that group survives.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
TINY = ["--budget", "4", "--trials", "1", "--distance", "1", "--set", "algo.cmaes.popsize=4",
        "--set", "env.settings.walk_time_s=1.0", "--set", "env.settings.settle_s=0.2"]


def _session_members(sid: int) -> list[int]:
    members = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":  # field 6 of stat: session id
                members.append(int(entry.name))
    return members


def test_demo_trains_evaluates_and_prints_table2(tmp_path: Path) -> None:
    run = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "scripts/demo.py", *TINY, "--out", str(run), "--viewer-port", "0"],
                          cwd=REPO, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # The browser viewer's URL is printed, and the viewer watched the run's servers.
    assert re.search(r"watch the robots in a browser: http://127\.0\.0\.1:\d+/", proc.stderr), proc.stderr[-3000:]
    assert "viewer.web INFO connected to the monitor port" in (run / "train.log").read_text()
    out = proc.stdout
    assert "Table 2" in out and "cmaes (best)" in out and "default params" in out
    for name in ("config.toml", "metrics.csv", "checkpoint.pt", "best_params.toml", "learning_curve.png",
                 "eval/table.json", "eval/hip_angle.png", "eval/com_sway.png", "eval/zmp.png"):
        assert (run / name).is_file(), name


def test_demo_ctrl_c_stops_every_process(tmp_path: Path) -> None:
    run = tmp_path / "demo"
    proc = subprocess.Popen([sys.executable, "scripts/demo.py", "--budget", "400", "--set", "algo.cmaes.popsize=4",
                             "--set", "env.settings.walk_time_s=2.0", "--out", str(run)],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (run / "metrics.csv").is_file():
            time.sleep(0.2)
        assert (run / "metrics.csv").is_file(), "the demo never started training"
        assert len(_session_members(proc.pid)) >= 5  # demo + 2 servers + 2 workers
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=90)
        assert proc.returncode == 130, err[-3000:]
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and _session_members(proc.pid):
            time.sleep(0.2)
        assert _session_members(proc.pid) == [], "processes of the demo survived Ctrl-C"
        assert (run / "config.toml").is_file()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        for pid in _session_members(proc.pid):
            os.kill(pid, signal.SIGKILL)
