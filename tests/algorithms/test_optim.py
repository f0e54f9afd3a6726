"""The learners' speed-ups that must not change a number: the multi-tensor Adam, one backward pass for the two
networks of a minibatch step, SAC's slice-wise replay buffer. Each is compared bit for bit with the straightforward
computation it replaces (``torch.equal``, not closeness)."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

from mp3rl.algorithms.base import Transitions
from mp3rl.algorithms.config import PPOConfig, build_config
from mp3rl.algorithms.networks import GaussianPolicyNet, gaussian_log_prob, mlp
from mp3rl.algorithms.optim import adam, load_adam_state
from mp3rl.algorithms.sac import ReplayBuffer


@pytest.mark.parametrize(
    ("in_dim", "hidden", "out_dim", "activation"),
    [(39, (32, 32), 5, "tanh"), (21, (128, 128), 1, "relu"), (40, (256, 256), 30, "tanh"), (9, (256,), 3, "relu")],
)
def test_multi_tensor_adam_is_bit_identical_to_the_per_tensor_one(in_dim, hidden, out_dim, activation):
    torch.manual_seed(0)
    net = mlp(in_dim, hidden, out_dim, activation)
    nets = [net, copy.deepcopy(net)]
    optimisers = [
        torch.optim.Adam(nets[0].parameters(), lr=3e-4, eps=1e-5, foreach=False),
        adam(nets[1].parameters(), 3e-4, 1e-5),
    ]
    generator = torch.Generator().manual_seed(1)
    for _ in range(60):
        x = torch.randn(64, in_dim, generator=generator)
        for n, o in zip(nets, optimisers):
            o.zero_grad()
            (n(x) ** 2).mean().backward()
            o.step()
    for a, b in zip(*(n.parameters() for n in nets)):
        assert torch.equal(a, b)
    states = [list(o.state.values()) for o in optimisers]
    for sa, sb in zip(*states):
        assert all(torch.equal(sa[k], sb[k]) for k in ("step", "exp_avg", "exp_avg_sq"))
    fused = copy.deepcopy(net)
    fused_optimiser = torch.optim.Adam(fused.parameters(), lr=3e-4, eps=1e-5, fused=True)
    reference = copy.deepcopy(net)
    reference_optimiser = torch.optim.Adam(reference.parameters(), lr=3e-4, eps=1e-5, foreach=False)
    for _ in range(60):  # the fused kernel rounds differently: the check above can tell paths apart
        x = torch.randn(64, in_dim, generator=generator)
        for n, o in ((fused, fused_optimiser), (reference, reference_optimiser)):
            o.zero_grad()
            (n(x) ** 2).mean().backward()
            o.step()
    assert not all(torch.equal(a, b) for a, b in zip(fused.parameters(), reference.parameters()))


def test_loading_a_per_tensor_state_keeps_the_multi_tensor_path():
    net = mlp(3, (4,), 2, "tanh")
    old = torch.optim.Adam(net.parameters(), lr=1e-3, foreach=False)
    new = adam(net.parameters(), 1e-3)
    load_adam_state(new, old.state_dict())
    assert all(group["foreach"] is True for group in new.param_groups)


def test_ppo_minibatch_step_equals_two_separate_backward_passes():
    """The separate form's step (one backward pass of policy + critic loss) against the written-out reference: the
    policy loss's backward, clip and Adam step, then the critic's, with torch's per-tensor Adam."""
    from mp3rl.algorithms.ppo import PPO

    space_o, space_a = gym.spaces.Box(-np.inf, np.inf, (3,)), gym.spaces.Box(-np.inf, np.inf, (2,))
    config = build_config(
        PPOConfig,
        dict(
            num_samples=64,
            num_minibatches=1,
            epochs=1,
            epochs_critic=1,
            hidden_layers=(8,),
            hidden_layers_critic=(8,),
            normalize_rewards=False,
            max_grad_norm=0.5,
        ),
        "ppo",
    )
    algo = PPO(space_o, space_a, config, seed=0)
    before = copy.deepcopy(algo)
    seen = []
    policy_loss = algo.policy_loss
    algo.policy_loss = lambda mb: seen.append(mb) or policy_loss(mb)
    rng = np.random.default_rng(0)
    batch = Transitions(
        obs=rng.normal(size=(16, 4, 3)),
        actions=rng.normal(size=(16, 4, 2)),
        rewards=rng.normal(size=(16, 4)),
        next_obs=rng.normal(size=(16, 4, 3)),
        terminated=np.zeros((16, 4), bool),
        truncated=np.eye(16, 4, -12, dtype=bool),
        lengths=np.ones((16, 4), np.int64),
    )
    algo.update(batch)
    (mb,) = seen
    for net, loss_fn, lr in (
        (before.policy, before.policy_loss, config.lr),
        (before.critic, before.critic_loss, config.lr_critic),
    ):
        optimiser = torch.optim.Adam(net.parameters(), lr=lr, eps=config.adam_eps, foreach=False)
        loss = loss_fn(mb)
        loss = loss[0] if isinstance(loss, tuple) else loss
        optimiser.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(list(net.parameters()), 0.5)
        optimiser.step()
    for got, want in zip(
        [*algo.policy.parameters(), *algo.critic.parameters()],
        [*before.policy.parameters(), *before.critic.parameters()],
    ):
        assert torch.equal(got, want)


def test_replay_buffer_adds_as_one_transition_at_a_time():
    """Slice-wise writes leave what appending one at a time leaves: across the ring's end and for more transitions
    than it holds."""
    rng = np.random.default_rng(0)

    def one_at_a_time(buffer, *fields):
        for i in range(len(fields[2])):
            p = buffer.pos
            buffer.obs[p], buffer.actions[p], buffer.rewards[p] = fields[0][i], fields[1][i], fields[2][i]
            buffer.next_obs[p], buffer.terminated[p] = fields[3][i], fields[4][i]
            buffer.pos = (p + 1) % buffer.capacity
            buffer.size = min(buffer.size + 1, buffer.capacity)

    fast, slow = ReplayBuffer(7, 3, 2), ReplayBuffer(7, 3, 2)
    for n in (3, 5, 1, 16, 6):
        fields = (
            rng.normal(size=(n, 3)),
            rng.uniform(-1, 1, (n, 2)),
            rng.normal(size=n),
            rng.normal(size=(n, 3)),
            rng.random(n) < 0.3,
        )
        fast.add(*fields)
        one_at_a_time(slow, *fields)
        assert (fast.size, fast.pos) == (slow.size, slow.pos)
        for key in ("obs", "actions", "rewards", "next_obs", "terminated"):
            assert np.array_equal(getattr(fast, key), getattr(slow, key))


def test_log_prob_helper_matches_torch_distributions():
    """The update's closed-form log-density (no distribution objects) is torch's Normal / MultivariateNormal."""
    torch.manual_seed(0)
    for full in (False, True):
        net = GaussianPolicyNet(4, 3, (8,), covariance="full" if full else "diag", init_std=0.7)
        with torch.no_grad():
            if full:
                net.raw_tril.copy_(torch.tensor([0.3, -0.2, 0.1]))
            obs, x = torch.randn(10, 4), torch.randn(10, 3)
            mean, scale = net(obs)
            got = gaussian_log_prob(x, mean, scale, full)
            if full:
                want = torch.distributions.MultivariateNormal(mean, scale_tril=scale).log_prob(x)
            else:
                want = torch.distributions.Normal(mean, scale).log_prob(x).sum(-1)
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
