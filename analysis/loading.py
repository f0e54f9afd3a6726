"""Read what the platform logged to MLflow back into pandas frames.

The contract is :mod:`mp3rl.analysis.run_schema` (the tag and metric names the platform writes): one MLflow
experiment per sweep, named exactly the sweep; one run per trial, tagged ``mp3rl.sweep``, ``mp3rl.algorithm``,
``mp3rl.label``, ``mp3rl.task``, ``mp3rl.experiment`` (the appendix-F table of the task; runs made before the rename
carry ``mp3rl.task_group`` instead, which is read when ``mp3rl.experiment`` is absent), ``mp3rl.seed``,
``mp3rl.budget_env_steps``, ``mp3rl.grid.<key>`` and, on failure, ``mp3rl.error``; every metric is logged with
``step`` = environment steps so far.

Nothing is dropped silently: every run of a sweep gets a row in :attr:`RunData.runs`, with its status, whether it
reached its budget, and (in ``excluded``) why it is left out of the metrics if it is (missing tags, a duplicate of
another run of the same label/task/seed). A label found on the same task in two loaded sweeps is shown per sweep in
that experiment, ``"<label> [<sweep>]"``.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mp3rl.analysis import run_schema as schema

# Tags without which a run cannot be placed in any table (label falls back to the algorithm name; the experiment
# tag to its legacy name, see _experiment).
REQUIRED_TAGS = (schema.ALGORITHM_TAG, schema.TASK_TAG, schema.EXPERIMENT_TAG, schema.SEED_TAG)

DEFAULT_TRACKING_URI = "sqlite:///mlflow.db"
FAILED_STATUSES = ("FAILED", "KILLED")
# What identifies a run in every per-run frame (history, aligned, final scores), in this order.
RUN_KEY_COLUMNS = ("sweep", "run_id", "algorithm", "label", "task", "experiment", "seed", "status")
# Columns of the tidy frames (history and aligned); the aligned frame has the same columns.
TIDY_COLUMNS = (*RUN_KEY_COLUMNS, "env_steps", "metric", "value")
RUN_COLUMNS = (
    "sweep",
    "run_id",
    "run_name",
    "status",
    "algorithm",
    "label",
    "task",
    "experiment",
    "seed",
    "budget_env_steps",
    "reached_env_steps",
    "complete",
    "failed",
    "error",
    "excluded",
    "start_time",
    "video",
    "commit",  # provenance (mp3rl.analysis.provenance): the source commit, the dirty flag, the resume tag and
    "dirty",  # the compared provenance tags as one string
    "resume",
    "provenance",
)


class AnalysisInputError(ValueError):
    """Bad input to the analysis (unknown sweep, metric, tracking store); the message names the field and the
    allowed values."""


@dataclass(frozen=True)
class RunData:
    """All runs of the loaded sweeps.

    runs: one row per MLflow run, columns :data:`RUN_COLUMNS` plus ``grid.<key>`` for every grid axis tag found
        (numbers parsed where they parse). ``reached_env_steps`` is the largest ``step`` of any metric the run
        logged; ``complete`` = status FINISHED and reached >= ``budget_env_steps`` (budget tag missing: FINISHED
        suffices); ``failed`` = status FAILED or KILLED; ``excluded`` is None or the reason the run is left out of
        every metric; ``video`` is the run's ``mp3rl.video`` tag (``evaluation/video.mp4`` when it logged one).
    history: tidy frame, one row per logged point of the requested metrics, columns :data:`TIDY_COLUMNS`
        (``env_steps`` int, ``value`` float); only runs that are not excluded. A step logged twice keeps the
        value logged last.
    metrics: the metric names that were requested.
    """

    runs: pd.DataFrame
    history: pd.DataFrame
    metrics: tuple[str, ...]

    @property
    def grid_keys(self) -> tuple[str, ...]:
        """The grid axes found in the tags, e.g. ``("num_basis", "replan_every")``."""
        return tuple(c[len("grid.") :] for c in self.runs.columns if c.startswith("grid."))

    @property
    def partial(self) -> bool:
        """True when any usable run has not finished its budget (still running, failed, or under budget)."""
        usable = self.runs[self.runs["excluded"].isna()]
        return bool((~usable["complete"]).any())


def resolve_tracking_uri(tracking_uri: str | None) -> str:
    """The tracking URI of the contract: the given one, else ``$MLFLOW_TRACKING_URI``, else ``sqlite:///mlflow.db``
    in the current directory. A ``sqlite:`` URI whose file does not exist is refused (MLflow would silently create an
    empty store there); a relative one is returned absolute: MLflow keeps one store per URI string in a process, so
    a relative URI would go on reading the file of the directory it was first opened in."""
    uri = tracking_uri or os.environ.get("MLFLOW_TRACKING_URI") or DEFAULT_TRACKING_URI
    if uri.startswith("sqlite:///"):
        path = Path(uri[len("sqlite:///") :])
        if not path.is_file():
            raise AnalysisInputError(
                f"tracking_uri: no MLflow SQLite store at {str(path)!r} (from {uri!r}); "
                "pass --tracking-uri or set MLFLOW_TRACKING_URI"
            )
        if not path.is_absolute():
            uri = "sqlite:///" + str(path.resolve())
    return uri


def _parse_number(text: str | None) -> float | int | str | None:
    """'5' -> 5, '0.5' -> 0.5, anything else unchanged (grid values may be strings such as 'prodmp')."""
    if text is None:
        return None
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def _search_all_runs(client, experiment_id: str) -> list:
    """Every active run of one experiment, following MLflow's page tokens."""
    runs, token = [], None
    while True:
        page = client.search_runs([experiment_id], max_results=1000, page_token=token)
        runs.extend(page)
        token = page.token
        if not token:
            return runs


def _latest_step(run) -> float:
    """Largest step over the latest value of every metric of the run (``RunData.to_proto`` carries the step of each
    latest value; ``RunData.metrics`` does not). NaN when the run logged nothing."""
    steps = [m.step for m in run.data.to_proto().metrics]
    return float(max(steps)) if steps else float("nan")


def _experiment(tags: dict[str, str]) -> str | None:
    """The run's experiment (appendix-F table): its ``mp3rl.experiment`` tag, else the legacy ``mp3rl.task_group``
    of runs made before the rename, else None."""
    return tags.get(schema.EXPERIMENT_TAG, tags.get(schema.LEGACY_EXPERIMENT_TAG))


@dataclass(frozen=True)
class _StoredRun:
    """What the analysis reads of one run: its info, its tags, the largest step of its latest metric values (NaN:
    none) and the keys of the metrics it logged."""

    run_id: str
    run_name: str
    status: str
    start_time: int | None
    tags: dict[str, str]
    reached: float
    metric_keys: frozenset[str]

    @classmethod
    def of(cls, run) -> _StoredRun:
        """From an MLflow ``Run`` (any store)."""
        return cls(
            run.info.run_id,
            run.info.run_name,
            run.info.status,
            run.info.start_time,
            dict(run.data.tags),
            _latest_step(run),
            frozenset(run.data.metrics),
        )


def _stored_runs_sql(uri: str, experiment_id: str, metrics: Sequence[str]) -> list[_StoredRun]:
    """Every active run of one experiment read from a SQL store's tables: the run rows, the ``mp3rl.*`` tags (and
    MLflow's own), the largest latest step, and which of ``metrics`` each run logged. The same as
    :meth:`_StoredRun.of` over ``search_runs``, without the params and the other metrics' values that
    ``search_runs`` builds objects for (8,000 Meta-World runs: ~0.9 M objects)."""
    import sqlalchemy as sa

    active = "FROM runs r WHERE r.experiment_id = :e AND r.lifecycle_stage = 'active'"
    engine = sa.create_engine(uri)
    try:
        with engine.connect() as conn:
            e = {"e": int(experiment_id)}
            rows = conn.execute(sa.text(f"SELECT r.run_uuid, r.name, r.status, r.start_time {active}"), e).all()
            tags: dict[str, dict[str, str]] = {row[0]: {} for row in rows}
            for run_id, key, value in conn.execute(
                sa.text(
                    "SELECT t.run_uuid, t.key, t.value FROM tags t JOIN runs r ON t.run_uuid = r.run_uuid WHERE "
                    "r.experiment_id = :e AND r.lifecycle_stage = 'active' AND (t.key LIKE 'mp3rl.%' OR t.key LIKE "
                    "'mlflow.%')"
                ),
                e,
            ):
                tags[run_id][key] = value
            reached: dict[str, Any] = dict(
                conn.execute(
                    sa.text(
                        "SELECT m.run_uuid, MAX(m.step) FROM latest_metrics m JOIN runs r ON m.run_uuid = r.run_uuid "
                        "WHERE r.experiment_id = :e AND r.lifecycle_stage = 'active' GROUP BY m.run_uuid"
                    ),
                    e,
                ).all()
            )
            logged: dict[str, set[str]] = {row[0]: set() for row in rows}
            query = sa.text(
                "SELECT m.run_uuid, m.key FROM latest_metrics m JOIN runs r ON m.run_uuid = r.run_uuid WHERE "
                "r.experiment_id = :e AND r.lifecycle_stage = 'active' AND m.key IN :keys"
            ).bindparams(sa.bindparam("keys", expanding=True))
            for run_id, key in conn.execute(query, {**e, "keys": list(metrics)}):
                logged[run_id].add(key)
    finally:
        engine.dispose()
    return [
        _StoredRun(
            run_id,
            name,
            status,
            start_time,
            tags[run_id],
            float(reached[run_id]) if reached.get(run_id) is not None else float("nan"),
            frozenset(logged[run_id]),
        )
        for run_id, name, status, start_time in rows
    ]


def _run_row(sweep: str, run: Any) -> dict:
    """One row of :attr:`RunData.runs` from a :class:`_StoredRun` or an MLflow ``Run``."""
    if not isinstance(run, _StoredRun):
        run = _StoredRun.of(run)
    tags = run.tags
    experiment = _experiment(tags)
    missing = [
        t for t in REQUIRED_TAGS if t not in tags and not (t == schema.EXPERIMENT_TAG and experiment is not None)
    ]
    seed = _parse_number(tags.get(schema.SEED_TAG))
    budget = _parse_number(tags.get(schema.BUDGET_TAG))
    excluded = None
    if missing:
        excluded = "missing tags: " + ", ".join(missing)
    elif not isinstance(seed, int):
        excluded = f"tag {schema.SEED_TAG}={tags.get(schema.SEED_TAG)!r} is not an integer"
    if budget is not None and not isinstance(budget, (int, float)):
        excluded = excluded or f"tag {schema.BUDGET_TAG}={tags.get(schema.BUDGET_TAG)!r} is not a number"
        budget = None
    status = run.status
    reached = run.reached
    budget_value = float(budget) if budget is not None else float("nan")
    complete = status == "FINISHED" and (np.isnan(budget_value) or (not np.isnan(reached) and reached >= budget_value))
    row = {
        "sweep": sweep,
        "run_id": run.run_id,
        "run_name": run.run_name,
        "status": status,
        "algorithm": tags.get(schema.ALGORITHM_TAG),
        "label": tags.get(schema.LABEL_TAG) or tags.get(schema.ALGORITHM_TAG),
        "task": tags.get(schema.TASK_TAG),
        "experiment": experiment,
        "seed": seed if isinstance(seed, int) else None,
        "budget_env_steps": budget_value,
        "reached_env_steps": reached,
        "complete": bool(complete),
        "failed": status in FAILED_STATUSES,
        "error": tags.get(schema.ERROR_TAG),
        "excluded": excluded,
        "start_time": run.start_time,
        "video": tags.get(schema.VIDEO_TAG),
        "commit": tags.get(schema.GIT_COMMIT_TAG),
        "dirty": tags.get(schema.DIRTY_TAG),
        "resume": tags.get(schema.RESUME_TAG),
        # the compared provenance as one sortable string: runs with equal strings are comparable bit for bit
        "provenance": "; ".join(f"{k}={v}" for k, v in sorted(schema.compared_provenance(tags).items())) or None,
    }
    for key, value in tags.items():
        if key.startswith(schema.GRID_TAG_PREFIX):
            row["grid." + key[len(schema.GRID_TAG_PREFIX) :]] = _parse_number(value)
    return row


def _qualify_colliding_labels(runs: pd.DataFrame) -> pd.DataFrame:
    """A label that ran the same task in two of the loaded sweeps (e.g. a re-run of ``ppo`` after a fix) becomes
    ``"<label> [<sweep>]"`` throughout that experiment, so both show up side by side instead of one replacing the
    other. Sweeps that split the tasks of one label (e.g. one sweep per experiment) keep the plain label."""
    usable = runs[runs["excluded"].isna()]
    sweeps_per_cell = usable.groupby(["experiment", "label", "task"])["sweep"].nunique()
    colliding = sweeps_per_cell[sweeps_per_cell > 1].reset_index()[["experiment", "label"]].drop_duplicates()
    for experiment, label in colliding.itertuples(index=False):
        mask = (runs["experiment"] == experiment) & (runs["label"] == label) & runs["excluded"].isna()
        runs.loc[mask, "label"] = runs.loc[mask, "label"] + " [" + runs.loc[mask, "sweep"] + "]"
    return runs


def _mark_duplicates(runs: pd.DataFrame) -> pd.DataFrame:
    """Several runs of one (label, task, seed) in one sweep, e.g. a trial re-run after a crash: keep the complete one, else the one that got furthest, else the newest; the others get an ``excluded`` reason
    naming the kept run."""
    usable = runs[runs["excluded"].isna()].copy()
    if usable.empty:
        return runs
    usable["_rank_complete"] = usable["complete"].astype(int)
    usable["_rank_reached"] = usable["reached_env_steps"].fillna(-1.0)
    usable = usable.sort_values(["_rank_complete", "_rank_reached", "start_time"], ascending=False, kind="stable")
    for _, group in usable.groupby(["label", "task", "seed"], sort=False):
        if len(group) < 2:
            continue
        kept = group.iloc[0]
        for index in group.index[1:]:
            runs.loc[index, "excluded"] = (
                f"duplicate of run {kept['run_id']} ({kept['sweep']}/{kept['run_name']}) "
                "for the same label, task and seed"
            )
    return runs


def _metric_history(client, run_id: str, metric: str) -> list[tuple[int, float]]:
    """(env_steps, value) per logged step; a step logged twice keeps the value with the latest timestamp."""
    latest: dict[int, tuple[int, float]] = {}
    for m in client.get_metric_history(run_id, metric):
        if m.step not in latest or m.timestamp >= latest[m.step][0]:
            latest[m.step] = (m.timestamp, m.value)
    return [(step, value) for step, (_, value) in sorted(latest.items())]


#: URI schemes of MLflow's SQL stores, whose tables :func:`_stored_runs_sql` and :func:`_metric_histories_sql` read
#: in bulk.
SQL_SCHEMES = ("sqlite", "postgresql", "mysql", "mssql")


def _is_sql_store(uri: str) -> bool:
    return uri.split(":", 1)[0].split("+", 1)[0] in SQL_SCHEMES


# One way per need, by store: a SQL store's tables are read in bulk (the speed copy: one query per table, or per
# metric and 500 runs), a tracking server through the MLflow client (one request per page of runs, or per run and
# metric). tests/analysis/test_analysis_loading.py holds the two to the same frames on one store.
def _stored_runs(client: Any, uri: str, experiment_id: str, metrics: Sequence[str]) -> list[_StoredRun]:
    """Every active run of one experiment, with what the analysis reads of it."""
    if _is_sql_store(uri):
        return _stored_runs_sql(uri, experiment_id, metrics)
    return [_StoredRun.of(run) for run in _search_all_runs(client, experiment_id)]


def _metric_histories(
    client: Any, uri: str, jobs: Sequence[tuple[str, str]], max_workers: int
) -> list[list[tuple[int, float]]]:
    """The :func:`_metric_history` of each ``(run_id, metric)`` of ``jobs``, in order."""
    if _is_sql_store(uri):
        bulk = {
            metric: _metric_histories_sql(uri, [run_id for run_id, m in jobs if m == metric], metric)
            for metric in dict.fromkeys(m for _, m in jobs)
        }
        return [bulk[metric][run_id] for run_id, metric in jobs]
    with ThreadPoolExecutor(max_workers=max(1, max_workers)) as pool:
        return list(pool.map(lambda job: _metric_history(client, *job), jobs))


def _metric_histories_sql(
    uri: str, run_ids: Sequence[str], metric: str, chunk: int = 500
) -> dict[str, list[tuple[int, float]]]:
    """What :func:`_metric_history` returns, for many runs at once, read from the SQL store's ``metrics`` table (one
    query per ``chunk`` runs instead of one MLflow call per run: 8,000 runs of a Meta-World sweep load in seconds).
    Same rule: per step the value with the latest timestamp; a NaN is stored as ``is_nan``."""
    import sqlalchemy as sa

    engine = sa.create_engine(uri)
    out: dict[str, dict[int, tuple[int, float]]] = {run_id: {} for run_id in run_ids}
    query = sa.text(
        "SELECT run_uuid, step, timestamp, value, is_nan FROM metrics WHERE key = :key AND run_uuid IN "
        ":ids ORDER BY run_uuid, step, timestamp"
    ).bindparams(sa.bindparam("ids", expanding=True))
    try:
        with engine.connect() as conn:
            for i in range(0, len(run_ids), chunk):
                for run_id, step, timestamp, value, is_nan in conn.execute(
                    query, {"key": metric, "ids": list(run_ids[i : i + chunk])}
                ):
                    latest = out[run_id]
                    if step not in latest or timestamp >= latest[step][0]:
                        latest[int(step)] = (timestamp, float("nan") if is_nan else float(value))
    finally:
        engine.dispose()
    return {run_id: [(step, value) for step, (_, value) in sorted(latest.items())] for run_id, latest in out.items()}


def _run_frame(client: Any, uri: str, sweeps: Sequence[str], metrics: tuple[str, ...]) -> tuple[pd.DataFrame, dict]:
    """The run table (:data:`RUN_COLUMNS` plus the ``grid.*`` axes, sorted; duplicates and label collisions
    marked) of the sweeps, and the stored runs by id."""
    rows, runs_by_id = [], {}
    for sweep in dict.fromkeys(sweeps):
        experiment = client.get_experiment_by_name(sweep)
        if experiment is None:
            names = sorted(e.name for e in client.search_experiments())
            raise AnalysisInputError(
                f"sweep {sweep!r}: no MLflow experiment of that name; experiments in the store: {names}"
            )
        for run in _stored_runs(client, uri, experiment.experiment_id, metrics):
            rows.append(_run_row(sweep, run))
            runs_by_id[run.run_id] = run
    runs = pd.DataFrame(rows, columns=list(RUN_COLUMNS) if not rows else None)
    for column in RUN_COLUMNS:
        if column not in runs.columns:
            runs[column] = None
    grid_columns = sorted(c for c in runs.columns if c.startswith("grid."))
    runs = runs[list(RUN_COLUMNS) + grid_columns].reset_index(drop=True)
    runs["seed"] = runs["seed"].astype("Int64")
    for column in grid_columns:  # integer axes (k, N) stay integers despite the runs that lack them
        parsed = [row[column] for row in rows if row.get(column) is not None]
        if parsed and all(isinstance(v, int) for v in parsed):
            runs[column] = runs[column].astype("Int64")
    runs = _mark_duplicates(_qualify_colliding_labels(runs))
    runs = runs.sort_values(
        ["sweep", "experiment", "label", "task", "seed", "run_id"], na_position="last", kind="stable"
    ).reset_index(drop=True)
    return runs, runs_by_id


def _history_frame(jobs: Sequence[tuple[Any, str]], histories: Sequence[list[tuple[int, float]]]) -> pd.DataFrame:
    """The tidy history (:data:`TIDY_COLUMNS`): one row per logged point of each ``(run row, metric)`` job, in job
    and step order. Built column-wise (each run's fields repeated over its points), not row by row: a Meta-World
    sweep's store holds millions of points."""
    lengths = np.array([len(h) for h in histories], dtype=np.int64)
    total = int(lengths.sum())
    columns: dict[str, Any] = {}
    for name in RUN_KEY_COLUMNS:
        per_job = [getattr(row, name) for row, _ in jobs]
        if name == "seed":
            columns[name] = np.repeat(np.array([int(v) for v in per_job], dtype=np.int64), lengths)
        else:
            columns[name] = np.repeat(np.array(per_job, dtype=object), lengths)
    columns["env_steps"] = np.fromiter((step for h in histories for step, _ in h), dtype=np.int64, count=total)
    columns["metric"] = np.repeat(np.array([metric for _, metric in jobs], dtype=object), lengths)
    columns["value"] = np.fromiter((value for h in histories for _, value in h), dtype=float, count=total)
    return pd.DataFrame(columns, columns=list(TIDY_COLUMNS))


def load_runs(
    sweeps: str | Sequence[str],
    metrics: str | Iterable[str] = (schema.EVAL_SUCCESS_RATE,),
    tracking_uri: str | None = None,
    max_workers: int = 8,
) -> RunData:
    """Load every run of the given sweeps and the full history of the requested metrics.

    sweeps: sweep (= MLflow experiment) names; an unknown name raises :class:`AnalysisInputError` listing the
        experiments in the store.
    metrics: metric keys, e.g. ``"eval/success_rate"``.
    tracking_uri: any MLflow tracking URI (SQLite file, http server); None = the contract's default.
    max_workers: threads fetching metric histories from a tracking server (one request per run and metric); a SQL
        store's histories are read in bulk (:func:`_metric_histories_sql`).
    """
    from mlflow.tracking import MlflowClient

    sweeps = [sweeps] if isinstance(sweeps, str) else list(sweeps)
    metrics = (metrics,) if isinstance(metrics, str) else tuple(metrics)
    if not sweeps:
        raise AnalysisInputError("sweeps: give at least one sweep name")
    if not metrics:
        raise AnalysisInputError("metrics: give at least one metric name, e.g. 'eval/success_rate'")
    uri = resolve_tracking_uri(tracking_uri)
    client = MlflowClient(tracking_uri=uri)
    runs, runs_by_id = _run_frame(client, uri, sweeps, metrics)
    usable = runs[runs["excluded"].isna()]
    jobs = [
        (row, metric)
        for row in usable.itertuples(index=False)
        for metric in metrics
        if metric in runs_by_id[row.run_id].metric_keys
    ]
    histories = _metric_histories(client, uri, [(row.run_id, metric) for row, metric in jobs], max_workers)
    history = _history_frame(jobs, histories)
    return RunData(runs=runs, history=history, metrics=metrics)


def logged_metric_names(tracking_uri: str | None, sweeps: Sequence[str]) -> list[str]:
    """Every metric key logged by any run of the sweeps (to name the allowed values when a metric is unknown)."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=resolve_tracking_uri(tracking_uri))
    names: set[str] = set()
    for sweep in sweeps:
        experiment = client.get_experiment_by_name(sweep)
        if experiment is not None:
            for run in _search_all_runs(client, experiment.experiment_id):
                names.update(run.data.metrics)
    return sorted(names)
