"""``mp3rl bench rollout``: segment-rollout throughput of 1 and 2 rollout actors, and memory during the demo sweep.

Throughput (env steps/s, wall clock) on an MP task with segment rollouts (MP3, replanning every k steps):

* ``single process``: the same M envs and the same actor-side policy stepped in a plain loop in this process (act,
  step, reset) - the env cost without the platform;
* ``1 actor``: one Ray rollout actor with M envs, ``sample`` called from this driver, batches fetched (``ray.get``)
  as the trial loop does;
* ``2 actors``: two such actors (2 x M envs) sampling in parallel.

Reported: the 2-vs-1 actor speed-up (target >= 1.7x on 2 cores) and the platform overhead per env step of 1 actor
over the single-process loop (target <= 15%).

Step-based sampling (``--step-based``, also in the default run; ``--step-only`` runs just it): the rollout worker's
``sample()`` (``mp3rl.algorithms.sampling.RolloutWorker``, PPO's actor-side policy, M envs of
``mp3rl/Reacher5d-v0``) against the bare env loop on other M envs of the same task (each stepped in a plain loop
with uniform random in-bound actions, reset when done), as env steps per CPU second of this process
(``time.process_time``: the machine is shared) in interleaved rounds, median; printed as the ratio worker / bare
(target >= 75%).

Memory (``--memory``, the default; ``--skip-memory`` leaves it out): runs ``sweeps/demo.yaml`` in a temporary
folder, samples the memory (PSS) of this process and all its descendants (Ray's GCS, raylet, workers, the
trials' actors) every 0.5 s, and prints the peak of the whole tree, the tree's memory after each finished trial (it
must not grow with finished trials), and each trial's peak RSS of its driver, learner and rollout actors (logged by
the trials as ``system/peak_rss_mb_*``).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from ray.tune import Callback

from mp3rl.platform.bench import figure


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mp3rl bench rollout", description=__doc__.splitlines()[0])
    p.add_argument("--task", default="mp3rl/Reacher5dSparse-v0", help="MP task (default sparse Reacher5d)")
    p.add_argument("--algorithm", default="mp3", help="algorithm whose policy and segments are used (mp3)")
    p.add_argument("--envs", type=int, default=8, help="envs per actor M (8)")
    p.add_argument("--decisions", type=int, default=32, help="decisions per env per sample call (32)")
    p.add_argument("--repeats", type=int, default=5, help="timed sample calls per setting (5; first is warm-up)")
    p.add_argument("--skip-memory", action="store_true", help="leave out the demo-sweep memory measurement")
    p.add_argument("--step-only", action="store_true", help="run only the step-based sampling measurement")
    p.add_argument("--step-task", default="mp3rl/Reacher5d-v0", help="task of the step-based measurement")
    p.add_argument("--step-algorithm", default="ppo", help="algorithm of the step-based measurement (ppo)")
    p.add_argument("--step-decisions", type=int, default=250, help="env steps per env per step-based round (250)")
    p.add_argument("--step-rounds", type=int, default=7, help="step-based rounds (7; first is warm-up)")
    p.add_argument(
        "--memory-budget",
        type=int,
        default=None,
        help="env steps per trial of the demo sweep for the memory run (default: the file's budget)",
    )
    return p


def _policy_and_kwargs(algorithm: str, task: str):
    """(``algorithm``'s preset for ``task`` built with seed 0, its actor-side policy holding the algorithm's weights,
    the env kwargs of the task's variant the algorithm acts on)."""
    from mp3rl.platform import algorithm_catalog

    resolved = algorithm_catalog.resolve(algorithm, task)
    algo = resolved.build(0)
    policy = algo.make_policy()
    policy.load_weights(algo.policy_weights())
    return algo, policy, resolved.env_kwargs


class _SingleProcessLoop:
    """The same M envs and policy stepped in a plain act / step / reset loop in this process; the M envs' segments
    go through ``step_segments`` as the rollout worker's do (lockstep where they can), so the comparison with an
    actor isolates the platform's cost."""

    def __init__(self, task, kwargs, policy, envs: int):
        from mp3rl.envs import make

        self.policy = policy
        self.envs = [make(task, **kwargs) for _ in range(envs)]
        self.obs = np.stack([e.reset(seed=i)[0] for i, e in enumerate(self.envs)])

    def run(self, decisions: int) -> int:
        try:
            from mp3rl.envs.segment_batch import step_segments
        except ImportError:  # a revision before lockstep tracking (bench paired --base): one env at a time

            def step_segments(envs, actions):
                return [env.step(a) for env, a in zip(envs, actions)]

        steps = 0
        for _ in range(decisions):
            actions, _ = self.policy.act(self.obs, deterministic=False)
            for i, (o, _, term, trunc, info) in enumerate(step_segments(self.envs, actions)):
                steps += int(info.get("segment_length", 1))
                self.obs[i] = self.envs[i].reset()[0] if (term or trunc) else o
        return steps


def _plain_process_rate(job: tuple) -> float:
    """Median env steps/s of the single-process loop run in a fresh process (the machine's own scaling)."""
    import torch

    torch.set_num_threads(1)
    algorithm, task, envs, decisions, repeats = job
    _, policy, kwargs = _policy_and_kwargs(algorithm, task)
    loop = _SingleProcessLoop(task, kwargs, policy, envs)
    rates = [_timed(lambda: loop.run(decisions)) for _ in range(repeats)]
    return float(np.median(rates[1:]))


def hardware_scaling(args) -> float:
    """Total env steps/s of 2 plain processes (no Ray) over 1: the ceiling any 2-actor speed-up can reach here."""
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    job = (args.algorithm, args.task, args.envs, args.decisions, args.repeats)
    with ctx.Pool(1) as pool:
        one = sum(pool.map(_plain_process_rate, [job]))
    with ctx.Pool(2) as pool:
        two = sum(pool.map(_plain_process_rate, [job, job]))
    return two / one


def _timed(fn) -> float:
    t0 = time.perf_counter()
    steps = fn()
    return steps / (time.perf_counter() - t0)


def throughput(args) -> None:
    """Env steps/s of the three settings, measured in interleaved rounds (the median of each) so that a change of
    background load hits all three alike."""
    import ray

    from mp3rl.platform.rollout import RolloutWorker

    algo, policy, kwargs = _policy_and_kwargs(args.algorithm, args.task)
    kind = algo.sample_kind.value
    print(
        f"task {args.task}, {args.algorithm} ({kind}), env kwargs {kwargs}, M = {args.envs} envs per actor, "
        f"{args.decisions} decisions per env per call, median of {args.repeats - 1} interleaved rounds"
    )
    started = not ray.is_initialized()
    if started:
        ray.init(
            num_cpus=max(2, os.cpu_count() or 2), include_dashboard=False, log_to_driver=False, logging_level="WARNING"
        )
    try:
        loop = _SingleProcessLoop(args.task, kwargs, policy, args.envs)
        actors = [
            ray.remote(RolloutWorker).options(num_cpus=1).remote(args.task, kwargs, kind, args.envs, j, 0, policy, 1)
            for j in range(2)
        ]
        ray.get([a.pid.remote() for a in actors])
        weights_ref = ray.put(algo.policy_weights())

        def sample(n: int) -> int:
            out = [
                a.sample.options(num_returns=2).remote(weights_ref, 0, args.decisions, n * args.envs)
                for a in actors[:n]
            ]
            ray.get([o[0] for o in out])  # the batches reach the driver, as in a trial (to the learner there)
            return sum(st["env_steps"] for st in ray.get([o[1] for o in out]))

        rates: dict[str, list[float]] = {"base": [], "one": [], "two": []}
        for r in range(args.repeats):
            base, one, two = (
                _timed(lambda: loop.run(args.decisions)),
                _timed(lambda: sample(1)),
                _timed(lambda: sample(2)),
            )
            if r:  # the first round warms up (imports, first policy call, caches)
                rates["base"].append(base), rates["one"].append(one), rates["two"].append(two)
        for a in actors:
            ray.kill(a)
    finally:
        if started:
            ray.shutdown()
    base, one, two = (float(np.median(rates[k])) for k in ("base", "one", "two"))
    overhead = (1.0 / one - 1.0 / base) / (1.0 / base)
    print(f"  single process loop : {base:10,.0f} env steps/s")
    print(
        f"  1 rollout actor     : {one:10,.0f} env steps/s   platform overhead per step {overhead * 100:+.1f}% "
        f"(target <= 15%)"
    )
    print(f"  2 rollout actors    : {two:10,.0f} env steps/s   speed-up over 1 actor {two / one:.2f}x (target >= 1.7x)")
    figure("rollout.single_process_steps_per_s", base, "steps/s")
    figure("rollout.one_actor_steps_per_s", one, "steps/s")
    figure("rollout.two_actors_steps_per_s", two, "steps/s")
    figure("rollout.two_over_one_actor", two / one, "ratio")
    print(
        f"  control: 2 plain processes (no Ray) vs 1 on this machine: {hardware_scaling(args):.2f}x "
        f"(the most 2 actors can gain here; load average now {os.getloadavg()[0]:.1f})"
    )


def step_sampling(args) -> dict[str, float]:
    """Step-based sampling rate of the rollout worker vs the bare env loop (env steps per CPU second, interleaved
    rounds, median of all but the first); prints both and their ratio, returns ``{"bare", "worker", "ratio"}``."""
    from mp3rl.algorithms.sampling import RolloutWorker, make_env

    algo, policy, kwargs = _policy_and_kwargs(args.step_algorithm, args.step_task)
    worker = RolloutWorker(args.step_task, kwargs, algo.sample_kind.value, args.envs, 0, 0, policy, 1)
    weights = algo.policy_weights()
    envs = [make_env(args.step_task, kwargs) for _ in range(args.envs)]
    for i, env in enumerate(envs):
        env.reset(seed=1000 + i)
    space = envs[0].action_space
    low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    rng = np.random.default_rng(0)
    T, M = args.step_decisions, args.envs

    def bare() -> float:
        t0 = time.process_time()
        for _ in range(T):
            actions = rng.uniform(low, high, (M, low.shape[0]))
            for i, env in enumerate(envs):
                _, _, term, trunc, _ = env.step(actions[i])
                if term or trunc:
                    env.reset()
        return T * M / (time.process_time() - t0)

    def sample() -> float:
        t0 = time.process_time()
        _, stats = worker.sample(weights, 0, T, M)
        return stats["env_steps"] / (time.process_time() - t0)

    rates: dict[str, list[float]] = {"bare": [], "worker": []}
    for r in range(args.step_rounds):
        b, w = bare(), sample()
        if r:
            rates["bare"].append(b), rates["worker"].append(w)
    worker.close()
    for env in envs:
        env.close()
    b, w = float(np.median(rates["bare"])), float(np.median(rates["worker"]))
    print(
        f"step-based sampling, {args.step_task}, {args.step_algorithm} policy, M = {M} envs, {T} steps per env per "
        f"round, median of {args.step_rounds - 1} interleaved rounds, env steps per CPU second of this process:"
    )
    print(f"  bare env loop (random in-bound actions): {b:10,.0f}")
    print(f"  RolloutWorker.sample (policy included)  : {w:10,.0f}   ratio {w / b:.2f} (target >= 0.75)")
    figure("rollout.step.bare_steps_per_s", b, "steps/s")
    figure("rollout.step.worker_steps_per_s", w, "steps/s")
    figure("rollout.step.worker_over_bare", w / b, "ratio")
    return {"bare": b, "worker": w, "ratio": w / b}


class _TreeSampler(threading.Thread):
    """Samples the total PSS (proportional set size) of this process and all descendants every ``period_s``."""

    def __init__(self, period_s: float = 0.5):
        super().__init__(daemon=True)
        import psutil

        self.psutil, self.period_s = psutil, period_s
        self.peak_mb = 0.0
        self.current_mb = 0.0
        self.stop_flag = threading.Event()

    def total_mb(self) -> float:
        me = self.psutil.Process()
        total = 0
        for proc in [me, *me.children(recursive=True)]:
            try:
                # PSS splits shared pages (Ray's object store, shared libraries) among the processes mapping them,
                # so the sum is the tree's real footprint; RSS would count them once per process
                total += proc.memory_full_info().pss
            except (self.psutil.NoSuchProcess, self.psutil.AccessDenied, AttributeError):
                pass
        return total / 2**20

    def run(self) -> None:
        while not self.stop_flag.is_set():
            self.current_mb = self.total_mb()
            self.peak_mb = max(self.peak_mb, self.current_mb)
            time.sleep(self.period_s)


_MEMORY: dict = {"sampler": None, "after_trials": []}


class _TrialMemory(Callback):
    """Records the process tree's RSS whenever a trial finishes (module level: Tune pickles it by reference)."""

    def on_trial_complete(self, iteration, trials, trial, **info):
        if _MEMORY["sampler"] is not None:
            _MEMORY["after_trials"].append(_MEMORY["sampler"].total_mb())


def memory(args) -> None:
    import ray
    import yaml

    from mp3rl.platform.cli import DEMO_SWEEP
    from mp3rl.platform.sweep_spec import validate_sweep
    from mp3rl.platform.tracking import runs_of
    from mp3rl.platform.tune_sweep import run_sweep

    doc = yaml.safe_load(DEMO_SWEEP.read_text())
    if args.memory_budget:
        doc["budget"]["env_steps"] = args.memory_budget
        doc["estimate"] = {}
    with tempfile.TemporaryDirectory(prefix="mp3rl-bench-") as tmp:
        doc["tracking_uri"] = f"sqlite:///{Path(tmp) / 'mlflow.db'}"
        doc["storage_path"] = str(Path(tmp) / "runs")
        sweep = validate_sweep(doc)
        sampler = _TreeSampler()
        sampler.start()
        _MEMORY["sampler"], _MEMORY["after_trials"] = sampler, []
        t0 = time.perf_counter()
        try:
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
            summary = run_sweep(sweep, extra_callbacks=[_TrialMemory()])
        finally:
            sampler.stop_flag.set()
            sampler.join()
            ray.shutdown()
        after_trials = _MEMORY["after_trials"]
        wall = time.perf_counter() - t0
        print(
            f"demo sweep ({len(sweep.trials)} trials x {sweep.spec.budget.env_steps:,} env steps): "
            f"{summary['finished']} finished, {summary['failed']} failed in {wall:.0f} s"
        )
        print(
            f"  peak memory (PSS) of the whole process tree (driver + Ray + trials): {sampler.peak_mb:,.0f} MB "
            f"(target <= 4 GB)"
        )
        figure("rollout.memory.peak_tree_pss_mb", sampler.peak_mb, "MB")
        print(
            "  tree PSS when each trial finished (must not grow with finished trials): "
            + ", ".join(f"{m:,.0f}" for m in after_trials)
            + " MB"
        )
        print("  per trial peak RSS (MB): driver / learner / rollout actors (8 envs each, target <= 600 MB)")
        for run in sorted(runs_of(doc["tracking_uri"], sweep.spec.name), key=lambda r: r.info.run_name):
            m = run.data.metrics
            actors = [v for k, v in sorted(m.items()) if k.startswith("system/peak_rss_mb_rollout")]
            print(
                f"    {run.info.run_name:45s} {m.get('system/peak_rss_mb_driver', float('nan')):6.0f} / "
                f"{m.get('system/peak_rss_mb_learner', float('nan')):6.0f} / " + ", ".join(f"{v:.0f}" for v in actors)
            )


def main(argv: list[str] | None = None) -> None:
    import torch

    torch.set_num_threads(1)
    args = _parser().parse_args(argv)
    step_sampling(args)
    if args.step_only:
        return
    throughput(args)
    if not args.skip_memory:
        memory(args)


if __name__ == "__main__":
    main()
