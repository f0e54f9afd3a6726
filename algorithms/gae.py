"""Generalised advantage estimation over decisions of variable length, and minibatch iteration.

A decision t of env column n took ``k = lengths[t, n]`` env steps (1 for step-based RL, the segment length for MP3,
T for black-box). Its reward is the segment reward R_t^k (eq. 1), so the next decision's value is discounted by
gamma^k (eq. 2), with k the segment's *own* length (segments differ under event triggers or at the episode end):

    delta_t = R_t + gamma^{k_t} (1 - terminated_t) V(s_{t+k_t}) - V(s_t)
    A_t     = delta_t + gamma^{k_t} lambda (1 - done_t) A_{t+1},      done = terminated or truncated

A truncated episode bootstraps from the value of its final observation but does not chain into the next
episode's advantages; the last decision of a batch bootstraps the same way.

Time limits (:func:`bootstraps_time_limit`): bootstrapping at a time-limit truncation treats the limit as an
artificial cut of an unending task (partial-episode bootstrapping, Pardo et al. 2018; Stable-Baselines3 does it).
That task has a finite value only for gamma < 1. With gamma = 1 (tables 2, 3 and 6) the objective is the finite
sum of the episode's rewards, so the limit is the end of the task and is treated as terminal; bootstrapping there
regresses V(s) onto r + V(s') on states that do not show the time (step-based box pushing), a target with no
fixed point (the value drifts by about the mean reward every update). The authors' trust-region-layers code
(advantage 0, target V(s) at time-limit steps) only drops the last step's target and still bootstraps every
earlier step onto V of the next state, so it drifts as well at gamma = 1; tests/algorithms/test_gae.py shows all
three rules on a one-state episode.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import torch


def segment_gae(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    lengths: np.ndarray,
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Advantages and value targets for ``[T, N]`` time-major decisions.

    Args:
        rewards: ``[T, N]`` decision rewards R_t^k.
        values: ``[T, N]`` V(s_t) at each decision's start.
        next_values: ``[T, N]`` V(s_{t+k}) at each decision's end (the final observation at an episode end).
        terminated / truncated: ``[T, N]`` bool.
        lengths: ``[T, N]`` env steps per decision (k).
        gamma: discount per env step; lam: GAE lambda per decision.

    Returns:
        ``advantages [T, N]`` and ``returns = advantages + values [T, N]`` (float64).
    """
    rewards = np.asarray(rewards, np.float64)
    values = np.asarray(values, np.float64)
    next_values = np.asarray(next_values, np.float64)
    terminated = np.asarray(terminated, bool)
    done = terminated | np.asarray(truncated, bool)
    discount = gamma ** np.asarray(lengths, np.float64)
    deltas = rewards + discount * (~terminated) * next_values - values
    advantages = np.zeros_like(rewards)
    running = np.zeros(rewards.shape[1])
    for t in reversed(range(rewards.shape[0])):
        running = deltas[t] + discount[t] * lam * (~done[t]) * running
        advantages[t] = running
    return advantages, advantages + values


def bootstraps_time_limit(gamma: float, bootstrap_truncated: bool) -> bool:
    """Whether a time-limit truncation bootstraps from V(final observation) (module docstring, "Time limits").

    ``bootstrap_truncated`` is the config's wish (``False``: the observation carries the time, as MP3's t / T, and
    the limit is terminal); with ``gamma >= 1`` the limit is terminal regardless, since an undiscounted unending
    task has no finite value to bootstrap.
    """
    return bool(bootstrap_truncated) and gamma < 1.0


def minibatches(num_items: int, num_minibatches: int, generator: torch.Generator) -> Iterator[torch.Tensor]:
    """A random permutation of ``range(num_items)`` cut into ``num_minibatches`` nearly equal index tensors."""
    if not 1 <= num_minibatches <= num_items:
        raise ValueError(f"num_minibatches must be in [1, {num_items}] (the batch size), got {num_minibatches}")
    perm = torch.randperm(num_items, generator=generator)
    yield from torch.tensor_split(perm, num_minibatches)
