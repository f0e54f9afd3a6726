"""The MLflow dashboard: experiments are model-training experiments and ``mp3rl ui`` links each
experiment's runs page; the ``full`` test opens that page in headless Chromium and finds every run on it."""

from __future__ import annotations

import json
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def test_experiments_are_model_training_and_ui_links_their_runs(tmp_path, monkeypatch):
    from mlflow.tracking import MlflowClient

    from mp3rl.platform.tracking import EXPERIMENT_KIND, EXPERIMENT_KIND_TAG, ensure_experiment
    from mp3rl.platform.ui import experiment_urls

    monkeypatch.setenv("MLFLOW_ALLOW_FILE_STORE", "true")  # the file store: no database migrations in the default run
    uri = (tmp_path / "mlruns").as_uri()
    raw = MlflowClient(uri)
    exp_id = ensure_experiment(uri, "sweep-a")
    assert raw.get_experiment(exp_id).tags[EXPERIMENT_KIND_TAG] == EXPERIMENT_KIND == "custom_model_development"
    old = raw.create_experiment("written-before-the-tag")  # an older store's experiment gets the tag on reuse
    assert EXPERIMENT_KIND_TAG not in raw.get_experiment(old).tags
    assert ensure_experiment(uri, "written-before-the-tag") == old
    assert raw.get_experiment(old).tags[EXPERIMENT_KIND_TAG] == EXPERIMENT_KIND
    links = dict(experiment_urls(uri, "http://127.0.0.1:5000"))
    assert links["sweep-a"] == f"http://127.0.0.1:5000/#/experiments/{exp_id}?workflowType=machine_learning"
    assert set(links) == {"sweep-a", "written-before-the-tag"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _visible_text(html: str) -> str:
    html = re.sub(r"<script.*?</script>|<style.*?</style>", " ", html, flags=re.S)
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", " ", html))


@pytest.mark.full  # the MLflow UI (~1.6 GB, a minute to start) and a headless browser
def test_ui_experiment_page_lists_the_runs_in_chromium(tmp_path):
    browser = shutil.which("chromium")
    if browser is None:
        pytest.fail("needs Debian's chromium (apt-get install -y chromium): a full run must not skip this check")
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    made = subprocess.run(
        [sys.executable, str(HERE / "dashboard_store.py"), uri],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=600,
    )
    assert made.returncode == 0, made.stderr[-3000:]
    store = json.loads(made.stdout.strip().splitlines()[-1])
    port = _free_port()
    exe = Path(sys.executable).parent / "mp3rl"
    ui = subprocess.Popen(
        [str(exe), "ui", "--port", str(port), "--tracking-uri", uri],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: list[str] = []
    try:
        url = None
        while url is None:  # the link mp3rl ui prints for the experiment
            line = ui.stdout.readline()
            assert line, "mp3rl ui ended: " + "".join(lines)
            lines.append(line)
            if line.strip().startswith("dashboard-demo: "):
                url = line.strip().split(": ", 1)[1]
        assert url == f"http://127.0.0.1:{port}/#/experiments/{store['experiment_id']}?workflowType=machine_learning"
        deadline = time.time() + 300
        while True:
            try:
                if b"OK" in urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2).read():
                    break
            except OSError:
                pass
            assert time.time() < deadline and ui.poll() is None, "".join(lines)
            time.sleep(1.0)
        flags = [
            browser,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--hide-scrollbars",
            "--window-size=1400,900",
            "--virtual-time-budget=30000",
        ]
        dom = subprocess.run(flags + ["--dump-dom", url], capture_output=True, text=True, timeout=300).stdout
        text = _visible_text(dom)
        missing = [name for name in store["run_names"] if name not in text]
        assert not missing, f"runs not on the experiment page: {missing}; page text: {text[:2000]}"
        assert "Send your first trace" not in text  # not the GenAI onboarding
        shot = tmp_path / "mlflow-runs.png"
        subprocess.run(flags + [f"--screenshot={shot}", url], capture_output=True, timeout=300)
        assert shot.stat().st_size > 10_000
        print(f"screenshot: {shot}")
    finally:
        ui.send_signal(signal.SIGINT)
        try:
            ui.wait(timeout=60)
        except subprocess.TimeoutExpired:
            ui.kill()
