"""Where the trials of a sweep stop: the env steps each variant reaches for the sweep's budget.

A trial stops at the first iteration that reaches its budget, and an iteration samples a fixed number of decisions
(the method's ``num_samples``, rounded up to a multiple of the trial's envs), each one env step (step-based
methods), one segment of k steps (replanning methods) or one episode of T steps (black-box methods). Methods with
unequal iterations therefore reach unequal env steps for one budget: 8,000 (MP3-BB, 8,000 per iteration), 12,800
(MP3 with k = 100) and 16,000 (PPO) for a budget of 8,000 on Meta-World. The report compares every final score at
the budget (:func:`mp3rl.analysis.alignment.comparison_steps`); :func:`unequal_budget_warnings` tells the user
before any compute, with a budget that every iteration divides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mp3rl.algorithms.sampling import decisions_per_env
from mp3rl.platform import algorithm_catalog
from mp3rl.platform.sweep_spec import ValidatedSweep

#: Reached env steps more than this fraction apart between the variants of one task draw a warning.
TOLERANCE = 0.05


@dataclass(frozen=True)
class Reach:
    """One variant on one task: ``per_iteration`` env steps per iteration, ``reached`` env steps at the end of the
    trial (the first multiple of ``per_iteration`` at or past the budget). ``exact`` is False where an iteration's
    env steps vary (segments of a k that does not divide T: ``per_iteration`` is then their mean)."""

    label: str
    task: str
    per_iteration: float
    reached: int
    exact: bool


def iteration_env_steps(
    algorithm: str, task: str, overrides: dict, total_envs: int, episode_length: int
) -> tuple[float, bool] | None:
    """(env steps one iteration samples, whether that is exact) for ``algorithm`` on ``task`` with ``total_envs``
    envs; ``None`` for a method without ``num_samples`` (a plugin that samples its own way)."""
    config = algorithm_catalog.resolve_config(algorithm, task, dict(overrides))
    num_samples = getattr(config, "num_samples", None)
    if not isinstance(num_samples, int):
        return None
    decisions = decisions_per_env(num_samples, total_envs) * total_envs
    kwargs = algorithm_catalog.env_kwargs(algorithm, config)
    if "mp" not in kwargs:  # a decision is one env step
        return float(decisions), True
    k = kwargs.get("replan_every")
    if k is None or k >= episode_length:  # a decision is one episode
        return float(decisions * episode_length), True
    segments = math.ceil(episode_length / k)  # the last segment of an episode is shorter where k does not divide T
    return decisions * episode_length / segments, episode_length % k == 0


def reaches(sweep: ValidatedSweep) -> list[Reach]:
    """Every (variant, task) of the sweep with its iteration size and reached env steps, in the sweep's order."""
    spec = sweep.spec
    total_envs = spec.resources.rollout_actors * spec.resources.envs_per_actor
    seen: set[tuple[str, str]] = set()
    out = []
    for trial in sweep.trials:
        if (trial.label, trial.task) in seen:
            continue
        seen.add((trial.label, trial.task))
        size = iteration_env_steps(
            trial.algorithm, trial.task, trial.overrides, total_envs, sweep.episode_lengths[trial.task]
        )
        if size is None:
            continue
        per_iteration, exact = size
        reached = math.ceil(trial.budget_env_steps / per_iteration) * per_iteration
        out.append(Reach(trial.label, trial.task, per_iteration, round(reached), exact))
    return out


def unequal_budget_warnings(sweep: ValidatedSweep, tolerance: float = TOLERANCE) -> list[str]:
    """One line per set of tasks whose variants reach env steps more than ``tolerance`` apart (naming the reached
    steps of each variant and a budget every iteration divides); nothing where they are within it."""
    by_task: dict[str, list[Reach]] = {}
    for reach in reaches(sweep):
        by_task.setdefault(reach.task, []).append(reach)
    patterns: dict[tuple, list[str]] = {}
    for task, rows in by_task.items():
        steps = [r.reached for r in rows]
        if len(rows) >= 2 and max(steps) > min(steps) * (1 + tolerance):
            key = tuple((r.label, r.reached, r.per_iteration, r.exact) for r in rows)
            patterns.setdefault(key, []).append(task)
    lines = []
    budget = sweep.spec.budget.env_steps
    for key, tasks in patterns.items():
        more = len(tasks) - 1
        where = tasks[0] + (f" and {more} more task{'s' if more > 1 else ''}" if more else "")
        reached = ", ".join(f"{label} {'~' if not exact else ''}{steps:,}" for label, steps, _, exact in key)
        line = (
            f"budget.env_steps: a trial stops at the first iteration that reaches the budget, so its {budget:,} env "
            f"steps end unequal on {where}: {reached} env steps. The report takes every final score as of "
            f"{budget:,} env steps; a method without an evaluation by then is not compared."
        )
        sizes = [round(per) for _, _, per, exact in key if exact]
        if len(sizes) == len(key):
            lcm = math.lcm(*sizes)
            equal = math.ceil(budget / lcm) * lcm
            if equal <= 10 * budget:
                line += f" A budget of {equal:,} (a multiple of every iteration) ends them all at the same step."
        lines.append(line)
    return lines
