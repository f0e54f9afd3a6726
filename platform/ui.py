"""``mp3rl ui``: the MLflow UI on 127.0.0.1, in its own process group, stopped together with that group.

``mlflow ui`` forks workers (uvicorn / gunicorn); starting it with ``start_new_session=True`` puts all of them in
one new process group, so a single ``killpg`` stops every one of them and nothing is left listening. One worker
(``--workers 1``) keeps its memory to less than half of the default 4 workers' (figures in docs/benchmarks.md).

MLflow 3.18's UI shows every experiment either as "GenAI" or as "Model training" after one global switch (URL query
``workflowType``, else the browser's local storage, default GenAI: the page opens on "Send your first trace"); the
experiment tag ``mlflow.experimentKind`` that the platform sets is not consulted by this version. So ``mp3rl ui``
prints, for every experiment, the link that opens its runs: ``.../#/experiments/<id>?workflowType=machine_learning``.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from mp3rl.platform.tracking import absolute_tracking_uri


def ui_command(uri: str, host: str, port: int) -> list[str]:
    return [
        sys.executable,
        "-m",
        "mlflow",
        "ui",
        "--backend-store-uri",
        uri,
        "--host",
        host,
        "--port",
        str(port),
        "--workers",
        "1",
    ]


MODEL_TRAINING_QUERY = "workflowType=machine_learning"


def experiment_urls(uri: str, base_url: str) -> list[tuple[str, str]]:
    """``(experiment name, URL opening its runs)`` for every active experiment of the store at ``uri``, newest first."""
    from mp3rl.platform.tracking import client

    exps = client(uri).search_experiments(order_by=["creation_time DESC"])
    return [
        (e.name, f"{base_url}/#/experiments/{e.experiment_id}?{MODEL_TRAINING_QUERY}")
        for e in exps
        if e.name != "Default" or e.experiment_id != "0"
    ]


def stop_group(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """SIGTERM the whole process group of ``proc``, SIGKILL what is left after ``timeout_s``."""
    try:
        pgid = os.getpgid(proc.pid)
    except ProcessLookupError:
        return
    for sig, wait in ((signal.SIGTERM, timeout_s), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(pgid, sig)
        except ProcessLookupError:
            return
        deadline = time.time() + wait
        while time.time() < deadline:
            proc.poll()
            try:
                os.killpg(pgid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.1)


def serve_ui(tracking_uri: str | None, host: str = "127.0.0.1", port: int = 5000) -> int:
    """Run the UI until Ctrl-C / SIGTERM, then stop its process group. Returns the exit status."""
    uri = absolute_tracking_uri(tracking_uri)
    base_url = f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"
    links = experiment_urls(uri, base_url)
    proc = subprocess.Popen(ui_command(uri, host, port), start_new_session=True)
    print(f"mp3rl ui: MLflow UI of {uri} on {base_url} (pid {proc.pid}); Ctrl-C stops it", flush=True)
    for name, url in links:
        print(f"  {name}: {url}", flush=True)
    stopping = {"flag": False}

    def on_signal(signum, frame):
        stopping["flag"] = True

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        while not stopping["flag"] and proc.poll() is None:
            time.sleep(0.2)
    finally:
        stop_group(proc)
        for s, handler in old.items():
            signal.signal(s, handler)
    code = proc.returncode
    print("mp3rl ui: stopped", flush=True)
    return 0 if stopping["flag"] else (code or 1)
