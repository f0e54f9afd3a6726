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
