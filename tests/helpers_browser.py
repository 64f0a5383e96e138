"""Headless Chromium driven over the DevTools protocol, for the viewer tests (no extra test library).

:class:`HeadlessBrowser` starts ``chromium --headless=new`` with software WebGL (SwiftShader), opens
one page and offers :meth:`~HeadlessBrowser.evaluate` (a JavaScript expression's JSON value) and
:meth:`~HeadlessBrowser.screenshot` (PNG bytes). The DevTools socket is a websocket on 127.0.0.1;
the client is the ``websockets`` package the viewer itself uses.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import subprocess
import time
import urllib.request
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from websockets.sync.client import connect

from agent_client.launcher import die_with_parent

DEVTOOLS_RE = re.compile(r"DevTools listening on (ws://\S+)")


def chromium_path() -> str | None:
    """The Chromium executable, or None (Debian's package installs ``chromium``)."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


class BrowserError(RuntimeError):
    """Chromium did not start, or a DevTools call failed."""


class HeadlessBrowser:
    """One headless Chromium showing ``url`` in a ``width`` x ``height`` window; always :meth:`close` it."""

    def __init__(self, url: str, profile_dir: Path, width: int = 1280, height: int = 720,
                 start_timeout_s: float = 30.0) -> None:
        exe = chromium_path()
        if exe is None:
            raise BrowserError("chromium is not installed")
        argv = [exe, "--headless=new", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                "--ignore-gpu-blocklist", "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
                f"--user-data-dir={profile_dir}", f"--window-size={width},{height}", "--hide-scrollbars",
                "--no-first-run", "--no-default-browser-check", "--disable-extensions", "--mute-audio",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", "--force-device-scale-factor=1",
                # Software compositing: on 2 busy cores SwiftShader then draws ~1 frame/s and answers a
                # screenshot in ~2 s (--disable-frame-rate-limit draws faster but hangs screenshots).
                "--disable-gpu-compositing"]
        if os.geteuid() == 0:
            argv.append("--no-sandbox")  # Chromium refuses to run its sandbox as root (CI)
        argv.append(url)
        self.log_path = profile_dir / "chromium.log"
        profile_dir.mkdir(parents=True, exist_ok=True)
        log_file = open(self.log_path, "wb")
        self.proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=log_file, stdin=subprocess.DEVNULL,
                                     preexec_fn=die_with_parent)
        log_file.close()
        self._next_id = 0
        self._stack = ExitStack()
        try:
            port = self._devtools_port(start_timeout_s)
            self.ws = self._stack.enter_context(
                connect(self._page_socket(port, url, start_timeout_s), max_size=64 << 20, open_timeout=10))
            # The page's exact size (the headless window's includes room for browser chrome).
            self.call("Emulation.setDeviceMetricsOverride", {"width": width, "height": height,
                                                             "deviceScaleFactor": 1, "mobile": False})
        except BaseException:
            self.close()
            raise

    def _devtools_port(self, timeout_s: float) -> int:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = DEVTOOLS_RE.search(self.log_path.read_text(errors="replace"))
            if m:
                return int(re.search(r":(\d+)/", m.group(1)).group(1))  # type: ignore[union-attr]
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise BrowserError(f"chromium did not open its DevTools port; log:\n{self.log_text()[-2000:]}")

    def _page_socket(self, port: int, url: str, timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as resp:
                targets = json.load(resp)
            for t in targets:
                if t.get("type") == "page" and t.get("url", "").startswith(url.rstrip("/")):
                    return str(t["webSocketDebuggerUrl"])
            time.sleep(0.1)
        raise BrowserError(f"no page target for {url}")

    def navigate(self, url: str) -> None:
        """Open ``url`` in the page (returns once the navigation started)."""
        self.call("Page.navigate", {"url": url})

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace")

    def call(self, method: str, params: dict[str, Any] | None = None, timeout_s: float = 20.0) -> dict[str, Any]:
        """One DevTools command; returns its ``result`` (events that arrive meanwhile are dropped)."""
        self._next_id += 1
        msg_id = self._next_id
        self.ws.send(json.dumps({"id": msg_id, "method": method, "params": params or {}}))
        deadline = time.monotonic() + timeout_s
        while True:
            reply = json.loads(self.ws.recv(timeout=max(deadline - time.monotonic(), 0.01)))
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error']}")
                return reply["result"]

    def evaluate(self, expression: str, timeout_s: float = 20.0) -> Any:
        """The JSON value of a JavaScript expression in the page (promises are awaited)."""
        result = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                                "awaitPromise": True}, timeout_s)
        if "exceptionDetails" in result:
            raise BrowserError(f"{expression!r} threw: {result['exceptionDetails'].get('exception', result)}")
        return result["result"].get("value")

    def wait_for(self, expression: str, timeout_s: float, poll_s: float = 0.2) -> Any:
        """Evaluate ``expression`` until it is truthy; return that value (raise TimeoutError)."""
        deadline = time.monotonic() + timeout_s
        value = None
        while time.monotonic() < deadline:
            value = self.evaluate(expression)
            if value:
                return value
            time.sleep(poll_s)
        raise TimeoutError(f"{expression!r} still {value!r} after {timeout_s:g} s")

    def screenshot(self, timeout_s: float = 60.0) -> bytes:
        """PNG of the whole page as a person sees it (3D view, panels and labels)."""
        return base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"}, timeout_s)["data"])

    def close(self) -> None:
        try:
            self._stack.close()
        except Exception:
            pass
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)

    def __enter__(self) -> HeadlessBrowser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
