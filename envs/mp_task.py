"""The contract between a task environment and the segment wrapper (paper section 3, Figure 1).

A task env (``env.unwrapped``) that can be driven by a movement primitive exposes the members of
:class:`MPTaskEnv`. The segment wrapper reads the controlled state after every env step, so ``mp_state`` must be
cheap (views of ``MjData`` fields, no copies where avoidable).

Episode-level conventions shared by every task (the platform and analysis rely on them):

* ``info["success"]`` (bool) on every step of a task that has a success rule: the task's success as of that step.
  At the last step of an episode it is the episode's success (Meta-World: sticky, success reached at any step).
* ``info["reward_terms"]``: dict of the reward terms of paper appendix D that make up this step's reward.
* ``info["episode_metrics"]``: optional dict of floats on the last step of an episode (e.g. ``final_distance``,
  ``max_height``); the platform logs them as ``eval/<name>``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class MPTaskEnv(Protocol):
    """Members an env exposes so that :class:`mp3rl.envs.segment_wrapper.SegmentWrapper` can drive it.

    Attributes:
        dt: seconds per env step (physics timestep x frame skip).
        mp_num_dof: number of controlled degrees of freedom (the MP's DoF).
        context_mask: bool array ``[obs_dim]``; True where an observation entry belongs to the task context
            (the black-box observation, paper section 3.4).
    """

    dt: float
    mp_num_dof: int
    context_mask: np.ndarray

    def mp_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Current position and velocity of the controlled DoF, each ``[mp_num_dof]`` (rad, rad/s or m, m/s)."""
        ...


# Optional members (looked up with getattr by the wrapper):
#
#   check_trajectory(pos: [T, dof], vel: [T, dof]) -> tuple[bool, float]
#       Validity of a desired trajectory before it is simulated (paper D.5, r_traj). (False, penalty) means the
#       segment is not executed: the wrapper returns `penalty` as reward and ends the episode.
#
#   on_plan(tau: float, delay: float, pos: [T, dof], vel: [T, dof]) -> None
#       Called with every new desired trajectory, before it is executed (e.g. beer pong's release time is the
#       trajectory duration tau).
#
#   controller_bias() -> [dof]
#       Torques the PD controller adds every step (e.g. gravity compensation computed by the task).
#
#   observation_groups: dict[str, list[int]]
#       Named observation index groups (e.g. {"goal": [4, 5]}) that segment={"replan_on_obs_change": name} can use.
#
#   fast_step(action: [nu] float64 array) -> tuple[float, bool, bool]
#       The env step that `step(action)` takes (same physics, same reward, same task state afterwards), returning
#       only (reward, terminated, truncated). `step_outputs()` -> (obs, info) then gives the observation and info
#       `step` would have returned for the last fast step. Inside a segment the wrapper needs neither per step (unless
#       an observation-change trigger watches the observation), so with these a segment of L steps builds one
#       observation and one info instead of L. A task that has them implements `step` as `fast_step` followed by
#       `step_outputs`: both paths run the same code, and give the same episode bit for bit.
#
#   batch_fast_step(tasks, actions: [L, M, nu], rewards: [L, M], i: int, pos: [M, dof], vel: [M, dof]) -> bool
#   batch_key: hashable
#       Step i of an L-step segment of M tasks of one class with equal batch_key, all at the same step, called on
#       tasks[0] by mp3rl.envs.segment_batch.step_segments (a rollout actor's M envs tracked in lockstep; the exact
#       contract is in its module docstring). Only for tasks whose episodes end at the horizon alone. Same results
#       as each task's fast_step, bit for bit.
#
#   lone_segment_records() -> tuple of MjData views (each [...], e.g. a body's xpos [3])
#   end_lone_segment(actions: [L, nu], records: tuple of [L, ...] arrays, rewards: [L]) -> bool
#       A lone env's segment without task code per step (SegmentWrapper.step, or a lockstep group of one; with
#       batch_fast_step's conditions, and mp_state() returning views of MjData): mp3rl.envs.segment_batch runs
#       the PD law into data.ctrl, do_simulation inlined (mj_step of frame_skip steps, mj_kinematics) and copies
#       each view of lone_segment_records() into its row after every env step; then end_lone_segment advances the
#       task's step count by L, writes the L rewards, leaves step_outputs() answering for the last step, and returns
#       whether the episode ended. The record rows are only valid during the call. Same results as fast_step bit
#       for bit.
