"""PointReach test tasks: dynamics, rewards, success, goal switch, and their MP variants."""

import numpy as np
import pytest

import mp3rl.envs as envs
from mp3rl.envs.mp_task import MPTaskEnv
from mp3rl.envs.tasks.point_reach import DT, EPISODE_STEPS, PointReachEnv

IDS = ("mp3rl/PointReach-v0", "mp3rl/PointReachSparse-v0", "mp3rl/PointReachGoalSwitch-v0")


def test_registered_in_test_group():
    assert set(IDS) <= set(envs.list_tasks("test"))
    for env_id in IDS:
        assert envs.task_spec(env_id).max_episode_steps == EPISODE_STEPS == 50


def test_contract_and_spaces():
    env = PointReachEnv()
    assert isinstance(env, MPTaskEnv)
    assert env.dt == DT == 0.02 and env.mp_num_dof == 2
    assert env.observation_space.shape == (6,) and PointReachEnv(sparse=True).observation_space.shape == (7,)
    assert env.context_mask.tolist() == [False] * 4 + [True, True]


def test_double_integrator_and_dense_reward():
    env = PointReachEnv()
    obs, _ = env.reset(seed=3)
    goal = obs[4:6].copy()
    assert np.all(np.abs(goal) <= 1.0) and np.all(obs[:4] == 0)
    a = np.array([2.0, -1.0])
    obs, r, term, trunc, info = env.step(a)
    # semi-implicit Euler: v = a dt, p = v dt
    np.testing.assert_allclose(obs[2:4], a * 0.02)
    np.testing.assert_allclose(obs[0:2], a * 0.02**2)
    expected = -np.linalg.norm(obs[0:2] - goal) - 1e-3 * (a @ a)
    assert r == pytest.approx(expected, rel=1e-12)
    assert not term and not trunc and "episode_metrics" not in info


def test_sparse_reward_only_at_the_end():
    env = PointReachEnv(sparse=True)
    obs, _ = env.reset(seed=0)
    goal = obs[4:6].copy()
    a = np.array([1.0, 1.0])
    for t in range(1, 50):
        obs, r, term, trunc, info = env.step(a)
        assert r == pytest.approx(-1e-3 * 2.0)
        assert obs[6] == pytest.approx(t / 50) and not trunc
    obs, r, term, trunc, info = env.step(a)
    dist = np.linalg.norm(obs[:2] - goal)
    assert trunc and not term
    assert r == pytest.approx(-2e-3 - 10.0 * dist - 1.0 * (obs[2:4] @ obs[2:4]), rel=1e-12)
    assert info["episode_metrics"] == {"final_distance": pytest.approx(dist)}
    assert info["success"] == (dist < 0.05)


def test_goal_switch_at_forty_percent():
    env = PointReachEnv(goal_switch=True)
    obs, _ = env.reset(seed=5)
    first = obs[4:6].copy()
    for t in range(1, 21):
        obs, *_ = env.step(np.zeros(2))
        if t < 20:
            np.testing.assert_array_equal(obs[4:6], first)
    assert env.switch_step == 20
    assert not np.array_equal(obs[4:6], first)  # the observation after step 20 shows the new goal


def test_seeded_reset_is_reproducible():
    a, b = PointReachEnv(), PointReachEnv()
    np.testing.assert_array_equal(a.reset(seed=11)[0], b.reset(seed=11)[0])
    assert not np.array_equal(a.reset(seed=11)[0], a.reset(seed=12)[0])


def _goal_params(env, goal):
    """ProDMP parameters with zero weights and the goal parameter = goal (auto-scaled goal basis ~ 1)."""
    p = np.zeros(env.action_space.shape)
    per_dof = env.primitive.params_per_dof
    p[per_dof - 1] = goal[0]
    p[2 * per_dof - 1] = goal[1]
    return p


def test_black_box_variant_reaches_the_goal_in_one_step():
    env = envs.make("mp3rl/PointReach-v0", mp="prodmp")
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2,)  # the context: the goal
    assert env.action_space.shape == (2 * (3 + 1),)
    obs, r, term, trunc, info = env.step(_goal_params(env, obs))
    assert trunc and info["segment_length"] == 50
    assert info["success"] and info["episode_metrics"]["final_distance"] < 0.01


@pytest.mark.parametrize("env_id", IDS)
def test_replanning_variant_runs_five_segments(env_id):
    env = envs.make(env_id, mp="prodmp", replan_every=10)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (env.unwrapped.observation_space.shape[0] + 1,) and obs[-1] == 0.0
    lengths, done = [], False
    while not done:
        obs, r, term, trunc, info = env.step(_goal_params(env, obs[4:6]))
        lengths.append(info["segment_length"])
        done = term or trunc
    assert lengths == [10] * 5 and obs[-1] == pytest.approx(1.0)
    if env_id != "mp3rl/PointReachSparse-v0":
        assert info["success"]  # replanning toward the observed goal also follows the switched goal


@pytest.mark.parametrize("mp", ["promp", "dmp"])
def test_other_primitives_build(mp):
    env = envs.make("mp3rl/PointReach-v0", mp=mp)
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.zeros(env.action_space.shape))
    assert trunc and info["segment_length"] == 50 and np.isfinite(r)


def test_gymnasium_env_checker_passes():
    import warnings

    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # its advice on infinite / non-normalised Box bounds
        for kw in ({}, {"sparse": True}, {"goal_switch": True}):
            check_env(PointReachEnv(**kw), skip_render_check=True)
        # the replanning MP variant too (the black-box one ends after one step, which the checker rejects)
        check_env(envs.make("mp3rl/PointReachGoalSwitch-v0", mp="prodmp", replan_every=10), skip_render_check=True)
