"""A headless Chromium driven over the Chrome DevTools Protocol, for the dashboard tests and the README screenshot.

Debian's ``chromium`` package (``apt-get install -y chromium``) is the browser; the protocol is spoken over its
loopback WebSocket with ``aiohttp`` (an MLflow dependency, so nothing is added to install). Only what the dashboard
checks need: open a page, preset its local storage before the page's scripts run, evaluate JavaScript in it, wait
for a condition, click, take a screenshot. Protocol reference: https://chromedevtools.github.io/devtools-protocol/.
"""

from __future__ import annotations

import asyncio
import base64
import json
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any


def chromium_executable() -> str | None:
    """The Chromium on ``PATH`` (Debian: ``chromium``), or ``None``."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


class HeadlessChromium:
    """One headless Chromium with one page; use as a context manager.

    Args:
        executable: the browser binary; width, height: the window in CSS pixels (screenshots are this size).
    """

    def __init__(self, executable: str, width: int = 1600, height: int = 1000):
        self.executable, self.width, self.height = executable, width, height
        self.profile = Path(tempfile.mkdtemp(prefix="mp3rl-chromium-"))  # a fresh profile: empty local storage
        self.loop = asyncio.new_event_loop()
        self.proc: subprocess.Popen | None = None
        self.ws: Any = None
        self.session: Any = None
        self.next_id = 0

    def __enter__(self) -> HeadlessChromium:
        self.proc = subprocess.Popen(
            [
                self.executable,
                "--headless",
                "--no-sandbox",  # the tests run as root in a container
                "--disable-gpu",
                "--hide-scrollbars",
                "--no-first-run",
                "--remote-debugging-address=127.0.0.1",
                "--remote-debugging-port=0",  # the browser picks a free port and writes it to DevToolsActivePort
                f"--user-data-dir={self.profile}",
                f"--window-size={self.width},{self.height}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        port_file = self.profile / "DevToolsActivePort"
        deadline = time.time() + 60
        while not (port_file.exists() and port_file.read_text().strip()):
            if self.proc.poll() is not None or time.time() > deadline:
                raise RuntimeError(f"{self.executable} did not start its DevTools endpoint")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as answer:
            pages = [t for t in json.load(answer) if t.get("type") == "page"]
        self.loop.run_until_complete(self._connect(pages[0]["webSocketDebuggerUrl"]))
        self.call("Page.enable")
        self.call("Runtime.enable")
        # the page's size exactly (a headless window's inner height is less than --window-size's)
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=self.width,
            height=self.height,
            deviceScaleFactor=1,
            mobile=False,
        )
        return self

    async def _connect(self, url: str) -> None:
        import aiohttp

        self.session = aiohttp.ClientSession()
        self.ws = await self.session.ws_connect(url, max_msg_size=0)  # screenshots are several MB of base64

    def __exit__(self, *exc) -> None:
        try:
            if self.ws is not None:
                self.loop.run_until_complete(self.ws.close())
            if self.session is not None:
                self.loop.run_until_complete(self.session.close())
        finally:
            if self.proc is not None:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=10)
            self.loop.close()
            shutil.rmtree(self.profile, ignore_errors=True)

    # ------------------------------------------------------------------------------------------------ protocol

    def call(self, method: str, timeout_s: float = 60.0, **params) -> dict:
        """Send one protocol command and return its ``result`` (events that arrive meanwhile are dropped)."""
        return self.loop.run_until_complete(asyncio.wait_for(self._call(method, params), timeout_s))

    async def _call(self, method: str, params: dict) -> dict:
        self.next_id += 1
        ident = self.next_id
        await self.ws.send_str(json.dumps({"id": ident, "method": method, "params": params}))
        while True:
            message = json.loads((await self.ws.receive()).data)
            if message.get("id") == ident:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})

    def evaluate(self, expression: str) -> Any:
        """The JSON value of a JavaScript expression in the page (a promise is awaited)."""
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"JavaScript error in {expression[:80]!r}: {result['exceptionDetails']}")
        return result["result"].get("value")

    # ------------------------------------------------------------------------------------------------- actions

    def preset_local_storage(self, items: dict[str, Any]) -> None:
        """Set local-storage keys (JSON values) in every document the page opens from now on, before its scripts."""
        source = "".join(
            f"localStorage.setItem({json.dumps(k)}, {json.dumps(json.dumps(v))});" for k, v in items.items()
        )
        self.call("Page.addScriptToEvaluateOnNewDocument", source=f"try {{ {source} }} catch (e) {{}}")

    def open(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def wait_for(self, expression: str, timeout_s: float = 120.0, poll_s: float = 0.5) -> Any:
        """Evaluate ``expression`` until it is truthy; returns its value, raises ``TimeoutError`` with the last one."""
        deadline = time.time() + timeout_s
        value = None
        while time.time() < deadline:
            value = self.evaluate(expression)
            if value:
                return value
            time.sleep(poll_s)
        raise TimeoutError(f"not true after {timeout_s:.0f} s: {expression} (last value {value!r})")

    def text(self) -> str:
        """The page's visible text (``document.body.innerText``)."""
        return self.evaluate("document.body ? document.body.innerText : ''") or ""

    def screenshot(self, path: str | Path) -> Path:
        """A PNG of the window."""
        data = self.call("Page.captureScreenshot", format="png")["data"]
        Path(path).write_bytes(base64.b64decode(data))
        return Path(path)
