"""``mp3rl ui [SWEEP]``: the MLflow UI on 127.0.0.1 (in its own process group, stopped together with that group) and,
for every sweep, the link to a preset view of its runs: the learning curves over env steps, one line per label.

``mlflow ui`` forks workers (uvicorn / gunicorn); starting it with ``start_new_session=True`` puts all of them in
one new process group, so a single ``killpg`` stops every one of them and nothing is left listening. One worker
(``--workers 1``) keeps it at about 1.6 GB instead of 4 workers' 3.5 GB.

What decides the page, in the installed MLflow 3.18 UI (its JavaScript bundle, ``mlflow/server/js/build``):

* GenAI or Model training: one global switch, the URL's ``workflowType`` (``genai`` / ``machine_learning``), else
  the browser's local storage (``mlflow.workflowType_v1``, default ``genai``). The experiment's
  ``mlflow.experimentKind`` (set by :func:`mp3rl.platform.tracking.ensure_experiment`) is not consulted while the
  switch exists (mlflow/mlflow issue 24498), so the link carries ``workflowType=machine_learning``.
* The experiment's bare page (``#/experiments/<id>``) redirects to a tab keeping only ``workflowType`` and time
  parameters of its query, so the link names the runs tab (``#/experiments/<id>/runs``) itself.
* ``viewStateShareKey=<key>`` loads the experiment tag ``mlflow.sharedViewState.<key>``: JSON (or ``deflate;`` +
  base64) whose keys in MLflow's UI-state list (``selectedColumns``, ``columnOrder``, ``columnWidths``, ``groupBy``,
  ``compareRunCharts``, ``compareRunSections``, ``isAccordionReordered``, ``globalLineChartConfig``,
  ``runsHiddenMode``, ``hideEmptyCharts``, ...) replace the page's state, except ``runsExpanded``, ``runsPinned``,
  ``runsHidden``, ``runsVisibilityMap`` and ``autoRefreshEnabled``, which keep their defaults (auto-refresh on).
  The page says "You're viewing a shared view" and nothing of it is saved unless the user overrides their own view.
* ``compareRunsMode=CHART`` (default ``TABLE``) opens the chart view.
* Auto-refresh (default on, a checkbox in the runs page's menu): every 30 s the runs list, the latest metrics of
  running runs and the charts' metric histories are fetched again, while the browser tab is visible.

A run name is ``<label>/<task>/seed<seed>``; columns and groups read the run tags of
:mod:`mp3rl.analysis.run_schema`. A metric no run has logged (``eval/success_rate`` of a task without a success
rule) gets no column, and with ``hideEmptyCharts`` no chart.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from typing import Any

from mp3rl.analysis import run_schema as schema
from mp3rl.platform.tracking import absolute_tracking_uri

#: the share key of mp3rl's view: experiment tag ``mlflow.sharedViewState.mp3rl``, link ``viewStateShareKey=mp3rl``
VIEW_KEY = "mp3rl"
VIEW_TAG = f"mlflow.sharedViewState.{VIEW_KEY}"
MODEL_TRAINING_QUERY = "workflowType=machine_learning"
#: the learning curves of the chart view, in this order (a metric a sweep never logs shows no chart)
CURVE_METRICS = (schema.EVAL_SUCCESS_RATE, schema.EVAL_RETURN)
#: metrics whose own chart says nothing (their value is the x axis, or a count of it)
NO_CHART_METRICS = (schema.ENV_STEPS_METRIC, schema.ITERATION_METRIC)
CURVES_SECTION = "Learning curves"


class DashboardInputError(ValueError):
    """A sweep name the store does not have (the message names the ones it has)."""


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


def _column(kind: str, key: str) -> str:
    """MLflow's column id of a run field: ``metrics.`eval/return```, ``tags.`mp3rl.label```."""
    return f"{kind}.`{key}`"


def _line_chart(uuid: str, metric: str, section: str, deleted: bool = False) -> dict[str, Any]:
    """A line chart card of MLflow's chart view (the fields of its ``RunsChartsLineCardConfig``): ``metric`` over the
    global x axis (:func:`dashboard_view_state` sets it to the metric ``env_steps``), no smoothing."""
    return {
        "type": "LINE",
        "uuid": uuid,
        "metricSectionId": section,
        "deleted": deleted,
        "isGenerated": True,
        "displayName": metric,
        "metricKey": metric,
        "runsCountToCompare": 100,
        "lineSmoothness": 0,
        "xAxisScaleType": "linear",
        "scaleType": "linear",
        "range": {},
        "xAxisKey": "metric",
        "selectedXAxisMetricKey": schema.ENV_STEPS_METRIC,
        "yAxisKey": "metric",
        "yAxisExpressions": [],
        "ignoreOutliers": False,
        "useGlobalXaxisKey": True,
        "useGlobalLineSmoothing": True,
    }


def dashboard_view_state(several_tasks: bool) -> dict[str, Any]:
    """The view state of a sweep's runs page (the value of :data:`VIEW_TAG`, as a dict).

    Table: run name, created, ``env_steps``, ``eval/return``, ``eval/success_rate`` (latest value; a group row shows
    its runs' average), label, task, seed. Runs grouped by ``mp3rl.label`` (and ``mp3rl.task`` when the sweep
    has ``several_tasks``: one group per method and task, never an average across tasks), all runs shown (MLflow's
    default shows the first 10 only). Charts: a "Learning curves" section first with the group averages (min-max
    band) of ``eval/success_rate`` and ``eval/return`` over the metric ``env_steps``; MLflow adds charts for the other
    metrics in sections after it; ``env_steps`` and ``iteration`` get none.
    """
    tags = [_column("tags", t) for t in (schema.LABEL_TAG, schema.TASK_TAG, schema.SEED_TAG)]
    metrics = [_column("metrics", m) for m in (schema.ENV_STEPS_METRIC, schema.EVAL_RETURN, schema.EVAL_SUCCESS_RATE)]
    name, created, duration = _column("attributes", "Run Name"), "runDateAndNestInfo", "duration"
    group_keys = [{"mode": "tag", "groupByData": schema.LABEL_TAG}]
    if several_tasks:
        group_keys.append({"mode": "tag", "groupByData": schema.TASK_TAG})
    section = "mp3rl-learning-curves"
    charts = [_line_chart(f"mp3rl-curve-{i}", m, section) for i, m in enumerate(CURVE_METRICS)]
    charts += [_line_chart(f"mp3rl-nochart-{i}", m, section, deleted=True) for i, m in enumerate(NO_CHART_METRICS)]
    return {
        "selectedColumns": tags + metrics,
        # the numbers first, next to the run name (which already says label, task and seed)
        "columnOrder": [name, created, *metrics, *tags, duration],
        # wide enough for a return like -9988.23 and a group's "(average)", and for a Meta-World task id
        "columnWidths": {name: 260, **{m: 160 for m in metrics}, _column("tags", schema.TASK_TAG): 240},
        "runsHiddenMode": "SHOW_ALL",
        "groupBy": {"aggregateFunction": "average", "groupByKeys": group_keys},
        "groupsExpanded": {},
        "useGroupedValuesInCharts": True,
        "hideEmptyCharts": True,
        "compareRunCharts": charts,
        "compareRunSections": [
            # two charts a row, taller than MLflow's 3 x 360 px: the curves are what the page is for
            {
                "uuid": section,
                "name": CURVES_SECTION,
                "display": True,
                "isReordered": False,
                "deleted": False,
                "columns": 2,
                "cardHeight": 420,
            }
        ],
        "isAccordionReordered": True,  # keeps the curves first: MLflow sorts the sections by name otherwise
        "globalLineChartConfig": {
            "xAxisKey": "metric",
            "selectedXAxisMetricKey": schema.ENV_STEPS_METRIC,
            "lineSmoothness": 0,
        },
    }


def view_links(base_url: str, experiment_id: str) -> dict[str, str]:
    """``{"charts": URL, "table": URL}``: the sweep's runs tab in the model-training workflow with mp3rl's view."""
    runs = f"{base_url}/#/experiments/{experiment_id}/runs?{MODEL_TRAINING_QUERY}&viewStateShareKey={VIEW_KEY}"
    return {"charts": f"{runs}&compareRunsMode=CHART", "table": runs}


def _has_several_tasks(c, experiment_id: str) -> bool:
    """Whether the experiment's runs name more than one task (two one-row queries, any store)."""
    first = c.search_runs([experiment_id], max_results=1)
    task = first[0].data.tags.get(schema.TASK_TAG) if first else None
    if task is None:
        return False
    quoted = task.replace("'", "\\'")
    other = c.search_runs([experiment_id], filter_string=f"tags.`{schema.TASK_TAG}` != '{quoted}'", max_results=1)
    return bool(other)


def prepare_views(uri: str, base_url: str, sweep: str | None = None) -> list[tuple[str, dict[str, str]]]:
    """Write mp3rl's view (:data:`VIEW_TAG`) on every active experiment of the store at ``uri`` but MLflow's
    ``Default`` (only on sweep ``sweep`` if given) and return ``(experiment name, view_links(...))``, newest first.

    The view is written anew each time, from the runs there are then: the grouping by task appears once a second
    task has a run. Raises :class:`DashboardInputError` if ``sweep`` is not in the store.
    """
    from mp3rl.platform.tracking import client

    c = client(uri)
    exps = [
        e
        for e in c.search_experiments(order_by=["creation_time DESC"])
        if e.name != "Default" or e.experiment_id != "0"
    ]
    if sweep is not None:
        chosen = [e for e in exps if e.name == sweep]
        if not chosen:
            known = ", ".join(e.name for e in exps) or "none"
            raise DashboardInputError(f"SWEEP: no sweep {sweep!r} in {uri} (sweeps there: {known})")
        exps = chosen
    links = []
    for e in exps:
        state = dashboard_view_state(_has_several_tasks(c, e.experiment_id))
        c.set_experiment_tag(e.experiment_id, VIEW_TAG, json.dumps(state, separators=(",", ":")))
        links.append((e.name, view_links(base_url, e.experiment_id)))
    return links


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


def _open_when_up(base_url: str, url: str, proc: subprocess.Popen, timeout_s: float = 300.0) -> None:
    """Open ``url`` in the user's browser once the UI answers ``/health`` (it takes up to a minute to start)."""
    import webbrowser

    deadline = time.time() + timeout_s
    while time.time() < deadline and proc.poll() is None:
        try:
            with urllib.request.urlopen(f"{base_url}/health", timeout=2) as answer:
                if answer.status == 200:
                    break
        except OSError:
            pass
        time.sleep(1.0)
    else:
        return
    if not webbrowser.open(url):
        print(f"mp3rl ui: no browser to open here; open {url}", flush=True)


def serve_ui(
    tracking_uri: str | None,
    host: str = "127.0.0.1",
    port: int = 5000,
    sweep: str | None = None,
    open_browser: bool = False,
) -> int:
    """Write the views, run the UI until Ctrl-C / SIGTERM, then stop its process group. Returns the exit status.

    Prints per sweep the link to its charts and to its table; with ``open_browser`` opens the first (newest, or
    ``sweep``'s) charts link once the UI is up."""
    uri = absolute_tracking_uri(tracking_uri)
    base_url = f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"
    links = prepare_views(uri, base_url, sweep)
    proc = subprocess.Popen(ui_command(uri, host, port), start_new_session=True)
    print(f"mp3rl ui: MLflow UI of {uri} on {base_url} (pid {proc.pid}); Ctrl-C stops it", flush=True)
    for name, urls in links:
        print(f"  {name}: {urls['charts']}", flush=True)
        print(f"  {name} (table): {urls['table']}", flush=True)
    if open_browser and links:
        threading.Thread(target=_open_when_up, args=(base_url, links[0][1]["charts"], proc), daemon=True).start()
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
