"""The shared skeleton of the on-policy Gaussian methods (PPO, TRPL, MP3, MP3-BB, MP3-PPO, MP3-BB-PPO, NDP).

They differ only in what a decision is (a step, a segment, an episode: ``sample_kind``) and in the policy loss
(PPO's clipped ratio or TRPL's projection, :meth:`OnPolicyAlgorithm.policy_loss`). Everything else is written once
here, in the order ``update`` runs it:

1. normalise rewards (if configured);
2. the old policy (the one that sampled) and the critic evaluated on the batch, without gradients, on observations
   normalised with the statistics the actors sampled with;
3. advantages: GAE over decisions of their own length (:func:`mp3rl.algorithms.gae.segment_gae`) with the critic,
   or, without a critic, the Monte-Carlo return of each decision (= the episode return for black-box); time-limit
   truncations bootstrap only for gamma < 1 (:func:`mp3rl.algorithms.gae.bootstraps_time_limit`); standardised
   (``normalize_advantages``) once over the batch, or per minibatch in step 4 (``advantage_scope``);
4. ``epochs`` passes of policy steps and ``epochs_critic`` passes of critic steps over ``num_minibatches``
   minibatches, separate Adam optimisers (the tables give separate learning rates; eps ``adam_eps``);
5. metrics of the change: mean KL(new || old) split into mean and covariance parts, entropy;
6. only then update the observation normaliser with the batch's observations.

The observation normaliser is updated *after* the update (step 6), so every step of this update, pi_old included,
sees the normalisation the actors sampled with: the importance ratio is exactly 1 at the first step and the trust
region is measured against the sampling policy on the same normalised inputs. The next iteration's actors receive
the new statistics with the new weights.
"""

from __future__ import annotations

import copy
from abc import abstractmethod
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from mp3rl.algorithms.base import Algorithm, SampleKind, Transitions
from mp3rl.algorithms.config import OnPolicyConfig
from mp3rl.algorithms.gae import bootstraps_time_limit, minibatches, segment_gae
from mp3rl.algorithms.networks import (
    GaussianPolicyNet,
    NumpyGaussianPolicy,
    ValueNet,
    gaussian_entropy,
    gaussian_log_prob,
)
from mp3rl.algorithms.normalization import ObservationNormalizer, RewardNormalizer
from mp3rl.algorithms.optim import adam, load_adam_state, zero_grad
from mp3rl.algorithms.projections import gaussian_kl


def space_dims(obs_space: gym.Space, action_space: gym.Space) -> tuple[int, int]:
    """Flat sizes of Box spaces; ``ValueError`` for anything else."""
    for name, space in (("observation", obs_space), ("action", action_space)):
        if not isinstance(space, gym.spaces.Box):
            raise ValueError(f"{name} space must be a gymnasium Box, got {space}")
    return int(np.prod(obs_space.shape)), int(np.prod(action_space.shape))


def standardize(values: torch.Tensor) -> torch.Tensor:
    """``(values - mean) / (std + 1e-8)`` over all elements (Bessel-corrected std, as SB3 and trust-region-layers);
    a single element is returned unchanged (its std is undefined)."""
    if values.numel() < 2:
        return values
    return (values - values.mean()) / (values.std() + 1e-8)


class GaussianActor:
    """Actor-side Gaussian policy (implements :class:`mp3rl.algorithms.base.Policy`).

    ``act`` returns raw samples of the unbounded Gaussian (unclipped: the rollout worker clips what the env receives
    and keeps the raw sample, ``mp3rl.algorithms.base`` "Action semantics") and, in ``policy_info``,
    ``log_prob [B]`` of that raw sample and ``mean [B, d]`` (float64 arrays).

    Inference runs in numpy (:class:`mp3rl.algorithms.networks.NumpyGaussianPolicy`: float64 copies of the weights,
    made once per :meth:`load_weights`) on the observation normalised exactly as the learner normalises it (the
    normaliser's float32 output). The noise is standard normal from the actor's own ``numpy.random.Generator``
    (PCG64 seeded by :meth:`seed`: one stream per seed, ``[B, d]`` drawn per call). ``self.net`` keeps the torch
    module with the same weights.
    """

    def __init__(self, net: GaussianPolicyNet, obs_norm: ObservationNormalizer, seed: int = 0) -> None:
        self.net = copy.deepcopy(net).requires_grad_(False)
        self.obs_norm = copy.deepcopy(obs_norm)
        self.seed(seed)
        self._snapshot()

    def _snapshot(self) -> None:
        """Copy the torch weights and the normaliser statistics into the numpy inference path."""
        self.np_net = NumpyGaussianPolicy(self.net)
        norm = self.obs_norm
        rms = norm.rms
        self._norm = (rms.mean.copy(), np.sqrt(rms.var + norm.eps), norm.clip) if norm.enabled else None

    def normalize(self, obs) -> np.ndarray:
        """``ObservationNormalizer.__call__`` (same arithmetic, statistics cached at load time), rounded to float32
        as there and returned as float64 ``[B, obs_dim]``."""
        obs = np.asarray(obs, dtype=np.float64)
        if self._norm is not None:
            mean, denom, clip = self._norm
            obs = (obs - mean) / denom
            if clip is not None:
                np.minimum(np.maximum(obs, -clip, out=obs), clip, out=obs)
        return obs.astype(np.float32).astype(np.float64)

    def seed(self, seed: int) -> None:
        """Seed the sampling noise (each rollout actor seeds its policy from the trial seed)."""
        self.rng = np.random.Generator(np.random.PCG64(int(seed)))

    def act(self, obs, *, deterministic=False, episode_start=None, sample_index=None):
        net = self.np_net
        mean, scale = net.forward(self.normalize(obs))
        if deterministic:
            action = mean
        else:
            action = net.sample(mean, scale, self.rng.standard_normal(mean.shape))
        return action, {"log_prob": net.log_prob(action, mean, scale), "mean": mean}

    def load_weights(self, weights: dict[str, Any]) -> None:
        self.net.load_state_dict(weights["policy"])
        self.obs_norm.load_state_dict(weights["obs_norm"])
        self._snapshot()


class OnPolicyAlgorithm(Algorithm):
    """Policy-gradient learner with a Gaussian policy and an optional critic; subclasses give the policy loss."""

    config: OnPolicyConfig

    def __init__(self, obs_space: gym.Space, action_space: gym.Space, config: OnPolicyConfig, seed: int) -> None:
        self.config = config
        self.seed = seed
        torch.manual_seed(seed)
        self.obs_dim, self.act_dim = space_dims(obs_space, action_space)
        self.policy = self.build_policy_net()
        self.critic = ValueNet(self.obs_dim, config.hidden_layers_critic, config.activation)
        self.policy_optimizer = adam(self.policy.parameters(), lr=config.lr, eps=config.adam_eps)
        self.critic_optimizer = adam(self.critic.parameters(), lr=config.lr_critic, eps=config.adam_eps)
        self.obs_norm = ObservationNormalizer(self.obs_dim, config.normalize_obs, config.obs_clip)
        self.reward_norm = RewardNormalizer(config.gamma, config.normalize_rewards, config.reward_clip)
        self.generator = torch.Generator().manual_seed(seed)
        self.iteration = 0
        self._parameter_lists: dict[tuple[torch.nn.Module, ...], list[torch.nn.Parameter]] = {}
        self._policy_params = list(self.policy.parameters())  # the optimisers' parameters, listed once
        self._critic_params = list(self.critic.parameters())

    # ---- what subclasses change ------------------------------------------------------------------------------
    def build_policy_net(self) -> torch.nn.Module:
        c = self.config
        return GaussianPolicyNet(
            self.obs_dim,
            self.act_dim,
            c.hidden_layers,
            c.activation,
            c.covariance,
            c.contextual_std,
            c.init_std,
            c.min_std,
        )

    def distribution(self, data: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Policy mean and scale for the decisions in ``data`` (``obs`` normalised, plus ``policy_info`` keys)."""
        return self.policy(data["obs"])

    @abstractmethod
    def policy_loss(self, data: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Loss of one minibatch (``obs, actions, advantages, old_log_prob, old_mean, old_scale``) and metrics."""

    # ---- Algorithm interface -----------------------------------------------------------------------------------
    @property
    def samples_per_iteration(self) -> int:
        return self.config.num_samples

    def make_policy(self) -> GaussianActor:
        return GaussianActor(self.policy, self.obs_norm, seed=self.seed)

    def policy_weights(self) -> dict[str, Any]:
        return {"policy": copy.deepcopy(self.policy.state_dict()), "obs_norm": self.obs_norm.state_dict()}

    def update(self, batch: Transitions) -> dict[str, float]:
        c = self.config
        data = self._update_data(batch)
        # Per-minibatch metrics stay tensors until the end of the update: one conversion instead of one per
        # minibatch and metric; summed in the same order as Python floats, so the means are unchanged.
        recorded: dict[str, list[torch.Tensor]] = {}

        def record(name: str, value: torch.Tensor) -> None:
            recorded.setdefault(name, []).append(value.detach())

        num = data["advantages"].numel()
        # the minibatch steps read every per-decision tensor but next_obs (only the critic's targets use it)
        keys = [k for k in data if k != "next_obs"]
        minibatch_step = self._joint_step if c.update_form == "joint" else self._separate_step
        for epoch in range(max(c.epochs, c.epochs_critic if c.use_critic else 0)):
            for index in minibatches(num, c.num_minibatches, self.generator):
                # index_select: the same copy as data[k][index], several times faster than advanced indexing
                mb = {k: data[k].index_select(0, index) for k in keys}
                if self._per_minibatch_advantages:
                    mb["advantages"] = standardize(mb["advantages"])
                minibatch_step(mb, epoch, record)
        self.after_policy_epochs(data)
        self.iteration += 1
        metrics = {k: sum(torch.stack(v).tolist(), 0.0) / len(v) for k, v in recorded.items()}
        metrics.update(self.change_metrics(data))
        metrics["train/decision_reward"] = float(np.mean(batch.rewards))
        self.obs_norm.update(batch.obs.reshape(-1, self.obs_dim))
        return metrics

    @property
    def _per_minibatch_advantages(self) -> bool:
        return self.config.normalize_advantages and self.config.advantage_scope == "minibatch"

    def _update_data(self, batch: Transitions) -> dict[str, torch.Tensor]:
        """The update's per-decision tensors ``[T*N, ...]``: the batch, pi_old's mean and scale and the actions'
        log-probabilities under it, the critic's values, the returns and the advantages (standardised over the
        batch unless per minibatch)."""
        c = self.config
        # The observation statistics are updated only after the update, so that pi_old is exactly the policy the
        # actors sampled with (same normalisation): the importance ratio and the trust region are centred on it.
        rewards = self.reward_norm(batch.rewards, batch.terminated | batch.truncated, batch.lengths)
        data = self.flat_tensors(batch)
        with torch.no_grad():
            old_mean, old_scale = self.distribution(data)
            data["old_mean"], data["old_scale"] = old_mean, old_scale
            data["old_log_prob"] = gaussian_log_prob(data["actions"], old_mean, old_scale, self.policy.full)
            shape = batch.rewards.shape
            if c.use_critic:
                values = self.critic(data["obs"]).numpy().reshape(shape)
                next_values = self.critic(data["next_obs"]).numpy().reshape(shape)
                lam = c.gae_lambda
            else:  # Monte-Carlo returns of each decision: lambda = 1 with a zero baseline
                values = next_values = np.zeros(shape)
                lam = 1.0
        advantages, returns = self.advantages_and_returns(batch, rewards, values, next_values, lam)
        data["returns"] = torch.as_tensor(returns.reshape(-1), dtype=torch.float32)
        data["old_values"] = torch.as_tensor(values.reshape(-1), dtype=torch.float32)
        adv = torch.as_tensor(advantages.reshape(-1), dtype=torch.float32)
        if c.normalize_advantages and not self._per_minibatch_advantages:
            adv = standardize(adv)
        data["advantages"] = adv
        return data

    def _joint_step(self, mb: dict[str, torch.Tensor], epoch: int, record) -> None:
        """One minibatch step of the joint form (config ``update_form: joint``, SB3's): one loss, one gradient
        clip over both networks."""
        c = self.config
        loss, info = self.policy_loss(mb)
        critic_loss = self.critic_loss(mb)
        zero_grad(self._policy_params)
        zero_grad(self._critic_params)
        (loss + c.value_coef * critic_loss).backward()
        self.clip_grad(self.policy, self.critic)
        self.policy_optimizer.step()
        self.critic_optimizer.step()
        record("loss/policy", loss)
        record("loss/critic", critic_loss)
        for k, v in info.items():
            record(k, v)

    def _separate_step(self, mb: dict[str, torch.Tensor], epoch: int, record) -> None:
        """One minibatch step of the separate form (the paper's): the policy while ``epoch < epochs``, the critic
        while ``epoch < epochs_critic``, each clipped and stepped on its own."""
        c = self.config
        policy_step = epoch < c.epochs
        critic_step = c.use_critic and epoch < c.epochs_critic
        # The two networks share no parameter and the critic loss does not read the policy, so one backward pass
        # of the sum gives each network exactly the gradient of its own loss (the sum's backward hands the same
        # gradient to both terms); the clips and steps follow in the separate form's order.
        losses = []
        if policy_step:
            loss, info = self.policy_loss(mb)
            zero_grad(self._policy_params)
            losses.append(loss)
        if critic_step:
            critic_loss = self.critic_loss(mb)
            zero_grad(self._critic_params)
            losses.append(critic_loss)
        if not losses:
            return
        (losses[0] + losses[1] if len(losses) == 2 else losses[0]).backward()
        if policy_step:
            self.clip_grad(self.policy)
            self.policy_optimizer.step()
            record("loss/policy", loss)
            for k, v in info.items():
                record(k, v)
        if critic_step:
            self.clip_grad(self.critic)
            self.critic_optimizer.step()
            record("loss/critic", critic_loss)

    def after_policy_epochs(self, data: dict[str, torch.Tensor]) -> None:
        """Hook after the last policy epoch (TRPL installs the projected shared covariance here)."""

    # ---- pieces ------------------------------------------------------------------------------------------------
    def advantages_and_returns(
        self, batch: Transitions, rewards: np.ndarray, values: np.ndarray, next_values: np.ndarray, lam: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """GAE advantages and critic targets ``[T, N]`` of ``batch`` (rewards possibly normalised).

        Which decisions bootstrap: a terminated one never; a black-box decision (a whole episode) never; a
        time-limit truncation only if :func:`mp3rl.algorithms.gae.bootstraps_time_limit` says so (gamma < 1 and
        ``bootstrap_truncated``), otherwise the time limit counts as the end of the task.
        """
        c = self.config
        terminated, truncated = batch.terminated, batch.truncated
        if self.sample_kind is SampleKind.EPISODES:  # a decision is a whole episode: nothing to bootstrap
            terminated = np.ones_like(terminated)
        elif not bootstraps_time_limit(c.gamma, c.bootstrap_truncated):
            terminated = terminated | truncated
        return segment_gae(rewards, values, next_values, terminated, truncated, batch.lengths, c.gamma, lam)

    def flat_tensors(self, batch: Transitions) -> dict[str, torch.Tensor]:
        """``[T, N, ...]`` arrays flattened to ``[T*N, ...]`` float tensors (observations normalised)."""
        n = batch.rewards.size
        data = {
            "obs": torch.as_tensor(self.obs_norm(batch.obs.reshape(n, self.obs_dim))),
            "next_obs": torch.as_tensor(self.obs_norm(batch.next_obs.reshape(n, self.obs_dim))),
            "actions": torch.as_tensor(batch.actions.reshape(n, self.act_dim), dtype=torch.float32),
        }
        for key, value in batch.policy_info.items():
            if key not in ("log_prob", "mean"):
                data["info/" + key] = torch.as_tensor(value.reshape(n, *value.shape[2:]))
        return data

    def critic_loss(self, mb: dict[str, torch.Tensor]) -> torch.Tensor:
        """Squared error to the value targets (eq. 7); PPO variants clip it around the old values."""
        values = self.critic(mb["obs"])
        loss = (values - mb["returns"]) ** 2
        clip = getattr(self.config, "critic_clip", None)
        if clip is not None:
            clipped = mb["old_values"] + (values - mb["old_values"]).clamp(-clip, clip)
            clipped_loss = (clipped - mb["returns"]) ** 2
            if self.config.critic_clip_form == "clipped":  # type: ignore[attr-defined]
                loss = clipped_loss
            else:
                loss = torch.maximum(loss, clipped_loss)
        return loss.mean()

    def clip_grad(self, *modules: torch.nn.Module) -> None:
        """Clip the gradient norm of ``modules``' parameters taken together to ``max_grad_norm`` (if set)."""
        if self.config.max_grad_norm is not None:
            params = self._parameter_lists.get(modules)
            if params is None:  # listed once: walking the modules costs more than the clip of a small network
                params = self._parameter_lists[modules] = [p for module in modules for p in module.parameters()]
            torch.nn.utils.clip_grad_norm_(params, self.config.max_grad_norm)

    @torch.no_grad()
    def change_metrics(self, data: dict[str, torch.Tensor]) -> dict[str, float]:
        """KL(new || old) of the network output, split into mean and covariance parts, and the entropy."""
        mean, scale = self.distribution(data)
        mean_part, cov_part = gaussian_kl(mean, scale, data["old_mean"], data["old_scale"], diag=not self.policy.full)
        return {
            "trust_region/kl_mean": float(mean_part.mean()),
            "trust_region/kl_cov": float(cov_part.mean()),
            "trust_region/kl_mean_max": float(mean_part.max()),
            "trust_region/kl_cov_max": float(cov_part.max()),
            "trust_region/entropy": float(gaussian_entropy(scale, self.policy.full).mean()),
        }

    def state_dict(self) -> dict[str, Any]:
        return {
            "policy": copy.deepcopy(self.policy.state_dict()),
            "critic": copy.deepcopy(self.critic.state_dict()),
            "policy_optimizer": copy.deepcopy(self.policy_optimizer.state_dict()),
            "critic_optimizer": copy.deepcopy(self.critic_optimizer.state_dict()),
            "obs_norm": self.obs_norm.state_dict(),
            "reward_norm": self.reward_norm.state_dict(),
            "generator": self.generator.get_state(),
            "iteration": self.iteration,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.policy.load_state_dict(state["policy"])
        self.critic.load_state_dict(state["critic"])
        load_adam_state(self.policy_optimizer, state["policy_optimizer"])
        load_adam_state(self.critic_optimizer, state["critic_optimizer"])
        self.obs_norm.load_state_dict(state["obs_norm"])
        self.reward_norm.load_state_dict(state["reward_norm"])
        self.generator.set_state(state["generator"])
        self.iteration = state["iteration"]
