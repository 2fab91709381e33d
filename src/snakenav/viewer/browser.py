"""Headless Chromium driven over the Chrome DevTools protocol: open a ``view.html``, read the
viewer's state back, collect the page's errors, take screenshots.

Used by the browser tests (``tests/viewer/test_viewer_browser.py``) and by
``python scripts/viewer_screenshots.py`` (the README's pictures), so that what the docs show is
what the test checked.  Needs a Chromium binary (:func:`find_chromium`: ``$SNAKENAV_CHROMIUM``
or ``chromium``/``chromium-browser``/``google-chrome`` on the PATH) and the ``websocket-client``
package.  WebGL runs on SwiftShader (software), so no GPU is needed.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

from ..extras import require
from ..run_folders import atomic_write_bytes

__all__ = ["find_chromium", "HeadlessChromium", "BrowserError", "inspect_view", "set_all_snakes"]


class BrowserError(RuntimeError):
    """Chromium could not be started or the page did not answer."""


def find_chromium() -> str | None:
    """Path of a Chromium binary, or None."""
    env = os.environ.get("SNAKENAV_CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


class HeadlessChromium:
    """One headless Chromium with one page; use as a context manager.

    ``events`` collects the page's console messages, uncaught exceptions and log entries;
    :meth:`errors` returns those at error level.
    """

    def __init__(self, binary: str | None = None, width: int = 1200, height: int = 800, timeout: float = 60.0):
        self.binary = binary or find_chromium()
        if not self.binary:
            raise BrowserError("no Chromium found: install it (Debian: apt-get install chromium) or set "
                               "SNAKENAV_CHROMIUM")
        self.width, self.height, self.timeout = int(width), int(height), float(timeout)
        self.events: list[dict[str, Any]] = []
        self._id = 0
        self._proc = None
        self._ws = None
        self._profile = None

    # -- life cycle -------------------------------------------------------------------------
    def __enter__(self) -> "HeadlessChromium":
        websocket = require("websocket")

        self._profile = tempfile.TemporaryDirectory(prefix="snakenav-chromium-", ignore_cleanup_errors=True)
        args = [self.binary, "--headless=new", "--remote-debugging-port=0", f"--user-data-dir={self._profile.name}",
                f"--window-size={self.width},{self.height}", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                "--ignore-gpu-blocklist", "--no-first-run", "--no-default-browser-check", "--disable-extensions",
                "--disable-background-networking", "--disable-component-update", "--mute-audio",
                "--hide-scrollbars", "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
                "--disable-backgrounding-occluded-windows", "--disable-dev-shm-usage", "about:blank"]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            args.insert(1, "--no-sandbox")  # Chromium refuses to run as root with its sandbox
        self._proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        port_file = Path(self._profile.name) / "DevToolsActivePort"
        deadline = time.monotonic() + self.timeout
        while not port_file.is_file() or not port_file.read_text().strip():
            if self._proc.poll() is not None:
                err = self._proc.stderr.read().decode(errors="replace")[-2000:]
                raise BrowserError(f"{self.binary} exited with status {self._proc.returncode}: {err}")
            if time.monotonic() > deadline:
                self.close()
                raise BrowserError(f"{self.binary} did not open its DevTools port within {self.timeout:g} s")
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as resp:
            pages = [t for t in json.loads(resp.read()) if t.get("type") == "page"]
        if not pages:
            self.close()
            raise BrowserError("Chromium has no page target")
        self._ws = websocket.create_connection(pages[0]["webSocketDebuggerUrl"], timeout=self.timeout,
                                               suppress_origin=True)
        for method in ("Runtime.enable", "Log.enable", "Page.enable", "Network.enable"):
            self.send(method)
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._ws is not None:
            try:
                self._ws.close()
            except Exception:  # noqa: BLE001
                pass
            self._ws = None
        if self._proc is not None:
            self._proc.terminate()
            try:
                self._proc.wait(10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            self._proc.stderr.close()
            self._proc = None
        if self._profile is not None:
            self._profile.cleanup()
            self._profile = None

    # -- protocol ---------------------------------------------------------------------------
    def send(self, method: str, **params) -> dict[str, Any]:
        """Call one DevTools method and return its result (events seen meanwhile are kept)."""
        self._id += 1
        my = self._id
        self._ws.send(json.dumps({"id": my, "method": method, "params": params}))
        while True:
            msg = json.loads(self._ws.recv())
            if msg.get("id") == my:
                if "error" in msg:
                    raise BrowserError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg)

    def evaluate(self, expression: str, await_promise: bool = True) -> Any:
        """Value of a JavaScript expression in the page (JSON-serialisable values)."""
        res = self.send("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=await_promise)
        if "exceptionDetails" in res:
            d = res["exceptionDetails"]
            raise BrowserError(f"page raised: {d.get('exception', {}).get('description') or d.get('text')}")
        return res.get("result", {}).get("value")

    def open(self, path: str | Path, ready: str = "window.snakenavViewer && window.snakenavViewer.ready",
             timeout: float | None = None) -> float:
        """Open a local file and wait until ``ready`` is true; returns the seconds it took."""
        url = Path(path).resolve().as_uri()
        # mark the current document, so that its own 'ready' is not taken for the new page's
        self.evaluate("window.__snakenavLeaving = true")
        t0 = time.perf_counter()
        self.send("Page.navigate", url=url)
        deadline = t0 + (timeout or self.timeout)
        while True:
            try:
                if self.evaluate(f"!window.__snakenavLeaving && Boolean({ready})"):
                    return time.perf_counter() - t0
            except BrowserError:
                pass  # the page is still being replaced
            if time.perf_counter() > deadline:
                raise BrowserError(f"{url} was not ready within {timeout or self.timeout:g} s; page errors: "
                                   f"{self.errors()}")
            time.sleep(0.02)

    def errors(self) -> list[str]:
        """The page's errors so far: uncaught exceptions, console.error, error log entries."""
        out = []
        for ev in self.events:
            m, p = ev["method"], ev.get("params", {})
            if m == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                out.append(d.get("exception", {}).get("description") or d.get("text", "exception"))
            elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description", ""))) for a in p.get("args", [])))
            elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(p["entry"].get("text", ""))
        return out

    def requests(self) -> list[str]:
        """URLs of every request the page made so far (the page itself included)."""
        return [ev["params"]["request"]["url"] for ev in self.events if ev["method"] == "Network.requestWillBeSent"]

    def screenshot(self, path: str | Path | None = None) -> bytes:
        """PNG of the page (written to ``path`` when given)."""
        data = base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])
        if path is not None:
            atomic_write_bytes(path, data)
        return data


_SCRUB_TO = """(() => {
  const s = document.getElementById("scrub");
  s.value = String(%s);
  s.dispatchEvent(new Event("input"));
  return Number(s.value);
})()"""

_SELECT = """(() => {
  const e = document.getElementById(%s);
  e.value = %s;
  e.dispatchEvent(new Event("change"));
})()"""

_NEXT_FRAME = "new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))"


def inspect_view(browser: HeadlessChromium, page: str | Path, radius: str | None = None,
                 view: str | None = None, screenshot: str | Path | None = None) -> dict[str, Any]:
    """Open a ``view.html``, read its state, scrub to the last frame through the time slider and
    read the drawn heads back.  The code path of the browser test and of the README's pictures.

    Returns: ``load_s`` (navigation to ready [s]), ``load_ms_page`` (the page's own
    performance.now() at ready), ``n_snakes``, ``drawn``, ``frames``, ``errors`` (the page's
    and the browser's), ``png_start`` / ``png_end`` (screenshots at the first and last frame),
    ``heads_end`` (S, 3) [m] (the head balls' positions), ``time_text``, ``status_end``.
    """
    load_s = browser.open(page)
    out: dict[str, Any] = {"load_s": load_s}
    v = "window.snakenavViewer"
    out["load_ms_page"] = browser.evaluate(f"{v}.loadMs")
    out["n_snakes"] = browser.evaluate(f"{v}.nSnakes")
    out["frames"] = browser.evaluate(f"{v}.frames")
    out["drawn"] = browser.evaluate(f"{v}.drawnSnakes()")
    if radius is not None:
        browser.evaluate(_SELECT % (json.dumps("thick"), json.dumps(str(radius))))
    if view is not None:
        browser.evaluate(f"{v}.viewAll({json.dumps(view)})")
    browser.evaluate(_NEXT_FRAME)
    out["png_start"] = browser.screenshot()
    browser.evaluate(_SCRUB_TO % "document.getElementById('scrub').max")
    browser.evaluate(_NEXT_FRAME)
    out["frame_end"] = browser.evaluate(f"{v}.frame")
    out["heads_end"] = browser.evaluate(f"{v}.headPositions()")
    out["time_text"] = browser.evaluate(f"{v}.timeText()")
    out["status_end"] = browser.evaluate(f"{v}.statusTexts()")
    out["png_end"] = browser.screenshot(screenshot)
    out["errors"] = list(browser.evaluate(f"{v}.errors")) + browser.errors()
    return out


def set_all_snakes(browser: HeadlessChromium, on: bool) -> int:
    """Click the panel's 'all' or 'none' button; returns the number of snakes drawn after it."""
    browser.evaluate(f"document.getElementById({json.dumps('all' if on else 'none')}).click()")
    browser.evaluate(_NEXT_FRAME)
    return browser.evaluate("window.snakenavViewer.drawnSnakes()")
