"""state_dict / load_state_dict round trip: a restored algorithm's next update is bit-identical."""

import copy
import pickle

import numpy as np
import pytest
import torch

from mp3rl.algorithms.registry import ALGORITHM_NAMES, env_kwargs, make_algorithm, resolve_config
from mp3rl.algorithms.sampling import RolloutWorker
from mp3rl.envs import make

SMALL = {
    "ppo": dict(num_samples=64, num_minibatches=4, epochs=2, epochs_critic=2),
    "trpl": dict(num_samples=64, num_minibatches=4, epochs=2, epochs_critic=2),
    "ndp": dict(num_samples=64, num_minibatches=4, epochs=2, epochs_critic=2, normalize_obs=True),
    "sac": dict(num_samples=50, learning_starts=50, updates_per_iteration=5, batch_size=16),
    "mp3": dict(num_samples=20, epochs=2, epochs_critic=2),
    "mp3-ppo": dict(num_samples=20, epochs=2, epochs_critic=2),
    "mp3-bb": dict(num_samples=16, epochs=3, use_critic=True, epochs_critic=2),
    "mp3-bb-ppo": dict(num_samples=16, epochs=3, normalize_rewards=True),
    "es": dict(num_samples=8),
    "cmore": dict(num_samples=16),
}


def params_of(weights):
    """Flatten nested policy weights into a list of numpy arrays (for exact comparison)."""
    out = []
    if isinstance(weights, dict):
        for key in sorted(weights):
            out += params_of(weights[key])
    elif isinstance(weights, (torch.Tensor, np.ndarray)):
        out.append(np.asarray(weights.detach() if isinstance(weights, torch.Tensor) else weights))
    elif isinstance(weights, (int, float, bool)):
        out.append(np.asarray(weights))
    return out


@pytest.mark.parametrize("algorithm", ALGORITHM_NAMES)
def test_round_trip_reproduces_the_next_update_exactly(algorithm):
    task = "mp3rl/PointReach-v0"
    config = resolve_config(algorithm, task, SMALL[algorithm])
    kwargs = env_kwargs(algorithm, config)
    env_fn = lambda: make(task, **kwargs)  # noqa: E731
    env = env_fn()
    algo = make_algorithm(algorithm, env.observation_space, env.action_space, config, seed=0)
    worker = RolloutWorker(env_fn, None, algo.sample_kind, 4, 0, 0, algo.make_policy(), num_threads=None)
    decisions = -(-algo.samples_per_iteration // 4)
    algo.update(worker.sample(algo.policy_weights(), 0, decisions, 4)[0])
    batch, _ = worker.sample(algo.policy_weights(), 1, decisions, 4)

    state = pickle.loads(pickle.dumps(algo.state_dict()))  # checkpoints are pickled
    metrics_a = algo.update(copy.deepcopy(batch))
    weights_a = params_of(algo.policy_weights())

    restored = make_algorithm(algorithm, env.observation_space, env.action_space, config, seed=12345)
    restored.load_state_dict(state)
    metrics_b = restored.update(copy.deepcopy(batch))
    weights_b = params_of(restored.policy_weights())

    assert metrics_a == metrics_b
    assert len(weights_a) == len(weights_b) > 0
    for a, b in zip(weights_a, weights_b):
        np.testing.assert_array_equal(a, b)
    # and the update did change the policy (the comparison above is not vacuous)
    fresh = make_algorithm(algorithm, env.observation_space, env.action_space, config, seed=12345)
    fresh.load_state_dict(state)
    before = params_of(fresh.policy_weights())
    assert any(not np.array_equal(a, b) for a, b in zip(before, weights_a))


def test_sacs_checkpoint_state_holds_views_of_its_replay_buffer_and_the_same_values():
    """What a checkpoint serialises (``checkpoint_state_dict``) is SAC's state without the copy of its buffer."""
    task = "mp3rl/PointReach-v0"
    config = resolve_config("sac", task, SMALL["sac"])
    env = make(task, **env_kwargs("sac", config))
    algo = make_algorithm("sac", env.observation_space, env.action_space, config, seed=0)
    worker = RolloutWorker(lambda: make(task), None, algo.sample_kind, 4, 0, 0, algo.make_policy(), num_threads=None)
    algo.update(worker.sample(algo.policy_weights(), 0, -(-algo.samples_per_iteration // 4), 4)[0])
    copied, viewed = algo.state_dict()["buffer"], algo.checkpoint_state_dict()["buffer"]
    assert copied["size"] == viewed["size"] > 0
    for key in ("obs", "actions", "rewards", "next_obs", "terminated"):
        np.testing.assert_array_equal(viewed[key], copied[key])
        assert np.shares_memory(viewed[key], getattr(algo.buffer, key))
        assert not np.shares_memory(copied[key], getattr(algo.buffer, key))
