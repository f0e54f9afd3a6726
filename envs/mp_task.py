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
#   mp_state_views: (pos [mp_num_dof], vel [mp_num_dof]) or None
#       Views that hold the controlled DoF's current state at all times (MuJoCo's qpos / qvel, never reallocated):
#       the segment engine reads a lone env's state straight from them instead of copying mp_state after each step.
#
#   segment_hook(tasks: list of M envs of this class) -> hook          (a classmethod)
#   segment_key: hashable
#       The task's segment hook for the segment engine (mp3rl.envs.segment_batch), which tracks one planned segment
#       of each of M envs of this class with equal segment_key in lockstep (M = 1: SegmentWrapper.step). A task
#       without it gets the engine's StepHook: its own `step` at every env step (the generic path). The hook has
#         ctrl [M, nu], pos [M, dof], vel [M, dof]
#                                             arrays fixed for the hook's life: the engine clips env j's command into
#                                             ctrl[j] before each step and reads env j's measured position / velocity
#                                             of the controlled DoF from pos[j] / vel[j] (at the segment start and
#                                             after each step); one env may hand MuJoCo's own arrays (data.ctrl, its
#                                             mp_state_views: segment_batch.state_arrays), M envs buffers it fills;
#         begin(L, actions [M, >= L, nu], rewards [M, >= L]) -> None
#                                             before a segment of at most L env steps: the engine's records (the
#                                             actions are written after each step); pos / vel hold the start state;
#         step(i, active) -> ended            env step i of each env j in `active` (a list of indices) with its
#                                             command ctrl[j]: its state into pos[j] / vel[j] and, where the hook
#                                             computes rewards per step, its reward into rewards[j, i]; returns the
#                                             envs whose episode ended (terminated or truncated) at this step (empty
#                                             if none);
#         end(lengths [M]) -> [(obs, info, terminated, truncated)] * M
#                                             env j took lengths[j] steps: write the rewards of its first lengths[j]
#                                             steps not written per step and give what its last step's `step` would
#                                             have returned.
#       Same results as `step` at every env step, bit for bit (tests/envs/test_fast_segment_path.py).
