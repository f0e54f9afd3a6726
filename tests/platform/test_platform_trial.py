"""The trial loop without Tune: a rollout actor SIGKILLed mid-sample, determinism, checkpoint contents."""

from __future__ import annotations

import os
import signal
import threading

import numpy as np
import torch
from platform_helpers import assert_clean_steps, mlflow_client, step_history

from mp3rl.platform.checkpoints import STATE_FILE
from mp3rl.platform.sweep_spec import validate_sweep
from mp3rl.platform.tracking import absolute_tracking_uri
from mp3rl.platform.trial import TrialLoop, TrialSession, TrialSettings


def test_rollout_actor_killed_mid_sample(ray_address, workdir):
    per_iteration = 40
    sweep = validate_sweep(
        {
            "name": "actor-kill",
            "tasks": ["mp3rl/PlatformTestLine-v0"],
            "seeds": [0],
            "algorithms": [
                {"algorithm": "test-linear", "overrides": {"num_samples": per_iteration, "step_sleep_s": 0.01}}
            ],
            "budget": {"env_steps": 5 * per_iteration},
            "evaluation": {"every": 5, "episodes": 2},
            "resources": {"rollout_actors": 2, "envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 0.5},
        }
    )
    session = TrialSession("actor-kill", sweep.trials[0], TrialSettings.of(sweep.spec), absolute_tracking_uri(None))
    try:
        session.step()
        session.step()
        victim = session.loop.ray.get(session.loop.actors[1].pid.remote())
        # 10 decisions x 10 ms per env step: the kill lands while actor 1 is sampling iteration 3
        killer = threading.Timer(0.1, os.kill, (victim, signal.SIGKILL))
        killer.start()
        metrics = session.step()
        killer.join()
        assert metrics["rollout/resampled_batches"] == 1.0 and metrics["rollout/actor_restarts"] == 1.0
        assert metrics["env_steps"] == 3 * per_iteration  # the lost batch was sampled again, not skipped
        replacement = session.loop.ray.get(session.loop.actors[1].pid.remote())
        assert replacement != victim
        while not session.done:
            session.step()
    finally:
        session.close()
    client = mlflow_client(workdir)
    run = client.get_run(session.tracker.run_id)
    assert run.info.status == "FINISHED"
    steps = step_history(client, run.info.run_id)
    assert_clean_steps(steps, per_iteration)
    assert steps[-1] == 5 * per_iteration
    assert step_history(client, run.info.run_id, "train/updates") == steps  # every iteration updated once
    # the final checkpoint is attached to the run and holds the algorithm state with its optimiser
    local = client.download_artifacts(run.info.run_id, f"checkpoint/{STATE_FILE}", str(workdir))
    state = torch.load(local, weights_only=False)
    assert state["loop"]["iteration"] == 5 and state["loop"]["env_steps"] == 5 * per_iteration
    assert state["loop"]["algorithm"]["updates"] == 5 and "state" in state["loop"]["algorithm"]["opt"]
    assert state["run_id"] == run.info.run_id


def _history(algorithm: str, overrides: dict, iterations: int) -> list[dict]:
    sweep = validate_sweep(
        {
            "name": "det",
            "tasks": ["mp3rl/PointReach-v0"],
            "seeds": [3],
            "algorithms": [{"algorithm": algorithm, "overrides": overrides}],
            "budget": {"env_steps": 10**9},
            "evaluation": {"every": 1, "episodes": 4},
            "resources": {"rollout_actors": 2, "envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 1.0},
        }
    )
    loop = TrialLoop(sweep.trials[0], TrialSettings.of(sweep.spec))
    try:
        out = []
        for _ in range(iterations):
            m = loop.step()
            out.append({k: v for k, v in m.items() if not k.startswith(("time/", "system/"))})
        return out
    finally:
        loop.close()


def test_same_seed_same_layout_same_history(ray_address):
    """MP3 (segment rollouts) on PointReach, 2 actors x 2 envs: two runs give identical metrics."""
    first = _history("mp3", {"num_samples": 16, "epochs": 2, "epochs_critic": 2}, 2)
    second = _history("mp3", {"num_samples": 16, "epochs": 2, "epochs_critic": 2}, 2)
    assert first == second
    assert first[-1]["env_steps"] > first[0]["env_steps"] > 0
    assert "eval/return" in first[0] and np.isfinite(first[0]["eval/return"])
    assert any(k.startswith(("loss/", "trust_region/")) for k in first[0])


def test_rollout_actors_start_while_the_learner_builds(ray_address, workdir):
    """The learner takes 6 s to build its algorithm: the trial's two rollout actors start meanwhile and have built
    their envs before it is done (they wait only for its policy), and the first iteration runs normally."""
    sweep = validate_sweep(
        {
            "name": "start-order",
            "tasks": ["mp3rl/PlatformTestLine-v0"],
            "seeds": [0],
            "algorithms": [
                {
                    "algorithm": "test-linear",
                    "overrides": {"num_samples": 40, "build_sleep_s": 6.0, "timeline_dir": str(workdir)},
                }
            ],
            "budget": {"env_steps": 40},
            "resources": {"rollout_actors": 2, "envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 0.5},
        }
    )
    loop = TrialLoop(sweep.trials[0], TrialSettings.of(sweep.spec))
    try:
        metrics = loop.step()
        learner_pid = loop.ray.get(loop.learner.describe.remote())["pid"]
        actor_pids = set(loop.ray.get([a.pid.remote() for a in loop.actors]))
    finally:
        loop.close()
    assert metrics["env_steps"] == 40
    events = [line.split() for line in (workdir / "timeline").read_text().splitlines()]
    built = max(float(t) for what, pid, t in events if what == "learner_built" and int(pid) == learner_pid)
    envs = {}
    for what, pid, t in events:
        if what == "env_built" and int(pid) in actor_pids:
            envs.setdefault(int(pid), []).append(float(t))
    # each actor's first two envs are its sampling envs (evaluation envs come later, at the first evaluation)
    assert set(envs) == actor_pids and all(len(v) >= 2 for v in envs.values())
    assert max(sorted(v)[1] for v in envs.values()) < built, (envs, built)
