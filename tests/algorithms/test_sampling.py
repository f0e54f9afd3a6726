"""The one sampler (``mp3rl.algorithms.sampling.RolloutWorker``) and the loop on it (``mp3rl.algorithms.loop``).

Action semantics (SB3 / CleanRL / RLlib): the env receives ``clip(raw sample, low, high)`` in sampling and in
evaluation, the batch keeps the raw sample, and ``log_prob`` is the density of that raw sample. Checked with an env
that records what it received. MP methods: the parameters reaching the primitive are clipped to their bounds.
"""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from mp3rl.algorithms.base import SampleKind
from mp3rl.algorithms.loop import iteration_metrics, train
from mp3rl.algorithms.registry import make_algorithm, resolve_config
from mp3rl.algorithms.sampling import EVAL_STREAM, RolloutWorker, derived_seed, make_env

LOW, HIGH = np.array([-1.0, -0.5]), np.array([1.0, 2.0])


class RecordingEnv(gym.Env):
    """Box action [-1, 1] x [-0.5, 2], reward -sum a^2 (a control cost), random 3-d observations, 4-step episodes;
    records every action it receives and every reset seed."""

    horizon = 4

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
        self.action_space = gym.spaces.Box(LOW, HIGH, dtype=np.float64)
        self.received: list[np.ndarray] = []
        self.reset_seeds: list[int | None] = []
        self.t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.reset_seeds.append(seed)
        self.t = 0
        return self.np_random.normal(size=3), {}

    def step(self, action):
        action = np.array(action, dtype=np.float64)
        self.received.append(action)
        self.t += 1
        return self.np_random.normal(size=3), -float(np.sum(action**2)), False, self.t >= self.horizon, {}


def wide_ppo(mean_bias=None):
    """PPO on RecordingEnv with std 3 (most samples leave the bounds); optionally a constant mean outside them."""
    env = RecordingEnv()
    config = resolve_config(
        "ppo", "mp3rl/PointReach-v0", {"init_std": 3.0, "num_samples": 16, "num_minibatches": 2, "normalize_obs": False}
    )
    algo = make_algorithm("ppo", env.observation_space, env.action_space, config, seed=0)
    if mean_bias is not None:
        last = algo.policy.mean_net[-1]
        with torch.no_grad():
            last.weight.zero_()
            last.bias.copy_(torch.as_tensor(mean_bias))
    return algo


def test_env_receives_clipped_actions_batch_keeps_raw_sample_and_its_log_prob():
    algo = wide_ppo()
    worker = RolloutWorker(RecordingEnv, None, SampleKind.STEPS, 2, 0, 0, algo.make_policy(), num_threads=None)
    batch, stats = worker.sample(algo.policy_weights(), 0, 8, 2)
    raw = batch.actions  # [T, N, 2]
    assert raw.shape == (8, 2, 2)
    outside = (raw < LOW) | (raw > HIGH)
    assert outside.mean() > 0.3  # std 3 around ~0: most samples leave the box, so the check below is not vacuous
    for n, env in enumerate(worker.envs):
        got = np.stack(env.received)  # what env n received, in order
        np.testing.assert_array_equal(got, np.clip(raw[:, n], LOW, HIGH))
        assert np.all(got >= LOW) and np.all(got <= HIGH)
        # the reward is the env's cost of the clipped action, not of the raw sample
        np.testing.assert_allclose(batch.rewards[:, n], -np.sum(np.clip(raw[:, n], LOW, HIGH) ** 2, axis=-1))
    # log_prob is the density of the raw (unclipped) sample under the sampling Gaussian (independent reference)
    obs = torch.as_tensor(batch.obs.reshape(-1, 3), dtype=torch.float32)
    with torch.no_grad():
        mean, std = algo.policy(obs)
    ref = torch.distributions.Normal(mean, std).log_prob(torch.as_tensor(raw.reshape(-1, 2))).sum(-1)
    np.testing.assert_allclose(batch.policy_info["log_prob"].reshape(-1), ref.numpy(), rtol=1e-5, atol=1e-5)
    assert stats["env_steps"] == 16 and len(stats["episode_returns"]) == 4  # 2 envs x 8 steps, 4-step episodes


def test_evaluation_clips_the_deterministic_mean_and_uses_the_eval_stream_seeds():
    mean = np.array([3.0, -2.0])  # outside both bounds
    algo = wide_ppo(mean_bias=mean)
    worker = RolloutWorker(RecordingEnv, None, "steps", 1, 0, 11, algo.make_policy(), num_threads=None)
    episodes = worker.evaluate(algo.policy_weights(), 0, [0, 1, 2])
    clipped = np.clip(mean, LOW, HIGH)  # [1.0, -0.5]
    for e, (env, result) in enumerate(zip(worker.eval_envs, episodes)):
        np.testing.assert_allclose(np.stack(env.received), np.tile(clipped, (RecordingEnv.horizon, 1)), rtol=1e-6)
        assert env.reset_seeds == [derived_seed(11, EVAL_STREAM, e)]
        assert result["return"] == pytest.approx(-RecordingEnv.horizon * float(np.sum(clipped**2)), rel=1e-6)
        assert result["episode"] == e and result["length"] == RecordingEnv.horizon and result["success"] is None


def test_env_sources_mp3rl_ids_gymnasium_ids_and_factories():
    policy = wide_ppo().make_policy()
    plain = RolloutWorker("Pendulum-v1", {}, "steps", 1, 0, 0, policy, num_threads=None)
    assert plain.envs[0].spec.id == "Pendulum-v1"
    assert plain.env_action(np.array([[5.0]]))[0, 0] == 2.0  # Pendulum's torque bound
    mp = make_env("mp3rl/PointReach-v0", {"mp": "prodmp"})
    assert mp.action_space.shape[0] > 2  # the MP variant, built by mp3rl.envs.make
    with pytest.raises(ValueError, match="env factory"):
        make_env(RecordingEnv, {"x": 1})
    with pytest.raises(ValueError, match="only mp3rl tasks"):
        make_env("Pendulum-v1", {"mp": "prodmp"})
    with pytest.raises(KeyError, match="NoSuchEnv"):
        make_env("NoSuchEnv-v9", {})


def test_mp_parameters_reaching_the_primitive_are_clipped_to_their_bounds():
    """A learned tau (bounded) and unbounded weights: sent through the worker and directly into the wrapper, the
    primitive sees tau clipped to tau_bound and the weights unchanged."""
    kwargs = {"mp": {"mp_type": "prodmp", "learn_tau": True, "tau_bound": (0.5, 1.0)}}
    seen: list[np.ndarray] = []

    def recording_factory():
        env = make_env("mp3rl/PointReach-v0", kwargs)
        plan = env.primitive.plan

        def record(params, *args, **kw):
            seen.append(np.array(params))
            return plan(params, *args, **kw)

        env.primitive.plan = record
        return env

    env = recording_factory()
    low, high = env.action_space.low, env.action_space.high
    assert (low[0], high[0]) == (0.5, 1.0) and np.all(np.isinf(low[1:]))
    params = np.concatenate([[7.0], np.full(env.action_space.shape[0] - 1, 123.0)])  # tau far above its bound
    env.reset(seed=0)
    env.step(params)  # directly: the segment wrapper clips
    assert seen[-1][0] == 1.0
    np.testing.assert_array_equal(seen[-1][1:], params[1:])

    # through the production worker with MP3-BB's Gaussian policy whose mean tau (-5) lies far below the bound
    config = resolve_config("mp3-bb", "mp3rl/PointReach-v0", {"num_samples": 2})
    algo = make_algorithm("mp3-bb", env.observation_space, env.action_space, config, seed=0)
    with torch.no_grad():
        algo.policy.mean_net[-1].weight.zero_()
        algo.policy.mean_net[-1].bias.copy_(torch.as_tensor(np.where(np.arange(params.size) == 0, -5.0, 0.0)))
    seen.clear()
    worker = RolloutWorker(recording_factory, None, algo.sample_kind, 2, 0, 0, algo.make_policy(), num_threads=None)
    batch, _ = worker.sample(algo.policy_weights(), 0, 1, 2)
    assert len(seen) == 2 and all(s[0] == 0.5 for s in seen)  # tau clipped up to its lower bound
    raw = batch.actions.reshape(2, -1)
    assert np.all(raw[:, 0] < 0.5)  # the batch keeps the raw (out-of-bound) sample
    for s, a in zip(seen, raw):
        np.testing.assert_allclose(s[1:], a[1:], rtol=1e-6)  # weights are unbounded: unchanged


def test_train_evaluates_with_the_workers_contexts_and_counts_env_steps():
    """The loop's first evaluation equals deterministic episodes run by hand: clipped mean actions on the
    EVAL_STREAM contexts; env steps add up to whole iterations of ceil(samples / num_envs) decisions."""
    algo = wide_ppo(mean_bias=np.array([1.5, 0.3]))
    policy = algo.make_policy()
    policy.load_weights(algo.policy_weights())
    returns = []
    for e in range(3):
        env = RecordingEnv()
        obs, _ = env.reset(seed=derived_seed(5, EVAL_STREAM, e))
        total, done = 0.0, False
        while not done:
            action, _ = policy.act(obs[None], deterministic=True)
            obs, r, term, trunc, _ = env.step(np.clip(action[0], LOW, HIGH))
            total, done = total + r, term or trunc
        returns.append(total)
    log = train(algo, RecordingEnv, env_steps=40, num_envs=3, seed=5, eval_every=2, eval_episodes=3)
    assert log.eval_return[0] == pytest.approx(np.mean(returns), rel=1e-9)
    per_iteration = 3 * math.ceil(16 / 3)  # 18 env steps per iteration
    assert [m["env_steps"] for m in log.metrics] == [18.0, 36.0, 54.0]
    assert log.env_steps == [0, 36, 54]  # before training, after iteration 2 (eval_every), after the last
    assert per_iteration == 18 and len(log.eval_success) == 3 and log.eval_success[0] is None
    assert all("train/return" in m for m in log.metrics)


def test_iteration_metrics_pool_the_workers_episodes_under_the_run_schema_names():
    from mp3rl.analysis import run_schema as schema

    stats = [
        {"episode_returns": [1.0, 2.0], "episode_lengths": [4, 6], "episode_successes": [1.0, 0.0]},
        {"episode_returns": [6.0], "episode_lengths": [8], "episode_successes": [1.0]},
    ]
    update = {"loss": 0.5, schema.TRAIN_RETURN: -99.0}  # the episodes decide the train keys, not the update
    metrics = iteration_metrics(update, stats, 54, 3)
    assert metrics == {
        "loss": 0.5,
        schema.TRAIN_RETURN: 3.0,
        schema.TRAIN_EPISODE_LENGTH: 6.0,
        schema.TRAIN_SUCCESS_RATE: 2 / 3,
        schema.ENV_STEPS_METRIC: 54.0,
        schema.ITERATION_METRIC: 3.0,
    }
    none_ended = [{"episode_returns": [], "episode_lengths": [], "episode_successes": []}]
    assert iteration_metrics({"loss": 0.5}, none_ended, 18, 1) == {"loss": 0.5, "env_steps": 18.0, "iteration": 1.0}


@pytest.mark.parametrize(
    ("algorithm", "task"), [("mp3-bb", "mp3rl/Reacher5dSparse-v0"), ("mp3", "mp3rl/BoxPushingDense-v0")]
)
def test_mp_workers_step_their_envs_in_lockstep_with_the_one_env_at_a_time_batch(algorithm, task, monkeypatch):
    """A rollout worker's M MP envs go through ``step_segments``; its batch, stats and evaluation equal those of the
    same worker stepping each env alone on the generic path (the task's ``step`` at every env step), bit for bit."""
    from mp3rl.algorithms.registry import env_kwargs
    from mp3rl.envs import segment_batch

    config = resolve_config(algorithm, task, {})
    kwargs = env_kwargs(algorithm, config)
    probe = make_env(task, kwargs)
    algo = make_algorithm(algorithm, probe.observation_space, probe.action_space, config, seed=0)
    together = []
    original = segment_batch._track_together
    monkeypatch.setattr(segment_batch, "_track_together", lambda m: together.append(len(m)) or original(m))

    class GenericPathWorker(RolloutWorker):
        def _make(self):
            env = super()._make()
            env.use_fast_path = False
            return env

    def run(lockstep: bool):
        worker_class = RolloutWorker if lockstep else GenericPathWorker
        worker = worker_class(task, kwargs, algo.sample_kind, 4, 0, 5, algo.make_policy(), num_threads=None)
        worker.lockstep = lockstep
        batch, stats = worker.sample(algo.policy_weights(), 0, 2, 4)
        return batch, stats, worker.evaluate(algo.policy_weights(), 0, [0, 1, 2])

    (batch, stats, evaluation), (ref_batch, ref_stats, ref_evaluation) = run(True), run(False)
    assert together and max(together) >= 3  # sampling's four envs and evaluation's three went through together
    for field in ("obs", "actions", "rewards", "next_obs", "terminated", "truncated", "lengths"):
        np.testing.assert_array_equal(getattr(batch, field), getattr(ref_batch, field), err_msg=field)
    assert stats == ref_stats and evaluation == ref_evaluation
