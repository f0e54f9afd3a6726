"""Meta-World as MP tasks: table 3 settings, episode structure, and MP plans that solve reach-v3 through the
"metaworld" controller (action units, gain 1)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import mp3rl.envs

ENV_ID = "mp3rl/MetaWorld-reach-v3"


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gymnasium's env checker on Meta-World's constant goal coordinates
        yield


def _fit_params(env, t0: int, length: int, target: np.ndarray) -> np.ndarray:
    """MP parameters whose plan from the current state best matches ``target`` [length, 4] (least squares).

    The plans of ProMP and ProDMP are affine in the parameters, so the Jacobian's columns are plan(e_i) - plan(0).
    """
    pos, vel = (np.array(x) for x in env.unwrapped.mp_state())
    n = env.action_space.shape[0]
    base = env.primitive.plan(np.zeros(n), t0, length, pos, vel)[0].copy()
    jac = np.stack([(env.primitive.plan(np.eye(n)[i], t0, length, pos, vel)[0] - base).ravel() for i in range(n)], 1)
    params, *_ = np.linalg.lstsq(jac, (target - base).ravel(), rcond=1e-6)
    return params


def _ramp(start: np.ndarray, goal: np.ndarray, length: int, ramp_steps: int) -> np.ndarray:
    """[length, dof]: a smooth (cosine) move from ``start`` to ``goal`` over ``ramp_steps`` env steps, then hold."""
    s = np.clip(np.arange(1, length + 1) / ramp_steps, 0.0, 1.0)
    s = 0.5 - 0.5 * np.cos(np.pi * s)
    return start[None] + s[:, None] * (goal - start)[None]


def test_mp_defaults_are_table_3():
    bb = mp3rl.envs.make(ENV_ID, mp="promp")
    mp, ctrl = bb.resolved_config["mp"], bb.resolved_config["controller"]
    assert (mp["mp_type"], mp["num_basis"], mp["num_basis_zero_start"], mp["weights_scale"]) == ("promp", 5, 1, 10.0)
    assert mp["tau"] is None and bb.primitive.tau == pytest.approx(500 * 0.0125)  # tau = the episode duration
    assert ctrl["type"] == "metaworld" and ctrl["gain"] == 1.0
    assert bb.action_space.shape == (4 * 5,)
    rp = mp3rl.envs.make(ENV_ID, mp="prodmp", replan_every=100)
    mp, seg = rp.resolved_config["mp"], rp.resolved_config["segment"]
    assert (mp["mp_type"], mp["num_basis"], mp["weights_scale"]) == ("prodmp", 3, 10.0)
    assert (mp["alpha"], mp["auto_scale_basis"], mp["disable_goal"], mp["phase"]) == (10.0, True, True, "exp")
    assert seg["replan_every"] == 100
    assert rp.action_space.shape == (4 * 3,)  # disable_goal: no goal parameter


def test_black_box_episode_is_one_segment_of_exactly_500_env_steps_seen_through_the_context():
    env = mp3rl.envs.make(ENV_ID, mp="promp")
    ctx, _ = env.reset(seed=4)
    task = env.unwrapped
    current = task.raw._get_curr_obs_combined_no_goal()  # the first 18 observation entries, recomputed
    assert ctx.shape == (12,) and env.observation_space.shape == (12,)
    np.testing.assert_array_equal(ctx[:9], current[[0, 1, 2, 4, 5, 6, 11, 12, 13]])
    np.testing.assert_array_equal(ctx[9:], task.raw._target_pos)
    params = np.random.default_rng(0).normal(size=env.action_space.shape)
    obs, reward, terminated, truncated, info = env.step(params)
    assert info["segment_length"] == 500 and task._steps == 500
    assert (terminated, truncated) == (False, True)
    assert set(info["episode_metrics"]) == {"final_step_success", "success_step_fraction", "plans_per_episode"}
    assert isinstance(info["success"], bool) and np.isfinite(reward)
    with pytest.raises(RuntimeError):
        env.step(params)


def test_replanning_episode_is_five_segments_of_100_with_full_observation_and_time():
    env = mp3rl.envs.make(ENV_ID, mp="prodmp", replan_every=100)
    obs, _ = env.reset(seed=4)
    assert obs.shape == (40,) and obs[-1] == 0.0
    rng = np.random.default_rng(1)
    lengths, starts, times, ends = [], [], [], []
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(rng.normal(size=env.action_space.shape))
        lengths.append(info["segment_length"])
        starts.append(info["segment_start"])
        times.append(obs[-1])
        ends.append((terminated, truncated))
        done = terminated or truncated
    assert lengths == [100] * 5 and starts == [0, 100, 200, 300, 400]
    np.testing.assert_allclose(times, [0.2, 0.4, 0.6, 0.8, 1.0])
    assert ends == [(False, False)] * 4 + [(False, True)]
    assert env.unwrapped._steps == 500


def test_black_box_promp_plan_to_the_goal_solves_reach_and_is_tracked_exactly():
    env = mp3rl.envs.make(ENV_ID, mp="promp", segment={"return_trajectories": True})
    env.reset(seed=2)
    task = env.unwrapped
    start = task.mp_state()[0].copy()
    goal = np.append(task.raw._target_pos / task.action_scale, -1.0)  # action units; keep the gripper open
    assert np.linalg.norm(goal[:3] - start[:3]) > 5.0  # the goal is more than 5 cm away at the start
    params = _fit_params(env, 0, 500, _ramp(start, goal, 500, 250))
    _, _, _, truncated, info = env.step(params)
    assert truncated and info["success"]
    # The controller moves the commanded position by the desired delta, clipped to one unit (1 cm) per step: the
    # first step is clipped, from then on the plan moves < 1 unit per step and is tracked exactly.
    desired, actual = info["desired_pos"], info["actual_pos"]
    np.testing.assert_allclose(actual[0, :3], start[:3] + np.clip(desired[0, :3] - start[:3], -1.0, 1.0), atol=1e-9)
    assert np.abs(np.diff(desired[:, :3], axis=0)).max() < 1.0
    np.testing.assert_allclose(actual[1:], desired[1:], atol=1e-6)
    # The same parameters without the target (zero weights) stay put and fail.
    env.reset(seed=2)
    _, _, _, _, info = env.step(np.zeros_like(params))
    assert not info["success"]


def test_replanning_prodmp_plans_toward_the_observed_goal_solve_reach():
    env = mp3rl.envs.make(ENV_ID, mp="prodmp", replan_every=100)
    obs, _ = env.reset(seed=3)
    done, t = False, 0
    while not done:
        start = env.unwrapped.mp_state()[0].copy()
        goal = np.append(obs[36:39] / 0.01, -1.0)  # the replanning observation holds the goal (m)
        obs, _, terminated, truncated, info = env.step(_fit_params(env, t, 100, _ramp(start, goal, 100, 60)))
        t += info["segment_length"]
        done = terminated or truncated
    assert t == 500 and info["success"]


def test_mp_variant_is_deterministic_under_the_same_seed():
    def run():
        env = mp3rl.envs.make(ENV_ID, mp="prodmp", replan_every=100)
        obs, _ = env.reset(seed=8)
        out = [obs]
        rng = np.random.default_rng(3)
        for _ in range(5):
            obs, reward, *_ = env.step(rng.normal(size=env.action_space.shape))
            out.append(np.append(obs, reward))
        return np.concatenate(out)

    np.random.seed(0)
    first = run()
    np.random.seed(1)
    np.testing.assert_array_equal(first, run())


@pytest.mark.parametrize("algorithm, shapes, k", [("mp3", ((12,), (40,)), 100), ("mp3-bb", ((20,), (12,)), None)])
def test_table_3_presets_of_the_algorithms_build_the_same_mp_envs(algorithm, shapes, k):
    from mp3rl.algorithms.registry import env_kwargs, resolve_config

    env = mp3rl.envs.make(ENV_ID, **env_kwargs(algorithm, resolve_config(algorithm, ENV_ID, {})))
    assert (env.action_space.shape, env.observation_space.shape) == shapes
    assert env.resolved_config["segment"]["replan_every"] == k
    assert env.resolved_config["mp"]["phase"] == ("exp" if algorithm == "mp3" else "linear")
