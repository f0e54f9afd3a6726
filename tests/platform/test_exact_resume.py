"""Exact resume through Ray: a trial interrupted and continued logs the uninterrupted trial's history, bit for bit.

Differential, equality not closeness: the same trial runs once calmly and once interrupted — a rollout actor
SIGKILLed while it samples (the trial re-samples its batch on a replacement), the trial's processes all dropped
after a checkpoint as when its driver dies (a new session continues from the checkpoint, as ``mp3rl train`` run
again and a Tune retry do), the learner SIGKILLed during an update (the attempt fails; the next continues from the
newest checkpoint) — and every logged metric at every step must be equal, except the measurements of the run itself
(:func:`mp3rl.analysis.run_schema.is_measurement`: timings, memory, restart counts). Batches end mid-episode, so a
checkpoint holds episodes in progress.
"""

from __future__ import annotations

import os
import signal
import threading

import pytest
from platform_helpers import mlflow_client
from ray.exceptions import RayActorError

from mp3rl.analysis.run_schema import RESUME_EXACT, RESUME_TAG, is_measurement
from mp3rl.platform.sweep_spec import validate_sweep
from mp3rl.platform.tracking import absolute_tracking_uri
from mp3rl.platform.trial import TrialSession
from mp3rl.platform.trial_loop import TrialSettings


def _sweep(name: str, algorithm: str, task: str, overrides: dict, env_steps: int):
    return validate_sweep(
        {
            "name": name,
            "tasks": [task],
            "seeds": [3],
            "algorithms": [{"algorithm": algorithm, "overrides": overrides}],
            "budget": {"env_steps": env_steps},
            "evaluation": {"every": 1, "episodes": 2},
            "resources": {"rollout_actors": 2, "envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 0.5},
        }
    )


def _session(sweep) -> TrialSession:
    return TrialSession(sweep.spec.name, sweep.trials[0], TrialSettings.of(sweep.spec), absolute_tracking_uri(None))


def histories(client, run_id: str) -> dict[str, list[tuple[int, float]]]:
    """Every metric of the run but the measurements: ``{key: [(step, value), ...]}`` in step order."""
    keys = sorted(k for k in client.get_run(run_id).data.metrics if not is_measurement(k))
    return {k: sorted((m.step, m.value) for m in client.get_metric_history(run_id, k)) for k in keys}


def _kill_soon(pid: int, delay_s: float) -> threading.Timer:
    timer = threading.Timer(delay_s, os.kill, (pid, signal.SIGKILL))
    timer.start()
    return timer


def run_calm(sweep) -> str:
    session = _session(sweep)
    try:
        while not session.done:
            session.step()
    finally:
        session.close()
    return session.tracker.run_id


def run_interrupted(sweep, checkpoint_dir, actor_kill_delay_s: float, learner_kill_delay_s: float) -> str:
    """Iteration 1; a rollout actor killed during iteration 2; checkpoint; iteration 3 logged; every process
    dropped (a dead driver). A new session continues from the checkpoint, checkpoints every iteration, and its
    learner is killed during an update: a third session continues from the newest checkpoint to the end."""
    first = _session(sweep)
    try:
        first.step()
        victim = first.loop.ray.get(first.loop.actors[1].pid.remote())
        timer = _kill_soon(victim, actor_kill_delay_s)
        first.step()
        timer.join()
        first.save(checkpoint_dir / "a")
        first.step()  # logged by the attempt that then "dies": the next one must log the same values after it
        assert first.loop.actor_restarts >= 1
    finally:
        first.close()

    second = _session(sweep)
    newest = checkpoint_dir / "a"
    try:
        second.load(newest)
        second.step()
        newest = checkpoint_dir / "b"
        second.save(newest)
        learner_pid = second.loop.ray.get(second.loop.learner.describe.remote())["pid"]
        timer = _kill_soon(learner_pid, learner_kill_delay_s)
        killed = False
        try:
            while not second.done:  # until the kill lands (an update in flight or the next call to the learner)
                second.step()
                path = checkpoint_dir / f"c{second.loop.iteration}"
                second.save(path)
                newest = path
        except RayActorError:
            killed = True
        timer.join()
        assert killed, "the learner was not killed before the trial ended: give it a shorter delay"
        second.fail(RuntimeError("learner killed"))
    finally:
        second.close()

    third = _session(sweep)
    try:
        third.load(newest)
        while not third.done:
            third.step()
    finally:
        third.close()
    assert first.tracker.run_id == second.tracker.run_id == third.tracker.run_id
    return third.tracker.run_id


# (algorithm, task, overrides, env steps): 5 iterations of 4 envs, batches ending mid-episode
CI_CASES = [
    # 150 decisions per env per batch, 200-step episodes
    ("ppo", "mp3rl/Reacher5dSparse-v0", {"num_samples": 600, "num_minibatches": 4}, 3000),
]
FULL_CASES = [
    # k = 25 on 100-step episodes: 4 segments per episode, 3 per batch
    ("mp3", "mp3rl/BoxPushingDense-v0", {"num_samples": 12, "num_minibatches": 2}, 5 * 12 * 25),
    ("mp3-bb", "mp3rl/Reacher5dSparse-v0", {"num_samples": 4}, 5 * 4 * 200),
    (
        "sac",
        "mp3rl/Reacher5d-v0",
        {"learning_starts": 200, "batch_size": 64, "num_samples": 120, "updates_per_iteration": 20},
        5 * 120,
    ),
    ("mp3", "mp3rl/MetaWorld-reach-v3", {"num_samples": 12, "num_minibatches": 2}, 6 * 12 * 100),  # k = 100
    ("ppo", "mp3rl/MetaWorld-drawer-close-v3", {"num_samples": 600, "num_minibatches": 4}, 3000),
    ("ndp", "mp3rl/Reacher5d-v0", {"num_samples": 120, "num_minibatches": 2}, 5 * 120 * 5),
    ("es", "mp3rl/Reacher5d-v0", {"num_samples": 8}, 5 * 8 * 200),
    ("cmore", "mp3rl/Reacher5d-v0", {"num_samples": 8}, 5 * 8 * 200),
    ("trpl", "mp3rl/Reacher5d-v0", {"num_samples": 600, "num_minibatches": 4}, 3000),
    ("mp3-ppo", "mp3rl/BoxPushingDense-v0", {"num_samples": 12, "num_minibatches": 2}, 5 * 12 * 25),
    ("mp3-bb-ppo", "mp3rl/BoxPushingTemporalSparse-v0", {"num_samples": 4}, 5 * 4 * 100),
    (
        "sac",
        "mp3rl/MetaWorld-button-press-v3",
        {"learning_starts": 200, "batch_size": 64, "num_samples": 120, "updates_per_iteration": 20},
        600,
    ),
    ("mp3", "mp3rl/TableTennisGoalSwitch-v0", {"num_samples": 8, "num_minibatches": 2}, None),
]


def _check(algorithm, task, overrides, env_steps, tmp_path, name):
    if env_steps is None:
        env_steps = 5 * overrides["num_samples"] * 50
    calm = run_calm(_sweep(f"{name}-calm", algorithm, task, overrides, env_steps))
    interrupted = run_interrupted(_sweep(f"{name}-chaos", algorithm, task, overrides, env_steps), tmp_path, 0.2, 0.3)
    client = mlflow_client(tmp_path)
    expected, got = histories(client, calm), histories(client, interrupted)
    assert got.keys() == expected.keys()
    diverged = [k for k in expected if got[k] != expected[k]]
    assert not diverged, f"{diverged[:5]}: first {expected[diverged[0]][:3]} vs {got[diverged[0]][:3]}"
    assert len(expected["env_steps"]) == len(set(s for s, _ in expected["env_steps"])) >= 5
    run = client.get_run(interrupted)
    assert run.info.status == "FINISHED" and run.data.tags[RESUME_TAG] == RESUME_EXACT
    assert run.data.metrics["rollout/actor_restarts"] >= 1 or run.data.tags.get("mp3rl.restored_iteration")


@pytest.mark.parametrize(("algorithm", "task", "overrides", "env_steps"), CI_CASES, ids=lambda v: str(v)[:24])
def test_interrupted_trial_logs_the_uninterrupted_history(ray_address, workdir, algorithm, task, overrides, env_steps):
    _check(algorithm, task, overrides, env_steps, workdir, algorithm)


@pytest.mark.full
@pytest.mark.parametrize(("algorithm", "task", "overrides", "env_steps"), FULL_CASES, ids=lambda v: str(v)[:24])
def test_interrupted_trial_logs_the_uninterrupted_history_full(
    ray_address, workdir, algorithm, task, overrides, env_steps
):
    _check(algorithm, task, overrides, env_steps, workdir, algorithm)
