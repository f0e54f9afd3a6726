"""The page of ``mp3rl report``: one HTML page with the paper's figures (PNG and SVG) and tables (CSV) for one or
more sweeps.

Layout, after the paper: per experiment (the appendix-F table of the tasks) the learning curves with one panel per
task (Figures 3, 4, 6), for experiments of several tasks the aggregate IQM curve and the performance profile
(Figure 5, e.g. all 50 Meta-World tasks), the final aggregate metrics with stratified bootstrap CIs, probability of
improvement, and the planning-horizon ablation heat map over k x N (Figure 7). Runs not FINISHED or short of their
budget make the report "partial"; failed, unfinished and excluded runs are listed.

The tables come from :mod:`mp3rl.analysis.report_tables`, the command line from :mod:`mp3rl.analysis.report_cli`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jinja2
import pandas as pd
from markupsafe import Markup

from mp3rl.analysis import run_schema as schema
from mp3rl.analysis.alignment import DEFAULT_GRID_POINTS
from mp3rl.analysis.loading import RunData
from mp3rl.analysis.metrics import (
    DEFAULT_CONFIDENCE,
    DEFAULT_REPS,
)
from mp3rl.analysis.provenance import mixing_warnings, provenance_table
from mp3rl.analysis.report_tables import (
    AGGREGATE_TASK,
    DEFAULT_METRIC,
    DEFAULT_POI_REPS,
    RUN_LIST_COLUMNS,
    ReportTables,
    compute_tables,
    file_slug,
)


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
            target = out / "videos" / f"{file_slug(str(label))}_{file_slug(str(task))}"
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
    at_steps: int | None = None,
) -> Path:
    """Compute the tables (:func:`compute_tables`), draw the figures and write ``out_dir/index.html`` (the template
    ``templates/report.html``) with the figures as PNG and SVG and the tables as CSV beside it. Returns the path of
    ``index.html``.

    ``y_scale``: the learning curves' y axis, ``auto`` / ``linear`` / ``symlog``
    (:func:`mp3rl.analysis.plots.choose_y_scale`). ``at_steps``: the env steps of every final score (default: each
    experiment's comparison step).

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
        at_steps=at_steps,
    )
    out = Path(out_dir)
    csv_files = _write_csv_files(tables, out)
    provenance = csv_files["provenance"]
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


def write_tables(data: RunData, out_dir: str | Path, metric: str = DEFAULT_METRIC, **options: Any) -> ReportTables:
    """The tables of :func:`write_report` alone, as ``out_dir/<name>.csv`` (the same files, the same numbers),
    without its figures and page: what a check of the numbers needs. ``options``: the keyword arguments of
    :func:`compute_tables` (``reps``, ``seed``, ``confidence``, ``grid_points``, ``compare``, ``poi_reps``,
    ``at_steps``). Returns the tables."""
    tables = compute_tables(data, metric, **options)
    _write_csv_files(tables, Path(out_dir))
    return tables


def _write_csv_files(tables: ReportTables, out: Path) -> dict[str, pd.DataFrame]:
    """Every table and the provenance table as ``out/<name>.csv`` (``out`` created); returns them by name."""
    out.mkdir(parents=True, exist_ok=True)
    csv_files = {
        "runs": tables.runs,
        "final_metrics": tables.final_metrics,
        "final_per_task": tables.final_per_task,
        "curves": tables.curves,
        "profiles": tables.profiles,
        "probability_of_improvement": tables.improvement,
        "ablation": tables.ablation,
        "provenance": provenance_table(tables.runs),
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
        slug = file_slug(experiment)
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
        at = tables.final_metrics.loc[tables.final_metrics["experiment"] == experiment, "at_env_steps"]
        sections.append(
            {
                "name": experiment,
                "at_env_steps": int(at.iloc[0]) if len(at) else -1,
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
        (f"Runs without a {metric} by the comparison step", no_data, RUN_LIST_COLUMNS),
        ("Excluded runs", excluded, ["sweep", "run_name", "run_id", "status", "excluded"]),
    ]
    return [{"heading": h, "count": len(frame), "table": _table_html(frame, columns)} for h, frame, columns in lists]
