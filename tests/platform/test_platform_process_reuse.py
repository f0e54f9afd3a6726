"""Process reuse (``resources.reuse_processes``): a trial run in a finished trial's processes gives exactly the
records it gives in fresh processes, in the trial loop and under Tune."""

from __future__ import annotations

import json
import mmap
import sys

import pytest
from platform_helpers import mlflow_client, runs_by_label, sweep_doc, write_sweep

from mp3rl.platform import cli
from mp3rl.platform.sweep_spec import validate_sweep
from mp3rl.platform.trial_loop import TrialLoop, TrialSettings


def _loop_spec(algorithm: str, seed: int, overrides: dict):
    sweep = validate_sweep(
        {
            "name": "reuse",
            "tasks": ["mp3rl/PointReach-v0"],
            "seeds": [seed],
            "algorithms": [{"algorithm": algorithm, "overrides": overrides}],
            "budget": {"env_steps": 10**9},
            "evaluation": {"every": 1, "episodes": 2},
            "resources": {"rollout_actors": 2, "envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 0.5},
        }
    )
    return sweep.trials[0], TrialSettings.of(sweep.spec)


def _run(loop: TrialLoop, iterations: int) -> list[dict]:
    records = [r for _ in range(iterations) for r in loop.step()] + loop.flush()
    return [{k: v for k, v in m.items() if not k.startswith(("time/", "system/"))} for _, m in records]


def _pids(loop: TrialLoop) -> list[int]:
    return [loop.ray.get(loop.learner.describe.remote())["pid"]] + loop.ray.get([a.pid.remote() for a in loop.actors])


def test_a_trial_in_reused_processes_equals_the_trial_in_fresh_ones(ray_address):
    """PPO (step sampling) runs first; then MP3 (segments) in PPO's learner and rollout actors, reset in place, then
    PPO again in the same processes. Each trial's records equal its records in fresh processes; the processes were
    indeed the same."""
    ppo = _loop_spec("ppo", 1, {"num_samples": 64, "epochs": 1, "epochs_critic": 1})
    mp3 = _loop_spec("mp3", 3, {"num_samples": 16, "epochs": 2, "epochs_critic": 2})

    fresh = TrialLoop(*mp3)
    try:
        expected = _run(fresh, 2)
    finally:
        fresh.close()

    first = TrialLoop(*ppo)
    try:
        expected_ppo = _run(first, 1)
        before = _pids(first)
        processes = first.detach()
    except BaseException:
        first.close()
        raise
    assert first.learner is None and first.actors == []  # detached: closing the loop no longer kills them
    first.close()
    second = TrialLoop(*mp3, processes=processes)
    try:
        assert second.reused and _pids(second) == before
        got = _run(second, 2)
        rss = second.memory()
        third = TrialLoop(*ppo, processes=second.detach())
    except BaseException:
        second.close()
        raise
    try:
        assert third.reused and _pids(third) == before
        got_ppo = _run(third, 1)
    finally:
        third.close()
    assert got == expected
    assert len(got) == 2 and all("eval/return" in m for m in got)
    assert all(v > 0 for v in rss.values())
    assert got_ppo == expected_ppo and "loss/policy" in got_ppo[0]


def test_a_dead_reused_rollout_actor_is_replaced_without_counting_a_restart(ray_address):
    spec = _loop_spec("ppo", 1, {"num_samples": 64, "epochs": 1, "epochs_critic": 1})
    first = TrialLoop(*spec)
    _run(first, 1)
    processes = first.detach()
    dead = processes.actors[1]
    first.ray.kill(dead, no_restart=True)
    second = TrialLoop(*spec, processes=processes)
    try:
        assert second.actors[1] is not dead and second.actors[0] is processes.actors[0]
        assert second.actor_restarts == 0
        assert _run(second, 1)[0]["rollout/actor_restarts"] == 0.0
    finally:
        second.close()


def test_a_sweep_reusing_processes_logs_what_fresh_processes_log(ray_address, workdir):
    """Three one-at-a-time trials under Tune: with reuse every trial's run records the same learner and rollout
    pids (layout.json) and the same metric histories as with ``reuse_processes: false``, where every pid differs."""
    histories, pids = {}, {}
    for reuse in (True, False):
        name = f"reuse-{str(reuse).lower()}"
        doc = sweep_doc(
            name,
            [{"algorithm": "test-linear", "overrides": {"num_samples": 20}}],
            seeds=3,
            env_steps=60,
            eval_every=1,
            resources={
                "rollout_actors": 1,
                "envs_per_actor": 2,
                "cpus_per_actor": 0.5,
                "learner_cpus": 0.5,
                "max_concurrent_trials": 1,
                "reuse_processes": reuse,
            },
        )
        assert cli.main(["sweep", str(write_sweep(workdir, doc))]) == 0
        client = mlflow_client(workdir)
        [runs] = runs_by_label(client, name).values()
        assert len(runs) == 3 and all(r.info.status == "FINISHED" for r in runs)
        histories[reuse], pids[reuse] = {}, []
        for run in runs:
            seed = run.data.tags["mp3rl.seed"]
            histories[reuse][seed] = {
                key: [(m.step, m.value) for m in sorted(client.get_metric_history(run.info.run_id, key), key=str)]
                for key in run.data.metrics
                if not key.startswith(("time/", "system/"))
            }
            layout = json.loads(open(client.download_artifacts(run.info.run_id, "layout.json", str(workdir))).read())
            pids[reuse].append((layout["driver_pid"], tuple(layout["rollout_pids"])))
    assert histories[True] == histories[False]
    assert len(set(pids[True])) == 1, pids[True]  # one trainable, one rollout actor, for all three trials
    assert len(set(pids[False])) == 3, pids[False]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="VmHWM and clear_refs are Linux's")
def test_peak_rss_restarts_at_the_current_rss():
    """A reused process reports the peak of its current trial: after 200 MiB were touched and freed, the peak
    stays up until :func:`reset_peak_rss`, then falls back near the current RSS (Linux VmHWM / clear_refs)."""
    import psutil

    from mp3rl.platform.rollout import peak_rss_mb, reset_peak_rss

    assert reset_peak_rss()  # on Linux it must work: a reused process would report its predecessors' peak
    # An anonymous mapping, not a bytearray: malloc may serve a bytearray from heap pages the (long-lived, xdist)
    # process already holds resident, so touching it need not raise the RSS nor freeing it lower it.
    block = mmap.mmap(-1, 200 * 2**20)
    for offset in range(0, len(block), mmap.PAGESIZE):
        block[offset] = 1  # touch every page
    high = peak_rss_mb()
    block.close()  # munmap: the pages leave the RSS now
    current = psutil.Process().memory_info().rss / 2**20
    assert high >= current + 150  # the freed block still counts in the peak
    assert reset_peak_rss()
    assert peak_rss_mb() < current + 20


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="malloc_trim is glibc's")
def test_the_driver_hands_freed_heap_back():
    """What the sweep driver's MemoryTrim callback calls: 200 MB of 2 KB blocks (glibc's heap, not pymalloc), freed
    but for every 50th, stay in the RSS until ``release_freed_memory`` returns them to the OS."""
    import psutil

    from mp3rl.platform.tune_callbacks import release_freed_memory

    def rss() -> float:
        return psutil.Process().memory_info().rss / 2**20

    blocks = [bytes(2000) + bytes([i % 256]) for i in range(100_000)]
    kept = blocks[::50]  # the survivors keep the heap from shrinking by itself
    del blocks
    held = rss()
    assert release_freed_memory()
    assert rss() < held - 100, (held, rss())
    assert len(kept) == 2000
