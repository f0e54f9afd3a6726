"""The segment engine (``use_fast_path``, through the task's segment hook, mp_task contract) gives the episodes of the
generic per-step path (``env.step`` every step) bit for bit: observations, segment rewards, infos, trajectories."""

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
    assert callable(getattr(envs.make(env_id, **kwargs).unwrapped, "segment_hook", None)), "the task has a hook"
    fast, generic = _episodes(env_id, kwargs, fast=True), _episodes(env_id, kwargs, fast=False)
    _assert_identical(fast, generic)
    triggers = {step[4]["trigger"] for episode in fast for step in episode[1:]}
    if "tracking_error_threshold" in kwargs.get("segment", {}):
        assert "tracking_error" in triggers  # the event cut segments on the fast path too


# Tasks without a segment hook (the engine's StepHook), terminations inside a segment, an observation-change trigger
# (the StepHook even for a task with a hook), other controllers (Meta-World's)
STEP_HOOK_CASES = [
    (
        "mp3rl/PointReachGoalSwitch-v0",
        {"mp": "prodmp", "replan_every": 7, "segment": {"replan_on_obs_change": "goal"}},
    ),
    ("mp3rl/BoxPushingGoalSwitch-v0", {"mp": "prodmp", "replan_every": 25, "segment": {"replan_on_obs_change": [21]}}),
    ("mp3rl/HopperJump-v0", {"mp": "prodmp", "replan_every": 25, "segment": {"return_trajectories": True}}),
    ("mp3rl/TableTennis-v0", {"mp": "prodmp"}),
    ("mp3rl/MetaWorld-reach-v3", {"mp": "prodmp", "replan_every": 100}),
]


@pytest.mark.parametrize(("env_id", "kwargs"), STEP_HOOK_CASES, ids=lambda c: str(c))
def test_the_step_hook_gives_the_generic_paths_episodes_bit_for_bit(env_id, kwargs):
    fast, generic = _episodes(env_id, kwargs, fast=True, n=2), _episodes(env_id, kwargs, fast=False, n=2)
    _assert_identical(fast, generic)
    if "replan_on_obs_change" in kwargs.get("segment", {}):
        triggers = {step[4]["trigger"] for episode in fast for step in episode[1:]}
        assert "observation_change" in triggers  # the event cut segments on the engine's path too


def test_the_tasks_with_a_segment_hook_have_a_segment_key():
    """The contract (mp3rl.envs.mp_task): ``segment_hook`` comes with a hashable ``segment_key`` that tells apart the
    settings changing the reward; Reacher5d and box pushing have a hook, the other paper tasks the StepHook."""
    hooked = set()
    for env_id in envs.list_tasks("paper"):
        task = envs.make(env_id, mp="prodmp").unwrapped
        if hasattr(task, "segment_hook"):
            hooked.add(type(task).__name__)
            assert hash(task.segment_key) is not None, env_id
            hook = task.segment_hook([task])
            assert all(callable(getattr(hook, name)) for name in ("begin", "step", "end")), env_id
    assert hooked == {"Reacher5dEnv", "BoxPushingEnv"}
    dense, sparse = (envs.make(i, mp="prodmp").unwrapped for i in ("mp3rl/Reacher5d-v0", "mp3rl/Reacher5dSparse-v0"))
    assert dense.segment_key != sparse.segment_key
    boxes = [envs.make(i, mp="prodmp").unwrapped for i in ("mp3rl/BoxPushingDense-v0", "mp3rl/BoxPushingGoalSwitch-v0")]
    assert boxes[0].segment_key != boxes[1].segment_key
