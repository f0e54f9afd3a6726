"""``mp3rl ui``: serves the MLflow UI on 127.0.0.1 and, on SIGTERM/SIGINT, stops its whole process group."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import psutil
import pytest


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.full  # ~1.6 GB and a minute of start-up: not in the default run
def test_ui_starts_on_localhost_and_stops_its_group(workdir):
    port = _free_port()
    exe = Path(sys.executable).parent / "mp3rl"
    proc = subprocess.Popen(
        [str(exe), "ui", "--port", str(port)], cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    group = None
    try:
        deadline = time.time() + 180
        body = None
        while time.time() < deadline and body is None:
            assert proc.poll() is None, proc.stdout.read()
            try:
                body = urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2).read().decode()
            except OSError:
                time.sleep(1.0)
        assert body is not None and "OK" in body
        children = psutil.Process(proc.pid).children(recursive=True)
        assert children, "the UI server runs as a child process"
        group = os.getpgid(children[0].pid)
        assert group != os.getpgid(proc.pid)  # its own process group
        listening = [
            c
            for c in psutil.net_connections("tcp")
            if c.laddr and c.laddr.port == port and c.status == psutil.CONN_LISTEN
        ]
        assert listening and all(c.laddr.ip == "127.0.0.1" for c in listening)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    time.sleep(0.5)
    left = [p for p in psutil.process_iter() if _in_group(p, group)]
    assert left == [], f"processes of the UI group still alive: {left}"


def _in_group(proc: psutil.Process, group: int | None) -> bool:
    try:
        return group is not None and os.getpgid(proc.pid) == group and proc.status() != psutil.STATUS_ZOMBIE
    except (ProcessLookupError, psutil.Error):
        return False


def test_open_waits_for_the_ui_then_opens_the_link(monkeypatch):
    """``mp3rl ui --open``: the browser is asked only once ``/health`` answers, and for the link given."""
    import http.server
    import threading
    import webbrowser

    from mp3rl.platform.ui import _open_when_up

    class Health(http.server.BaseHTTPRequestHandler):
        up = threading.Event()

        def do_GET(self):
            self.send_response(200 if self.up.is_set() else 503)
            self.end_headers()
            self.wfile.write(b"OK")

        def log_message(self, *args):
            pass

    server = http.server.HTTPServer(("127.0.0.1", 0), Health)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{server.server_address[1]}"
    opened: list[tuple[str, float]] = []
    monkeypatch.setattr(webbrowser, "open", lambda url: opened.append((url, time.time())) or True)

    class Running:  # the UI process, still running
        def poll(self):
            return None

    threading.Timer(1.5, Health.up.set).start()
    started = time.time()
    try:
        _open_when_up(base, base + "/#/experiments/1/runs?viewStateShareKey=mp3rl", Running(), timeout_s=30)
    finally:
        server.shutdown()
    assert [url for url, _ in opened] == [base + "/#/experiments/1/runs?viewStateShareKey=mp3rl"]
    assert opened[0][1] - started >= 1.5  # not before the server answered 200
