"""Unit checks of the baselines' building blocks: CMORE's surrogate and bounded update, ES's antithetic sampling
and gradient estimate, NDP's DMP rollout and plan bookkeeping."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from mp3rl.algorithms.base import Transitions
from mp3rl.algorithms.cmore import CMORE, fit_surrogate, gaussian_entropy
from mp3rl.algorithms.config import CMOREConfig, ESConfig, NDPConfig, build_config
from mp3rl.algorithms.es import ES, centered_ranks
from mp3rl.algorithms.ndp import NDP, NDPNet
from mp3rl.envs.primitives import DMP


def episode_batch(obs, actions, rewards, policy_info=None):
    """``[T=1, N]`` one-decision episodes."""
    n = len(rewards)
    return Transitions(
        obs=obs[None],
        actions=actions[None],
        rewards=rewards[None],
        next_obs=obs[None],
        terminated=np.zeros((1, n), bool),
        truncated=np.ones((1, n), bool),
        lengths=np.full((1, n), 50),
        policy_info={k: v[None] for k, v in (policy_info or {}).items()},
    )


# ---- CMORE ---------------------------------------------------------------------------------------------------
def test_surrogate_regression_recovers_a_quadratic_exactly():
    rng = np.random.default_rng(0)
    d, dc, n = 3, 2, 400
    m = rng.normal(size=(d, d))
    quad = -(m @ m.T)
    lin, cross = rng.normal(size=d), rng.normal(size=(d, dc))
    u, c = rng.normal(size=(n, d)), rng.normal(size=(n, dc))
    y = (
        np.einsum("ni,ij,nj->n", u, quad, u)
        + u @ lin
        + 2 * np.einsum("ni,ij,nj->n", u, cross, c)
        + (c**2).sum(1)
        + c @ [0.3, -0.2]
        + 1.5
    )
    q_hat, l_hat, d_hat = fit_surrogate(u, c, y, ridge=1e-12)
    np.testing.assert_allclose(q_hat, quad, atol=1e-6)
    np.testing.assert_allclose(l_hat, lin, atol=1e-6)
    np.testing.assert_allclose(d_hat, cross, atol=1e-6)


def test_cmore_update_meets_the_kl_bound_and_moves_towards_the_optimum():
    d, dc, n = 4, 2, 200
    rng = np.random.default_rng(1)
    target = rng.normal(size=(d, dc))
    config = build_config(CMOREConfig, {"num_samples": n, "kl_bound": 0.1, "init_std": 1.0}, "test")
    algo = CMORE(gym.spaces.Box(-1, 1, (dc,)), gym.spaces.Box(-np.inf, np.inf, (d,)), config, seed=0)
    policy = algo.make_policy()
    policy.load_weights(algo.policy_weights())
    ctx = rng.uniform(-1, 1, (n, dc))
    theta, _ = policy.act(ctx)
    rewards = -((theta - ctx @ target.T) ** 2).sum(1)
    old_mean, old_cov = algo.mean(ctx), algo.cov.copy()
    error_before = np.mean((algo.mean(ctx) - ctx @ target.T) ** 2)
    metrics = algo.update(episode_batch(ctx, theta, rewards))
    kl = algo.kl(old_mean, old_cov, ctx)
    assert kl == pytest.approx(metrics["trust_region/kl"])
    assert 0.9 * 0.1 <= kl <= 1.01 * 0.1  # the bound is active (the optimum is far) and met
    beta = 0.99 * (gaussian_entropy(old_cov) + 75.0) - 75.0
    assert gaussian_entropy(algo.cov) >= beta - 1e-6
    assert np.mean((algo.mean(ctx) - ctx @ target.T) ** 2) < error_before


# ---- ES ------------------------------------------------------------------------------------------------------
def linear_es(num_samples=400, **kw):
    config = build_config(
        ESConfig, dict(num_samples=num_samples, hidden_layers=(), noise_std=0.1, lr=0.01, **kw), "test"
    )
    return ES(gym.spaces.Box(-1, 1, (1,)), gym.spaces.Box(-np.inf, np.inf, (3,)), config, seed=0)


def test_es_sample_index_selects_antithetic_pairs():
    es = linear_es(num_samples=8)
    policy = es.make_policy()
    policy.load_weights(es.policy_weights())
    obs = np.ones((8, 1))
    out, info = policy.act(obs, sample_index=np.arange(8))
    centre, _ = policy.act(obs[:1], deterministic=True)
    np.testing.assert_array_equal(info["sample_index"], np.arange(8))
    # a linear policy's outputs of theta + s and theta - s average to theta's output
    np.testing.assert_allclose(0.5 * (out[0::2] + out[1::2]), np.repeat(centre, 4, 0), atol=1e-6)
    assert not np.allclose(out[0], out[2])  # different pairs use different perturbations


def test_es_step_follows_the_fitness_gradient():
    es = linear_es(fitness_shaping="standardize", weight_decay=0.0)
    policy = es.make_policy()
    policy.load_weights(es.policy_weights())
    g = np.array([1.0, -2.0, 0.5])
    obs = np.ones((400, 1))
    out, info = policy.act(obs, sample_index=np.arange(400))
    theta_before = es.theta.detach().clone()
    es.update(episode_batch(obs, out, out @ g, info))
    step = (es.theta.detach() - theta_before).numpy()
    # output = W * 1 + b, so the fitness gradient w.r.t. (W, b) is (g, g); Adam's first step is lr * sign(gradient)
    expected = np.concatenate([g, g])
    np.testing.assert_array_equal(np.sign(step), np.sign(expected))
    np.testing.assert_allclose(np.abs(step), 0.01, rtol=1e-3)
    np.testing.assert_allclose(centered_ranks(np.array([3.0, 1.0, 2.0])), [0.5, -0.5, 0.0])


# ---- NDP -----------------------------------------------------------------------------------------------------
def ndp_config(**kw):
    return build_config(
        NDPConfig, dict(num_basis=3, replan_every=4, weights_scale=5.0, hidden_layers=(8,), **kw), "test"
    )


def test_ndp_rollout_equals_integrating_the_dmp():
    config = ndp_config()
    net = NDPNet(obs_dim=3, act_dim=2, config=config)
    obs, y0, dy0 = torch.randn(5, 3), torch.randn(5, 2), torch.randn(5, 2)
    with torch.no_grad():
        net.params_net[-1].weight.normal_()  # non-trivial DMP parameters
        pos, vel = net.plan(obs, y0, dy0)
        params = net.params_net(obs).double()
    dmp = DMP(
        num_dof=2,
        num_basis=3,
        tau=1.0,
        alpha=config.dmp_alpha,
        alpha_phase=config.dmp_alpha_phase,
        weights_scale=config.weights_scale,
    )
    times = torch.arange(1, 5, dtype=torch.float64).expand(5, 4) / 4
    ref_pos, ref_vel = dmp.trajectory(params, times, torch.zeros(5, dtype=torch.float64), y0.double(), dy0.double())
    np.testing.assert_allclose(pos, ref_pos, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(vel, ref_vel, rtol=1e-4, atol=1e-4)


def test_ndp_actor_chains_plans_and_resets_at_episode_start():
    algo = NDP(gym.spaces.Box(-1, 1, (3,)), gym.spaces.Box(-1, 1, (2,)), ndp_config(), seed=0)
    with torch.no_grad():
        algo.policy.params_net[-1].weight.normal_()
        algo.policy.params_net[-1].bias.normal_()
    policy = algo.make_policy()
    policy.load_weights(algo.policy_weights())
    obs = np.random.default_rng(0).normal(size=(9, 2, 3))
    infos = []
    for t in range(9):
        start = np.array([t == 0, t in (0, 6)])  # env 1 starts a new episode at t = 6
        _, info = policy.act(obs[t], deterministic=True, episode_start=start)
        infos.append(info)
    steps = np.array([i["plan_step"] for i in infos])
    np.testing.assert_array_equal(steps[:, 0], [0, 1, 2, 3, 0, 1, 2, 3, 0])
    np.testing.assert_array_equal(steps[:, 1], [0, 1, 2, 3, 0, 1, 0, 1, 2])
    # plan 2 of env 0 starts where plan 1's DMP ended (its last mean action), env 1's new episode at rest
    np.testing.assert_allclose(infos[4]["plan_y0"][0], infos[3]["mean"][0], rtol=1e-6)
    np.testing.assert_array_equal(infos[6]["plan_y0"][1], 0.0)
    np.testing.assert_array_equal(infos[6]["plan_obs"][1], obs[6, 1])
    # the learner recomputes the same means from policy_info, differentiably
    data = {
        "info/" + k: torch.as_tensor(np.stack([i[k] for i in infos]).reshape(18, *infos[0][k].shape[1:]))
        for k in ("plan_obs", "plan_y0", "plan_dy0", "plan_step")
    }
    mean, _ = algo.distribution(data)
    np.testing.assert_allclose(mean.detach(), np.stack([i["mean"] for i in infos]).reshape(18, 2), rtol=1e-5, atol=1e-6)
    mean.sum().backward()
    assert algo.policy.params_net[0].weight.grad.abs().sum() > 0
