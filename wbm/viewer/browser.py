"""A minimal headless-Chromium client over the DevTools protocol (screenshots of a page).

Used by the browser test and to make the docs' screenshot of `wbm view`. It
starts Debian's `chromium` with the flags that work as root on a machine
without a GPU (WebGL then runs on SwiftShader), finds the page's DevTools
websocket, and speaks the protocol with `websockets` (a viser dependency).
Why not `chromium --screenshot`: it captures before viser's page has drawn
anything unless given a long `--virtual-time-budget`; a screenshot taken over
the protocol after waiting for the scene is reliable.
"""

from __future__ import annotations

import base64
import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import threading
import time
import urllib.request

from wbm.errors import WbmError
from wbm.fileio import atomic_write_bytes

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
# The flags that work headless as root here (see the env notes); SwiftShader
# gives WebGL without a GPU.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--hide-scrollbars",
    "--mute-audio",
)


class BrowserError(WbmError, RuntimeError):
    """Chromium did not start, or the page did not answer."""


def find_chromium() -> str | None:
    """Path of a Chromium executable, or None."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def require_chromium() -> str:
    """The Chromium executable, or a `BrowserError` saying what to install (checked before a server starts)."""
    exe = find_chromium()
    if exe is None:
        raise BrowserError(f"no Chromium found (looked for {', '.join(CHROMIUM_NAMES)}); on Debian: apt-get install chromium")
    return exe


class HeadlessChromium:
    """One headless Chromium with one page; use as a context manager.

    Args:
      width, height: viewport in pixels.
      timeout: seconds to wait for Chromium to start and for each command.
      max_lifetime: Chromium runs under coreutils `timeout` (when present), so a
        crashed caller never leaves it running longer than this.
    """

    def __init__(self, width: int = 1280, height: int = 800, timeout: float = 30.0, max_lifetime: float = 600.0) -> None:
        exe = require_chromium()
        self.timeout = timeout
        self._profile = tempfile.mkdtemp(prefix="wbm-chromium-")
        guard = ["timeout", "-k", "5", str(int(max_lifetime))] if shutil.which("timeout") else []
        args = [*guard, exe, *CHROMIUM_FLAGS, f"--user-data-dir={self._profile}", f"--window-size={width},{height}", "--remote-debugging-port=0", "about:blank"]
        # Own session: closing ends Chromium's whole process group (its zygote, GPU and renderer processes).
        self._proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
        self._next_id = 0
        self._ws = None
        self.events: list[str] = []  # names of the DevTools events received so far
        try:
            port = self._read_devtools_port()
            self._ws = self._connect_page(port)
            self.call("Page.enable")
            self.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)
        except BaseException:
            self.close()
            raise

    def _read_devtools_port(self) -> int:
        """Chromium prints `DevTools listening on ws://127.0.0.1:PORT/...` on stderr."""
        found: list[int] = []
        lines: list[str] = []

        def reader() -> None:
            for line in self._proc.stderr:  # keeps draining stderr afterwards (no pipe stall)
                lines.append(line)
                m = re.search(r"DevTools listening on ws://[^:]+:(\d+)/", line)
                if m and not found:
                    found.append(int(m.group(1)))

        threading.Thread(target=reader, daemon=True).start()
        deadline = time.monotonic() + self.timeout
        while not found and time.monotonic() < deadline:
            if self._proc.poll() is not None:
                raise BrowserError(f"chromium exited with status {self._proc.returncode}: {''.join(lines)[-2000:]}")
            time.sleep(0.05)
        if not found:
            raise BrowserError(f"chromium printed no DevTools port within {self.timeout:.0f} s: {''.join(lines)[-2000:]}")
        return found[0]

    def _connect_page(self, port: int):
        from websockets.sync.client import connect

        deadline = time.monotonic() + self.timeout
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as resp:
                    targets = json.loads(resp.read())
                pages = [t for t in targets if t.get("type") == "page"]
                if pages:
                    return connect(pages[0]["webSocketDebuggerUrl"], max_size=None, open_timeout=self.timeout)
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise BrowserError(f"no page target on the DevTools port {port} within {self.timeout:.0f} s")
            time.sleep(0.1)

    def call(self, method: str, **params):
        """Send one DevTools command and return its result (events that arrive meanwhile are kept in `events`)."""
        self._next_id += 1
        msg_id = self._next_id
        self._ws.send(json.dumps({"id": msg_id, "method": method, "params": params}))
        deadline = time.monotonic() + self.timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise BrowserError(f"DevTools {method}: no answer within {self.timeout:.0f} s")
            reply = json.loads(self._ws.recv(timeout=remaining))
            if "method" in reply:
                self.events.append(reply["method"])
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise BrowserError(f"DevTools {method}: {reply['error']}")
                return reply.get("result", {})

    def navigate(self, url: str) -> None:
        """Load `url` and wait for its load event (a screenshot taken while the page
        changes documents fails with "Not attached to an active page")."""
        self.events.clear()
        self.call("Page.navigate", url=url)
        deadline = time.monotonic() + self.timeout
        while "Page.loadEventFired" not in self.events:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise BrowserError(f"{url}: no load event within {self.timeout:.0f} s")
            reply = json.loads(self._ws.recv(timeout=remaining))
            if "method" in reply:
                self.events.append(reply["method"])

    def evaluate(self, expression: str):
        """Value of a JavaScript expression in the page."""
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        return result.get("result", {}).get("value")

    def screenshot_png(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        if self._ws is not None:
            try:
                self._ws.close()
            except Exception:
                pass
            self._ws = None
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self._proc.pid, sig)  # the group this object started (start_new_session)
            except ProcessLookupError:
                break
            try:
                self._proc.wait(timeout=10)
                break
            except subprocess.TimeoutExpired:
                continue
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> "HeadlessChromium":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def png_to_array(png: bytes):
    """`(H, W, 3)` uint8 pixels of a PNG (Pillow)."""
    import io

    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


# viser warns in a notification (role "alert") when WebGL runs in software, as it does here. Installed before
# the page loads, it hides the notice whenever it appears, so that one settled screenshot is the answer: hiding it
# after the scene had settled needed a second settling round (5 s of a 37-s `--browser-screenshot`, 2026-12-24;
# most of the rest is software WebGL's first draw of the meshes: one screenshot of 12-15 s on the 2-core CPU).
HIDE_SOFTWARE_GL_NOTICE = """
(() => {
  const hide = () => document.querySelectorAll('[role="alert"]').forEach(e => {
    if (e.textContent.includes('Software WebGL')) e.style.display = 'none';
  });
  new MutationObserver(hide).observe(document, {childList: true, subtree: true, characterData: true});
})();
"""


def wait_for_stable_page(browser: HeadlessChromium, timeout: float = 120.0, settle: int = 3, interval: float = 0.5) -> bytes:
    """The page's PNG once `settle` consecutive screenshots, `interval` s apart, are identical
    and show more than the blank background (viser streams meshes after the load event, and
    SwiftShader draws slowly, so a single early screenshot can miss the scene)."""
    deadline = time.monotonic() + timeout
    last, same = None, 0
    while time.monotonic() < deadline:
        png = browser.screenshot_png()
        pixels = png_to_array(png)
        drawn = (pixels.min(axis=-1) < 200).mean() > 0.002  # something darker than viser's near-white
        same = same + 1 if (last is not None and png == last and drawn) else 0
        if same >= settle - 1:
            return png
        last = png
        time.sleep(interval)
    raise BrowserError(f"the page did not settle within {timeout:.0f} s (still changing or blank)")


def save_browser_screenshot(viewer, path, frame: int = 0, width: int = 1280, height: int = 800, timeout: float = 120.0):
    """What a browser shows of `viewer` (a `wbm.viewer.server.ViewerServer`) at timeline `frame`:
    opens its page in headless Chromium, waits for the scene to settle, writes the PNG
    atomically and returns its path."""
    import pathlib

    path = pathlib.Path(path)
    if path.suffix.lower() != ".png":
        raise BrowserError(f"{path}: --browser-screenshot writes a .png, got '{path.suffix}'")
    viewer.show_frame(frame)
    with HeadlessChromium(width, height, timeout=60.0) as browser:
        # a notice about the headless browser, not about the scene
        browser.call("Page.addScriptToEvaluateOnNewDocument", source=HIDE_SOFTWARE_GL_NOTICE)
        browser.navigate(viewer.url)
        png = wait_for_stable_page(browser, timeout=timeout)
    atomic_write_bytes(path, png)
    return path
