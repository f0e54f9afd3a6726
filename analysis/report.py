"""``mp3rl report``: one HTML page with the paper's figures (PNG and SVG) and tables (CSV) for one or more sweeps.

Layout, after the paper: per experiment (the appendix-F table of the tasks) the learning curves with one panel per
task (Figures 3, 4, 6), for experiments of several tasks the aggregate IQM curve and the performance profile
(Figure 5, e.g. all 50 Meta-World tasks), the final aggregate metrics with stratified bootstrap CIs, probability of
improvement, and the planning-horizon ablation heat map over k x N (Figure 7). Runs not FINISHED or short of their
budget make the report "partial"; failed, unfinished and excluded runs are listed.

Which runs enter which part: FAILED/KILLED runs enter no metric (listed); runs carrying both
``mp3rl.grid.replan_every`` and ``mp3rl.grid.num_basis`` form the Figure 7 grid and are kept out of the curves
(their dozens of variants would bury the comparison); every other run enters its experiment's curves and tables.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jinja2
import numpy as np
import pandas as pd
from markupsafe import Markup
from rliable import metrics as rly_metrics

from mp3rl.analysis import run_schema as schema
from mp3rl.analysis.alignment import DEFAULT_GRID_POINTS, align, final_scores
from mp3rl.analysis.eta import running_sweep_lines
from mp3rl.analysis.loading import AnalysisInputError, RunData, load_runs, logged_metric_names
from mp3rl.analysis.metrics import (
    AGGREGATE_METRICS,
    DEFAULT_CONFIDENCE,
    DEFAULT_REPS,
    aggregate_metrics,
    performance_profiles,
    probability_of_improvement,
    sample_efficiency,
)
from mp3rl.analysis.provenance import mixing_warnings, provenance_table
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
FINAL_METRICS_COLUMNS = ["experiment", "label", "metric", "point", "lower", "upper", "n_runs", "n_tasks"]
FINAL_PER_TASK_COLUMNS = ["experiment", "task", "label", "iqm", "mean", "median", "std", "n_runs"]
CURVE_COLUMNS = ["experiment", "task", "label", "env_steps", "iqm", "lower", "upper", "n_runs", "n_tasks"]
PROFILE_COLUMNS = ["experiment", "label", "tau", "fraction", "lower", "upper"]
IMPROVEMENT_COLUMNS = ["experiment", "x", "y", "point", "lower", "upper", "n_tasks"]


@dataclass
class ReportTables:
    """Every table of the report (what is written as CSV), for notebooks and tests.

    runs: all runs (loading's run table plus ``final_value``, ``in_metrics``).
    final_metrics: experiment, label, metric, point, lower, upper, n_runs, n_tasks (aggregate over the experiment).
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


def _slug(text: str) -> str:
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
) -> ReportTables:
    """All numbers of the report (no files). ``compare``: label pairs for the probability of improvement
    (default: in each experiment, the best label by final IQM against every other); ``poi_reps``: its bootstrap
    replications (None: ``reps``), fewer by default because each costs one Mann-Whitney test per task."""
    final = final_scores(data, metric)
    ablation_mask = is_ablation_run(final)
    ablation = ablation_table(final[ablation_mask]) if ablation_mask.any() else ablation_table(final.iloc[:0])
    main = final[~ablation_mask]
    aligned = align(data, num_points=grid_points)
    aligned = aligned[(aligned["metric"] == metric) & aligned["run_id"].isin(main["run_id"])]
    bootstrap = _Bootstrap(reps, seed, confidence)
    parts = _Parts()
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
    parts.finals.append(table.assign(experiment=experiment))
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


def _table_html(frame: pd.DataFrame, columns: Sequence[str] | None = None) -> Markup:
    if frame.empty:
        return Markup("<p><em>none</em></p>")
    shown = frame[list(columns)] if columns is not None else frame
    shown = shown.copy()
    for column in shown.columns:  # None (e.g. no error message) shows as empty, not "None"; floats keep their format
        if shown[column].dtype == object:
            shown[column] = shown[column].where(shown[column].notna(), "")
    return Markup(  # pandas escapes every cell (escape=True): markup the template inserts as it is
        shown.to_html(index=False, na_rep="", float_format=lambda x: f"{x:.4g}", border=0, classes="table", escape=True)
    )


@dataclass(frozen=True)
class _Figure:
    """One figure of the page: PNG and SVG paths relative to the report folder, and its caption."""

    png: str
    svg: str
    caption: str


VIDEO_ARTIFACT = schema.VIDEO_ARTIFACT
TRAJECTORY_ARTIFACT = f"{schema.VIDEO_ARTIFACT_DIR}/trajectory.png"  # MP policies' desired vs. tracked positions
TEMPLATES = Path(__file__).parent / "templates"


def _render(template: str, **context: Any) -> str:
    """``TEMPLATES/<template>`` rendered with autoescaping (every string from run data is escaped)."""
    environment = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        autoescape=True,
        keep_trailing_newline=True,
        undefined=jinja2.StrictUndefined,
    )
    return environment.get_template(template).render(**context)


def _videos(runs: pd.DataFrame, tracking_uri: str | None, out: Path) -> list[dict[str, Any]]:
    """One evaluation video per (label, task): that of the lowest-seed finished run that logged one (tag
    ``mp3rl.video``: the platform's ``evaluation/video.mp4``, with ``evaluation/trajectory.png`` for MP policies),
    copied into ``out/videos/``. Returns per video its ``src`` (relative to ``out``), ``caption`` and
    ``trajectory`` (a :class:`_Figure` or None)."""
    from mlflow.tracking import MlflowClient

    from mp3rl.analysis.loading import resolve_tracking_uri

    client = MlflowClient(tracking_uri=resolve_tracking_uri(tracking_uri))
    out = out.resolve()  # MLflow returns absolute download paths; the page links them relative to out
    videos = []
    # the tag says which runs logged a video (the platform sets it after the upload): only those are asked for
    # their artifacts, one MLflow call each (listing every run's took minutes on 8,000 runs)
    logged_one = runs["video"] == VIDEO_ARTIFACT
    candidates = runs[runs["excluded"].isna() & ~runs["failed"] & logged_one].sort_values(["label", "task", "seed"])
    for (label, task), group in candidates.groupby(["label", "task"], sort=True):
        for _, run in group.iterrows():
            try:
                logged = {a.path for a in client.list_artifacts(run["run_id"], schema.VIDEO_ARTIFACT_DIR)}
            except Exception:
                logged = set()
            if VIDEO_ARTIFACT not in logged:
                continue
            target = out / "videos" / f"{_slug(str(label))}_{_slug(str(task))}"
            target.mkdir(parents=True, exist_ok=True)
            video = Path(client.download_artifacts(run["run_id"], VIDEO_ARTIFACT, str(target)))
            trajectory = None
            if TRAJECTORY_ARTIFACT in logged:
                fig = Path(client.download_artifacts(run["run_id"], TRAJECTORY_ARTIFACT, str(target)))
                path = fig.relative_to(out).as_posix()
                caption = f"{label} on {task}: desired vs. tracked joint positions, replanning times dotted"
                trajectory = _Figure(path, path, caption)
            videos.append(
                {
                    "src": video.relative_to(out).as_posix(),
                    "caption": f"{label} on {task}, seed {run['seed']} (evaluation episode 0, deterministic policy)",
                    "trajectory": trajectory,
                }
            )
            break
    return videos


def write_report(
    data: RunData,
    out_dir: str | Path,
    metric: str = DEFAULT_METRIC,
    reps: int = DEFAULT_REPS,
    seed: int = 0,
    confidence: float = DEFAULT_CONFIDENCE,
    grid_points: int = DEFAULT_GRID_POINTS,
    compare: Sequence[tuple[str, str]] | None = None,
    poi_reps: int | None = DEFAULT_POI_REPS,
    title: str | None = None,
    videos: bool = False,
    tracking_uri: str | None = None,
    y_scale: str = "auto",
) -> Path:
    """Compute the tables (:func:`compute_tables`), draw the figures and write ``out_dir/index.html`` (the template
    ``templates/report.html``) with the figures as PNG and SVG and the tables as CSV beside it. Returns the path of
    ``index.html``.

    ``y_scale``: the learning curves' y axis, ``auto`` / ``linear`` / ``symlog``
    (:func:`mp3rl.analysis.plots.choose_y_scale`).

    ``videos``: embed one evaluation video per label and task (the runs' ``evaluation/video.mp4`` artifacts, see
    ``mp3rl render``, read from ``tracking_uri``, the store of ``data``), with the trajectory figure of MP policies.
    """
    tables = compute_tables(
        data,
        metric,
        reps=reps,
        seed=seed,
        confidence=confidence,
        grid_points=grid_points,
        compare=compare,
        poi_reps=poi_reps,
    )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_files = _write_csv_files(tables, out)
    provenance = provenance_table(tables.runs)
    provenance.to_csv(out / "provenance.csv", index=False)
    csv_files["provenance"] = provenance
    sweeps = sorted(data.runs["sweep"].unique()) if len(data.runs) else []
    ci = f"{confidence:.0%}"
    page = _render(
        "report.html",
        title=title or "mp3rl report",
        heading=(title or "mp3rl report: " + ", ".join(sweeps)) + (" (partial)" if data.partial else ""),
        sweeps=sweeps,
        metric=metric,
        ci=ci,
        reps=reps,
        seed=seed,
        poi_reps=poi_reps or reps,
        status=_run_status(data, tables.runs),
        notes=tables.notes,
        provenance_warnings=mixing_warnings(tables.runs),
        provenance=_table_html(provenance),
        experiments=_experiment_sections(tables, out, metric, ci, y_scale),
        ablation=_ablation_section(tables.ablation, out, metric),
        videos=_videos(tables.runs, tracking_uri, out) if videos and len(tables.runs) else [],
        run_lists=_run_lists(tables.runs, metric),
        csv_names=list(csv_files),
    )
    index = out / "index.html"
    index.write_text(page, encoding="utf-8")
    return index


def _write_csv_files(tables: ReportTables, out: Path) -> dict[str, pd.DataFrame]:
    """Every table as ``out/<name>.csv``; returns them by name."""
    csv_files = {
        "runs": tables.runs,
        "final_metrics": tables.final_metrics,
        "final_per_task": tables.final_per_task,
        "curves": tables.curves,
        "profiles": tables.profiles,
        "probability_of_improvement": tables.improvement,
        "ablation": tables.ablation,
    }
    for name, frame in csv_files.items():
        frame.to_csv(out / f"{name}.csv", index=False)
    return csv_files


def _run_status(data: RunData, runs: pd.DataFrame) -> dict[str, Any]:
    """The counts of the page's status line: usable runs, unfinished ones (running, failed, finished under budget),
    excluded ones."""
    usable = runs[runs["excluded"].isna()]
    unfinished = usable[~usable["complete"]]
    return {
        "partial": data.partial,
        "usable": len(usable),
        "unfinished": len(unfinished),
        "running": int((unfinished["status"] == "RUNNING").sum()),
        "failed": int(unfinished["failed"].sum()),
        "under_budget": int((unfinished["status"] == "FINISHED").sum()),
        "excluded": len(runs) - len(usable),
    }


def _experiment_sections(
    tables: ReportTables, out: Path, metric: str, ci: str, y_scale: str = "auto"
) -> list[dict[str, Any]]:
    """Per experiment: its figures (drawn and saved into ``out``) and its tables as HTML."""
    from mp3rl.analysis import plots

    labels_all = sorted(set(tables.final_metrics["label"]) | set(tables.curves["label"]))
    colors = plots.label_colors(labels_all)
    sections = []
    for experiment in sorted(tables.final_metrics["experiment"].unique()):
        slug = _slug(experiment)
        figures = []
        experiment_curves = tables.curves[tables.curves["experiment"] == experiment]
        per_task = {task: c for task, c in experiment_curves.groupby("task", sort=True) if task != AGGREGATE_TASK}
        if per_task:
            fig = plots.plot_learning_curves(
                per_task, colors, f"{experiment}: IQM of {metric} over seeds ({ci} CI)", metric, y_scale
            )
            caption = f"Learning curves, {experiment} (one panel per task)"
            figures.append(_Figure(*plots.save_figure(fig, out, f"learning_curves_{slug}"), caption))
        aggregate = experiment_curves[experiment_curves["task"] == AGGREGATE_TASK]
        if len(aggregate):
            n_tasks = int(aggregate["n_tasks"].max())
            title = f"{experiment}: IQM over {n_tasks} tasks ({ci} CI)"
            fig = plots.plot_aggregate_curve(aggregate, colors, title, f"IQM {metric}", y_scale)
            figures.append(
                _Figure(*plots.save_figure(fig, out, f"aggregate_{slug}"), f"Aggregate IQM vs env steps, {experiment}")
            )
        experiment_profiles = tables.profiles[tables.profiles["experiment"] == experiment]
        if len(experiment_profiles):
            title = f"{experiment}: performance profile ({ci} CI)"
            fig = plots.plot_performance_profile(experiment_profiles, colors, title, rf"final {metric} ($\tau$)")
            caption = f"Performance profile (fraction of runs above tau), {experiment}"
            figures.append(_Figure(*plots.save_figure(fig, out, f"profile_{slug}"), caption))
        improvement = tables.improvement[tables.improvement["experiment"] == experiment]
        sections.append(
            {
                "name": experiment,
                "figures": figures,
                "final_metrics": _table_html(tables.final_metrics[tables.final_metrics["experiment"] == experiment]),
                "final_per_task": _table_html(tables.final_per_task[tables.final_per_task["experiment"] == experiment]),
                "improvement": _table_html(improvement) if len(improvement) else None,
            }
        )
    return sections


def _ablation_section(ablation: pd.DataFrame, out: Path, metric: str) -> dict[str, Any] | None:
    """Figure 7 (drawn and saved into ``out``) and its table; None without ablation runs."""
    if not len(ablation):
        return None
    from mp3rl.analysis import plots

    fig = plots.plot_ablation_heatmaps(ablation, metric)
    caption = f"Median final {metric} (± std over seeds) per k x N"
    return {"figure": _Figure(*plots.save_figure(fig, out, "ablation"), caption), "table": _table_html(ablation)}


def _run_lists(runs: pd.DataFrame, metric: str) -> list[dict[str, Any]]:
    """The run lists at the end of the page: failed, incomplete, without the metric, excluded."""
    usable = runs[runs["excluded"].isna()]
    unfinished = usable[~usable["complete"]]
    failed = usable[usable["failed"]]
    running = unfinished[~unfinished["failed"]]
    no_data = usable[~usable["failed"] & ~usable["in_metrics"]]
    excluded = runs[runs["excluded"].notna()]
    lists = [
        ("Failed runs", failed, RUN_LIST_COLUMNS),
        ("Incomplete runs: running or under budget", running, RUN_LIST_COLUMNS),
        (f"Runs without any {metric}", no_data, RUN_LIST_COLUMNS),
        ("Excluded runs", excluded, ["sweep", "run_name", "run_id", "status", "excluded"]),
    ]
    return [{"heading": h, "count": len(frame), "table": _table_html(frame, columns)} for h, frame, columns in lists]


def _parse_pair(text: str) -> tuple[str, str]:
    x, sep, y = text.partition(":")
    if not sep or not x or not y:
        raise argparse.ArgumentTypeError(f"--compare: expected X:Y (two labels), got {text!r}")
    return x, y


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mp3rl report", description=__doc__.splitlines()[0])
    parser.add_argument("sweeps", nargs="+", metavar="SWEEP", help="sweep names (= MLflow experiment names)")
    parser.add_argument("--metric", default=DEFAULT_METRIC, help=f"metric to report (default {DEFAULT_METRIC})")
    parser.add_argument("--out", default=None, help="output folder (default reports/<sweeps joined by +>)")
    parser.add_argument(
        "--tracking-uri",
        default=None,
        help="MLflow tracking URI (default $MLFLOW_TRACKING_URI, else sqlite:///mlflow.db)",
    )
    parser.add_argument("--reps", type=int, default=DEFAULT_REPS, help=f"bootstrap replications ({DEFAULT_REPS})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap (0)")
    parser.add_argument("--confidence", type=float, default=DEFAULT_CONFIDENCE, help="CI size (0.95)")
    parser.add_argument(
        "--grid-points",
        type=int,
        default=DEFAULT_GRID_POINTS,
        help=f"env-step grid points of the learning curves ({DEFAULT_GRID_POINTS})",
    )
    parser.add_argument(
        "--compare",
        type=_parse_pair,
        action="append",
        default=None,
        metavar="X:Y",
        help="label pair for the probability of improvement (repeatable; default: best label by "
        "final IQM against every other, per experiment)",
    )
    parser.add_argument(
        "--y-scale",
        choices=["auto", "linear", "symlog"],
        default="auto",
        help="y axis of the learning curves: auto (symlog when the labels' values differ by 30x or more), "
        "linear or symlog",
    )
    parser.add_argument(
        "--poi-reps",
        type=int,
        default=DEFAULT_POI_REPS,
        help=f"bootstrap replications of the probability of improvement ({DEFAULT_POI_REPS}; each "
        "costs one Mann-Whitney test per task)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """``mp3rl report SWEEP [SWEEP...] --metric M --out DIR [--tracking-uri URI] [--reps N] [--seed S]``.

    argv: the arguments after ``report``. Returns 0 on success, 2 on bad input (unknown sweep, metric or label,
    bad flag), in which case nothing is written.
    """
    import matplotlib

    matplotlib.use("Agg")
    parser = _parser()
    try:
        args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exit_:
        return int(exit_.code or 0)

    def fail(message: str) -> int:
        print(f"mp3rl report: error: {message}", file=sys.stderr)
        return 2

    if args.reps < 1:
        return fail(f"--reps: must be >= 1, got {args.reps}")
    if not 0.0 < args.confidence < 1.0:
        return fail(f"--confidence: must lie in (0, 1), got {args.confidence}")
    if args.poi_reps < 1:
        return fail(f"--poi-reps: must be >= 1, got {args.poi_reps}")
    if args.grid_points < 1:
        return fail(f"--grid-points: must be >= 1, got {args.grid_points}")
    try:
        data = load_runs(args.sweeps, [args.metric], tracking_uri=args.tracking_uri)
        if data.history.empty:
            logged = logged_metric_names(args.tracking_uri, args.sweeps)
            if logged and args.metric not in logged:
                return fail(f"--metric: no run of {args.sweeps} logged {args.metric!r}; logged metrics: {logged}")
    except AnalysisInputError as error:
        return fail(str(error))
    if args.compare:
        labels = sorted(data.runs["label"].dropna().unique())
        unknown = sorted({label for pair in args.compare for label in pair if label not in labels})
        if unknown:
            return fail(f"--compare: unknown labels {unknown}; labels in the sweeps: {labels}")
    out = Path(args.out) if args.out else Path("reports") / "+".join(_slug(s) for s in args.sweeps)
    index = write_report(
        data,
        out,
        args.metric,
        reps=args.reps,
        seed=args.seed,
        confidence=args.confidence,
        grid_points=args.grid_points,
        compare=args.compare,
        poi_reps=args.poi_reps,
        videos=True,
        tracking_uri=args.tracking_uri,
        y_scale=args.y_scale,
    )
    print(f"mp3rl report: wrote {index}{' (partial sweep)' if data.partial else ''}")
    for line in mixing_warnings(data.runs):
        print(f"mp3rl report: warning: {line}", file=sys.stderr)
    for line in running_sweep_lines(args.tracking_uri, args.sweeps):  # elapsed and ETA of a sweep still running
        print(f"mp3rl report: {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
