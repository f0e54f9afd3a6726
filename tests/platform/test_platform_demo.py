"""The demo sweep end to end on a reduced budget: real algorithms (MP3-BB episodes, PPO steps) on sparse Reacher5d
under Tune, MLflow runs per the contract, read back by the analysis, and its report."""

from __future__ import annotations

import yaml
from platform_helpers import mlflow_client

from mp3rl.platform.cli import DEMO_SWEEP
from mp3rl.platform.sweep_spec import load_sweep_file, validate_sweep
from mp3rl.platform.tune_sweep import run_sweep


def test_demo_sweep_reduced(ray_address, workdir):
    full = load_sweep_file(DEMO_SWEEP)
    assert {t.algorithm for t in full.trials} == {"mp3-bb", "ppo"}
    assert {t.task for t in full.trials} == {"mp3rl/Reacher5dSparse-v0"}

    doc = yaml.safe_load(DEMO_SWEEP.read_text())
    # reduced: 2 seeds, small batches (MP3-BB 8 episodes = 1,600 steps, PPO 1,024 steps), 2 iterations each
    doc["seeds"] = 2
    doc["algorithms"][0]["overrides"] = {"num_samples": 8, "epochs": 2}
    doc["algorithms"][1]["overrides"] = {"num_samples": 1024, "epochs": 1, "num_minibatches": 4}
    doc["budget"]["env_steps"] = 2048
    doc["evaluation"]["episodes"] = 2
    doc["evaluation"]["video"] = False  # rendering is covered by test_platform_render.py; here it doubled the time
    doc.pop("estimate")
    sweep = validate_sweep(doc)
    assert run_sweep(sweep) == {"finished": 4, "failed": 0}

    client = mlflow_client(workdir)
    exp = client.get_experiment_by_name("demo")
    runs = client.search_runs([exp.experiment_id])
    assert sorted(r.info.run_name for r in runs) == sorted(
        f"{label}/mp3rl/Reacher5dSparse-v0/seed{s}" for label in ("MP3-BB", "PPO") for s in (0, 1)
    )
    for run in runs:
        tags, params = run.data.tags, run.data.params
        assert run.info.status == "FINISHED"
        assert tags["mp3rl.sweep"] == "demo" and tags["mp3rl.experiment"] == "reacher5d"
        assert tags["mp3rl.algorithm"] in ("mp3-bb", "ppo") and tags["mp3rl.budget_env_steps"] == "2048"
        assert params["num_samples"] in ("8", "1024") and params["preset"].startswith("table1/")
        history = client.get_metric_history(run.info.run_id, "eval/return")  # the reacher has no success rule
        steps = [int(m.step) for m in sorted(history, key=lambda m: m.step)]
        per_iteration = 1600 if tags["mp3rl.algorithm"] == "mp3-bb" else 1024
        assert steps == [per_iteration, 2 * per_iteration]
        assert {a.path for a in client.list_artifacts(run.info.run_id)} >= {"config.yaml", "checkpoint", "layout.json"}
        assert any(k.startswith("loss/") for k in run.data.metrics)
        assert "mp3rl.video" not in tags  # evaluation.video: false renders nothing

    from mp3rl.analysis.loading import load_runs

    data = load_runs("demo", ("eval/return", "eval/final_distance"), tracking_uri=f"sqlite:///{workdir / 'mlflow.db'}")
    assert len(data.runs) == 4 and not data.partial
    assert set(data.history["env_steps"]) == {1600, 3200, 1024, 2048}

    from mp3rl.analysis.report_cli import main as report_main

    assert report_main(["demo", "--metric", "eval/return", "--reps", "50", "--out", str(workdir / "report")]) == 0
    assert (workdir / "report" / "index.html").is_file()
