"""Hopper Jump (paper D.3): max-height and landing bookkeeping, both rewards against hand computations (the checks
every paper task shares: tests/envs/test_task_contract.py)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mp3rl.envs as E
from mp3rl.envs.tasks import hopper_jump as H


def test_context_ranges_and_layout():
    env = H.HopperJumpEnv()
    ctx = np.array([env.reset(seed=s)[0][env.context_mask] for s in range(200)])
    assert np.flatnonzero(env.context_mask).tolist() == [3, 4, 5, 15]
    lo, hi = [-0.5, -0.2, 0.0, 0.3], [0.0, 0.0, 0.785, 1.35]
    assert np.all((ctx >= lo) & (ctx <= hi))
    assert np.all(ctx.min(0) < np.array(lo) + 0.05) and np.all(ctx.max(0) > np.array(hi) - 0.05)
    obs, _ = env.reset(seed=0)
    assert obs[1] == H.INIT_TORSO_Z
    np.testing.assert_allclose(obs[12:15], env.foot_position() - [obs[15], 0, 0])


def test_free_fall_height_and_max_height_bookkeeping():
    """Dropped at rest from 2 m, the torso falls exactly g t^2 / 2 in one step (RK4 is exact here)."""
    env = H.HopperJumpEnv()
    env.reset(seed=0)
    qpos = env.data.qpos.copy()
    qpos[1] = 2.0
    env.set_state(qpos, np.zeros(6))
    _, _, _, _, info = env.step(np.zeros(3))
    assert info["height"] == pytest.approx(2.0 - 0.5 * 9.81 * 0.008**2, abs=1e-9)
    assert info["max_height"] == info["height"]
    # Lift the hopper to 3 m once: the max follows, later lower heights leave it unchanged.
    qpos = env.data.qpos.copy()
    qpos[1] = 3.0
    env.set_state(qpos, np.zeros(6))
    _, _, _, _, info = env.step(np.zeros(3))
    peak = info["height"]
    assert peak == pytest.approx(3.0 - 0.5 * 9.81 * 0.008**2, abs=1e-9)
    heights = [peak]
    for _ in range(100):
        _, _, _, _, info = env.step(np.zeros(3))
        heights.append(info["height"])
        assert info["max_height"] == pytest.approx(max(heights), abs=0) and info["max_height"] == peak
    assert heights[-1] < peak - 1.0


def test_non_markovian_reward_against_hand_computation():
    env = gym.make("mp3rl/HopperJump-v0")
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    heights, landed_dist, contact_seen, left = [], None, False, False
    u = env.unwrapped
    for t in range(1, 251):
        a = rng.uniform(-1, 1, size=3).astype(np.float32)
        obs, r, terminated, truncated, info = env.step(a)
        heights.append(u.data.xipos[u.model.body("torso").id, 2])
        dist = np.linalg.norm(obs[12:15])  # heel minus goal, from the observation
        contact = u.foot_floor_contact()
        if landed_dist is None:  # first contact, then leave, then the landing step
            if not contact_seen:
                contact_seen = contact
            elif not left:
                left = not contact
            elif contact:
                landed_dist = dist
        tau = 1e-3 * float(np.sum(a.astype(np.float64) ** 2))
        if t < 250:
            assert r == pytest.approx(-tau, abs=1e-12)
            assert not (terminated or truncated)
        else:
            healthy = obs[1] >= 0.5 and np.all(np.abs(np.r_[u.data.qpos[2:], u.data.qvel]) < 100)
            cdist = 5.0 if landed_dist is None else landed_dist
            expected = -tau + 10 * max(heights) - 3 * dist - 2 * cdist + 2 * healthy
            assert r == pytest.approx(expected, abs=1e-9)
            assert truncated
            m = info["episode_metrics"]
            assert m["max_height"] == pytest.approx(max(heights), abs=1e-12)
            assert m["goal_distance"] == pytest.approx(dist, abs=1e-12)
            assert m["contact_distance"] == pytest.approx(cdist, abs=1e-12)
        assert r == pytest.approx(sum(info["reward_terms"].values()), abs=1e-12)
    assert landed_dist is not None  # the initial 0.25 m drop always lands, touches, bounces or not


def test_step_reward_against_hand_computation():
    env = H.HopperJumpEnv(reward="step")
    env.reset(seed=2)
    rng = np.random.default_rng(1)
    for _ in range(250):
        a = rng.uniform(-1, 1, size=3)
        obs, r, _, _, info = env.step(a)
        h = env.data.xipos[env.model.body("torso").id, 2]
        healthy = obs[1] >= 0.5 and np.all(np.abs(np.r_[env.data.qpos[2:], env.data.qvel]) < 100)
        expected = -1e-3 * np.sum(a**2) + 3 * h - 3 * np.linalg.norm(obs[12:15]) + 1.0 * healthy
        assert r == pytest.approx(expected, abs=1e-12)


def test_healthy_rule():
    env = H.HopperJumpEnv()
    env.reset(seed=0)
    qpos = env.data.qpos.copy()
    for z, vel, pitch, expected in ((0.6, 0.0, 3.0, True), (0.4, 0.0, 0.0, False), (1.0, 150.0, 0.0, False)):
        qpos[1], qpos[2] = z, pitch
        qvel = np.zeros(6)
        qvel[4] = vel
        env.set_state(qpos, qvel)
        assert env.is_healthy() is expected


def test_landing_distance_recorded_at_first_touchdown_after_leaving_the_floor():
    """Constructed: stand (contact), lift into the air (left), fall; the first touchdown step records R_cdist."""
    env = H.HopperJumpEnv()
    env.reset(seed=1)
    qpos = env.data.qpos.copy()
    qpos[1:6] = [1.205, 0.0, 0.0, 0.0, 0.0]  # upright, heel (at rootz - 1.21 m) 5 mm into the floor
    env.set_state(qpos, np.zeros(6))
    env.step(np.zeros(3))
    assert env.foot_floor_contact() and env.contact_distance is None
    qpos = env.data.qpos.copy()
    qpos[1] = 1.6  # 0.35 m up, at rest
    env.set_state(qpos, np.zeros(6))
    env.step(np.zeros(3))
    assert not env.foot_floor_contact() and env.contact_distance is None
    for t in range(100):  # noqa: B007 (t is read after the loop)
        _, _, _, _, info = env.step(np.zeros(3))
        if env.foot_floor_contact():
            break
    # free fall of ~0.39 m takes ~0.28 s = ~35 steps
    assert 25 <= t <= 45
    assert env.contact_distance == pytest.approx(info["goal_distance"], abs=1e-12)
    recorded = env.contact_distance
    for _ in range(50):
        env.step(np.zeros(3))
    assert env.contact_distance == recorded  # only the first landing counts


def test_mp_variants_use_the_paper_settings():
    env = E.make("mp3rl/HopperJump-v0", mp="promp", segment={"return_trajectories": True})
    assert env.action_space.shape == (15,)  # 5 basis functions x 3 joints (D.3, Table 4)
    assert env.observation_space.shape == (4,)  # initial joint angles + goal x
    env.reset(seed=0)
    _, reward, _, truncated, info = env.step(np.full(15, 0.05))
    assert truncated and info["segment_length"] == 250
    assert set(info["episode_metrics"]) == {
        "max_height",
        "goal_distance",
        "contact_distance",
        "landed",
        "plans_per_episode",
    }
    # The episode's reward: action costs of all 250 steps plus the final non-Markovian terms.
    terms = info["reward_terms"]
    final = terms["height"] + terms["goal_distance"] + terms["contact_distance"] + terms["healthy"]
    assert reward == pytest.approx(-1e-3 * info["control_cost"] + final, rel=1e-9)
    assert np.all(info["step_rewards"][:-1] <= 0.0) and terms["height"] == 10 * info["max_height"]
