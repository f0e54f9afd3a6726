"""Gaussian policy, distribution helpers, critics and normalisers against independent computations."""

import numpy as np
import pytest
import torch

from mp3rl.algorithms.networks import (
    GaussianPolicyNet,
    covariance_of,
    gaussian_entropy,
    gaussian_log_prob,
    gaussian_sample,
)
from mp3rl.algorithms.normalization import ObservationNormalizer, RewardNormalizer, RunningMeanStd


@pytest.mark.parametrize("covariance", ["diag", "full"])
@pytest.mark.parametrize("contextual", [False, True])
def test_policy_initial_std_and_log_prob_match_torch_distributions(covariance, contextual):
    torch.manual_seed(0)
    net = GaussianPolicyNet(3, 4, (16,), "tanh", covariance, contextual, init_std=0.7, min_std=1e-3)
    obs = torch.randn(5, 3)
    mean, scale = net(obs)
    full = covariance == "full"
    cov = covariance_of(scale, full)
    np.testing.assert_allclose(torch.diagonal(cov, dim1=-2, dim2=-1).detach(), np.full((5, 4), 0.49), rtol=1e-5)
    if full:  # give the Cholesky factor off-diagonals, then compare with torch's MultivariateNormal
        with torch.no_grad():
            if contextual:
                net.std_net[-1].bias[4:] = torch.tensor([0.3, -0.2, 0.1, 0.05, 0.4, -0.1])
            else:
                net.raw_tril.copy_(torch.tensor([0.3, -0.2, 0.1, 0.05, 0.4, -0.1]))
        mean, scale = net(obs)
        assert torch.allclose(scale, torch.tril(scale))
        reference = torch.distributions.MultivariateNormal(mean, scale_tril=scale)
    else:
        reference = torch.distributions.Independent(torch.distributions.Normal(mean, scale), 1)
    x = torch.randn(5, 4)
    np.testing.assert_allclose(
        gaussian_log_prob(x, mean, scale, full).detach(), reference.log_prob(x).detach(), rtol=1e-5, atol=1e-5
    )
    np.testing.assert_allclose(gaussian_entropy(scale, full).detach(), reference.entropy().detach(), rtol=1e-5)


def test_full_covariance_sample_has_the_covariance():
    mean = torch.zeros(2)
    chol = torch.tensor([[1.0, 0.0], [0.8, 0.5]])
    noise = torch.randn(200_000, 2, generator=torch.Generator().manual_seed(1))
    x = gaussian_sample(mean.expand(200_000, 2), chol.expand(200_000, 2, 2), True, noise)
    np.testing.assert_allclose(np.cov(x.numpy().T), (chol @ chol.T).numpy(), atol=0.01)


def test_min_std_bounds_the_std():
    net = GaussianPolicyNet(2, 3, (8,), covariance="diag", init_std=1.0, min_std=0.1)
    with torch.no_grad():
        net.raw_std.fill_(-50.0)
    _, std = net(torch.zeros(1, 2))
    np.testing.assert_allclose(std.detach(), 0.1, rtol=1e-6)
    with pytest.raises(ValueError, match="init_std > min_std"):
        GaussianPolicyNet(2, 3, (8,), init_std=0.1, min_std=0.2)
    with pytest.raises(ValueError, match="covariance"):
        GaussianPolicyNet(2, 3, (8,), covariance="spherical")


def test_running_mean_std_equals_numpy_over_chunks():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(1000, 4))
    rms = RunningMeanStd((4,))
    for chunk in np.array_split(data, 7):
        rms.update(chunk)
    np.testing.assert_allclose(rms.mean, data.mean(0), rtol=1e-6)
    np.testing.assert_allclose(rms.var, data.var(0), rtol=1e-5)


def test_observation_normalizer_standardises_and_clips():
    norm = ObservationNormalizer(2, enabled=True, clip=3.0)
    data = np.random.default_rng(1).normal([5.0, -2.0], [2.0, 0.5], size=(5000, 2))
    norm.update(data)
    out = norm(data)
    np.testing.assert_allclose(out.mean(0), 0.0, atol=1e-3)
    np.testing.assert_allclose(out.std(0), 1.0, atol=2e-2)
    assert out.max() <= 3.0 and out.min() >= -3.0
    np.testing.assert_array_equal(ObservationNormalizer(2, enabled=False)(data), data.astype(np.float32))


def test_reward_normalizer_divides_by_the_discounted_return_std():
    gamma = 0.5
    norm = RewardNormalizer(gamma, enabled=True, clip=None)
    rewards = np.array([[1.0], [1.0], [1.0]])
    dones = np.array([[False], [True], [False]])
    out = norm(rewards, dones)
    seen = np.array([1.0, 1.5, 1.0])  # running returns, reset after the episode end
    rms = RunningMeanStd(())
    rms.update(seen)
    np.testing.assert_allclose(out[:, 0], 1.0 / np.sqrt(rms.var + 1e-8), rtol=1e-5)
    np.testing.assert_allclose(norm.returns, [1.0])
