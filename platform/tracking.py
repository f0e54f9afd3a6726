"""MLflow tracking of trials, as the analysis reads it back: the contract and every tag, metric and artifact name
are in :mod:`mp3rl.analysis.run_schema`.

One experiment per sweep (named the sweep name), one run per trial (run name ``<label>/<task>/seed<seed>``), tags
``mp3rl.*``, the resolved config flattened as params and whole as ``config.yaml``, metrics with ``step`` = env steps,
the final checkpoint as artifacts under ``checkpoint/``, run status FINISHED / FAILED / RUNNING.

Live and exactly-once metric steps: the trial hands every iteration's metrics over as soon as the iteration ends and
goes on; a thread of the run writes them in order (:mod:`.tracking_writer`: bounded queue, back-pressure, never a
drop; at most one call every few seconds), so the dashboard lags by seconds and training never waits on the
server. :meth:`RunTracker.flush` waits until everything handed over is in the store (every other call of the tracker
and the run's end do it first); a checkpoint does not wait but carries :meth:`RunTracker.unwritten_records`, the
records the store has not acknowledged, which a restore logs again. :meth:`RunTracker.log` drops every step at or
below the largest step already in the run. A retry or resume continues from its checkpoint at env step S while the
run may already hold steps up to M > S from the attempt that failed: those stay (MLflow cannot delete metric steps),
the continuing attempt logs nothing until it passes M, and the run's tag ``mp3rl.superseded_steps`` records ``S-M``
(comma-separated if it happens more than once), so no step is ever logged twice and the superseded range is known.

Every process (driver, trainables) talks to MLflow through an explicit tracking URI: Tune changes a trainable's
working directory, and Ray's own MLflow helper defaults to a local path inside trials (ray #36257).
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path
from typing import Any

import yaml

from mp3rl.analysis import run_schema as schema
from mp3rl.platform.tracking_writer import DEFAULT_MIN_INTERVAL_S, BackgroundWriter, TrackingWriteError


def absolute_tracking_uri(sweep_uri: str | None) -> str:
    """The tracking URI the platform writes to and reads from: ``sweep_uri`` (the sweep's field or a
    ``--tracking-uri``), else ``MLFLOW_TRACKING_URI``, else ``sqlite:///mlflow.db``; a relative SQLite path is made
    absolute against the current directory, so that every process (Tune changes a trainable's working directory)
    uses the same file. A SQLite file that does not exist yet is fine: MLflow creates it. (The analysis's
    :func:`mp3rl.analysis.loading.resolve_tracking_uri` instead refuses a missing file: it only reads.)"""
    uri = sweep_uri or os.environ.get("MLFLOW_TRACKING_URI") or "sqlite:///mlflow.db"
    if uri.startswith("sqlite:///") and not uri.startswith("sqlite:////"):
        uri = "sqlite:///" + str(Path(uri[len("sqlite:///") :]).resolve())
    return uri


def client(uri: str):
    """An ``MlflowClient`` whose calls wait out a restarting server or a locked store (:mod:`.mlflow_retry`)."""
    from mlflow.tracking import MlflowClient

    from mp3rl.platform.mlflow_retry import RetryingClient

    return RetryingClient(MlflowClient(tracking_uri=uri))


#: MLflow's experiment-kind tag: "custom_model_development" marks a model-training experiment (its runs and charts),
#: without it MLflow treats an experiment as GenAI. (MLflow 3.18's UI itself follows its global GenAI / Model training
#: switch instead: see :mod:`mp3rl.platform.ui`.)
EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
EXPERIMENT_KIND = "custom_model_development"


#: Errors of opening a SQLite store whose tables another process is creating right now (MLflow creates a new
#: store's tables on first open, and two processes doing it at once collide): waited out by :func:`open_sqlite_store`.
_STORE_BEING_BUILT = ("already exists", "duplicate column", "no such table", "database is locked")


def open_sqlite_store(uri: str, wait_s: float = 60.0) -> None:
    """Make sure the SQLite store of ``uri`` exists with all of MLflow's tables (nothing for other URIs).

    A store that does not exist yet is built under a temporary name beside it and linked into place, so that no
    other process (a dashboard, a notebook, ``mlflow ui``) ever opens it half built: MLflow creates a new store's
    tables on the first open, and two processes that do so at once collide ("table experiments already exists"),
    one of them failing. A store another process is building is waited for, up to ``wait_s`` seconds.
    """
    from mlflow.tracking import MlflowClient

    if not uri.startswith("sqlite:///"):
        return
    path = Path(uri[len("sqlite:///") :])
    if not path.exists() and path.parent.is_dir():
        building = path.with_name(f".{path.name}.{os.getpid()}.building")
        building.unlink(missing_ok=True)
        try:
            MlflowClient(tracking_uri=f"sqlite:///{building}").search_experiments(max_results=1)
            try:
                os.link(building, path)  # atomic; fails if another process's store came first (then that one is used)
            except FileExistsError:
                pass
        finally:
            building.unlink(missing_ok=True)
    deadline = time.monotonic() + wait_s
    _wait_until_built(path, deadline)
    while True:
        try:
            MlflowClient(tracking_uri=uri).search_experiments(max_results=1)
            return
        except Exception as err:
            # with every table there, the other process's last migration steps may still be running, and MLflow
            # then calls the schema out of date: retried only while the file is written to (an old store is not)
            finishing = "out-of-date database schema" in str(err) and _written_within(path, _TABLES_AT_REST_S)
            if time.monotonic() > deadline or not (finishing or any(t in str(err) for t in _STORE_BEING_BUILT)):
                raise
            time.sleep(0.5)


#: Seconds a store's tables must stay as they are, short of MLflow's full set, before the store counts as not being
#: built (a foreign or damaged SQLite file): MLflow's migration steps of a new store follow each other much faster.
_TABLES_AT_REST_S = 5.0


def _wait_until_built(path: Path, deadline: float) -> None:
    """Wait while another process creates the tables of the SQLite store at ``path`` (some of MLflow's tables still
    missing, and their set still growing), until ``deadline`` (``time.monotonic()``) at most. MLflow's own test, on
    every open of a store, is whether all its tables exist, and if not it runs all its migrations; opening the store
    meanwhile would run them a second time beside the other process's, and either process could then fail ("table
    ... already exists", a column the other one just dropped)."""
    import mlflow.store.db.utils  # noqa: F401  (registers every ORM table of MLflow's schema on Base)
    from mlflow.store.db.base_sql_model import Base

    wanted = set(Base.metadata.tables)
    seen: frozenset[str] | None = None
    since = time.monotonic()
    while path.exists() and time.monotonic() < deadline:
        tables = _table_names(path)
        if tables is None or wanted <= tables:
            return  # no SQLite database (opening it gives MLflow's own answer), or complete
        if tables != seen:
            seen, since = tables, time.monotonic()
        elif time.monotonic() - since > _TABLES_AT_REST_S:
            return  # not growing: nobody is building it, and MLflow's open will create what is missing
        time.sleep(0.1)


def _written_within(path: Path, seconds: float) -> bool:
    """Whether the file at ``path`` (or its SQLite journal) was modified within the last ``seconds``."""
    files = (path, path.with_name(path.name + "-journal"), path.with_name(path.name + "-wal"))
    return any(f.exists() and time.time() - f.stat().st_mtime < seconds for f in files)


def _table_names(path: Path) -> frozenset[str] | None:
    """The tables of the SQLite file at ``path`` (empty while it is locked); ``None`` for a file that is no SQLite
    database."""
    import contextlib
    import sqlite3

    try:
        with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True, timeout=1.0)) as db:
            return frozenset(row[0] for row in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'"))
    except sqlite3.OperationalError:
        return frozenset()  # database is locked: being written right now
    except sqlite3.DatabaseError:
        return None


def ensure_experiment(uri: str, name: str) -> str:
    """The experiment id for sweep ``name``, created if needed (also creates a new SQLite store:
    :func:`open_sqlite_store`).

    The experiment is a model-training one (tag :data:`EXPERIMENT_KIND_TAG` = :data:`EXPERIMENT_KIND`), set also on
    an existing experiment that lacks it (stores written before the tag was set).
    """
    open_sqlite_store(uri)
    c = client(uri)
    exp = c.get_experiment_by_name(name)
    if exp is not None:
        if exp.lifecycle_stage == "deleted":
            c.restore_experiment(exp.experiment_id)
        if exp.tags.get(EXPERIMENT_KIND_TAG) != EXPERIMENT_KIND:
            c.set_experiment_tag(exp.experiment_id, EXPERIMENT_KIND_TAG, EXPERIMENT_KIND)
        return exp.experiment_id
    try:
        return c.create_experiment(name, tags={EXPERIMENT_KIND_TAG: EXPERIMENT_KIND})
    except Exception:  # another process created it meanwhile
        exp = c.get_experiment_by_name(name)
        if exp is None:
            raise
        return exp.experiment_id


def runs_of(uri: str, sweep: str) -> list:
    """All runs of a sweep's experiment (any status)."""
    c = client(uri)
    exp = c.get_experiment_by_name(sweep)
    if exp is None:
        return []
    return list(c.search_runs([exp.experiment_id], max_results=50000))


_LOOK_UP = object()  # RunTracker.start: find the trial's run itself


def _param_value(value: Any) -> str:
    text = (
        yaml.safe_dump(value, default_flow_style=True).strip() if isinstance(value, (list, tuple, dict)) else str(value)
    )
    if text.endswith("\n..."):
        text = text[:-4]
    return text[:6000]


class RunTracker:
    """The MLflow run of one trial.

    Args:
        uri: tracking URI; sweep: sweep name (= experiment name); trial: the :class:`TrialSpec`;
        config: the resolved algorithm config as a nested dict; extra_tags: more ``mp3rl.*`` tags (experiment, replan trigger).
        background: metrics are written by the run's writer thread (``False``: each :meth:`log` writes before it
        returns, the platform's behaviour before the writer; benchmarks compare the two).
        write_interval_s: the writer's least time between two calls (:data:`~.tracking_writer.DEFAULT_MIN_INTERVAL_S`).
    """

    def __init__(
        self,
        uri: str,
        sweep: str,
        trial,
        config: dict[str, Any],
        extra_tags: dict[str, str],
        background: bool = True,
        write_interval_s: float = DEFAULT_MIN_INTERVAL_S,
    ):
        self.uri, self.sweep, self.trial, self.config = uri, sweep, trial, config
        self.extra_tags = extra_tags
        self._experiment_id: str | None = None
        self.client = client(uri)
        self.run_id: str | None = None
        self.last_step = -1
        self.background = background
        self.write_interval_s = write_interval_s
        self.writer: BackgroundWriter | None = None  # made with the first log() of a run

    # -------------------------------------------------------------------------------------------------- runs

    def experiment_id(self) -> str:
        """The sweep's experiment id (:func:`ensure_experiment`, once per tracker)."""
        if self._experiment_id is None:
            self._experiment_id = ensure_experiment(self.uri, self.sweep)
        return self._experiment_id

    def find_existing(self) -> Any | None:
        """The run already made for this trial (same sweep, same ``mp3rl.trial_id``), if any."""
        exp_id = self.experiment_id()
        runs = self.client.search_runs(
            [exp_id], filter_string=f"tags.`{schema.TRIAL_ID_TAG}` = '{self.trial.trial_id}'", max_results=10
        )
        return runs[0] if runs else None

    def start(self, run_id: str | None = None, existing: Any = _LOOK_UP) -> str:
        """Open (or re-open after a retry / resume) this trial's run and mark it RUNNING: run ``run_id``, or
        ``existing`` (the trial's run as :meth:`find_existing` returned it, ``None`` for none), else the one
        :meth:`find_existing` finds."""
        from mlflow.entities import Param
        from mlflow.utils.mlflow_tags import MLFLOW_RUN_NAME

        if existing is _LOOK_UP:
            existing = self.client.get_run(run_id) if run_id else self.find_existing()
        if existing is not None:
            self.run_id = existing.info.run_id
            self.last_step = self.committed_step()
            if existing.info.status == "RUNNING":
                # the attempt before ended without a word (its node was lost, its process or driver killed): a
                # failed attempt too, counted here since it could not count itself (a raising one did, in fail())
                failures = int(existing.data.tags.get(schema.FAILURES_TAG, "0")) + 1
                self.client.set_tag(self.run_id, schema.FAILURES_TAG, str(failures))
            self.client.update_run(self.run_id, status="RUNNING")
            if schema.ERROR_TAG in existing.data.tags:
                self.client.delete_tag(self.run_id, schema.ERROR_TAG)
            return self.run_id
        exp_id = self.experiment_id()
        t = self.trial
        tags = {
            MLFLOW_RUN_NAME: t.run_name,
            schema.SWEEP_TAG: self.sweep,
            schema.ALGORITHM_TAG: t.algorithm,
            schema.LABEL_TAG: t.label,
            schema.TASK_TAG: t.task,
            schema.SEED_TAG: str(t.seed),
            schema.TRIAL_ID_TAG: t.trial_id,
            schema.BUDGET_TAG: str(t.budget_env_steps),
            schema.FAILURES_TAG: "0",
            **{f"{schema.GRID_TAG_PREFIX}{k}": str(v) for k, v in t.grid.items()},
            schema.OVERRIDES_TAG: _param_value(t.overrides),
            **self.extra_tags,
        }
        run = self.client.create_run(exp_id, tags=tags, run_name=t.run_name)
        self.run_id = run.info.run_id
        from mp3rl.platform.algorithm_catalog import flatten

        params = [Param(k[:250], _param_value(v)) for k, v in sorted(flatten(self.config).items())]
        for i in range(0, len(params), 100):
            self.client.log_batch(self.run_id, params=params[i : i + 100])
        self.client.log_text(self.run_id, yaml.safe_dump(self.config, sort_keys=True), schema.CONFIG_ARTIFACT)
        return self.run_id

    def status(self) -> str:
        self.flush()
        return self.client.get_run(self.run_id).info.status

    def committed_step(self) -> int:
        """The largest env step committed so far (-1 if none)."""
        metric = self.client.get_run(self.run_id).data.metrics.get(schema.ENV_STEPS_METRIC)
        if metric is None:
            return -1
        history = self.client.get_metric_history(self.run_id, schema.ENV_STEPS_METRIC)
        return max(int(m.step) for m in history) if history else -1

    # ----------------------------------------------------------------------------------------------- metrics

    def log(self, records: list[tuple[int, dict[str, float]]]) -> int:
        """Hand ``[(env_steps, {name: value})]`` over to the run's writer, in order (returns at once unless its
        queue is full); steps at or below the last one handed over are dropped. Raises
        :class:`~.tracking_writer.TrackingWriteError` if an earlier write failed for good.

        Returns the number of records taken.
        """
        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        metrics, written = [], 0
        for step, values in records:
            if step <= self.last_step:
                continue
            self.last_step = step
            written += 1
            for name, value in values.items():
                if isinstance(value, (int, float)) and math.isfinite(value):
                    metrics.append(Metric(name, float(value), now, int(step)))
        for i in range(0, len(metrics), 1000):
            if not self.background:
                self.client.log_batch(self.run_id, metrics=metrics[i : i + 1000])
                continue
            if self.writer is None or self.writer.run_id != self.run_id:
                self.writer = BackgroundWriter(self.client, self.run_id, min_interval_s=self.write_interval_s)
            self.writer.submit(metrics[i : i + 1000])
        return written

    def flush(self) -> None:
        """Wait until every metric handed to :meth:`log` is in the store. Raises
        :class:`~.tracking_writer.TrackingWriteError` if a write failed for good: then the store holds the steps
        before the failed batch, none after it."""
        if self.writer is not None:
            self.writer.flush()

    def unwritten_records(self) -> list[tuple[int, dict[str, float]]]:
        """The records handed to :meth:`log` whose metrics the store has not acknowledged yet, as :meth:`log` takes
        them (``[(env_steps, {name: value})]``, in order; none with synchronous writes), without waiting: the store
        holds the records before them. A checkpoint carries them, and :meth:`log` of them after a restore writes
        those the store still lacks. Raises :class:`~.tracking_writer.TrackingWriteError` if a write failed for
        good."""
        if self.writer is None or self.writer.run_id != self.run_id:
            return []
        records: list[tuple[int, dict[str, float]]] = []
        for metric in self.writer.unacknowledged():
            if not records or records[-1][0] != metric.step:
                records.append((int(metric.step), {}))
            records[-1][1][metric.key] = float(metric.value)
        return records

    def set_tag(self, tag: str, value: Any) -> None:
        """Set tag ``tag`` (a full name of :mod:`~mp3rl.analysis.run_schema`, e.g. ``VIDEO_TAG``) to ``str(value)``."""
        self.flush()  # after the metrics handed over before it, as the calls were made
        self.client.set_tag(self.run_id, tag, str(value))

    def tag(self, tag: str) -> str | None:
        """The run's current value of tag ``tag`` (``None`` if unset)."""
        self.flush()
        return self.client.get_run(self.run_id).data.tags.get(tag)

    def append_to_tag(self, tag: str, item: str) -> None:
        """Append ``item`` to the comma-separated list in tag ``tag`` (set it to ``item`` if unset)."""
        before = self.tag(tag)
        self.set_tag(tag, f"{before},{item}" if before else item)

    def log_artifacts(self, local_dir: str, artifact_path: str) -> None:
        self.flush()
        self.client.log_artifacts(self.run_id, local_dir, artifact_path)

    def log_dict(self, data: dict, artifact_file: str) -> None:
        self.flush()
        self.client.log_dict(self.run_id, data, artifact_file)

    # -------------------------------------------------------------------------------------------------- ends

    def finish(self) -> None:
        """Write what is handed over (:meth:`flush`), mark the run FINISHED."""
        self.flush()
        self.client.set_terminated(self.run_id, status="FINISHED")
        self.writer = None

    def close(self) -> None:
        """Write what is handed over and end the writer thread, leaving the run's status as it is (a session's
        end, whatever ended it): no writer outlives its session, so a later attempt of the trial in the same process
        never races a thread still writing this one's records. A write that failed for good was raised to the
        training loop already and is not raised again."""
        if self.writer is not None:
            try:
                self.writer.close()
            except TrackingWriteError:
                pass
            self.writer = None

    def fail(self, error: str) -> None:
        """Write the metrics handed over (those before a failed write, if one failed), record ``error`` (tag
        ``mp3rl.error``), count the failure, mark the run FAILED."""
        try:
            self.flush()
        except TrackingWriteError:
            pass  # the store keeps the steps before the failed batch; the trial's error says why it stopped
        self.writer = None
        run = self.client.get_run(self.run_id)
        failures = int(run.data.tags.get(schema.FAILURES_TAG, "0")) + 1
        self.set_tag(schema.FAILURES_TAG, failures)
        self.set_tag(schema.ERROR_TAG, error[:5000])
        self.client.set_terminated(self.run_id, status="FAILED")
