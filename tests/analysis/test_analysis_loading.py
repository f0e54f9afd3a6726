"""Loading a synthetic MLflow store (tests/analysis/conftest.py), alignment on the env-step grid, final scores."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from analysis_store import (
    ABL_K,
    ABL_N,
    BOX_TASK,
    DEMO2_FINAL,
    DEMO_FAILED,
    DEMO_FAILED_ERROR,
    DEMO_FINAL,
    DEMO_RUNNING,
    DEMO_UNDER_BUDGET,
    METRIC,
    MW_FINAL,
    MW_TASKS,
    TEST_TASKS,
    abl_final,
    demo_expected_final,
)

from mp3rl.analysis import (
    AnalysisInputError,
    ablation_table,
    align,
    env_step_grid,
    final_scores,
    load_runs,
    resolve_tracking_uri,
)


def _run(data, label, task, seed):
    rows = data.runs[
        (data.runs["label"] == label)
        & (data.runs["task"] == task)
        & (data.runs["seed"] == seed)
        & data.runs["excluded"].isna()
    ]
    assert len(rows) == 1
    return rows.iloc[0]


def test_every_run_is_listed_with_status_and_completeness(demo_data, synthetic_store):
    runs = demo_data.runs
    assert len(runs) == 16 + 1 + 1 + 1 + 18 + 12  # demo cells, failed, duplicate, untagged, mw, ablation
    running = _run(demo_data, *DEMO_RUNNING)
    assert running["status"] == "RUNNING" and not running["complete"] and running["reached_env_steps"] == 500
    under = _run(demo_data, *DEMO_UNDER_BUDGET)
    assert under["status"] == "FINISHED" and not under["complete"] and under["reached_env_steps"] == 875
    failed = _run(demo_data, *DEMO_FAILED)
    assert failed["failed"] and failed["error"] == DEMO_FAILED_ERROR and failed["reached_env_steps"] == 375
    done = _run(demo_data, "ppo", TEST_TASKS[0], 0)
    assert done["complete"] and done["budget_env_steps"] == 1000 and done["experiment"] == "test"
    by_id = runs.set_index("run_id")
    assert by_id.loc[synthetic_store.duplicate_run_id, "excluded"].startswith("duplicate of run")
    assert "missing tags" in by_id.loc[synthetic_store.untagged_run_id, "excluded"]
    assert demo_data.partial
    abl = runs[runs["sweep"] == "abl"]
    assert set(abl["grid.replan_every"]) == set(ABL_K) and set(abl["grid.num_basis"]) == set(ABL_N)
    assert demo_data.grid_keys == ("num_basis", "replan_every")


def test_history_is_tidy_and_a_step_logged_twice_keeps_the_later_value(demo_data):
    history = demo_data.history
    assert list(history.columns) == [
        "sweep",
        "run_id",
        "algorithm",
        "label",
        "task",
        "experiment",
        "seed",
        "status",
        "env_steps",
        "metric",
        "value",
    ]
    assert set(history["metric"]) == {METRIC}
    cell = history[(history["label"] == "mp3-bb") & (history["task"] == MW_TASKS[2]) & (history["seed"] == 0)]
    assert list(cell["env_steps"]) == [500, 1000, 1500, 2000]
    assert cell["value"].iloc[-1] == pytest.approx(MW_FINAL[("mp3-bb", MW_TASKS[2])][0])
    ppo = history[(history["label"] == "ppo") & (history["task"] == TEST_TASKS[1]) & (history["seed"] == 1)]
    np.testing.assert_allclose(ppo["value"], 0.1 * np.arange(125, 1001, 125) / 1000)


def test_alignment_takes_the_latest_evaluation_at_or_before_each_grid_step(demo_data):
    test_runs = demo_data.runs[(demo_data.runs["experiment"] == "test") & demo_data.runs["excluded"].isna()]
    grid = env_step_grid(test_runs, 8)
    np.testing.assert_array_equal(grid, [125, 250, 375, 500, 625, 750, 875, 1000])
    aligned = align(demo_data, num_points=8)
    cell = aligned[(aligned["label"] == "mp3-bb") & (aligned["task"] == TEST_TASKS[0]) & (aligned["seed"] == 1)]
    # mp3-bb evaluates every 100 steps: as of 125 the latest is step 100, as of 250 step 200, ...
    np.testing.assert_allclose(cell["value"], 0.8 * np.array([100, 200, 300, 500, 600, 700, 800, 1000]) / 1000)
    running = aligned[
        (aligned["label"] == DEMO_RUNNING[0])
        & (aligned["task"] == DEMO_RUNNING[1])
        & (aligned["seed"] == DEMO_RUNNING[2])
    ]
    assert list(running["env_steps"]) == [125, 250, 375, 500], "an unfinished run is not extrapolated"
    assert set(aligned[aligned["experiment"] == "metaworld"]["env_steps"]) == set(
        np.round(np.linspace(250, 2000, 8)).astype(int)
    ) - {250}  # mw's first evaluation is at 500


def test_final_scores_use_the_budget_and_latest_values_and_skip_failed_runs(demo_data):
    final = final_scores(demo_data, METRIC)
    for label, task in DEMO_FINAL:
        cell = final[(final["label"] == label) & (final["task"] == task)].sort_values("seed")
        np.testing.assert_allclose(cell["value"], demo_expected_final(label, task), atol=1e-12)
    assert not final["run_id"].isin(demo_data.runs.loc[demo_data.runs["failed"], "run_id"]).any()
    with_failed = final_scores(demo_data, METRIC, include_failed=True)
    assert len(with_failed) == len(final) + 1
    running = final[
        (final["label"] == DEMO_RUNNING[0]) & (final["task"] == DEMO_RUNNING[1]) & (final["seed"] == DEMO_RUNNING[2])
    ].iloc[0]
    assert not running["complete"] and running["env_steps"] == 500
    with pytest.raises(ValueError, match="loaded metrics"):
        final_scores(demo_data, "eval/return")


def test_ablation_table_median_and_std_over_seeds(demo_data):
    table = ablation_table(final_scores(demo_data, METRIC)).set_index(["replan_every", "num_basis"])
    assert len(table) == len(ABL_K) * len(ABL_N)
    for k in ABL_K:
        for n in ABL_N:
            values = [abl_final(k, n, seed) for seed in range(3)]
            assert table.loc[(k, n), "median"] == pytest.approx(np.median(values))
            assert table.loc[(k, n), "std"] == pytest.approx(np.std(values, ddof=1))
            assert table.loc[(k, n), "task"] == BOX_TASK and table.loc[(k, n), "n_runs"] == 3


def test_a_sql_stores_bulk_reads_equal_the_mlflow_clients(demo_data, synthetic_store, monkeypatch):
    """The SQL tables are read in bulk for speed; the MLflow client's answers on the same store are the reference."""
    from mp3rl.analysis import loading

    if not loading._is_sql_store(synthetic_store.uri):
        pytest.skip("a tracking server is read through the client only")
    monkeypatch.setattr(loading, "SQL_SCHEMES", ())  # every read through the client
    through_client = load_runs(["demo", "mw", "abl"], METRIC, tracking_uri=synthetic_store.uri)
    pd.testing.assert_frame_equal(through_client.runs, demo_data.runs)
    pd.testing.assert_frame_equal(through_client.history, demo_data.history)
    assert len(demo_data.history) > 0


def test_unknown_sweep_and_missing_store_are_refused(synthetic_store, tmp_path):
    with pytest.raises(AnalysisInputError, match=r"sweep 'nope'.*experiments in the store: .*'demo'"):
        load_runs(["demo", "nope"], METRIC, tracking_uri=synthetic_store.uri)
    missing = f"sqlite:///{tmp_path}/absent.db"
    with pytest.raises(AnalysisInputError, match="no MLflow SQLite store"):
        resolve_tracking_uri(missing)
    assert not (tmp_path / "absent.db").exists()


def test_a_relative_sqlite_uri_reads_the_store_of_the_current_directory(tmp_path, monkeypatch):
    """MLflow keeps one store per URI string in a process: the default ``sqlite:///mlflow.db`` must not go on reading
    the file of the first directory it was opened in (seen in make test-full: a report read another test's store)."""
    from mlflow.tracking import MlflowClient

    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    for name in ("first", "second"):
        folder = tmp_path / name
        folder.mkdir()
        MlflowClient(f"sqlite:///{folder / 'mlflow.db'}").create_experiment(name)
        monkeypatch.chdir(folder)
        assert resolve_tracking_uri(None) == f"sqlite:///{(folder / 'mlflow.db').resolve()}"
        with pytest.raises(AnalysisInputError, match="experiments in the store") as refused:
            load_runs("absent", METRIC)
        other = "second" if name == "first" else "first"
        assert f"'{name}'" in str(refused.value) and f"'{other}'" not in str(refused.value)


def test_default_tracking_uri_comes_from_the_environment(monkeypatch, synthetic_store):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", synthetic_store.uri)
    assert resolve_tracking_uri(None) == synthetic_store.uri
    data = load_runs("mw", METRIC)
    assert len(data.runs) == 18 and not data.partial
    pd.testing.assert_series_equal(data.runs["complete"], pd.Series(True, index=data.runs.index), check_names=False)


def test_a_label_on_the_same_task_in_two_sweeps_is_shown_per_sweep(synthetic_store):
    data = load_runs(["demo", "demo2", "mw"], METRIC, tracking_uri=synthetic_store.uri)
    usable = data.runs[data.runs["excluded"].isna()]
    # demo2's run carries the legacy mp3rl.task_group tag only: it still lands in experiment "test" beside demo's
    assert usable.loc[usable["sweep"] == "demo2", "experiment"].tolist() == ["test"]
    assert set(usable.loc[usable["experiment"] == "test", "label"]) == {"mp3-bb", "ppo [demo]", "ppo [demo2]"}
    assert set(usable.loc[usable["experiment"] == "metaworld", "label"]) == {"mp3-bb", "ppo"}, (
        "no collision in metaworld: plain labels there"
    )
    final = final_scores(data, METRIC)
    rerun = final[final["label"] == "ppo [demo2]"]
    assert len(rerun) == 1 and rerun.iloc[0]["value"] == pytest.approx(DEMO2_FINAL)
    assert len(final[final["label"] == "ppo [demo]"]) == 8  # 2 tasks x seeds 0-3 (seed 4 failed)


def test_the_experiment_tag_falls_back_to_its_legacy_name():
    """Runs made before the rename carry ``mp3rl.task_group``: it is read when ``mp3rl.experiment`` is absent and
    never wins over it; a run with neither is excluded naming the new tag."""
    from mlflow.entities import Metric, Run, RunData, RunInfo, RunTag

    from mp3rl.analysis.loading import _run_row

    def row(tags):
        tags = {"mp3rl.algorithm": "ppo", "mp3rl.task": TEST_TASKS[0], "mp3rl.seed": "0", **tags}
        info = RunInfo("r0", "0", "user", "FINISHED", 0, 1, "active", run_name="ppo/seed0")
        data = RunData(metrics=[Metric(METRIC, 0.5, 0, 10)], tags=[RunTag(k, v) for k, v in tags.items()])
        return _run_row("sweep", Run(info, data))

    new = row({"mp3rl.experiment": "reacher5d"})
    assert new["experiment"] == "reacher5d" and new["excluded"] is None
    legacy = row({"mp3rl.task_group": "reacher5d"})
    assert legacy["experiment"] == "reacher5d" and legacy["excluded"] is None
    assert row({"mp3rl.experiment": "metaworld", "mp3rl.task_group": "reacher5d"})["experiment"] == "metaworld"
    neither = row({})
    assert neither["experiment"] is None and neither["excluded"] == "missing tags: mp3rl.experiment"
