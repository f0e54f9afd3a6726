"""Each method improves well beyond its initial return on a small problem, within a CI-sized budget.

Fixed seeds; every evaluation is 10 deterministic episodes on the same contexts (``loop.train``, which drives the
production rollout worker: clipped actions, the platform's seeding). Reference
numbers for the PointReach tasks (group "test", dense reward, return = -sum_t ||p_t - g|| over 50 steps): the
untrained policies (MP weights ~ 0: the point stays at the origin) score about -27.8 with a final distance of
0.56 m; MP parameters with the goal set to the context goal (what a perfect black-box policy can do) score -10.1 and
end 0.001 m from the goal. Pendulum-v1: a random policy scores about -1200, swinging up and balancing > -200.

Thresholds are set well clear of the untrained score and below what the runs reach, and stated next to each
assert with why they mean learning. Longer runs that reach near-optimal performance are under ``@pytest.mark.full``.
"""

import numpy as np
import pytest

from mp3rl.algorithms.loop import train
from mp3rl.algorithms.registry import env_kwargs, make_algorithm, resolve_config
from mp3rl.algorithms.sampling import make_env

UNTRAINED_POINT_REACH = -27.8


def run(algorithm, task, env_steps, overrides=None, num_envs=8, seed=0, eval_every=1000):
    config = resolve_config(algorithm, task if task.startswith("mp3rl/") else "mp3rl/PointReach-v0", overrides or {})
    kwargs = env_kwargs(algorithm, config) if task.startswith("mp3rl/") else {}  # Pendulum: plain gymnasium
    env = make_env(task, kwargs)
    algo = make_algorithm(algorithm, env.observation_space, env.action_space, config, seed=seed)
    log = train(algo, task, env_kwargs=kwargs, env_steps=env_steps, num_envs=num_envs, seed=seed, eval_every=eval_every)
    print(
        f"{algorithm} on {task}: eval returns {np.round(log.eval_return, 2).tolist()}, "
        f"final distances {[m.get('final_distance') for m in log.eval_metrics]}, {log.wall_s:.1f} s"
    )
    return log


def final_distance(log):
    return log.eval_metrics[-1]["final_distance"]


# ---- step-based methods on Pendulum-v1 -------------------------------------------------------------------------
def test_ppo_learns_pendulum():
    log = run("ppo", "Pendulum-v1", 60_000, num_envs=4)
    assert log.eval_return[0] < -900
    assert log.eval_return[-1] > -400  # swings up and mostly balances; a random policy gets about -1200


def test_trpl_learns_pendulum():
    log = run("trpl", "Pendulum-v1", 60_000, num_envs=4)
    assert log.eval_return[0] < -900
    assert log.eval_return[-1] > -400


def test_sac_learns_pendulum():
    log = run("sac", "Pendulum-v1", 4_000, num_envs=1)
    assert log.eval_return[0] < -900
    assert log.eval_return[-1] > -400


# ---- black-box methods on the contextual reaching task -------------------------------------------------------
def test_mp3_bb_learns_point_reach():
    log = run("mp3-bb", "mp3rl/PointReach-v0", 64_000)  # 20 iterations of 64 episodes
    assert log.eval_return[0] == pytest.approx(UNTRAINED_POINT_REACH, abs=0.5)
    assert log.eval_return[-1] > -20.0  # more than 40 % of the way from doing nothing (-27.8) to the goal (-10.1)
    assert final_distance(log) < 0.35  # untrained 0.56 m: the policy maps the context (goal) to the MP's goal


def test_mp3_bb_ppo_learns_point_reach():
    log = run("mp3-bb-ppo", "mp3rl/PointReach-v0", 64_000)
    assert log.eval_return[-1] > -20.0
    assert final_distance(log) < 0.35


def test_cmore_learns_point_reach():
    log = run("cmore", "mp3rl/PointReach-v0", 60_000)  # 20 iterations of 60 episodes
    assert log.eval_return[-1] > -13.0  # within 3 of the goal-reaching reference (-10.1)
    assert final_distance(log) < 0.1


def test_es_learns_point_reach():
    log = run("es", "mp3rl/PointReach-v0", 64_000)  # 20 iterations of 32 antithetic pairs
    assert log.eval_return[-1] > -23.0  # about 30 % of the way from doing nothing to the goal


# ---- replanning ------------------------------------------------------------------------------------------------
def test_mp3_replanning_beats_black_box_when_the_goal_switches():
    """PointReachGoalSwitch: the goal jumps to a new random goal after 20 of 50 steps. A black-box policy sees only
    the first goal and cannot end near the second (untrained and trained it ends about 0.66 m away); MP3 replans
    every 10 steps from the current observation, which shows the new goal."""
    task = "mp3rl/PointReachGoalSwitch-v0"
    mp3 = run("mp3", task, 40_000)
    bb = run("mp3-bb", task, 40_000)
    assert final_distance(mp3) < 0.55
    assert final_distance(mp3) < final_distance(bb) - 0.1


def test_ndp_learns_point_reach():
    log = run("ndp", "mp3rl/PointReach-v0", 40_000)
    assert log.eval_return[-1] > -24.0


def test_mp3_learns_point_reach_dense():
    log = run("mp3", "mp3rl/PointReach-v0", 64_000)  # 40 iterations of 160 segments of 10 steps
    assert log.eval_return[-1] > -21.0  # about 40 % of the way from doing nothing to the goal-reaching reference
    assert final_distance(log) < 0.25


def test_mp3_ppo_learns_point_reach_dense():
    log = run("mp3-ppo", "mp3rl/PointReach-v0", 64_000)
    assert log.eval_return[-1] > -21.0
    assert final_distance(log) < 0.3


# ---- longer runs -------------------------------------------------------------------------------------------------
@pytest.mark.full
def test_mp3_replanning_beats_black_box_longer_run():
    """As above with 4x the budget (160k env steps each): MP3 ends within 0.4 m of the switched goal (measured
    0.29 m), black-box stays about as far as it started (measured 0.67 m)."""
    task = "mp3rl/PointReachGoalSwitch-v0"
    mp3 = run("mp3", task, 160_000)
    bb = run("mp3-bb", task, 160_000)
    assert final_distance(mp3) < 0.4
    assert final_distance(mp3) < final_distance(bb) - 0.2
