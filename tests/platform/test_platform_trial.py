"""The trial loop without Tune: a rollout actor SIGKILLed mid-sample, determinism, checkpoint contents."""

from __future__ import annotations

import os
import signal
import threading
from pathlib import Path

import numpy as np
import pytest
from platform_helpers import assert_clean_steps, mlflow_client, same_state, step_history

from mp3rl.platform.checkpoints import STATE_FILE, read_checkpoint
from mp3rl.platform.sweep_spec import validate_sweep
from mp3rl.platform.tracking import absolute_tracking_uri
from mp3rl.platform.trial import TrialSession
from mp3rl.platform.trial_loop import TrialLoop, TrialSettings


def _line_sweep(name: str, **evaluation):
    """A four-iteration trial of the test algorithm on the test line task (1 rollout actor x 2 envs, 40 decisions
    per iteration, evaluated after every iteration; ``evaluation``: more of that section's fields)."""
    return validate_sweep(
        {
            "name": name,
            "tasks": ["mp3rl/PlatformTestLine-v0"],
            "seeds": [0],
            "algorithms": [{"algorithm": "test-linear", "overrides": {"num_samples": 40}}],
            "budget": {"env_steps": 160},
            "evaluation": {"every": 1, "episodes": 2, **evaluation},
            "resources": {"rollout_actors": 1, "envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 0.5},
        }
    )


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
    local = client.download_artifacts(run.info.run_id, "checkpoint", str(workdir))
    assert (Path(local) / STATE_FILE).is_file()
    state = read_checkpoint(local)
    assert state["loop"]["iteration"] == 5 and state["loop"]["env_steps"] == 5 * per_iteration
    assert state["loop"]["algorithm"]["updates"] == 5 and "state" in state["loop"]["algorithm"]["opt"]
    assert state["run_id"] == run.info.run_id


def _history(algorithm: str, overrides: dict, iterations: int, overlap: bool = True) -> list[dict]:
    sweep = validate_sweep(
        {
            "name": "det",
            "tasks": ["mp3rl/PointReach-v0"],
            "seeds": [3],
            "algorithms": [{"algorithm": algorithm, "overrides": overrides}],
            "budget": {"env_steps": 10**9},
            "evaluation": {"every": 1, "episodes": 4, "overlap": overlap},
            "resources": {"rollout_actors": 2, "envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 1.0},
        }
    )
    loop = TrialLoop(sweep.trials[0], TrialSettings.of(sweep.spec))
    try:
        records = []
        for _ in range(iterations):
            records += loop.step()
        records += loop.flush()
        assert [step for step, _ in records] == [m["env_steps"] for _, m in records]
        return [{k: v for k, v in m.items() if not k.startswith(("time/", "system/"))} for _, m in records]
    finally:
        loop.close()


def test_same_seed_same_layout_same_history(ray_address):
    """MP3 (segment rollouts) on PointReach, 2 actors x 2 envs: two runs give identical metrics, and evaluating
    each iteration's policy overlapped with the next update gives the same records as evaluating it at once."""
    config = {"num_samples": 16, "epochs": 2, "epochs_critic": 2}
    first = _history("mp3", config, 3)
    second = _history("mp3", config, 3)
    assert first == second
    assert len(first) == 3 and first[-1]["env_steps"] > first[0]["env_steps"] > 0
    assert all("eval/return" in m and np.isfinite(m["eval/return"]) for m in first)
    assert any(k.startswith(("loss/", "trust_region/")) for k in first[0])
    assert _history("mp3", config, 3, overlap=False) == first


def test_evaluation_runs_while_the_learner_updates(ray_address, workdir):
    """With evaluation.overlap, iteration i's evaluation episodes run on the rollout actor during update i+1 (the
    learner sleeps 1 s per update); without it, between update i and update i+1. Timeline from the env and the
    learner (note_time)."""
    from mp3rl.platform.rollout import EVAL_STREAM, derived_seed

    def timeline(overlap: bool) -> tuple[dict[str, float], list[dict]]:
        folder = workdir / f"overlap-{overlap}"
        folder.mkdir()
        sweep = validate_sweep(
            {
                "name": "overlap",
                "tasks": ["mp3rl/PlatformTestLine-v0"],
                "seeds": [0],
                "algorithms": [
                    {
                        "algorithm": "test-linear",
                        "overrides": {
                            "num_samples": 40,
                            "update_sleep_s": 1.0,
                            "step_sleep_s": 0.01,
                            "timeline_dir": str(folder),
                        },
                    }
                ],
                "budget": {"env_steps": 120},
                "evaluation": {"every": 1, "episodes": 1, "overlap": overlap},
                "resources": {"rollout_actors": 1, "envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 0.5},
            }
        )
        loop = TrialLoop(sweep.trials[0], TrialSettings.of(sweep.spec))
        try:
            records = [r for _ in range(3) for r in loop.step()]
            assert loop.done and loop.held is None
        finally:
            loop.close()
        events: dict[str, list[float]] = {}
        for what, _, t in (line.split() for line in (folder / "timeline").read_text().splitlines()):
            events.setdefault(what, []).append(float(t))
        return events, [m for _, m in records]

    eval_seed = derived_seed(0, EVAL_STREAM, 0)
    for overlap in (True, False):
        events, records = timeline(overlap)
        assert [m["env_steps"] for m in records] == [40, 80, 120]
        assert all("eval/return" in m and m["time/eval_s"] > 0 for m in records)
        # every evaluation resets the one evaluation env with the same seed: the i-th reset is iteration i's
        resets, ends = events[f"reset_{eval_seed}"], events[f"end_{eval_seed}"]
        assert len(resets) == len(ends) == 3
        for i in (1, 2):  # evaluations of iterations 1 and 2 against update i+1
            start, end = events[f"update_start_{i + 1}"][0], events[f"update_end_{i + 1}"][0]
            during = resets[i - 1] < end and ends[i - 1] > start
            before = ends[i - 1] < start and resets[i - 1] > events[f"update_end_{i}"][0]
            assert (during, before) == ((True, False) if overlap else (False, True)), (overlap, i, events)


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
        [(_, metrics)] = loop.step()  # the budget is reached: evaluated at once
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


def test_a_checkpoint_keeps_the_iteration_awaiting_its_evaluation(ray_address, workdir):
    """Saved while iteration 2's evaluation is still to run (overlap), the trial continues in a new session from
    that checkpoint: the record of iteration 2 reaches MLflow once, with the evaluation of iteration 2's policy,
    equal to what a trial that never stopped and evaluated at once logged, and so are the records after it (the
    checkpoint holds the rollout actors' envs: the restored trial samples what the uninterrupted one did)."""

    uri = absolute_tracking_uri(None)
    held = _line_sweep("held", overlap=True)
    session = TrialSession("held", held.trials[0], TrialSettings.of(held.spec), uri)
    try:
        session.step()
        session.step()
        assert session.loop.held is not None and session.loop.held[0] == 80
        assert session.env_steps == 80 and session.latest_eval_step == 40  # what the console line says
        session.save(workdir / "ckpt")
    finally:
        session.close()
    client = mlflow_client(workdir)
    run_id = session.tracker.run_id
    assert step_history(client, run_id) == [40] and step_history(client, run_id, "eval/return") == [40]
    session = TrialSession("held", held.trials[0], TrialSettings.of(held.spec), uri)
    try:
        session.load(workdir / "ckpt")
        while not session.done:
            session.step()
    finally:
        session.close()
    assert session.tracker.run_id == run_id
    assert step_history(client, run_id) == step_history(client, run_id, "eval/return") == [40, 80, 120, 160]

    straight = _line_sweep("straight", overlap=False)
    session = TrialSession("straight", straight.trials[0], TrialSettings.of(straight.spec), uri)
    try:
        while not session.done:
            session.step()
    finally:
        session.close()

    def values(rid: str, key: str) -> list[float]:
        return [m.value for m in sorted(client.get_metric_history(rid, key), key=lambda m: m.step)]

    for key in ("eval/return", "eval/success_rate", "train/return", "train/updates"):
        assert values(run_id, key) == values(session.tracker.run_id, key), key
    assert client.get_run(run_id).data.tags["mp3rl.resume"] == "exact"


def test_a_checkpoint_without_actor_states_resumes_approximately_and_says_so(ray_address, workdir):
    """A checkpoint written before checkpoints held the rollout actors' states (here: the key removed) still
    continues, with fresh env seeds: the run is tagged mp3rl.resume=approximate, keeps the tag through later
    checkpoints, and the report's provenance warnings name it."""
    from mp3rl.analysis.loading import load_runs
    from mp3rl.analysis.provenance import mixing_warnings
    from mp3rl.platform import checkpoints

    sweep = _line_sweep("old-ckpt")
    uri = absolute_tracking_uri(None)
    session = TrialSession("old-ckpt", sweep.trials[0], TrialSettings.of(sweep.spec), uri)
    try:
        session.step()
        session.step()
        session.save(workdir / "ckpt")
    finally:
        session.close()
    state = checkpoints.read_checkpoint(workdir / "ckpt")
    del state["loop"]["actors"], state["loop"]["exact"]
    checkpoints.write_state(workdir / "ckpt", state)

    session = TrialSession("old-ckpt", sweep.trials[0], TrialSettings.of(sweep.spec), uri)
    try:
        session.load(workdir / "ckpt")
        assert session.loop.exact is False
        session.step()
        session.save(workdir / "later")
        assert checkpoints.read_checkpoint(workdir / "later")["loop"]["exact"] is False  # sticky
        while not session.done:
            session.step()
    finally:
        session.close()
    run = mlflow_client(workdir).get_run(session.tracker.run_id)
    assert run.info.status == "FINISHED" and run.data.tags["mp3rl.resume"] == "approximate"
    warnings = mixing_warnings(load_runs(["old-ckpt"], ["eval/return"], tracking_uri=uri).runs)
    assert any("approximate resume" in w for w in warnings), warnings


def test_the_learner_writes_its_state_on_the_drivers_node_and_sends_it_from_elsewhere(ray_address, workdir):
    """On the trial driver's node the learner writes its part of the checkpoint itself (a full replay buffer never
    crosses the object store); a learner on another node sends it through Ray. Both checkpoints read back the same."""
    from mp3rl.platform import checkpoints

    sweep = _line_sweep("learner-file")
    session = TrialSession("learner-file", sweep.trials[0], TrialSettings.of(sweep.spec), absolute_tracking_uri(None))
    try:
        session.step()
        session.save(workdir / "here")
        session.loop.learner_node = "another-node"
        session.save(workdir / "elsewhere")
    finally:
        session.close()
    assert (workdir / "here" / checkpoints.LEARNER_STATE_FILE).is_file()
    assert not (workdir / "elsewhere" / checkpoints.LEARNER_STATE_FILE).exists()
    here, elsewhere = (checkpoints.read_checkpoint(workdir / d) for d in ("here", "elsewhere"))
    assert same_state(here, elsewhere) and here["loop"]["algorithm"]


def test_a_rollout_actor_killed_before_its_first_batch_is_replaced_by_the_layout_query(ray_address):
    """The layout is read when the session opens, before any batch: a rollout actor killed by then is replaced (a
    fresh one, the same seeds) and the trial goes on as if it had not died."""
    from mp3rl.analysis.run_schema import is_measurement

    def records(kill: bool) -> list:
        sweep = _line_sweep("early-kill")
        loop = TrialLoop(sweep.trials[0], TrialSettings.of(sweep.spec), None)
        try:
            victim = loop.ray.get(loop.actors[0].pid.remote())
            if kill:
                os.kill(victim, signal.SIGKILL)
            layout = loop.layout()
            assert (layout["rollout_pids"][0] != victim) == kill
            out = [r for _ in range(2) for r in loop.step()]
        finally:
            loop.close()
        return [(step, {k: v for k, v in m.items() if not is_measurement(k)}) for step, m in out]

    assert records(kill=True) == records(kill=False)


def test_a_session_that_fails_to_open_kills_its_processes_and_fails_its_run(ray_address, workdir, monkeypatch):
    """A session whose opening fails after its processes started (here: the layout query) kills them, so that they
    do not hold the trial's placement-group bundles against the retry, and marks its MLflow run FAILED."""
    from ray.exceptions import RayActorError

    started = []

    def layout(loop):
        started.append((loop.learner, list(loop.actors)))
        raise RuntimeError("no layout")

    monkeypatch.setattr(TrialLoop, "layout", layout)
    sweep = _line_sweep("open-fail")
    with pytest.raises(RuntimeError, match="no layout"):
        TrialSession("open-fail", sweep.trials[0], TrialSettings.of(sweep.spec), absolute_tracking_uri(None))
    [(learner, actors)] = started
    import ray

    for handle, call in [(learner, "describe"), *((a, "pid") for a in actors)]:
        with pytest.raises(RayActorError):
            ray.get(getattr(handle, call).remote(), timeout=60)
    [run] = mlflow_client(workdir).search_runs(
        [mlflow_client(workdir).get_experiment_by_name("open-fail").experiment_id]
    )
    assert run.info.status == "FAILED" and "no layout" in run.data.tags.get("mp3rl.error", "")
