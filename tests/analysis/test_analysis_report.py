"""End to end: ``mp3rl report`` (analysis.report_cli.main) on the synthetic MLflow store; tables hold the expected
numbers, the HTML references every figure and each is a valid image; failed/incomplete runs are listed."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import pytest
from analysis_store import (
    ABL_K,
    ABL_N,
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
from matplotlib.lines import Line2D
from scipy import stats

from mp3rl.analysis import compute_tables, load_runs
from mp3rl.analysis.report_cli import main

REPS = "150"


@pytest.fixture(scope="module")
def report_dir(synthetic_store, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "demo"
    code = main(
        [
            "demo",
            "mw",
            "abl",
            "--metric",
            METRIC,
            "--out",
            str(out),
            "--tracking-uri",
            synthetic_store.uri,
            "--reps",
            REPS,
            "--poi-reps",
            "100",
            "--seed",
            "3",
        ]
    )
    assert code == 0
    return out


def _demo_matrix(label):
    return np.stack([demo_expected_final(label, task) for task in TEST_TASKS], axis=1)


def test_final_metric_tables_hold_the_expected_values(report_dir):
    table = pd.read_csv(report_dir / "final_metrics.csv").set_index(["experiment", "label", "metric"])
    for label in ("mp3-bb", "ppo"):
        x = _demo_matrix(label)  # [4 seeds, 2 tasks]; the running and under-budget runs at their latest value
        assert table.loc[("test", label, "IQM"), "point"] == pytest.approx(stats.trim_mean(x.ravel(), 0.25))
        assert table.loc[("test", label, "Mean"), "point"] == pytest.approx(x.mean())
        assert table.loc[("test", label, "Median"), "point"] == pytest.approx(np.median(x.mean(axis=0)))
        assert table.loc[("test", label, "Optimality Gap"), "point"] == pytest.approx(1 - x.mean())
        assert table.loc[("test", label, "IQM"), "n_runs"] == 4 and table.loc[("test", label, "IQM"), "n_tasks"] == 2
        mw = np.array([MW_FINAL[(label, task)] for task in MW_TASKS]).T
        assert table.loc[("metaworld", label, "IQM"), "point"] == pytest.approx(stats.trim_mean(mw.ravel(), 0.25))
    assert (table["lower"] <= table["point"] + 1e-12).all() and (table["point"] <= table["upper"] + 1e-12).all()
    assert "box_pushing" not in table.index.get_level_values("experiment"), "the k x N grid is not a curve experiment"
    per_task = pd.read_csv(report_dir / "final_per_task.csv").set_index(["task", "label"])
    for label, task in DEMO_FINAL:
        values = demo_expected_final(label, task)
        assert per_task.loc[(task, label), "mean"] == pytest.approx(values.mean())
        assert per_task.loc[(task, label), "iqm"] == pytest.approx(stats.trim_mean(values, 0.25))
        assert per_task.loc[(task, label), "n_runs"] == 4


def test_curves_profiles_improvement_and_ablation_tables(report_dir):
    curves = pd.read_csv(report_dir / "curves.csv")
    cell = curves[(curves["task"] == TEST_TASKS[0]) & (curves["label"] == "ppo")].set_index("env_steps")
    finals = np.array(DEMO_FINAL[("ppo", TEST_TASKS[0])])
    # Grid of experiment "test": 20, 40, ..., 1000; ppo evaluates every 125, so as of step 240 its value is at 125.
    assert cell.loc[240, "iqm"] == pytest.approx(stats.trim_mean(finals * 0.125, 0.25))
    assert cell.loc[1000, "iqm"] == pytest.approx(stats.trim_mean(finals, 0.25))
    assert 120 not in cell.index, "no ppo evaluation before step 125"
    aggregate = curves[
        (curves["experiment"] == "metaworld") & (curves["task"] == "(all tasks)") & (curves["label"] == "mp3-bb")
    ].set_index("env_steps")
    mw = np.array([MW_FINAL[("mp3-bb", task)] for task in MW_TASKS]).T
    assert aggregate.loc[2000, "iqm"] == pytest.approx(stats.trim_mean(mw.ravel(), 0.25))
    assert aggregate.loc[1000, "iqm"] == pytest.approx(stats.trim_mean(mw.ravel() * 0.5, 0.25))
    assert aggregate.loc[2000, "n_tasks"] == 3

    profiles = pd.read_csv(report_dir / "profiles.csv")
    row = profiles[
        (profiles["experiment"] == "metaworld") & (profiles["label"] == "ppo") & np.isclose(profiles["tau"], 0.5)
    ].iloc[0]
    ppo = np.array([MW_FINAL[("ppo", task)] for task in MW_TASKS])
    assert row["fraction"] == pytest.approx((ppo > 0.5).mean())
    assert row["lower"] <= row["fraction"] <= row["upper"]

    improvement = pd.read_csv(report_dir / "probability_of_improvement.csv").set_index(["experiment", "x", "y"])
    x, y = _demo_matrix("mp3-bb"), _demo_matrix("ppo")
    expected = np.mean(
        [
            ((x[:, j][:, None] > y[:, j][None, :]).mean() + 0.5 * (x[:, j][:, None] == y[:, j][None, :]).mean())
            for j in range(2)
        ]
    )
    assert improvement.loc[("test", "mp3-bb", "ppo"), "point"] == pytest.approx(expected)

    ablation = pd.read_csv(report_dir / "ablation.csv").set_index(["replan_every", "num_basis"])
    for k in ABL_K:
        for n in ABL_N:
            values = [abl_final(k, n, seed) for seed in range(3)]
            assert ablation.loc[(k, n), "median"] == pytest.approx(np.median(values))
            assert ablation.loc[(k, n), "std"] == pytest.approx(np.std(values, ddof=1))


def test_html_references_every_figure_and_each_is_a_valid_image(report_dir):
    page = (report_dir / "index.html").read_text()
    images = re.findall(r'src="([^"]+)"', page)
    svgs = re.findall(r'href="([^"]+\.svg)"', page)
    expected_stems = {
        "learning_curves_test",
        "aggregate_test",
        "profile_test",
        "learning_curves_metaworld",
        "aggregate_metaworld",
        "profile_metaworld",
        "ablation",
    }
    assert {name[:-4] for name in images} == expected_stems
    assert {name[:-4] for name in svgs} == expected_stems
    on_disk = {p.name for p in report_dir.iterdir() if p.suffix in (".png", ".svg")}
    assert on_disk == set(images) | set(svgs), "every figure file is referenced and every reference exists"
    for name in images:
        data = (report_dir / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
        width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        assert width > 300 and height > 300
    for name in svgs:
        root = ET.parse(report_dir / name).getroot()
        assert root.tag.endswith("svg") and len(list(root.iter())) > 50
    for name in (
        "runs",
        "final_metrics",
        "final_per_task",
        "curves",
        "profiles",
        "probability_of_improvement",
        "ablation",
    ):
        assert f'href="{name}.csv"' in page and (report_dir / f"{name}.csv").stat().st_size > 0


def test_failed_incomplete_and_excluded_runs_are_listed(report_dir, synthetic_store):
    page = (report_dir / "index.html").read_text()
    assert "PARTIAL" in page
    failed_section = page[page.index("Failed runs (1)") : page.index("Incomplete runs")]
    assert synthetic_store.run_names[("demo",) + DEMO_FAILED] in failed_section
    assert DEMO_FAILED_ERROR in failed_section
    incomplete = page[page.index("Incomplete runs: running or under budget (2)") : page.index("Runs without a ")]
    for key in (DEMO_RUNNING, DEMO_UNDER_BUDGET):
        assert synthetic_store.run_names[("demo",) + key] in incomplete
    excluded = page[page.index("Excluded runs (2)") :]
    assert synthetic_store.duplicate_run_id in excluded and synthetic_store.untagged_run_id in excluded
    runs = pd.read_csv(report_dir / "runs.csv").set_index("run_id")
    assert len(runs) == 49 and runs["failed"].sum() == 2  # the listed failure and the superseded duplicate


def test_same_seed_gives_the_same_tables(synthetic_store):
    data = load_runs("demo", METRIC, tracking_uri=synthetic_store.uri)
    first = compute_tables(data, METRIC, reps=40, seed=5, grid_points=10, poi_reps=40)
    again = compute_tables(data, METRIC, reps=40, seed=5, grid_points=10, poi_reps=40)
    for name in ("final_metrics", "curves", "profiles", "improvement"):
        pd.testing.assert_frame_equal(getattr(first, name), getattr(again, name))


def test_tables_only_writes_the_full_reports_csv_files_byte_for_byte_and_nothing_else(
    report_dir, synthetic_store, tmp_path
):
    """``--tables-only`` (what ``mp3rl results --check`` compares): the same CSV files as the full report of the
    same flags, identical bytes, and no figure or page."""
    out = tmp_path / "tables"
    args = ["demo", "mw", "abl", "--metric", METRIC, "--tracking-uri", synthetic_store.uri, "--reps", REPS]
    assert main([*args, "--poi-reps", "100", "--seed", "3", "--out", str(out), "--tables-only"]) == 0
    written = sorted(p.name for p in out.iterdir())
    assert written == sorted(p.name for p in report_dir.glob("*.csv"))
    assert "ablation.csv" in written and "final_metrics.csv" in written
    for name in written:
        assert (out / name).read_bytes() == (report_dir / name).read_bytes(), name


def test_an_experiment_of_many_tasks_gets_the_aggregate_only_and_compare_picks_the_pairs(synthetic_store):
    data = load_runs("mw", METRIC, tracking_uri=synthetic_store.uri)
    tables = compute_tables(
        data, METRIC, reps=20, grid_points=4, max_task_panels=2, compare=[("ppo", "mp3-bb")], poi_reps=20
    )
    assert set(tables.curves["task"]) == {"(all tasks)"}, "3 tasks > 2 panels: aggregate curve only (Figure 5)"
    assert list(zip(tables.improvement["x"], tables.improvement["y"])) == [("ppo", "mp3-bb")]
    x = np.array([MW_FINAL[("ppo", task)] for task in MW_TASKS]).T
    y = np.array([MW_FINAL[("mp3-bb", task)] for task in MW_TASKS]).T
    expected = np.mean(
        [
            ((x[:, j][:, None] > y[:, j][None, :]).mean() + 0.5 * (x[:, j][:, None] == y[:, j][None, :]).mean())
            for j in range(3)
        ]
    )
    assert tables.improvement.loc[0, "point"] == pytest.approx(expected)


def test_a_sweep_without_any_evaluation_yet_gives_a_partial_report(synthetic_store, tmp_path):
    out = tmp_path / "fresh"
    assert main(["fresh", "--out", str(out), "--tracking-uri", synthetic_store.uri, "--reps", "10"]) == 0
    page = (out / "index.html").read_text()
    assert "PARTIAL" in page and "<img" not in page
    section = page[
        page.index("Runs without a eval/success_rate by the comparison step (1)") : page.index("Excluded runs")
    ]
    assert synthetic_store.run_names[("fresh", "mp3-bb", TEST_TASKS[0], 0)] in section


def test_profile_legend_is_built_from_line_handles():
    from mp3rl.analysis.plots import label_colors, plot_performance_profile

    taus = np.linspace(0, 1, 5)
    profiles = pd.DataFrame(
        [
            (label, t, 1 - t * f, 1 - t * f - 0.1, 1 - t * f + 0.1)
            for label, f in (("alpha", 0.5), ("beta", 1.0))
            for t in taus
        ],
        columns=["label", "tau", "fraction", "lower", "upper"],
    )
    colors = label_colors(["alpha", "beta"])
    fig = plot_performance_profile(profiles, colors, "t", "tau")
    legend = fig.legends[0]
    assert [t.get_text() for t in legend.get_texts()] == ["alpha", "beta"]
    handles = legend.legend_handles
    assert all(isinstance(h, Line2D) for h in handles), "legend entries are the lines, not the CI bands"
    assert [h.get_color() for h in handles] == [colors["alpha"], colors["beta"]]


def _curves(finals: dict[str, float]) -> pd.DataFrame:
    steps = [1000, 2000, 3000]
    return pd.DataFrame(
        [(label, s, v * s / 3000, v * s / 3000 - 1, v * s / 3000 + 1) for label, v in finals.items() for s in steps],
        columns=["label", "env_steps", "iqm", "lower", "upper"],
    )


def test_learning_curves_switch_to_symlog_when_one_label_dwarfs_the_others():
    """The sparse reacher's case: SAC's returns in the tens of thousands flatten MP3-BB's and PPO's on a linear
    axis; auto picks symlog (linear band below a tenth of the smallest label's typical |value|), and says so in the
    axis label. Labels of similar magnitude keep a linear axis; a forced scale is honoured."""
    from mp3rl.analysis.plots import choose_y_scale, label_colors, plot_learning_curves

    wide = _curves({"MP3-BB": -20.0, "PPO": -337.0, "SAC": -30356.0})
    # medians of |iqm| over the curve: 13.3, 224.7, 20237 -> spread >= 30; 13.3 / 10 -> linthresh 1
    assert choose_y_scale(wide) == ("symlog", 1.0)
    assert choose_y_scale(wide, "linear") == ("linear", None)
    narrow = _curves({"MP3-BB": -20.0, "PPO": -337.0})  # spread 16.9 < 30
    assert choose_y_scale(narrow) == ("linear", None)
    assert choose_y_scale(narrow, "symlog") == ("symlog", 1.0)
    with pytest.raises(ValueError, match="y_scale"):
        choose_y_scale(narrow, "log")

    colors = label_colors(["MP3-BB", "PPO", "SAC"])
    ax = plot_learning_curves({"t": wide}, colors, "title", "eval/return").axes[0]
    assert ax.get_yscale() == "symlog" and "symlog, linear within ±1" in ax.get_ylabel()
    ax = plot_learning_curves({"t": narrow}, colors, "title", "eval/return").axes[0]
    assert ax.get_yscale() == "linear" and ax.get_ylabel() == "eval/return"


def test_bad_input_exits_2_and_writes_nothing(synthetic_store, tmp_path, capsys):
    out = tmp_path / "never"
    base = ["--out", str(out), "--tracking-uri", synthetic_store.uri, "--reps", "10"]
    assert main(["demo", "nope"] + base) == 2
    assert "sweep 'nope'" in capsys.readouterr().err
    assert main(["demo", "--metric", "eval/typo"] + base) == 2
    err = capsys.readouterr().err
    assert "eval/typo" in err and "eval/success_rate" in err and "train/return" in err
    assert main(["demo", "--compare", "mp3-bb:sac"] + base) == 2
    assert "unknown labels ['sac']" in capsys.readouterr().err
    assert main(["demo", "--out", str(out), "--tracking-uri", synthetic_store.uri, "--reps", "0"]) == 2
    assert main(["demo", "--out", str(out), "--tracking-uri", synthetic_store.uri, "--poi-reps", "0"]) == 2
    assert main(["demo", "--out", str(out), "--tracking-uri", f"sqlite:///{tmp_path}/absent.db"]) == 2
    assert main(["--out", str(out)]) == 2  # no sweep given (argparse)
    assert not out.exists() and not (tmp_path / "absent.db").exists()


def test_a_complete_sweep_is_not_marked_partial(synthetic_store, tmp_path):
    out = tmp_path / "mw"
    assert (
        main(
            [
                "mw",
                "--out",
                str(out),
                "--tracking-uri",
                synthetic_store.uri,
                "--reps",
                "20",
                "--poi-reps",
                "20",
                "--grid-points",
                "4",
            ]
        )
        == 0
    )
    page = (out / "index.html").read_text()
    assert "PARTIAL" not in page and "(partial)" not in page
    assert "All 18 runs completed their budget." in page
    assert "Failed runs (0)" in page and "Incomplete runs: running or under budget (0)" in page


def test_labels_with_different_task_sets_are_noted(synthetic_store):
    data = load_runs(["demo", "demo2"], METRIC, tracking_uri=synthetic_store.uri)
    tables = compute_tables(data, METRIC, reps=20, poi_reps=20, grid_points=4)
    assert any("different task sets" in note and "'ppo [demo2]': 1" in note for note in tables.notes)
    counts = tables.final_metrics[tables.final_metrics["metric"] == "IQM"].set_index("label")["n_tasks"]
    assert counts.to_dict() == {"mp3-bb": 2, "ppo [demo]": 2, "ppo [demo2]": 1}


def test_a_metric_outside_0_1_gets_no_optimality_gap_and_profiles_over_its_range(synthetic_store):
    data = load_runs("mw", "train/return", tracking_uri=synthetic_store.uri)
    tables = compute_tables(data, "train/return", reps=20, poi_reps=20, grid_points=4)
    assert set(tables.final_metrics["metric"]) == {"IQM", "Mean", "Median"}
    assert tables.final_metrics.loc[tables.final_metrics["metric"] == "Mean", "point"].tolist() == pytest.approx(
        [-99.0, -99.0]
    )  # train/return = -100 + step / budget, final at the budget
    assert any("no optimality gap" in note and "raw scales" in note for note in tables.notes)
    assert tables.profiles["tau"].min() == pytest.approx(-99.0)
