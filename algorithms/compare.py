"""Compare methods on one task with the same env-step budget and several seeds (single process, no Ray/MLflow).

A documented command for learning figures, not a CI test. Example (the paper's Figure 3b ordering, Reacher5d with
sparse reward, MP3-BB vs PPO, appendix F table 1 hyperparameters)::

    python -m mp3rl.algorithms.compare --task mp3rl/Reacher5dSparse-v0 --algorithms mp3-bb ppo \
        --seeds 0 1 2 --env-steps 500000 --out reacher_sparse.json

Prints, per run, the evaluation curve (10 deterministic episodes on fixed contexts, every ``--eval-every``
iterations) and at the end a table of the final evaluation return and episode metrics (e.g. ``final_distance``),
mean and standard deviation over seeds, and the wall time. ``--set key=value`` overrides a config field for every
algorithm that has it (YAML values, e.g. ``--set num_samples=32``).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np
import torch
import yaml

from mp3rl.algorithms.loop import train
from mp3rl.algorithms.registry import ALGORITHM_NAMES, CONFIG_CLASSES, env_kwargs, make_algorithm, resolve_config


def run_one(
    algorithm: str, task: str, seed: int, env_steps: int, num_envs: int, eval_every: int, overrides: dict[str, Any]
) -> dict[str, Any]:
    from mp3rl.envs import make

    known = set(CONFIG_CLASSES[algorithm].model_fields)
    config = resolve_config(algorithm, task, {k: v for k, v in overrides.items() if k in known})
    kwargs = env_kwargs(algorithm, config)
    env_fn = lambda: make(task, **kwargs)  # noqa: E731
    env = env_fn()
    algo = make_algorithm(algorithm, env.observation_space, env.action_space, config, seed=seed)
    log = train(algo, env_fn, env_steps=env_steps, num_envs=num_envs, seed=seed, eval_every=eval_every)
    return {
        "algorithm": algorithm,
        "task": task,
        "seed": seed,
        "env_steps": log.env_steps,
        "eval_return": log.eval_return,
        "eval_metrics": log.eval_metrics,
        "wall_s": log.wall_s,
        "preset": config.preset,
    }


def summarize(runs: list[dict[str, Any]]) -> str:
    lines = []
    for algorithm in dict.fromkeys(r["algorithm"] for r in runs):
        rs = [r for r in runs if r["algorithm"] == algorithm]
        final = np.array([r["eval_return"][-1] for r in rs])
        parts = [f"{algorithm:>11s}: final eval return {final.mean():9.2f} +- {final.std():7.2f}"]
        for metric in rs[0]["eval_metrics"][-1]:
            values = np.array([r["eval_metrics"][-1][metric] for r in rs])
            parts.append(f"{metric} {values.mean():.4f} +- {values.std():.4f}")
        steps = rs[0]["env_steps"][-1]
        parts.append(f"({len(rs)} seeds, {steps} env steps, {np.mean([r['wall_s'] for r in rs]):.0f} s per run)")
        lines.append(", ".join(parts))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m mp3rl.algorithms.compare", description=__doc__.split("\n")[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--algorithms", nargs="+", required=True, choices=ALGORITHM_NAMES)
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--env-steps", type=int, required=True)
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--eval-every", type=int, default=5, help="iterations between evaluations")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", help="write all runs as JSON here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    overrides = {}
    for item in args.set:
        key, _, value = item.partition("=")
        overrides[key] = yaml.safe_load(value)
    runs = []
    start = time.perf_counter()
    for algorithm in args.algorithms:
        for seed in args.seeds:
            run = run_one(algorithm, args.task, seed, args.env_steps, args.num_envs, args.eval_every, overrides)
            runs.append(run)
            curve = ", ".join(f"{s}:{r:.2f}" for s, r in zip(run["env_steps"], run["eval_return"]))
            print(f"[{algorithm} seed {seed}] {run['wall_s']:.0f} s, eval return by env steps: {curve}", flush=True)
            if args.out:
                with open(args.out, "w") as f:
                    json.dump(runs, f)
    print(summarize(runs))
    print(f"total wall time {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
