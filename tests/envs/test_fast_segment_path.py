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
    # a lone Reacher5d segment's PD law with gains other than p = 1 (the task's default takes a shortcut)
    ("mp3rl/Reacher5dSparse-v0", {"mp": "prodmp", "replan_every": 25, "controller": {"p_gains": 2.0, "d_gains": 0.2}}),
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


def test_every_task_with_a_fast_path_has_its_pair_and_a_batch_key():
    """The contract (mp3rl.envs.mp_task): ``fast_step`` comes with ``step_outputs``; ``batch_fast_step`` with a
    ``fast_step`` and a hashable ``batch_key`` that tells apart the settings changing the reward; a lone segment
    (``end_lone_segment``) with ``batch_fast_step``, ``lone_segment_records`` views of MjData and views of MjData
    from ``mp_state``."""
    fast, lone = set(), set()
    for env_id in envs.list_tasks("paper"):
        task = envs.make(env_id, mp="prodmp").unwrapped
        if hasattr(task, "fast_step"):
            fast.add(type(task).__name__)
            assert callable(task.step_outputs), env_id
        if hasattr(task, "batch_fast_step"):
            assert callable(task.fast_step) and hash(task.batch_key) is not None, env_id
        if hasattr(task, "end_lone_segment"):
            lone.add(type(task).__name__)
            assert hasattr(task, "batch_fast_step"), env_id
            views = (*task.lone_segment_records(), *task.mp_state())
            assert all(isinstance(v, np.ndarray) and v.base is not None for v in views), env_id
            assert all(any(np.shares_memory(v, getattr(task.data, f)) for f in ("qpos", "qvel", "xpos")) for v in views)
    assert {"Reacher5dEnv", "BoxPushingEnv"} <= fast
    assert lone == {"Reacher5dEnv"}
    dense, sparse = (envs.make(i, mp="prodmp").unwrapped for i in ("mp3rl/Reacher5d-v0", "mp3rl/Reacher5dSparse-v0"))
    assert dense.batch_key != sparse.batch_key
    boxes = [envs.make(i, mp="prodmp").unwrapped for i in ("mp3rl/BoxPushingDense-v0", "mp3rl/BoxPushingGoalSwitch-v0")]
    assert boxes[0].batch_key != boxes[1].batch_key
