"""Beer Pong (paper D.4): spec facts, the four reward conditions and the release-time penalty on constructed
situations, the carried ball and its release, a scripted throw into the cup, the MP variant (the checks every
paper task shares: tests/envs/test_task_contract.py)."""

from __future__ import annotations

import numpy as np
import pytest

import mp3rl.envs as E
from mp3rl.envs.tasks import beer_pong as BP

GRAVITY = 9.81


def make_env() -> BP.BeerPongEnv:
    return E.make("mp3rl/BeerPong-v0").unwrapped


def run_to_end(env: BP.BeerPongEnv, action=None, record=None):
    """Step with ``action`` (zeros) until T; return the last step's (reward, info); append ball positions to record."""
    action = np.zeros(7) if action is None else action
    while True:
        _, reward, terminated, truncated, info = env.step(action)
        if record is not None:
            record.append(env.ball_position())
        if terminated or truncated:
            assert truncated and not terminated and env._steps == BP.EPISODE_STEPS
            return reward, info


def test_spec_facts_and_mp_parameter_count():
    env = make_env()
    np.testing.assert_allclose(env.model.actuator_gear[:, 0], [150, 200, 50, 60, 5, 5, 2])
    assert env.observation_space.shape == (30,)
    assert np.flatnonzero(env.context_mask).tolist() == [27, 28]
    mp_env = E.make("mp3rl/BeerPong-v0", mp="promp")
    assert mp_env.action_space.shape == (15,)  # 7 joints x 2 basis + the release time
    assert (mp_env.action_space.low[0], mp_env.action_space.high[0]) == BP.MP_TAU_BOUND
    np.testing.assert_allclose(mp_env.controller_config.p_gains, [1.5, 5, 2.55, 3, 2, 2, 1.25])
    obs, _ = mp_env.reset(seed=3)
    assert obs.shape == (2,)
    assert BP.CUP_X_RANGE[0] <= obs[0] <= BP.CUP_X_RANGE[1] and BP.CUP_Y_RANGE[0] <= obs[1] <= BP.CUP_Y_RANGE[1]
    np.testing.assert_allclose(obs, mp_env.unwrapped.model.body_pos[mp_env.unwrapped._cup_body, :2])


def test_spaces_of_the_mp_variant():
    # gymnasium's check_env (tests/envs/test_task_contract.py) requires that one step does not end the episode, which
    # a black-box step always does: the MP variant's spaces are checked here.
    env = E.make("mp3rl/BeerPong-v0", mp="promp")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and np.isfinite(reward) and truncated and not terminated
    assert isinstance(info["success"], bool) and set(info["episode_metrics"]) >= {"ball_in_cup", "release_time"}


def test_bad_release_time_is_refused():
    env = make_env()
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="release_time"):
            env.set_release_time(bad)


def test_release_time_penalty_values():
    assert BP.release_time_penalty(0.5) == 0.0
    assert BP.release_time_penalty(0.1) == 0.0 and BP.release_time_penalty(1.0) == 0.0
    assert BP.release_time_penalty(0.05) == pytest.approx(-30 - 10 * 0.05**2)
    assert BP.release_time_penalty(1.5) == pytest.approx(-30 - 10 * 0.5**2)


def test_ball_dropped_into_the_cup_is_success_with_condition_4_reward():
    env = make_env()
    env.reset(seed=3)
    env.set_release_time(0.1)  # B_min: no release penalty; the ball is carried for 10 steps
    for _ in range(10):
        env.step(np.zeros(7))
    env.set_ball_state(env.cup_bottom() + [0.0, 0.0, 0.4], [0.0, 0.0, -1.0])
    reward, info = run_to_end(env)
    ball, bottom = env.ball_position(), env.cup_bottom()
    assert info["success"] and info["condition"] == 4 and info["episode_metrics"]["ball_in_cup"] == 1.0
    assert ball[2] - bottom[2] == pytest.approx(0.02, abs=2e-3)  # resting on the bottom (ball radius 0.02 m)
    assert reward == pytest.approx(-np.sum((bottom - ball) ** 2))  # zero actions: no action cost
    assert sum(info["reward_terms"].values()) == pytest.approx(reward)


def test_condition_2_no_contact_with_the_release_penalty():
    env = make_env()
    env.reset(seed=4)
    env.set_release_time(3.5)  # never released within T = 3 s: no contact at all, B > B_max
    record: list[np.ndarray] = []
    action = np.full(7, 0.01)
    reward, info = run_to_end(env, action, record)
    top, bottom = env.cup_top(), env.cup_bottom()
    min_top = min(float(np.sum((top - b) ** 2)) for b in record)
    tau = 0.01**2  # (1/K) sum of squared commands, the same every step
    expected = -4 - min_top - 0.5 * np.sum((bottom - record[-1]) ** 2) - 1e-4 * tau + (-30 - 10 * (3.5 - 1.0) ** 2)
    assert info["condition"] == 2 and not info["success"]
    assert reward == pytest.approx(expected, rel=1e-12)


def test_condition_3_table_contact():
    env = make_env()
    env.reset(seed=5)
    env.set_release_time(0.1)
    record: list[np.ndarray] = []
    for _ in range(10):
        env.step(np.zeros(7))
        record.append(env.ball_position())
    env.set_ball_state(env.cup_bottom() + [0.5, 0.3, 0.3], [0.0, 0.0, 0.0])  # 0.58 m beside the cup
    reward, info = run_to_end(env, record=record)
    top, bottom = env.cup_top(), env.cup_bottom()
    min_top = min(float(np.sum((top - b) ** 2)) for b in record)
    assert info["condition"] == 3 and info["episode_metrics"]["table_contact"] == 1.0
    assert reward == pytest.approx(-2 - min_top - 0.5 * np.sum((bottom - record[-1]) ** 2), rel=1e-12)


def test_condition_1_floor_before_table():
    env = make_env()
    env.reset(seed=6)
    env.set_cup_position([1.0, -1.5])
    env.set_release_time(0.1)
    record: list[np.ndarray] = []
    for _ in range(10):
        env.step(np.zeros(7))
        record.append(env.ball_position())
    drop = np.array([1.0, -0.8, 0.5])  # in front of the table edge (y = -1.3): straight onto the floor
    env.set_ball_state(drop, [0.0, 0.0, 0.0])
    reward, info = run_to_end(env, record=record)
    top, bottom = env.cup_top(), env.cup_bottom()
    min_top = min(float(np.sum((top - b) ** 2)) for b in record)
    floor_point = np.array([drop[0], drop[1], 0.0])  # a vertical drop touches the floor below its start
    expected = -4 - min_top - 0.5 * np.sum((bottom - record[-1]) ** 2) - 2 * np.sum((bottom - floor_point) ** 2)
    assert info["condition"] == 1 and info["episode_metrics"]["floor_contact_first"] == 1.0
    # The contact point lies within the penetration depth (a few mm) of the floor plane.
    assert reward == pytest.approx(expected, abs=0.05)
    terms = info["reward_terms"]
    assert terms["offset"] == -4 and terms["min_top_distance"] == pytest.approx(-min_top, rel=1e-12)


def test_ball_is_carried_until_the_release_then_flies_ballistically():
    env = make_env()
    env.reset(seed=0)
    env.set_release_time(0.2)
    action = np.array([0.0, 0.5, 0.0, 0.5, 0.0, 1.0, 0.0])
    for _step in range(20):
        _, _, _, _, info = env.step(action)
        assert not info["ball_released"]
        # Carried: at the hand's site (extrapolated by one physics step, so within |v| * 0.005 s).
        speed = np.linalg.norm(env.data.qvel[env._ball_qvel])
        assert np.linalg.norm(env.ball_position() - env.data.site_xpos[env._hold_site]) <= speed * 0.005 + 1e-9
    p0, v0 = env.ball_position(), env.data.qvel[env._ball_qvel].copy()
    assert np.linalg.norm(v0) > 3.0  # a real swing
    for n in range(1, 11):
        _, _, _, _, info = env.step(np.zeros(7))
        assert info["ball_released"]
        t = n * env.dt
        v_expected = v0 + np.array([0.0, 0.0, -GRAVITY * t])
        np.testing.assert_allclose(env.data.qvel[env._ball_qvel], v_expected, atol=1e-9)
        # Semi-implicit Euler: positions lag the exact parabola by g t h / 2.
        p_exact = p0 + v0 * t + np.array([0.0, 0.0, -0.5 * GRAVITY * t**2])
        np.testing.assert_allclose(env.ball_position(), p_exact, atol=GRAVITY * t * 0.005)


def test_scripted_throw_into_a_cup_placed_on_the_predicted_landing_point():
    """A fixed swing released after 0.2 s; the test predicts the parabola and puts the cup where it crosses the rim."""
    env = make_env()
    action, release_steps = np.array([0.0, 0.5, 0.0, 0.5, 0.0, 1.0, 0.0]), 20

    def throw(cup_xy=None):
        env.reset(seed=0)
        if cup_xy is not None:
            env.set_cup_position(cup_xy)
        env.set_release_time(release_steps * env.dt)
        for _ in range(release_steps):
            env.step(action)
        p, v = env.ball_position(), env.data.qvel[env._ball_qvel].copy()
        return p, v, *run_to_end(env)

    p, v, _, info = throw()
    assert not info["success"]
    rim = env.cup_top()[2] + 0.02  # ball centre at the rim height
    t = (v[2] + np.sqrt(v[2] ** 2 + 2 * GRAVITY * (p[2] - rim))) / GRAVITY
    crossing = p[:2] + v[:2] * t
    cup_xy = crossing + 0.02 * v[:2] / np.linalg.norm(v[:2])
    assert BP.CUP_Y_RANGE[0] < cup_xy[1] < BP.CUP_Y_RANGE[1]  # a throw onto the table, not a drop
    p2, _, reward, info = throw(cup_xy)
    np.testing.assert_array_equal(p2, p)  # the cup position does not change the swing
    assert info["success"] and info["condition"] == 4
    assert reward > -0.01


def test_mp_variant_sets_the_release_time_from_the_learned_duration():
    env = E.make("mp3rl/BeerPong-v0", mp="promp")
    env.reset(seed=0)
    params = np.zeros(15)
    params[0] = 0.45
    _, reward, terminated, truncated, info = env.step(params)
    assert truncated and info["segment_length"] == 300
    assert env.unwrapped.release_time == pytest.approx(0.45)
    assert info["episode_metrics"]["release_time"] == pytest.approx(0.45)
    assert info["reward_terms"]["release_time_penalty"] == 0.0
    env.reset(seed=0)
    params[0] = 1.5
    _, _, _, _, info = env.step(params)
    assert info["reward_terms"]["release_time_penalty"] == pytest.approx(-30 - 10 * 0.5**2)


def test_replanning_keeps_the_release_time_of_the_first_plan():
    """Not a paper setting (beer pong is black-box only): later plans must not move the release time."""
    env = E.make("mp3rl/BeerPong-v0", mp="promp", replan_every=100)
    env.reset(seed=0)
    taus = []
    while True:
        params = np.zeros(15)
        params[0] = 0.3 + 0.2 * len(taus)
        taus.append(params[0])
        _, _, terminated, truncated, info = env.step(params)
        if terminated or truncated:
            break
    assert len(taus) == 3 and env.unwrapped.release_time == pytest.approx(0.3)
    assert info["episode_metrics"]["release_time"] == pytest.approx(0.3)
    with pytest.raises(RuntimeError, match="reset"):
        env.unwrapped.step(np.zeros(7))
