"""The segment wrapper's fast path (a task's ``fast_step`` / ``step_outputs``, mp_task contract) gives the episodes of
the generic per-step path (``env.step`` every step) bit for bit: observations, segment rewards, infos, trajectories."""

import numpy as np
import pytest

import mp3rl.envs as envs

CASES = [
    ("mp3rl/Reacher5d-v0", {"mp": "prodmp"}),
    ("mp3rl/Reacher5dSparse-v0", {"mp": "promp"}),
    ("mp3rl/Reacher5d-v0", {"mp": "prodmp", "replan_every": 25, "segment": {"return_trajectories": True}}),
    ("mp3rl/Reacher5d-v0", {"mp": "prodmp", "replan_every": 50, "segment": {"tracking_error_threshold": 0.002}}),
    ("mp3rl/BoxPushingDense-v0", {"mp": "promp"}),
    ("mp3rl/BoxPushingTemporalSparse-v0", {"mp": "promp"}),
    ("mp3rl/BoxPushingGoalSwitch-v0", {"mp": "prodmp", "replan_every": 25, "segment": {"return_trajectories": True}}),
]


def _episodes(env_id: str, kwargs: dict, fast: bool, n: int = 3) -> list:
    env = envs.make(env_id, **kwargs)
    env.use_fast_path = fast  # False: the generic path, env.step every step
    rng = np.random.default_rng(7)
    low, high = env.action_space.low, env.action_space.high
    episodes = []
    for seed in range(n):
        obs, _ = env.reset(seed=seed)
        steps, done = [obs], False
        while not done:
            obs, reward, terminated, truncated, info = env.step(np.clip(rng.normal(0.0, 0.3, low.shape), low, high))
            steps.append((obs, reward, terminated, truncated, info))
            done = terminated or truncated
        episodes.append(steps)
    return episodes


def _assert_identical(a, b, path: str = "") -> None:
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for key in a:
            _assert_identical(a[key], b[key], f"{path}/{key}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_identical(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b), path
    else:
        assert type(a) is type(b) and a == b, (path, a, b)


@pytest.mark.parametrize(("env_id", "kwargs"), CASES, ids=lambda c: str(c))
def test_fast_path_gives_the_generic_paths_episodes_bit_for_bit(env_id, kwargs):
    assert callable(getattr(envs.make(env_id, **kwargs).unwrapped, "fast_step", None)), "the task has a fast path"
    fast, generic = _episodes(env_id, kwargs, fast=True), _episodes(env_id, kwargs, fast=False)
    _assert_identical(fast, generic)
    triggers = {step[4]["trigger"] for episode in fast for step in episode[1:]}
    if "tracking_error_threshold" in kwargs.get("segment", {}):
        assert "tracking_error" in triggers  # the event cut segments on the fast path too
