"""A results section's raw record: exported from a tracking store, restored into an empty one, and the page's
numbers recomputed from it alone (``mp3rl results --no-run`` / ``--check``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from mlflow.entities import Metric, Param
from mlflow.tracking import MlflowClient

from mp3rl.analysis import run_schema as schema
from mp3rl.platform import results
from mp3rl.platform.results_record import export_record, has_record, restore_record, section_provenance

SWEEP = "tiny-results"
TASK = "mp3rl/PointReach-v0"
BUDGET = 3000
COMMIT = "0123456789abcdef0123456789abcdef01234567"


def _store(path: Path, sweep: str = SWEEP, labels=(("A", 0.8), ("B", 0.3)), budget: int = BUDGET) -> str:
    """Two labels x 3 seeds as the platform logs them: success and return every 1,000 env steps, provenance tags,
    one run resumed exactly from a checkpoint, the last step of one run logged twice (a retry)."""
    uri = f"sqlite:///{path}"
    client = MlflowClient(tracking_uri=uri)
    experiment = client.create_experiment(sweep)
    rng = np.random.default_rng(0)
    for label, level in labels:
        for seed in range(3):
            tags = {
                schema.SWEEP_TAG: sweep,
                schema.ALGORITHM_TAG: "mp3-bb",
                schema.LABEL_TAG: label,
                schema.TASK_TAG: TASK,
                schema.EXPERIMENT_TAG: "point_reach",
                schema.SEED_TAG: str(seed),
                schema.TRIAL_ID_TAG: f"{label}{seed}",
                schema.BUDGET_TAG: str(budget),
                schema.GIT_COMMIT_TAG: COMMIT,
                schema.DIRTY_TAG: "false",
                schema.HOST_TAG: "testhost",
            }
            if (label, seed) == ("A", 1):
                tags |= {schema.RESTORED_ITERATION_TAG: "2", schema.RESUME_TAG: schema.RESUME_EXACT}
            run = client.create_run(
                experiment, run_name=f"{label}/{TASK}/seed{seed}", tags=tags, start_time=1000 + seed
            )
            client.log_batch(run.info.run_id, params=[Param("lr", "0.0003"), Param("num_samples", "64")])
            metrics = []
            for i, step in enumerate(range(1000, budget + 1, 1000)):
                success = float(np.clip(level * step / budget + rng.normal(0, 0.05), 0, 1))
                metrics += [
                    Metric(schema.EVAL_SUCCESS_RATE, success, 10_000 + i, step),
                    Metric(schema.EVAL_RETURN, -100 + 50 * success, 10_000 + i, step),
                ]
            if (label, seed) == ("B", 2):
                metrics.append(Metric(schema.EVAL_SUCCESS_RATE, 0.99, 9_000, budget))  # superseded: earlier timestamp
            client.log_batch(run.info.run_id, metrics=metrics)
            client.set_terminated(run.info.run_id, "FINISHED", end_time=50_000 + seed)
    return uri


def test_a_restored_record_loads_as_the_original_store(tmp_path):
    from mp3rl.analysis import compute_tables, load_runs

    original = _store(tmp_path / "original.db")
    counts = export_record(original, [SWEEP], tmp_path / "record")
    assert counts == {"runs": 6, "values": 6 * 6 + 1} and has_record(tmp_path / "record")
    restored = f"sqlite:///{tmp_path / 'restored.db'}"
    mapping = restore_record(tmp_path / "record", restored)
    assert len(mapping) == 6 and not set(mapping) & set(mapping.values())  # new runs, new ids

    metrics = [schema.EVAL_SUCCESS_RATE, schema.EVAL_RETURN]
    before, after = load_runs([SWEEP], metrics, original), load_runs([SWEEP], metrics, restored)
    pd.testing.assert_frame_equal(
        before.history.assign(run_id=before.history["run_id"].map(mapping)).reset_index(drop=True),
        after.history.reset_index(drop=True),
    )
    columns = [c for c in before.runs.columns if c != "run_id"]
    pd.testing.assert_frame_equal(
        before.runs[columns].reset_index(drop=True), after.runs[columns].reset_index(drop=True)
    )
    one, two = compute_tables(before, reps=200, poi_reps=50), compute_tables(after, reps=200, poi_reps=50)
    pd.testing.assert_frame_equal(one.final_metrics, two.final_metrics)
    pd.testing.assert_frame_equal(one.curves, two.curves)

    prov = section_provenance(tmp_path / "record")
    assert prov["commits"] == [COMMIT] and prov["dirty"] is False and prov["hosts"] == ["testhost"]
    assert prov["resumed"] == {"exact": 1} and prov["runs"] == 6


@pytest.fixture
def tiny_experiment(tmp_path, monkeypatch):
    """A results page of one experiment (sweep file ``tiny.yaml`` in a scratch ``sweeps/small/``) whose section
    was run: its record and summary in ``docs/results/<name>/``."""
    small = tmp_path / "small"
    small.mkdir()
    (small / "tiny.yaml").write_text(f"name: {SWEEP}\n")
    exp = results.Experiment(
        "tiny.yaml", "Tiny", schema.EVAL_SUCCESS_RATE, "A beats B.", (("A", "B"),), also_metrics=(schema.EVAL_RETURN,)
    )
    monkeypatch.setattr(results, "SMALL_SWEEPS", small)
    monkeypatch.setattr(results, "EXPERIMENTS", (exp,))
    docs = tmp_path / "docs"
    folder = docs / "results" / SWEEP
    export_record(_store(tmp_path / "original.db"), [SWEEP], folder)
    summary = {"sweeps": [SWEEP], "metric": exp.metric, "complete": True, "wall_s": 60.0, "figures": []}
    summary["provenance"] = section_provenance(folder)
    (folder / "summary.json").write_text(json.dumps(summary))
    return docs, folder


def test_no_run_rebuilds_the_section_from_its_record_and_check_catches_a_changed_number(tiny_experiment, capsys):
    docs, folder = tiny_experiment
    assert results.main(["--no-run", "--docs", str(docs)]) == 0
    final = pd.read_csv(folder / "final_metrics.csv")
    iqm = final[final["metric"] == "IQM"].set_index("label")
    assert iqm.loc["A", "point"] > iqm.loc["B", "point"] and set(final["at_env_steps"]) == {BUDGET}
    assert (folder / "eval_return" / "final_metrics.csv").is_file() and (folder / "curves.csv").is_file()
    page = (docs / "results.md").read_text()
    assert f"Provenance: commit {COMMIT[:12]} (a clean tree), 6 runs" in page and "resumed trials: 1 exact" in page
    assert "- A > B: the ordering holds" in page

    assert results.main(["--check", "--docs", str(docs)]) == 0
    assert "every number reproduced from the raw records" in capsys.readouterr().out

    lines = (folder / "final_metrics.csv").read_text().splitlines()
    lines[1] = lines[1].replace(lines[1].split(",")[3], "0.123456", 1)  # one committed number changed by hand
    (folder / "final_metrics.csv").write_text("\n".join(lines) + "\n")
    assert results.main(["--check", "--docs", str(docs)]) == 1
    err = capsys.readouterr().err
    assert f"{SWEEP}/final_metrics.csv: line 2 differs" in err and "0.123456" in err


def test_check_fails_on_a_section_without_a_record(tiny_experiment, capsys):
    docs, folder = tiny_experiment
    assert results.main(["--no-run", "--docs", str(docs)]) == 0
    (folder / "runs.parquet").unlink()
    assert results.main(["--check", "--docs", str(docs)]) == 1
    assert f"{SWEEP}: no raw record" in capsys.readouterr().err


def test_a_section_with_a_smaller_budget_file_reports_the_main_file_alone_too(tmp_path, monkeypatch):
    """The reacher sections: SAC's file has a tenth of the main file's budget, so the comparison of all labels is
    at SAC's budget; the main file's labels are also compared alone, at their own."""
    small = tmp_path / "small"
    small.mkdir()
    (small / "tiny.yaml").write_text(f"name: {SWEEP}\n")
    (small / "tiny_c.yaml").write_text("name: tiny-c\n")
    exp = results.Experiment(
        "tiny.yaml", "Tiny", schema.EVAL_SUCCESS_RATE, "A beats B.", (("A", "B"),), ("tiny_c.yaml",), main_alone=True
    )
    monkeypatch.setattr(results, "SMALL_SWEEPS", small)
    monkeypatch.setattr(results, "EXPERIMENTS", (exp,))
    _store(tmp_path / "store.db")
    uri = _store(tmp_path / "store.db", "tiny-c", (("C", 0.5),), budget=1000)
    docs = tmp_path / "docs"
    folder = docs / "results" / SWEEP
    export_record(uri, [SWEEP, "tiny-c"], folder)
    (folder / "summary.json").write_text(json.dumps({"complete": True, "wall_s": 6.0, "figures": []}))
    assert results.main(["--no-run", "--docs", str(docs)]) == 0
    both = pd.read_csv(folder / "final_metrics.csv")
    alone = pd.read_csv(folder / results.ALONE / "final_metrics.csv")
    assert set(both["label"]) == {"A", "B", "C"} and set(both["at_env_steps"]) == {1000}
    assert set(alone["label"]) == {"A", "B"} and set(alone["at_env_steps"]) == {BUDGET}
    page = (docs / "results.md").read_text()
    assert "Final scores as of 1,000 env steps (every label):" in page
    assert "Also the labels of `sweeps/small/tiny.yaml` alone, at its own budget:" in page
    assert "Final scores as of 3,000 env steps (its labels):" in page


def test_recheck_reruns_one_run_of_a_section_from_another_commit_and_puts_the_outcome_on_the_page(
    tiny_experiment, monkeypatch, capsys
):
    from mlflow.tracking import MlflowClient as Client

    from mp3rl.platform.reproduce import Comparison

    docs, folder = tiny_experiment
    assert results.main(["--no-run", "--docs", str(docs)]) == 0
    calls, untils = [], []

    def fake_reproduce(run_id, uri, until=None, log=print):  # the rerun itself is tested in test_reproduce.py
        calls.append(Client(tracking_uri=uri).get_run(run_id).info.run_name)
        untils.append(until)
        return Comparison(False, (2000, "eval/return", -70.5, -71.0), 3, 2, [], [])

    import mp3rl.platform.reproduce as reproduce_module

    monkeypatch.setattr(reproduce_module, "reproduce", fake_reproduce)
    assert results.main(["--recheck", "--docs", str(docs)]) == 0
    summary = json.loads((folder / "summary.json").read_text())
    (run_name,) = calls
    assert summary["recheck"]["run"] == run_name and run_name.endswith(f"/{TASK}/seed{run_name[-1]}")
    assert (
        summary["recheck"]["result"]
        == "differs: first at env step 2,000, metric eval/return: recorded -70.5, rerun -71.0"
    )
    page = (docs / "results.md").read_text()
    assert f"`mp3rl reproduce` on run `{run_name}` (restored from the record): differs: first at env step 2,000" in page
    assert results.main(["--check", "--docs", str(docs)]) == 0  # the re-check line is part of the page
    assert untils == [None]
    assert results.main(["--recheck", "--recheck-until", "2000", "--docs", str(docs)]) == 0
    assert untils == [None, 2000]
    assert "(restored from the record, up to 2,000 env steps): differs" in (docs / "results.md").read_text()
    assert results.main(["--recheck-until", "2000", "--docs", str(docs)]) == 2  # only with --recheck
