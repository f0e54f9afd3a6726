"""``step_segments`` (M MP envs tracked in lockstep) returns what stepping each env alone returns, bit for bit.

The reference steps each env alone on the generic path (``use_fast_path = False``: the task's ``step`` at every env
step), which shares neither the lockstep nor the fast-step code."""

import numpy as np
import pytest

import mp3rl.envs as envs
from mp3rl.envs import segment_batch
from mp3rl.envs.segment_batch import step_segments
from tests.envs.test_fast_segment_path import _assert_identical

CASES = [
    ("mp3rl/Reacher5d-v0", {"mp": "prodmp"}),
    ("mp3rl/Reacher5dSparse-v0", {"mp": "promp"}),
    ("mp3rl/Reacher5dSparse-v0", {"mp": "prodmp", "replan_every": 25, "segment": {"return_trajectories": True}}),
    ("mp3rl/BoxPushingDense-v0", {"mp": "promp"}),
    ("mp3rl/BoxPushingGoalSwitch-v0", {"mp": "prodmp", "replan_every": 25, "segment": {"return_trajectories": True}}),
]


def _run(env_id: str, kwargs: dict, together: bool, num_envs: int = 4, episodes: int = 2) -> list:
    """Per env, the step results of ``episodes`` episodes; the M envs reset together and step in lockstep."""
    batch = [envs.make(env_id, **kwargs) for _ in range(num_envs)]
    for env in batch:
        env.use_fast_path = together
    rng = np.random.default_rng(3)
    low, high = batch[0].action_space.low, batch[0].action_space.high
    out: list[list] = [[] for _ in batch]
    for e in range(episodes):
        for j, env in enumerate(batch):
            out[j].append(env.reset(seed=100 * e + j)[0])
        done = False
        while not done:
            params = np.clip(rng.normal(0.0, 0.3, (num_envs,) + low.shape), low, high)
            results = step_segments(batch, params) if together else [env.step(p) for env, p in zip(batch, params)]
            for j, result in enumerate(results):
                out[j].append(result)
            done = all(r[2] or r[3] for r in results)
    return out


@pytest.mark.parametrize(("env_id", "kwargs"), CASES, ids=lambda c: str(c))
def test_lockstep_segments_equal_one_env_at_a_time_bit_for_bit(env_id, kwargs, monkeypatch):
    calls = []
    original = segment_batch._track_together
    monkeypatch.setattr(
        segment_batch, "_track_together", lambda members: calls.append(len(members)) or original(members)
    )
    together = _run(env_id, kwargs, together=True)
    assert calls and set(calls) == {4}, "the four envs were tracked together"
    _assert_identical(together, _run(env_id, kwargs, together=False))


def test_mixed_envs_in_one_call_each_get_their_own_results(monkeypatch):
    """Different start steps, an event trigger, other gains, the sparse reward and a plain gymnasium env in one call:
    the envs of one lane key (the first three: plans of different start steps and an event trigger) are tracked
    together, the others alone, and every result is the env's own."""
    import gymnasium as gym

    groups = []
    original = segment_batch._track_together
    monkeypatch.setattr(segment_batch, "_track_together", lambda m: groups.append(len(m)) or original(m))

    def build():
        a = envs.make("mp3rl/Reacher5d-v0", mp="prodmp", replan_every=20)
        b = envs.make("mp3rl/Reacher5d-v0", mp="prodmp", replan_every=20)
        c = envs.make("mp3rl/Reacher5d-v0", mp="prodmp", replan_every=20, segment={"tracking_error_threshold": 0.002})
        d = envs.make("mp3rl/Reacher5d-v0", mp="prodmp", replan_every=20, controller={"p_gains": 2.0})
        e = envs.make("mp3rl/Reacher5dSparse-v0", mp="prodmp", replan_every=20)
        f = gym.make("mp3rl/Reacher5d-v0")
        for i, env in enumerate((a, b, c, d, e, f)):
            env.reset(seed=i)
        return a, b, c, d, e, f

    rng = np.random.default_rng(0)
    group = build()
    params = [
        np.clip(rng.normal(0, 0.3, env.action_space.shape), env.action_space.low, env.action_space.high)
        if i < 5
        else env.action_space.sample()
        for i, env in enumerate(group)
    ]
    group[1].step(params[1])  # b is one segment ahead of a
    alone = build()
    for env in alone[:5]:
        env.use_fast_path = False
    alone[1].step(params[1])
    for _ in range(3):
        groups.clear()
        together = step_segments(group, params)
        _assert_identical(together, [env.step(p) for env, p in zip(alone, params)])
        assert groups == [3]
    with pytest.raises(ValueError, match="6 envs but 5"):
        step_segments(group, params[:5])
    # an env listed twice takes two segments, one after the other, as stepping it twice does
    twice = envs.make("mp3rl/Reacher5d-v0", mp="prodmp", replan_every=20)
    twice_alone = envs.make("mp3rl/Reacher5d-v0", mp="prodmp", replan_every=20)
    twice.reset(seed=9)
    twice_alone.use_fast_path = False
    twice_alone.reset(seed=9)
    _assert_identical(step_segments([twice, twice], params[:2]), [twice_alone.step(p) for p in params[:2]])


@pytest.mark.parametrize("env_id", ["mp3rl/Reacher5d-v0", "mp3rl/BoxPushingDense-v0", "mp3rl/PointReach-v0"])
def test_a_lone_env_is_tracked_by_its_own_tracker_through_its_tasks_hook(env_id, monkeypatch):
    """``SegmentWrapper.step`` of one env tracks the plan with the engine (its tracker of M = 1): a task with a segment
    hook (Reacher5d, box pushing) runs no ``step`` of its own; a task without one (PointReach) its ``step`` once per
    env step (the StepHook). The generic path calls the task's ``step`` every env step and not the engine."""
    from mp3rl.envs.segment_batch import SegmentTracker

    tracked, stepped = [], []
    original_track = SegmentTracker.track
    monkeypatch.setattr(
        SegmentTracker, "track", lambda self, plans: tracked.append(len(plans)) or original_track(self, plans)
    )
    env = envs.make(env_id, mp="prodmp", replan_every=25)
    task = env.unwrapped
    original_step = task.step
    task.step = lambda action: stepped.append(1) or original_step(action)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape))
    hooked = hasattr(task, "segment_hook")
    assert tracked == [1] and len(stepped) == (0 if hooked else info["segment_length"])
    env.use_fast_path = False
    stepped.clear()
    _, _, _, _, info = env.step(np.zeros(env.action_space.shape))
    assert tracked == [1], "the generic path tracks the env itself"
    assert len(stepped) == info["segment_length"] > 0


def test_a_lone_env_hands_the_engine_mujocos_own_arrays_and_m_envs_buffers():
    """The hook of one Reacher5d env hands MuJoCo's ``data.ctrl`` and joint state views (the engine clips into
    ``data.ctrl`` and reads the state where MuJoCo wrote it), a StepHook of one MuJoCo task the live state views,
    M envs buffers of their own; velocities are recorded only where trajectories are returned."""
    from mp3rl.envs.segment_batch import SegmentTracker

    env = envs.make("mp3rl/Reacher5d-v0", mp="prodmp", replan_every=25)
    task, hook = env.unwrapped, env._tracker.hook
    assert np.shares_memory(hook.ctrl, task.data.ctrl) and np.shares_memory(hook.pos, task.data.qpos)
    env.reset(seed=0)
    tracked = env._tracker.track([env.begin_segment(np.zeros(env.action_space.shape))])[0]
    np.testing.assert_array_equal(task.data.ctrl, tracked.actions[-1])  # the last command is MuJoCo's ctrl
    np.testing.assert_array_equal(task.data.qpos[:5], tracked.pos[-1])
    assert tracked.vel is None
    hopper = envs.make("mp3rl/HopperJump-v0", mp="prodmp", segment={"return_trajectories": True})
    assert np.shares_memory(hopper._tracker.hook.pos, hopper.unwrapped.data.qpos)
    assert not np.shares_memory(hopper._tracker.hook.ctrl, hopper.unwrapped.data.ctrl)
    pair = [envs.make("mp3rl/Reacher5d-v0", mp="prodmp") for _ in range(2)]
    batch = SegmentTracker([e.lane for e in pair]).hook
    assert batch.ctrl.shape == (2, 5) and not any(np.shares_memory(batch.ctrl, e.unwrapped.data.ctrl) for e in pair)
