"""``mp3rl ui`` in a headless Chromium: the links it prints, the pages they open, and the README's screenshots.

As a script it makes ``docs/img/mlflow-runs.png`` (chart view) and ``docs/img/mlflow-runs-table.png`` (runs table)
from a sweep that has run, by default the demo's (``make demo`` writes it to ``mlflow.db`` in the current folder)::

    make demo
    .venv/bin/python tests/platform/dashboard_screenshot.py --sweep demo --out-dir docs/img

It needs Debian's ``chromium`` (``apt-get install -y chromium``). The pages are taken as a user sees them after
closing MLflow's Assistant panel once (MLflow 3.18 opens it by itself on the first visit of a local server; the
browser then remembers it closed), in a fresh browser profile otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from headless_chromium import HeadlessChromium, chromium_executable  # noqa: E402

#: local storage of a user who closed the Assistant panel once (MLflow's keys: ``<key>_v<version>``)
ASSISTANT_CLOSED = {"mlflow.assistant.fab.autoOpenedOnFirstLoad_v1": True, "mlflow.assistant.panelOpen_v1": False}
#: JavaScript: how many plotly charts of the chart view have drawn data
DRAWN_CHARTS = "Array.from(document.querySelectorAll('.js-plotly-plot')).filter(p => (p.data || []).length).length"
#: JavaScript: the runs table's column ids, left to right
TABLE_COLUMNS = (
    "Array.from(document.querySelectorAll('.ag-header-cell[col-id]')).sort((a, b) => "
    "a.getBoundingClientRect().left - b.getBoundingClientRect().left).map(e => e.getAttribute('col-id'))"
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def running_ui(uri: str, cwd: Path, sweeps: list[str], startup_s: float = 300.0) -> Iterator[dict]:
    """``mp3rl ui --tracking-uri uri`` (``mp3rl ui ... SWEEP`` if ``sweeps`` is one name) until the block ends, then
    Ctrl-C, as a user stops it. Its output is read all along (a full pipe would stall the server).

    Yields ``{"links": {sweep: {"charts": URL, "table": URL}}, "output": [lines so far]}`` once ``/health``
    answers; raises ``RuntimeError`` with the output if a sweep of ``sweeps`` gets no link or the UI does not start.
    """
    port = free_port()
    exe = Path(sys.executable).parent / "mp3rl"
    command = [str(exe), "ui", "--port", str(port), "--tracking-uri", uri] + (sweeps if len(sweeps) == 1 else [])
    ui = subprocess.Popen(command, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(ui.stdout.readline, "")), daemon=True)
    reader.start()
    try:
        deadline = time.time() + startup_s
        while True:
            try:
                if b"OK" in urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2).read():
                    break
            except OSError:
                pass
            if time.time() > deadline or ui.poll() is not None:
                raise RuntimeError("mp3rl ui did not answer /health: " + "".join(lines))
            time.sleep(1.0)
        links: dict[str, dict[str, str]] = {}
        for line in list(lines):  # "  NAME: URL" (charts) and "  NAME (table): URL", printed before the server starts
            name, sep, url = line.strip().partition(": ")
            if sep and url.startswith("http://127.0.0.1"):
                table = name.endswith(" (table)")
                links.setdefault(name.removesuffix(" (table)"), {})["table" if table else "charts"] = url
        missing = [s for s in sweeps if len(links.get(s, {})) != 2]
        if missing:
            raise RuntimeError(f"mp3rl ui printed no links for {missing}: " + "".join(lines))
        yield {"links": links, "output": lines}
    finally:
        ui.send_signal(signal.SIGINT)
        try:
            ui.wait(timeout=60)
        except subprocess.TimeoutExpired:
            ui.kill()
            ui.wait(timeout=10)
        reader.join(timeout=10)


def open_charts(browser: HeadlessChromium, url: str, charts: int, timeout_s: float = 180.0) -> None:
    """Open a chart-view link and wait until ``charts`` charts have drawn their lines."""
    browser.open(url)
    browser.wait_for(f"{DRAWN_CHARTS} >= {charts}", timeout_s)
    time.sleep(2.0)  # the legend and the min-max bands are drawn after the lines


def open_table(browser: HeadlessChromium, url: str, columns: int, timeout_s: float = 180.0) -> None:
    """Open a table link and wait until the table shows at least ``columns`` columns and its rows."""
    browser.open(url)
    browser.wait_for(
        f"{TABLE_COLUMNS}.length >= {columns} && document.querySelectorAll('.ag-row').length > 0", timeout_s
    )
    time.sleep(1.0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tracking-uri", default="sqlite:///mlflow.db", help="the sweep's store (default the demo's)")
    parser.add_argument("--sweep", default="demo")
    parser.add_argument("--out-dir", default="docs/img", type=Path)
    parser.add_argument("--size", default="1600x1000", help="window WIDTHxHEIGHT in CSS pixels")
    args = parser.parse_args(argv)
    browser_exe = chromium_executable()
    if browser_exe is None:
        print("dashboard_screenshot: needs Chromium (apt-get install -y chromium)", file=sys.stderr)
        return 2
    width, height = (int(v) for v in args.size.split("x"))
    uri = args.tracking_uri
    if uri.startswith("sqlite:///") and not uri.startswith("sqlite:////"):
        uri = "sqlite:///" + str(Path(uri[len("sqlite:///") :]).resolve())
    args.out_dir.mkdir(parents=True, exist_ok=True)
    with running_ui(uri, Path.cwd(), [args.sweep]) as ui, HeadlessChromium(browser_exe, width, height) as browser:
        links = ui["links"][args.sweep]
        browser.preset_local_storage(ASSISTANT_CLOSED)
        open_charts(browser, links["charts"], charts=1)
        charts_png = browser.screenshot(args.out_dir / "mlflow-runs.png")
        open_table(browser, links["table"], columns=6)
        table_png = browser.screenshot(args.out_dir / "mlflow-runs-table.png")
    print(f"dashboard_screenshot: {charts_png} ({links['charts']}), {table_png} ({links['table']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
