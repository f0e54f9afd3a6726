"""Neural dynamic policies (NDP; Bahl et al. 2020), the paper's step-based DMP baseline, trained with PPO.

Every k env steps (``replan_every``, and at every episode start) the network maps the observation to the parameters
of a DMP over the action dimensions (``num_basis`` weights and a goal per dimension; the weights multiplied by
``weights_scale``, the value the paper's appendix F tunes per task). The DMP (eq. 8, tau = one plan;
:class:`mp3rl.envs.primitives.DMP`, RK4) is rolled out differentiably (see :class:`NDPNet`) from the DMP state where
the previous plan ended (rest at the origin at an episode start), and its position at step i of the plan is the mean action of that
env step: a_{t+i} ~ N(y_DMP(t+i), diag(sigma^2)), sigma state-independent.

This is an *action-space adaptation* of NDP for the paper's torque-controlled tasks (docs/deviations.md, item
4.10). It differs from the original (Bahl et al. 2020, code ``shikharbahl/neural-dynamic-policies``,
``DMPNet.forward`` with ``goal_type='int_path'``) in four ways:

* DMP state: here the DMP lives in the action space and starts where the previous plan's DMP ended (the last mean
  action and its velocity; rest at 0 at an episode start). The original starts each plan from the *observed*
  state, y0 = obs[state_index] and dy0 = obs[vel_index] (robot positions and velocities).
* Output: here the DMP position y(t+i) *is* the mean action (a torque or normalised action). The original outputs
  position deltas a_{t+i} = y(t+i+1) - y(t+i) for position-controlled robots (end-effector displacement).
* Scaling: here only the weights are multiplied by ``weights_scale`` (the goal is unscaled); the original
  multiplies the whole network output, goal and weights, by 100 (``self.last_fc(h) * 100``).
* Integration and forcing: here eq. 8 with f(x) = x b(x)^T w (normalised RBFs, RK4); the original uses
  f(x) = x (g - y0) psi(x)^T w / sum psi (Ijspeert et al.'s amplitude scaling), Euler with 10 substeps per step.

The original's variant is not offered: on a torque-controlled task a DMP started at the observed joint positions
produces joint-position increments, which are not torques; making it act would need a tracking controller between
the DMP and the env, which is MP3's design (with step-wise exploration), not NDP's. It fits only tasks whose action
is a position increment (Meta-World's end-effector displacement), where the paper's table-3 scale of 100 is the
original's hard-coded value.

Each env step is one PPO sample (``SampleKind.STEPS``). To recompute the mean during the update the actor stores,
per step, the observation the plan was made on (``plan_obs``), the DMP start state (``plan_y0``, ``plan_dy0``) and
the step index inside the plan (``plan_step``) in ``policy_info``; gradients flow through the DMP into the network
(the start state is data: the previous plan's output is not differentiated through).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch
from torch import nn

from mp3rl.algorithms.base import SampleKind
from mp3rl.algorithms.config import NDPConfig
from mp3rl.algorithms.networks import gaussian_log_prob, inverse_softplus, mlp
from mp3rl.algorithms.normalization import ObservationNormalizer
from mp3rl.algorithms.ppo import PPO
from mp3rl.envs.primitives import DMP


class NDPNet(nn.Module):
    """Observation -> DMP parameters ``[B, act_dim, num_basis + 1]`` (weights, goal), and the plan's rollout.

    The DMP is a linear ODE, so its RK4 solution is linear in (weights, goal, y0, dy0), with the same coefficients
    for every action dimension. The rollout over the k steps of a plan is therefore precomputed once as the DMP's
    response to unit inputs (``self.dmp.trajectory`` on a batch of unit vectors) and applied as one matmul; this is
    the same integrator's output, exactly, and keeps the per-step Python loop out of every minibatch.

    Attributes:
        full: False (diagonal exploration noise), for the shared on-policy code.
    """

    full = False

    def __init__(self, obs_dim: int, act_dim: int, config: NDPConfig) -> None:
        super().__init__()
        self.act_dim, self.k, self.num_basis = act_dim, config.replan_every, config.num_basis
        self.params_net = mlp(
            obs_dim, config.hidden_layers, act_dim * (config.num_basis + 1), config.activation, out_gain=0.01
        )
        self.min_std = config.min_std
        self.raw_std = nn.Parameter(torch.full((act_dim,), inverse_softplus(config.init_std - config.min_std)))
        self.dmp = DMP(
            num_dof=1,
            num_basis=config.num_basis,
            tau=1.0,
            alpha=config.dmp_alpha,
            phase="exp",
            alpha_phase=config.dmp_alpha_phase,
            weights_scale=config.weights_scale,
        )
        pos_map, vel_map = self.unit_responses()
        self.register_buffer("pos_map", pos_map, persistent=False)
        self.register_buffer("vel_map", vel_map, persistent=False)

    def unit_responses(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``[k, num_basis + 3]`` position / velocity responses to unit (w_1..w_N, g, y0, dy0)."""
        n = self.num_basis + 3
        eye = np.eye(n)
        params, y0, dy0 = eye[:, : self.num_basis + 1], eye[:, -2:-1], eye[:, -1:]
        times = np.broadcast_to((np.arange(self.k) + 1.0) / self.k, (n, self.k))
        pos, vel = self.dmp.trajectory(params, times, np.zeros(n), y0, dy0)  # [n, k, 1]
        return (
            torch.as_tensor(pos[..., 0].T, dtype=torch.float32),
            torch.as_tensor(vel[..., 0].T, dtype=torch.float32),
        )

    def std(self) -> torch.Tensor:
        return self.min_std + nn.functional.softplus(self.raw_std)

    def plan(self, obs: torch.Tensor, y0: torch.Tensor, dy0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """DMP positions and velocities ``[B, k, act_dim]`` of the k steps of a plan made on ``obs [B, obs_dim]``
        from the DMP state ``y0, dy0 [B, act_dim]`` (time unit: one plan, tau = 1)."""
        params = self.params_net(obs).view(-1, self.act_dim, self.num_basis + 1)
        z = torch.cat([params, y0[..., None], dy0[..., None]], dim=-1)  # [B, d, N + 3]
        return (torch.einsum("kj,bdj->bkd", self.pos_map, z), torch.einsum("kj,bdj->bkd", self.vel_map, z))


class NDPActor:
    """Actor-side NDP policy with per-env plan state (reset where ``episode_start``)."""

    def __init__(self, net: NDPNet, obs_norm: ObservationNormalizer, seed: int = 0) -> None:
        self.net = copy.deepcopy(net).requires_grad_(False)
        self.obs_norm = copy.deepcopy(obs_norm)
        self.generator = torch.Generator().manual_seed(seed)
        self.state: dict[str, np.ndarray] | None = None

    def seed(self, seed: int) -> None:
        self.generator.manual_seed(seed)

    def _reset_state(self, batch: int, obs_dim: int) -> None:
        d, k = self.net.act_dim, self.net.k
        self.state = {
            "y": np.zeros((batch, d), np.float32),
            "dy": np.zeros((batch, d), np.float32),
            "pos": np.zeros((batch, k, d), np.float32),
            "vel": np.zeros((batch, k, d), np.float32),
            "step": np.zeros(batch, np.int64),
            "plan_obs": np.zeros((batch, obs_dim)),
            "plan_y0": np.zeros((batch, d), np.float32),
            "plan_dy0": np.zeros((batch, d), np.float32),
        }

    @torch.no_grad()
    def act(self, obs, *, deterministic=False, episode_start=None, sample_index=None):
        obs = np.asarray(obs, np.float64)
        batch = obs.shape[0]
        if self.state is None or self.state["y"].shape[0] != batch:
            self._reset_state(batch, obs.shape[1])
            episode_start = np.ones(batch, bool)
        s = self.state
        if episode_start is not None:
            start = np.asarray(episode_start, bool)
            s["y"][start], s["dy"][start], s["step"][start] = 0.0, 0.0, 0
        replan = s["step"] % self.net.k == 0
        if replan.any():
            idx = np.flatnonzero(replan)
            s["plan_obs"][idx], s["plan_y0"][idx], s["plan_dy0"][idx] = obs[idx], s["y"][idx], s["dy"][idx]
            pos, vel = self.net.plan(
                torch.as_tensor(self.obs_norm(obs[idx])), torch.as_tensor(s["y"][idx]), torch.as_tensor(s["dy"][idx])
            )
            s["pos"][idx], s["vel"][idx] = pos.numpy(), vel.numpy()
            s["step"][idx] = 0
        i = s["step"].copy()
        rows = np.arange(batch)
        mean = torch.as_tensor(s["pos"][rows, i])
        std = self.net.std().expand_as(mean)
        action = mean if deterministic else mean + std * torch.randn(mean.shape, generator=self.generator)
        info = {
            "log_prob": gaussian_log_prob(action, mean, std, False).numpy(),
            "mean": mean.numpy(),
            "plan_obs": s["plan_obs"].copy(),
            "plan_y0": s["plan_y0"].copy(),
            "plan_dy0": s["plan_dy0"].copy(),
            "plan_step": i,
        }
        # The DMP state advances along the plan (exploration noise does not feed back into it).
        s["y"], s["dy"] = s["pos"][rows, i].copy(), s["vel"][rows, i].copy()
        s["step"] = i + 1
        return action.numpy(), info

    def load_weights(self, weights: dict[str, Any]) -> None:
        self.net.load_state_dict(weights["policy"])
        self.obs_norm.load_state_dict(weights["obs_norm"])


class NDP(PPO):
    name = "ndp"
    sample_kind = SampleKind.STEPS
    config: NDPConfig

    def build_policy_net(self) -> NDPNet:
        return NDPNet(self.obs_dim, self.act_dim, self.config)

    def make_policy(self) -> NDPActor:
        return NDPActor(self.policy, self.obs_norm, seed=self.seed)

    def distribution(self, data: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean = the DMP position at each sample's step of its plan (recomputed through the network)."""
        plan_obs = data["info/plan_obs"]
        obs_n = torch.as_tensor(self.obs_norm(plan_obs.numpy()))
        pos, _ = self.policy.plan(obs_n, data["info/plan_y0"].float(), data["info/plan_dy0"].float())
        step = data["info/plan_step"].long()
        mean = pos[torch.arange(pos.shape[0]), step]
        return mean, self.policy.std().expand_as(mean)
