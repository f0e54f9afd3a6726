"""Segment wrapper on the PointReach test env: segment lengths, eq. (1) with the algorithm's gamma, termination, event
triggers, black-box, max_plans (also under triggers), plans_per_episode, conditioning state (measured after the last
step, or the last desired one, then observed; reset on reset()), validity callback, hooks, errors."""

import numpy as np
import pytest

import mp3rl.envs as envs
from mp3rl.envs.mp_config import ControllerConfig, MPConfig, SegmentConfig
from mp3rl.envs.segment_wrapper import SegmentWrapper
from mp3rl.envs.tasks.point_reach import PointReachEnv

GAINS = dict(p_gains=200.0, d_gains=28.0)


def wrap(env=None, k=None, mp=None, **segment):
    env = env or PointReachEnv()
    mp = mp or MPConfig(num_basis=3, auto_scale_basis=True)
    return SegmentWrapper(
        env, mp, ControllerConfig(type="pd", **GAINS), SegmentConfig(replan_every=k, **segment), episode_steps=50
    )


def random_params(env, rng, scale=1.0):
    return rng.normal(size=env.action_space.shape) * scale


class TerminatingPointReach(PointReachEnv):
    """Terminates the episode after ``at`` steps."""

    def __init__(self, at=7, **kw):
        super().__init__(**kw)
        self.at = at

    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        return obs, r, term or self.steps >= self.at, trunc, info


def test_k_step_segments_execute_k_env_steps():
    env = wrap(k=10)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for j in range(1, 6):
        _, _, term, trunc, info = env.step(random_params(env, rng))
        assert info["segment_length"] == 10 and info["segment_start"] == 10 * (j - 1)
        assert env.unwrapped.steps == 10 * j
    assert trunc and not term and info["trigger"] == "episode_end"
    with pytest.raises(RuntimeError, match="reset"):
        env.step(random_params(env, rng))


def test_uneven_horizon_and_max_plans():
    env = wrap(k=15)
    env.reset(seed=0)
    lengths = []
    while True:
        _, _, term, trunc, info = env.step(np.zeros(env.action_space.shape))
        lengths.append(info["segment_length"])
        if term or trunc:
            break
    assert lengths == [15, 15, 15, 5]
    env = wrap(k=10, max_plans=2)
    env.reset(seed=0)
    assert env.step(np.zeros(8))[4]["segment_length"] == 10
    _, _, _, trunc, info = env.step(np.zeros(8))
    assert info["segment_length"] == 40 and trunc  # the last allowed plan runs to the episode end


def test_black_box_is_one_step_per_episode_with_the_context_observation():
    env = wrap(k=None)
    obs, _ = env.reset(seed=4)
    assert env.black_box and obs.shape == (2,)
    np.testing.assert_array_equal(obs, env.unwrapped.goal)
    _, _, term, trunc, info = env.step(random_params(env, np.random.default_rng(1)))
    assert trunc and info["segment_length"] == 50 and "episode_metrics" in info
    replanning = wrap(k=25)
    obs, _ = replanning.reset(seed=4)
    assert not replanning.black_box and obs.shape == (7,) and obs[-1] == 0.0
    obs, *_ = replanning.step(np.zeros(8))
    assert obs[-1] == pytest.approx(0.5) and np.array_equal(obs[:6], replanning.unwrapped._observation()[:6])


@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_segment_reward_is_eq1_of_the_replayed_steps(gamma):
    """Replay the desired trajectory with an independent PD + clip on a fresh env: same actions, same rewards,
    R = sum_i gamma^i r_i, tracking error and control cost as documented."""
    env = wrap(k=20, gamma=gamma, return_trajectories=True)
    env.reset(seed=9)
    replay = PointReachEnv()
    replay.reset(seed=9)
    rng = np.random.default_rng(2)
    for _ in range(3):
        _, R, term, trunc, info = env.step(random_params(env, rng, 2.0))
        rewards, actions = [], []
        for des_p, des_v in zip(info["desired_pos"], info["desired_vel"]):
            a = np.clip(200.0 * (des_p - replay.pos) + 28.0 * (des_v - replay.vel), -10.0, 10.0)
            _, r, *_ = replay.step(a)
            rewards.append(r)
            actions.append(a)
        rewards = np.array(rewards)
        np.testing.assert_allclose(info["step_rewards"], rewards, rtol=1e-12)
        assert R == pytest.approx(sum(gamma**i * r for i, r in enumerate(rewards)), rel=1e-12)
        np.testing.assert_allclose(info["actual_pos"][-1], replay.pos, rtol=1e-12)
        err = np.linalg.norm(info["desired_pos"] - info["actual_pos"], axis=1).mean()
        assert info["tracking_error"] == pytest.approx(err, rel=1e-12)
        assert info["control_cost"] == pytest.approx(float((np.array(actions) ** 2).sum()), rel=1e-12)
        if term or trunc:
            break


def test_termination_ends_the_segment_early():
    env = wrap(env=TerminatingPointReach(at=7), k=10)
    env.reset(seed=0)
    _, _, term, trunc, info = env.step(np.zeros(8))
    assert term and not trunc and info["segment_length"] == 7 and info["trigger"] == "episode_end"
    bb = wrap(env=TerminatingPointReach(at=33), k=None)
    bb.reset(seed=0)
    _, _, term, _, info = bb.step(np.zeros(8))
    assert term and info["segment_length"] == 33


def test_observation_change_trigger_fires_at_the_goal_switch():
    env = wrap(env=PointReachEnv(goal_switch=True), k=15, replan_on_obs_change="goal")  # = [4, 5]
    env.reset(seed=3)
    starts, lengths, triggers = [], [], []
    while True:
        obs, _, term, trunc, info = env.step(np.zeros(8))
        starts.append(info["segment_start"])
        lengths.append(info["segment_length"])
        triggers.append(info["trigger"])
        if len(starts) == 2:
            np.testing.assert_array_equal(obs[4:6], env.unwrapped.goal)  # the policy sees the new goal
        if term or trunc:
            break
    assert starts == [0, 15, 20, 35] and lengths == [15, 5, 15, 15]
    assert triggers == ["horizon", "observation_change", "horizon", "episode_end"]


def test_tracking_error_trigger_fires_at_the_first_step_above_the_threshold():
    params = np.array([0.3, -0.3, 0.3, 0.2, -0.3, 0.3, -0.3, -0.2])
    free = wrap(k=None, return_trajectories=True)
    free.reset(seed=0)
    info = free.step(params)[4]
    errors = np.linalg.norm(info["desired_pos"] - info["actual_pos"], axis=1)
    threshold = 0.5 * errors.max()
    expected = int(np.argmax(errors > threshold)) + 1  # steps executed up to and including the first exceedance
    assert 3 < expected < 45
    env = wrap(k=None, tracking_error_threshold=threshold, return_trajectories=True)
    assert not env.black_box  # an event trigger makes it a replanning env (full observation)
    env.reset(seed=0)
    _, _, term, trunc, info = env.step(params)
    assert info["trigger"] == "tracking_error" and info["segment_length"] == expected and not (term or trunc)
    _, _, _, _, info = env.step(params)  # the next segment starts there and replans from the measured state
    assert info["segment_start"] == expected


def test_replanning_starts_from_the_state_measured_after_the_last_step():
    env = wrap(k=10, return_trajectories=True)
    env.reset(seed=1)
    rng = np.random.default_rng(5)
    env.step(random_params(env, rng, 2.0))
    pos, vel = env.unwrapped.pos.copy(), env.unwrapped.vel.copy()
    params = random_params(env, rng, 2.0)
    _, _, _, _, info = env.step(params)
    expected, _ = env.primitive.trajectory(params, np.arange(11, 21) * 0.02, 0.2, pos, vel)
    np.testing.assert_allclose(info["desired_pos"], expected, atol=1e-12)


def test_condition_on_desired_uses_the_last_desired_state_and_resets():
    env = wrap(k=10, condition_on_desired=True, return_trajectories=True)
    rng = np.random.default_rng(6)
    p1, p2 = random_params(env, rng, 2.0), random_params(env, rng, 2.0)
    obs0, _ = env.reset(seed=2)
    # The plan depends on the desired state, so the observation carries it: [obs (6), des pos (2), des vel (2), t/T].
    assert env.observation_space.shape == obs0.shape == (6 + 2 + 2 + 1,)
    np.testing.assert_array_equal(obs0[6:10], np.concatenate([env.unwrapped.pos, env.unwrapped.vel]))  # no plan yet
    obs1, _, _, _, first = env.step(p1)
    second = env.step(p2)[4]
    des_p, des_v = first["desired_pos"][-1], first["desired_vel"][-1]
    assert not np.allclose(des_p, first["actual_pos"][-1])  # measured and desired differ at t_b: the choice matters
    np.testing.assert_array_equal(obs1[6:8], des_p)
    np.testing.assert_array_equal(obs1[8:10], des_v)
    np.testing.assert_array_equal(obs1[:2], first["actual_pos"][-1])  # the measured position stays in front
    assert obs1[-1] == pytest.approx(10 / 50)
    expected, _ = env.primitive.trajectory(p2, np.arange(11, 21) * 0.02, 0.2, des_p, des_v)
    np.testing.assert_allclose(second["desired_pos"], expected, atol=1e-12)
    # reset() clears the conditioning state: the new episode plans from the measured start state again
    env.reset(seed=2)
    again = env.step(p1)[4]
    np.testing.assert_allclose(again["desired_pos"], first["desired_pos"], atol=0)


def test_measured_conditioning_adds_nothing_to_the_observation():
    """The default (paper appendix B) plans from the measured state, which the observation already holds."""
    env = wrap(k=10)
    obs, _ = env.reset(seed=2)
    assert not env.segment_config.condition_on_desired and obs.shape == (6 + 1,)
    np.testing.assert_array_equal(obs[:4], np.concatenate([env.unwrapped.pos, env.unwrapped.vel]))


def test_segment_discount_is_the_algorithms_gamma():
    """env_kwargs of a method with a discount factor set the wrapper's eq.-1 discount to it; R = sum gamma^i r_i of
    the executed steps' rewards (themselves checked against a replay in test_segment_reward_is_eq1_...)."""
    from mp3rl.algorithms.registry import env_kwargs, resolve_config

    for algorithm, gamma in (("mp3", 0.9), ("mp3-ppo", 0.8), ("mp3-bb", 0.95)):
        config = resolve_config(algorithm, "mp3rl/PointReach-v0", {"gamma": gamma})
        kwargs = env_kwargs(algorithm, config)
        assert kwargs["segment"] == {"gamma": gamma}
        kwargs["segment"] = {**kwargs["segment"], "return_trajectories": True}
        env = envs.make("mp3rl/PointReach-v0", **kwargs)
        assert env.segment_config.gamma == gamma
        env.reset(seed=3)
        rng = np.random.default_rng(4)
        done = False
        while not done:
            _, R, term, trunc, info = env.step(random_params(env, rng))
            r = info["step_rewards"]
            assert len(r) > 1 and R == pytest.approx(float(np.sum(gamma ** np.arange(len(r)) * r)), rel=1e-12)
            assert R != pytest.approx(float(np.sum(r)), rel=1e-6)  # the discount really applies
            done = term or trunc
    for no_discount in ("es", "cmore"):  # the tables' "n.a.": the plain sum (segment default gamma = 1)
        kwargs = env_kwargs(no_discount, resolve_config(no_discount, "mp3rl/PointReach-v0", {}))
        assert "segment" not in kwargs and envs.make("mp3rl/PointReach-v0", **kwargs).segment_config.gamma == 1.0


class RecordingPointReach(PointReachEnv):
    """Keeps the info dict of its last step (to check that the wrapper does not modify the task's dicts)."""

    def step(self, action):
        out = super().step(action)
        self.last_info = out[4]
        return out


def test_max_plans_holds_when_a_trigger_fires_at_every_step():
    """A tracking threshold of 1e-12 fires after every env step; with max_plans = 3 the third plan still runs to
    the episode end, and plans_per_episode reports 3 (and the task's own final_distance) at the last step."""
    env = wrap(env=RecordingPointReach(), k=10, max_plans=3, tracking_error_threshold=1e-12)
    env.reset(seed=0)
    lengths, triggers, infos = [], [], []
    while True:
        _, _, term, trunc, info = env.step(np.full(8, 0.3))
        lengths.append(info["segment_length"])
        triggers.append(info["trigger"])
        infos.append(info)
        if term or trunc:
            break
    assert lengths == [1, 1, 48] and triggers == ["tracking_error", "tracking_error", "episode_end"]
    assert all("episode_metrics" not in i for i in infos[:-1])
    task_metrics = env.unwrapped.last_info["episode_metrics"]
    assert infos[-1]["episode_metrics"] == {**task_metrics, "plans_per_episode": 3.0}
    assert "plans_per_episode" not in task_metrics and set(task_metrics) == {"final_distance"}  # merged, not mutated
    unlimited = wrap(k=10, tracking_error_threshold=1e-12)
    unlimited.reset(seed=0)
    count = 0
    while True:
        count += 1
        _, _, term, trunc, info = unlimited.step(np.full(8, 0.3))
        if term or trunc:
            break
    assert count == 50 and info["episode_metrics"]["plans_per_episode"] == 50.0  # the trigger alone: every step


def test_plans_per_episode_for_black_box_replanning_and_rejected_plans():
    bb = wrap(env=RecordingPointReach(), k=None)
    bb.reset(seed=1)
    metrics = bb.step(np.zeros(8))[4]["episode_metrics"]
    assert metrics == {**bb.unwrapped.last_info["episode_metrics"], "plans_per_episode": 1.0}
    k15 = wrap(k=15)
    k15.reset(seed=1)
    n = 0
    while True:
        n += 1
        _, _, term, trunc, info = k15.step(np.zeros(8))
        if term or trunc:
            break
    assert n == 4 and info["episode_metrics"]["plans_per_episode"] == 4.0
    checked = wrap(env=CheckedPointReach(), k=10)
    checked.reset(seed=0)
    checked.step(np.zeros(8))
    bad = np.zeros(8)
    bad[3] = 3.0
    info = checked.step(bad)[4]
    assert info["trigger"] == "invalid_trajectory" and info["episode_metrics"] == {"plans_per_episode": 2.0}


@pytest.mark.parametrize(
    "env_id", ["mp3rl/BoxPushingDense-v0", "mp3rl/TableTennis-v0", "mp3rl/HopperJump-v0", "mp3rl/Reacher5d-v0"]
)  # (Beer Pong: the same wrapper path, 9 s to build)
def test_every_paper_mp_env_reports_plans_per_episode_with_its_task_metrics(env_id):
    env = envs.make(env_id, mp="prodmp")
    env.reset(seed=0)
    low, high = env.action_space.low, env.action_space.high
    params = np.clip(np.zeros(env.action_space.shape), low, high)
    info = env.step(params)[4]
    metrics = info["episode_metrics"]
    assert metrics["plans_per_episode"] == 1.0 and len(metrics) > 1  # the task's own metrics are kept beside it


class CheckedPointReach(PointReachEnv):
    """Rejects desired trajectories that leave |p| <= 0.5 and records on_plan calls."""

    def __init__(self, **kw):
        super().__init__(**kw)
        self.plans = []

    def check_trajectory(self, pos, vel):
        return bool(np.all(np.abs(pos) <= 0.5)), -5.0 - float(np.abs(pos).max())

    def on_plan(self, tau, delay, pos, vel):
        self.plans.append((tau, delay, pos.shape))


def test_invalid_trajectory_is_not_simulated_and_ends_the_episode():
    env = wrap(env=CheckedPointReach(), k=10)
    env.reset(seed=0)
    params = np.zeros(8)
    params[3] = 0.3  # goal x = 0.3 m: valid
    _, r, term, _, info = env.step(params)
    assert not term and info["segment_length"] == 10 and env.unwrapped.plans == [(1.0, 0.0, (10, 2))]
    bad = np.zeros(8)
    bad[3] = 3.0
    _, r, term, trunc, info = env.step(bad)
    assert term and not trunc and info["segment_length"] == 0 and info["trigger"] == "invalid_trajectory"
    assert r < -5.0 and env.unwrapped.steps == 10  # not simulated
    assert len(env.unwrapped.plans) == 1  # on_plan only sees trajectories that are executed


def test_learned_duration_is_clipped_and_passed_to_on_plan():
    mp = MPConfig(num_basis=2, learn_tau=True, tau_bound=(0.5, 1.0), auto_scale_basis=True)
    env = wrap(env=CheckedPointReach(), k=None, mp=mp)
    low, high = env.action_space.low, env.action_space.high
    assert env.action_space.shape == (1 + 2 * 3,) and (low[0], high[0]) == (0.5, 1.0)
    env.reset(seed=0)
    params = np.zeros(7)
    params[0] = 7.0  # clipped to 1.0
    env.step(params)
    assert env.unwrapped.plans[0][:2] == (1.0, 0.0)


def test_make_overrides_and_errors():
    env = envs.make(
        "mp3rl/PointReach-v0",
        mp="prodmp",
        replan_every=5,
        segment={"gamma": 0.5},
        controller={"p_gains": [100.0, 50.0]},
        mp_config={"num_basis": 4},
    )
    assert env.replan_every == 5 and env.segment_config.gamma == 0.5 and env.action_space.shape == (10,)
    np.testing.assert_array_equal(env.controller.p_gains, [100.0, 50.0])
    assert envs.make("mp3rl/PointReach-v0", mp={"mp_type": "promp", "num_basis": 4}).action_space.shape == (8,)
    with pytest.raises(ValueError, match="segment: unknown key"):
        envs.make("mp3rl/PointReach-v0", mp="prodmp", segment={"replan_evry": 3})
    with pytest.raises(ValueError, match="allowed"):
        envs.make("mp3rl/PointReach-v0", mp="prodmp", basis=3)
    with pytest.raises(ValueError, match="unknown MP type"):
        envs.make("mp3rl/PointReach-v0", mp="vmp")
    with pytest.raises(ValueError, match="replan_every"):
        envs.make("mp3rl/PointReach-v0", mp="prodmp", replan_every=0)
    # k > T is refused, as the sweep validation refuses it (no clamp: the recorded k would not be the one run)
    assert envs.make("mp3rl/PointReach-v0", mp="prodmp", replan_every=50).replan_every == 50
    with pytest.raises(ValueError, match=r"segment.replan_every must be at most the episode length T = 50 .* got 51"):
        envs.make("mp3rl/PointReach-v0", mp="prodmp", replan_every=51)
    with pytest.raises(ValueError, match="controller.type"):
        envs.make("mp3rl/PointReach-v0", mp="prodmp", controller={"type": "impedance"})
    with pytest.raises(ValueError, match="replan_on_obs_change"):
        envs.make("mp3rl/PointReach-v0", mp="prodmp", replan_every=5, segment={"replan_on_obs_change": [9]})
    with pytest.raises(ValueError, match="no observation group 'ball'"):
        envs.make("mp3rl/PointReach-v0", mp="prodmp", replan_every=5, segment={"replan_on_obs_change": "ball"})
    indices = envs.make(
        "mp3rl/PointReachGoalSwitch-v0", mp="prodmp", replan_every=5, segment={"replan_on_obs_change": [4, 5]}
    )
    assert indices._obs_change_idx.tolist() == [4, 5]
    with pytest.raises(ValueError, match="expected 8 MP parameters"):
        e = envs.make("mp3rl/PointReach-v0", mp="prodmp")
        e.reset(seed=0)
        e.step(np.zeros(3))
