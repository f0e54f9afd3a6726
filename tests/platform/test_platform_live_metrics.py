"""Live metrics: every iteration reaches MLflow when it ends, not with the next checkpoint, and a
rerun from an older checkpoint still logs no step twice (the failed attempt's later steps are kept and marked)."""

from __future__ import annotations

from platform_helpers import assert_clean_steps, mlflow_client, runs_by_label, step_history, train_args

from mp3rl.platform import cli

PER_ITERATION = 20  # num_samples 20 on 2 envs


def _train_args(marker, name: str) -> list[str]:
    # checkpoints after iterations 2, 4, 6; the first attempt raises in update 4, one iteration after a checkpoint
    sets = {"num_samples": 20, "fail_at_update": 4, "fail_marker_dir": marker}
    return train_args(6 * PER_ITERATION, sets, checkpoint_every=2, eval_every=1, eval_episodes=2, name=name)


def test_each_iteration_is_logged_when_it_ends_and_a_rerun_logs_no_step_twice(ray_address, workdir, capsys):
    marker = workdir / "markers"
    assert cli.main(_train_args(marker, "live")) == 1  # the injected failure in update 4
    assert "injected failure at update 4" in capsys.readouterr().err
    client = mlflow_client(workdir)
    run = runs_by_label(client, "live")["test-linear"][0]
    # iteration 3 is in MLflow although the last checkpoint was iteration 2's: metrics do not wait for checkpoints
    assert step_history(client, run.info.run_id) == [20, 40, 60]
    stamps = [
        m.timestamp for m in sorted(client.get_metric_history(run.info.run_id, "env_steps"), key=lambda m: m.step)
    ]
    assert stamps == sorted(set(stamps)), "each iteration is its own write (one per iteration, not per checkpoint)"
    assert sorted(m.step for m in client.get_metric_history(run.info.run_id, "eval/return")) == [20, 40, 60]

    assert cli.main(_train_args(marker, "live")) == 0  # continues from checkpoint_000002 (env steps 40)
    out = capsys.readouterr().out
    assert "continuing from checkpoint_000002 (env steps 40)" in out
    run = client.get_run(run.info.run_id)
    assert run.info.status == "FINISHED"
    steps = step_history(client, run.info.run_id)
    assert_clean_steps(steps, PER_ITERATION)  # no step twice, no gap
    assert steps[-1] == 6 * PER_ITERATION
    assert run.data.tags["mp3rl.superseded_steps"] == "40-60"  # step 60 is the failed attempt's
    assert run.data.tags["mp3rl.restored_iteration"] == "2"
    for metric in ("eval/return", "train/updates", "iteration"):
        history = client.get_metric_history(run.info.run_id, metric)
        assert sorted(m.step for m in history) == [20, 40, 60, 80, 100, 120], metric
    updates = sorted(client.get_metric_history(run.info.run_id, "train/updates"), key=lambda m: m.step)
    assert [int(m.value) for m in updates] == [1, 2, 3, 4, 5, 6]
