"""A headless Chromium driven over the DevTools protocol: open a page, wait, take a screenshot.

Used by the viewer's tests and benchmark (and by anyone who wants a picture of `ovrecon view`
without a desktop). It needs Debian's ``chromium`` package (``scripts/system-deps.sh --test``
installs it where it is root) and the ``websockets`` client that viser already depends on.
Software WebGL (SwiftShader) renders the page, so no GPU or display is needed.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

from ovrecon.errors import OvreconError

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "chrome")


class BrowserError(OvreconError, RuntimeError):
    """Headless Chromium is missing, did not start, or the page did not answer."""


def find_chromium() -> str | None:
    """Return the path of a Chromium executable ($OVRECON_CHROMIUM first), or None."""
    explicit = os.environ.get("OVRECON_CHROMIUM")
    if explicit:
        return explicit if Path(explicit).is_file() else None
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


class HeadlessPage:
    """One page of a headless Chromium started for it; a context manager that stops the browser on exit.

    Example::

        with HeadlessPage(width=1280, height=720) as page:
            page.goto("http://127.0.0.1:8080")
            png = page.screenshot()
    """

    def __init__(self, width: int = 1280, height: int = 720, executable: str | None = None, timeout: float = 30.0):
        self.width, self.height, self.timeout = int(width), int(height), float(timeout)
        self.executable = executable or find_chromium()
        if self.executable is None:
            raise BrowserError("no Chromium found (apt-get install chromium, or set $OVRECON_CHROMIUM)")
        self._ids = itertools.count(1)
        self._proc = None
        self._ws = None
        self._session = None
        self._profile = None

    # Lifecycle ---------------------------------------------------------------------------
    def __enter__(self) -> "HeadlessPage":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self) -> None:
        """Start Chromium with a fresh profile and attach to a blank page."""
        from websockets.sync.client import connect

        self._profile = tempfile.mkdtemp(prefix="ovrecon-chromium-")
        args = [self.executable, "--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--no-first-run",
                "--no-default-browser-check", "--disable-extensions", "--disable-background-networking",
                "--disable-sync", "--mute-audio", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                "--ignore-gpu-blocklist", f"--window-size={self.width},{self.height}",
                "--remote-debugging-port=0", "--remote-debugging-address=127.0.0.1",
                f"--user-data-dir={self._profile}", "about:blank"]
        self._proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
        port_file = Path(self._profile) / "DevToolsActivePort"
        deadline = time.monotonic() + self.timeout
        while not (port_file.is_file() and len(port_file.read_text().split()) >= 2):
            if self._proc.poll() is not None:
                err = self._proc.stderr.read().decode(errors="replace").strip().splitlines()
                self.close()
                raise BrowserError(f"{self.executable} exited with {self._proc.returncode}: "
                                   f"{err[-1] if err else 'no message'}")
            if time.monotonic() > deadline:
                self.close()
                raise BrowserError(f"{self.executable} did not open its DevTools port in {self.timeout:g} s")
            time.sleep(0.05)
        port, path = port_file.read_text().split()[:2]
        self._ws = connect(f"ws://127.0.0.1:{port}{path}", max_size=64 * 1024 * 1024, open_timeout=self.timeout)
        target = self.send("Target.createTarget", url="about:blank", session=False)["targetId"]
        self._session = self.send("Target.attachToTarget", targetId=target, flatten=True, session=False)["sessionId"]
        self.send("Page.enable")
        self.send("Runtime.enable")
        self.send("Emulation.setDeviceMetricsOverride", width=self.width, height=self.height,
                  deviceScaleFactor=1, mobile=False)

    def close(self) -> None:
        """Stop the browser and remove its profile (idempotent)."""
        if self._ws is not None:
            try:
                self._ws.close()
            except Exception:  # the browser may already be gone
                pass
            self._ws = None
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(5)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait(5)
        if self._proc is not None and self._proc.stderr is not None:
            self._proc.stderr.close()
        self._proc = None
        if self._profile:
            shutil.rmtree(self._profile, ignore_errors=True)
            self._profile = None

    # Protocol ----------------------------------------------------------------------------
    def send(self, method: str, session: bool = True, **params) -> dict:
        """Send one DevTools command and return its result (events in between are dropped)."""
        if self._ws is None:
            raise BrowserError("the browser is not running")
        msg_id = next(self._ids)
        message = {"id": msg_id, "method": method, "params": params}
        if session and self._session:
            message["sessionId"] = self._session
        self._ws.send(json.dumps(message))
        deadline = time.monotonic() + self.timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise BrowserError(f"DevTools: no answer to {method} in {self.timeout:g} s")
            try:
                reply = json.loads(self._ws.recv(timeout=remaining))
            except TimeoutError:
                continue
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise BrowserError(f"DevTools {method}: {reply['error'].get('message', reply['error'])}")
                return reply.get("result", {})

    def goto(self, url: str) -> None:
        """Navigate to `url` (returns once the navigation is committed, not when the page has rendered)."""
        result = self.send("Page.navigate", url=url)
        if result.get("errorText"):
            raise BrowserError(f"{url}: {result['errorText']}")

    def evaluate(self, expression: str):
        """Return the value of a JavaScript expression in the page (awaited when it is a promise)."""
        result = self.send("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise BrowserError(f"page script failed: {result['exceptionDetails'].get('text', '')}")
        return result.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout: float | None = None, interval: float = 0.1):
        """Poll a JavaScript expression until it is truthy; return its value or raise BrowserError."""
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        error = ""
        while True:
            try:
                value = self.evaluate(expression)
            except BrowserError as exc:  # between documents (document.body is null while a page loads)
                value, error = None, f" (last: {exc})"
            if value:
                return value
            if time.monotonic() > deadline:
                raise BrowserError(f"page: {expression!r} still false after {timeout or self.timeout:g} s{error}")
            time.sleep(interval)

    def screenshot(self) -> bytes:
        """Return a PNG of the viewport."""
        data = self.send("Page.captureScreenshot", format="png")["data"]
        return base64.b64decode(data)
