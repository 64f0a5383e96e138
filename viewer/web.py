"""The browser viewer's bridge: one port serves the page (``viewer/static``) and a websocket.

Two sources feed the pages (messages: ``viewer/web_protocol.py``):

- :class:`LiveSource` holds its own monitor connection to a gaitforge (or any SimSpark-style)
  server, reads every message into a :class:`viewer.scene.SceneState` and pushes the scene and
  the latest frame to every page; a page joining late gets the current scene first. It reconnects
  when the server goes away (a restart), waiting 0.5 s, then up to 5 s, between tries.
- :class:`ReplayLog` reads a game log (``viewer.scene.iter_game_log``) into frames once; every
  page gets its own :class:`Playback` (play / pause / seek / speed from the page).

Trust: the page is input. The websocket takes only the commands of
:func:`viewer.web_protocol.parse_command` (512 bytes at most, anything else answered with an
error message); HTTP serves only the files found under ``viewer/static`` at start (read into
memory: no request names a path on disk). Bound to a loopback address (the default), the bridge
also refuses requests whose ``Host`` is not a loopback name (DNS rebinding) and websocket
handshakes from a page of another origin.

A slow page does not hold the bridge up: each page has a sender that always sends the newest
frame and drops the frames it had no time for (scene and status messages are never dropped).
"""

from __future__ import annotations

import asyncio
import base64
import hashlib
import http
import ipaddress
import logging
import re
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.datastructures import Headers
from websockets.exceptions import ConnectionClosed
from websockets.http11 import Request, Response

from simwire.framing import DEFAULT_MAX_FRAME_BYTES, FrameDecoder, FrameTooLarge, encode_frame
from viewer.scene import SceneError, SceneState, iter_game_log
from viewer.web_protocol import (
    MAX_COMMAND_BYTES,
    Command,
    CommandError,
    FrameData,
    SceneDesc,
    encode_state,
    error_message,
    hello_message,
    parse_command,
    status_message,
)

log = logging.getLogger("viewer.web")

STATIC_DIR = Path(__file__).resolve().parent / "static"
WEBSOCKET_PATH = "/ws"
#: A game log has one line per monitor message, written every 2nd 20 ms cycle (issue 15's format).
LOG_LINE_INTERVAL_S = 0.04
#: Page refresh of a replay at most this often, Hz (the log has 25 frames per simulated second).
REPLAY_SEND_HZ = 30.0
RECONNECT_MIN_S, RECONNECT_MAX_S = 0.5, 5.0
#: Messages that must arrive (scene, status, error) queued for one page before it is closed as not reading.
MAX_QUEUED_MESSAGES = 64
_CONTENT_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
                  ".css": "text/css; charset=utf-8", ".png": "image/png", ".svg": "image/svg+xml",
                  ".txt": "text/plain; charset=utf-8", ".ico": "image/x-icon"}
_LOOPBACK_NAMES = {"localhost", "localhost.", "ip6-localhost"}


# ----------------------------------------------------------------------------- HTTP: the page


@dataclass(frozen=True)
class StaticFile:
    content_type: str
    body: bytes


def load_static(root: Path = STATIC_DIR) -> dict[str, StaticFile]:
    """URL path -> file, for every file under ``root`` with a known type (``/`` is ``index.html``)."""
    files: dict[str, StaticFile] = {}
    for path in sorted(root.rglob("*")):
        ctype = _CONTENT_TYPES.get(path.suffix)
        if path.is_file() and ctype is not None:
            files["/" + path.relative_to(root).as_posix()] = StaticFile(ctype, path.read_bytes())
    if "/index.html" not in files:
        raise FileNotFoundError(f"the viewer page is missing: {root / 'index.html'} (is the package installed?)")
    files["/"] = files["/index.html"]
    return files


def content_security_policy(index_html: bytes) -> str:
    """The page's CSP: its own files only, plus the hash of its inline import map."""
    hashes = ""
    for m in re.finditer(rb'<script type="importmap">(.*?)</script>', index_html, re.S):
        digest = base64.b64encode(hashlib.sha256(m.group(1)).digest()).decode()
        hashes += f" 'sha256-{digest}'"
    return (f"default-src 'self'; script-src 'self'{hashes}; style-src 'self' 'unsafe-inline'; "
            "img-src 'self' data:; connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'")


def is_loopback_bind(host: str) -> bool:
    if host in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _host_name(host_header: str) -> str:
    """The name of a ``Host`` header: ``localhost:8080`` -> ``localhost``, ``[::1]:80`` -> ``::1``."""
    return (urlsplit("//" + host_header).hostname or "").lower()


class HttpFront:
    """The ``process_request`` of the websocket server: the static page, and the checks on every request."""

    def __init__(self, loopback_only: bool, files: dict[str, StaticFile] | None = None) -> None:
        self.loopback_only = loopback_only
        self.files = files if files is not None else load_static()
        self.csp = content_security_policy(self.files["/index.html"].body)

    def __call__(self, connection: ServerConnection, request: Request) -> Response | None:
        host = request.headers.get("Host", "")
        if self.loopback_only and not is_loopback_bind(_host_name(host)):
            return connection.respond(http.HTTPStatus.FORBIDDEN, "this viewer answers on a loopback address only\n")
        path = urlsplit(request.path).path
        if path == WEBSOCKET_PATH:
            origin = request.headers.get("Origin")
            # Browsers always send Origin; a page of another site must not drive the viewer.
            if origin is not None and urlsplit(origin).netloc.lower() != host.lower():
                return connection.respond(http.HTTPStatus.FORBIDDEN, "cross-origin websocket refused\n")
            return None  # go on with the websocket handshake
        static = self.files.get(path)
        if static is None:
            return connection.respond(http.HTTPStatus.NOT_FOUND, "not found\n")
        headers = Headers([("Content-Type", static.content_type), ("Content-Length", str(len(static.body))),
                           ("Cache-Control", "no-cache"), ("X-Content-Type-Options", "nosniff"),
                           ("Content-Security-Policy", self.csp), ("Referrer-Policy", "no-referrer"),
                           ("Connection", "close")])
        return Response(200, "OK", headers, static.body)


# ----------------------------------------------------------------------------- per-page sending


class PageSender:
    """Sends one page its messages in order; frames are 'latest wins' (a slow page skips some)."""

    def __init__(self, ws: ServerConnection) -> None:
        self.ws = ws
        self._queue: list[str] = []
        self._frame: str | None = None
        self._wake = asyncio.Event()
        self.frames_sent = 0
        self.frames_dropped = 0
        self._closing = False

    def send(self, message: str) -> None:
        """Queue a message that must arrive (hello, status, scene, error)."""
        if len(self._queue) >= MAX_QUEUED_MESSAGES:  # a page that sends but does not read
            if not self._closing:
                self._closing = True
                log.warning("page %s does not read its messages; closing it", self.ws.remote_address)
                asyncio.get_running_loop().create_task(self.ws.close(1008, "not reading"))
            return
        if self._frame is not None:  # keep the order: the pending frame goes before it
            self._queue.append(self._frame)
            self._frame = None
        self._queue.append(message)
        self._wake.set()

    def send_frame(self, message: str) -> None:
        """Offer the newest frame; an unsent older one is dropped."""
        if self._frame is not None:
            self.frames_dropped += 1
        self._frame = message
        self._wake.set()

    async def run(self) -> None:
        """Send until the connection closes."""
        while True:
            await self._wake.wait()
            self._wake.clear()
            while self._queue or self._frame is not None:
                if self._queue:
                    message = self._queue.pop(0)
                elif self._frame is not None:
                    message, self._frame = self._frame, None
                    self.frames_sent += 1
                else:
                    break
                await self.ws.send(message)  # waits while the page's socket buffer is full


# ----------------------------------------------------------------------------- live


class SceneTracker:
    """Encodes a :class:`SceneState` after each message; numbers the scene anew when what is drawn changes."""

    def __init__(self) -> None:
        self.scene_id = 0
        self.desc: SceneDesc | None = None
        self.scene_json: str | None = None

    def forget(self) -> None:
        """Treat the next state as a new scene whatever it holds."""
        self.desc = None

    def update(self, state: SceneState) -> tuple[bool, FrameData]:
        """``(scene changed, frame)`` for the state as it is now."""
        desc, frame = encode_state(state)
        changed = desc != self.desc
        if changed:
            self.scene_id += 1
            self.desc = desc
            self.scene_json = desc.to_json(self.scene_id)
        return changed, frame


class LiveSource:
    """The monitor connection to the server and the pages watching it."""

    def __init__(self, host: str, port: int, max_frame_bytes: int = DEFAULT_MAX_FRAME_BYTES) -> None:
        self.host, self.port = host, port
        self.max_frame_bytes = max_frame_bytes
        self.tracker = SceneTracker()
        self.pages: set[PageSender] = set()
        self.connected = False
        self.detail = f"connecting to {host}:{port}"
        self.frame_json: str | None = None
        self._last_error_log = 0.0
        self._next: tuple[str, int] | None = None
        self._retry_now = asyncio.Event()

    @property
    def name(self) -> str:
        return f"{self.host}:{self.port}"

    def _status(self, connected: bool, detail: str) -> None:
        self.connected, self.detail = connected, detail
        for page in self.pages:
            page.send(status_message(connected, detail))

    def offer(self, host: str, port: int) -> None:
        """A server to watch once the current one is lost (at once while none is connected).

        ``make demo`` offers each server it starts: the viewer stays on one while it runs.
        """
        self._next = (host, port)
        if not self.connected:
            self._retry_now.set()

    async def _pause(self, delay_s: float | None) -> None:
        """Wait before the next try (None: until an :meth:`offer`); an offer cuts the wait short."""
        try:
            await asyncio.wait_for(self._retry_now.wait(), delay_s)
        except TimeoutError:
            pass
        self._retry_now.clear()
        if self._next is not None:
            (self.host, self.port), self._next = self._next, None

    async def run(self) -> None:
        """Read the server for ever, reconnecting after each loss (port 0: wait for an :meth:`offer`)."""
        delay = RECONNECT_MIN_S
        while True:
            if self.port == 0:
                self._status(False, "waiting for a server to start")
                await self._pause(None)
                continue
            try:
                reader, writer = await asyncio.open_connection(self.host, self.port)
            except OSError as exc:
                detail = f"cannot reach {self.name} ({exc.strerror or exc}); retrying"
                if detail != self.detail:  # once, not at every retry
                    log.warning("%s", detail)
                self._status(False, detail)
                await self._pause(delay)
                delay = min(delay * 2, RECONNECT_MAX_S)
                continue
            log.info("connected to the monitor port %s", self.name)
            self._status(True, f"live from {self.name}")
            delay = RECONNECT_MIN_S
            level = logging.WARNING
            try:
                await self._read(reader, writer)
                reason, level = "the server closed the connection", logging.INFO  # e.g. it was stopped
            except FrameTooLarge as exc:
                reason = f"bad stream: {exc}"
            except OSError as exc:
                reason = f"connection lost ({exc.strerror or exc})"
            finally:
                writer.close()
            log.log(level, "monitor connection to %s ended: %s; reconnecting", self.name, reason)
            self._status(False, f"{reason}; reconnecting")
            await self._pause(delay)

    async def _read(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        decoder = FrameDecoder(self.max_frame_bytes)
        state = SceneState()  # a new connection (maybe a restarted server) starts a new scene,
        self.tracker.forget()  # and the pages get it even when it looks like the old one
        while data := await reader.read(1 << 16):
            for payload in decoder.feed(data):
                try:
                    state.apply(payload.decode("ascii", errors="replace"))
                except SceneError as exc:
                    self._bad_message(exc, writer)
                    continue
                if state.has_scene:
                    self.publish(state)

    def _bad_message(self, exc: SceneError, writer: asyncio.StreamWriter) -> None:
        now = time.monotonic()
        if now - self._last_error_log > 10.0:  # rate-limited: a broken stream repeats itself
            log.warning("unreadable monitor message from %s: %s; asking for a full state", self.name, exc)
            self._last_error_log = now
        writer.write(encode_frame("(reqfullstate)"))

    def publish(self, state: SceneState) -> None:
        """Encode ``state`` and offer it to every page."""
        changed, frame = self.tracker.update(state)
        self.frame_json = frame.to_json(self.tracker.scene_id)
        for page in self.pages:
            if changed:
                assert self.tracker.scene_json is not None
                page.send(self.tracker.scene_json)
            page.send_frame(self.frame_json)

    async def serve_page(self, ws: ServerConnection, page: PageSender) -> None:
        page.send(hello_message("live", self.name))
        page.send(status_message(self.connected, self.detail))
        if self.tracker.scene_json is not None:
            page.send(self.tracker.scene_json)
        if self.frame_json is not None:
            page.send_frame(self.frame_json)
        self.pages.add(page)
        try:
            async for message in ws:
                page.send(error_message(_refusal(message, live=True)))
        finally:
            self.pages.discard(page)


def _refusal(message: str | bytes, live: bool) -> str:
    try:
        command = parse_command(message)
    except CommandError as exc:
        return str(exc)
    return f"{command.name}: a live stream has no playback control" if live else f"{command.name}: refused"


# ----------------------------------------------------------------------------- replay


class LogError(ValueError):
    """A game log that cannot be replayed (unreadable, or no full state in it)."""


@dataclass
class ReplayLog:
    """A game log read into frames: ``frames[i]`` is line i's, at ``i * LOG_LINE_INTERVAL_S`` of log time."""

    name: str
    scenes: list[str] = field(default_factory=list)  # scene JSON by scene id - 1
    frame_scene: list[int] = field(default_factory=list)
    frames: list[FrameData] = field(default_factory=list)
    skipped_lines: int = 0

    @property
    def duration_s(self) -> float:
        return max(len(self.frames) - 1, 0) * LOG_LINE_INTERVAL_S

    @classmethod
    def read(cls, path: str | Path, progress: Callable[[int], None] | None = None) -> ReplayLog:
        """Read every line of the log at ``path``; lines before the first full state or unreadable are skipped."""
        out = cls(Path(path).name)
        state = SceneState()
        tracker = SceneTracker()
        try:
            for n, message in enumerate(iter_game_log(path), 1):
                try:
                    state.apply(message)
                except SceneError:
                    out.skipped_lines += 1
                    continue
                if not state.has_scene:
                    out.skipped_lines += 1
                    continue
                changed, frame = tracker.update(state)
                if changed:
                    assert tracker.scene_json is not None
                    out.scenes.append(tracker.scene_json)
                out.frame_scene.append(tracker.scene_id)
                out.frames.append(frame)
                if progress is not None and n % 2500 == 0:
                    progress(n)
        except (OSError, EOFError, UnicodeError) as exc:  # EOFError: a truncated .gz/.bz2
            if not out.frames:
                raise LogError(f"cannot read the game log {path}: {exc}") from None
            log.warning("game log %s: stopped reading at a damaged part (%s); %d frames kept", path, exc,
                        len(out.frames))
        if not out.frames:
            raise LogError(f"the game log {path} holds no full state (RSG): nothing to show")
        return out

    def frame_json(self, index: int, replay: dict[str, Any]) -> str:
        return self.frames[index].to_json(self.frame_scene[index], replay)


class Playback:
    """One page's playhead over a :class:`ReplayLog`: a position in log time, playing or not, a speed."""

    def __init__(self, replay: ReplayLog, clock: Callable[[], float] = time.monotonic) -> None:
        self.replay = replay
        self.clock = clock
        self.playing = True
        self.speed = 1.0
        self._anchor_t = 0.0  # log time at the anchor
        self._anchor_clock = clock()

    def t_s(self) -> float:
        """The playhead's log time now, seconds (stops, paused, at the end)."""
        t = self._anchor_t
        if self.playing:
            t += (self.clock() - self._anchor_clock) * self.speed
        if t >= self.replay.duration_s:
            t = self.replay.duration_s
            self._set(t, playing=False)
        return t

    def index(self) -> int:
        return min(int(round(self.t_s() / LOG_LINE_INTERVAL_S)), len(self.replay.frames) - 1)

    def _set(self, t: float, playing: bool) -> None:
        self._anchor_t, self._anchor_clock, self.playing = t, self.clock(), playing

    def apply(self, command: Command) -> None:
        now_t = self.t_s()
        if command.name == "play":
            start = 0.0 if now_t >= self.replay.duration_s else now_t  # play at the end starts over
            self._set(start, True)
        elif command.name == "pause":
            self._set(now_t, False)
        elif command.name == "seek":
            assert command.value is not None
            self._set(min(command.value, self.replay.duration_s), self.playing)
        elif command.name == "speed":
            assert command.value is not None
            self._set(now_t, self.playing)
            self.speed = command.value

    def info(self, index: int) -> dict[str, Any]:
        return {"t_s": round(index * LOG_LINE_INTERVAL_S, 3), "duration_s": round(self.replay.duration_s, 3),
                "index": index, "frames": len(self.replay.frames), "playing": self.playing, "speed": self.speed}


class ReplaySource:
    """Serves a :class:`ReplayLog` to pages, each with its own :class:`Playback`."""

    def __init__(self, replay: ReplayLog) -> None:
        self.replay = replay

    @property
    def name(self) -> str:
        return self.replay.name

    async def run(self) -> None:
        await asyncio.Event().wait()  # nothing to read: the log was read at start

    async def serve_page(self, ws: ServerConnection, page: PageSender) -> None:
        playback = Playback(self.replay)
        changed = asyncio.Event()
        page.send(hello_message("log", self.name, self.replay.duration_s, len(self.replay.frames)))
        pusher = asyncio.create_task(self._push(page, playback, changed))
        try:
            async for message in ws:
                try:
                    playback.apply(parse_command(message))
                except CommandError as exc:
                    page.send(error_message(str(exc)))
                    continue
                changed.set()
        finally:
            pusher.cancel()

    async def _push(self, page: PageSender, playback: Playback, changed: asyncio.Event) -> None:
        sent_scene = 0
        sent: tuple[int, bool, float] | None = None
        while True:
            index = playback.index()
            key = (index, playback.playing, playback.speed)
            if key != sent:
                scene_id = self.replay.frame_scene[index]
                if scene_id != sent_scene:
                    page.send(self.replay.scenes[scene_id - 1])
                    sent_scene = scene_id
                page.send_frame(self.replay.frame_json(index, playback.info(index)))
                sent = key
            changed.clear()
            try:
                await asyncio.wait_for(changed.wait(), 1.0 / REPLAY_SEND_HZ if playback.playing else None)
            except TimeoutError:
                pass


# ----------------------------------------------------------------------------- the server


Source = LiveSource | ReplaySource


async def _page_handler(source: Source, ws: ServerConnection) -> None:
    page = PageSender(ws)
    sender = asyncio.create_task(page.run())
    try:
        await source.serve_page(ws, page)
    except ConnectionClosed:
        pass
    finally:
        sender.cancel()
        log.debug("page %s left: %d frames sent, %d skipped", ws.remote_address, page.frames_sent,
                  page.frames_dropped)


async def start_viewer(source: Source, bind: str, http_port: int) -> Server:
    """Start serving ``source`` on ``bind:http_port`` (0 = any free port); the caller runs ``source.run()``."""
    front = HttpFront(loopback_only=is_loopback_bind(bind))
    return await serve(lambda ws: _page_handler(source, ws), bind, http_port, process_request=front,
                       max_size=MAX_COMMAND_BYTES, max_queue=4, server_header="gaitforge-viewer")


def page_url(bind: str, port: int) -> str:
    """The URL a browser on this machine opens (an any-address bind is reached on 127.0.0.1)."""
    host = "127.0.0.1" if bind in ("0.0.0.0", "") else ("[::1]" if bind == "::" else bind)
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"http://{host}:{port}/"


class ViewerThread:
    """The viewer of a live source served from a background thread (for ``make demo``): :attr:`url`, :meth:`stop`."""

    def __init__(self, source: LiveSource, bind: str = "127.0.0.1", http_port: int = 0) -> None:
        self.source = source
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.port = 0
        self._thread = threading.Thread(target=self._main, args=(bind, http_port), name="viewer", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            raise self._error
        self.url = page_url(bind, self.port)

    def _main(self, bind: str, http_port: int) -> None:
        asyncio.set_event_loop(self._loop)
        try:
            server = self._loop.run_until_complete(start_viewer(self.source, bind, http_port))
        except BaseException as exc:
            self._error = exc
            self._ready.set()
            return
        self.port = bound_port(server)
        self._ready.set()
        reader = self._loop.create_task(self.source.run())
        try:
            self._loop.run_forever()
        finally:
            reader.cancel()
            server.close()
            self._loop.run_until_complete(asyncio.gather(reader, server.wait_closed(), return_exceptions=True))
            self._loop.close()

    def offer(self, host: str, port: int) -> None:
        """:meth:`LiveSource.offer` from any thread."""
        self._loop.call_soon_threadsafe(self.source.offer, host, port)

    def stop(self) -> None:
        if self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(10)


def bound_port(server: Server) -> int:
    return int(next(iter(server.sockets)).getsockname()[1])


async def run_viewer(source: Source, bind: str, http_port: int, announce: Callable[[int], None]) -> None:
    """Serve ``source`` until SIGINT/SIGTERM; ``announce(port)`` once the port is open.

    Raises ``OSError`` when the port cannot be bound.
    """
    server = await start_viewer(source, bind, http_port)
    announce(bound_port(server))
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    reader = asyncio.create_task(source.run())
    stopper = asyncio.create_task(stop.wait())
    try:
        await asyncio.wait({reader, stopper}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        reader.cancel()
        stopper.cancel()
        server.close()
        await server.wait_closed()
    if reader.done() and not reader.cancelled() and reader.exception() is not None:
        raise RuntimeError("the viewer's source stopped") from reader.exception()

