"""GAE over variable-length segments against hand computations; minibatch iteration."""
import numpy as np
import pytest
import torch

from mp3rl.algorithms.gae import minibatches, segment_gae


def test_variable_length_segments_match_hand_computation():
    # One env column, three segments of lengths 2, 3, 1; the episode is truncated after the third.
    gamma, lam = 0.9, 0.8
    r = np.array([[1.0], [2.0], [0.5]])
    v = np.array([[0.3], [0.7], [0.2]])
    v_next = np.array([[0.7], [0.2], [0.4]])  # V(s_{t+k}); at the end the final observation's value
    lengths = np.array([[2], [3], [1]])
    term = np.zeros((3, 1), bool)
    trunc = np.array([[False], [False], [True]])
    adv, ret = segment_gae(r, v, v_next, term, trunc, lengths, gamma, lam)
    d2 = 0.5 + 0.9**1 * 0.4 - 0.2
    d1 = 2.0 + 0.9**3 * 0.2 - 0.7
    d0 = 1.0 + 0.9**2 * 0.7 - 0.3
    a2 = d2
    a1 = d1 + 0.9**3 * 0.8 * a2
    a0 = d0 + 0.9**2 * 0.8 * a1
    np.testing.assert_allclose(adv[:, 0], [a0, a1, a2], rtol=1e-12)
    np.testing.assert_allclose(ret[:, 0], [a0 + 0.3, a1 + 0.7, a2 + 0.2], rtol=1e-12)


def test_termination_cuts_bootstrap_and_chain_truncation_only_the_chain():
    gamma, lam = 0.99, 0.95
    r = np.array([[1.0, 1.0], [2.0, 2.0]])
    v = np.array([[0.5, 0.5], [0.5, 0.5]])
    v_next = np.array([[3.0, 3.0], [4.0, 4.0]])
    lengths = np.array([[5, 5], [1, 1]])
    term = np.array([[True, False], [False, False]])
    trunc = np.array([[False, True], [False, False]])
    adv, _ = segment_gae(r, v, v_next, term, trunc, lengths, gamma, lam)
    a1 = 2.0 + 0.99 * 4.0 - 0.5
    # column 0 terminated: no bootstrap, no chain; column 1 truncated: bootstrap from V(final obs), no chain.
    np.testing.assert_allclose(adv[:, 0], [1.0 - 0.5, a1])
    np.testing.assert_allclose(adv[:, 1], [1.0 + 0.99**5 * 3.0 - 0.5, a1])


def test_lambda_one_zero_values_gives_discounted_segment_returns():
    # Monte-Carlo case (no critic): A_t = sum over later segments of gamma^(steps so far) R.
    r = np.array([[1.0], [2.0], [3.0]])
    z = np.zeros((3, 1))
    lengths = np.array([[2], [2], [4]])
    term = np.array([[False], [False], [True]])
    adv, _ = segment_gae(r, z, z, term, np.zeros((3, 1), bool), lengths, 0.5, 1.0)
    np.testing.assert_allclose(adv[:, 0], [1 + 0.25 * 2 + 0.0625 * 3, 2 + 0.25 * 3, 3])


def test_unit_lengths_equal_standard_gae():
    rng = np.random.default_rng(0)
    T, N, gamma, lam = 7, 3, 0.97, 0.9
    r, v, vn = rng.normal(size=(T, N)), rng.normal(size=(T, N)), rng.normal(size=(T, N))
    term = rng.random((T, N)) < 0.2
    adv, _ = segment_gae(r, v, vn, term, np.zeros((T, N), bool), np.ones((T, N), int), gamma, lam)
    expected = np.zeros((T, N))
    for n in range(N):
        gae = 0.0
        for t in reversed(range(T)):
            delta = r[t, n] + gamma * vn[t, n] * (1 - term[t, n]) - v[t, n]
            gae = delta + gamma * lam * (1 - term[t, n]) * gae
            expected[t, n] = gae
    np.testing.assert_allclose(adv, expected, rtol=1e-12)


def test_minibatches_partition_the_batch():
    g = torch.Generator().manual_seed(0)
    parts = list(minibatches(10, 3, g))
    assert [len(p) for p in parts] == [4, 3, 3]
    assert sorted(torch.cat(parts).tolist()) == list(range(10))
    with pytest.raises(ValueError, match="num_minibatches"):
        list(minibatches(4, 5, g))


def test_segments_from_the_wrapper_carry_their_own_lengths():
    # T = 50 with k = 15: segments of 15, 15, 15 and a last one of 5 steps; the sampler records them as lengths.
    from mp3rl.algorithms.registry import env_kwargs, make_algorithm, resolve_config
    from mp3rl.algorithms.sampling import RolloutWorker
    from mp3rl.envs import make

    config = resolve_config("mp3", "mp3rl/PointReach-v0", {"replan_every": 15, "num_samples": 16})
    kwargs = env_kwargs("mp3", config)
    env = make("mp3rl/PointReach-v0", **kwargs)
    algo = make_algorithm("mp3", env.observation_space, env.action_space, config, seed=0)
    worker = RolloutWorker("mp3rl/PointReach-v0", kwargs, algo.sample_kind, 2, 0, 0, algo.make_policy(),
                           num_threads=None)
    batch, _ = worker.sample(algo.policy_weights(), 0, 8, 2)
    np.testing.assert_array_equal(batch.lengths[:, 0], [15, 15, 15, 5, 15, 15, 15, 5])
    np.testing.assert_array_equal(batch.truncated[:, 0], [False, False, False, True] * 2)
    assert batch.env_steps == 2 * 100
