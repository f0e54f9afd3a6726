"""The actors' numpy inference against the torch modules it replaces (mean, scale, log-prob, samples), per seed."""

import copy

import numpy as np
import pytest
import torch

from mp3rl.algorithms.networks import GaussianPolicyNet, gaussian_log_prob, gaussian_sample
from mp3rl.algorithms.normalization import ObservationNormalizer
from mp3rl.algorithms.onpolicy import GaussianActor
from mp3rl.algorithms.sac import SACActor, squashed_sample

OBS, ACT = 7, 4


def _randomised(net: torch.nn.Module, seed: int) -> torch.nn.Module:
    """Every parameter redrawn (non-trivial std networks, off-diagonals, biases) so nothing is at its init; no
    gradients (compared as arrays)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in net.parameters():
            p.copy_(0.5 * torch.randn(p.shape, generator=g))
    return net.requires_grad_(False)


def _weights(covariance, contextual, activation, seed=0):
    torch.manual_seed(seed)
    net = _randomised(GaussianPolicyNet(OBS, ACT, (16, 12), activation, covariance, contextual, 0.8, 1e-3), seed)
    norm = ObservationNormalizer(OBS, True, clip=2.5)
    rng = np.random.default_rng(seed)
    norm.update(rng.normal(1.5, 3.0, (200, OBS)))
    return net, norm, {"policy": copy.deepcopy(net.state_dict()), "obs_norm": norm.state_dict()}


CONFIGS = [(c, ctx, a) for c in ("diag", "full") for ctx in (False, True) for a in ("tanh", "relu", "elu")]


@pytest.mark.parametrize("covariance,contextual,activation", CONFIGS)
def test_numpy_inference_equals_torch_forward(covariance, contextual, activation):
    full = covariance == "full"
    net, norm, weights = _weights(covariance, contextual, activation)
    # the actor is built from another (initial) net and receives the weights only through load_weights
    init = GaussianPolicyNet(OBS, ACT, (16, 12), activation, covariance, contextual, 0.8, 1e-3)
    actor = GaussianActor(init, ObservationNormalizer(OBS, True, clip=2.5), seed=3)
    actor.load_weights(weights)
    obs = np.random.default_rng(1).normal(1.0, 5.0, (64, OBS))  # some clipped by the normaliser
    x = torch.as_tensor(norm(obs))  # the learner's input: float32 normalised observations
    np.testing.assert_array_equal(actor.normalize(obs), norm(obs).astype(np.float64))
    mean_t, scale_t = net(x)
    mean, scale = actor.np_net.forward(actor.normalize(obs))
    scale_b = np.broadcast_to(scale, scale_t.shape)
    # float32 torch: 1e-6 relative to the output's magnitude (its own rounding of sums of terms ~10)
    np.testing.assert_allclose(mean, mean_t, rtol=1e-6, atol=1e-6 * float(mean_t.abs().max()))
    np.testing.assert_allclose(scale_b, scale_t, rtol=1e-6, atol=1e-6 * float(scale_t.abs().max()))
    # float64 torch on the same input: the same function, so agreement to float64 rounding
    net64 = copy.deepcopy(net).double()
    net64._tril_index = net._tril_index
    mean_64, scale_64 = net64(x.double())
    np.testing.assert_allclose(mean, mean_64, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(scale_b, scale_64, rtol=1e-12, atol=1e-12)

    actions, info = actor.act(obs, deterministic=False)
    assert actions.shape == (64, ACT) and info["log_prob"].shape == (64,)
    a_t = torch.as_tensor(actions)
    # log-probs against torch in float64 (float32 torch itself loses ~1e-5 here: small stds amplify the rounding of
    # the action to float32); mean and scale above agree with the float32 forward to 1e-6
    logp_64 = gaussian_log_prob(a_t, mean_64, scale_64, full)
    np.testing.assert_allclose(info["log_prob"], logp_64, rtol=1e-10, atol=1e-10)
    np.testing.assert_array_equal(info["mean"], mean)
    # the sample is mean + L eps with eps the actor's own standard-normal draw
    eps = np.random.Generator(np.random.PCG64(3)).standard_normal((64, ACT))
    np.testing.assert_allclose(actions, gaussian_sample(mean_64, scale_64, full, torch.as_tensor(eps)), rtol=1e-12)
    det, det_info = actor.act(obs, deterministic=True)
    np.testing.assert_array_equal(det, mean)
    logp_det = gaussian_log_prob(mean_64, mean_64, scale_64, full)
    np.testing.assert_allclose(det_info["log_prob"], logp_det, rtol=1e-10, atol=1e-10)


def test_actor_noise_is_deterministic_per_seed_and_survives_pickling():
    import pickle

    _, _, weights = _weights("full", False, "tanh", seed=5)
    net = GaussianPolicyNet(OBS, ACT, (16, 12), "tanh", "full")
    a = GaussianActor(net, ObservationNormalizer(OBS, True), seed=0)
    a.load_weights(weights)
    b = pickle.loads(pickle.dumps(a))
    obs = np.random.default_rng(0).normal(size=(8, OBS))
    for seed in (11, 12):
        a.seed(seed), b.seed(seed)
        runs_a = [a.act(obs)[0] for _ in range(3)]
        runs_b = [b.act(obs)[0] for _ in range(3)]
        np.testing.assert_array_equal(np.stack(runs_a), np.stack(runs_b))
        assert not np.allclose(runs_a[0], runs_a[1])  # the stream advances
    a.seed(11)
    first_11 = a.act(obs)[0]
    a.seed(12)
    assert not np.allclose(first_11, a.act(obs)[0])


@pytest.mark.parametrize("random_actions", [False, True])
def test_sac_actor_equals_squashed_sample(random_actions):
    torch.manual_seed(0)
    net = _randomised(GaussianPolicyNet(OBS, ACT, (16, 16), "relu", "diag", True, 0.8, 1e-3), 2)
    low, high = np.array([-1.0, -2.0, 0.0, -0.5]), np.array([1.0, 2.0, 3.0, 0.5])
    actor = SACActor(GaussianPolicyNet(OBS, ACT, (16, 16), "relu", "diag", True, 0.8, 1e-3), low, high, seed=4)
    actor.load_weights({"policy": net.state_dict(), "random_actions": random_actions})
    obs = np.random.default_rng(3).normal(0.0, 2.0, (32, OBS))
    x = torch.as_tensor(obs, dtype=torch.float32).double()  # the float32 input, evaluated in float64 as the actor
    net = copy.deepcopy(net).double()
    actions, _ = actor.act(obs)
    rng = np.random.Generator(np.random.PCG64(4))
    if random_actions:
        unit = torch.as_tensor(rng.random((32, ACT)) * 2 - 1)
    else:
        unit, _ = squashed_sample(net, x, torch.as_tensor(rng.standard_normal((32, ACT))))
    np.testing.assert_allclose(actions, low + (unit.numpy() + 1) * 0.5 * (high - low), rtol=1e-12, atol=1e-12)
    det, _ = actor.act(obs, deterministic=True)
    unit_det, _ = squashed_sample(net, x, None)
    np.testing.assert_allclose(det, low + (unit_det.numpy() + 1) * 0.5 * (high - low), rtol=1e-12, atol=1e-12)
