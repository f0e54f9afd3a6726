"""Reacher5d (paper D.1): reward terms against hand computations, goal range, IK + PD solves it (the checks every
paper task shares: tests/envs/test_task_contract.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mp3rl.envs as E
from mp3rl.envs.tasks import reacher5d as R

LINKS = np.array([0.1, 0.1, 0.1, 0.1, 0.11])  # joint-to-joint lengths, the last one to the fingertip


def tip_fk(q: np.ndarray) -> np.ndarray:
    """Independent planar forward kinematics of the fingertip (x, y) in m."""
    phi = np.cumsum(q)
    return np.array([np.sum(LINKS * np.cos(phi)), np.sum(LINKS * np.sin(phi))])


def solve_ik(goal: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Damped least-squares IK on :func:`tip_fk` (numpy only, independent of MuJoCo)."""
    q = q0.copy()
    for _ in range(500):
        phi = np.cumsum(q)
        err = goal - tip_fk(q)
        if np.linalg.norm(err) < 1e-10:
            break
        # d tip / d q_j = sum_{i >= j} l_i (-sin phi_i, cos phi_i)
        jac = np.stack(
            [
                [-np.sum(LINKS[j:] * np.sin(phi[j:])) for j in range(5)],
                [np.sum(LINKS[j:] * np.cos(phi[j:])) for j in range(5)],
            ]
        )
        q = q + jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(2), err)
    return q


def test_fk_matches_mujoco_and_tip_on_goal_gives_zero_goal_term():
    env = R.Reacher5dEnv()
    env.reset(seed=0)
    q = np.array([0.3, -0.5, 0.8, 0.2, -1.1])
    qpos = env.data.qpos.copy()
    qpos[:5] = q
    env.set_state(qpos, np.zeros(env.model.nv))
    np.testing.assert_allclose(env.tip_position()[:2], tip_fk(q), atol=1e-12)
    env.set_goal(tip_fk(q))
    obs, reward, terminated, truncated, info = env.step(np.zeros(5))
    # No joint torque and no velocity: the arm stays, so the tip is still on the goal.
    assert info["reward_terms"]["goal_distance"] == pytest.approx(0.0, abs=1e-12)
    assert info["reward_terms"]["action_cost"] == 0.0
    assert reward == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(obs[17:20], 0.0, atol=1e-12)


def test_dense_reward_matches_hand_computation():
    env = R.Reacher5dEnv(sparse=False)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.uniform(-1, 1, size=5)
        obs, reward, _, _, info = env.step(a)
        q = np.arctan2(obs[5:10], obs[0:5])
        dist = np.linalg.norm(tip_fk(q) - obs[10:12])  # tip and goal share z = 0.01
        assert reward == pytest.approx(-np.sum(a**2) - dist, abs=1e-9)
        assert info["reward_terms"]["goal_distance"] == pytest.approx(-dist, abs=1e-9)
        assert sum(info["reward_terms"].values()) == pytest.approx(reward, abs=1e-12)


def test_sparse_reward_only_at_T_with_velocity_penalty():
    env = gym.make("mp3rl/Reacher5dSparse-v0")
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(1)
    for t in range(1, 201):
        a = rng.uniform(-1, 1, size=5).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        assert obs[20] == t  # the step count is part of the sparse observation
        tau = float(np.sum(a.astype(np.float64) ** 2))
        if t < 200:
            assert reward == pytest.approx(-tau, abs=1e-9)
            assert not truncated
        else:
            q = np.arctan2(obs[5:10], obs[0:5])
            dist = np.linalg.norm(tip_fk(q) - obs[10:12])
            vel = float(np.sum(obs[12:17] ** 2))
            assert reward == pytest.approx(-tau - 200 * dist - 10 * vel, rel=1e-9)
            assert truncated
            assert info["episode_metrics"]["final_distance"] == pytest.approx(dist, abs=1e-9)


def test_goals_in_upper_half_disc_and_context_is_the_goal():
    env = R.Reacher5dEnv()
    goals = []
    for seed in range(300):
        obs, _ = env.reset(seed=seed)
        goals.append(obs[env.context_mask])
        np.testing.assert_allclose(obs[10:12], env.goal)
    goals = np.array(goals)
    assert np.all(goals[:, 1] >= 0.0)
    assert np.all(np.linalg.norm(goals, axis=1) < 0.5)
    # Both quadrants are used and the disc is covered out to near its edge.
    assert goals[:, 0].min() < -0.3 and goals[:, 0].max() > 0.3 and np.linalg.norm(goals, axis=1).max() > 0.45
    assert np.flatnonzero(env.context_mask).tolist() == [10, 11]


def test_ik_plus_pd_with_task_gains_reaches_the_goal():
    """Inverse kinematics to the goal, tracked by the MP variant's PD gains (p = 1.0, d = 0.1), solves it."""
    env = R.Reacher5dEnv()
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        curl = np.full(5, 0.3)  # a curled start pointing roughly at the goal keeps the IK in joint4's range
        curl[0] = np.arctan2(env.goal[1], env.goal[0]) - 0.6
        q_goal = solve_ik(env.goal, q0=curl)
        assert abs(q_goal[4]) < 3.0
        assert np.linalg.norm(tip_fk(q_goal) - env.goal) < 1e-8
        for _ in range(200):
            q, qd = env.mp_state()
            a = np.clip(R.PD_P_GAIN * (q_goal - q) + R.PD_D_GAIN * (0.0 - qd), -1, 1)
            obs, reward, _, truncated, info = env.step(a)
        assert truncated
        assert info["episode_metrics"]["final_distance"] < 0.005


def test_mp_variants_use_the_paper_settings():
    promp = E.make("mp3rl/Reacher5d-v0", mp="promp")
    assert promp.action_space.shape == (25,)  # 5 basis functions x 5 joints (Table 1)
    assert promp.observation_space.shape == (2,)  # black-box: the goal
    assert promp.resolved_config["mp"]["num_basis_zero_start"] == 1
    assert promp.resolved_config["controller"]["p_gains"] == 1.0
    assert promp.resolved_config["controller"]["d_gains"] == 0.1
    replan = E.make("mp3rl/Reacher5dSparse-v0", mp="prodmp", replan_every=25)
    assert replan.observation_space.shape == (22,)  # full sparse observation + t / T
    obs, _ = replan.reset(seed=0)
    lengths = []
    done = False
    while not done:
        obs, _, terminated, truncated, info = replan.step(np.zeros(replan.action_space.shape))
        lengths.append(info["segment_length"])
        done = terminated or truncated
    assert lengths == [25] * 8 and obs[-1] == 1.0 and obs[20] == 200
    assert "final_distance" in info["episode_metrics"]


def test_prodmp_with_the_ik_goal_reaches_it():
    """Black-box ProDMP whose goal parameters are the IK joint angles, zero shape weights: the tracked trajectory
    ends on the goal point."""
    env = E.make("mp3rl/Reacher5d-v0", mp="prodmp")
    context, _ = env.reset(seed=3)
    curl = np.full(5, 0.3)
    curl[0] = np.arctan2(context[1], context[0]) - 0.6
    q_goal = solve_ik(context, q0=curl)
    params = np.zeros((5, 6))  # per joint: 5 weights, then the goal
    params[:, -1] = q_goal / env.resolved_config["mp"]["goal_scale"]
    _, _, _, truncated, info = env.step(params.reshape(-1))
    assert truncated and info["segment_length"] == 200
    assert info["episode_metrics"]["final_distance"] < 0.01


@pytest.mark.full
def test_prodmp_with_the_ik_goal_reaches_it_for_many_goals_full():
    env = E.make("mp3rl/Reacher5d-v0", mp="prodmp")
    for seed in range(30):
        context, _ = env.reset(seed=seed)
        curl = np.full(5, 0.3)
        curl[0] = np.arctan2(context[1], context[0]) - 0.6
        q_goal = solve_ik(context, q0=curl)
        params = np.zeros((5, 6))
        params[:, -1] = q_goal / env.resolved_config["mp"]["goal_scale"]
        _, _, _, _, info = env.step(params.reshape(-1))
        assert info["episode_metrics"]["final_distance"] < 0.01, seed
