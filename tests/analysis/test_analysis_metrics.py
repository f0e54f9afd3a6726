"""rliable metrics as the analysis computes them, checked against independent computations."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from rliable import metrics as rly_metrics
from scipy import integrate, optimize, stats

from mp3rl.analysis import (
    ScoreMatrix,
    aggregate_metrics,
    iqm_per_step,
    performance_profiles,
    probability_of_improvement,
    sample_efficiency,
    score_matrix,
    seeded_global_numpy,
)


def _known_scores():
    rng = np.random.default_rng(7)
    return {"a": rng.uniform(size=(10, 5)), "b": rng.beta(2, 5, size=(8, 5))}


def test_point_estimates_equal_independent_computations():
    scores = _known_scores()
    table = aggregate_metrics(scores, reps=50, seed=0).set_index(["label", "metric"])
    for label, x in scores.items():
        assert table.loc[(label, "IQM"), "point"] == pytest.approx(stats.trim_mean(x.ravel(), 0.25), abs=1e-12)
        assert table.loc[(label, "Mean"), "point"] == pytest.approx(x.mean(), abs=1e-12)
        assert table.loc[(label, "Median"), "point"] == pytest.approx(np.median(x.mean(axis=0)), abs=1e-12)
        assert table.loc[(label, "Optimality Gap"), "point"] == pytest.approx(1 - np.minimum(x, 1).mean(), abs=1e-12)
        assert table.loc[(label, "IQM"), "n_runs"] == x.shape[0] and table.loc[(label, "IQM"), "n_tasks"] == 5
    # IQM on a hand-made example: 8 values, the middle 4 are 3, 4, 5, 6.
    hand = np.array([[1.0, 100.0], [3.0, 4.0], [5.0, 6.0], [-50.0, 8.0]])
    point = aggregate_metrics({"h": hand}, metrics=("IQM",), reps=10).loc[0, "point"]
    assert point == pytest.approx(4.5)


def test_intervals_bracket_the_estimate_and_shrink_with_lower_confidence():
    scores = _known_scores()
    wide = aggregate_metrics(scores, reps=400, seed=1, confidence=0.95)
    narrow = aggregate_metrics(scores, reps=400, seed=1, confidence=0.5)
    assert (wide["lower"] <= wide["point"] + 1e-12).all() and (wide["point"] <= wide["upper"] + 1e-12).all()
    assert ((wide["upper"] - wide["lower"]) > (narrow["upper"] - narrow["lower"])).all()


def test_same_seed_same_interval_other_seed_other_interval_and_state_restored():
    scores = _known_scores()
    np.random.seed(12345)
    before = np.random.get_state()[1].copy()
    first = aggregate_metrics(scores, reps=300, seed=3)
    assert np.array_equal(np.random.get_state()[1], before), "caller's numpy global state must be restored"
    np.random.seed(999)  # a different global state must not matter: the bootstrap is seeded from `seed`
    again = aggregate_metrics(scores, reps=300, seed=3)
    other = aggregate_metrics(scores, reps=300, seed=4)
    pd.testing.assert_frame_equal(first, again)
    assert not np.allclose(first[["lower", "upper"]], other[["lower", "upper"]])
    # One label's interval does not depend on which other labels are in the call.
    alone = aggregate_metrics({"b": scores["b"]}, reps=300, seed=3)
    pd.testing.assert_frame_equal(alone.reset_index(drop=True), first[first["label"] == "b"].reset_index(drop=True))


def _mixture_iqm(shift: float) -> float:
    """True IQM of the equal mixture of Exp(1) and shift + Exp(1) (the population the stratified bootstrap
    targets when each of 2 tasks has its own distribution): mean between the 25% and 75% quantiles."""
    cdf = lambda x: 0.5 * stats.expon.cdf(x) + 0.5 * stats.expon.cdf(x - shift)
    pdf = lambda x: 0.5 * stats.expon.pdf(x) + 0.5 * stats.expon.pdf(x - shift)
    q25 = optimize.brentq(lambda x: cdf(x) - 0.25, 0.0, 50.0)
    q75 = optimize.brentq(lambda x: cdf(x) - 0.75, 0.0, 50.0)
    return integrate.quad(lambda x: x * pdf(x), q25, q75, points=[shift])[0] / 0.5


def test_iqm_interval_covers_the_true_iqm_at_about_the_nominal_rate():
    """200 data sets of 20 runs x 2 tasks (task 0 ~ Exp(1), task 1 ~ 0.5 + Exp(1)), a 95% interval from 100
    bootstrap replications each. The binomial s.e. of the coverage over 200 draws is 0.015; the bounds allow
    ~4 s.e. below (plus the percentile bootstrap's small-sample undercoverage: 0.94 measured over 1000 draws with
    200 replications). An interval of the wrong size (80%) or of the wrong statistic (the mean, 1.25 here) fails.
    Seeds are fixed, so the test is deterministic (0.93 with these seeds)."""
    shift = 0.5
    true_iqm = _mixture_iqm(shift)
    assert true_iqm == pytest.approx(1.0193, abs=1e-3)
    assert stats.trim_mean(
        np.concatenate(
            [
                np.random.default_rng(0).exponential(size=400_000),
                shift + np.random.default_rng(1).exponential(size=400_000),
            ]
        ),
        0.25,
    ) == pytest.approx(true_iqm, abs=5e-3)
    rng = np.random.default_rng(2024)
    draws, hits = 200, 0
    for i in range(draws):
        x = np.stack([rng.exponential(size=20), shift + rng.exponential(size=20)], axis=1)
        row = aggregate_metrics({"x": x}, metrics=("IQM",), reps=100, seed=i, confidence=0.95).iloc[0]
        hits += row["lower"] <= true_iqm <= row["upper"]
    assert 0.88 <= hits / draws <= 0.99, f"coverage {hits / draws:.3f} at nominal 0.95"


def _independent_poi(x: np.ndarray, y: np.ndarray) -> float:
    per_task = []
    for j in range(x.shape[1]):
        greater = (x[:, j][:, None] > y[:, j][None, :]).sum()
        ties = (x[:, j][:, None] == y[:, j][None, :]).sum()
        per_task.append((greater + 0.5 * ties) / (x.shape[0] * y.shape[0]))
    return float(np.mean(per_task))


def test_probability_of_improvement_matches_pair_counting_on_shared_tasks():
    rng = np.random.default_rng(3)
    x = np.round(rng.uniform(size=(6, 3)), 1)  # rounding makes ties
    y = np.round(rng.uniform(size=(5, 4)), 1)
    matrix = ScoreMatrix(
        scores={"x": x, "y": y},
        tasks={"x": ("t0", "t1", "t2"), "y": ("t3", "t2", "t0", "t1")},
        seeds={"x": np.zeros_like(x, int), "y": np.zeros_like(y, int)},
    )
    table = probability_of_improvement(matrix, [("x", "y"), ("y", "x")], reps=100, seed=0)
    expected = _independent_poi(x, y[:, [2, 3, 1]])  # y's columns of t0, t1, t2
    assert table.loc[0, "point"] == pytest.approx(expected, abs=1e-12)
    assert table.loc[1, "point"] == pytest.approx(1 - expected, abs=1e-12)
    assert table.loc[0, "n_tasks"] == 3
    assert table.loc[0, "lower"] <= table.loc[0, "point"] <= table.loc[0, "upper"]
    with pytest.raises(ValueError, match="labels present"):
        probability_of_improvement(matrix, [("x", "nope")], reps=10)


def test_vectorised_improvement_probability_is_rliables_and_so_is_its_interval():
    from rliable import library as rly
    from rliable import metrics as rly_metrics

    from mp3rl.analysis.metrics import improvement_probability, seeded_global_numpy

    rng = np.random.default_rng(11)
    for _ in range(200):
        n_x, n_y, tasks = rng.integers(1, 8), rng.integers(1, 8), rng.integers(1, 6)
        x = np.round(rng.uniform(size=(n_x, tasks)), 1)  # rounding makes ties
        y = np.round(rng.uniform(size=(n_y, tasks)), 1)
        if rng.uniform() < 0.1 and n_x == n_y:
            y = x.copy()  # rliable's special case: identical columns
        assert improvement_probability(x, y) == rly_metrics.probability_of_improvement(x, y)

    # the report's interval: rliable's own statistic, bootstrapped with the same seed, gives the same numbers
    x, y = np.round(rng.uniform(size=(6, 3)), 1), np.round(rng.uniform(size=(5, 3)), 1)
    matrix = ScoreMatrix(
        scores={"x": x, "y": y},
        tasks={"x": ("t0", "t1", "t2"), "y": ("t0", "t1", "t2")},
        seeds={"x": np.zeros_like(x, int), "y": np.zeros_like(y, int)},
    )
    ours = probability_of_improvement(matrix, [("x", "y")], reps=200, seed=4).iloc[0]
    with seeded_global_numpy(4, "improvement", "x", "y"):
        point, interval = rly.get_interval_estimates(
            {"k": [x, y]}, rly_metrics.probability_of_improvement, reps=200, confidence_interval_size=0.95
        )
    assert (ours["point"], ours["lower"], ours["upper"]) == (point["k"], *np.ravel(interval["k"]))


def test_vectorised_profile_is_rliables_score_distribution_and_so_are_its_bands():
    from rliable import library as rly

    from mp3rl.analysis.metrics import fraction_above, seeded_global_numpy

    rng = np.random.default_rng(5)
    taus = np.linspace(0.0, 1.0, 101)
    for _ in range(50):
        scores = np.round(rng.uniform(size=(rng.integers(1, 9), rng.integers(1, 6))), 2)  # ties with the taus
        np.testing.assert_array_equal(fraction_above(scores, taus), rly.score_distributions(scores, taus))
    scores = np.round(rng.uniform(size=(7, 4)), 2)
    ours = performance_profiles({"a": scores}, taus, reps=100, seed=2)
    with seeded_global_numpy(2, "profile", "a"):
        profile, interval = rly.create_performance_profile({"a": scores}, taus, reps=100)
    np.testing.assert_array_equal(ours["fraction"], profile["a"])
    np.testing.assert_array_equal(ours["lower"], interval["a"][0])
    np.testing.assert_array_equal(ours["upper"], interval["a"][1])


def test_performance_profile_is_the_fraction_of_runs_above_tau():
    scores = _known_scores()
    taus = np.array([0.0, 0.1, 0.25, 0.5, 0.9, 1.0])
    table = performance_profiles(scores, taus, reps=100, seed=0)
    for label, x in scores.items():
        rows = table[table["label"] == label]
        np.testing.assert_allclose(rows["fraction"], [(x > t).mean() for t in taus], atol=1e-12)
        assert (rows["lower"] <= rows["fraction"] + 1e-12).all() and (rows["fraction"] <= rows["upper"] + 1e-12).all()


def test_iqm_per_step_is_rliables_iqm_of_each_step():
    rng = np.random.default_rng(0)
    for _ in range(100):
        runs, tasks, steps = rng.integers(1, 10), rng.integers(1, 7), rng.integers(1, 12)
        cube = rng.normal(size=(runs, tasks, steps))
        if rng.uniform() < 0.5:
            cube = np.round(cube, 1)  # ties at the trimming boundary
        np.testing.assert_allclose(
            iqm_per_step(cube), [rly_metrics.aggregate_iqm(cube[..., s]) for s in range(steps)], rtol=0, atol=1e-12
        )


def test_sample_efficiency_intervals_are_rliables_with_its_own_statistic():
    """The vectorised statistic inside the bootstrap gives rliable's per-step intervals exactly (same resamples)."""
    from rliable import library as rly

    rng = np.random.default_rng(9)
    cube = np.round(rng.uniform(size=(5, 3, 4)), 2)
    rows = [
        ("A", f"t{m}", seed, int(step), float(cube[seed, m, j]))
        for seed in range(5)
        for m in range(3)
        for j, step in enumerate((100, 200, 300, 400))
    ]
    aligned = pd.DataFrame(rows, columns=["label", "task", "seed", "env_steps", "value"])
    ours = sample_efficiency(aligned, reps=150, seed=3)

    def per_step(x: np.ndarray) -> np.ndarray:
        return np.array([rly_metrics.aggregate_iqm(x[..., s]) for s in range(x.shape[-1])])

    with seeded_global_numpy(3, "curve", "A"):
        point, interval = rly.get_interval_estimates({"A": cube}, per_step, reps=150, confidence_interval_size=0.95)
    np.testing.assert_allclose(ours["iqm"], point["A"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ours["lower"], interval["A"][0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ours["upper"], interval["A"][1], rtol=0, atol=1e-12)


def test_sample_efficiency_uses_the_runs_present_at_each_step():
    """Task A: 3 runs to step 300; task B: run 0 and 1 to 300, run 2 only to 200. At 100 and 200 every task gives
    3 runs; at 300 both tasks give their 2 lowest-seed runs with data."""
    rows = []
    values = {
        ("A", 0): [1, 2, 3],
        ("A", 1): [2, 4, 6],
        ("A", 2): [3, 6, 9],
        ("B", 0): [5, 5, 5],
        ("B", 1): [7, 8, 9],
        ("B", 2): [0, 1, None],
    }
    for (task, seed), series in values.items():
        for step, value in zip((100, 200, 300), series):
            if value is not None:
                rows.append(
                    {"label": "m", "task": task, "seed": seed, "env_steps": step, "metric": "r", "value": float(value)}
                )
    curve = sample_efficiency(pd.DataFrame(rows), reps=100, seed=0).set_index("env_steps")
    assert curve.loc[100, "iqm"] == pytest.approx(stats.trim_mean([1, 2, 3, 5, 7, 0], 0.25))
    assert curve.loc[200, "iqm"] == pytest.approx(stats.trim_mean([2, 4, 6, 5, 8, 1], 0.25))
    assert curve.loc[300, "iqm"] == pytest.approx(stats.trim_mean([3, 6, 5, 9], 0.25))
    assert list(curve["n_runs"]) == [3, 3, 2] and list(curve["n_tasks"]) == [2, 2, 2]
    assert (curve["lower"] <= curve["iqm"] + 1e-12).all() and (curve["iqm"] <= curve["upper"] + 1e-12).all()
    again = sample_efficiency(pd.DataFrame(rows), reps=100, seed=0).set_index("env_steps")
    pd.testing.assert_frame_equal(curve, again)


def test_score_matrix_layout_and_dropped_extra_seeds():
    final = pd.DataFrame(
        {
            "label": ["a"] * 5 + ["b"] * 2,
            "task": ["t1", "t1", "t1", "t2", "t2", "t1", "t2"],
            "seed": [2, 0, 1, 5, 3, 0, 0],
            "value": [0.2, 0.0, 0.1, 0.5, 0.3, 1.0, 2.0],
            "metric": "m",
        }
    )
    matrix = score_matrix(final)
    np.testing.assert_array_equal(matrix.scores["a"], [[0.0, 0.3], [0.1, 0.5]])
    np.testing.assert_array_equal(matrix.seeds["a"], [[0, 3], [1, 5]])
    assert matrix.tasks["a"] == ("t1", "t2") and matrix.scores["b"].shape == (1, 2)
    assert list(matrix.dropped["seed"]) == [2]
    with pytest.raises(ValueError, match="labels present"):
        score_matrix(final, labels=["zzz"])


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="reps"):
        aggregate_metrics(_known_scores(), reps=0)
    with pytest.raises(ValueError, match="confidence"):
        aggregate_metrics(_known_scores(), confidence=95)
    with pytest.raises(ValueError, match="metrics: unknown"):
        aggregate_metrics(_known_scores(), metrics=("IQM", "Mode"))
    with pytest.raises(ValueError, match="NaN"):
        aggregate_metrics({"a": np.array([[np.nan, 1.0]])})


def test_seeded_global_numpy_is_reproducible_and_key_dependent():
    with seeded_global_numpy(1, "a"):
        first = np.random.rand(3)
    with seeded_global_numpy(1, "a"):
        again = np.random.rand(3)
    with seeded_global_numpy(1, "b"):
        other = np.random.rand(3)
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other)


def test_task_bootstrap_widens_the_interval_when_tasks_differ():
    """Resampling tasks too (rliable's task_bootstrap) adds the spread between tasks to the interval: with tasks of
    very different levels and little run noise, the interval is far wider than the runs-only one."""
    rng = np.random.default_rng(5)
    scores = np.linspace(0.0, 1.0, 10)[None, :] + 0.01 * rng.normal(size=(10, 10))
    runs_only = aggregate_metrics({"a": scores}, metrics=("Mean",), reps=300, seed=0).iloc[0]
    with_tasks = aggregate_metrics({"a": scores}, metrics=("Mean",), reps=300, seed=0, task_bootstrap=True).iloc[0]
    assert runs_only["point"] == pytest.approx(with_tasks["point"])
    assert (with_tasks["upper"] - with_tasks["lower"]) > 10 * (runs_only["upper"] - runs_only["lower"])
