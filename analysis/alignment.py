"""Put every run's metric history on a common env-step grid, and take each run's final score at one env-step count.

Runs evaluate at env steps that differ from run to run (an iteration's env steps depend on the method and on episode
lengths), so curves are compared on a grid: the value of a run at grid step g is its latest evaluation at a step
<= g ("as of" g: what the agent had achieved with g env steps). Beyond the env steps a run reached it has no value
(NaN, so absent from the aligned frame): an unfinished run is never extrapolated. The grid runs to the last step any
run reached and holds every label's own end, so each label's curve runs to where its runs ended.

A comparison takes every run's final score as of one env-step count, the experiment's :func:`comparison_steps`
(the smallest budget among its finished runs): a method whose iterations overshoot the budget (16,000 env steps per
PPO iteration against a budget of 8,000) is scored on what it had at the budget, not on what it reached beyond it.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from mp3rl.analysis.loading import RUN_KEY_COLUMNS, TIDY_COLUMNS, RunData

DEFAULT_GRID_POINTS = 50
FINAL_COLUMNS = (*RUN_KEY_COLUMNS, "complete", "env_steps", "metric", "value")


def env_step_grid(runs: pd.DataFrame, num_points: int = DEFAULT_GRID_POINTS) -> np.ndarray:
    """Sorted grid (int env steps): ``num_points`` evenly spaced steps from ``max/num_points`` to ``max``, where
    ``max`` is the largest of the runs' ``budget_env_steps`` and ``reached_env_steps`` (a method whose iterations
    overshoot the budget runs past it), plus every label's own end (the fewest env steps any of its runs reached)
    and the :func:`comparison_steps` of each experiment, so that each curve ends where its runs ended."""
    if num_points < 1:
        raise ValueError(f"num_points: must be >= 1, got {num_points}")
    ends = np.fmax(runs["budget_env_steps"].to_numpy(dtype=float), runs["reached_env_steps"].to_numpy(dtype=float))
    end = float(np.nanmax(ends)) if not np.isnan(ends).all() else float("nan")
    if not np.isfinite(end) or end <= 0:
        raise ValueError("env_step_grid: the runs have neither a budget nor any logged step")
    even = np.round(np.linspace(end / num_points, end, num_points)).astype(np.int64)
    finished = runs[~runs["failed"].astype(bool)] if "failed" in runs else runs
    label_ends = finished.groupby(["experiment", "label"])["reached_env_steps"].min().dropna().to_numpy()
    compared = np.array([s for s in comparison_steps(runs).values() if s is not None], dtype=float)
    extra = np.concatenate([label_ends.astype(float), compared])
    extra = extra[(extra > 0) & (extra <= end)].astype(np.int64)
    return np.unique(np.concatenate([even, extra]))


def comparison_steps(runs: pd.DataFrame) -> dict[str, int | None]:
    """Per experiment, the env-step count its final scores are taken at: the smallest ``budget_env_steps`` of its
    complete runs (the smallest ``reached_env_steps`` of those without a budget tag). ``None`` where no run is
    complete yet (then every run's latest value counts). Equal budgets give the budget itself, whatever steps the
    runs' last iterations reached beyond it."""
    out: dict[str, int | None] = {}
    for experiment, group in runs.groupby("experiment", sort=True):
        done = group[group["complete"].astype(bool)]
        ends = done["budget_env_steps"].where(done["budget_env_steps"].notna(), done["reached_env_steps"]).dropna()
        out[str(experiment)] = int(ends.min()) if len(ends) else None
    return out


def _as_of(steps: np.ndarray, values: np.ndarray, grid: np.ndarray, reached: float) -> np.ndarray:
    """Value of the latest step <= g for each g in grid; NaN before the first logged step and past ``reached``
    (the env steps the run reached; NaN: its last logged step)."""
    index = np.searchsorted(steps, grid, side="right") - 1
    out = np.where(index >= 0, values[np.clip(index, 0, None)], np.nan)
    end = steps[-1] if np.isnan(reached) else max(float(reached), float(steps[-1]))
    return np.where(grid > end, np.nan, out)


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
        reached = experiment_runs.set_index("run_id")["reached_env_steps"].astype(float)
        run_ids = experiment_history["run_id"].to_numpy()
        source, grid_steps, grid_values = [], [], []
        for start, end in zip(starts, ends):  # one (run, metric) history each
            aligned = _as_of(steps[start:end], values[start:end], grid, reached.get(run_ids[start], np.nan))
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


def final_scores(data: RunData, metric: str, include_failed: bool = False, at_steps: int | None = None) -> pd.DataFrame:
    """One row per run: its score at the end of training, as of one env-step count per experiment.

    The final score of a run is its latest value at or before its experiment's :func:`comparison_steps` S (or
    ``at_steps``, for every experiment): an evaluation logged past S does not count, so methods whose iterations
    reach past the budget by different amounts are compared at the same env steps. A run with no value at or
    before S has no final score (no row: :func:`unscored_runs` lists it). A run that has not reached S (still
    running, or under budget) gives its latest value, marked by ``complete`` = False; so does every run of an
    experiment without a complete run. Failed runs (FAILED/KILLED) are left out unless ``include_failed``.
    Columns :data:`FINAL_COLUMNS` plus ``at_steps`` (S; -1 where there is none) and the ``grid.<key>`` columns of
    the runs; ``env_steps`` is the step of the value used.
    """
    if metric not in data.metrics:
        raise ValueError(f"metric: {metric!r} was not loaded; loaded metrics: {list(data.metrics)}")
    runs = data.runs[data.runs["excluded"].isna()]
    at = comparison_steps(runs) if at_steps is None else dict.fromkeys(runs["experiment"].unique(), int(at_steps))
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
        cut = at.get(run["experiment"])
        if cut is not None:
            points = points[points["env_steps"] <= cut]
            if points.empty:
                continue  # nothing logged by the comparison step: no score to compare (unscored_runs)
        last = points.iloc[-1]
        row = {c: run[c] for c in FINAL_COLUMNS if c in run}
        row.update(
            seed=int(run["seed"]),
            complete=bool(run["complete"]),
            env_steps=int(last["env_steps"]),
            metric=metric,
            value=float(last["value"]),
            at_steps=-1 if cut is None else int(cut),
        )
        row.update({c: run[c] for c in grid_columns})
        rows.append(row)
    frame = pd.DataFrame(rows, columns=[*FINAL_COLUMNS, "at_steps", *grid_columns])
    if rows:
        frame = frame.astype({"seed": "int64", "env_steps": "int64", "value": float, "at_steps": "int64"})
        frame = frame.astype({c: data.runs[c].dtype for c in grid_columns})
    return frame


def unscored_runs(data: RunData, metric: str, final: pd.DataFrame) -> pd.DataFrame:
    """The runs (not failed, not excluded) that have values of ``metric`` but none at or before their experiment's
    comparison step, so no row in ``final`` (:func:`final_scores`): columns of ``data.runs`` plus
    ``first_env_steps`` (their first logged step)."""
    runs = data.runs[data.runs["excluded"].isna() & ~data.runs["failed"]]
    history = data.history[data.history["metric"] == metric]
    first = history.groupby("run_id")["env_steps"].min()
    missing = runs[runs["run_id"].isin(first.index) & ~runs["run_id"].isin(final["run_id"])].copy()
    missing["first_env_steps"] = missing["run_id"].map(first).astype("int64")
    return missing
