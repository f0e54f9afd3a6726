"""The MLflow dashboard: experiments are model-training experiments, ``mp3rl ui`` writes mp3rl's view on each
sweep's experiment (tag ``mlflow.sharedViewState.mp3rl``) and prints the links that open it; the view's keys are the
ones the installed MLflow UI reads. The ``full`` test opens the links in headless Chromium on a demo-sized store and
reads from the rendered page the model-training workflow, the table's columns, the learning curves grouped by
label over env steps, and a running sweep's curve growing without a reload."""

from __future__ import annotations

import json
import math
import re
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
BASE = "http://127.0.0.1:5000"

COLUMNS = [
    "tags.`mp3rl.label`",
    "tags.`mp3rl.task`",
    "tags.`mp3rl.seed`",
    "metrics.`env_steps`",
    "metrics.`eval/return`",
    "metrics.`eval/success_rate`",
]


def _file_store(tmp_path, monkeypatch) -> str:
    monkeypatch.setenv("MLFLOW_ALLOW_FILE_STORE", "true")  # the file store: no database migrations in the default run
    return (tmp_path / "mlruns").as_uri()


def _add_run(uri: str, exp_id: str, label: str, task: str, seed: int) -> None:
    from mlflow.tracking import MlflowClient

    run = MlflowClient(uri).create_run(
        exp_id, tags={"mp3rl.label": label, "mp3rl.task": task, "mp3rl.seed": str(seed)}, run_name=f"{label}/{task}"
    )
    MlflowClient(uri).log_metric(run.info.run_id, "eval/return", -1.0, step=1000)


def test_experiments_are_model_training_and_ui_writes_the_view_it_links(tmp_path, monkeypatch):
    from mlflow.tracking import MlflowClient

    from mp3rl.platform.tracking import EXPERIMENT_KIND, EXPERIMENT_KIND_TAG, ensure_experiment
    from mp3rl.platform.ui import VIEW_TAG, prepare_views

    uri = _file_store(tmp_path, monkeypatch)
    raw = MlflowClient(uri)
    one = ensure_experiment(uri, "sweep-a")
    assert raw.get_experiment(one).tags[EXPERIMENT_KIND_TAG] == EXPERIMENT_KIND == "custom_model_development"
    old = raw.create_experiment("written-before-the-tag")  # an older store's experiment gets the tag on reuse
    assert EXPERIMENT_KIND_TAG not in raw.get_experiment(old).tags
    assert ensure_experiment(uri, "written-before-the-tag") == old
    assert raw.get_experiment(old).tags[EXPERIMENT_KIND_TAG] == EXPERIMENT_KIND
    for seed in (0, 1):
        _add_run(uri, one, "MP3-BB", "mp3rl/BoxPushingDense-v0", seed)
        _add_run(uri, old, "PPO", "mp3rl/BoxPushingDense-v0", seed)
    _add_run(uri, old, "PPO", "mp3rl/Reacher5dSparse-v0", 0)  # a second task in this sweep

    links = dict(prepare_views(uri, BASE))
    runs = f"{BASE}/#/experiments/{one}/runs?workflowType=machine_learning&viewStateShareKey=mp3rl"
    assert links["sweep-a"] == {"charts": runs + "&compareRunsMode=CHART", "table": runs}
    assert set(links) == {"sweep-a", "written-before-the-tag"}  # not MLflow's Default experiment

    view = json.loads(raw.get_experiment(one).tags[VIEW_TAG])
    assert view["selectedColumns"] == COLUMNS
    assert view["groupBy"] == {
        "aggregateFunction": "average",
        "groupByKeys": [{"mode": "tag", "groupByData": "mp3rl.label"}],
    }
    assert view["runsHiddenMode"] == "SHOW_ALL"  # MLflow's default draws the first 10 runs only
    assert view["globalLineChartConfig"]["xAxisKey"] == "metric"
    assert view["globalLineChartConfig"]["selectedXAxisMetricKey"] == "env_steps"
    shown = [(c["metricKey"], c["type"]) for c in view["compareRunCharts"] if not c["deleted"]]
    assert shown == [("eval/success_rate", "LINE"), ("eval/return", "LINE")]
    assert {c["metricKey"] for c in view["compareRunCharts"] if c["deleted"]} == {"env_steps", "iteration"}
    assert all(c["metricSectionId"] == view["compareRunSections"][0]["uuid"] for c in view["compareRunCharts"])
    # two tasks in one sweep: one group per label and task, never an average across tasks
    two = json.loads(raw.get_experiment(old).tags[VIEW_TAG])
    assert [k["groupByData"] for k in two["groupBy"]["groupByKeys"]] == ["mp3rl.label", "mp3rl.task"]


def test_ui_names_an_unknown_sweep(tmp_path, monkeypatch, capsys):
    from mp3rl.platform import cli
    from mp3rl.platform.tracking import ensure_experiment

    uri = _file_store(tmp_path, monkeypatch)
    ensure_experiment(uri, "demo")
    assert cli.main(["ui", "no-such-sweep", "--tracking-uri", uri]) == 2
    err = capsys.readouterr().err
    assert "SWEEP: no sweep 'no-such-sweep'" in err and "(sweeps there: demo)" in err


def _bundle_text() -> str:
    import mlflow

    js = Path(mlflow.__file__).parent / "server" / "js" / "build" / "static" / "js"
    return "\n".join(p.read_text(errors="replace") for p in sorted(js.glob("*.js")))


def _js_string_array(text: str, *first: str) -> list[str]:
    """The JavaScript array literal of strings in the bundle whose items start with ``first``."""
    head = ",".join(json.dumps(f) for f in first)
    match = re.search(r"\[" + re.escape(head) + r'(?:,"[^"]*")*\]', text)
    assert match, f"no array starting with {head} in the MLflow UI bundle"
    return json.loads(match.group(0))


def test_view_keys_are_the_ones_the_installed_mlflow_ui_reads():
    """The view is MLflow UI internals: an MLflow upgrade that renames them fails here, not silently in a browser."""
    from mp3rl.platform.ui import VIEW_TAG, _line_chart, dashboard_view_state

    text = _bundle_text()
    assert '"mlflow.sharedViewState."' in text and '"viewStateShareKey"' in text
    assert VIEW_TAG.startswith("mlflow.sharedViewState.")
    assert 'MACHINE_LEARNING="machine_learning"' in text and '.get("workflowType")' in text
    assert '"compareRunsMode"' in text and 'value:"CHART"' in text
    ui_state = _js_string_array(text, "selectedColumns", "columnOrder")  # the keys a shared view may set
    not_shared = _js_string_array(text, "runsExpanded", "runsPinned")  # the keys a shared view leaves at their defaults
    view = dashboard_view_state(several_tasks=True)
    assert set(view) <= set(ui_state), set(view) - set(ui_state)
    assert not set(view) & set(not_shared)
    assert "autoRefreshEnabled" in not_shared  # so auto-refresh stays at its default, on
    chart_fields = set(re.findall(r"this\.(\w+)=", text))
    assert set(_line_chart("u", "m", "s")) <= chart_fields, set(_line_chart("u", "m", "s")) - chart_fields
    assert 'e.Tag="tag"' in text and 'e.Average="average"' in text and 'e.METRIC="metric"' in text
    assert "SHOW_ALL" in text and '"runDateAndNestInfo"' in text
    assert ".cardHeight)" in text and ".columns)" in text  # a section's card height and cards per row


# ------------------------------------------------------------------------------------------------ in Chromium

PLOT_TRACES = (
    "Array.from(document.querySelectorAll('.js-plotly-plot')).map(p => (p.data || [])"
    ".filter(d => d.x && d.x.length && d.mode !== 'none').map(d => ({x: Array.from(d.x), y: Array.from(d.y)})))"
)


def _curves(browser) -> list[list[dict]]:
    """Per drawn chart, its lines as ``{x, y}`` (min-max bands have no markers and are left out)."""
    return browser.evaluate(PLOT_TRACES)


def _ends(chart: list[dict]) -> list[float]:
    """The last values of a chart's lines over the 5 evaluations (MLflow draws a line and its markers as two)."""
    return sorted({round(t["y"][-1], 6) for t in chart if t["x"] == [1000, 2000, 3000, 4000, 5000]})


@pytest.mark.full  # the MLflow UI (~1.6 GB, a minute to start) and Debian's chromium
def test_dashboard_view_in_chromium(tmp_path):
    from dashboard_screenshot import TABLE_COLUMNS, open_charts, open_table, running_ui
    from dashboard_store import SWEEP, TWO_TASKS_SWEEP, write_store
    from headless_chromium import HeadlessChromium, chromium_executable

    from mp3rl.platform.sweep_spec import TrialSpec
    from mp3rl.platform.tracking import RunTracker

    exe = chromium_executable()
    if exe is None:
        pytest.fail("needs Debian's chromium (apt-get install -y chromium): a full run must not skip this check")
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    write_store(uri)
    # a sweep still running: its run has 2 evaluations when the page opens, 5 later
    live = TrialSpec("t0000", "MP3-BB", "mp3-bb", "mp3rl/PointReach-v0", 0, {}, {}, 5000)
    tracker = RunTracker(uri, "dashboard-live", live, config={}, extra_tags={})
    tracker.start()
    row = lambda s: (s, {"env_steps": s, "eval/return": s / 1000.0})  # noqa: E731
    tracker.log([row(1000), row(2000)])
    tracker.flush()

    with (
        running_ui(uri, tmp_path, [SWEEP, TWO_TASKS_SWEEP, "dashboard-live"]) as ui,
        HeadlessChromium(exe, 2400, 1100) as browser,
    ):
        links = ui["links"]
        # a new user's browser: nothing in local storage, so only the link can choose the model-training workflow;
        # MLflow's Assistant panel takes a third of it, and the table draws only the columns in sight: a wide window
        open_charts(browser, links[SWEEP]["charts"], charts=2)
        text = browser.text()
        assert "workflowType=machine_learning" in browser.evaluate("location.href")
        assert "Send your first trace" not in text and "Judges" not in text  # not GenAI's page or sidebar
        assert "Model registry" in text and "Learning curves" in text
        assert "Group: MP3-BB" in text and "Group: PPO" in text
        assert "MP3-BB (eval/success_rate)" in text and "PPO (eval/return)" in text  # legends: one line per label
        assert text.count("env_steps") >= 2  # the x axis title of both curves
        curves = [c for c in _curves(browser) if c]
        assert len(curves) == 2, curves  # success rate and return; no chart of env_steps or iteration
        # the group averages of the 3 seeds (MP3-BB 0.9/0.8/0.7, PPO 0.5/0.4/0.3 at the end), no single run's line
        assert _ends(curves[0]) == [0.4, 0.8], curves[0]
        assert _ends(curves[1]) == [-6.0, -2.0], curves[1]
        browser.screenshot(tmp_path / "charts.png")

        open_table(browser, links[SWEEP]["table"], columns=6)
        columns = browser.evaluate(TABLE_COLUMNS)
        assert [c for c in columns if c in COLUMNS] == COLUMNS[3:] + COLUMNS[:3], columns  # the numbers first
        cells = browser.evaluate(
            "Array.from(document.querySelectorAll('.ag-row')).filter(r => r.innerText.includes('Group: MP3-BB'))"
            ".map(r => r.getAttribute('row-index')).flatMap(i => Array.from(document.querySelectorAll("
            "`.ag-row[row-index='${i}'] [col-id='metrics.\\u0060eval/success_rate\\u0060']`)).map(c => c.innerText))"
        )
        assert cells and math.isclose(float(cells[0].split()[0]), 0.8, abs_tol=1e-6), cells  # the group's average
        browser.screenshot(tmp_path / "table.png")

        open_charts(browser, links[TWO_TASKS_SWEEP]["charts"], charts=2)
        text = browser.text()
        for task in ("mp3rl/PointReach-v0", "mp3rl/Reacher5dSparse-v0"):
            assert f"mp3rl.label: MP3-BB, mp3rl.task: {task} (eval/return)" in text  # grouped by label and task

        open_charts(browser, links["dashboard-live"]["charts"], charts=1)
        assert max(t["x"][-1] for t in _curves(browser)[0]) == 2000
        browser.evaluate("window.mp3rlNotReloaded = true")
        tracker.log([row(3000), row(4000), row(5000)])
        tracker.flush()
        started = time.time()
        browser.wait_for(f"{PLOT_TRACES}.flat().some(t => t.x[t.x.length - 1] === 5000)", timeout_s=120)
        assert browser.evaluate("window.mp3rlNotReloaded === true")  # the same page: updated, not reloaded
        print(f"the running sweep's curve grew after {time.time() - started:.0f} s without a reload", file=sys.stderr)
    tracker.finish()
