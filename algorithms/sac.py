"""Soft actor-critic (Haarnoja et al. 2018), step-based, with a learned temperature.

Per iteration: ``num_samples`` env steps go into the replay buffer; once it holds ``learning_starts`` steps, run
``updates_per_iteration`` gradient steps (the tables' "epochs") on minibatches of ``batch_size``:

    y      = r + gamma (1 - terminated) (min_j Q'_j(s', a') - alpha log pi(a'|s')),   a' ~ pi(.|s')
    L_Q    = sum_j E[(Q_j(s, a) - y)^2]
    L_pi   = E[alpha log pi(a|s) - min_j Q_j(s, a)],                                  a ~ pi(.|s) (reparameterised)
    L_alpha = -E[log alpha (log pi(a|s) + target_entropy)]
    Q'_j  <- (1 - polyak) Q'_j + polyak Q_j

Actions are tanh-squashed Gaussians rescaled to the env's Box bounds; before ``learning_starts`` the actor acts
uniformly at random. Truncated episodes bootstrap (only ``terminated`` cuts).
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from mp3rl.algorithms.base import Algorithm, SampleKind, Transitions
from mp3rl.algorithms.config import SACConfig
from mp3rl.algorithms.networks import GaussianPolicyNet, NumpyGaussianPolicy, QNet
from mp3rl.algorithms.onpolicy import space_dims
from mp3rl.algorithms.optim import adam, load_adam_state, zero_grad

LOG_STD_MIN_STD = 1e-3  # lower bound of the pre-squash std (keeps log pi finite)


def squashed_sample(net: GaussianPolicyNet, obs: torch.Tensor, noise: torch.Tensor | None):
    """Action in [-1, 1]^d and its log-probability; ``noise=None`` gives the deterministic tanh(mean)."""
    mean, std = net(obs)
    if noise is None:
        return torch.tanh(mean), None
    pre = mean + std * noise
    action = torch.tanh(pre)
    log_prob = (-0.5 * noise**2 - torch.log(std) - 0.5 * np.log(2 * np.pi)).sum(-1)
    # log |d tanh(u) / du| = log(1 - tanh(u)^2), in the numerically stable form 2 (log 2 - u - softplus(-2u)).
    log_prob = log_prob - (2 * (np.log(2.0) - pre - torch.nn.functional.softplus(-2 * pre))).sum(-1)
    return action, log_prob


def twin_q(qs: torch.nn.ModuleList, obs: torch.Tensor, action: torch.Tensor) -> list[torch.Tensor]:
    """``[Q_j(obs, action)]`` ``[B]`` of each :class:`~mp3rl.algorithms.networks.QNet` in ``qs``, the input
    ``[obs, action]`` concatenated once for all of them (what each QNet's forward would build)."""
    x = torch.cat([obs, action], dim=-1)
    return [q.net(x).squeeze(-1) for q in qs]


class SACActor:
    """Actor-side SAC policy (implements :class:`mp3rl.algorithms.base.Policy`).

    Inference in numpy (:class:`mp3rl.algorithms.networks.NumpyGaussianPolicy`, float64 copies of the weights made
    once per :meth:`load_weights`) on the observation rounded to float32 as the learner sees it: the same function
    as :func:`squashed_sample`. Noise (uniform for the random warm-up actions, standard normal otherwise) comes from
    the actor's own ``numpy.random.Generator`` (PCG64 seeded by :meth:`seed`). Actions ``[B, d]`` float64.
    """

    def __init__(self, net: GaussianPolicyNet, low: np.ndarray, high: np.ndarray, seed: int = 0) -> None:
        self.net = copy.deepcopy(net).requires_grad_(False)
        self.np_net = NumpyGaussianPolicy(self.net)
        self.low, self.high = low, high
        self.random_actions = True
        self.seed(seed)

    def seed(self, seed: int) -> None:
        self.rng = np.random.Generator(np.random.PCG64(int(seed)))

    def act(self, obs, *, deterministic=False, episode_start=None, sample_index=None):
        obs = np.asarray(obs, dtype=np.float32).astype(np.float64)
        batch, d = obs.shape[0], self.low.shape[0]
        if self.random_actions and not deterministic:
            unit = self.rng.random((batch, d)) * 2 - 1
        else:
            mean, std = self.np_net.forward(obs)
            unit = np.tanh(mean if deterministic else mean + std * self.rng.standard_normal((batch, d)))
        action = self.low + (unit + 1) * 0.5 * (self.high - self.low)
        return action, {}

    def load_weights(self, weights: dict[str, Any]) -> None:
        self.net.load_state_dict(weights["policy"])
        self.np_net = NumpyGaussianPolicy(self.net)
        self.random_actions = weights["random_actions"]


class ReplayBuffer:
    """Ring buffer of ``(obs, unit action in [-1, 1], reward, next_obs, terminated)``."""

    def __init__(self, capacity: int, obs_dim: int, act_dim: int) -> None:
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros((capacity, act_dim), np.float32)
        self.rewards = np.zeros(capacity, np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.terminated = np.zeros(capacity, np.float32)
        self.size = 0
        self.pos = 0

    def add(self, obs, actions, rewards, next_obs, terminated) -> None:
        """Append ``n`` transitions (``obs, next_obs [n, obs_dim]``, ``actions [n, act_dim]``, ``rewards,
        terminated [n]``) at the ring position, overwriting the oldest once full: what appending them one at a time
        leaves, written as one slice assignment per field (the last ``capacity`` of them if ``n`` exceeds it)."""
        n = len(rewards)
        keep = min(n, self.capacity)
        positions = (self.pos + n - keep + np.arange(keep)) % self.capacity
        for store, values in (
            (self.obs, obs),
            (self.actions, actions),
            (self.rewards, rewards),
            (self.next_obs, next_obs),
            (self.terminated, terminated),
        ):
            store[positions] = np.asarray(values)[n - keep :]
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, generator: torch.Generator) -> dict[str, torch.Tensor]:
        index = torch.randint(0, self.size, (batch_size,), generator=generator).numpy()
        return {
            "obs": torch.from_numpy(self.obs[index]),
            "actions": torch.from_numpy(self.actions[index]),
            "rewards": torch.from_numpy(self.rewards[index]),
            "next_obs": torch.from_numpy(self.next_obs[index]),
            "terminated": torch.from_numpy(self.terminated[index]),
        }

    def state_dict(self, copy: bool = True) -> dict[str, Any]:
        """The filled rows and the write position; ``copy=False``: views of the live arrays (serialise them before
        the next :meth:`add`)."""
        n = self.size
        rows = {key: getattr(self, key)[:n] for key in ("obs", "actions", "rewards", "next_obs", "terminated")}
        return {
            **({key: value.copy() for key, value in rows.items()} if copy else rows),
            "size": self.size,
            "pos": self.pos,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = state["size"]
        for key in ("obs", "actions", "rewards", "next_obs", "terminated"):
            getattr(self, key)[:n] = state[key]
        self.size, self.pos = n, state["pos"]


class SAC(Algorithm):
    name = "sac"
    sample_kind = SampleKind.STEPS

    def __init__(self, obs_space: gym.Space, action_space: gym.Space, config: SACConfig, seed: int) -> None:
        self.config = c = config
        self.seed = seed
        torch.manual_seed(seed)
        self.obs_dim, self.act_dim = space_dims(obs_space, action_space)
        self.low = np.asarray(action_space.low, np.float64)
        self.high = np.asarray(action_space.high, np.float64)
        if not (np.all(np.isfinite(self.low)) and np.all(np.isfinite(self.high))):
            raise ValueError("SAC needs a bounded action space (finite low and high)")
        self.policy = GaussianPolicyNet(
            self.obs_dim,
            self.act_dim,
            c.hidden_layers,
            c.activation,
            "diag",
            contextual_std=True,
            init_std=c.init_std,
            min_std=LOG_STD_MIN_STD,
        )
        self.q = torch.nn.ModuleList(
            [QNet(self.obs_dim, self.act_dim, c.hidden_layers_critic, c.activation) for _ in range(2)]
        )
        self.q_target = copy.deepcopy(self.q).requires_grad_(False)
        self.log_alpha = torch.tensor(float(np.log(c.init_alpha)), requires_grad=True)
        self.target_entropy = -float(self.act_dim) if c.target_entropy is None else c.target_entropy
        self.policy_optimizer = adam(self.policy.parameters(), lr=c.lr)
        self.q_optimizer = adam(self.q.parameters(), lr=c.lr_critic)
        self.alpha_optimizer = adam([self.log_alpha], lr=c.lr_critic)
        self._q_params = list(self.q.parameters())  # the optimisers' parameters, listed once
        self._policy_params = list(self.policy.parameters())
        self._q_target_params = list(self.q_target.parameters())
        self.buffer = ReplayBuffer(c.buffer_size, self.obs_dim, self.act_dim)
        self.generator = torch.Generator().manual_seed(seed)
        self.env_steps = 0

    @property
    def samples_per_iteration(self) -> int:
        return self.config.num_samples

    def make_policy(self) -> SACActor:
        return SACActor(self.policy, self.low, self.high, seed=self.seed)

    def policy_weights(self) -> dict[str, Any]:
        return {
            "policy": copy.deepcopy(self.policy.state_dict()),
            "random_actions": self.env_steps < self.config.learning_starts,
        }

    def update(self, batch: Transitions) -> dict[str, float]:
        c = self.config
        n = batch.rewards.size
        unit = 2 * (batch.actions.reshape(n, self.act_dim) - self.low) / (self.high - self.low) - 1
        self.buffer.add(
            batch.obs.reshape(n, -1),
            np.clip(unit, -1, 1),
            batch.rewards.reshape(n),
            batch.next_obs.reshape(n, -1),
            batch.terminated.reshape(n),
        )
        self.env_steps += batch.env_steps
        if self.env_steps < c.learning_starts:
            return {"train/buffer_size": float(self.buffer.size)}
        # Metrics stay tensors until the end of the update (one conversion, not five per gradient step); summed in
        # the same order as Python floats, so the means are those of the per-step sum.
        names = ("loss/critic", "loss/policy", "loss/alpha", "train/alpha", "train/entropy")
        recorded: list[torch.Tensor] = []
        for _ in range(c.updates_per_iteration):
            mb = self.buffer.sample(c.batch_size, self.generator)
            alpha = self.log_alpha.exp().detach()
            with torch.no_grad():
                noise = torch.randn((c.batch_size, self.act_dim), generator=self.generator)
                next_a, next_logp = squashed_sample(self.policy, mb["next_obs"], noise)
                next_q = torch.minimum(*twin_q(self.q_target, mb["next_obs"], next_a))
                target = mb["rewards"] + c.gamma * (1 - mb["terminated"]) * (next_q - alpha * next_logp)
            q_loss = sum(((q - target) ** 2).mean() for q in twin_q(self.q, mb["obs"], mb["actions"]))
            zero_grad(self._q_params)
            q_loss.backward()
            self.q_optimizer.step()

            noise = torch.randn((c.batch_size, self.act_dim), generator=self.generator)
            a, logp = squashed_sample(self.policy, mb["obs"], noise)
            # The policy loss needs the critics' gradient with respect to the action only: their weights are
            # excluded from this backward pass (the weight gradients are not computed; the action gradient is the
            # same), and the next critic step starts from zeroed gradients anyway.
            for p in self._q_params:
                p.requires_grad_(False)
            q_pi = torch.minimum(*twin_q(self.q, mb["obs"], a))
            for p in self._q_params:
                p.requires_grad_(True)
            pi_loss = (alpha * logp - q_pi).mean()
            alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
            # the temperature loss shares no parameter with the policy loss (logp enters it detached): one backward
            # pass of the sum gives each its own gradient; the steps keep their order
            zero_grad(self._policy_params)
            self.log_alpha.grad = None
            (pi_loss + alpha_loss).backward()
            self.policy_optimizer.step()
            self.alpha_optimizer.step()

            with torch.no_grad():
                # the same two operations per target tensor as mul_(1 - polyak).add_(polyak * p), once over all
                torch._foreach_mul_(self._q_target_params, 1 - c.polyak)
                torch._foreach_add_(self._q_target_params, torch._foreach_mul(self._q_params, c.polyak))
            recorded.append(torch.stack([q_loss.detach(), pi_loss.detach(), alpha_loss.detach(), alpha, -logp.mean()]))
        columns = torch.stack(recorded).T.tolist() if recorded else [[] for _ in names]
        metrics = {k: sum(column, 0.0) / c.updates_per_iteration for k, column in zip(names, columns)}
        metrics["train/buffer_size"] = float(self.buffer.size)
        return metrics

    def state_dict(self) -> dict[str, Any]:
        return self._state_dict(copy_buffer=True)

    def checkpoint_state_dict(self) -> dict[str, Any]:
        return self._state_dict(copy_buffer=False)

    def _state_dict(self, copy_buffer: bool) -> dict[str, Any]:
        return {
            "policy": copy.deepcopy(self.policy.state_dict()),
            "q": copy.deepcopy(self.q.state_dict()),
            "q_target": copy.deepcopy(self.q_target.state_dict()),
            "log_alpha": self.log_alpha.detach().clone(),
            "policy_optimizer": copy.deepcopy(self.policy_optimizer.state_dict()),
            "q_optimizer": copy.deepcopy(self.q_optimizer.state_dict()),
            "alpha_optimizer": copy.deepcopy(self.alpha_optimizer.state_dict()),
            "buffer": self.buffer.state_dict(copy=copy_buffer),
            "generator": self.generator.get_state(),
            "env_steps": self.env_steps,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.policy.load_state_dict(state["policy"])
        self.q.load_state_dict(state["q"])
        self.q_target.load_state_dict(state["q_target"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        load_adam_state(self.policy_optimizer, state["policy_optimizer"])
        load_adam_state(self.q_optimizer, state["q_optimizer"])
        load_adam_state(self.alpha_optimizer, state["alpha_optimizer"])
        self.buffer.load_state_dict(state["buffer"])
        self.generator.set_state(state["generator"])
        self.env_steps = state["env_steps"]
