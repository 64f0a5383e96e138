"""The viewer bridge's parts that need no browser: the frame encoding, page commands, replay playback."""

from __future__ import annotations

import asyncio
import base64
import gzip
import hashlib
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from test_viewer_scene import _robot, _snapshot

from server.scene_encoder import MonitorClientView
from viewer.looks import look_for
from viewer.scene import SceneState
from viewer.web import (
    LOG_LINE_INTERVAL_S,
    MAX_QUEUED_MESSAGES,
    LogError,
    PageSender,
    Playback,
    ReplayLog,
    SceneTracker,
    content_security_policy,
    load_static,
)
from viewer.web_protocol import Command, CommandError, encode_state, parse_command

pytestmark = pytest.mark.fast

TWO_ROBOTS = lambda x=0.0: (_robot(1, 0, "left", 3, (-2.0 + x, 1.0), 0.5),
                            _robot(2, 4, "right", 7, (3.0 - x, -1.0), math.pi))


def _state(*messages: str) -> SceneState:
    s = SceneState()
    for m in messages:
        s.apply(m)
    return s


def test_frame_matrices_are_world_times_offset_in_part_order() -> None:
    state = _state(MonitorClientView().message(_snapshot(TWO_ROBOTS())))
    desc, frame = encode_state(state)
    drawn = [(d, look_for(d, state.robots()[d.robot].robot_type if d.robot is not None else None))
             for d in state.drawables()]
    drawn = [(d, look) for d, look in drawn if look is not None]
    assert len(desc.parts) == len(drawn) == frame.matrices.shape[0] > 2 * 20
    assert frame.matrices.shape[1] == 12
    for (shape, size, rgba, robot, _), (d, look), m12 in zip(desc.parts, drawn, frame.matrices):
        expected = d.world @ look.offset
        # Columns 0..3 of rows 0..2, as the page's Matrix4.set reads them.
        got = np.vstack([m12.reshape(4, 3).T, [0, 0, 0, 1]])
        np.testing.assert_allclose(got, expected, atol=1e-4)
        assert (shape, robot) == (look.shape, d.robot)
        assert size == pytest.approx(look.size_m, abs=1e-4) and rgba == pytest.approx(look.rgba, abs=1e-4)
    assert {p[3] for p in desc.parts} == {None, 0, 1}  # the ball, then both robots
    assert [(r["side"], r["unum"], r["type"]) for r in frame.robots] == [("left", 3, 0), ("right", 7, 4)]
    assert frame.robots[0]["torso"] == pytest.approx([-2.0, 1.0, 0.4], abs=1e-4)
    doc = json.loads(frame.to_json(7, {"t_s": 1.0}))
    assert doc["type"] == "frame" and doc["scene"] == 7 and doc["replay"] == {"t_s": 1.0}
    np.testing.assert_allclose(doc["m"], frame.matrices.ravel(), atol=1e-4)
    assert doc["ball"] == pytest.approx([1.0, -2.0, 0.042])
    assert doc["game"]["play_mode"] == "PlayOn" and doc["game"]["team_left"] == "Blue"
    assert dict(desc.field)["FieldLength"] == 30.0


def test_scene_number_changes_only_when_what_is_drawn_changes() -> None:
    view = MonitorClientView()
    state = SceneState()
    tracker = SceneTracker()
    state.apply(view.message(_snapshot(TWO_ROBOTS())))
    assert tracker.update(state)[0] and tracker.scene_id == 1
    state.apply(view.message(_snapshot(TWO_ROBOTS(0.5), t=1.7)))  # robots moved: a partial update
    changed, frame = tracker.update(state)
    assert not changed and tracker.scene_id == 1
    assert frame.robots[0]["torso"][0] == pytest.approx(-1.5, abs=1e-4)
    state.apply(view.message(_snapshot(TWO_ROBOTS()[:1], t=1.8)))  # one robot left
    assert tracker.update(state)[0] and tracker.scene_id == 2
    tracker.forget()  # a new server connection: sent again even though it looks the same
    assert tracker.update(state)[0] and tracker.scene_id == 3


@pytest.mark.parametrize("text, expected", [
    ('{"cmd": "play"}', Command("play")),
    ('{"cmd": "pause", "ignored": 1}', Command("pause")),
    ('{"cmd": "seek", "t_s": 12.5}', Command("seek", 12.5)),
    ('{"cmd": "speed", "x": 4}', Command("speed", 4.0)),
])
def test_whitelisted_commands_are_read(text: str, expected: Command) -> None:
    assert parse_command(text) == expected


@pytest.mark.parametrize("text", [
    "", "play", "[]", '"play"', '{"cmd": "exec", "code": "x"}', '{"cmd": 1}', '{"cmd": "seek"}',
    '{"cmd": "seek", "t_s": "3"}', '{"cmd": "seek", "t_s": -1}', '{"cmd": "seek", "t_s": true}',
    '{"cmd": "seek", "t_s": NaN}', '{"cmd": "seek", "t_s": Infinity}', '{"cmd": "speed", "x": 0}',
    '{"cmd": "speed", "x": 1e9}', '{"cmd": "play", "pad": "' + "x" * 600 + '"}', b'{"cmd": "play"}',
])
def test_everything_else_is_refused(text: str | bytes) -> None:
    with pytest.raises(CommandError):
        parse_command(text)


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def _replay(frames: int) -> ReplayLog:
    replay = ReplayLog("test")
    replay.frames = [None] * frames  # type: ignore[list-item]  # Playback only counts them
    return replay


def test_playback_plays_pauses_seeks_and_stops_at_the_end() -> None:
    clock = FakeClock()
    pb = Playback(_replay(251), clock)  # 10 s of log
    assert pb.index() == 0 and pb.playing
    clock.now += 2.0
    assert pb.t_s() == pytest.approx(2.0) and pb.index() == 50
    pb.apply(Command("pause"))
    clock.now += 5.0
    assert pb.index() == 50 and not pb.playing
    pb.apply(Command("seek", 7.0))
    assert pb.index() == round(7.0 / LOG_LINE_INTERVAL_S) and not pb.playing
    pb.apply(Command("speed", 2.0))
    pb.apply(Command("play"))
    clock.now += 1.0
    assert pb.t_s() == pytest.approx(9.0)
    clock.now += 10.0
    assert pb.t_s() == pytest.approx(10.0) and pb.index() == 250 and not pb.playing  # stopped at the end
    pb.apply(Command("play"))  # at the end: from the start
    assert pb.t_s() == pytest.approx(0.0) and pb.playing
    pb.apply(Command("seek", 1e6))
    assert pb.index() == 250
    info = pb.info(pb.index())
    assert info["duration_s"] == pytest.approx(10.0) and info["frames"] == 251


def test_replay_log_reads_plain_and_gz_and_refuses_useless_files(tmp_path: Path) -> None:
    view = MonitorClientView()
    lines = [view.message(_snapshot(TWO_ROBOTS(0.1 * k), t=1.5 + 0.04 * k)) for k in range(5)]
    assert "(RSG 0 1)" in lines[0] and all("(RDS 0 1)" in line for line in lines[1:])
    plain = tmp_path / "game.log"
    plain.write_text("\n".join(lines) + "\n")
    packed = tmp_path / "game.log.gz"
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    for path in (plain, packed):
        replay = ReplayLog.read(path)
        assert len(replay.frames) == 5 and len(replay.scenes) == 1 and replay.skipped_lines == 0
        assert replay.duration_s == pytest.approx(4 * LOG_LINE_INTERVAL_S)
        assert replay.frames[4].robots[0]["torso"][0] == pytest.approx(-1.6, abs=1e-4)
        assert '"replay":{"t_s":0.16' in replay.frame_json(4, {"t_s": 0.16})
    partial_first = tmp_path / "partial.log"
    partial_first.write_text("\n".join(lines[1:] + ["(garbage", *lines]) + "\n")
    replay = ReplayLog.read(partial_first)
    assert len(replay.frames) == 5 and replay.skipped_lines == 5  # 4 partials before the full state + garbage
    (tmp_path / "empty.log").write_text("")
    (tmp_path / "partials.log").write_text("\n".join(lines[1:]) + "\n")
    (tmp_path / "broken.log.gz").write_bytes(b"not gzip at all")
    for name in ("empty.log", "partials.log", "broken.log.gz", "missing.log"):
        with pytest.raises(LogError):
            ReplayLog.read(tmp_path / name)


def test_static_files_and_the_pages_csp() -> None:
    files = load_static()
    assert files["/"] is files["/index.html"]
    assert {"/viewer.js", "/style.css", "/vendor/three/three.module.js", "/vendor/three/three.core.js",
            "/vendor/three/OrbitControls.js"} <= set(files)
    assert files["/viewer.js"].content_type.startswith("text/javascript")
    index = files["/index.html"].body
    csp = content_security_policy(index)
    importmap = re.search(rb'<script type="importmap">(.*?)</script>', index, re.S).group(1)  # type: ignore[union-attr]
    digest = base64.b64encode(hashlib.sha256(importmap).digest()).decode()
    assert f"'sha256-{digest}'" in csp and "default-src 'self'" in csp and "unsafe-eval" not in csp


def test_a_page_that_does_not_read_is_closed_and_frames_never_pile_up() -> None:
    class StuckSocket:
        remote_address = ("127.0.0.1", 1)
        closed_with: tuple[int, str] | None = None

        async def send(self, message: str) -> None:
            await asyncio.Event().wait()  # the page never reads

        async def close(self, code: int, reason: str) -> None:
            self.closed_with = (code, reason)

    async def scenario() -> tuple[StuckSocket, PageSender]:
        ws = StuckSocket()
        page = PageSender(ws)  # type: ignore[arg-type]
        sender = asyncio.create_task(page.run())
        page.send("first")  # taken by the sender, which then blocks on it
        await asyncio.sleep(0)
        for k in range(1000):
            page.send_frame(f"frame {k}")  # only the newest is kept
        assert page.frames_dropped == 999
        for k in range(MAX_QUEUED_MESSAGES + 10):
            page.send(f"error {k}")
        await asyncio.sleep(0)
        sender.cancel()
        return ws, page

    ws, page = asyncio.run(scenario())
    assert ws.closed_with == (1008, "not reading")
    assert len(page._queue) == MAX_QUEUED_MESSAGES
