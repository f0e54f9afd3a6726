"""Aggregate metrics with stratified bootstrap confidence intervals, computed by rliable (Agarwal et al. 2021).

rliable's ``random_state`` argument does not seed its stratified bootstrap: ``StratifiedBootstrap.update_indices``
draws from numpy's global generator. Every function here therefore seeds that global generator from
``(seed, label, ...)`` for the duration of one rliable call and restores it afterwards, so (a) the same input and
seed give the same interval, (b) one label's interval does not depend on which other labels are in the call, and
(c) the caller's numpy global state is left as it was.
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from functools import partial

import numpy as np
import pandas as pd
import scipy.stats
from rliable import library as rly
from rliable import metrics as rly_metrics

from mp3rl.analysis.scores import ScoreMatrix, common_tasks

DEFAULT_REPS = 2000
DEFAULT_CONFIDENCE = 0.95
AGGREGATE_METRICS = ("IQM", "Mean", "Median", "Optimality Gap")
AGGREGATE_COLUMNS = ("label", "metric", "point", "lower", "upper", "n_runs", "n_tasks")
CURVE_COLUMNS = ("label", "env_steps", "iqm", "lower", "upper", "n_runs", "n_tasks")
PROFILE_COLUMNS = ("label", "tau", "fraction", "lower", "upper")
IMPROVEMENT_COLUMNS = ("x", "y", "point", "lower", "upper", "n_tasks")


@contextmanager
def seeded_global_numpy(seed: int, *keys: str) -> Iterator[None]:
    """Seed numpy's global generator from ``seed`` and the string ``keys`` (crc32, so stable across processes,
    unlike ``hash``); restore the previous global state on exit."""
    state = np.random.get_state()
    entropy = [int(seed)] + [zlib.crc32(key.encode("utf-8")) for key in keys]
    np.random.seed(int(np.random.SeedSequence(entropy).generate_state(1)[0]))
    try:
        yield
    finally:
        np.random.set_state(state)


def _check(reps: int, confidence: float) -> None:
    if not isinstance(reps, (int, np.integer)) or reps < 1:
        raise ValueError(f"reps: bootstrap replications must be an integer >= 1, got {reps!r}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence: must lie in (0, 1), e.g. 0.95, got {confidence!r}")


def _score_dict(scores: ScoreMatrix | Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    raw = scores.scores if isinstance(scores, ScoreMatrix) else scores
    out = {}
    for label, array in raw.items():
        array = np.asarray(array, dtype=float)
        if array.ndim != 2 or array.size == 0:
            raise ValueError(f"scores[{label!r}]: need a non-empty [runs, tasks] array, got shape {array.shape}")
        if np.isnan(array).any():
            raise ValueError(f"scores[{label!r}]: contains NaN")
        out[label] = array
    return out


def aggregate_functions(gamma: float = 1.0) -> dict[str, Callable[[np.ndarray], float]]:
    """rliable's aggregate estimators by display name; ``gamma`` is the optimality gap's target score (1 for a
    success rate)."""
    return {
        "IQM": rly_metrics.aggregate_iqm,
        "Mean": rly_metrics.aggregate_mean,
        "Median": rly_metrics.aggregate_median,
        "Optimality Gap": partial(rly_metrics.aggregate_optimality_gap, gamma=gamma),
    }


def aggregate_metrics(
    scores: ScoreMatrix | Mapping[str, np.ndarray],
    metrics: Sequence[str] = AGGREGATE_METRICS,
    reps: int = DEFAULT_REPS,
    seed: int = 0,
    confidence: float = DEFAULT_CONFIDENCE,
    task_bootstrap: bool = False,
    gamma: float = 1.0,
) -> pd.DataFrame:
    """IQM / mean / median / optimality gap over all runs and tasks of each label, with stratified bootstrap CIs.

    scores: ``{label: [runs, tasks]}`` (or a :class:`ScoreMatrix`), e.g. final success rates of 20 seeds on the 50
        Meta-World tasks. One bootstrap per label resamples runs within each task (``task_bootstrap`` also
        resamples tasks) and evaluates all requested metrics on the same resamples, as rliable's examples do.
    Returns columns :data:`AGGREGATE_COLUMNS`: one row per label and metric, ``point`` = the estimate on the data,
    ``lower``/``upper`` = the percentile interval of size ``confidence``.
    """
    _check(reps, confidence)
    functions = aggregate_functions(gamma)
    unknown = [m for m in metrics if m not in functions]
    if unknown:
        raise ValueError(f"metrics: unknown {unknown}; allowed: {list(functions)}")
    selected = [functions[m] for m in metrics]

    def all_metrics(x: np.ndarray) -> np.ndarray:
        return np.array([f(x) for f in selected])

    rows = []
    for label, array in _score_dict(scores).items():
        with seeded_global_numpy(seed, "aggregate", label):
            point, interval = rly.get_interval_estimates(
                {label: array},
                all_metrics,
                reps=reps,
                confidence_interval_size=confidence,
                task_bootstrap=task_bootstrap,
            )
        for i, name in enumerate(metrics):
            rows.append(
                (
                    label,
                    name,
                    float(point[label][i]),
                    float(interval[label][0, i]),
                    float(interval[label][1, i]),
                    array.shape[0],
                    array.shape[1],
                )
            )
    return pd.DataFrame(rows, columns=list(AGGREGATE_COLUMNS))


def iqm_per_step(scores: np.ndarray) -> np.ndarray:
    """rliable's ``aggregate_iqm`` of each step of ``scores[runs, tasks, steps]`` -> ``[steps]``.

    Same computation (scipy's 25% trimmed mean over all runs and tasks of a step), done for all steps in one
    ``trim_mean`` call instead of one per step and bootstrap sample: the curves' bootstrap evaluates it ``reps``
    times per block of steps (``mp3rl bench analysis`` times it). Tested against rliable's on random inputs.
    """
    return scipy.stats.trim_mean(scores.reshape(-1, scores.shape[-1]), proportiontocut=0.25, axis=0)


def _curve_blocks(values: list[np.ndarray]) -> list[tuple[np.ndarray, list[np.ndarray]]]:
    """Group grid steps by which runs have data there.

    values: per task, ``[runs_of_task, steps]`` with NaN where a run has no value (not there yet).
    Returns ``(step_indices, chosen_runs_per_task)`` blocks: at each step every task contributes its available runs
    of the lowest seeds, as many as the task with the fewest available runs has; steps where some task has none
    are left out. Steps with the same choice form one block (one bootstrap call).
    """
    num_steps = values[0].shape[1]
    blocks: dict[tuple, list[int]] = {}
    choices: dict[tuple, list[np.ndarray]] = {}
    for step in range(num_steps):
        available = [np.flatnonzero(~np.isnan(v[:, step])) for v in values]
        count = min(len(a) for a in available)
        if count == 0:
            continue
        chosen = [a[:count] for a in available]
        key = tuple(tuple(c) for c in chosen)
        blocks.setdefault(key, []).append(step)
        choices[key] = chosen
    return [(np.array(steps), choices[key]) for key, steps in blocks.items()]


def sample_efficiency(
    aligned: pd.DataFrame,
    labels: Sequence[str] | None = None,
    reps: int = DEFAULT_REPS,
    seed: int = 0,
    confidence: float = DEFAULT_CONFIDENCE,
) -> pd.DataFrame:
    """IQM vs env steps with stratified bootstrap bands (rliable's sample-efficiency curves).

    aligned: tidy frame on a common grid (:func:`~mp3rl.analysis.alignment.align`), one metric, filtered to the
        tasks to aggregate over (one task for a per-task learning curve, a whole experiment for Figure 5a).
    At each grid step the IQM is over the runs that have a value there (unfinished runs stop contributing where
    their data ends; ``n_runs`` says how many runs per task were used); a step where some task of the label has no
    run yet is left out. Returns columns :data:`CURVE_COLUMNS`, sorted by label and env steps.
    """
    _check(reps, confidence)
    if "metric" in aligned and aligned["metric"].nunique() > 1:
        raise ValueError(f"aligned: holds several metrics {sorted(aligned['metric'].unique())}; select one first")
    present = sorted(aligned["label"].unique())
    labels = present if labels is None else list(labels)
    unknown = [label for label in labels if label not in present]
    if unknown:
        raise ValueError(f"labels: {unknown} have no data; labels present: {present}")
    rows = []
    for label in labels:
        frame = aligned[aligned["label"] == label]
        table = frame.pivot_table(index=["task", "seed"], columns="env_steps", values="value", aggfunc="last")
        grid = table.columns.to_numpy()
        tasks = sorted(table.index.get_level_values("task").unique())
        values = [table.xs(task, level="task").sort_index().to_numpy(float) for task in tasks]
        with seeded_global_numpy(seed, "curve", label):
            for steps, chosen in _curve_blocks(values):
                cube = np.stack([v[c][:, steps] for v, c in zip(values, chosen)], axis=1)
                point, interval = rly.get_interval_estimates(
                    {label: cube}, iqm_per_step, reps=reps, confidence_interval_size=confidence
                )
                for j, step in enumerate(steps):
                    rows.append(
                        (
                            label,
                            int(grid[step]),
                            float(point[label][j]),
                            float(interval[label][0, j]),
                            float(interval[label][1, j]),
                            cube.shape[0],
                            cube.shape[1],
                        )
                    )
    out = pd.DataFrame(rows, columns=list(CURVE_COLUMNS))
    return out.sort_values(["label", "env_steps"], kind="stable").reset_index(drop=True)


def fraction_above(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """rliable's score distribution (``library.score_distributions``: for each tau the fraction of all run-task
    scores above it) in one comparison ``[scores, taus]`` instead of one ``np.mean`` per tau; counts of booleans,
    so identical to rliable's (tested on random inputs)."""
    flat = np.asarray(scores, dtype=float).reshape(-1, 1)
    return (flat > np.asarray(taus, dtype=float)[None, :]).mean(axis=0)


def performance_profiles(
    scores: ScoreMatrix | Mapping[str, np.ndarray],
    taus: np.ndarray | None = None,
    reps: int = DEFAULT_REPS,
    seed: int = 0,
    confidence: float = DEFAULT_CONFIDENCE,
) -> pd.DataFrame:
    """Score distributions (fraction of runs with score > tau) with stratified bootstrap bands, by rliable's
    ``create_performance_profile`` (its statistic vectorised over tau: :func:`fraction_above`).

    taus: thresholds ``[T]``; default 101 points over [0, 1] (success rates).
    Returns columns :data:`PROFILE_COLUMNS`, one row per label and tau.
    """
    _check(reps, confidence)
    taus = np.linspace(0.0, 1.0, 101) if taus is None else np.asarray(taus, dtype=float)
    rows = []
    for label, array in _score_dict(scores).items():
        with seeded_global_numpy(seed, "profile", label):
            profile, interval = rly.create_performance_profile(
                {label: array}, taus, custom_profile_func=fraction_above, reps=reps, confidence_interval_size=confidence
            )
        for i, tau in enumerate(taus):
            rows.append(
                (
                    label,
                    float(tau),
                    float(profile[label][i]),
                    float(interval[label][0, i]),
                    float(interval[label][1, i]),
                )
            )
    return pd.DataFrame(rows, columns=list(PROFILE_COLUMNS))


def improvement_probability(scores_x: np.ndarray, scores_y: np.ndarray) -> float:
    """rliable's ``metrics.probability_of_improvement`` computed without its per-task loop: per task m the
    Mann-Whitney statistic U / (n_x n_y) = P(X_m > Y_m) + P(X_m = Y_m) / 2 over all run pairs, counted by
    broadcasting, averaged over tasks. ``scores_x`` ``[n_x, M]``, ``scores_y`` ``[n_y, M]``. Identical to
    rliable's (scipy's ``mannwhitneyu`` computes U from midranks: the same half-integer count; a test compares
    them on random data with ties). Kept because rliable's statistic runs one scipy test per task and bootstrap
    sample, the report's largest cost on a Meta-World-sized sweep (``mp3rl bench analysis`` times both)."""
    x, y = np.asarray(scores_x, dtype=float), np.asarray(scores_y, dtype=float)
    greater = (x[:, None, :] > y[None, :, :]).sum(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).sum(axis=(0, 1))
    per_task = (greater + 0.5 * ties) / (x.shape[0] * y.shape[0])
    return float(np.mean(per_task))


def probability_of_improvement(
    scores: ScoreMatrix,
    pairs: Sequence[tuple[str, str]],
    reps: int = DEFAULT_REPS,
    seed: int = 0,
    confidence: float = DEFAULT_CONFIDENCE,
) -> pd.DataFrame:
    """P(X > Y) (Mann-Whitney U / (n_x n_y), averaged over the tasks both labels ran) with a stratified bootstrap CI
    resampling the runs of X and Y independently within each task, by rliable.

    pairs: ``[(x, y), ...]`` labels of ``scores``. Returns columns :data:`IMPROVEMENT_COLUMNS`.
    The statistic of each bootstrap sample is :func:`improvement_probability` (rliable's, vectorised).
    """
    _check(reps, confidence)
    rows = []
    for x, y in pairs:
        missing = [label for label in (x, y) if label not in scores.scores]
        if missing:
            raise ValueError(f"pairs: labels {missing} have no scores; labels present: {sorted(scores.scores)}")
        scores_x, scores_y, tasks = common_tasks(scores, x, y)
        key = f"{x} > {y}"
        with seeded_global_numpy(seed, "improvement", x, y):
            point, interval = rly.get_interval_estimates(
                {key: [scores_x, scores_y]},
                improvement_probability,
                reps=reps,
                confidence_interval_size=confidence,
            )
        low, high = np.ravel(interval[key])
        rows.append((x, y, float(point[key]), float(low), float(high), len(tasks)))
    return pd.DataFrame(rows, columns=list(IMPROVEMENT_COLUMNS))
