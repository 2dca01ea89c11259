"""Headless Chromium driven over the DevTools protocol on a pipe (`--remote-debugging-pipe`: no port, no extra
package): the Rerun web viewer opened at 1280x720, its own events (`on_viewer_event`: the time it shows on the
active timeline, at each change) and its frame count collected in the page, screenshots.

The hook wraps the viewer's WebHandle before the page's script creates it (the wasm loads for seconds after
DOMContentLoaded), so every event the viewer emits is stamped with the browser's wall clock (Date.now(), the
host's clock: the team's stamps are comparable).
"""

from __future__ import annotations

import base64
import json
import os
import queue
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

WIDTH, HEIGHT = 1280, 720
FLAGS = ("--headless", "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-first-run")

HOOK = """
window.__mrta = {events: [], frames: 0};
(function frame() { window.__mrta.frames++; requestAnimationFrame(frame); })();
document.addEventListener('DOMContentLoaded', () => {
  if (typeof wasm_bindgen === 'undefined') return;
  const Handle = wasm_bindgen.WebHandle;
  wasm_bindgen.WebHandle = class extends Handle {
    constructor(options) {
      options.on_viewer_event = (e) => window.__mrta.events.push([Date.now(), e]);
      super(options);
    }
    start(canvas) {
      return super.start(canvas).then((r) => { window.__mrta.events.push([Date.now(), 'started']); return r; });
    }
  };
});
"""
# the events from index %d on: nothing is taken out of the page, so a read answered too late loses nothing
DRAIN = "JSON.stringify({events: window.__mrta.events.slice(%d), frames: window.__mrta.frames, now: Date.now()})"


def _event(raw):
    """A viewer's event (the JSON text it emits) as a dict; the hook's own marks ("started") as they are."""
    try:
        return json.loads(raw) if isinstance(raw, str) else raw
    except ValueError:
        return raw


class Busy(RuntimeError):
    """The browser did not answer in time (its page's thread is busy): it may answer later."""


def chromium() -> str | None:
    """The Chromium executable (Debian's `chromium`, or a Chrome), or None."""
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        if path := shutil.which(name):
            return path
    return None


class Browser:
    """One headless Chromium with one page; `open(url)`, `drain()`, `screenshot(path)`, `close()`."""

    def __init__(self, exe: str, timeout: float = 60.0):
        self.timeout = timeout
        self.profile = tempfile.mkdtemp(prefix="mrta-chromium-")
        to_chrome, from_us = os.pipe()
        to_us, from_chrome = os.pipe()

        args = [*FLAGS, "--no-sandbox", "--remote-debugging-pipe", f"--window-size={WIDTH},{HEIGHT}"]
        args += [f"--user-data-dir={self.profile}", "about:blank"]
        # the browser reads commands on its fd 3 and writes answers on its fd 4: bash puts the pipes there (dash
        # takes one-digit fds only)
        self.proc = subprocess.Popen(
            [shutil.which("bash") or "/bin/bash", "-c", f'exec "$0" "$@" 3<&{to_chrome} 4>&{from_chrome}', exe, *args],
            pass_fds=(to_chrome, from_chrome),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_chrome)
        os.close(from_chrome)
        self._out = os.fdopen(from_us, "wb", buffering=0)
        self._in = os.fdopen(to_us, "rb", buffering=0)
        self._next, self._lock = 0, threading.Lock()
        self._waiting: dict[int, queue.Queue] = {}
        self._read_events = 0  # the page's events read so far
        threading.Thread(target=self._read, name="cdp", daemon=True).start()
        page = next(t for t in self.call("Target.getTargets")["targetInfos"] if t["type"] == "page")
        self.session = self.call("Target.attachToTarget", {"targetId": page["targetId"], "flatten": True})["sessionId"]
        metrics = {"width": WIDTH, "height": HEIGHT, "deviceScaleFactor": 1, "mobile": False}
        self.call("Emulation.setDeviceMetricsOverride", metrics, page=True)
        self.call("Page.enable", page=True)
        self.call("Performance.enable", page=True)
        self.call("Page.addScriptToEvaluateOnNewDocument", {"source": HOOK}, page=True)

    def _read(self) -> None:
        buf = b""
        while chunk := self._in.read(1 << 16):
            buf += chunk
            *messages, buf = buf.split(b"\0")
            for raw in messages:
                msg = json.loads(raw)
                if (waiter := self._waiting.pop(msg.get("id"), None)) is not None:
                    waiter.put(msg)
        for waiter in list(self._waiting.values()):  # the browser is gone: nobody waits for ever
            waiter.put({"error": "the browser exited"})

    def call(self, method: str, params: dict | None = None, page: bool = False, timeout: float | None = None) -> dict:
        """One DevTools command (on the page's session when `page`), its result; RuntimeError on an error,
        Busy when no answer came within `timeout` (default the browser's)."""
        waiter: queue.Queue = queue.Queue()
        with self._lock:
            self._next += 1
            msg: dict = {"id": self._next, "method": method, "params": params or {}}
            if page:
                msg["sessionId"] = self.session
            self._waiting[self._next] = waiter
            self._out.write(json.dumps(msg).encode() + b"\0")
        try:
            answer = waiter.get(timeout=timeout or self.timeout)
        except queue.Empty:
            raise Busy(f"the browser did not answer {method} within {timeout or self.timeout:g} s") from None
        if "error" in answer:
            raise RuntimeError(f"{method}: {answer['error']}")
        return answer["result"]

    def open(self, url: str) -> None:
        self.call("Page.navigate", {"url": url}, page=True)

    def drain(self, timeout: float | None = None) -> dict:
        """{events: [[browser ms, viewer event]], frames: frames drawn so far, now: browser ms}. Busy when the
        page's thread (the viewer's) does not run the read within `timeout`; the events wait in the page."""
        expression = DRAIN % self._read_events
        result = self.call(
            "Runtime.evaluate", {"expression": expression, "returnByValue": True}, page=True, timeout=timeout
        )
        value = result.get("result", {}).get("value")
        if not value:
            return {"events": [], "frames": 0, "now": 0}
        data = json.loads(value)
        self._read_events += len(data["events"])
        data["events"] = [[ms, _event(e)] for ms, e in data["events"]]
        return data

    def task_seconds(self, timeout: float | None = None) -> float:
        """The page's main-thread busy time so far (s; Chromium's TaskDuration: the viewer's ingestion, its
        frames and the page's scripts), or Busy."""
        metrics = self.call("Performance.getMetrics", page=True, timeout=timeout)["metrics"]
        return next((m["value"] for m in metrics if m["name"] == "TaskDuration"), float("nan"))

    def screenshot(self, path, timeout: float | None = None) -> Path:
        data = self.call("Page.captureScreenshot", {"format": "png"}, page=True, timeout=timeout)["data"]
        path = Path(path)
        path.write_bytes(base64.b64decode(data))
        return path

    def close(self) -> None:
        try:
            self.call("Browser.close")
        except RuntimeError:
            pass
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for f in (self._out, self._in):
            f.close()
        shutil.rmtree(self.profile, ignore_errors=True)
