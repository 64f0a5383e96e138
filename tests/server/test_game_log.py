"""Game logs (``--game-log``, server/game_log.py): a real server writes the monitor stream to a file.

Checked the way a log player (RoboViz's log mode) reads it: one monitor message per line, the
first a full state, then partial updates at 25 Hz of simulated time, each line a valid
S-expression that applies to the scene built so far (tests/helpers_monitor.py, independent of
the server's encoder). Cuts (``gfLogCut``, ``--game-log-per-episode``) start a new file with a
full state; bad paths and write errors are clear and never take the server down.
"""

from __future__ import annotations

import bz2
import signal
import zlib
from pathlib import Path

import numpy as np
import pytest
from helpers_monitor import MonitorClient, MonitorModel

from server.game_log import FLUSH_LINES, GameLog, check_label, split_name
from server.scene_encoder import MONITOR_INTERVAL_CYCLES, MonitorGameState, MonitorSnapshot
from simwire.sexp import parse_sexp

SERVER_ARGS = ("--sync", "--no-real-time", "--no-beam-noise")
CYCLE_S = 0.02


def _read_lines(path: Path, closed: bool = True) -> list[str]:
    """The lines of a log file. ``.gz``: decoded as one member, the way RoboViz 1.7 reads it (commons-compress
    decodes only the first member); ``closed=False`` accepts a file whose end is missing (a killed server)."""
    data = path.read_bytes()
    if path.name.endswith(".gz"):
        z = zlib.decompressobj(wbits=31)
        text = z.decompress(data)
        if closed:
            assert z.eof and z.unused_data == b"", "a closed .gz log is exactly one complete gzip member"
        data = text
    elif path.name.endswith(".bz2"):
        d = bz2.BZ2Decompressor()
        data = d.decompress(data)
        assert d.eof and d.unused_data == b"", "a .bz2 log is exactly one complete bzip2 stream"
    lines = data.decode("ascii").split("\n")
    if lines[-1] == "":
        lines.pop()
    elif not closed:
        lines.pop()  # cut mid-line by the kill
    return lines


def _kind(line: str) -> str:
    """``"RSG"`` (full state) or ``"RDS"`` (partial) of one log line."""
    exprs = parse_sexp(line)
    assert len(exprs) == 3, f"a line is (header)(RSG|RDS 0 1)(nodes): {line[:120]}"
    assert exprs[1][1:] == ["0", "1"], exprs[1]
    return exprs[1][0]


def _replay(lines: list[str]) -> MonitorModel:
    model = MonitorModel()
    for line in lines:
        model.feed(line)
    return model


def _torso_x_track(lines: list[str]) -> list[float]:
    """The first robot's torso x per line (m), replayed through the independent test monitor model."""
    model = MonitorModel()
    xs = []
    for line in lines:
        model.feed(line)
        if model.meshes("naobody0.obj"):
            xs.append(float(model.body_position("naobody0.obj")[0]))
    return xs


def _run_cycles(agent, n: int) -> float:
    """``n`` synced cycles; returns the perception time of the last one, s."""
    p = None
    for _ in range(n):
        p = agent.exchange("(syn)")
    assert p is not None
    return p.time_s


# ----------------------------------------------------------------------------- a real server


def test_game_log_of_a_robot(server_factory, tmp_path: Path) -> None:
    log_path = tmp_path / "game.log"
    sp = server_factory(*SERVER_ARGS, "--game-log", str(log_path))
    agent = sp.agent()
    agent.handshake(0, team="Logger", unum=1, beam=(-3.0, 0.0, 0.0))
    t_start = _run_cycles(agent, 1)
    with MonitorClient(sp.host, sp.monitor_port) as mon:
        # The torso jumps 5 m in x; the game clock runs from now on (not before the kick-off).
        mon.command("(agent (unum 1) (team Left) (move 2 1 0.385 -90))(playMode PlayOn)")
    t_end = _run_cycles(agent, 150)
    agent.close()
    assert sp.stop(signal.SIGTERM) == 0
    lines = _read_lines(log_path)

    kinds = [_kind(line) for line in lines]
    assert kinds[0] == "RSG", "the first line must be a full state"
    # Robot created, then given a team: at most those structural changes give a full state; the rest is partial.
    assert kinds.count("RSG") <= 3 and all(k == "RDS" for k in kinds[3:]), kinds[:10]
    assert kinds.count("RDS") > 50
    # One line per MONITOR_INTERVAL_CYCLES cycles of simulated time (25 Hz).
    expected = t_end / (MONITOR_INTERVAL_CYCLES * CYCLE_S)
    assert abs(len(lines) - expected) <= 3, (len(lines), expected, t_start, t_end)
    # The game clock (running since PlayOn) steps 0.04 s a line: one line per monitor cycle, none lost.
    times = [float(parse_sexp(line)[0][0][1]) for line in lines]
    running = times[-(140 // MONITOR_INTERVAL_CYCLES):]
    assert np.allclose(np.diff(running), MONITOR_INTERVAL_CYCLES * CYCLE_S, atol=2e-3), np.diff(running)[:10]

    xs = _torso_x_track(lines)
    assert xs, "no robot torso in the log"
    # Staged beyond the touch line, beamed to x = -3, moved to x = 2.
    assert xs[0] < -10 and any(abs(x + 3.0) < 0.3 for x in xs) and xs[-1] == pytest.approx(2.0, abs=0.3), xs[:5]
    assert "team_left" in _replay(lines).header


def test_game_log_replays_through_viewer_scene(server_factory, tmp_path: Path) -> None:
    scene = pytest.importorskip("viewer.scene", reason="viewer/scene.py (lead's part of issue 15) not landed yet")
    log_path = tmp_path / "game.log"
    sp = server_factory(*SERVER_ARGS, "--game-log", str(log_path))
    agent = sp.agent()
    agent.handshake(0, team="Logger", unum=1, beam=(-3.0, 0.0, 0.0))
    _run_cycles(agent, 5)
    with MonitorClient(sp.host, sp.monitor_port) as mon:
        mon.command("(agent (unum 1) (team Left) (move 2 1 0.385 -90))")
    _run_cycles(agent, 20)
    agent.close()
    sp.stop(signal.SIGTERM)
    state = scene.SceneState()
    torso_x = []
    for message in scene.iter_game_log(log_path):
        state.apply(message)
        robots = state.robots()
        if robots:
            torso_x.append(float(robots[0].torso_pos_m[0]))
    assert state.has_scene and torso_x
    assert any(abs(x + 3.0) < 0.3 for x in torso_x) and torso_x[-1] == pytest.approx(2.0, abs=0.3), torso_x[:5]


def test_trainer_cuts_keep_and_discard(server_factory, tmp_path: Path) -> None:
    log_path = tmp_path / "logs" / "run.log.gz"
    log_path.parent.mkdir()
    sp = server_factory(*SERVER_ARGS, "--game-log", str(log_path))
    agent = sp.agent()
    agent.handshake(0, team="Logger", unum=1, beam=(-3.0, 0.0, 0.0))
    with MonitorClient(sp.host, sp.monitor_port) as mon:
        _run_cycles(agent, 20)
        mon.command("(gfLogCut)")  # run.log.gz (episode 0) stays; run-0001.log.gz starts
        _run_cycles(agent, 20)
        mon.command("(gfLogCut (keep best))")  # run-0001 becomes run-best; run-0002 starts
        _run_cycles(agent, 20)
        mon.command("(gfLogCut (discard))")  # run-0002 deleted; run-0003 starts
        _run_cycles(agent, 2 * FLUSH_LINES * MONITOR_INTERVAL_CYCLES + 10)
        # A label is never a path: refused, reported, no file made anywhere.
        mon.command("(gfLogCut (keep ../../evil))")
        _run_cycles(agent, 4)
    assert sp.wait_for_log(r"gfLogCut \(keep \.\./\.\./evil\)\) ignored: log label")
    # SIGKILL: the last file is never closed; its lines up to the last sync flush decode.
    sp.stop(signal.SIGKILL)
    names = sorted(p.name for p in log_path.parent.iterdir())
    assert names == ["run-0003.log.gz", "run-best.log.gz", "run.log.gz"], names
    assert not list(tmp_path.glob("evil*")) and not list(tmp_path.parent.glob("evil*"))
    for name, min_lines in (("run.log.gz", 9), ("run-best.log.gz", 9), ("run-0003.log.gz", 2 * FLUSH_LINES)):
        lines = _read_lines(log_path.parent / name, closed=name != "run-0003.log.gz")
        assert len(lines) >= min_lines, (name, len(lines))
        assert _kind(lines[0]) == "RSG", f"{name} must start with a full state"
        # The first file saw the robot created and given its team (a full state each); after that all partial.
        skip = 3 if name == "run.log.gz" else 1
        assert {_kind(line) for line in lines[skip:]} == {"RDS"}, name
        _replay(lines)  # every partial applies to the scene of its own file


def test_per_episode_cuts_at_gfreset(server_factory, tmp_path: Path) -> None:
    log_path = tmp_path / "ep.log"
    sp = server_factory(*SERVER_ARGS, "--game-log", str(log_path), "--game-log-per-episode")
    agent = sp.agent()
    agent.handshake(0, team="Logger", unum=1, beam=(-3.0, 0.0, 0.0))
    with MonitorClient(sp.host, sp.monitor_port) as mon:
        for episode in range(2):
            _run_cycles(agent, 10)
            mon.command(f"(gfReset (unum 1) (team Left) (pos {-4 + episode} 1 0.385) (yaw -90))")
        _run_cycles(agent, 10)
    agent.close()
    sp.stop(signal.SIGTERM)
    files = [log_path, tmp_path / "ep-0001.log", tmp_path / "ep-0002.log"]
    assert sorted(tmp_path.glob("ep*.log")) == sorted(files)
    for episode, path in enumerate(files[1:]):
        lines = _read_lines(path)
        assert _kind(lines[0]) == "RSG" and len(lines) >= 4
        # Each episode's file starts at that episode's reset spot.
        assert _torso_x_track(lines)[0] == pytest.approx(-4 + episode, abs=0.1)


def test_gym_resets_cut_one_file_per_episode(tmp_path: Path) -> None:
    # A trainer's way in: the env's locally started server gets --game-log-per-episode, every Reset is a
    # gfReset (reset_mode auto with the worker on the monitor port), so episode k is <base>-<k+1>.
    import gymnasium as gym

    import gym_bridge  # noqa: F401 - registers the envs

    log_path = tmp_path / "ep.log"
    env = gym.make("gaitforge/WalkControl-v0", server_args=("--game-log", str(log_path), "--game-log-per-episode"))
    try:
        for seed in range(2):
            env.reset(seed=seed)
            for _ in range(10):
                env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    finally:
        env.close()
    episodes = [tmp_path / "ep-0001.log", tmp_path / "ep-0002.log"]
    assert sorted(tmp_path.glob("ep-*.log")) == episodes
    for path in episodes:
        lines = _read_lines(path)
        assert _kind(lines[0]) == "RSG" and {_kind(line) for line in lines[1:]} == {"RDS"}
        assert len(lines) >= 10
        # Each file starts at the reset: the torso at the env's start beam (UT's -12, 0).
        assert _torso_x_track(lines)[0] == pytest.approx(-12.0, abs=0.1)


def test_bad_game_log_path_is_a_clear_cli_error(server_factory, tmp_path: Path) -> None:
    for path, reason in ((tmp_path / "no" / "such" / "dir" / "g.log", "No such file or directory"),
                         (tmp_path, "it is a directory")):
        sp = server_factory("--game-log", str(path), expect_ready=False)
        assert sp.proc.wait(60) == 2
        text = sp.log_text()
        assert f"cannot write the game log {path}" in text and reason in text, text[-500:]
        assert "Traceback" not in text


def test_per_episode_needs_a_log(server_factory) -> None:
    sp = server_factory("--game-log-per-episode", expect_ready=False)
    assert sp.proc.wait(60) == 2
    assert "needs a game log file" in sp.log_text()


def test_write_failure_stops_logging_not_the_server(server_factory) -> None:
    # /dev/full opens fine and fails every write with ENOSPC: the disk-full case.
    sp = server_factory(*SERVER_ARGS, "--game-log", "/dev/full")
    agent = sp.agent()
    agent.handshake(0, team="Logger", unum=1)
    _run_cycles(agent, 20)
    assert sp.wait_for_log(r"game log: writing /dev/full failed: No space left on device; game logging stopped")
    with MonitorClient(sp.host, sp.monitor_port) as mon:
        mon.command("(gfLogCut)")
        assert mon.model.full_states >= 1
    t = _run_cycles(agent, 50)  # still serving
    assert t > 1.0
    assert sp.wait_for_log(r"gfLogCut\) ignored: game logging has stopped")
    assert sp.proc.poll() is None
    assert sp.log_text().count("game logging stopped") == 1


def test_config_file_and_environment(server_factory, tmp_path: Path) -> None:
    cfg = tmp_path / "server.toml"
    cfg.write_text(f'game_log = "{tmp_path / "from_file.log"}"\n', encoding="utf-8")
    sp = server_factory(*SERVER_ARGS, "--config", str(cfg))
    agent = sp.agent()
    agent.handshake(0, team="Logger", unum=1)
    _run_cycles(agent, 10)
    sp.stop(signal.SIGTERM)
    assert _kind(_read_lines(tmp_path / "from_file.log")[0]) == "RSG"

    from server.config import load_settings

    s = load_settings([], env={"GAITFORGE_SERVER_GAME_LOG": "/tmp/x.log.bz2",
                               "GAITFORGE_SERVER_GAME_LOG_PER_EPISODE": "1"})
    assert s.game_log == "/tmp/x.log.bz2" and s.game_log_per_episode
    assert load_settings([]).game_log == ""


# ----------------------------------------------------------------------------- the writer alone


def _snap(t: float, ball_x: float = 0.0) -> MonitorSnapshot:
    return MonitorSnapshot(MonitorGameState(game_time_s=t), (ball_x, 0.0, 0.042))


@pytest.mark.parametrize("name", ["g.log", "g.log.gz", "g.log.bz2"])
def test_writer_lines_and_unclosed_files(tmp_path: Path, name: str) -> None:
    path = tmp_path / name
    log = GameLog(path)
    n = 2 * FLUSH_LINES + 7
    for k in range(n):
        log.write(_snap(0.04 * k, ball_x=0.1 * k))
    # Not closed (a killed server): plain keeps every line, .gz every line up to its last sync flush.
    if name == "g.log":
        assert len(_read_lines(path)) == n
    elif name == "g.log.gz":
        assert len(_read_lines(path, closed=False)) == 2 * FLUSH_LINES
    log.close()
    lines = _read_lines(path)
    assert len(lines) == n
    assert _kind(lines[0]) == "RSG" and {_kind(line) for line in lines[1:]} == {"RDS"}


def test_split_name_and_labels() -> None:
    assert split_name(Path("d/game.log")) == ("game", ".log")
    assert split_name(Path("run.log.gz")) == ("run", ".log.gz")
    assert split_name(Path("run.bz2")) == ("run", ".bz2")
    assert split_name(Path("run")) == ("run", "")
    assert split_name(Path(".log")) == (".log", "")
    assert check_label("best_2-a") == "best_2-a"
    for bad in ("", "../x", "a/b", "a b", "x" * 33, ".hidden", "é"):
        with pytest.raises(ValueError, match="log label"):
            check_label(bad)


def test_writer_cut_names(tmp_path: Path) -> None:
    log = GameLog(tmp_path / "g.log")
    log.write(_snap(0.0))
    assert log.cut() == tmp_path / "g-0001.log"
    log.write(_snap(0.04))
    log.write(_snap(0.08))
    assert log.cut(keep="best") == tmp_path / "g-0002.log"
    log.write(_snap(0.12))
    assert log.cut(discard=True) == tmp_path / "g-0003.log"
    with pytest.raises(ValueError, match="both keep and discard"):
        log.cut(keep="x", discard=True)
    log.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g-0003.log", "g-best.log", "g.log"]
    best = _read_lines(tmp_path / "g-best.log")
    assert [_kind(line) for line in best] == ["RSG", "RDS"]
    assert _read_lines(tmp_path / "g-0003.log") == []


@pytest.mark.parametrize("text, reason", [
    ("(gfLogCut (keep))", "keep needs exactly one value"),
    ("(gfLogCut (keep a b))", "keep needs exactly one value"),
    ("(gfLogCut (keep ../x))", "log label"),
    ("(gfLogCut (keep /etc/passwd))", "log label"),
    ("(gfLogCut (discard now))", "takes no arguments"),
    ("(gfLogCut (keep best) (discard))", "both keep and discard"),
    ("(gfLogCut (name x))", "unknown gfLogCut option"),
])
def test_log_cut_command_parse_errors(text: str, reason: str) -> None:
    from server.trainer_commands import LogCutCommand, parse_trainer_commands

    cmds, errors = parse_trainer_commands(text)
    assert cmds == [] and len(errors) == 1 and reason in errors[0], errors
    assert parse_trainer_commands("(gfLogCut)(gfLogCut (keep best))(gfLogCut (discard))")[0] == [
        LogCutCommand(), LogCutCommand("best"), LogCutCommand(None, True)]
