"""Put every run's metric history on a common env-step grid, and take each run's final score.

Runs evaluate at env steps that differ from run to run (an iteration's env steps depend on episode lengths), so
curves are compared on a grid: the value of a run at grid step g is its latest evaluation at a step <= g ("as of"
g: what the agent had achieved with g env steps). Beyond the last step a run logged it has no value (NaN, so
absent from the aligned frame): an unfinished run is never extrapolated.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from mp3rl.analysis.loading import RUN_KEY_COLUMNS, TIDY_COLUMNS, RunData

DEFAULT_GRID_POINTS = 50
FINAL_COLUMNS = (*RUN_KEY_COLUMNS, "complete", "env_steps", "metric", "value")


def env_step_grid(runs: pd.DataFrame, num_points: int = DEFAULT_GRID_POINTS) -> np.ndarray:
    """Evenly spaced grid ``[num_points]`` (int env steps) from ``max/num_points`` to ``max``, where ``max`` is the
    largest ``budget_env_steps`` of the given runs (runs without a budget tag: their reached env steps)."""
    if num_points < 1:
        raise ValueError(f"num_points: must be >= 1, got {num_points}")
    ends = runs["budget_env_steps"].where(runs["budget_env_steps"].notna(), runs["reached_env_steps"])
    end = float(np.nanmax(ends.to_numpy(dtype=float))) if ends.notna().any() else float("nan")
    if not np.isfinite(end) or end <= 0:
        raise ValueError("env_step_grid: the runs have neither a budget nor any logged step")
    return np.unique(np.round(np.linspace(end / num_points, end, num_points)).astype(np.int64))


def _as_of(steps: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Value of the latest step <= g for each g in grid; NaN before the first and after the last logged step."""
    index = np.searchsorted(steps, grid, side="right") - 1
    out = np.where(index >= 0, values[np.clip(index, 0, None)], np.nan)
    return np.where(grid > steps[-1], np.nan, out)


def align(
    data: RunData, num_points: int = DEFAULT_GRID_POINTS, grids: Mapping[str, np.ndarray] | None = None
) -> pd.DataFrame:
    """Tidy frame of all loaded metrics on a per-experiment env-step grid.

    Every experiment gets its own grid (:func:`env_step_grid` over that experiment's runs, or
    ``grids[experiment]``), so that all tasks of an experiment (e.g. the 50 Meta-World tasks) share the steps they
    are aggregated at.
    Returns columns :data:`~mp3rl.analysis.loading.TIDY_COLUMNS` (``env_steps`` = grid step), one row per run,
    metric and grid step at which the run has a value.
    """
    history = data.history
    usable = data.runs[data.runs["excluded"].isna()]
    frames = []
    for experiment, experiment_runs in usable.groupby("experiment", sort=True):
        if grids and experiment in grids:
            grid = np.asarray(grids[experiment], dtype=np.int64)
        elif experiment_runs["budget_env_steps"].notna().any() or experiment_runs["reached_env_steps"].notna().any():
            grid = env_step_grid(experiment_runs, num_points)
        else:
            continue  # no budget and nothing logged yet: nothing to align
        experiment_history = history[history["experiment"] == experiment].sort_values(
            ["run_id", "metric", "env_steps"], kind="stable"
        )
        if experiment_history.empty:
            continue
        steps = experiment_history["env_steps"].to_numpy()
        values = experiment_history["value"].to_numpy(float)
        segment = (experiment_history["run_id"] + "\0" + experiment_history["metric"]).to_numpy()
        starts = np.flatnonzero(np.r_[True, segment[1:] != segment[:-1]])
        ends = np.r_[starts[1:], len(segment)]
        source, grid_steps, grid_values = [], [], []
        for start, end in zip(starts, ends):  # one (run, metric) history each
            aligned = _as_of(steps[start:end], values[start:end], grid)
            keep = ~np.isnan(aligned)
            source.append(np.full(keep.sum(), start))
            grid_steps.append(grid[keep])
            grid_values.append(aligned[keep])
        frame = experiment_history.iloc[np.concatenate(source)].reset_index(drop=True)
        frame["env_steps"] = np.concatenate(grid_steps).astype(np.int64)
        frame["value"] = np.concatenate(grid_values)
        frames.append(frame[list(TIDY_COLUMNS)])
    if not frames:
        return pd.DataFrame({c: pd.Series(dtype=history[c].dtype) for c in TIDY_COLUMNS})
    return pd.concat(frames, ignore_index=True)


def final_scores(data: RunData, metric: str, include_failed: bool = False) -> pd.DataFrame:
    """One row per run: its score at the end of training.

    The final score of a run is its value as of its ``budget_env_steps`` (an evaluation logged after the budget
    does not count); a run that has not reached its budget (still running, or under budget) gives its latest
    value, marked by ``complete`` = False. Failed runs (FAILED/KILLED) are left out unless ``include_failed``.
    Columns :data:`FINAL_COLUMNS` plus the ``grid.<key>`` columns of the runs; ``env_steps`` is the step of the
    evaluation used.
    """
    if metric not in data.metrics:
        raise ValueError(f"metric: {metric!r} was not loaded; loaded metrics: {list(data.metrics)}")
    runs = data.runs[data.runs["excluded"].isna()]
    if not include_failed:
        runs = runs[~runs["failed"]]
    history = data.history[data.history["metric"] == metric]
    grid_columns = [c for c in data.runs.columns if c.startswith("grid.")]
    rows = []
    by_run = dict(tuple(history.groupby("run_id", sort=False)))
    for run in runs.to_dict("records"):
        points = by_run.get(run["run_id"])
        if points is None:
            continue
        points = points.sort_values("env_steps")
        budget = run["budget_env_steps"]
        if not np.isnan(budget) and run["reached_env_steps"] >= budget:
            within = points[points["env_steps"] <= budget]
            points = within if not within.empty else points.iloc[:1]
        last = points.iloc[-1]
        row = {c: run[c] for c in FINAL_COLUMNS if c in run}
        row.update(
            seed=int(run["seed"]),
            complete=bool(run["complete"]),
            env_steps=int(last["env_steps"]),
            metric=metric,
            value=float(last["value"]),
        )
        row.update({c: run[c] for c in grid_columns})
        rows.append(row)
    frame = pd.DataFrame(rows, columns=list(FINAL_COLUMNS) + grid_columns)
    if rows:
        frame = frame.astype({"seed": "int64", "env_steps": "int64", "value": float})
        frame = frame.astype({c: data.runs[c].dtype for c in grid_columns})
    return frame
