"""Box Pushing (paper D.2): MJCF vs the Panda's DH table, reward terms on constructed states, gravity compensation and
torque clip, a scripted push, goal switching at step 20 (the checks every paper task shares:
tests/envs/test_task_contract.py)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import mp3rl.envs as E
from mp3rl.envs.tasks import box_pushing as B
from mp3rl.envs.tasks.mujoco_base import asset_path

# Published modified-DH parameters of the Panda (a_{i-1}, d_i, alpha_{i-1}), flange offset 0.107 m.
DH_A = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088]
DH_D = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0]
DH_ALPHA = [0.0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2]


def dh_frames(q: np.ndarray) -> list[np.ndarray]:
    """4x4 world transforms of frames 1..7 and the flange from the DH table (Craig's convention)."""

    def rot_x(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def rot_z(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def trans(x, z):
        t = np.eye(4)
        t[0, 3], t[2, 3] = x, z
        return t

    frames, t = [], np.eye(4)
    for i in range(7):
        t = t @ rot_x(DH_ALPHA[i]) @ trans(DH_A[i], 0) @ rot_z(q[i]) @ trans(0, DH_D[i])
        frames.append(t)
    frames.append(t @ trans(0, 0.107))
    return frames


def test_mjcf_validates_and_matches_the_dh_table():
    model = mujoco.MjModel.from_xml_path(str(asset_path("box_pushing.xml")))
    data = mujoco.MjData(model)
    assert (model.nu, model.nmocap) == (7, 1)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(B.Q_MIN, B.Q_MAX)
        data.qpos[:7] = q
        mujoco.mj_kinematics(model, data)
        frames = dh_frames(q)
        for i in range(7):
            body = data.body(f"panda_link{i + 1}")
            np.testing.assert_allclose(body.xpos, frames[i][:3, 3], atol=1e-7)
            np.testing.assert_allclose(body.xmat.reshape(3, 3), frames[i][:3, :3], atol=1e-7)
        np.testing.assert_allclose(data.body("panda_hand").xpos, frames[7][:3, 3], atol=1e-7)
    # Gaz et al. link masses and the authors' torque clip.
    np.testing.assert_allclose(
        [model.body(f"panda_link{i}").mass[0] for i in range(1, 8)],
        [4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522],
    )
    np.testing.assert_allclose(model.jnt_actfrcrange[:7, 1], B.TORQUE_LIMIT)
    np.testing.assert_allclose(model.jnt_range[:7, 0], B.Q_MIN)
    np.testing.assert_allclose(model.jnt_range[:7, 1], B.Q_MAX)


def test_mp_defaults_replanning_horizon_and_gains():
    spec = E.task_spec("mp3rl/BoxPushingDense-v0")
    assert spec.mp_defaults["replan"]["segment"]["replan_every"] == 25
    np.testing.assert_allclose(
        spec.mp_defaults["black_box"]["controller"]["p_gains"], [1.2, 1.2, 1.2, 1.2, 0.5, 0.3, 0.1]
    )
    np.testing.assert_allclose(
        spec.mp_defaults["black_box"]["controller"]["d_gains"], [0.1, 0.1, 0.1, 0.1, 0.06, 0.05, 0.03]
    )


def test_initial_state_rod_in_box_pointing_down():
    env = B.BoxPushingEnv()
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[14:17], B.BOX_INIT_POS, atol=1e-12)
    np.testing.assert_allclose(env.data.body("tcp").xpos, B.BOX_INIT_POS + [0, 0, 0.15], atol=1e-6)
    assert B.rotation_angle(env.data.body("push_rod").xquat, B.DESIRED_ROD_QUAT) < 1e-5
    np.testing.assert_allclose(env.rod_tip(), B.BOX_INIT_POS + [0, 0, 0.055], atol=1e-6)


@pytest.mark.parametrize("reward", ["dense", "temporal_sparse"])
def test_box_on_goal_gives_success_and_zero_distance_terms(reward):
    env = B.BoxPushingEnv(reward=reward)
    env.reset(seed=5)
    goal_pos, goal_quat = env.goal_pos.copy(), env.goal_quat.copy()
    env.set_box_pose(goal_pos, goal_quat)
    terms = env.reward_terms(np.zeros(7), last=True)
    assert terms["goal_distance"] == pytest.approx(0.0, abs=1e-12)
    assert terms["goal_rotation"] == pytest.approx(0.0, abs=1e-6)  # arccos near 1 is steep
    assert env.is_success()
    # Off by 0.06 m or by 0.6 rad the rule fails; 0.04 m and 0.4 rad pass.
    env.set_box_pose(goal_pos + [0.06, 0, 0], goal_quat)
    assert not env.is_success()
    env.set_box_pose(goal_pos + [0.04, 0, 0], goal_quat)
    assert env.is_success()
    theta = 2 * np.arctan2(goal_quat[3], goal_quat[0])
    env.set_box_pose(goal_pos, B.yaw_quat(theta + 0.6))
    assert env.rotation_error() == pytest.approx(0.6, abs=1e-9) and not env.is_success()
    env.set_box_pose(goal_pos, B.yaw_quat(theta + 0.4))
    assert env.is_success()
    terms = env.reward_terms(np.zeros(7), last=True)
    w = B.DENSE_WEIGHTS if reward == "dense" else B.SPARSE_WEIGHTS
    assert terms["goal_rotation"] == pytest.approx(-w["goal_rotation"] * np.arccos(np.cos(0.2)) / np.pi, abs=1e-9)


def test_reward_terms_against_hand_computation():
    for reward, w_energy, w_goal, w_rot in (("dense", 5e-4, 3.5, 2.0), ("temporal_sparse", 0.02, 350.0, 200.0)):
        env = B.BoxPushingEnv(reward=reward)
        env.reset(seed=2)
        rng = np.random.default_rng(0)
        for t in range(1, 101):
            a = rng.uniform(-0.3, 0.3, size=7)
            obs, r, _, truncated, info = env.step(a)
            terms = info["reward_terms"]
            box, box_q, goal, goal_q = obs[14:17], obs[17:21], obs[21:24], obs[24:28]
            tip = env.data.site("rod_tip").xpos
            rod_q = env.data.body("push_rod").xquat
            assert terms["energy"] == pytest.approx(-w_energy * np.sum((10 * a) ** 2), rel=1e-12)
            assert terms["rod_distance"] == pytest.approx(-np.clip(np.linalg.norm(box - tip), 0.05, 10), rel=1e-12)
            rod_rot = 2 / np.pi * np.arccos(min(abs(rod_q @ B.DESIRED_ROD_QUAT), 1.0))
            assert terms["rod_rotation"] == pytest.approx(-np.clip(rod_rot, 0.25, 2), rel=1e-12)
            r_goal = np.linalg.norm(box - goal)
            r_rot = np.arccos(min(abs(box_q @ goal_q), 1.0)) / np.pi
            if reward == "dense" or t == 100:
                assert terms["goal_distance"] == pytest.approx(-w_goal * r_goal, rel=1e-12)
                assert terms["goal_rotation"] == pytest.approx(-w_rot * r_rot, rel=1e-9)
            else:
                assert terms["goal_distance"] == 0.0 and terms["goal_rotation"] == 0.0
            assert r == pytest.approx(sum(terms.values()), abs=1e-12)
        assert truncated
        assert info["episode_metrics"]["final_position_error"] == pytest.approx(r_goal)


def test_joint_limit_error_hand_computed():
    q = (B.Q_MIN + B.Q_MAX) / 2
    assert B.joint_limit_error(q, np.zeros(7)) == 0.0
    q[3] = B.Q_MAX[3] + 0.1  # joint 4 above its (negative) upper bound
    q[5] = B.Q_MIN[5] - 0.2  # joint 6 below its lower bound
    qdot = np.zeros(7)
    qdot[0] = -(B.QDOT_MAX[0] + 0.5)
    qdot[6] = B.QDOT_MAX[6] - 0.1  # inside the bound: no contribution
    assert B.joint_limit_error(q, qdot) == pytest.approx(0.1 + 0.2 + 0.5)


def test_gravity_compensation_holds_the_arm_and_torque_is_clipped():
    env = B.BoxPushingEnv()
    env.reset(seed=0)
    q0 = env.mp_state()[0].copy()
    for _ in range(50):
        env.step(np.zeros(7))
    assert np.max(np.abs(env.mp_state()[0] - q0)) < 1e-4
    # Full action: 10 N m plus gravity compensation, clipped at 12 N m on joints 5-7.
    env.step(np.ones(7))
    assert np.all(np.abs(env.data.qfrc_actuator[:7]) <= B.TORQUE_LIMIT + 1e-9)
    expected = np.clip(10.0 + env.data.qfrc_gravcomp[:7], -B.TORQUE_LIMIT, B.TORQUE_LIMIT)
    np.testing.assert_allclose(env.data.qfrc_actuator[:7], expected, atol=1e-9)


def _amplified_ik_push(push: np.ndarray) -> tuple[np.ndarray, list[float]]:
    """Push the TCP by ``push`` (m, world frame; reached at step 50) with the MP variant's PD gains tracking
    q_d = q_0 + 3 (q_ik - q_0) over 100 steps from the seed-0 start: (box displacement [3], rod distance per step)."""
    env = B.BoxPushingEnv()
    env.reset(seed=0)
    start, q0 = env.data.body("tcp").xpos.copy(), env.init_arm_qpos.copy()
    desired, q = [], q0.copy()
    for t in range(101):
        q = env.solve_ik(start + push * min(t / 50, 1.0), B.TCP_DOWN_QUAT, q_init=q, iters=50)
        desired.append(q0 + 3.0 * (q - q0))
    desired = np.array(desired)
    desired_vel = np.gradient(desired, env.dt, axis=0)
    p, d = np.array(B.PD_P_GAINS), np.array(B.PD_D_GAINS)
    box0 = env.box_pose()[0]
    rod_dist = []
    for t in range(100):
        pos, vel = env.mp_state()
        _, _, _, _, info = env.step(p * (desired[t + 1] - pos) + d * (desired_vel[t + 1] - vel))
        rod_dist.append(-info["reward_terms"]["rod_distance"])
    return env.box_pose()[0] - box0, rod_dist


def test_scripted_push_moves_the_box_with_the_task_gains():
    """IK path of the TCP in +x tracked by the MP variant's PD gains: the rod stays in the box and pushes it.

    The gains are compliant (1.2 per rad in action units on the shoulder), so, like a learned MP, the desired joint
    path leads past the contact: q_d = q_0 + 3 (q_ik - q_0), with q_ik the IK of a 0.2 m straight push.
    """
    moved, rod_dist = _amplified_ik_push(np.array([0.2, 0.0, 0.0]))
    assert moved[0] > 0.1 and abs(moved[1]) < 0.05
    assert max(rod_dist) < 0.1  # the rod tip never leaves the box (half size 0.05 m, tip 0.055 m above the centre)


def test_goal_ranges_and_context():
    env = B.BoxPushingEnv()
    goals = np.array([env.reset(seed=s)[0][env.context_mask] for s in range(200)])
    assert np.all((goals[:, 0] >= 0.3) & (goals[:, 0] <= 0.6))
    assert np.all((goals[:, 1] >= -0.45) & (goals[:, 1] <= 0.45))
    np.testing.assert_allclose(goals[:, 2], -0.01)
    assert np.all(np.linalg.norm(goals[:, :2] - B.BOX_INIT_POS[:2], axis=1) >= 0.3)
    # yaw-only unit quaternions, covering both halves of [0, 2 pi)
    np.testing.assert_allclose(goals[:, 4:6], 0.0)
    np.testing.assert_allclose(np.linalg.norm(goals[:, 3:], axis=1), 1.0)
    theta = np.mod(2 * np.arctan2(goals[:, 6], goals[:, 3]), 2 * np.pi)
    assert theta.min() < 0.5 and theta.max() > 2 * np.pi - 0.5
    assert np.flatnonzero(env.context_mask).tolist() == list(range(21, 28))


@pytest.mark.parametrize("reward", ["dense", "temporal_sparse"])
def test_goal_switches_exactly_once_at_step_20(reward):
    env = B.BoxPushingEnv(reward=reward, goal_switching=True)
    deltas = []
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        old = obs[21:28].copy()
        switched_at = []
        for t in range(1, 101):
            obs, _, _, _, info = env.step(np.zeros(7))
            if info["goal_switched"]:
                switched_at.append(t)
                new = obs[21:28].copy()
                # the step's reward still refers to the old goal
                assert info["position_error"] == pytest.approx(np.linalg.norm(obs[14:17] - old[:3]))
            if t < 20:
                np.testing.assert_array_equal(obs[21:28], old)
            else:
                np.testing.assert_array_equal(obs[21:28], new)
        assert switched_at == [20]
        deltas.append(new[:2] - old[:2])
        assert new[2] == -0.01 and np.allclose(new[4:6], 0.0)
    deltas = np.array(deltas)
    assert np.all((deltas >= -0.25) & (deltas <= 0.2))
    assert deltas.min() < -0.1 and deltas.max() > 0.1


def test_no_switch_without_goal_switching():
    env = B.BoxPushingEnv()
    obs, _ = env.reset(seed=0)
    goal = obs[21:28].copy()
    for _ in range(100):
        obs, _, _, _, info = env.step(np.zeros(7))
        assert not info["goal_switched"]
    np.testing.assert_array_equal(obs[21:28], goal)


def test_mp_variants_use_the_paper_settings():
    bb = E.make("mp3rl/BoxPushingDense-v0", mp="promp")
    assert bb.action_space.shape == (35,)  # ProMP, 5 basis functions x 7 joints (Table 2, MP3-BB)
    assert bb.observation_space.shape == (7,)  # the goal pose
    replan = E.make("mp3rl/BoxPushingDense-v0", mp="prodmp", replan_every=25)
    assert replan.action_space.shape == (35,)  # ProDMP, (4 basis + goal) x 7 joints (Table 2, MP3; appendix A)
    goal_only = E.make("mp3rl/BoxPushingDense-v0", mp="prodmp", replan_every=25, mp_config={"num_basis": 0})
    assert goal_only.action_space.shape == (7,)  # Figure 7's N = 0: the goal basis only, SRL's action dimension
    cfg = replan.resolved_config
    # 4.9: the paper's measured conditioning state by default (fancy_gym's desired one is an override, below).
    # No plan limit: T / k = 4 plans at k = 25 (the code's max_planning_times 4), every k of Figure 7 stays intact.
    assert cfg["segment"]["max_plans"] is None and not cfg["segment"]["condition_on_desired"]
    # 4.4: fancy_gym's ProDMP registry defaults (the paper gives neither): alpha 10, phase tau 1.5 s.
    assert (cfg["mp"]["alpha"], cfg["mp"]["tau"]) == (10.0, 1.5)
    assert (replan.primitive.alpha, replan.primitive.tau) == (10.0, 1.5)
    # Black-box ProMP: fancy_gym's box-pushing ProMP weights scale 1 and bandwidth 2; the ProDMP keeps 0.3 and 3.
    bb_mp = bb.resolved_config["mp"]
    assert (bb_mp["weights_scale"], bb_mp["basis_bandwidth_factor"], bb_mp["num_basis_zero_start"]) == (1.0, 2.0, 1)
    assert np.all(bb.primitive.weights_scale == 1.0) and bb.primitive.rbf.basis_bandwidth_factor == 2.0
    bb_prodmp = E.make("mp3rl/BoxPushingDense-v0", mp="prodmp").resolved_config["mp"]
    assert (bb_prodmp["weights_scale"], bb_prodmp["basis_bandwidth_factor"], bb_prodmp["tau"]) == (0.3, 3.0, None)
    # A user's value still wins over the per-type default (the table's "weight scale" when one is given).
    user = E.make("mp3rl/BoxPushingDense-v0", mp={"mp_type": "promp", "weights_scale": 0.3})
    assert user.resolved_config["mp"]["weights_scale"] == 0.3
    replan.reset(seed=0)
    lengths, done = [], False
    while not done:
        _, _, terminated, truncated, info = replan.step(np.zeros(35))
        lengths.append(info["segment_length"])
        done = terminated or truncated
    assert lengths == [25, 25, 25, 25]
    k10 = E.make("mp3rl/BoxPushingDense-v0", mp="prodmp", replan_every=10)
    k10.reset(seed=0)
    plans, done = 0, False
    while not done:
        _, _, terminated, truncated, k10_info = k10.step(np.zeros(35))
        plans, done = plans + 1, terminated or truncated
    assert plans == 10 and k10_info["episode_metrics"]["plans_per_episode"] == 10  # k = 10: ten plans of 10 steps
    assert (
        set(info["episode_metrics"])
        == {"final_position_error", "final_rotation_error", "episode_energy", "plans_per_episode"}
        and info["episode_metrics"]["plans_per_episode"] == 4
    )
    assert isinstance(info["success"], bool)


@pytest.mark.parametrize("desired", [False, True])
def test_replanning_conditioning_state_and_what_the_policy_sees(desired):
    """Measured (default): the 2nd plan starts from the joint state after step 25, obs[0:14]. Desired (override):
    from the 1st plan's desired state at step 25, which the observation then carries at [28:35] and [35:42]."""
    env = E.make(
        "mp3rl/BoxPushingDense-v0",
        mp="prodmp",
        replan_every=25,
        segment={"condition_on_desired": desired, "return_trajectories": True},
    )
    assert env.observation_space.shape == ((28 + 14 + 1,) if desired else (28 + 1,))
    obs, _ = env.reset(seed=3)
    if desired:  # before the first plan: the measured start state
        np.testing.assert_array_equal(obs[28:42], obs[0:14])
    rng = np.random.default_rng(0)
    p1, p2 = rng.normal(size=35) * 0.5, rng.normal(size=35) * 0.5
    obs, _, _, _, first = env.step(p1)
    second = env.step(p2)[4]
    if desired:
        init_pos, init_vel = first["desired_pos"][-1], first["desired_vel"][-1]
        np.testing.assert_array_equal(obs[28:35], init_pos)
        np.testing.assert_array_equal(obs[35:42], init_vel)
    else:
        init_pos, init_vel = obs[0:7], obs[7:14]
        np.testing.assert_array_equal(init_pos, first["actual_pos"][-1])
    assert not np.allclose(first["desired_pos"][-1], first["actual_pos"][-1], atol=1e-3)  # the choice matters
    times = np.arange(26, 51) * env.dt
    expected_pos, expected_vel = env.primitive.trajectory(p2, times, 25 * env.dt, init_pos, init_vel)
    np.testing.assert_allclose(second["desired_pos"], expected_pos, atol=1e-9)
    np.testing.assert_allclose(second["desired_vel"], expected_vel, atol=1e-9)


def test_replanning_agent_sees_the_switched_goal_at_its_next_plan():
    env = E.make("mp3rl/BoxPushingGoalSwitch-v0", mp="prodmp", replan_every=25)
    obs, _ = env.reset(seed=1)
    first_goal = obs[21:28].copy()
    obs, _, _, _, info = env.step(np.zeros(env.action_space.shape))
    assert info["segment_length"] == 25 and obs[-1] == 0.25
    assert not np.allclose(obs[21:28], first_goal)  # switched after step 20, visible at the replan at step 25
    np.testing.assert_array_equal(obs[21:28], env.unwrapped._get_obs()[21:28])


@pytest.mark.full
@pytest.mark.parametrize("direction", [(0.2, 0.0), (0.15, -0.15)])
def test_scripted_push_in_other_directions_full(direction):
    """The amplified-IK push of the default test along the diagonal too: the box follows the rod."""
    push = np.array([direction[0], direction[1], 0.0])
    moved, rod_dist = _amplified_ik_push(push)
    assert moved @ push / np.linalg.norm(push) > 0.15
    assert max(rod_dist) < 0.1
