"""``mp3rl bench checkpoint``: what exact resume costs — checkpoint size, save and restore time beside the
iteration time, per method at its paper preset.

Per case, a trial (1 rollout actor x 8 envs, the sweep defaults) runs ``--iterations`` iterations on the
benchmark's own local Ray, then:

* ``capture``: the rollout actor's :meth:`~mp3rl.algorithms.sampling.RolloutWorker.state` (taken after every batch,
  so paid by every iteration whether it checkpoints or not), timed in a worker built in this process;
* ``save``: :meth:`~mp3rl.platform.trial.TrialSession.save` (the learner's state, every actor state, counters, the
  file written), median of three; ``size``: the state file;
* ``restore``: :meth:`~mp3rl.platform.trial.TrialSession.load` in a new session (the learner and the actor load
  their states);
* ``iteration``: the median iteration time (``time/iteration_s``) of the run.

``save / iteration`` is the cost of ``checkpoint.every: 1``. SAC's replay buffer grows with the run: its row is
taken at the fill the run reached, and one more row times the same save once the learner's buffer is full
(``buffer_size`` transitions of the task's shapes, synthetic values; checkpoint folders rotated as in a run)
against the same iteration time.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from mp3rl.platform.bench import figure

CASES = [
    ("ppo", "mp3rl/Reacher5dSparse-v0", {}),
    ("mp3", "mp3rl/BoxPushingDense-v0", {}),
    ("mp3-bb", "mp3rl/Reacher5dSparse-v0", {}),
    ("sac", "mp3rl/Reacher5d-v0", {"learning_starts": 1000}),
    ("mp3-bb", "mp3rl/MetaWorld-drawer-close-v3", {}),
    ("ppo", "mp3rl/MetaWorld-reach-v3", {}),
]


def _sweep(name: str, algorithm: str, task: str, overrides: dict, iterations: int):
    from mp3rl.platform import algorithm_catalog
    from mp3rl.platform.sweep_spec import validate_sweep

    resolved = algorithm_catalog.resolve(algorithm, task, overrides)
    return validate_sweep(
        {
            "name": name,
            "tasks": [task],
            "seeds": [0],
            "algorithms": [{"algorithm": algorithm, "overrides": overrides}],
            "budget": {"env_steps": 10**9},
            "evaluation": {"every": iterations, "episodes": 2},
        }
    ), resolved


def capture_seconds(algorithm: str, task: str, overrides: dict) -> float:
    """Median time of one :meth:`RolloutWorker.state` of an 8-env worker after a batch (in this process)."""
    from mp3rl.algorithms.sampling import RolloutWorker
    from mp3rl.platform import algorithm_catalog

    resolved = algorithm_catalog.resolve(algorithm, task, overrides)
    algo = resolved.build(0)
    worker = RolloutWorker(task, resolved.env_kwargs, algo.sample_kind, 8, 0, 0, algo.make_policy(), None)
    worker.sample(algo.policy_weights(), 0, 3, 8)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        worker.state()
        times.append(time.perf_counter() - t0)
    worker.close()
    return statistics.median(times)


def measure(algorithm: str, task: str, overrides: dict, iterations: int, scratch: Path) -> dict[str, float]:
    from mp3rl.analysis import run_schema as schema
    from mp3rl.platform.trial import TrialSession
    from mp3rl.platform.trial_loop import TrialSettings

    name = f"ckpt-{algorithm}-{task.split('/')[1]}"
    sweep, _ = _sweep(name, algorithm, task, overrides, iterations)
    uri = f"sqlite:///{scratch / 'mlflow.db'}"
    settings = TrialSettings.of(sweep.spec)
    session = TrialSession(name, sweep.trials[0], settings, uri)
    try:
        times = [session.step()[schema.ITERATION_TIME_METRIC] for _ in range(iterations)]
        saves = []
        for i in range(3):
            t0 = time.perf_counter()
            session.save(scratch / name / str(i))
            saves.append(time.perf_counter() - t0)
        full = full_buffer_save(session, scratch / f"{name}-full") if algorithm == "sac" else None
    finally:
        session.close()
    restored = TrialSession(name, sweep.trials[0], settings, uri)
    try:
        t0 = time.perf_counter()
        restored.load(scratch / name / "0")
        restore_s = time.perf_counter() - t0
    finally:
        restored.close()
    row = {
        "iteration_s": statistics.median(times[1:] or times),
        "save_s": statistics.median(saves),
        "restore_s": restore_s,
        "size_mb": sum(f.stat().st_size for f in (scratch / name / "0").iterdir()) / 2**20,
        "capture_s": capture_seconds(algorithm, task, overrides),
    }
    if full is not None:
        row["full_buffer"] = full
    return row


def _fill_replay_buffer(learner: Any) -> int:
    """(Runs in the learner actor.) Fill SAC's replay buffer to its capacity with synthetic transitions of the
    task's shapes; returns the capacity."""
    import numpy as np

    buffer = learner.algorithm.buffer
    rng = np.random.default_rng(0)
    for key in ("obs", "actions", "rewards", "next_obs"):
        array = getattr(buffer, key)
        array[...] = rng.standard_normal(array.shape, dtype=np.float32)
    buffer.size, buffer.pos = buffer.capacity, 0
    return int(buffer.capacity)


def full_buffer_save(session: Any, directory: Path, keep: int = 2) -> dict[str, float]:
    """Size and save time of the trial's checkpoint once SAC's replay buffer holds ``buffer_size`` transitions:
    the path of every save (the learner's state, the actor states, the files), as a run at ``checkpoint.every: 1``
    pays it: six saves into checkpoint folders rotated to the newest ``keep`` (the default), median of the last
    four. (A fresh 0.2 GB file costs the filesystem more than one whose predecessor was deleted; Tune's copy of the
    folder to its storage is not counted.)"""
    from mp3rl.platform import checkpoints

    n = session.loop.ray.get(session.loop.learner.__ray_call__.remote(_fill_replay_buffer))
    saves, kept = [], []
    for i in range(6):
        folder = directory / checkpoints.folder_name(i + 1)
        t0 = time.perf_counter()
        session.save(folder)
        saves.append(time.perf_counter() - t0)
        kept.append(folder)
        checkpoints.keep_newest(kept, keep)
    size = sum(f.stat().st_size for f in kept[-1].iterdir()) / 2**20
    return {"transitions": n, "size_mb": size, "save_s": statistics.median(saves[2:])}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mp3rl bench checkpoint", description=__doc__.split("\n\n")[0])
    parser.add_argument("--iterations", type=int, default=3, help="iterations per case before saving (default 3)")
    parser.add_argument("--only", default=None, help="comma-separated algorithms to run (default: every case)")
    args = parser.parse_args(argv)
    if args.iterations < 1:
        parser.error("--iterations must be >= 1")
    import ray

    ray.init(address="local", include_dashboard=False, logging_level="WARNING")
    only = set(args.only.split(",")) if args.only else None
    rows = []
    try:
        with tempfile.TemporaryDirectory(prefix="mp3rl-ckpt-bench-") as tmp:
            for algorithm, task, overrides in CASES:
                if only is not None and algorithm not in only:
                    continue
                print(f"{algorithm} on {task} ...", flush=True)
                rows.append((algorithm, task, measure(algorithm, task, overrides, args.iterations, Path(tmp))))
    finally:
        ray.shutdown()
    header = f"{'method':<8} {'task':<32} {'iter s':>7} {'save s':>7} {'save/iter':>9} {'restore s':>9}"
    print("\n" + header + f" {'size MB':>8} {'capture ms':>10} {'capture/iter':>12}")
    worst = 0.0
    for algorithm, task, r in rows:
        share, capture_share = r["save_s"] / r["iteration_s"], r["capture_s"] / r["iteration_s"]
        worst = max(worst, share)
        print(
            f"{algorithm:<8} {task:<32} {r['iteration_s']:>7.2f} {r['save_s']:>7.3f} {share:>8.1%} "
            f"{r['restore_s']:>9.2f} {r['size_mb']:>8.2f} {1e3 * r['capture_s']:>10.1f} {capture_share:>11.2%}"
        )
        figure(f"checkpoint_save_share_{algorithm}_{task.split('/')[1]}", share, "fraction")
        full = r.get("full_buffer")
        if full:
            print(
                f"{'':<8} {'  full buffer, ' + format(full['transitions'], ',') + ' transitions':<32} "
                f"{'':>7} {full['save_s']:>7.3f} {full['save_s'] / r['iteration_s']:>8.1%} {'':>9} "
                f"{full['size_mb']:>8.1f}"
            )
    figure("checkpoint_worst_save_share", worst, "fraction")
    return 0


if __name__ == "__main__":
    sys.exit(main())
