"""Table Tennis (paper D.5): the WAM MJCF against its DH table, spec facts, reward conditions on constructed
situations, a scripted stroke that hits, r_traj, goal switching statistics, wind, replanning (the checks every
paper task shares: tests/envs/test_task_contract.py)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import mp3rl.envs as E
from mp3rl.envs.tasks import table_tennis as TT
from mp3rl.envs.tasks.mujoco_base import contacts_of

IDS = ["mp3rl/TableTennis-v0", "mp3rl/TableTennisGoalSwitch-v0", "mp3rl/TableTennisWind-v0"]
# Published standard DH parameters of the 7-DoF Barrett WAM: T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i).
DH_A = [0.0, 0.0, 0.045, -0.045, 0.0, 0.0, 0.0]
DH_D = [0.0, 0.0, 0.55, 0.0, 0.3, 0.0, 0.06]
DH_ALPHA = [-np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, 0.0]
# The authors' table-tennis WAM (fancy_gym include_barrett_wam_7dof_right.xml): forearm 0.5 kg, wrist 1.05 kg.
WAM_LINK_MASSES = [5.0, 3.87494, 2.20228, 0.500168, 1.05376, 0.517974, 0.0828613]
GRAVITY = 9.81


def make_env(**kwargs) -> TT.TableTennisEnv:
    return E.make("mp3rl/TableTennis-v0", **kwargs).unwrapped


def transform(rot: np.ndarray, pos: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, pos
    return t


def dh_transform(q: float, d: float, a: float, alpha: float) -> np.ndarray:
    cq, sq, ca, sa = np.cos(q), np.sin(q), np.cos(alpha), np.sin(alpha)
    return np.array([[cq, -sq * ca, sq * sa, a * cq], [sq, cq * ca, -cq * sa, a * sq], [0, sa, ca, d], [0, 0, 0, 1.0]])


def test_wam_mjcf_matches_the_dh_table_and_link_masses():
    env = make_env()
    env.reset(seed=0)
    m, d = env.model, env.data
    mount = transform(d.body("wam_mount").xmat.reshape(3, 3), d.body("wam_mount").xpos)
    shoulder = mount @ transform(np.eye(3), [0, 0, 0.346])
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(env.joint_low, env.joint_high)
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        frame = shoulder
        for i in range(7):
            frame = frame @ dh_transform(q[i], DH_D[i], DH_A[i], DH_ALPHA[i])
            if i < 6:  # body link i+2 sits at the origin of DH frame i+1
                np.testing.assert_allclose(d.body(f"wam/link{i + 2}").xpos, frame[:3, 3], atol=1e-9)
        np.testing.assert_allclose(d.site("wam/flange").xpos, frame[:3, 3], atol=1e-9)
        np.testing.assert_allclose(d.site("wam/flange").xmat.reshape(3, 3), frame[:3, :3], atol=1e-9)
    masses = [m.body(f"wam/link{i}").mass[0] for i in range(1, 8)]
    np.testing.assert_allclose(masses, WAM_LINK_MASSES)
    np.testing.assert_array_equal(m.dof_armature[:7], 0.0)  # the authors' model has no armature
    # Joint ranges of the authors' table_tennis_utils.py (jnt_pos_low / jnt_pos_high).
    np.testing.assert_allclose(env.joint_low, [-2.6, -2.0, -2.8, -0.9, -4.8, -1.6, -2.2])
    np.testing.assert_allclose(env.joint_high, [2.6, 2.0, 2.8, 3.1, 1.3, 1.6, 2.2])
    # Their paddle (density 1000): blade 0.075 m x 10 mm, back layer 0.0749 m x 5 mm, 0.01 x 0.02 x 0.1 m handle.
    expected_racket = 1000.0 * (np.pi * 0.075**2 * 0.01 + np.pi * 0.0749**2 * 0.005 + 0.01 * 0.02 * 0.1)
    assert m.body("tool/tool").mass[0] == pytest.approx(expected_racket, rel=1e-9)


def test_spec_facts():
    env = make_env()
    np.testing.assert_allclose(env.model.actuator_gear[:, 0], [150, 125, 40, 60, 5, 5, 2])
    # Table: 2.74 x 1.525 m with the surface at the authors' 0.77 m (ITTF: 0.76), net 0.1525 m above it.
    table = env.model.geom("table")
    assert table.size[0] * 2 == pytest.approx(2.74) and table.size[1] * 2 == pytest.approx(1.525)
    assert env.model.geom_pos[table.id][2] + table.size[2] == pytest.approx(0.77) == TT.TABLE_HEIGHT
    net = env.model.geom("net")
    assert env.model.geom_pos[net.id][2] + net.size[2] == pytest.approx(0.77 + 0.1525)
    bb = E.make("mp3rl/TableTennis-v0", mp="prodmp")
    assert bb.action_space.shape == (2 + 7 * 3,)  # tau, delay, 3 weights per joint (goal disabled)
    np.testing.assert_allclose(bb.action_space.low[:2], [0.8, 0.05])
    np.testing.assert_allclose(bb.action_space.high[:2], [1.5, 0.15])
    np.testing.assert_allclose(bb.controller_config.p_gains, 0.5 * np.array([1, 4, 2, 4, 1, 4, 1]))
    np.testing.assert_allclose(bb.controller_config.d_gains, 0.5 * np.array([0.1, 0.4, 0.2, 0.4, 0.1, 0.4, 0.1]))
    assert bb.controller.bias is None  # no gravity compensation (D.5)
    promp = E.make("mp3rl/TableTennis-v0", mp="promp")
    assert promp.action_space.shape == (23,)  # tau, delay, 3 basis (+1 zero-start, +1 zero-goal basis: not learned)
    # 4.4: the table's zero basis at the start plus fancy_gym's zero-goal one; weights scale 0.7 (not fancy_gym's
    # ProMP 1, which belongs with its fixed 2.8 s duration; see the full CEM test and docs/deviations.md).
    assert (promp.primitive.rbf.num_basis_zero_start, promp.primitive.rbf.num_basis_zero_goal) == (1, 1)
    assert np.all(promp.primitive.weights_scale == 0.7) and np.all(bb.primitive.weights_scale == 0.7)
    # 4.3: table 6's 3 basis functions (+ goal) and k = 50; the authors' replanning wrapper's per-plan tau / delay
    # and at most 3 plans.
    replan = E.make("mp3rl/TableTennis-v0", mp="prodmp", replan_every=50)
    assert replan.replan_every == 50 and replan.action_space.shape == (2 + 7 * 4,)  # tau, delay, 3 weights + goal
    np.testing.assert_allclose(replan.action_space.low[:2], [0.8, 0.05])
    np.testing.assert_allclose(replan.action_space.high[:2], [1.5, 0.15])
    assert replan.segment_config.max_plans == 3 and replan.primitive.alpha == 25.0


@pytest.mark.parametrize("env_id", IDS)
def test_spaces_of_the_mp_variants(env_id):
    # gymnasium's check_env (tests/envs/test_task_contract.py) cannot take the MP variants: it re-creates wrappers
    # from the spec, which needs RecordConstructorArgs (SegmentWrapper lacks it), and a black-box step always ends
    # the episode: their spaces are checked here.
    for replan_every in (None, 50):
        env = E.make(env_id, mp="prodmp", replan_every=replan_every)
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        obs, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        assert env.observation_space.contains(obs) and np.isfinite(reward)
        assert isinstance(info["success"], bool) and isinstance(terminated, bool) and isinstance(truncated, bool)


@pytest.mark.parametrize("env_id,obs_dim", [(IDS[0], 19), (IDS[1], 19), (IDS[2], 22)])
def test_observation_layout_and_black_box_context(env_id, obs_dim):
    env = E.make(env_id).unwrapped
    obs, _ = env.reset(seed=11)
    assert obs.shape == (obs_dim,)
    np.testing.assert_array_equal(obs[:7], TT.INIT_QPOS)
    np.testing.assert_array_equal(obs[7:14], 0.0)
    ball = env.ball_position()
    np.testing.assert_array_equal(obs[14:17], ball)
    assert ball[2] == TT.BALL_INIT_Z
    assert TT.BALL_X_RANGE[0] <= ball[0] <= TT.BALL_X_RANGE[1] and TT.BALL_Y_RANGE[0] <= ball[1] <= TT.BALL_Y_RANGE[1]
    if obs_dim == 22:
        np.testing.assert_array_equal(obs[17:20], TT.BALL_INIT_VEL)
    np.testing.assert_array_equal(obs[-2:], env.goal)
    bb = E.make(env_id, mp="prodmp")
    context, _ = bb.reset(seed=11)
    np.testing.assert_array_equal(context, np.concatenate([ball[:2], env.goal]))


def test_every_initial_ball_of_the_context_range_is_valid():
    for x in TT.BALL_X_RANGE:
        for y in TT.BALL_Y_RANGE:
            assert TT.incoming_ball_is_valid(np.array([x, y, TT.BALL_INIT_Z]), TT.BALL_INIT_VEL)
    assert not TT.incoming_ball_is_valid(np.array([0.1, 0.0, 1.85]), TT.BALL_INIT_VEL)  # starts on the robot's half
    assert not TT.incoming_ball_is_valid(np.array([-1.0, 0.0, 0.8]), np.array([2.5, 0, 0]))  # into the net
    assert not TT.incoming_ball_is_valid(np.array([-0.5, 0.0, 1.85]), np.array([6.0, 0, 0.5]))  # too long


def first_table_bounce(env: TT.TableTennisEnv) -> tuple[np.ndarray, np.ndarray]:
    """Ball velocity [3] (m/s) in the physics step before its first table contact and after that contact ends."""
    m, d = env.model, env.data
    velocity = lambda: d.qvel[env._ball_qvel].copy()  # noqa: E731
    touching = lambda: any(o == env._table_geom for o, _ in contacts_of(d, env._ball_geom))  # noqa: E731
    for _ in range(2000):
        before = velocity()
        mujoco.mj_step(m, d)
        if touching():
            break
    else:
        raise AssertionError("the ball never touched the table")
    for _ in range(100):
        mujoco.mj_step(m, d)
        if not touching():
            return before, velocity()
    raise AssertionError("the ball stayed on the table")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ball_bounce_on_the_table_keeps_85_percent_of_its_horizontal_speed(seed):
    """4.5: the authors' ball (radius 0.025 m, condim 4, friction 0.1, solref (0.1, 0.03)) on their table.

    The episode's own incoming ball (drawn context, z 1.85 m, v (2.5, 0, 0.5) m/s) is simulated to its first bounce on
    the robot's half. The reference figures come from a standalone transcription of the authors' MJCF
    (include_target_ball.xml + include_table.xml, Euler, 2 ms): horizontal speed kept 0.852 and vertical speed 0.937
    for this shot, 0.851-0.860 / 0.937-0.943 over incoming vertical speeds of 2.8-4.7 m/s. The tolerance 0.015 covers
    that speed dependence and rules out the old frictionless ball (1.0 / 0.87) and a rolling solid ball (5/7 = 0.71).
    """
    env = make_env()
    env.reset(seed=seed)
    assert env.model.geom("ball").size[0] == 0.025 and env.ball_mass == 0.1
    assert (env.model.geom("ball").condim, env.model.geom("ball").friction[0]) == (4, 0.1)
    assert env.model.nq == 7 + 3  # the ball's three slide joints: it cannot spin
    v_in, v_out = first_table_bounce(env)
    assert 0.0 < env.ball_position()[0] < TT.TABLE_HALF_LENGTH  # the robot's half
    assert v_out[0] / v_in[0] == pytest.approx(0.852, abs=0.015)
    assert -v_out[2] / v_in[2] == pytest.approx(0.937, abs=0.015)
    assert v_out[1] == pytest.approx(0.0, abs=1e-9)


# -- a scripted stroke ----------------------------------------------------------------------------------------------
def racket_ik(env: TT.TableTennisEnv, target: np.ndarray, normal: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Damped least squares: joint angles putting the racket centre at target [3] with the blade normal ``normal``."""
    m = env.model
    d = mujoco.MjData(m)
    site = m.site("tool/center").id
    q = q0.copy()
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(300):
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        err = np.concatenate([target - d.site_xpos[site], np.cross(d.site_xmat[site].reshape(3, 3)[:, 0], normal)])
        if np.linalg.norm(err) < 1e-8:
            break
        mujoco.mj_jacSite(m, d, jp, jr, site)
        jac = np.vstack([jp[:, :7], jr[:, :7]])
        q = np.clip(q + jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err), env.joint_low, env.joint_high)
    return q


def hold_action(env: TT.TableTennisEnv, q_hold: np.ndarray) -> np.ndarray:
    """The test's own holding controller: gravity compensation plus a stiff PD on the motor command."""
    d = env.data
    return np.clip(
        d.qfrc_bias[:7] / env.model.actuator_gear[:, 0] + 5.0 * (q_hold - d.qpos[:7]) - 0.5 * d.qvel[:7], -1.0, 1.0
    )


BALL_START, BALL_VEL = np.array([0.6, 0.0, 1.0]), np.array([2.5, 0.0, 3.0])  # just after a bounce on the robot's half


def stroke(env: TT.TableTennisEnv, seed: int = 1, goal=(-0.6, 0.3)):
    """Racket held on the ball's parabola, blade facing the opponent; returns the step index of the hit."""
    t_meet = 0.36  # s: x = 0.6 + 2.5 t = 1.5 m
    target = BALL_START + BALL_VEL * t_meet + np.array([0.0, 0.0, -0.5 * GRAVITY * t_meet**2])
    q = racket_ik(env, target, np.array([-1.0, 0.0, 0.0]), TT.INIT_QPOS)
    env.reset(seed=seed)
    env.set_goal(np.array(goal))
    qpos = env.data.qpos.copy()
    qpos[:7] = q
    env.set_state(qpos, np.zeros(env.model.nv))
    assert np.linalg.norm(env.racket_position() - target) < 1e-6
    env.set_ball_state(BALL_START, BALL_VEL)
    for step in range(80):
        _, reward, terminated, truncated, info = env.step(hold_action(env, q))
        assert reward == 0.0 and not terminated
        if info["hit"]:
            return step, q
    raise AssertionError("no hit")


def test_scripted_stroke_hits_when_the_ball_reaches_the_blade():
    env = make_env()
    hit_step, q = stroke(env)
    # The ball centre meets the blade face (blade half thickness 5 mm, ball radius 25 mm) at x = 1.47 m.
    t_contact = (1.5 - 0.005 - 0.025 - BALL_START[0]) / BALL_VEL[0]
    assert hit_step == int(t_contact / env.dt)
    for _ in range(5):
        env.step(hold_action(env, q))
    assert env.data.qvel[env._ball_qvel][0] < -0.5  # returned towards the opponent


@pytest.mark.parametrize(
    "place,expected_base,success",
    [
        ("goal", 7.0, True),  # cond. 5: on the opponent's half at the goal
        ("own_half", 6.0, False),  # cond. 4: on the table, the robot's half
        ("floor", 3.0, False),  # cond. 3: hit, then the floor
    ],
)
def test_reward_conditions_after_a_hit(place, expected_base, success):
    env = make_env()
    goal = np.array([-0.6, 0.3])
    _, q = stroke(env, goal=goal)
    drop_xy = {"goal": goal, "own_half": np.array([0.8, -0.2]), "floor": np.array([0.0, 1.2])}[place]
    env.set_ball_state(np.array([*drop_xy, 0.9]), np.array([0.0, 0.0, -1.0]))
    for _ in range(50):
        _, reward, terminated, truncated, info = env.step(hold_action(env, q))
        if terminated:
            break
    assert terminated and not truncated
    metrics = info["episode_metrics"]
    d_rb, d_lg = metrics["min_racket_ball_distance"], metrics["landing_distance"]
    assert d_rb <= 0.025 + 0.005 + 0.005  # the ball touched the blade: radius + half thickness + penetration
    assert d_lg == pytest.approx(np.linalg.norm(drop_xy - goal), abs=1e-6)  # a vertical drop lands below itself
    landing_weight = 1.0 if place == "floor" else 4.0
    assert reward == pytest.approx(expected_base - 2 * np.tanh(d_rb**2) - landing_weight * np.tanh(d_lg**2), rel=1e-12)
    assert info["success"] is success and metrics["hit"] == 1.0
    assert metrics["returned"] == float(place == "goal")


def test_ball_on_the_floor_without_a_hit_ends_the_episode_with_the_condition_2_reward():
    """D.5: the episode ends at the floor contact; every reward before it is 0 (cond. 1), the last one is cond. 2.

    The issue asked for "reward 0" here; D.5 (and the authors' code) give 0.2 - 0.2 tanh(d_rb^2) at the end of an
    episode without a hit, which is what is asserted (the test tracks d_rb itself, once per env step).
    """
    env = make_env()
    env.reset(seed=2)
    env.set_ball_state(np.array([0.0, 1.2, 0.3]), np.zeros(3))  # beside the table
    rewards, distances = [], [np.linalg.norm(env.racket_position() - env.ball_position())]
    for _ in range(40):
        _, reward, terminated, truncated, info = env.step(np.zeros(7))
        rewards.append(reward)
        if terminated:
            break
        env_racket = env.data.site_xpos[env._racket_site]
        distances.append(np.linalg.norm(env_racket - env.ball_position()))
    assert terminated and not info["hit"] and len(rewards) < 40
    assert all(r == 0.0 for r in rewards[:-1])
    d_rb = info["episode_metrics"]["min_racket_ball_distance"]
    assert d_rb <= min(distances) + 1e-9 and d_rb == pytest.approx(min(distances), abs=0.05)
    assert rewards[-1] == pytest.approx(0.2 - 0.2 * np.tanh(d_rb**2), rel=1e-12)
    assert not info["success"]


def test_r_traj_hand_computed_and_invalid_trajectory_not_simulated():
    env = make_env()
    traj = np.tile(TT.INIT_QPOS, (10, 1))
    assert env.check_trajectory(traj, np.zeros_like(traj)) == (True, 0.0)
    traj[2:5, 3] = 3.1 + 0.1  # joint 4 beyond its upper limit by 0.1 rad at three times
    traj[7, 0] = -2.6 - 0.2  # joint 1 beyond its lower limit by 0.2 rad once
    valid, penalty = env.check_trajectory(traj, np.zeros_like(traj))
    assert not valid and penalty == pytest.approx(-(3 * 0.1 + 0.2))

    bb = E.make("mp3rl/TableTennis-v0", mp="prodmp", segment={"return_trajectories": True})
    bb.reset(seed=0)
    params = np.full(bb.action_space.shape, 50.0)  # huge weights: far outside the joint limits
    params[:2] = [1.0, 0.1]
    before = bb.unwrapped.data.qpos.copy()
    _, reward, terminated, truncated, info = bb.step(params)
    assert terminated and info["segment_length"] == 0 and info["trigger"] == "invalid_trajectory"
    assert reward == pytest.approx(env.check_trajectory(info["desired_pos"], info["desired_vel"])[1]) and reward < 0
    np.testing.assert_array_equal(bb.unwrapped.data.qpos, before)  # not simulated


def test_goal_switch_probability_over_many_seeds():
    """The switch draw: 400 seeds, p = 0.5; |p_hat - 0.5| <= 0.1 is a 4-sigma bound (sigma = 0.025)."""
    env = E.make("mp3rl/TableTennisGoalSwitch-v0").unwrapped
    switched = 0
    for seed in range(400):
        env.reset(seed=seed)
        assert TT.SWITCH_INITIAL_GOAL_Y_RANGE[0] <= env.goal[1] <= TT.SWITCH_INITIAL_GOAL_Y_RANGE[1]
        assert TT.GOAL_X_RANGE[0] <= env.goal[0] <= TT.GOAL_X_RANGE[1]
        new = env.pending_goal_switch
        if new is not None:
            switched += 1
            assert TT.SWITCH_NEW_GOAL_Y_RANGE[0] <= new[1] <= TT.SWITCH_NEW_GOAL_Y_RANGE[1]
            assert TT.GOAL_X_RANGE[0] <= new[0] <= TT.GOAL_X_RANGE[1]
    assert abs(switched / 400 - 0.5) <= 0.1


def test_goal_switch_happens_at_step_99_only_and_shows_in_the_observation():
    env = E.make("mp3rl/TableTennisGoalSwitch-v0").unwrapped
    seen = {True: 0, False: 0}
    for seed in range(12):
        obs, _ = env.reset(seed=seed)
        initial, pending = obs[-2:].copy(), env.pending_goal_switch
        goals, flags = [], []
        for _ in range(120):
            obs, _, terminated, _, info = env.step(hold_action(env, TT.INIT_QPOS))
            goals.append(obs[-2:].copy())
            flags.append(info["goal_switched"])
            assert not terminated
        goals = np.array(goals)
        seen[pending is not None] += 1
        np.testing.assert_array_equal(goals[:99], np.tile(initial, (99, 1)))  # after steps 1..99: the initial goal
        if pending is None:
            np.testing.assert_array_equal(goals[99:], np.tile(initial, (21, 1)))
            assert not any(flags)
        else:
            np.testing.assert_array_equal(goals[99:], np.tile(pending, (21, 1)))  # from the 100th step on
            assert flags.index(True) == 99 and sum(flags) == 1
    assert seen[True] > 0 and seen[False] > 0
    plain = make_env()
    plain.reset(seed=0)
    assert plain.pending_goal_switch is None


def test_wind_is_constant_within_and_varies_across_episodes_and_pushes_the_ball():
    env = E.make("mp3rl/TableTennisWind-v0").unwrapped
    forces = []
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        f = env.wind_force
        assert TT.WIND_FORCE_RANGE[0] <= f <= TT.WIND_FORCE_RANGE[1]
        forces.append(f)
        vy0 = obs[18]
        for n in range(1, 40):  # free flight before the bounce (about 62 steps)
            obs, _, _, _, _ = env.step(np.zeros(7))
            np.testing.assert_array_equal(env.data.xfrc_applied[env._ball_body], [0, f, 0, 0, 0, 0])
            # Lateral acceleration f / m (frictionless, no drag): v_y = f t / m.
            assert obs[18] - vy0 == pytest.approx(f / env.ball_mass * n * env.dt, rel=1e-9, abs=1e-12)
    assert len(set(forces)) == len(forces) and np.std(forces) > 0.02
    no_wind = make_env()
    no_wind.reset(seed=0)
    assert no_wind.wind_force == 0.0 and not no_wind.data.xfrc_applied.any()


@pytest.mark.parametrize("env_id", IDS)
def test_replanning_ids_really_replan(env_id):
    """fancy_gym's "TableTennis...Replan" ids never replan; here every 50 steps a new plan starts from the state."""
    env = E.make(env_id, mp="prodmp", replan_every=50)
    obs, _ = env.reset(seed=0)
    starts, lengths, times = [], [], [obs[-1]]
    while True:
        obs, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        starts.append(info["segment_start"])
        lengths.append(info["segment_length"])
        times.append(obs[-1])
        if terminated or truncated:
            break
    assert len(starts) >= 3  # an episode lasts at least until the ball falls (> 150 steps)
    assert starts == [50 * i for i in range(len(starts))] and all(n == 50 for n in lengths[:-1])
    np.testing.assert_allclose(times[:-1], [s / 350 for s in starts])  # observation time t / T at each plan


def test_replanning_learns_tau_and_delay_per_plan_and_stops_at_3_plans():
    """Each plan: its own (tau, delay) from its parameters, the trajectory from the measured state at t_b = 50 dt
    (checked against primitive.trajectory); the third plan runs to the episode end (350 steps here: the ball is
    parked above the floor so that no contact ends the episode)."""
    env = E.make("mp3rl/TableTennis-v0", mp="prodmp", replan_every=50, segment={"return_trajectories": True})
    rng = np.random.default_rng(3)
    p1 = np.concatenate([[1.2, 0.1], 0.2 * rng.normal(size=28)])
    trajectories = []
    for tau, delay in ((0.8, 0.05), (1.5, 0.15)):
        env.reset(seed=4)
        env.unwrapped.model.opt.gravity[:] = 0.0  # the ball floats: a full-length episode
        env.unwrapped.set_ball_state(np.array([-1.0, 0.0, 1.5]), np.zeros(3))
        env.step(p1)
        pos, vel = (x.copy() for x in env.unwrapped.mp_state())
        p2 = np.concatenate([[tau, delay], p1[2:]])
        _, _, _, _, info = env.step(p2)
        times = np.arange(51, 101) * env.unwrapped.dt
        expected, _ = env.primitive.trajectory(p2, times, 50 * env.unwrapped.dt, pos, vel)
        np.testing.assert_allclose(info["desired_pos"], expected, atol=1e-9)
        trajectories.append(info["desired_pos"])
        lengths = [info["segment_length"]]
        while True:
            _, _, terminated, truncated, info = env.step(p2)
            lengths.append(info["segment_length"])
            if terminated or truncated:
                break
        assert truncated and lengths == [50, 250] and info["episode_metrics"]["plans_per_episode"] == 3.0
    assert np.abs(trajectories[0] - trajectories[1]).max() > 1e-3  # the second plan's tau / delay matter


@pytest.mark.full
def test_black_box_search_returns_the_ball_to_the_goal():
    """The task is solvable with its physics and MP settings: a cross-entropy search over the black-box ProMP
    parameters of one context (25 x 60 episodes, about 45 s of CPU) finds a return within 0.2 m of the goal.

    The same search finds fewer without the zero-goal basis and none with fancy_gym's ProMP weights scale 1 (with
    or without it), which is why the defaults are zero-start + zero-goal basis and weights scale 0.7
    (docs/deviations.md 4.4)."""
    env = E.make("mp3rl/TableTennis-v0", mp="promp")
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    mean, std = np.zeros(low.shape), np.ones(low.shape)
    mean[:2], std[:2] = (low[:2] + high[:2]) / 2, 0.2
    successes = 0
    for _ in range(25):
        params = np.clip(mean + std * rng.normal(size=(60,) + low.shape), low, high)
        returns = []
        for p in params:
            env.reset(seed=5)
            _, reward, _, _, info = env.step(p)
            returns.append(reward)
            successes += info["success"]
        elite = params[np.argsort(returns)[-10:]]
        mean, std = elite.mean(0), elite.std(0) + 0.02
    assert successes > 0
