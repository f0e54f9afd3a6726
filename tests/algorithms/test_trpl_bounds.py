"""A TRPL update keeps KL(new || old) within the bounds (projected policy exactly, per state; the network output,
which the next iteration samples from, approximately: the trust-region loss pulls it onto its projection)."""

import copy

import gymnasium as gym
import numpy as np
import pytest
import torch

from mp3rl.algorithms.registry import env_kwargs, make_algorithm, resolve_config
from mp3rl.algorithms.sampling import RolloutWorker
from mp3rl.envs import make


def gaussian_kl_parts(mean, scale, old_mean, old_scale, full):
    """Independent reference: KL(N(mean, S) || N(old_mean, S_old)) per state, (mean part, covariance part).

    mean part = 1/2 (mu_old - mu)^T S_old^-1 (mu_old - mu);
    cov part  = 1/2 (tr(S_old^-1 S) - d + log |S_old| / |S|).
    """
    d = mean.shape[-1]
    if full:
        diff = torch.linalg.solve_triangular(old_scale, (old_mean - mean).unsqueeze(-1), upper=False).squeeze(-1)
        m = torch.linalg.solve_triangular(old_scale, scale, upper=False)
        trace = (m**2).sum((-1, -2))
        log_det = 2 * (
            torch.log(torch.diagonal(old_scale, dim1=-2, dim2=-1)).sum(-1)
            - torch.log(torch.diagonal(scale, dim1=-2, dim2=-1)).sum(-1)
        )
    else:
        diff = (old_mean - mean) / old_scale
        trace = ((scale / old_scale) ** 2).sum(-1)
        log_det = 2 * (torch.log(old_scale).sum(-1) - torch.log(scale).sum(-1))
    return 0.5 * (diff**2).sum(-1), 0.5 * (trace - d + log_det)


def run_update(algorithm, task, overrides, env_fn):
    config = resolve_config(algorithm, task, overrides)
    env = env_fn(config)
    algo = make_algorithm(algorithm, env.observation_space, env.action_space, config, seed=0)
    worker = RolloutWorker(
        lambda: env_fn(config), None, algo.sample_kind, 4, 0, 0, algo.make_policy(), num_threads=None
    )
    batch, _ = worker.sample(algo.policy_weights(), 0, -(-config.num_samples // 4), 4)
    old = copy.deepcopy(algo.policy)
    sampling_norm = copy.deepcopy(algo.obs_norm)
    metrics = algo.update(batch)
    # update() normalises with the statistics the actors sampled with (it updates them only afterwards)
    obs = torch.as_tensor(sampling_norm(batch.obs.reshape(-1, algo.obs_dim)))
    with torch.no_grad():
        old_mean, old_scale = old(obs)
        mean, scale = algo.policy(obs)
        proj_mean, proj_scale = algo.project(mean, scale, old_mean, old_scale)
    return config, algo, metrics, (old_mean, old_scale, mean, scale, proj_mean, proj_scale)


@pytest.mark.parametrize("case", ["step_diag_contextual", "bb_full"])
def test_update_respects_the_bounds(case):
    if case == "step_diag_contextual":
        algorithm, task = "trpl", "Pendulum-v1"
        overrides = dict(
            num_samples=512, num_minibatches=8, epochs=10, lr=3e-3, contextual_std=True, eps_mean=0.01, eps_cov=0.001
        )
        env_fn = lambda config: gym.make("Pendulum-v1")  # noqa: E731
        task = "mp3rl/PointReach-v0"  # preset source only; the spaces come from Pendulum
    else:
        algorithm, task = "mp3-bb", "mp3rl/PointReach-v0"
        overrides = dict(num_samples=32, epochs=50, lr=3e-3, eps_mean=0.05, eps_cov=0.0005)
        env_fn = lambda config: make(task, **env_kwargs(algorithm, config))  # noqa: E731
    config, algo, metrics, (om, os_, m, s, pm, ps) = run_update(algorithm, task, overrides, env_fn)
    full = algo.policy.full
    # independent KL (networks' own formula) of the projected new policy, per state
    kl_mean_p, kl_cov_p = gaussian_kl_parts(pm, ps, om, os_, full)
    rel = 5e-3  # float32 networks: the projection's bound holds to ~1e-3 relative (exact in float64, see projections)
    assert float(kl_mean_p.max()) <= config.eps_mean * (1 + rel) + 1e-7
    assert float(kl_cov_p.max()) <= config.eps_cov * (1 + rel) + 1e-7
    # the learning rate is large enough that the raw network left the trust region somewhere ...
    kl_mean, kl_cov = gaussian_kl_parts(m, s, om, os_, full)
    assert float(kl_mean.max()) > config.eps_mean or float(kl_cov.max()) > config.eps_cov
    # ... so the projection was active, yet the network stays close to the bounds on average
    assert float(kl_mean.mean()) <= 2.0 * config.eps_mean
    assert float(kl_cov.mean()) <= 2.0 * config.eps_cov
    if not config.contextual_std:  # a shared covariance is set to its projection: the bound holds exactly
        assert float(kl_cov.max()) <= config.eps_cov * (1 + rel) + 1e-7
    np.testing.assert_allclose(metrics["trust_region/kl_mean"], float(kl_mean.mean()), rtol=1e-4)
    np.testing.assert_allclose(
        metrics["trust_region/kl_cov_projected_max"], float(kl_cov_p.max()), rtol=1e-4, atol=1e-6
    )
