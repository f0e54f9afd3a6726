"""Each method improves well beyond its initial return on a small problem, within a CI-sized budget.

Fixed seeds; every evaluation is 10 deterministic episodes on the same contexts (``loop.train``, which drives the
production rollout worker: clipped actions, the platform's seeding, evaluation contexts from ``EVAL_STREAM``).
PointReach tasks (group "test", dense reward, return = -sum_t ||p_t - g|| over 50 steps): :func:`references`
measures, on exactly those 10 evaluation contexts, the untrained policy (all MP parameters 0: the point stays at the
origin; seed 0: return -41.5, final distance 0.83 m) and the goal-reaching one (ProDMP weights 0, goal = the context
goal: what a perfect black-box policy can do; seed 0: -15.1, 0.003 m). Thresholds are stated as the fraction of the
way from the untrained to the goal-reaching return (:func:`progress`) and as a fraction of the untrained final
distance; the fractions are those of the earlier absolute thresholds (on other contexts: untrained -27.8 / 0.56 m,
goal-reaching -10.1), set well clear of the untrained score and below what the runs reach. Pendulum-v1: a random
policy scores about -1200, swinging up and balancing > -200. Longer runs are under ``@pytest.mark.full``.
"""

import functools

import numpy as np
import pytest

from mp3rl.algorithms.loop import train
from mp3rl.algorithms.registry import env_kwargs, make_algorithm, resolve_config
from mp3rl.algorithms.sampling import EVAL_STREAM, derived_seed, make_env


@functools.lru_cache
def references(task="mp3rl/PointReach-v0", seed=0, episodes=10):
    """``{"untrained": (return, final distance), "goal": (...)}``: means over the evaluation contexts of
    ``loop.train(seed=seed)`` of the black-box ProDMP with all parameters 0, and with weights 0 and the goal
    parameters (the last of each DoF's N + 1) set to the context goal."""
    env = make_env(task, env_kwargs("mp3-bb", resolve_config("mp3-bb", task, {})))
    out = {}
    for name in ("untrained", "goal"):
        returns, distances = [], []
        for e in range(episodes):
            context, _ = env.reset(seed=derived_seed(seed, EVAL_STREAM, e))  # black-box observation = the goal
            params = np.zeros(env.action_space.shape[0])
            if name == "goal":
                per_dof = params.size // 2
                params[per_dof - 1], params[2 * per_dof - 1] = context
            _, reward, _, _, info = env.step(params)
            returns.append(reward)
            distances.append(info["episode_metrics"]["final_distance"])
        out[name] = (float(np.mean(returns)), float(np.mean(distances)))
    assert out["goal"][1] < 0.01  # the reference does reach the goals
    return out


def progress(log):
    """Fraction of the way from the untrained return (0) to the goal-reaching one (1) of the last evaluation."""
    (untrained, _), (goal, _) = references()["untrained"], references()["goal"]
    return (log.eval_return[-1] - untrained) / (goal - untrained)


def untrained_distance():
    return references()["untrained"][1]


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
# Measured eval curves (seed 0, 4 envs, 2,048 steps per iteration), PPO / TRPL: -1298 / -1298 untrained, -507 / -692
# at 30,720 steps, -273 / -329 at 36,864, -205 / -209 at 61,440 (TRPL dips to -426 at 49,152). The default run stops
# at 36,864 steps with a threshold that says "swings up" with a wide margin; the full run checks balancing.
@pytest.mark.parametrize(
    "algorithm, env_steps, threshold",
    [
        ("ppo", 36_000, -600),
        ("trpl", 36_000, -600),
        pytest.param("ppo", 60_000, -400, marks=pytest.mark.full),
        pytest.param("trpl", 60_000, -400, marks=pytest.mark.full),
    ],
)
def test_step_based_on_policy_methods_learn_pendulum(algorithm, env_steps, threshold):
    log = run(algorithm, "Pendulum-v1", env_steps, num_envs=4)
    assert log.eval_return[0] < -900
    assert log.eval_return[-1] > threshold  # a random policy gets about -1200; > -400 swings up and mostly balances


def test_sac_learns_pendulum():
    log = run("sac", "Pendulum-v1", 4_000, num_envs=1)
    assert log.eval_return[0] < -900
    assert log.eval_return[-1] > -400


# ---- black-box methods on the contextual reaching task -------------------------------------------------------
def test_mp3_bb_learns_point_reach():
    log = run("mp3-bb", "mp3rl/PointReach-v0", 64_000)  # 20 iterations of 64 episodes
    assert log.eval_return[0] == pytest.approx(references()["untrained"][0], abs=0.5)
    assert progress(log) > 0.44  # well on the way from doing nothing to the goal (measured 0.78)
    assert final_distance(log) < 0.625 * untrained_distance()  # the policy maps the context (goal) to the MP's goal


def test_mp3_bb_ppo_learns_point_reach():
    log = run("mp3-bb-ppo", "mp3rl/PointReach-v0", 64_000)
    assert progress(log) > 0.44  # measured 0.84
    assert final_distance(log) < 0.625 * untrained_distance()


def test_cmore_learns_point_reach():
    log = run("cmore", "mp3rl/PointReach-v0", 60_000)  # 20 iterations of 60 episodes
    assert progress(log) > 0.84  # close to the goal-reaching reference (measured 0.99)
    assert final_distance(log) < 0.18 * untrained_distance()  # measured 0.07 m of 0.83 m


def test_es_learns_point_reach():
    log = run("es", "mp3rl/PointReach-v0", 64_000)  # 20 iterations of 32 antithetic pairs
    assert progress(log) > 0.27  # measured 0.58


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
    # 16 minibatches of 128 instead of the test preset's 32 of 64: half the gradient steps through the DMP
    # integration, which dominate NDP's wall time (measured progress 0.47 at 40k steps, seed 0)
    log = run("ndp", "mp3rl/PointReach-v0", 40_000, overrides={"num_minibatches": 16})
    assert progress(log) > 0.21


def test_mp3_learns_point_reach_dense():
    log = run("mp3", "mp3rl/PointReach-v0", 64_000)  # 40 iterations of 160 segments of 10 steps
    assert progress(log) > 0.38  # about 40 % of the way from doing nothing to the goal-reaching reference
    assert final_distance(log) < 0.45 * untrained_distance()


def test_mp3_ppo_learns_point_reach_dense():
    log = run("mp3-ppo", "mp3rl/PointReach-v0", 64_000)
    assert progress(log) > 0.38
    assert final_distance(log) < 0.54 * untrained_distance()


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
