"""The raw record of a results section: every run of its sweeps as the tracking store held it, in two Parquet files.

A results section's numbers are only worth what it takes to check them, and the MLflow store they were computed
from does not outlive the machine that ran the sweeps. :func:`export_record` keeps what the report reads:

* ``runs.parquet``: one row per run: ``sweep`` (its MLflow experiment), ``run_id``, ``run_name``, ``status``,
  ``start_time`` / ``end_time`` (ms), ``tags`` and ``params`` (JSON objects: the ``mp3rl.*`` and provenance tags,
  the resolved config as MLflow params), ``artifacts`` (JSON ``{path: text}`` of the run's small text artifacts
  :data:`TEXT_ARTIFACTS`: the resolved config and the sweep file as read, what ``mp3rl reproduce`` rebuilds the
  trial from);
* ``history.parquet``: every logged metric value: ``run_id``, ``key``, ``step`` (env steps), ``value``,
  ``timestamp`` (ms), in logging order.

:func:`restore_record` writes them back into a fresh store (a temporary SQLite file), from which ``mp3rl report``
computes the section's tables and figures exactly as from the original store: ``mp3rl results --no-run`` and
``--check`` work from the committed records alone, and ``mp3rl reproduce RUN_ID`` reruns a restored run. Other
artifacts (checkpoints, videos) are not kept.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mp3rl.analysis import run_schema as schema

RUNS_FILE = "runs.parquet"
#: the artifacts a record keeps, as text: the resolved config and the sweep file the run was started from
TEXT_ARTIFACTS = (schema.CONFIG_ARTIFACT, schema.SWEEP_FILE_ARTIFACT)
HISTORY_FILE = "history.parquet"
_BATCH = 1000  # metrics per log_batch (MLflow's limit)


def export_record(tracking_uri: str, sweeps: Sequence[str], folder: Path) -> dict[str, int]:
    """Write the record of every run of ``sweeps`` in ``tracking_uri`` into ``folder``; returns ``{"runs": n,
    "values": m}``. ``ValueError`` naming a sweep the store lacks."""
    import pandas as pd

    from mp3rl.platform.tracking import client

    c = client(tracking_uri)
    runs, history = [], []
    for sweep in sweeps:
        experiment = c.get_experiment_by_name(sweep)
        if experiment is None:
            raise ValueError(f"sweeps: {sweep!r} is not in the tracking store {tracking_uri}")
        for run in c.search_runs([experiment.experiment_id], max_results=50000, order_by=["attributes.start_time"]):
            info = run.info
            runs.append(
                {
                    "sweep": sweep,
                    "run_id": info.run_id,
                    "run_name": info.run_name,
                    "status": info.status,
                    "start_time": int(info.start_time or 0),
                    "end_time": int(info.end_time or 0),
                    "tags": json.dumps(dict(sorted(run.data.tags.items()))),
                    "params": json.dumps(dict(sorted(run.data.params.items()))),
                    "artifacts": json.dumps(_text_artifacts(c, info.run_id)),
                }
            )
            for key in sorted(run.data.metrics):
                for m in c.get_metric_history(info.run_id, key):
                    history.append((info.run_id, key, int(m.step), float(m.value), int(m.timestamp)))
    folder.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(runs, columns=list(_RUN_COLUMNS)).to_parquet(folder / RUNS_FILE, index=False, compression="zstd")
    frame = pd.DataFrame(history, columns=["run_id", "key", "step", "value", "timestamp"])
    frame.to_parquet(folder / HISTORY_FILE, index=False, compression="zstd")
    return {"runs": len(runs), "values": len(frame)}


_RUN_COLUMNS = ("sweep", "run_id", "run_name", "status", "start_time", "end_time", "tags", "params", "artifacts")


def _text_artifacts(c: Any, run_id: str) -> dict[str, str]:
    """``{path: text}`` of the run's :data:`TEXT_ARTIFACTS` that exist."""
    import shutil
    import tempfile

    out = {}
    scratch = tempfile.mkdtemp(prefix="mp3rl-record-")
    try:
        for path in TEXT_ARTIFACTS:
            try:
                out[path] = Path(c.download_artifacts(run_id, path, scratch)).read_text(encoding="utf-8")
            except Exception:  # a run made before runs kept it, or a run that failed before writing it
                continue
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return out


def read_record(folder: Path) -> tuple[Any, Any]:
    """``(runs, history)`` frames of a record (:func:`export_record`'s columns)."""
    import pandas as pd

    return pd.read_parquet(folder / RUNS_FILE), pd.read_parquet(folder / HISTORY_FILE)


def has_record(folder: Path) -> bool:
    return (folder / RUNS_FILE).is_file() and (folder / HISTORY_FILE).is_file()


def restore_record(folder: Path, tracking_uri: str) -> dict[str, str]:
    """Write the record in ``folder`` into the (new, empty) store ``tracking_uri``: one experiment per sweep, one run
    per recorded run with its name, status, times, tags, params and every metric value (steps, timestamps and
    logging order as recorded). Returns ``{recorded run id: restored run id}``."""
    from mlflow.entities import Metric, Param

    from mp3rl.platform.tracking import client, ensure_experiment

    runs, history = read_record(folder)
    c = client(tracking_uri)
    by_run = {run_id: frame for run_id, frame in history.groupby("run_id", sort=False)}
    restored: dict[str, str] = {}
    for row in runs.itertuples(index=False):
        experiment_id = ensure_experiment(tracking_uri, row.sweep)
        tags = json.loads(row.tags)
        params = json.loads(row.params)
        run = c.create_run(experiment_id, start_time=int(row.start_time), tags=tags, run_name=row.run_name)
        run_id = run.info.run_id
        restored[row.run_id] = run_id
        param_items = [Param(k, v) for k, v in params.items()]
        for i in range(0, len(param_items), 100):
            c.log_batch(run_id, params=param_items[i : i + 100])
        values = by_run.get(row.run_id)
        if values is not None:
            metrics = [
                Metric(key, float(value), int(timestamp), int(step))
                for key, step, value, timestamp in zip(
                    values["key"], values["step"], values["value"], values["timestamp"]
                )
            ]
            for i in range(0, len(metrics), _BATCH):
                c.log_batch(run_id, metrics=metrics[i : i + _BATCH])
        for path, text in json.loads(getattr(row, "artifacts", None) or "{}").items():
            c.log_text(run_id, text, path)
        if row.status != "RUNNING":
            c.set_terminated(run_id, row.status, end_time=int(row.end_time) or None)
    return restored


def section_provenance(folder: Path) -> dict[str, Any]:
    """What a section's runs say about the program that made them: ``commits`` (sorted), ``dirty`` (any run from an
    uncommitted tree), ``hosts``, ``cpus``, ``resumed`` (runs restored from a checkpoint, by how: ``exact`` /
    ``approximate``), ``first_start`` / ``last_end`` (ISO dates, UTC) and ``runs``."""
    import datetime

    runs, _ = read_record(folder)
    tags = [json.loads(t) for t in runs["tags"]]
    resumed: dict[str, int] = {}
    for t in tags:
        if schema.RESTORED_ITERATION_TAG in t:
            how = t.get(schema.RESUME_TAG, schema.RESUME_APPROXIMATE)
            resumed[how] = resumed.get(how, 0) + 1

    def day(ms: int) -> str:
        return datetime.datetime.fromtimestamp(ms / 1000, tz=datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")

    return {
        "runs": len(runs),
        "commits": sorted({t.get(schema.GIT_COMMIT_TAG, "(not recorded)") for t in tags}),
        "dirty": any(t.get(schema.DIRTY_TAG) != "false" for t in tags),
        "hosts": sorted({t.get(schema.HOST_TAG, "(not recorded)") for t in tags}),
        "cpus": sorted({t.get(schema.CPU_TAG, "(not recorded)") for t in tags}),
        "resumed": resumed,
        "first_start": day(int(runs["start_time"].min())) if len(runs) else None,
        "last_end": day(int(runs["end_time"].max())) if len(runs) else None,
    }
