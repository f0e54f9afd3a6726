"""The results page machinery (``mp3rl results``): experiment table, verdicts, page rendering."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from mp3rl.platform import results
from mp3rl.platform.sweep_spec import load_sweep_file


def _row(label: str, point: float, lower: float, upper: float) -> dict:
    return {"label": label, "point": point, "lower": lower, "upper": upper, "n_runs": 3}


def test_verdict_reads_the_confidence_intervals() -> None:
    assert "holds" in results.verdict(_row("A", 0.9, 0.8, 1.0), _row("B", 0.3, 0.2, 0.4))
    reversed_ = results.verdict(_row("A", 0.3, 0.2, 0.4), _row("B", 0.9, 0.8, 1.0))
    assert "does not hold" in reversed_ and "B is better" in reversed_
    assert "cannot be told apart" in results.verdict(_row("A", 0.6, 0.3, 0.8), _row("B", 0.5, 0.2, 0.7))
    # touching intervals are not disjoint
    assert "cannot be told apart" in results.verdict(_row("A", 0.6, 0.5, 0.8), _row("B", 0.4, 0.2, 0.5))


def test_verdict_of_a_cost_claims_the_lower_value() -> None:
    cheap, dear = _row("A", 10.0, 8.0, 12.0), _row("B", 30.0, 25.0, 40.0)
    assert results.verdict(cheap, dear, lower_is_better=True) == "A < B: the ordering holds (95% CIs disjoint)."
    assert "does not hold" in results.verdict(dear, cheap, lower_is_better=True)
    assert "does not hold" in results.verdict(cheap, dear)  # the same rows read as higher-is-better


@pytest.mark.parametrize("exp", results.EXPERIMENTS, ids=lambda e: e.sweep_file)
def test_every_experiment_names_a_valid_small_sweep_with_its_claimed_labels(exp: results.Experiment) -> None:
    sweeps = [load_sweep_file(str(results.SMALL_SWEEPS / f)) for f in (exp.sweep_file, *exp.extra_sweeps)]
    labels = {t.label for s in sweeps for t in s.trials}
    assert {label for pair in exp.claims for label in pair} <= labels
    assert all(len({t.seed for t in s.trials}) >= 3 for s in sweeps)


def test_page_lists_unrun_experiments_and_renders_a_finished_one(tmp_path) -> None:
    exp = results.EXPERIMENTS[1]  # sparse reacher: claims MP3-BB > PPO, TRPL, SAC
    name = results.sweep_name(results.SMALL_SWEEPS / exp.sweep_file)
    folder = tmp_path / "results" / name
    folder.mkdir(parents=True)
    pd.DataFrame(
        [
            {
                "experiment": "paper",
                "label": "MP3-BB",
                "metric": "IQM",
                "point": -150.0,
                "lower": -180.0,
                "upper": -120.0,
                "n_runs": 3,
                "n_tasks": 1,
            },
            {
                "experiment": "paper",
                "label": "PPO",
                "metric": "IQM",
                "point": -900.0,
                "lower": -1000.0,
                "upper": -800.0,
                "n_runs": 3,
                "n_tasks": 1,
            },
            {
                "experiment": "paper",
                "label": "PPO",
                "metric": "Mean",
                "point": 1.0,
                "lower": 0.0,
                "upper": 2.0,
                "n_runs": 3,
                "n_tasks": 1,
            },
        ]
    ).to_csv(folder / "final_metrics.csv", index=False)
    (folder / "summary.json").write_text(
        json.dumps({"complete": False, "wall_s": 600.0, "figures": ["learning_curves_paper.png"]})
    )
    page = results.write_page(tmp_path).read_text()
    section = page.split(f"## {exp.title}")[1].split("\n## ")[0]
    assert f"**Status: 1 of {len(results.EXPERIMENTS)} experiments have results.**" in page
    assert "PARTIAL" in section and "10 min wall" in section
    assert "| MP3-BB | -150.000 | [-180.000, -120.000] | 3 |" in section
    assert "Mean" not in section  # only the IQM rows
    assert "MP3-BB > PPO: the ordering holds" in section
    assert "MP3-BB > SAC" not in section  # SAC has no row: no verdict is made up for it
    assert f"results/{name}/learning_curves_paper.png" in section
    other = results.sweep_name(results.SMALL_SWEEPS / results.EXPERIMENTS[0].sweep_file)
    assert f"**Not run yet.** `.venv/bin/mp3rl results --only {other}`" in page

    # hand-written context in the summary goes on the page: the wall time's caveat, notes after the verdicts
    summary = json.loads((folder / "summary.json").read_text())
    summary.update(wall_note="first part not timed", notes=["PPO's return is mostly the velocity penalty."])
    (folder / "summary.json").write_text(json.dumps(summary))
    section = results.write_page(tmp_path).read_text().split(f"## {exp.title}")[1].split("\n## ")[0]
    assert "10 min wall on this machine (first part not timed)." in section
    assert section.index("MP3-BB > PPO: the ordering holds") < section.index("- PPO's return is mostly the velocity")


def test_unknown_only_name_is_refused(capsys) -> None:
    assert results.main(["--only", "nope", "--no-run", "--docs", "/nonexistent"]) == 2
    assert "--only" in capsys.readouterr().err


def _final_metrics(rows: list[tuple[str, float, float, float]]) -> pd.DataFrame:
    return pd.DataFrame(
        [
            {"experiment": "box", "label": label, "metric": "IQM", "point": p, "lower": lo, "upper": hi}
            | {"n_runs": 3, "n_tasks": 1}
            for label, p, lo, hi in rows
        ]
    )


def _grid(medians: dict[tuple[int, int], float]) -> pd.DataFrame:
    return pd.DataFrame(
        [
            {"task": "t", "algorithm": "mp3", "replan_every": k, "num_basis": n, "median": m, "std": 0.5, "n_runs": 3}
            for (k, n), m in medians.items()
        ]
    )


def test_ablation_verdict_compares_the_gain_of_more_bases_at_the_longest_and_shortest_horizon() -> None:
    agrees = _grid({(5, 2): -10.0, (5, 4): -9.0, (25, 2): -8.0, (25, 4): -7.0, (100, 2): -20.0, (100, 4): -12.0})
    line = results.ablation_verdict(agrees, "eval/return")
    assert "+8.000 at k = 100" in line and "+1.000 at k = 5" in line
    assert ": in the paper's direction" in line and "not in" not in line
    against = _grid({(5, 2): -10.0, (5, 4): -4.0, (100, 2): -20.0, (100, 4): -19.0})
    assert "not in the paper's direction" in results.ablation_verdict(against, "eval/return")
    assert "no comparison" in results.ablation_verdict(_grid({(5, 2): 1.0, (5, 4): 2.0}), "eval/return")
    zeros = _grid({(5, 2): 0.0, (5, 4): 0.0, (100, 2): 0.0, (100, 4): 0.0})
    assert "the same change at both horizons, no direction" in results.ablation_verdict(zeros, "eval/success_rate")


def test_an_ablation_section_shows_its_grid_table_and_verdict_instead_of_iqm_rows(tmp_path) -> None:
    exp = next(e for e in results.EXPERIMENTS if e.ablation)
    name = results.sweep_name(results.SMALL_SWEEPS / exp.sweep_file)
    folder = tmp_path / "results" / name
    (folder / "eval_success_rate").mkdir(parents=True)
    empty = pd.DataFrame(columns=["experiment", "label", "metric", "point", "lower", "upper", "n_runs", "n_tasks"])
    empty.to_csv(folder / "final_metrics.csv", index=False)
    empty.to_csv(folder / "eval_success_rate" / "final_metrics.csv", index=False)
    _grid({(5, 2): -10.0, (5, 4): -9.0, (100, 2): -20.0, (100, 4): -12.0}).to_csv(folder / "ablation.csv", index=False)
    _grid({(5, 2): 0.0, (5, 4): 0.0, (100, 2): 0.0, (100, 4): 0.0}).to_csv(
        folder / "eval_success_rate" / "ablation.csv", index=False
    )
    summary = {"complete": True, "wall_s": 60.0, "figures": ["ablation.png"]}
    summary["also"] = {"eval/success_rate": {"figures": ["ablation.png"]}}
    (folder / "summary.json").write_text(json.dumps(summary))
    section = results.write_page(tmp_path).read_text().split(f"## {exp.title}")[1].split("\n## ")[0]
    assert "| 100 | 4 | -12.000 | 0.500 | 3 |" in section and "| IQM |" not in section
    assert "+8.000 at k = 100" in section and ": in the paper's direction" in section
    assert f"results/{name}/ablation.png" in section and f"results/{name}/eval_success_rate/ablation.png" in section
    assert "On `eval/success_rate`: going from N = 2 to N = 4 changes the median by +0.000" in section
    assert "the same change at both horizons, no direction" in section


def test_an_ablation_table_of_several_grids_names_each_and_judges_each(tmp_path) -> None:
    one = _grid({(5, 2): -10.0, (5, 4): -9.0, (100, 2): -20.0, (100, 4): -12.0})
    other = _grid({(5, 2): -10.0, (5, 4): -4.0, (100, 2): -20.0, (100, 4): -19.0}).assign(task="u")
    pd.concat([one, other]).to_csv(tmp_path / "ablation.csv", index=False)
    table = results._ablation_table(pd.read_csv(tmp_path / "ablation.csv"))
    assert (
        table[0].startswith("| task | algorithm | k (replan_every)") and "| u | mp3 | 100 | 4 | -19.000 |" in table[-1]
    )
    t, u = results._ablation_verdicts(pd.read_csv(tmp_path / "ablation.csv"), "eval/return")
    assert t.startswith("- t, mp3: On `eval/return`") and ": in the paper's direction" in t
    assert u.startswith("- u, mp3: ") and "not in the paper's direction" in u
