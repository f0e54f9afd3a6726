"""Benchmark: env steps/s of raw Meta-World vs the mp3rl adapter vs its MP variants (``mp3rl bench metaworld``).

For each task (default reach-v3 and pick-place-v3) and each variant, whole 500-step episodes are timed, resets
included, in this one process and thread; env steps/s = 500 x episodes / CPU seconds of this process
(``time.process_time``: other load on a shared machine does not count, waiting for a core does not either). The
variants take turns round by round and the best of ``--repeats`` rounds is reported. Variants:

* ``raw MT1``: ``gymnasium.make("Meta-World/MT1", env_name=..., seed=0)``, Meta-World's own wrapper stack, random
  actions; the reference of the >= 90 % target.
* ``raw class``: the bare Meta-World task class with an MT1 task set, no wrappers (the physics' own cost).
* ``adapter``: ``mp3rl.envs.make("mp3rl/MetaWorld-<name>")`` (gymnasium's TimeLimit / order / checker wrappers
  included), the same random actions.
* ``MP black-box (promp)``: ``make(..., mp="promp")``, one random parameter vector per episode (1 segment of 500).
* ``MP replan k=100 (prodmp)``: ``make(..., mp="prodmp", replan_every=100)``, 5 random parameter vectors per episode.

Run: ``python -m mp3rl.platform.bench.metaworld [--tasks reach-v3 pick-place-v3] [--episodes 4] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections.abc import Callable

import numpy as np

from mp3rl.envs.metaworld_tasks import EPISODE_STEPS, env_id_of
from mp3rl.platform.bench import figure


def _cpu_steps_per_s(run_episode: Callable[[int], None], episodes: int) -> float:
    """Env steps per CPU second of ``episodes`` episodes (``run_episode(i)`` runs episode i)."""
    start = time.process_time()
    for i in range(episodes):
        run_episode(i)
    return episodes * EPISODE_STEPS / max(time.process_time() - start, 1e-9)


def _step_based(env, actions: np.ndarray) -> Callable[[int], None]:
    def episode(i: int) -> None:
        env.reset()
        a = actions[i % len(actions)]
        for t in range(EPISODE_STEPS):
            env.step(a[t])

    return episode


def _mp_based(env, params: np.ndarray) -> Callable[[int], None]:
    def episode(i: int) -> None:
        env.reset()
        p = params[i % len(params)]
        done, j = False, 0
        while not done:
            _, _, terminated, truncated, _ = env.step(p[j])
            done, j = terminated or truncated, j + 1

    return episode


def bench_task(task_name: str, episodes: int, repeats: int, seed: int = 0) -> dict[str, float]:
    """Env steps/s of every variant on ``task_name``: ``{variant: steps_per_s}``."""
    import gymnasium as gym
    import metaworld  # noqa: F401  (registers Meta-World/MT1)
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    import mp3rl.envs
    from mp3rl.envs.metaworld_tasks import mt1_task_instances

    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, size=(episodes, EPISODE_STEPS, 4)).astype(np.float32)
    env_id = env_id_of(task_name)
    runners: dict[str, Callable[[int], None]] = {}
    raw = gym.make("Meta-World/MT1", env_name=task_name, seed=seed)
    raw.reset()
    runners["raw MT1"] = _step_based(raw, actions)

    bare = ALL_V3_ENVIRONMENTS[task_name]()
    bare._partially_observable = False
    bare._set_task_called = True
    instances = mt1_task_instances(task_name, seed)

    def bare_episode(i: int) -> None:
        bare._last_rand_vec = instances[i % len(instances)].copy()
        bare.reset()
        a = actions[i % len(actions)]
        for t in range(EPISODE_STEPS):
            bare.step(a[t])

    runners["raw class"] = bare_episode

    adapter = mp3rl.envs.make(env_id)
    adapter.reset(seed=seed)
    runners["adapter"] = _step_based(adapter, actions)

    for label, kwargs, segments in (
        ("MP black-box (promp)", {"mp": "promp"}, 1),
        ("MP replan k=100 (prodmp)", {"mp": "prodmp", "replan_every": 100}, 5),
    ):
        env = mp3rl.envs.make(env_id, **kwargs)
        env.reset(seed=seed)
        params = rng.normal(0.0, 1.0, size=(episodes, segments, env.action_space.shape[0]))
        runners[label] = _mp_based(env, params)

    best = {label: 0.0 for label in runners}
    for _ in range(repeats):
        for label, run in runners.items():
            best[label] = max(best[label], _cpu_steps_per_s(run, episodes))
    return best


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="mp3rl bench metaworld", description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["reach-v3", "pick-place-v3"], metavar="NAME")
    parser.add_argument("--episodes", type=int, default=4, help="episodes per round (default 4)")
    parser.add_argument("--repeats", type=int, default=3, help="rounds; the best is reported (default 3)")
    args = parser.parse_args(argv)
    for name in args.tasks:
        env_id_of(name)
    if args.episodes < 1 or args.repeats < 1:
        parser.error("--episodes and --repeats must be >= 1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency; the benchmark itself does not need it
        pass
    print(
        f"Meta-World env steps per CPU second, whole {EPISODE_STEPS}-step episodes incl. reset, one process, "
        f"best of {args.repeats} rounds of {args.episodes} episodes"
    )
    print(f"{'task':16s} {'variant':26s} {'steps/s':>9s} {'vs raw MT1':>10s}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium's env checker on Meta-World's constant goal coordinates
        for name in args.tasks:
            figures = bench_task(name, args.episodes, args.repeats)
            ref = figures["raw MT1"]
            for variant, value in figures.items():
                print(f"{name:16s} {variant:26s} {value:9.0f} {100.0 * value / ref:9.1f}%", flush=True)
            for variant, value in figures.items():
                slug = "_".join(variant.replace("(", "").replace(")", "").split())
                figure(f"metaworld.{name}.{slug}_steps_per_s", value, "steps/s")


if __name__ == "__main__":
    main()
