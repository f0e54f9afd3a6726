"""The tables of ``mp3rl report``: per experiment the final aggregate metrics with stratified-bootstrap CIs, the
per-task finals, the learning curves, performance profiles, probability of improvement and the planning-horizon
ablation (:func:`compute_tables`, :class:`ReportTables`), computed from loaded runs (:mod:`mp3rl.analysis.loading`).

Which runs enter which part: FAILED/KILLED runs enter no metric (listed); runs carrying both
``mp3rl.grid.replan_every`` and ``mp3rl.grid.num_basis`` form the Figure 7 grid and are kept out of the curves
(their dozens of variants would bury the comparison); every other run enters its experiment's curves and tables.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from rliable import metrics as rly_metrics

from mp3rl.analysis import run_schema as schema
from mp3rl.analysis.alignment import DEFAULT_GRID_POINTS, align, final_scores, unscored_runs
from mp3rl.analysis.loading import RunData
from mp3rl.analysis.metrics import (
    AGGREGATE_METRICS,
    DEFAULT_CONFIDENCE,
    DEFAULT_REPS,
    aggregate_metrics,
    performance_profiles,
    probability_of_improvement,
    sample_efficiency,
)
from mp3rl.analysis.scores import ScoreMatrix, ablation_table, is_ablation_run, score_matrix

DEFAULT_METRIC = schema.EVAL_SUCCESS_RATE
DEFAULT_POI_REPS = 500  # one Mann-Whitney test per task and replication: 50 tasks x 2000 reps is ~45 s cpu a pair
MAX_TASK_PANELS = 12  # experiments with more tasks (Meta-World's 50) get the aggregate view only, as in Figure 5
AGGREGATE_TASK = "(all tasks)"
RUN_LIST_COLUMNS = [
    "sweep",
    "run_name",
    "status",
    "label",
    "task",
    "seed",
    "reached_env_steps",
    "budget_env_steps",
    "error",
]
FINAL_METRICS_COLUMNS = [
    "experiment",
    "label",
    "metric",
    "point",
    "lower",
    "upper",
    "n_runs",
    "n_tasks",
    "at_env_steps",
]
FINAL_PER_TASK_COLUMNS = ["experiment", "task", "label", "iqm", "mean", "median", "std", "n_runs"]
CURVE_COLUMNS = ["experiment", "task", "label", "env_steps", "iqm", "lower", "upper", "n_runs", "n_tasks"]
PROFILE_COLUMNS = ["experiment", "label", "tau", "fraction", "lower", "upper"]
IMPROVEMENT_COLUMNS = ["experiment", "x", "y", "point", "lower", "upper", "n_tasks"]


@dataclass
class ReportTables:
    """Every table of the report (what is written as CSV), for notebooks and tests.

    runs: all runs (loading's run table plus ``final_value``, ``in_metrics``).
    final_metrics: experiment, label, metric, point, lower, upper, n_runs, n_tasks (aggregate over the experiment),
        at_env_steps (the env steps the final scores are taken at; -1: each run's latest, no run complete yet).
    final_per_task: experiment, task, label, iqm, mean, median, std, n_runs (point estimates).
    curves: experiment, task (a task id or "(all tasks)"), label, env_steps, iqm, lower, upper, n_runs, n_tasks.
    profiles: experiment, label, tau, fraction, lower, upper.
    improvement: experiment, x, y, point, lower, upper, n_tasks.
    ablation: task, algorithm, replan_every, num_basis, median, std, n_runs.
    """

    runs: pd.DataFrame
    final_metrics: pd.DataFrame
    final_per_task: pd.DataFrame
    curves: pd.DataFrame
    profiles: pd.DataFrame
    improvement: pd.DataFrame
    ablation: pd.DataFrame
    notes: list[str] = field(default_factory=list)


def file_slug(text: str) -> str:
    """``text`` as a file or folder name (runs of other characters than letters, digits, ``_.-`` become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


def _is_rate(values: np.ndarray) -> bool:
    """Scores in [0, 1] (a success rate): the optimality gap to 1 and profiles over [0, 1] make sense."""
    return bool(len(values)) and float(np.min(values)) >= 0.0 and float(np.max(values)) <= 1.0


def _taus(values: np.ndarray) -> np.ndarray:
    if _is_rate(values):
        return np.linspace(0.0, 1.0, 101)
    low, high = float(np.min(values)), float(np.max(values))
    return np.linspace(low, high if high > low else low + 1.0, 101)


def _default_pairs(final_metrics: pd.DataFrame) -> list[tuple[str, str]]:
    """The label with the highest final IQM against each other label."""
    iqm = final_metrics[final_metrics["metric"] == "IQM"].sort_values(["point", "label"], ascending=[False, True])
    labels = list(iqm["label"])
    return [(labels[0], other) for other in labels[1:]]


@dataclass(frozen=True)
class _Bootstrap:
    """The bootstrap settings every rliable call of one report shares."""

    reps: int
    seed: int
    confidence: float

    @property
    def kwargs(self) -> dict:
        return {"reps": self.reps, "seed": self.seed, "confidence": self.confidence}


@dataclass
class _Parts:
    """The per-experiment pieces of the tables, concatenated by :meth:`tables`."""

    finals: list[pd.DataFrame] = field(default_factory=list)
    per_task: list[dict] = field(default_factory=list)
    curves: list[pd.DataFrame] = field(default_factory=list)
    profiles: list[pd.DataFrame] = field(default_factory=list)
    improvement: list[pd.DataFrame] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def tables(self, runs: pd.DataFrame, ablation: pd.DataFrame) -> ReportTables:
        def frame(parts, columns):
            return pd.concat(parts, ignore_index=True)[columns] if parts else pd.DataFrame(columns=columns)

        return ReportTables(
            runs=runs,
            final_metrics=frame(self.finals, FINAL_METRICS_COLUMNS),
            final_per_task=pd.DataFrame(self.per_task, columns=FINAL_PER_TASK_COLUMNS),
            curves=frame(self.curves, CURVE_COLUMNS),
            profiles=frame(self.profiles, PROFILE_COLUMNS),
            improvement=frame(self.improvement, IMPROVEMENT_COLUMNS),
            ablation=ablation,
            notes=self.notes,
        )


def compute_tables(
    data: RunData,
    metric: str = DEFAULT_METRIC,
    reps: int = DEFAULT_REPS,
    seed: int = 0,
    confidence: float = DEFAULT_CONFIDENCE,
    grid_points: int = DEFAULT_GRID_POINTS,
    compare: Sequence[tuple[str, str]] | None = None,
    poi_reps: int | None = DEFAULT_POI_REPS,
    max_task_panels: int = MAX_TASK_PANELS,
    at_steps: int | None = None,
) -> ReportTables:
    """All numbers of the report (no files). ``compare``: label pairs for the probability of improvement
    (default: in each experiment, the best label by final IQM against every other); ``poi_reps``: its bootstrap
    replications (None: ``reps``), fewer by default because each costs one Mann-Whitney test per task;
    ``at_steps``: the env steps every final score is taken at (default: each experiment's comparison step,
    :func:`~mp3rl.analysis.alignment.comparison_steps`)."""
    final = final_scores(data, metric, at_steps=at_steps)
    ablation_mask = is_ablation_run(final)
    ablation = ablation_table(final[ablation_mask]) if ablation_mask.any() else ablation_table(final.iloc[:0])
    main = final[~ablation_mask]
    # the curves: every run that is not failed and not an ablation cell, also those without a final score (their
    # first evaluation lies past the comparison step): each label's curve runs to its own end
    runs = data.runs[data.runs["excluded"].isna() & ~data.runs["failed"]]
    curve_runs = runs.loc[~is_ablation_run(runs), "run_id"]
    aligned = align(data, num_points=grid_points)
    aligned = aligned[(aligned["metric"] == metric) & aligned["run_id"].isin(curve_runs)]
    bootstrap = _Bootstrap(reps, seed, confidence)
    parts = _Parts()
    parts.notes.extend(_comparison_notes(data, final, unscored_runs(data, metric, final), metric))
    for experiment in sorted(main["experiment"].unique()):
        rows, curve_points = main[main["experiment"] == experiment], aligned[aligned["experiment"] == experiment]
        _add_experiment(parts, experiment, rows, curve_points, metric, bootstrap, compare, poi_reps, max_task_panels)
    return parts.tables(_run_table(data, final), ablation)


def _add_experiment(
    parts: _Parts,
    experiment: str,
    final: pd.DataFrame,
    aligned: pd.DataFrame,
    metric: str,
    bootstrap: _Bootstrap,
    compare: Sequence[tuple[str, str]] | None,
    poi_reps: int | None,
    max_task_panels: int,
) -> None:
    """One experiment's rows of every table: aggregate final metrics, per-task scores, learning curves (per task
    up to ``max_task_panels`` tasks, the aggregate from 2 tasks on), profiles and probability of improvement."""
    tasks = sorted(final["task"].unique())
    matrix = score_matrix(final)
    values = final["value"].to_numpy(float)
    names = AGGREGATE_METRICS if _is_rate(values) else tuple(m for m in AGGREGATE_METRICS if m != "Optimality Gap")
    if "Optimality Gap" not in names:
        parts.notes.append(
            f"{experiment}: {metric} is not within [0, 1], so no optimality gap (it needs a target score)"
            + ("; the aggregates over tasks mix the tasks' raw scales (not normalised)" if len(tasks) >= 2 else "")
        )
    table = aggregate_metrics(matrix, names, **bootstrap.kwargs)
    parts.finals.append(table.assign(experiment=experiment, at_env_steps=int(final["at_steps"].iloc[0])))
    parts.notes.extend(_matrix_notes(experiment, matrix))
    parts.per_task.extend(_per_task_rows(experiment, final))
    if len(tasks) <= max_task_panels:
        for task in tasks:
            task_curve = sample_efficiency(aligned[aligned["task"] == task], **bootstrap.kwargs)
            parts.curves.append(task_curve.assign(experiment=experiment, task=task))
    if len(tasks) >= 2:
        parts.curves.append(
            sample_efficiency(aligned, **bootstrap.kwargs).assign(experiment=experiment, task=AGGREGATE_TASK)
        )
        profile = performance_profiles(matrix, _taus(values), **bootstrap.kwargs)
        parts.profiles.append(profile.assign(experiment=experiment))
    labels = set(matrix.labels)
    pairs = [p for p in compare if p[0] in labels and p[1] in labels] if compare is not None else _default_pairs(table)
    if pairs:
        improvement = probability_of_improvement(
            matrix, pairs, reps=poi_reps or bootstrap.reps, seed=bootstrap.seed, confidence=bootstrap.confidence
        )
        parts.improvement.append(improvement.assign(experiment=experiment))


#: Runs of one label that reach the comparison step by more than this fraction apart from another label's are named
#: in the report: their curves run on past the step their final scores are taken at.
UNEQUAL_REACH = 0.02


def _comparison_notes(data: RunData, final: pd.DataFrame, unscored: pd.DataFrame, metric: str) -> list[str]:
    """Per experiment: the env steps its final scores are taken at, where its labels' runs reached unequal env
    steps (iterations of unequal size overshoot the budget by different amounts) or some runs have no value by
    then."""
    notes = []
    runs = data.runs[data.runs["excluded"].isna() & ~data.runs["failed"]]
    for experiment, rows in final.groupby("experiment", sort=True):
        at = int(rows["at_steps"].iloc[0])
        if at < 0:
            continue
        reached = runs[runs["experiment"] == experiment].groupby("label")["reached_env_steps"].max().dropna()
        unequal = len(reached) and reached.max() > at * (1 + UNEQUAL_REACH)
        missing = unscored[unscored["experiment"] == experiment]
        if not unequal and not len(missing):
            continue
        note = f"{experiment}: final scores are taken as of {at:,} env steps for every label"
        if unequal:
            note += " (the labels' runs reached " + ", ".join(f"{k} {int(v):,}" for k, v in reached.items()) + ")"
        if len(missing):
            first = missing.groupby("label")["first_env_steps"].min()
            note += (
                "; no "
                + metric
                + " by then, so not compared: "
                + ", ".join(
                    f"{label} ({int((missing['label'] == label).sum())} runs, first at {int(step):,})"
                    for label, step in first.items()
                )
            )
        notes.append(note)
    return notes


def _matrix_notes(experiment: str, matrix: ScoreMatrix) -> list[str]:
    """What the reader must know about an experiment's score matrix: labels that ran different task sets, runs left out
    to make it full."""
    notes = []
    task_counts = {label: len(t) for label, t in matrix.tasks.items()}
    if len(set(matrix.tasks.values())) > 1:
        notes.append(
            f"{experiment}: the labels ran different task sets (tasks per label: {task_counts}); each "
            "aggregate is over its own tasks, probability of improvement over the shared ones"
        )
    if len(matrix.dropped):
        notes.append(
            f"{experiment}: {len(matrix.dropped)} run(s) of tasks with more seeds than others left out of "
            "the aggregate (rliable needs as many runs on every task): "
            + ", ".join(f"{r.label}/{r.task}/seed{r.seed}" for r in matrix.dropped.itertuples())
        )
    return notes


def _per_task_rows(experiment: str, final: pd.DataFrame) -> list[dict]:
    """Rows of ``final_per_task``: point estimates over the seeds of each (task, label) of the experiment."""
    rows = []
    for (task, label), cell in final.groupby(["task", "label"], sort=True):
        v = cell["value"].to_numpy(float)
        rows.append(
            {
                "experiment": experiment,
                "task": task,
                "label": label,
                "iqm": float(rly_metrics.aggregate_iqm(v[:, None])),
                "mean": float(np.mean(v)),
                "median": float(np.median(v)),
                "std": float(np.std(v, ddof=1)) if len(v) > 1 else 0.0,
                "n_runs": len(v),
            }
        )
    return rows


def _run_table(data: RunData, final: pd.DataFrame) -> pd.DataFrame:
    """Loading's run table plus ``final_value`` (NaN: no score) and ``in_metrics``."""
    runs = data.runs.copy()
    final_by_run = final.set_index("run_id")["value"]
    runs["final_value"] = runs["run_id"].map(final_by_run)
    runs["in_metrics"] = runs["run_id"].isin(final["run_id"])
    return runs
