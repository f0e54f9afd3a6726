"""Score matrices in rliable's layout, ``{label: scores[runs, tasks]}``, and the ablation grid table (Figure 7)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class ScoreMatrix:
    """Scores of each label as rliable wants them.

    scores: label -> ``[runs, tasks]`` float array; column j holds task ``tasks[label][j]``; each column keeps the
        runs of the lowest seeds, as many as the task with the fewest runs has (rliable needs a full matrix; the
        stratified bootstrap resamples runs within each task, so rows need not share a seed).
    tasks: label -> the task id of each column.
    seeds: label -> ``[runs, tasks]`` int array, the seed of each cell.
    dropped: rows of the input left out to make the matrices full (extra seeds of tasks with more runs).
    """

    scores: dict[str, np.ndarray]
    tasks: dict[str, tuple[str, ...]]
    seeds: dict[str, np.ndarray]
    dropped: pd.DataFrame = field(default_factory=pd.DataFrame)

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(self.scores)


def _single_metric(frame: pd.DataFrame) -> None:
    metrics = frame["metric"].unique() if "metric" in frame else []
    if len(metrics) > 1:
        raise ValueError(f"frame: holds several metrics {sorted(metrics)}; select one first")


def score_matrix(final: pd.DataFrame, labels: list[str] | None = None) -> ScoreMatrix:
    """Build rliable's score matrices from one score per run.

    final: rows with ``label``, ``task``, ``seed``, ``value`` (e.g. :func:`~mp3rl.analysis.alignment.final_scores`
        filtered to the tasks to aggregate over, e.g. one experiment); one metric only.
    labels: the labels to include, in this order (default: all, sorted). An unknown label raises ValueError naming
        the ones present.
    """
    _single_metric(final)
    present = sorted(final["label"].unique())
    labels = present if labels is None else list(labels)
    unknown = [label for label in labels if label not in present]
    if unknown:
        raise ValueError(f"labels: {unknown} have no scores; labels present: {present}")
    scores: dict[str, np.ndarray] = {}
    tasks: dict[str, tuple[str, ...]] = {}
    seeds: dict[str, np.ndarray] = {}
    dropped: list[pd.DataFrame] = []
    for label in labels:
        rows = final[final["label"] == label].sort_values(["task", "seed"], kind="stable")
        task_ids = tuple(sorted(rows["task"].unique()))
        per_task = [rows[rows["task"] == task] for task in task_ids]
        num_runs = min(len(r) for r in per_task)
        scores[label] = np.stack([r["value"].to_numpy(float)[:num_runs] for r in per_task], axis=1)
        seeds[label] = np.stack([r["seed"].to_numpy(np.int64)[:num_runs] for r in per_task], axis=1)
        tasks[label] = task_ids
        dropped.extend(r.iloc[num_runs:] for r in per_task if len(r) > num_runs)
    dropped_frame = pd.concat(dropped, ignore_index=True) if dropped else final.iloc[:0].copy()
    return ScoreMatrix(scores=scores, tasks=tasks, seeds=seeds, dropped=dropped_frame)


def common_tasks(matrix: ScoreMatrix, x: str, y: str) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """The columns of labels x and y restricted to the tasks both have, in the same order:
    ``(scores_x[runs_x, tasks], scores_y[runs_y, tasks], tasks)``."""
    shared = tuple(t for t in matrix.tasks[x] if t in matrix.tasks[y])
    if not shared:
        raise ValueError(f"labels {x!r} and {y!r} share no task")
    cols_x = [matrix.tasks[x].index(t) for t in shared]
    cols_y = [matrix.tasks[y].index(t) for t in shared]
    return matrix.scores[x][:, cols_x], matrix.scores[y][:, cols_y], shared


ABLATION_AXES = ("grid.replan_every", "grid.num_basis")
ABLATION_COLUMNS = ("task", "algorithm", "replan_every", "num_basis", "median", "std", "n_runs")


def ablation_table(final: pd.DataFrame, rows: str = ABLATION_AXES[0], cols: str = ABLATION_AXES[1]) -> pd.DataFrame:
    """Figure 7's numbers: per task, algorithm and grid cell (k = ``replan_every``, N = ``num_basis``), the median
    and the standard deviation (``ddof=1``; 0 for a single run) of the final scores over seeds.

    final: final scores with the grid columns (``grid.replan_every``, ``grid.num_basis``); runs lacking either are
        not part of the ablation and are ignored. Returns columns :data:`ABLATION_COLUMNS` (the axis columns named
        without ``grid.``), sorted by task, algorithm, k, N.
    """
    _single_metric(final)
    row_name, col_name = rows.removeprefix("grid."), cols.removeprefix("grid.")
    if rows not in final or cols not in final:
        return pd.DataFrame(columns=["task", "algorithm", row_name, col_name, "median", "std", "n_runs"])
    cells = final.dropna(subset=[rows, cols])
    out = []
    for (task, algorithm, k, n), group in cells.groupby(["task", "algorithm", rows, cols], sort=True):
        values = group["value"].to_numpy(float)
        out.append(
            {
                "task": task,
                "algorithm": algorithm,
                row_name: k,
                col_name: n,
                "median": float(np.median(values)),
                "std": float(np.std(values, ddof=1)) if len(values) > 1 else 0.0,
                "n_runs": len(values),
            }
        )
    return pd.DataFrame(out, columns=["task", "algorithm", row_name, col_name, "median", "std", "n_runs"])


def is_ablation_run(final: pd.DataFrame) -> pd.Series:
    """Boolean mask: rows that carry both ablation grid tags (they form the Figure 7 grid, not learning curves)."""
    if not all(axis in final for axis in ABLATION_AXES):
        return pd.Series(False, index=final.index)
    return final[list(ABLATION_AXES)].notna().all(axis=1)
