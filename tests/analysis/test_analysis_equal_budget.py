"""Comparisons at equal env steps when the methods' iterations overshoot one budget by different amounts (sweep
"unequal" of the synthetic store: runs end at 8,000, 9,000, 12,800 and 16,000 env steps for a budget of 8,000)."""

from __future__ import annotations

import numpy as np
import pytest
from analysis_store import METRIC, UNEQUAL_BUDGET, UNEQUAL_FINAL, UNEQUAL_ITERATION, UNEQUAL_TASKS


@pytest.fixture(scope="module")
def unequal(synthetic_store):
    from mp3rl.analysis import load_runs

    return load_runs(["unequal"], METRIC, tracking_uri=synthetic_store.uri)


def _value(label: str, step: int) -> float:
    return UNEQUAL_FINAL[label] * step / UNEQUAL_BUDGET


def test_final_scores_are_taken_at_the_budget_for_every_label(unequal):
    from mp3rl.analysis.alignment import comparison_steps, final_scores, unscored_runs

    assert comparison_steps(unequal.runs) == {"unequal": UNEQUAL_BUDGET}
    final = final_scores(unequal, METRIC)
    assert set(final["at_steps"]) == {UNEQUAL_BUDGET}
    by_label = {label: rows for label, rows in final.groupby("label")}
    # MP3-BB evaluated at 8,000 exactly; "MP3 small" at 3k / 6k / 9k: as of 8,000 its value is the 6,000 one
    assert set(by_label) == {"MP3-BB", "MP3 small"}
    np.testing.assert_allclose(by_label["MP3-BB"]["value"], _value("MP3-BB", 8000))
    np.testing.assert_allclose(by_label["MP3 small"]["value"], _value("MP3 small", 6000))
    assert set(by_label["MP3 small"]["env_steps"]) == {6000}
    # the labels whose first evaluation lies past the budget have no score to compare at it
    missing = unscored_runs(unequal, METRIC, final)
    first = missing.groupby("label")["first_env_steps"].min().to_dict()
    assert first == {"MP3 k=100": 12800, "PPO": 16000}
    assert len(missing) == 2 * len(UNEQUAL_TASKS) * 2


def test_at_steps_takes_every_final_score_at_the_given_env_steps(unequal):
    from mp3rl.analysis.alignment import final_scores

    final = final_scores(unequal, METRIC, at_steps=16000)
    values = final.groupby("label")["value"].max().to_dict()
    # as of 16,000: PPO's 16,000 evaluation, MP3 k=100's 12,800 one, "MP3 small"'s 9,000 one, MP3-BB's 8,000 one
    assert values == pytest.approx(
        {
            "PPO": _value("PPO", 16000),
            "MP3 k=100": _value("MP3 k=100", 12800),
            "MP3 small": _value("MP3 small", 9000),
            "MP3-BB": _value("MP3-BB", 8000),
        }
    )


def test_every_labels_curve_runs_to_its_own_end(unequal):
    from mp3rl.analysis.alignment import align

    aligned = align(unequal, num_points=10)
    ends = aligned.groupby("label")["env_steps"].max().to_dict()
    assert ends == {label: every * -(-UNEQUAL_BUDGET // every) for label, every in UNEQUAL_ITERATION.items()}
    ppo = aligned[(aligned["label"] == "PPO")]
    assert set(ppo["env_steps"]) == {16000}  # its one evaluation, never before it was made
    # "MP3 small" ends at 9,000, which the 10-point grid to 16,000 lacks: the label's end is on the grid itself
    small = aligned[(aligned["label"] == "MP3 small") & (aligned["env_steps"] == 9000)]
    np.testing.assert_allclose(small["value"], _value("MP3 small", 9000))


def test_the_report_says_the_step_and_names_the_labels_it_cannot_compare(unequal):
    from mp3rl.analysis import compute_tables

    tables = compute_tables(unequal, METRIC, reps=50, poi_reps=20)
    assert set(tables.final_metrics["label"]) == {"MP3-BB", "MP3 small"}
    assert set(tables.final_metrics["at_env_steps"]) == {UNEQUAL_BUDGET}
    aggregate = tables.curves[tables.curves["task"] == "(all tasks)"]
    assert set(aggregate["label"]) == set(UNEQUAL_ITERATION)  # every label in the aggregate curve
    assert aggregate.groupby("label")["env_steps"].max().to_dict()["PPO"] == 16000
    (note,) = [n for n in tables.notes if "final scores are taken as of" in n]
    assert note.startswith("unequal: final scores are taken as of 8,000 env steps for every label")
    assert "PPO 16,000" in note and "MP3 k=100 12,800" in note and "MP3-BB 8,000" in note
    assert "MP3 k=100 (4 runs, first at 12,800)" in note and "PPO (4 runs, first at 16,000)" in note


def test_a_legend_of_many_labels_stays_inside_a_one_panel_figure():
    """The performance profile is one panel wide: five labels in one legend row would overrun both edges."""
    import pandas as pd

    from mp3rl.analysis import plots

    labels = ["MP3 k=100", "MP3 k=250", "MP3-BB", "PPO", "PPO (SB3 forms)"]
    taus = np.linspace(0.0, 1.0, 11)
    profiles = pd.DataFrame(
        [
            {"label": label, "tau": tau, "fraction": 1 - tau, "lower": 0.9 - tau, "upper": 1.1 - tau}
            for label in labels
            for tau in taus
        ]
    )
    fig = plots.plot_performance_profile(profiles, plots.label_colors(labels), "profile", "final score")
    (legend,) = fig.legends
    box = legend.get_window_extent()
    assert [text.get_text() for text in legend.get_texts()] == labels
    assert 0 <= box.x0 and box.x1 <= fig.bbox.width
