"""Meta-World adapter, step-based (default run: a few tasks; tests/envs/test_metaworld_full.py checks all 50)."""

from __future__ import annotations

import warnings

import gymnasium as gym
import metaworld_checks as checks  # tests/envs/metaworld_checks.py (pytest puts tests/envs on sys.path)
import numpy as np
import pytest

import mp3rl.envs
from mp3rl.envs.metaworld_tasks import (
    EPISODE_STEPS,
    METAWORLD_50,
    METAWORLD_TASK_NAMES,
    MetaWorldTask,
    env_id_of,
    mt1_task_instances,
)

# CI subset: one-object reach, grasp-and-place, articulated object, two-object task.
# two quick experts in the default run (5 s each); pick-place, stick-pull (10 s each) and the other 46 are in
# test_metaworld_full.py
CI_TASKS = ("reach-v3", "door-open-v3")


def _expert(name: str):
    from metaworld.policies import ENV_POLICY_MAP

    return ENV_POLICY_MAP[name]()


def test_the_50_tasks_are_metaworlds_and_registered_in_their_group():
    import metaworld

    assert list(METAWORLD_TASK_NAMES) == list(metaworld.MT1.ENV_NAMES)
    assert len(METAWORLD_50) == 50 and len(set(METAWORLD_50)) == 50
    assert METAWORLD_50[30] == "mp3rl/MetaWorld-pick-place-v3"
    assert mp3rl.envs.list_tasks("metaworld") == sorted(METAWORLD_50)
    spec = mp3rl.envs.task_spec("mp3rl/MetaWorld-pick-place-v3")
    assert spec.group == "metaworld" and spec.max_episode_steps == 500
    assert gym.spec("mp3rl/MetaWorld-reach-v3").max_episode_steps == 500


def test_unknown_task_and_bad_arguments_are_rejected_with_the_allowed_values():
    with pytest.raises(ValueError, match="unknown Meta-World task 'pick-place-v2'.*pick-place-v3"):
        env_id_of("pick-place-v2")
    with pytest.raises(ValueError, match="unknown Meta-World task 'reach'"):
        MetaWorldTask("reach")
    with pytest.raises(ValueError, match="task_instances must be 50 .* or None"):
        MetaWorldTask("reach-v3", task_instances=10)
    env = MetaWorldTask("reach-v3")
    with pytest.raises(ValueError, match=r"task_index must be in \[0, 50\)"):
        env.reset(seed=0, options={"task_index": 50})
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['goal'\]"):
        env.reset(seed=0, options={"goal": 1})
    with pytest.raises(ValueError, match="needs task_instances=50"):
        MetaWorldTask("reach-v3", task_instances=None).reset(seed=0, options={"task_index": 0})


def test_spaces_dt_and_mp_members():
    env = MetaWorldTask("pick-place-v3")
    assert env.observation_space.shape == (39,) and env.observation_space.dtype == np.float64
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
    assert env.dt == pytest.approx(0.0025 * 5)
    assert env.mp_num_dof == 4
    assert np.flatnonzero(env.context_mask).tolist() == [0, 1, 2, 4, 5, 6, 11, 12, 13, 36, 37, 38]
    obs, info = env.reset(seed=3)
    assert obs.shape == (39,) and obs.dtype == np.float64 and env.observation_space.contains(obs)
    # Goal visible (MT1): the last three entries are the instance's goal, the object sits at its initial position.
    rand_vec = info["task_rand_vec"]
    np.testing.assert_array_equal(obs[36:39], rand_vec[3:6])
    np.testing.assert_allclose(obs[4:6], rand_vec[0:2], atol=1e-9)


def test_episode_is_500_steps_never_terminates_and_then_refuses_to_step():
    env = mp3rl.envs.make("mp3rl/MetaWorld-reach-v3")
    env.reset(seed=0)
    policy = _expert("reach-v3")
    obs, _ = env.reset(seed=0)
    flags = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(EPISODE_STEPS):
            obs, _, terminated, truncated, info = env.step(policy.get_action(obs))
            flags.append((terminated, truncated))
    assert info["success"]  # the expert solves reach: it did not end the episode early
    assert [f for f in flags if f != (False, False)] == [(False, True)] and flags[-1] == (False, True)
    with pytest.raises(RuntimeError, match="episode is over"):
        env.unwrapped.step(np.zeros(4, dtype=np.float32))


def test_success_is_sticky_and_episode_metrics_count_success_steps():
    env = MetaWorldTask("reach-v3")
    obs, _ = env.reset(seed=1)
    policy = _expert("reach-v3")
    sticky, per_step = [], []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for t in range(EPISODE_STEPS):
            # Expert for 150 steps (it reaches the goal), then drive the hand away from the goal until the end.
            if t < 150:
                action = policy.get_action(obs)
            else:
                away = -np.clip(10.0 * (obs[36:39] - obs[0:3]), -1.0, 1.0)
                action = np.append(away, 0.0).astype(np.float32)
            obs, _, _, _, info = env.step(action)
            sticky.append(info["success"])
            per_step.append(info["step_success"])
    first = per_step.index(True)
    assert first < 150
    assert not any(sticky[:first]) and all(sticky[first:])
    assert not per_step[-1]  # the hand has left the goal: Meta-World's own flag is off again ...
    assert sticky[-1]  # ... the episode still counts as a success
    metrics = info["episode_metrics"]
    assert metrics["final_step_success"] == 0.0
    assert metrics["success_step_fraction"] == pytest.approx(sum(per_step) / EPISODE_STEPS)
    assert 0 < metrics["success_step_fraction"] < 1


@pytest.mark.parametrize("name", ["reach-v3", "stick-pull-v3", "assembly-v3"])
def test_task_sets_are_metaworlds_mt1_bit_for_bit_and_leave_the_global_rng_alone(name):
    assert checks.task_set_matches_mt1(name, seed=11)
    assert mt1_task_instances(name, 11) is mt1_task_instances(name, 11)  # cached
    assert not np.array_equal(mt1_task_instances(name, 11), mt1_task_instances(name, 12))


def test_every_reset_draws_an_mt1_instance_and_task_index_selects_one():
    env = MetaWorldTask("push-v3")
    task_set = mt1_task_instances("push-v3", 7)
    seen = []
    obs, info = env.reset(seed=7)
    for _ in range(12):
        assert 0 <= info["task_index"] < 50
        np.testing.assert_array_equal(info["task_rand_vec"], task_set[info["task_index"]])
        np.testing.assert_array_equal(obs[36:38], task_set[info["task_index"]][3:5])  # push sets the goal z itself
        seen.append(info["task_index"])
        obs, info = env.reset()
    assert len(set(seen)) > 5  # 12 draws from 50 instances
    # The same draws as Meta-World's RandomTaskSelectWrapper: Generator(seed).choice(50) per reset.
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(7)))
    assert seen == [int(rng.choice(50)) for _ in range(12)]
    obs, info = env.reset(options={"task_index": 4})
    assert info["task_index"] == 4
    np.testing.assert_array_equal(obs[36:38], task_set[4][3:5])


def test_fresh_instances_mode_draws_a_new_instance_every_reset_from_the_same_space():
    env = MetaWorldTask("push-v3", task_instances=None)
    vecs = [env.reset(seed=7)[1]["task_rand_vec"]] + [env.reset()[1]["task_rand_vec"] for _ in range(5)]
    assert len({v.tobytes() for v in vecs}) == 6
    low, high = env.raw._random_reset_space.low, env.raw._random_reset_space.high
    assert all(np.all(v >= low) and np.all(v <= high) for v in vecs)
    # The draws are i.i.d. from the RandomState(seed) stream that also builds the MT1 set, so the first 50 fresh
    # instances are the MT1 set's in order; from the 51st on they are new.
    np.testing.assert_array_equal(np.stack(vecs), mt1_task_instances("push-v3", 7)[:6])
    for _ in range(45):
        env.reset()
    beyond = env.reset()[1]["task_rand_vec"]
    assert not (beyond == mt1_task_instances("push-v3", 7)).all(axis=1).any()


@pytest.mark.parametrize("name", CI_TASKS)
def test_expert_succeeds_exactly_as_in_raw_metaworld_with_the_same_seed(name):
    rows = checks.compare_expert(name, seed=3, episodes=2)
    assert [r.adapter_success for r in rows] == [r.raw_success for r in rows]
    # Stronger: the two episodes are bit-identical, step by step.
    assert all(r.identical for r in rows)


def test_same_seed_gives_identical_episodes_in_process_and_across_processes():
    runs = [
        {"env_id": "mp3rl/MetaWorld-reach-v3", "seed": 5, "episodes": 2},
        {"env_id": "mp3rl/MetaWorld-pick-place-v3", "seed": 5, "episodes": 1},
        {"env_id": "mp3rl/MetaWorld-door-open-v3", "seed": 5, "episodes": 1, "kwargs": {"task_instances": None}},
    ]
    here = []
    for run in runs:
        np.random.seed(0)
        obs_a, rew_a = checks.episode_trace(run["env_id"], run["seed"], run["episodes"], **run.get("kwargs", {}))
        np.random.seed(12345)  # a different global RNG state must not matter
        np.random.uniform(size=3)
        obs_b, rew_b = checks.episode_trace(run["env_id"], run["seed"], run["episodes"], **run.get("kwargs", {}))
        np.testing.assert_array_equal(obs_a, obs_b)
        np.testing.assert_array_equal(rew_a, rew_b)
        assert obs_a.shape == (run["episodes"], 501, 39) and np.all(np.isfinite(rew_a))
        assert np.ptp(obs_a[:, :, 0:3]) > 0.05  # the random actions really moved the hand
        here.append(checks.trace_digest(obs_a, rew_a))
    assert checks.trace_digests_in_subprocess(runs) == here
    # ... and a different seed gives a different episode.
    other = checks.trace_digest(*checks.episode_trace("mp3rl/MetaWorld-reach-v3", 6, 2))
    assert other != here[0]


def test_two_interleaved_envs_do_not_share_random_state():
    alone = checks.episode_trace("mp3rl/MetaWorld-reach-v3", 9, 1)[0][0, 0]
    a, b = MetaWorldTask("reach-v3"), MetaWorldTask("reach-v3")
    b.reset(seed=100)
    obs_a, _ = a.reset(seed=9)
    b.reset()
    np.testing.assert_array_equal(obs_a, alone)


def test_mp_state_is_the_commanded_hand_position_in_action_units_and_the_gripper_command():
    env = MetaWorldTask("reach-v3")
    env.reset(seed=0)
    pos, vel = env.mp_state()
    np.testing.assert_allclose(pos[:3], env.raw.hand_init_pos / 0.01, atol=1e-9)
    assert pos[3] == -1.0 and np.all(vel == 0.0)
    before = pos.copy()
    env.step(np.array([1.0, -0.25, 0.5, 0.3], dtype=np.float32))
    pos, vel = env.mp_state()
    np.testing.assert_allclose(pos[:3] - before[:3], [1.0, -0.25, 0.5], atol=1e-6)
    np.testing.assert_allclose(vel, np.array([1.0, -0.25, 0.5, 1.3]) / env.dt, rtol=1e-5)
    assert pos[3] == pytest.approx(0.3)
    # The hand follows the commanded position: after holding still it is there (to within gravity sag).
    for _ in range(40):
        env.step(np.zeros(4, dtype=np.float32))
    pos, vel = env.mp_state()
    np.testing.assert_allclose(env.raw.data.body("hand").xpos / 0.01, pos[:3], atol=0.5)
    assert np.all(vel == 0.0)


@pytest.mark.parametrize("task_instances", [50, None])
def test_episodes_neither_read_nor_change_numpys_global_rng(task_instances):
    np.random.seed(77)
    before = np.random.get_state()
    env = MetaWorldTask("pick-place-v3", task_instances=task_instances)
    env.reset(seed=0)
    for _ in range(EPISODE_STEPS):
        env.step(np.array([0.3, -0.2, 0.1, 1.0], dtype=np.float32))
    env.reset()
    after = np.random.get_state()
    assert before[0] == after[0] and np.array_equal(before[1], after[1]) and before[2:] == after[2:]
