"""GAE over variable-length segments against hand computations; minibatch iteration."""

import gymnasium as gym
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
    worker = RolloutWorker(
        "mp3rl/PointReach-v0", kwargs, algo.sample_kind, 2, 0, 0, algo.make_policy(), num_threads=None
    )
    batch, _ = worker.sample(algo.policy_weights(), 0, 8, 2)
    np.testing.assert_array_equal(batch.lengths[:, 0], [15, 15, 15, 5, 15, 15, 15, 5])
    np.testing.assert_array_equal(batch.truncated[:, 0], [False, False, False, True] * 2)
    assert batch.env_steps == 2 * 100


# ---- time limits (docs/deviations.md 4.2) ------------------------------------------------------------------------
def _targets(gamma, lam=0.5):
    """PPO's advantages_and_returns on a hand-made batch: 2 columns x 3 steps, column 0 hits the time limit at t=1,
    column 1 terminates at t=2."""
    from mp3rl.algorithms.base import Transitions
    from mp3rl.algorithms.registry import make_algorithm, resolve_config

    box = gym.spaces.Box(-1.0, 1.0, (1,))
    config = resolve_config("ppo", "mp3rl/PointReach-v0", {"gamma": gamma, "gae_lambda": lam})
    assert config.bootstrap_truncated  # the step-based default: only gamma decides below
    algo = make_algorithm("ppo", box, box, config, seed=0)
    shape = (3, 2)
    truncated = np.zeros(shape, bool)
    truncated[1, 0] = True
    terminated = np.zeros(shape, bool)
    terminated[2, 1] = True
    z = np.zeros(shape + (1,))
    batch = Transitions(
        obs=z,
        actions=z,
        rewards=np.ones(shape),
        next_obs=z,
        terminated=terminated,
        truncated=truncated,
        lengths=np.ones(shape, np.int64),
    )
    r = np.array([[1.0, 1.0], [2.0, 1.0], [3.0, 1.0]])
    v = np.array([[0.5, 0.1], [0.6, 0.2], [0.7, 0.3]])
    v_next = np.array([[0.6, 0.2], [4.0, 0.3], [0.8, 9.0]])  # [1, 0]: V(final obs) at the time limit
    return algo.advantages_and_returns(batch, r, v, v_next, lam), (r, v, v_next)


def test_time_limit_bootstraps_for_gamma_below_one():
    (adv, ret), (r, v, vn) = _targets(0.9)
    a1 = 2.0 + 0.9 * 4.0 - 0.6  # truncated: bootstrap from V(final obs), the chain is cut
    a0 = (1.0 + 0.9 * 0.6 - 0.5) + 0.9 * 0.5 * a1
    a2 = 3.0 + 0.9 * 0.8 - 0.7  # last decision of the batch: bootstraps, nothing after it
    np.testing.assert_allclose(adv[:, 0], [a0, a1, a2], rtol=1e-12)
    b2 = 1.0 - 0.3  # terminated: no bootstrap (V(next) = 9 ignored)
    b1 = 1.0 + 0.9 * 0.3 - 0.2 + 0.9 * 0.5 * b2
    b0 = 1.0 + 0.9 * 0.2 - 0.1 + 0.9 * 0.5 * b1
    np.testing.assert_allclose(adv[:, 1], [b0, b1, b2], rtol=1e-12)
    np.testing.assert_allclose(ret, adv + v, rtol=1e-12)


def test_time_limit_is_terminal_for_gamma_one():
    (adv, ret), (r, v, vn) = _targets(1.0)
    a1 = 2.0 - 0.6  # the time limit ends the task: V(final obs) = 4 is not used
    a0 = (1.0 + 0.6 - 0.5) + 0.5 * a1
    a2 = 3.0 + 0.8 - 0.7
    np.testing.assert_allclose(adv[:, 0], [a0, a1, a2], rtol=1e-12)
    np.testing.assert_allclose(ret[1, 0], 2.0, rtol=1e-12)  # the critic target is the reward actually received


def _one_state_fixed_point_iteration(rule, horizon=10, lam=0.95, iterations=200):
    """One state, reward 1 per step, a time limit after ``horizon`` steps, gamma = 1: V <- mean GAE target over the
    episode (a critic that fits the batch exactly). Rules at the time-limit step: "terminal" (mp3rl at gamma = 1),
    "bootstrap" (Stable-Baselines3, mp3rl at gamma < 1) and "authors" (trust-region-layers: advantage 0 and
    target V(s) at the time-limit step, earlier steps bootstrap). Independent of mp3rl's code."""
    value = 0.0
    for _ in range(iterations):
        gae, targets = 0.0, []
        for t in reversed(range(horizon)):
            last = t == horizon - 1
            next_value = 0.0 if (last and rule == "terminal") else value
            delta = 1.0 + next_value - value
            gae = delta + (0.0 if last else lam * gae)
            if last and rule == "authors":
                gae = 0.0
            targets.append(gae + value)
        value = float(np.mean(targets))
    return value


def test_only_a_terminal_time_limit_has_a_fixed_point_at_gamma_one():
    terminal = _one_state_fixed_point_iteration("terminal")
    assert terminal == pytest.approx(_one_state_fixed_point_iteration("terminal", iterations=400), abs=1e-9)
    assert 5.5 <= terminal < 10  # converged, between the mean remaining return (5.5) and the episode return (10)
    assert _one_state_fixed_point_iteration("terminal", lam=1.0) == pytest.approx(5.5)  # mean of 10, 9, ..., 1
    for rule in ("bootstrap", "authors"):  # grow by the same positive amount every update: no fixed point
        v = [_one_state_fixed_point_iteration(rule, iterations=n) for n in (100, 101, 200, 201)]
        assert v[1] - v[0] == pytest.approx(v[3] - v[2], rel=1e-9) and v[1] - v[0] > 0.5 and v[3] > 100


class ConstantReward(gym.Env):
    """Reward 1 every step, a 10-step time limit (truncated), observations N(0, I_2) that do not show the time."""

    horizon = 10
    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float64)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.normal(size=2), {}

    def step(self, action):
        self.t += 1
        return self.np_random.normal(size=2), 1.0, False, self.t >= self.horizon, {}


def _learned_value(monkeypatch=None, env_steps=1200):
    """PPO with gamma = 1 (table 2's step-based box pushing setting), trained by the production loop on the
    constant-reward env; returns the critic's mean value on fresh observations after each iteration."""
    from mp3rl.algorithms.loop import train
    from mp3rl.algorithms.registry import make_algorithm, resolve_config

    config = resolve_config(
        "ppo",
        "mp3rl/BoxPushingDense-v0",
        dict(
            num_samples=200,
            num_minibatches=2,
            epochs=1,
            epochs_critic=10,
            lr_critic=1e-2,
            critic_clip=None,
            normalize_rewards=False,
            hidden_layers=(16, 16),
            hidden_layers_critic=(16, 16),
        ),
    )
    assert config.gamma == 1.0 and config.bootstrap_truncated
    env = ConstantReward()
    algo = make_algorithm("ppo", env.observation_space, env.action_space, config, seed=0)
    probe = np.random.default_rng(1).normal(size=(256, 2))
    values = []

    def record(iteration, metrics):
        with torch.no_grad():
            values.append(float(algo.critic(torch.as_tensor(algo.obs_norm(probe))).mean()))

    train(algo, ConstantReward, env_steps=env_steps, num_envs=4, seed=0, eval_episodes=0, callback=record)
    return values


def test_gamma_one_value_stays_bounded_at_the_time_limit():
    values = _learned_value()
    assert len(values) == 6
    # bounded by the episode return (10) and settled near the mean remaining return (5.5; lambda 0.95 puts the
    # fixed point a little above it): measured 5.4 .. 6.0 over the last iterations
    assert all(0.0 < v < ConstantReward.horizon for v in values)
    assert 4.5 < values[-1] < 7.0 and abs(values[-1] - values[-3]) < 1.0


def test_gamma_one_value_diverges_if_the_time_limit_bootstraps(monkeypatch):
    """The same run with bootstrapping forced at the time limit: the value passes twice the episode return within
    the same budget (measured about +3.7 per iteration), which is what the rule above prevents."""
    import mp3rl.algorithms.onpolicy as onpolicy

    monkeypatch.setattr(onpolicy, "bootstraps_time_limit", lambda gamma, bootstrap_truncated: True)
    values = _learned_value()
    assert values[-1] > 2 * ConstantReward.horizon
    assert all(b > a for a, b in zip(values[1:], values[2:]))  # still rising
