"""Evolution strategies (Salimans et al. 2017), on a deterministic policy network context -> MP parameters.

One iteration evaluates ``num_samples`` parameter vectors theta +- sigma eps_j, j < P = num_samples / 2 (antithetic
pairs: "the population size of ES is always half the number of samples", appendix F), each on one episode of the
black-box MP env (``SampleKind.EPISODES``). Decision ``i`` of the iteration's budget (``sample_index`` = t * N + n)
uses perturbation ``j = i // 2`` with sign ``+`` for even and ``-`` for odd ``i``. The gradient estimate

    g = 1 / (num_samples sigma) sum_i F_i s_i eps_{j(i)} - weight_decay theta

uses centred-rank fitness F (or standardised returns) and feeds Adam (ascent). The search space is the flat vector
theta of the network's weights and biases; sigma = ``ESConfig.noise_std`` (default 0.02, Salimans et al.'s value;
the tables' "initial std" of 1.0 belongs to the Gaussian policies and is not used here, docs/deviations.md 4.6). The perturbations are regenerated
on each actor from a per-iteration seed, so the weights sent to actors stay small.
"""

from __future__ import annotations

import copy
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch.func import functional_call

from mp3rl.algorithms.base import Algorithm, SampleKind, Transitions
from mp3rl.algorithms.config import ESConfig
from mp3rl.algorithms.networks import mlp
from mp3rl.algorithms.onpolicy import space_dims


def flat_parameters(module: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in module.parameters()])


def unflatten(module: torch.nn.Module, flat: torch.Tensor) -> dict[str, torch.Tensor]:
    """Name -> tensor views of ``flat`` shaped like ``module``'s parameters."""
    out, i = {}, 0
    for name, p in module.named_parameters():
        out[name] = flat[i : i + p.numel()].view_as(p)
        i += p.numel()
    return out


def perturbations(seed: int, population: int, num_params: int) -> torch.Tensor:
    """``[population, num_params]`` standard-normal perturbations of one iteration."""
    return torch.randn((population, num_params), generator=torch.Generator().manual_seed(seed))


def centered_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks scaled to [-0.5, 0.5] (ties broken by order), Salimans et al.'s fitness shaping."""
    ranks = np.empty(len(x))
    ranks[np.argsort(x, kind="stable")] = np.arange(len(x))
    return ranks / max(len(x) - 1, 1) - 0.5


class ESPolicy:
    """Actor-side ES policy: theta plus the perturbation that ``sample_index`` selects (deterministic: theta)."""

    def __init__(self, net: torch.nn.Module, population: int, noise_std: float) -> None:
        self.net = copy.deepcopy(net).requires_grad_(False)
        self.population, self.noise_std = population, noise_std
        self.theta = flat_parameters(self.net)
        self.noise = torch.zeros(population, self.theta.numel())

    def seed(self, seed: int) -> None:
        """ES samples no noise on the actor (the perturbations come with the weights)."""

    @torch.no_grad()
    def act(self, obs, *, deterministic=False, episode_start=None, sample_index=None):
        obs_t = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
        if deterministic or sample_index is None:
            params = unflatten(self.net, self.theta)
            return functional_call(self.net, params, (obs_t,)).numpy(), {}
        index = np.asarray(sample_index) % (2 * self.population)
        out = []
        for b, i in enumerate(index):
            sign = 1.0 if i % 2 == 0 else -1.0
            theta = self.theta + sign * self.noise_std * self.noise[i // 2]
            out.append(functional_call(self.net, unflatten(self.net, theta), (obs_t[b : b + 1],))[0])
        return torch.stack(out).numpy(), {"sample_index": index.astype(np.int64)}

    def load_weights(self, weights: dict[str, Any]) -> None:
        self.theta = weights["theta"].clone()
        self.noise = perturbations(weights["noise_seed"], self.population, self.theta.numel())


class ES(Algorithm):
    name = "es"
    sample_kind = SampleKind.EPISODES

    def __init__(self, obs_space: gym.Space, action_space: gym.Space, config: ESConfig, seed: int) -> None:
        self.config = c = config
        torch.manual_seed(seed)
        self.obs_dim, self.act_dim = space_dims(obs_space, action_space)
        self.population = c.num_samples // 2
        # Small output gain: the unperturbed policy starts near zero MP parameters, the perturbations explore.
        self.net = mlp(self.obs_dim, c.hidden_layers, self.act_dim, c.activation, out_gain=0.01)
        self.theta = torch.nn.Parameter(flat_parameters(self.net))
        self.optimizer = torch.optim.Adam([self.theta], lr=c.lr)
        self.seed_generator = np.random.default_rng(seed)
        self.noise_seed = int(self.seed_generator.integers(2**31))

    @property
    def samples_per_iteration(self) -> int:
        return self.config.num_samples

    def make_policy(self) -> ESPolicy:
        return ESPolicy(self.net, self.population, self.config.noise_std)

    def policy_weights(self) -> dict[str, Any]:
        return {"theta": self.theta.detach().clone(), "noise_seed": self.noise_seed}

    def update(self, batch: Transitions) -> dict[str, float]:
        c = self.config
        if "sample_index" not in batch.policy_info:
            raise ValueError("ES needs policy_info['sample_index'] (the batch must come from ESPolicy.act)")
        index = batch.policy_info["sample_index"].reshape(-1)
        returns = batch.rewards.reshape(-1).astype(np.float64)
        if c.fitness_shaping == "centered_rank":
            fitness = centered_ranks(returns)
        else:
            fitness = (returns - returns.mean()) / (returns.std() + 1e-8)
        noise = perturbations(self.noise_seed, self.population, self.theta.numel())
        signs = torch.as_tensor(np.where(index % 2 == 0, 1.0, -1.0), dtype=torch.float32)
        weights = torch.as_tensor(fitness, dtype=torch.float32) * signs
        grad = (weights[:, None] * noise[torch.as_tensor(index // 2)]).sum(0) / (len(index) * c.noise_std)
        self.optimizer.zero_grad()
        # Adam minimises: hand it the negative ascent direction (with L2 decay pulling theta towards 0).
        self.theta.grad = -(grad - c.weight_decay * self.theta.detach())
        self.optimizer.step()
        self.noise_seed = int(self.seed_generator.integers(2**31))
        return {
            "train/return_mean": float(returns.mean()),
            "train/return_max": float(returns.max()),
            "loss/grad_norm": float(grad.norm()),
            "train/theta_norm": float(self.theta.detach().norm()),
        }

    def state_dict(self) -> dict[str, Any]:
        return {
            "theta": self.theta.detach().clone(),
            "optimizer": copy.deepcopy(self.optimizer.state_dict()),
            "seed_generator": copy.deepcopy(self.seed_generator.bit_generator.state),
            "noise_seed": self.noise_seed,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        with torch.no_grad():
            self.theta.copy_(state["theta"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.seed_generator.bit_generator.state = copy.deepcopy(state["seed_generator"])
        self.noise_seed = state["noise_seed"]
