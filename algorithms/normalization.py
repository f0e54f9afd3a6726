"""Running observation and reward normalisation with clipping (tables 1-6: "normalized observations / rewards",
"observation clip", "reward clip").

The learner owns the statistics and updates them from each batch at the start of ``update``; rollout actors receive
a copy with the policy weights, so sampling and learning normalise identically.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class RunningMeanStd:
    """Mean and variance of a stream of ``[..., *shape]`` arrays (Chan et al.'s parallel update, float64)."""

    def __init__(self, shape: tuple[int, ...] = ()) -> None:
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = 1e-4  # a tiny prior count avoids a division by zero before the first update

    def update(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64).reshape(-1, *self.mean.shape)
        batch_mean, batch_var, n = x.mean(axis=0), x.var(axis=0), x.shape[0]
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * n / total
        m2 = self.var * self.count + batch_var * n + delta**2 * self.count * n / total
        self.var = m2 / total
        self.count = total

    def state_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": float(self.count)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.mean = np.array(state["mean"], dtype=np.float64)
        self.var = np.array(state["var"], dtype=np.float64)
        self.count = float(state["count"])


class ObservationNormalizer:
    """(obs - mean) / sqrt(var + eps), clipped to [-clip, clip]; the identity when disabled.

    Args:
        obs_dim: observation size.
        enabled: the tables' "normalized observations".
        clip: the tables' "observation clip"; ``None`` means no clipping.
    """

    def __init__(self, obs_dim: int, enabled: bool, clip: float | None = 10.0, eps: float = 1e-8) -> None:
        self.enabled, self.clip, self.eps = enabled, clip, eps
        self.rms = RunningMeanStd((obs_dim,))

    def update(self, obs: np.ndarray) -> None:
        if self.enabled:
            self.rms.update(obs)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """``[..., obs_dim]`` -> normalised float32 array of the same shape."""
        obs = np.asarray(obs, dtype=np.float64)
        if self.enabled:
            obs = (obs - self.rms.mean) / np.sqrt(self.rms.var + self.eps)
            if self.clip is not None:
                obs = np.clip(obs, -self.clip, self.clip)
        return obs.astype(np.float32)

    def state_dict(self) -> dict[str, Any]:
        return {"enabled": self.enabled, "clip": self.clip, "rms": self.rms.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.enabled, self.clip = state["enabled"], state["clip"]
        self.rms.load_state_dict(state["rms"])


class RewardNormalizer:
    """Divides rewards by the running std of the discounted return (SB3's VecNormalize scheme) and clips them.

    The per-env running return is carried across batches (column n of every batch is the same env), reset where an
    episode ended. Only the scale changes, not the sign or the optimum.

    Args:
        gamma: discount of the running return (the algorithm's discount factor).
        enabled: the tables' "normalized rewards".
        clip: the tables' "reward clip"; ``None`` means no clipping.
    """

    def __init__(self, gamma: float, enabled: bool, clip: float | None = 10.0, eps: float = 1e-8) -> None:
        self.gamma, self.enabled, self.clip, self.eps = gamma, enabled, clip, eps
        self.rms = RunningMeanStd(())
        self.returns: np.ndarray | None = None

    def __call__(self, rewards: np.ndarray, dones: np.ndarray, lengths: np.ndarray | None = None) -> np.ndarray:
        """Update the statistics with ``rewards [T, N]`` and return them normalised (float32).

        ``lengths [T, N]`` discount the running return by gamma^k per decision (segments); default 1.
        """
        rewards = np.asarray(rewards, dtype=np.float64)
        if not self.enabled:
            return rewards.astype(np.float32)
        if self.returns is None or self.returns.shape[0] != rewards.shape[1]:
            self.returns = np.zeros(rewards.shape[1])
        discounts = self.gamma ** (np.ones_like(rewards) if lengths is None else np.asarray(lengths, float))
        seen = np.empty_like(rewards)
        for t in range(rewards.shape[0]):
            self.returns = self.returns * discounts[t] + rewards[t]
            seen[t] = self.returns
            self.returns = np.where(dones[t], 0.0, self.returns)
        self.rms.update(seen.reshape(-1))
        out = rewards / np.sqrt(self.rms.var + self.eps)
        if self.clip is not None:
            out = np.clip(out, -self.clip, self.clip)
        return out.astype(np.float32)

    def state_dict(self) -> dict[str, Any]:
        return {
            "enabled": self.enabled,
            "clip": self.clip,
            "gamma": self.gamma,
            "rms": self.rms.state_dict(),
            "returns": None if self.returns is None else self.returns.copy(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.enabled, self.clip, self.gamma = state["enabled"], state["clip"], state["gamma"]
        self.rms.load_state_dict(state["rms"])
        self.returns = None if state["returns"] is None else np.array(state["returns"])
