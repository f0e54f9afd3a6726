"""The single-process training loop of tests, examples and comparisons, built on the production rollout worker.

:func:`train` runs the loop a platform trial runs (:mod:`mp3rl.platform.trial`) in one process and without Ray or
MLflow: one :class:`mp3rl.algorithms.sampling.RolloutWorker` (worker index 0, generation 0) with ``num_envs`` envs,
``ceil(samples_per_iteration / num_envs)`` decisions per env and iteration, ``algorithm.update`` on the batch, and
deterministic evaluation episodes ``0 .. eval_episodes-1`` on the worker's evaluation contexts (``EVAL_STREAM``
seeds: the same contexts at every evaluation and for every method with the same ``seed``). Sampling, action
clipping and seeding are therefore exactly those of a trial with one rollout actor of ``num_envs`` envs.

Example::

    from mp3rl.algorithms.loop import train
    from mp3rl.algorithms.registry import env_kwargs, make_algorithm, resolve_config
    config = resolve_config("ppo", "mp3rl/Reacher5d-v0", {})
    ...
    log = train(algo, "mp3rl/Reacher5d-v0", env_kwargs=env_kwargs("ppo", config), env_steps=300_000,
                num_envs=8, seed=0, eval_every=5)
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mp3rl.algorithms.base import Algorithm
from mp3rl.algorithms.sampling import EnvSource, RolloutWorker, decisions_per_env
from mp3rl.analysis import run_schema as schema


@dataclass
class TrainLog:
    """What :func:`train` measured; the ``eval_*`` lists have one entry per evaluation, index 0 before training.

    Attributes:
        env_steps: env steps consumed before each evaluation.
        eval_return: mean undiscounted return of the evaluation episodes.
        eval_success: mean success of the evaluation episodes, ``None`` for tasks that report no success.
        eval_metrics: mean over the evaluation episodes of each ``info["episode_metrics"]`` entry.
        metrics: one dict per iteration, :func:`iteration_metrics` (``algorithm.update``'s metrics, the training
            episodes' return, length and success, env steps and iteration, under the names of
            :mod:`mp3rl.analysis.run_schema`).
        wall_s: wall-clock seconds of the whole call.
    """

    env_steps: list[int] = field(default_factory=list)
    eval_return: list[float] = field(default_factory=list)
    eval_success: list[float | None] = field(default_factory=list)
    eval_metrics: list[dict[str, float]] = field(default_factory=list)
    metrics: list[dict[str, float]] = field(default_factory=list)
    wall_s: float = 0.0


def _mean(values: list[float]) -> float:
    return float(np.mean(values))


def iteration_metrics(
    update_metrics: dict[str, float], stats: list[dict[str, Any]], env_steps: int, iteration: int
) -> dict[str, float]:
    """What one iteration measured of its learning, under the names a trial logs (:mod:`mp3rl.analysis.run_schema`).

    Args:
        update_metrics: ``algorithm.update``'s metrics (any of ``run_schema.TRAIN_KEYS`` among them is dropped:
            those are computed here, from the episodes).
        stats: the ``RolloutWorker.sample`` statistics of each worker of the iteration.
        env_steps, iteration: the totals after the iteration.

    Returns:
        the update metrics, then the mean return and length in env steps of the training episodes that ended in
        the iteration's batch (where any did), their success rate (where any reports one), env steps and
        iteration.
    """
    metrics = {k: v for k, v in update_metrics.items() if k not in schema.TRAIN_KEYS}
    returns = [r for s in stats for r in s["episode_returns"]]
    successes = [x for s in stats for x in s["episode_successes"]]
    if returns:
        metrics[schema.TRAIN_RETURN] = _mean(returns)
        metrics[schema.TRAIN_EPISODE_LENGTH] = _mean([x for s in stats for x in s["episode_lengths"]])
    if successes:
        metrics[schema.TRAIN_SUCCESS_RATE] = _mean(successes)
    metrics[schema.ENV_STEPS_METRIC] = float(env_steps)
    metrics[schema.ITERATION_METRIC] = float(iteration)
    return metrics


def summarize_episodes(episodes: list[dict[str, Any]]) -> tuple[float, float | None, dict[str, float]]:
    """Mean return, mean success (``None`` if no episode reports one) and mean episode metrics of
    ``RolloutWorker.evaluate`` results."""
    successes = [e["success"] for e in episodes if e["success"] is not None]
    names = sorted({k for e in episodes for k in e["metrics"]})
    metrics = {k: _mean([e["metrics"][k] for e in episodes if k in e["metrics"]]) for k in names}
    return _mean([e["return"] for e in episodes]), (_mean(successes) if successes else None), metrics


def train(
    algorithm: Algorithm,
    env: EnvSource,
    *,
    env_steps: int,
    num_envs: int,
    seed: int,
    eval_every: int = 1,
    eval_episodes: int = 10,
    env_kwargs: dict[str, Any] | None = None,
    deterministic_eval: bool = True,
    callback: Callable[[int, dict[str, float]], None] | None = None,
) -> TrainLog:
    """Iterations of sample -> update until ``env_steps`` env steps, evaluating before the first iteration, every
    ``eval_every`` iterations and after the last.

    Args:
        algorithm: a constructed :class:`Algorithm` (its own RNGs seeded by its constructor).
        env: an env id (an mp3rl task, built with ``mp3rl.envs.make(env, **env_kwargs)``, or any gymnasium id
            such as ``"Pendulum-v1"``) or a zero-argument env factory; it must match the spaces ``algorithm``
            was built for (for MP methods: pass ``registry.env_kwargs(name, config)``).
        env_steps: budget; the last iteration may overshoot it by less than one iteration's batch.
        num_envs: envs stepped in lock-step (the batch is ``[T, num_envs]``).
        seed: the trial seed: env, evaluation and policy-noise seeds derive from it (``sampling`` module).
        eval_every: iterations between evaluations (>= 1).
        eval_episodes: evaluation episodes (ids 0 .. eval_episodes-1), 0 for none.
        env_kwargs: kwargs for building ``env`` from an id (none with a factory).
        deterministic_eval: evaluate the mean action / unperturbed parameters (the platform's default).
        callback: called as ``callback(iteration, metrics)`` after each iteration (e.g. to print progress).

    Returns:
        :class:`TrainLog`.
    """
    if env_steps < 0 or num_envs < 1 or eval_every < 1 or eval_episodes < 0:
        raise ValueError(
            f"train: need env_steps >= 0, num_envs >= 1, eval_every >= 1, eval_episodes >= 0; got "
            f"env_steps={env_steps}, num_envs={num_envs}, eval_every={eval_every}, "
            f"eval_episodes={eval_episodes}"
        )
    start = time.perf_counter()
    # A copy, as a Ray actor gets its own (cloudpickled) one: nothing is shared with the learner.
    policy = copy.deepcopy(algorithm.make_policy())
    worker = RolloutWorker(env, env_kwargs, algorithm.sample_kind, num_envs, 0, seed, policy, num_threads=None)
    decisions = decisions_per_env(algorithm.samples_per_iteration, num_envs)
    log = TrainLog()
    steps, iteration = 0, 0
    weights = algorithm.policy_weights()

    def evaluate() -> None:
        if eval_episodes == 0:
            return
        episodes = worker.evaluate(weights, iteration, list(range(eval_episodes)), deterministic_eval)
        mean_return, success, metrics = summarize_episodes(episodes)
        log.env_steps.append(steps)
        log.eval_return.append(mean_return)
        log.eval_success.append(success)
        log.eval_metrics.append(metrics)

    try:
        evaluate()
        while steps < env_steps:
            batch, stats = worker.sample(weights, iteration, decisions, num_envs)
            update_metrics = algorithm.update(batch)
            steps += stats["env_steps"]
            iteration += 1
            weights = algorithm.policy_weights()
            metrics = iteration_metrics(update_metrics, [stats], steps, iteration)
            log.metrics.append(metrics)
            if callback is not None:
                callback(iteration, metrics)
            if iteration % eval_every == 0 or steps >= env_steps:
                evaluate()
    finally:
        worker.close()
    log.wall_s = time.perf_counter() - start
    return log
