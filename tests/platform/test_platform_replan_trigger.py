"""Event-triggered replanning end to end under Tune: the trigger reaches the env, MLflow records it (params, tag
``mp3rl.replan_trigger``, label) and every MP method logs ``eval/plans_per_episode``."""

from __future__ import annotations

from platform_helpers import mlflow_client, runs_by_label, write_sweep

from mp3rl.platform import cli

TASK = "mp3rl/PointReachGoalSwitch-v0"  # T = 50, the goal switches once, after step 20
TINY = {"num_samples": 16, "epochs": 2, "epochs_critic": 1}


def test_trigger_params_tag_and_plans_per_episode_reach_mlflow(ray_address, workdir):
    doc = {
        "name": "trigger",
        "tasks": [TASK],
        "seeds": 1,
        "budget": {"env_steps": 100},
        "algorithms": [
            {"algorithm": "mp3", "label": "fixed", "overrides": {**TINY, "replan_every": 10}},
            {
                "algorithm": "mp3",
                "label": "event",
                "overrides": {**TINY, "replan_every": 50, "replan_on_obs_change": "goal"},
            },
            {"algorithm": "mp3-bb", "label": "bb", "overrides": {"num_samples": 4, "epochs": 2}},
        ],
        "evaluation": {"every": 1, "episodes": 4},
        "resources": {"rollout_actors": 1, "envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 0.5},
        "checkpoint": {"every": 1, "keep": 1},
    }
    assert cli.main(["sweep", str(write_sweep(workdir, doc))]) == 0

    runs = {label: v[0] for label, v in runs_by_label(mlflow_client(workdir), "trigger").items()}
    assert sorted(runs) == ["bb", "event", "fixed"]
    assert all(r.info.status == "FINISHED" for r in runs.values())
    tags = {label: r.data.tags["mp3rl.replan_trigger"] for label, r in runs.items()}
    assert tags == {"fixed": "fixed: k=10", "event": "event: replan_on_obs_change=goal, k=50", "bb": "black-box"}
    event = runs["event"].data.params
    assert (event["replan_every"], event["replan_on_obs_change"], event["tracking_error_threshold"]) == (
        "50",
        "goal",
        "None",
    )
    # plans per evaluation episode, exactly: k=10 over T=50 -> 5; k=T plus the goal change at t=20 -> 2; one plan
    plans = {label: r.data.metrics["eval/plans_per_episode"] for label, r in runs.items()}
    assert plans == {"fixed": 5.0, "event": 2.0, "bb": 1.0}
