"""The contract every paper task keeps, one test per check, parametrised over ``mp3rl.envs.list_tasks("paper")``:
the MJCF loads with the stated physics timestep and sizes, the env's frame skip, dt, episode length T and MP DoF;
gymnasium's env checker; the same seed gives the same episode (step-based, black-box and replanning variants) and
another seed another context; gymnasium's render check where OpenGL exists.

The expected values stand in ``TASK_FACTS`` (one row per task id, written out, not read from the envs): the timing
facts the task modules state (``dt = physics timestep x frame skip``, from the authors' fancy_gym MJCF and wrappers),
T of the paper's appendix D, and the MJCF sizes of each robot (joints + the free or slide joints of its objects).
Task-specific checks (reward terms, DH tables, scripted motions, MP settings) stay in tests/envs/test_<task>.py.
"""

from __future__ import annotations

from typing import NamedTuple

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from render_check import check_env_with_rendering

import mp3rl.envs as E
from mp3rl.envs.tasks.mujoco_base import asset_path


class Facts(NamedTuple):
    asset: str  # MJCF file in envs/tasks/assets/
    timestep: float  # s, MuJoCo's physics step (the MJCF's <option timestep>)
    frame_skip: int  # physics steps per env step
    dt: float  # s per env step
    episode_steps: int  # T
    mp_num_dof: int  # joints an MP drives
    nq: int  # MJCF generalised coordinates
    nu: int  # MJCF actuators (the step-based action dimension)
    black_box_mp: str = "prodmp"  # the MP of the black-box variant checked here (Beer Pong's is ProMP, paper table 5)


REACHER = Facts("reacher5d.xml", 0.01, 2, 0.02, 200, 5, 7, 5)  # 5 hinges + 2 goal slides
BOX_PUSHING = Facts("box_pushing.xml", 0.002, 10, 0.02, 100, 7, 14, 7)  # Panda 7 + the box's free joint 7
HOPPER = Facts("hopper_jump.xml", 0.002, 4, 0.008, 250, 3, 6, 3)  # root x, z, angle + 3 hinges
BEER_PONG = Facts("beer_pong.xml", 0.005, 2, 0.01, 300, 7, 14, 7, "promp")  # WAM 7 + the ball's free joint 7
TABLE_TENNIS = Facts("table_tennis.xml", 0.002, 4, 0.008, 350, 7, 10, 7)  # WAM 7 + the ball's 3 slides

TASK_FACTS = {
    "mp3rl/Reacher5d-v0": REACHER,
    "mp3rl/Reacher5dSparse-v0": REACHER,
    "mp3rl/BoxPushingDense-v0": BOX_PUSHING,
    "mp3rl/BoxPushingTemporalSparse-v0": BOX_PUSHING,
    "mp3rl/BoxPushingGoalSwitch-v0": BOX_PUSHING,
    "mp3rl/BoxPushingGoalSwitchSparse-v0": BOX_PUSHING,
    "mp3rl/HopperJump-v0": HOPPER,
    "mp3rl/HopperJumpStepReward-v0": HOPPER,
    "mp3rl/BeerPong-v0": BEER_PONG,
    "mp3rl/TableTennis-v0": TABLE_TENNIS,
    "mp3rl/TableTennisGoalSwitch-v0": TABLE_TENNIS,
    "mp3rl/TableTennisWind-v0": TABLE_TENNIS,
}
PAPER = E.list_tasks("paper")


def test_every_paper_task_has_its_facts():
    assert sorted(TASK_FACTS) == PAPER


@pytest.mark.parametrize("env_id", PAPER)
def test_mjcf_timing_and_spec_facts(env_id):
    facts = TASK_FACTS[env_id]
    model = mujoco.MjModel.from_xml_path(str(asset_path(facts.asset)))
    assert (model.nq, model.nu) == (facts.nq, facts.nu)
    assert model.opt.timestep == pytest.approx(facts.timestep)
    env = gym.make(env_id).unwrapped
    assert env.frame_skip == facts.frame_skip and env.model.opt.timestep == pytest.approx(facts.timestep)
    assert env.dt == pytest.approx(facts.dt) == facts.timestep * facts.frame_skip
    assert env.mp_num_dof == facts.mp_num_dof and env.action_space.shape == (facts.nu,)
    assert E.task_spec(env_id).max_episode_steps == facts.episode_steps


@pytest.mark.parametrize("env_id", PAPER)
def test_gymnasium_env_checker(env_id):
    # Rendering needs an OpenGL context, absent on headless CI: the render check has its own test below.
    check_env(gym.make(env_id).unwrapped, skip_render_check=True)


def _variants(env_id: str) -> list[tuple[str | None, int | None]]:
    """(mp, replan_every): step-based, black-box (the task's ``black_box_mp``), and ProDMP replanning with the task's
    k where it has one."""
    segment = (E.task_spec(env_id).mp_defaults or {}).get("replan", {}).get("segment", {})
    k = segment.get("replan_every")
    return [(None, None), (TASK_FACTS[env_id].black_box_mp, None)] + ([("prodmp", int(k))] if k else [])


CASES = [(env_id, mp, k) for env_id in PAPER for mp, k in _variants(env_id)]


@pytest.mark.parametrize(("env_id", "mp", "replan_every"), CASES)
def test_same_seed_same_episode_other_seed_other_context(env_id, mp, replan_every):
    """A whole episode (up to T env steps) with seeded random actions, twice with one seed: observations and rewards
    bit-identical; another seed draws another context (step-based: the context entries of the first observation;
    MP variants: their first observation)."""

    def episode(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        env = gym.make(env_id) if mp is None else E.make(env_id, mp=mp, replan_every=replan_every)
        obs, _ = env.reset(seed=seed)
        space = env.action_space
        low = np.where(np.isfinite(space.low), space.low, -0.3)
        high = np.where(np.isfinite(space.high), space.high, 0.3)
        rng = np.random.default_rng(1)
        first, observations, rewards = obs, [obs], []
        for _ in range(TASK_FACTS[env_id].episode_steps):
            obs, reward, terminated, truncated, _ = env.step(rng.uniform(low, high).astype(space.dtype))
            observations.append(obs)
            rewards.append(reward)
            if terminated or truncated:
                break
        env.close()
        return first, np.array(observations), np.array(rewards)

    first, obs, rewards = episode(7)
    _, obs_again, rewards_again = episode(7)
    other, _, _ = episode(8)
    np.testing.assert_array_equal(obs, obs_again)
    np.testing.assert_array_equal(rewards, rewards_again)
    if mp is None:
        mask = gym.make(env_id).unwrapped.context_mask
        first, other = first[mask], other[mask]
    assert not np.array_equal(first, other)


def test_check_env_with_rendering_where_opengl_exists():
    """The render check of ``check_env`` in a child process with MuJoCo's EGL backend (absent on some CI hosts)."""
    check_env_with_rendering(PAPER)
