"""The browser viewer (viewer/web.py, viewer/static) against a live two-team game, in headless Chromium.

One module-wide game: a real-time server in sync mode (writing a game log), two agents on two
teams walking side by side, the play mode set to PlayOn once both stand
(so the game time runs), and a raw monitor client (tests/helpers_monitor.py, independent of
viewer.scene) that records every torso position by game time. The page's state
(``window.gaitforgeViewer``) is compared with that record; its 3D view is checked pixel by pixel
for the grass and for each robot's team colour where the robot is drawn. The log the server wrote
is then replayed through ``python -m viewer --log``, seeking in the page.

Chromium comes from Debian's package (.ci/run installs it); a developer machine without it skips
the browser tests with that reason, CI (``CI`` set) fails them instead.
"""

from __future__ import annotations

import base64
import http.client
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO_ROOT, ServerProcess, free_port, running_server, start_server
from helpers_browser import HeadlessBrowser, chromium_path
from helpers_monitor import MonitorClient, MonitorModel
from matplotlib import colors as mcolors
from matplotlib import image as mimage
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

pytestmark = pytest.mark.timeout(180)

VIEWER_URL_RE = re.compile(r"gaitforge viewer: open (http://\S+)")
#: Page state and a raw monitor's record must agree to this, m (both read the same message; the
#: page's numbers are rounded to 0.1 mm).
POSITION_TOL_M = 0.01
#: The two teams (the first one joins first: it plays on the left) and each one's beam in its own
#: team's frame (the right team's is mirrored, and like SimSpark the server keeps it in its own half):
#: the left robot starts at (-4, 2.5), the right one at (1, -1), both facing +x. They walk side by
#: side (both drift towards -y, about 0.25 m/s), a few metres apart, clear of the centre spot's ball.
TEAMS = ("Blues", "Reds")
BEAMS = {"Blues": "-4,2.5,0", "Reds": "-1,1,180"}
#: Lines of the game log replayed: 14 s at 25 lines/s, of which the first few pass before both
#: robots have joined and the game is on.
REPLAY_LINES = 350
#: The page's size, px: SwiftShader draws every pixel on the CPU, and the CPU is shared with the game.
PAGE_SIZE = (960, 540)
#: Game time between the two samples of the walking robots, s.
WALK_SAMPLE_S = 2.0
#: Hue ranges (degrees) and least saturation of what the view draws: viewer.looks' team colours
#: (left (0.16, 0.38, 0.95): hue 223, saturation 0.83; right (0.90, 0.18, 0.15): hue 2, 0.83) under
#: the page's lights, and the grass. The sky (hue 212, saturation <= 0.6) is not a team colour.
HUE_RANGES = {"left": (212.0, 235.0, 0.7), "right": (-12.0, 12.0, 0.7), "grass": (95.0, 140.0, 0.3)}


def _need_chromium() -> None:
    if chromium_path() is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing in CI: .ci/run installs it (apt-get install chromium)")
        pytest.skip("chromium is not installed (apt-get install chromium); the browser viewer tests need it")


# ----------------------------------------------------------------------------- processes


@dataclass
class Viewer:
    proc: subprocess.Popen
    url: str
    log_path: Path

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace")


def start_viewer(args: list[str], log_path: Path) -> Viewer:
    from agent_client.launcher import die_with_parent

    err = open(log_path, "wb")
    proc = subprocess.Popen([sys.executable, "-m", "viewer", "--http-port", "0", *args], cwd=REPO_ROOT,
                            stdout=subprocess.PIPE, stderr=err, stdin=subprocess.DEVNULL, text=True,
                            preexec_fn=die_with_parent)
    err.close()
    assert proc.stdout is not None
    line = proc.stdout.readline()
    m = VIEWER_URL_RE.search(line)
    if m is None:
        proc.kill()
        raise RuntimeError(f"viewer did not print its URL (got {line!r}); log:\n{log_path.read_text()[-3000:]}")
    threading.Thread(target=proc.stdout.read, daemon=True).start()  # keep its stdout drained
    return Viewer(proc, m.group(1), log_path)


@dataclass
class GroundTruth:
    """Torso positions by game time, as a raw monitor client reads them (no viewer code involved)."""

    client: MonitorClient
    by_time: dict[float, list[np.ndarray]] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)
    stop: threading.Event = field(default_factory=threading.Event)

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                self.client.read_one(timeout_s=2.0)
            except (OSError, TimeoutError):
                continue
            model = self.client.model
            torsos = [m.parent.world_matrix()[:3, 3].copy() for m in model.meshes("naobody0.obj")]
            with self.lock:
                self.by_time[round(float(model.header["time"][0]), 3)] = torsos

    def at(self, time_s: float) -> list[np.ndarray] | None:
        with self.lock:
            return self.by_time.get(round(time_s, 3))


@dataclass
class Game:
    server: ServerProcess
    truth: GroundTruth
    game_log: Path
    viewer: Viewer


@pytest.fixture(scope="module")
def game(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Game]:
    tmp = tmp_path_factory.mktemp("viewer_game")
    game_log = tmp / "game.log"
    agents: list[subprocess.Popen] = []
    with running_server(["--sync", "--real-time", "--game-log", str(game_log)], tmp / "server.log") as server:
        client = MonitorClient(server.host, server.monitor_port)
        truth = GroundTruth(client)
        reader = threading.Thread(target=truth.run, daemon=True)
        viewer = None
        try:
            deadline = time.monotonic() + 60
            for joined, team in enumerate(TEAMS, 1):
                agents.append(subprocess.Popen(
                    [sys.executable, "-m", "agent_client", "--port", str(server.agent_port), "--team", team,
                     "--unum", "1", "--command", "1,0,0", "--beam", BEAMS[team]], cwd=REPO_ROOT,
                    stdout=subprocess.DEVNULL, stderr=open(tmp / f"agent_{team}.log", "wb")))
                side = "team_left" if joined == 1 else "team_right"
                while len(client.model.meshes("naobody0.obj")) < joined or side not in client.model.header:
                    assert time.monotonic() < deadline, f"agent {team} did not join"
                    client.read_one()
            client.drain(wait_s=0.5, max_s=1.0)  # the beams land
            client.command("(playMode PlayOn)")
            reader.start()
            viewer = start_viewer(["--server", f"{server.host}:{server.monitor_port}"], tmp / "viewer.log")
            yield Game(server, truth, game_log, viewer)
        finally:
            truth.stop.set()
            if viewer is not None:
                viewer.stop()
            for a in agents:
                a.terminate()
            for a in agents:
                try:
                    a.wait(10)
                except subprocess.TimeoutExpired:
                    a.kill()
            if reader.is_alive():
                reader.join(5)
            client.close()


@pytest.fixture(scope="module")
def browser(game: Game, tmp_path_factory: pytest.TempPathFactory) -> Iterator[HeadlessBrowser]:
    _need_chromium()
    with HeadlessBrowser(game.viewer.url, tmp_path_factory.mktemp("chromium"), *PAGE_SIZE) as b:
        yield b


# ----------------------------------------------------------------------------- pixels


def _hsv(rgb: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` hue (degrees), saturation, value of an ``(H, W, 3)`` RGB image."""
    hsv = mcolors.rgb_to_hsv(rgb)
    hsv[..., 0] *= 360.0
    return hsv


def _count_hue(hsv: np.ndarray, name: str, min_val: float = 0.2) -> int:
    """Pixels of ``hsv`` in the hue range and saturation of ``HUE_RANGES[name]``, not too dark."""
    low, high, min_sat = HUE_RANGES[name]
    h = hsv[..., 0]
    hue_ok = (h >= low) & (h <= high) if low >= 0 else (h >= 360 + low) | (h <= high)
    return int(np.count_nonzero(hue_ok & (hsv[..., 1] >= min_sat) & (hsv[..., 2] >= min_val)))


def _view_rgb(browser: HeadlessBrowser) -> np.ndarray:
    """``(H, W, 3)`` floats in [0, 1]: the page's 3D view as drawn now, without its panels and labels
    (they carry the team colours too: a check on them would pass with no robot drawn)."""
    px = browser.evaluate("gaitforgeViewer.viewPixels()", timeout_s=60)
    rgba = np.frombuffer(base64.b64decode(px["rgba"]), dtype=np.uint8).reshape(px["height"], px["width"], 4)
    return rgba[..., :3].astype(np.float64) / 255.0


# ----------------------------------------------------------------------------- live


def _page_sample(browser: HeadlessBrowser) -> dict:
    return browser.evaluate("JSON.parse(JSON.stringify({t: gaitforgeViewer.gameTime, robots: gaitforgeViewer.robots,"
                            " mode: gaitforgeViewer.playMode, left: gaitforgeViewer.teamLeft,"
                            " right: gaitforgeViewer.teamRight}))")


def _match_truth(game: Game, sample: dict) -> list[np.ndarray]:
    truth = None
    deadline = time.monotonic() + 5
    while truth is None and time.monotonic() < deadline:  # the raw client may be a message behind
        truth = game.truth.at(sample["t"])
        time.sleep(0.05)
    assert truth is not None, f"the raw monitor never saw game time {sample['t']}"
    assert len(truth) == 2
    page = [np.array(r["torso"]) for r in sample["robots"]]
    for pos in page:
        nearest = min(float(np.linalg.norm(pos - t)) for t in truth)
        assert nearest < POSITION_TOL_M, f"page torso {pos} is {nearest:.3f} m from the server's {truth}"
    return page


def test_live_game_two_teams_walking_positions_match_the_server(game: Game, browser: HeadlessBrowser) -> None:
    state = browser.wait_for("window.gaitforgeViewer && gaitforgeViewer.connected && gaitforgeViewer.robotCount"
                             " === 2 && gaitforgeViewer.framesRendered > 0 && gaitforgeViewer.gameTime > 0 && "
                             "JSON.parse(JSON.stringify(gaitforgeViewer))", timeout_s=60)
    assert state["source"] == "live"
    assert sorted(r["side"] for r in state["robots"]) == ["left", "right"]
    assert (state["teamLeft"], state["teamRight"]) == TEAMS
    assert state["playMode"] == "PlayOn"
    first = _page_sample(browser)
    _match_truth(game, first)
    # Sync mode: a loaded machine slows the game, so wait for game time, not wall time.
    browser.wait_for(f"gaitforgeViewer.gameTime > {first['t'] + WALK_SAMPLE_S}", timeout_s=60)
    second = _page_sample(browser)
    _match_truth(game, second)
    by_side1 = {r["side"]: np.array(r["torso"]) for r in first["robots"]}
    by_side2 = {r["side"]: np.array(r["torso"]) for r in second["robots"]}
    for side in ("left", "right"):
        moved = float(np.linalg.norm((by_side2[side] - by_side1[side])[:2]))
        assert moved > 0.2 * WALK_SAMPLE_S, (f"the {side} robot moved only {moved:.2f} m in "
                                             f"{second['t'] - first['t']:.2f} s of play: not walking")
        assert by_side2[side][2] > 0.25, f"the {side} robot fell (torso at {by_side2[side][2]:.2f} m)"
    # Both face +x (the right team's beam is turned by 180 degrees in its own frame).
    assert by_side2["left"][0] > by_side1["left"][0] and by_side2["right"][0] > by_side1["right"][0]


def test_live_view_shows_grass_and_each_robot_in_its_team_colour(game: Game, browser: HeadlessBrowser,
                                                                 tmp_path: Path) -> None:
    browser.wait_for("window.gaitforgeViewer && gaitforgeViewer.robotCount === 2", timeout_s=60)
    assert browser.evaluate("gaitforgeViewer.setCamera('robots')")
    browser.evaluate("gaitforgeViewer.hold(true)")  # the boxes and the pixels of one and the same frame
    try:
        boxes = browser.evaluate("JSON.parse(JSON.stringify(gaitforgeViewer.robots.map(r => "
                                 "({side: r.side, box: gaitforgeViewer.robotScreenBox(r.index)}))))")
        rgb = _view_rgb(browser)
    finally:
        browser.evaluate("gaitforgeViewer.hold(false)")
    mimage.imsave(tmp_path / "view.png", rgb)  # kept for a look when this fails
    hsv = _hsv(rgb)
    height, width = hsv.shape[:2]
    grass = _count_hue(hsv, "grass")
    assert grass > 0.3 * width * height, f"only {grass} grass-green pixels of {width * height}"
    for robot in boxes:
        box = robot["box"]
        assert box is not None, f"the {robot['side']} robot has no drawn parts"
        pad = 2  # px
        x0, y0 = max(box["x0"] - pad, 0), max(box["y0"] - pad, 0)
        x1, y1 = min(box["x1"] + pad, width), min(box["y1"] + pad, height)
        assert x1 - x0 > 5 and y1 - y0 > 10, f"the {robot['side']} robot is off screen or tiny: {box}"
        team = _count_hue(hsv[y0:y1, x0:x1], robot["side"])
        assert team >= 20, (f"{team} pixels of the {robot['side']} team colour where that robot is drawn "
                            f"({box}); view {tmp_path / 'view.png'}")
    # Neither colour is everywhere: the team colours belong to the robots, not to the whole view.
    assert _count_hue(hsv, "left") < 0.05 * width * height
    assert _count_hue(hsv, "right") < 0.05 * width * height


def test_late_page_gets_the_scene_first_and_bad_commands_are_refused(game: Game) -> None:
    host_port = game.viewer.url.split("//", 1)[1].rstrip("/")
    with connect(f"ws://{host_port}/ws", open_timeout=10) as ws:
        kinds = []
        while "frame" not in kinds:
            msg = json.loads(ws.recv(timeout=10))
            kinds.append(msg["type"])
            if msg["type"] == "scene":
                scene = msg
        assert kinds[:3] == ["hello", "status", "scene"], kinds
        robots = {p["robot"] for p in scene["parts"]} - {None}
        assert robots == {0, 1} and scene["field"]["FieldLength"] == 30.0
        for bad in ('{"cmd": "shutdown"}', "not json", '{"cmd": "seek", "t_s": "1; rm -rf /"}', "[1, 2]",
                    '{"cmd": "play"}'):
            ws.send(bad)
            while (msg := json.loads(ws.recv(timeout=10)))["type"] != "error":
                pass
        assert "no playback control" in msg["message"]
        ws.send("x" * 5000)  # larger than a command may be: this page is dropped, no one else
        with pytest.raises(ConnectionClosed):
            while True:
                ws.recv(timeout=10)
    # The bridge still serves, and only its own files, to loopback names only.
    assert _http(host_port, "/")[0] == 200
    assert _http(host_port, "/../../../etc/passwd")[0] == 404
    assert _http(host_port, "/viewer.js")[1].startswith(b"// gaitforge browser viewer")
    assert _http(host_port, "/", {"Host": "attacker.example:80"})[0] == 403
    with pytest.raises(InvalidStatus, match="403"):
        connect(f"ws://{host_port}/ws", origin="http://attacker.example", open_timeout=10)  # type: ignore[arg-type]
    assert game.viewer.proc.poll() is None


def _http(host_port: str, path: str, headers: dict[str, str] | None = None) -> tuple[int, bytes]:
    host, port = host_port.rsplit(":", 1)
    conn = http.client.HTTPConnection(host, int(port), timeout=10)
    try:
        conn.request("GET", path, headers=headers or {})
        resp = conn.getresponse()
        return resp.status, resp.read()
    finally:
        conn.close()


def test_bridge_reconnects_when_the_server_restarts(tmp_path: Path) -> None:
    monitor_port = free_port()
    args = ["--no-sync", "--no-real-time", "--agent-port", "0", "--monitor-port", str(monitor_port)]
    server = start_server(args, tmp_path / "server1.log", default_ports=False)
    viewer = start_viewer(["--server", f"127.0.0.1:{monitor_port}"], tmp_path / "viewer.log")
    host_port = viewer.url.split("//", 1)[1].rstrip("/")
    try:
        with connect(f"ws://{host_port}/ws", open_timeout=10) as ws:
            def wait_for(pred) -> dict:
                deadline = time.monotonic() + 30
                while time.monotonic() < deadline:
                    msg = json.loads(ws.recv(timeout=30))
                    if pred(msg):
                        return msg
                raise AssertionError("message not seen in 30 s")

            first = wait_for(lambda m: m["type"] == "scene")
            server.stop(signal.SIGKILL)
            wait_for(lambda m: m["type"] == "status" and not m["connected"])
            server = start_server(args, tmp_path / "server2.log", default_ports=False)
            wait_for(lambda m: m["type"] == "status" and m["connected"])
            second = wait_for(lambda m: m["type"] == "scene")
            assert second["scene"] > first["scene"]
            wait_for(lambda m: m["type"] == "frame" and m["scene"] == second["scene"])
    finally:
        viewer.stop()
        server.stop(signal.SIGKILL)
    assert viewer.proc.returncode == 0, viewer.log_text()[-2000:]


# ----------------------------------------------------------------------------- replay


def _log_head(game: Game, dest: Path, lines_wanted: int) -> list[str]:
    """The first ``lines_wanted`` lines the server's game log holds (waiting for them), copied to ``dest``."""
    deadline = time.monotonic() + 60
    while True:
        text = game.game_log.read_text(encoding="ascii", errors="replace")
        lines = text[: text.rfind("\n") + 1].splitlines()  # complete lines only: the server is writing
        if len(lines) >= lines_wanted or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    lines = lines[:lines_wanted]
    dest.write_text("\n".join(lines) + "\n")
    return lines


def test_game_log_replays_with_seek_and_speed(game: Game, browser: HeadlessBrowser, tmp_path: Path) -> None:
    lines = _log_head(game, tmp_path / "game.log", lines_wanted=REPLAY_LINES)
    # Where the log's game time runs with both robots on the field: the raw model, line by line.
    model = MonitorModel()
    truth_by_index: dict[int, tuple[float, list[np.ndarray]]] = {}
    for i, line in enumerate(lines):
        model.feed(line)
        if float(model.header["time"][0]) > 0 and len(model.meshes("naobody0.obj")) == 2:
            truth_by_index[i] = (float(model.header["time"][0]),
                                 [m.parent.world_matrix()[:3, 3].copy() for m in model.meshes("naobody0.obj")])
    start = min(truth_by_index)
    a, b = start + 25, start + 125  # 1 s and 5 s of log time later
    assert b in truth_by_index, f"log too short: {len(lines)} lines, play starts at line {start}"
    viewer = start_viewer(["--log", str(tmp_path / "game.log")], tmp_path / "viewer.log")
    try:
        browser.navigate(viewer.url)
        info = browser.wait_for("window.gaitforgeViewer && gaitforgeViewer.source === 'log' && "
                                "gaitforgeViewer.replay && JSON.parse(JSON.stringify(gaitforgeViewer.replay))",
                                timeout_s=30)
        assert info["frames"] == len(lines)
        assert info["duration_s"] == pytest.approx((len(lines) - 1) * 0.04, abs=1e-6)
        browser.evaluate("gaitforgeViewer.pause()")
        samples = {}
        for index in (a, b):
            browser.evaluate(f"gaitforgeViewer.seek({index * 0.04})")
            samples[index] = browser.wait_for(
                f"gaitforgeViewer.replay && gaitforgeViewer.replay.index === {index} && !gaitforgeViewer.replay.playing"
                " && JSON.parse(JSON.stringify({t: gaitforgeViewer.gameTime, robots: gaitforgeViewer.robots}))",
                timeout_s=15)
            t_true, torsos = truth_by_index[index]
            assert samples[index]["t"] == pytest.approx(t_true, abs=1e-3)
            for r in samples[index]["robots"]:
                nearest = min(float(np.linalg.norm(np.array(r["torso"]) - t)) for t in torsos)
                assert nearest < POSITION_TOL_M
        assert samples[b]["t"] - samples[a]["t"] == pytest.approx(4.0, abs=0.05)
        for ra, rb in zip(samples[a]["robots"], samples[b]["robots"]):
            assert np.linalg.norm(np.array(rb["torso"][:2]) - np.array(ra["torso"][:2])) > 1.0
        # Play at 4x: the log time runs about four times the wall clock.
        browser.evaluate("gaitforgeViewer.setSpeed(4); gaitforgeViewer.seek(0); gaitforgeViewer.play()")
        t0 = browser.wait_for("gaitforgeViewer.replay.playing && gaitforgeViewer.replay.speed === 4 && "
                              "[gaitforgeViewer.replay.t_s, performance.now()]", timeout_s=10)
        time.sleep(1.5)
        t1 = browser.evaluate("[gaitforgeViewer.replay.t_s, performance.now()]")
        rate = (t1[0] - t0[0]) / ((t1[1] - t0[1]) / 1000)
        assert 2.0 < rate < 5.0, f"log time ran at {rate:.2f} x the wall clock at speed 4"
    finally:
        viewer.stop()
