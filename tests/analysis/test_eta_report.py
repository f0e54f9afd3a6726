"""``mp3rl report`` on a sweep with a RUNNING run prints its elapsed time and ETA: a small synthetic store of one
finished and one running trial, and the plan of a third (the experiment tag the sweep driver sets)."""

from __future__ import annotations

import re
import time

from mp3rl.analysis import eta
from mp3rl.analysis import run_schema as schema
from mp3rl.analysis.report_cli import main


def test_report_on_a_running_sweep_shows_elapsed_and_eta(tmp_path, capsys):
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(uri)
    exp = client.create_experiment("live")
    client.set_experiment_tag(exp, eta.PLAN_TAG, eta.plan_tag([("ppo", 1000)] * 3))
    now = time.time()

    def run(seed, start_ago_s, steps, end_ago_s=None):
        tags = {
            schema.ALGORITHM_TAG: "ppo",
            schema.LABEL_TAG: "ppo",
            schema.TASK_TAG: "mp3rl/PointReach-v0",
            schema.EXPERIMENT_TAG: "test",
            schema.SEED_TAG: str(seed),
            schema.BUDGET_TAG: "1000",
        }
        r = client.create_run(exp, start_time=int((now - start_ago_s) * 1000), tags=tags)
        for step in range(250, steps + 1, 250):
            client.log_metric(r.info.run_id, schema.ENV_STEPS_METRIC, step, step=step)
            client.log_metric(r.info.run_id, schema.EVAL_SUCCESS_RATE, step / 1000, step=step)
        if end_ago_s is not None:
            client.set_terminated(r.info.run_id, "FINISHED", end_time=int((now - end_ago_s) * 1000))

    run(0, 200, 1000, end_ago_s=100)  # 10 env steps/s
    run(1, 100, 500)  # running: 500 env steps in ~100 s
    assert main(["live", "--out", str(tmp_path / "r"), "--tracking-uri", uri, "--reps", "10", "--poi-reps", "10"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if " is running: " in ln]
    assert len(lines) == 1
    # 1500 env steps in ~200 s of trials: the running one's 500 left (~67 s), then the third (~133 s), one slot
    match = re.fullmatch(r"mp3rl report: live is running: elapsed 3m (\d\d)s, ETA 3m (\d\d)s", lines[0])
    assert match is not None, lines[0]
