"""Reacher5d (paper appendix D.1): a planar 5-link arm reaching a goal point, dense and sparse reward.

Facts (paper D.1; the authors' fancy_gym ``ReacherEnv(n_links=5)`` where the paper is silent):

* Episode: T = 200 env steps; dt = 0.02 s = 0.01 s physics (RK4) x frame skip 2.
* Arm: five hinge joints, links of 0.1 m, fingertip 0.11 m past the last joint (reach 0.51 m); motors with gear 200
  and ctrl in [-1, 1] (the action). Initial arm state: all joint angles and velocities 0 (deterministic; only the
  goal is random).
* Goal: uniform in the upper half disc, x in [-0.5, 0.5], y in [0, 0.5], ||goal|| < 0.5 (rejection sampling).
  The paper samples only y >= 0 ("first two quadrants"); fancy_gym 0.3.0's code samples the full disc.
* Tracking controller of the MP variants: PD on torque, p = 1.0, d = 0.1 (fancy_gym's default motor controller).
* Reward, with tau_t = sum_i a_t,i^2, R_goal = ||p_tip - p_goal||_2, R_vel = sum_i qdot_T,i^2:
  dense  r_t = -tau_t - R_goal;
  sparse r_t = -tau_t for t < T, r_T = -tau_T - 200 R_goal - 10 R_vel.
  R_goal and R_vel are evaluated on the state *after* the step's simulation (fancy_gym evaluates them before it, so
  its "final" distance is that of step T-1; the paper's R_goal at T is the final state's).
* No success rule in the paper: no ``info["success"]``. ``info["episode_metrics"]`` at the last step:
  ``final_distance`` (m, tip to goal) and ``final_velocity_norm`` (rad/s, ||qdot_T||_2).

Observation (float64), index by index (the layout of gym's Reacher extended to five joints):

====== =============================================== =========
index  entry                                           context
====== =============================================== =========
0-4    cos(q_0..q_4)                                   no
5-9    sin(q_0..q_4)                                   no
10-11  goal x, y (m)                                   **yes**
12-16  joint velocities qdot_0..qdot_4 (rad/s)         no
17-19  p_tip - p_goal, x y z (m)                       no
20     (sparse only) steps taken so far, 0..200        no
====== =============================================== =========

The black-box context (``context_mask``) is the goal position, indices 10-11 (paper D.1: "the context space only
contains the coordinates of the goal position"). The sparse variant appends the step count (D.1: "we additionally
add the current step value to make learning possible for step-based methods").

``info["reward_terms"]`` holds the signed contributions that sum to the step's reward: ``action_cost`` (-tau_t),
``goal_distance`` (-R_goal dense; -200 R_goal at T sparse, else 0), ``velocity_penalty`` (sparse: -10 R_vel at T,
else 0). ``info["goal_distance"]`` is the raw R_goal of the current state on every step.

MP variants: ``mp3rl.envs.make("mp3rl/Reacher5d-v0", mp="promp")`` (black-box, k = T, Table 1's MP3-BB: 5 basis
functions + 1 zero basis, 25 parameters), ``mp="prodmp"`` likewise with the ProDMP, and ``replan_every=k`` for
replanning (not used by the paper on this task).
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from mp3rl.envs.registry import register_catalog_tasks
from mp3rl.envs.tasks.mujoco_base import MujocoTaskEnv

EPISODE_STEPS = 200
N_LINKS = 5
GOAL_RADIUS = 0.5  # m; goals are sampled with ||goal|| < GOAL_RADIUS and y >= 0
SPARSE_GOAL_WEIGHT = 200.0
SPARSE_VELOCITY_WEIGHT = 10.0
PD_P_GAIN = 1.0
PD_D_GAIN = 0.1
_sum = np.add.reduce


class Reacher5dEnv(MujocoTaskEnv):
    """Five-link planar reacher (paper D.1).

    Args:
        sparse: the sparse reward of D.1 (task reward only at T, velocity penalty, step in the observation).
        render_mode: ``None`` or ``"rgb_array"``.
    """

    def __init__(self, sparse: bool = False, render_mode: str | None = None) -> None:
        super().__init__("reacher5d.xml", frame_skip=2, mp_qpos_idx=slice(0, N_LINKS), render_mode=render_mode)
        self.sparse = bool(sparse)
        self._tip_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "fingertip")
        self._target_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "target")
        obs_dim = 3 * N_LINKS + 2 + 3 + (1 if self.sparse else 0)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        mask = np.zeros(obs_dim, dtype=bool)
        mask[2 * N_LINKS : 2 * N_LINKS + 2] = True
        self.context_mask = mask
        self.goal = np.zeros(2)
        self._steps = 0
        self._last_step = (0.0, 0.0, 0.0, 0.0, False)  # fast_step's values for step_outputs
        # batch_fast_step: tasks with equal keys step together. _batch_refs: views of MjData rows (never reallocated),
        # read by the lockstep and lone segments and by _get_obs
        self.batch_key = ("reacher5d", self.sparse)
        data = self.data
        self._batch_refs = (
            data.ctrl,
            self.model,
            data,
            self.frame_skip,
            data.qpos[:N_LINKS],
            data.qvel[:N_LINKS],
            data.xpos[self._tip_id],
            data.xpos[self._target_id],
        )
        self._batch_tips, self._batch_targets = np.empty((0, 0, 3)), np.empty((0, 3))

    # -- task quantities ---------------------------------------------------------------------------------------------
    def tip_position(self) -> np.ndarray:
        """Fingertip position (m), ``[3]`` (a copy)."""
        return self.data.xpos[self._tip_id].copy()

    def goal_distance(self) -> float:
        """R_goal = ||p_tip - p_goal||_2 (m) of the current state."""
        return float(np.linalg.norm(self.data.xpos[self._tip_id] - self.data.xpos[self._target_id]))

    def set_goal(self, goal: np.ndarray) -> None:
        """Move the goal to ``goal`` ``[2]`` (m) without touching the arm (for constructed states in tests)."""
        self.goal = np.asarray(goal, dtype=np.float64).copy()
        qpos, qvel = self.data.qpos.copy(), self.data.qvel.copy()
        qpos[-2:] = self.goal
        qvel[-2:] = 0.0
        self.set_state(qpos, qvel)

    def _get_obs(self) -> np.ndarray:
        """[cos theta (5), sin theta (5), target xy (2), joint velocities (5), tip - target (3)] (+ [step] if
        sparse), written part by part into one new array (once per segment on the fast path)."""
        *_, theta, joint_vel, tip, target = self._batch_refs
        n = 3 * N_LINKS + 5
        obs = np.empty(n + 1 if self.sparse else n)
        np.cos(theta, obs[:N_LINKS])
        np.sin(theta, obs[N_LINKS : 2 * N_LINKS])
        obs[2 * N_LINKS : 2 * N_LINKS + 2] = target[:2]
        obs[2 * N_LINKS + 2 : 3 * N_LINKS + 2] = joint_vel
        np.subtract(tip, target, obs[3 * N_LINKS + 2 : n])
        if self.sparse:
            obs[n] = float(self._steps)
        return obs

    # -- gymnasium API -----------------------------------------------------------------------------------------------
    def reset_model(self) -> np.ndarray:
        while True:
            goal = self.np_random.uniform(low=[-GOAL_RADIUS, 0.0], high=[GOAL_RADIUS, GOAL_RADIUS])
            if np.linalg.norm(goal) < GOAL_RADIUS:
                break
        self._steps = 0
        qpos = self.init_qpos.copy()
        qpos[-2:] = goal
        self.goal = goal
        self.set_state(qpos, np.zeros_like(self.init_qvel))
        return self._get_obs()

    def step(self, action: np.ndarray):
        reward, terminated, truncated = self.fast_step(np.asarray(action, dtype=np.float64))
        obs, info = self.step_outputs()
        return obs, reward, terminated, truncated, info

    def fast_step(self, action: np.ndarray) -> tuple[float, bool, bool]:
        """The env step of :meth:`step` for a float64 ``action`` ``[5]``: (reward, terminated, truncated), without
        the observation and info (:meth:`step_outputs` builds them; the MP task contract in ``mp_task``)."""
        self.do_simulation(action)
        self._steps += 1
        last = self._steps >= EPISODE_STEPS
        # Sums of squares with add.reduce, as the lockstep path's vectorised rewards take them (batch_fast_step): the
        # two agree bit for bit on any machine (a BLAS dot may round differently); here they also equal np.dot.
        tau = float(_sum(action * action))
        gap = self.data.xpos[self._tip_id] - self.data.xpos[self._target_id]
        r_goal = math.sqrt(float(_sum(gap * gap)))
        goal_term = velocity_term = 0.0
        if not self.sparse:
            goal_term = -r_goal
        elif last:
            qdot = self.data.qvel[:N_LINKS]
            goal_term = -SPARSE_GOAL_WEIGHT * r_goal
            velocity_term = -SPARSE_VELOCITY_WEIGHT * float(_sum(qdot * qdot))
        self._last_step = (tau, r_goal, goal_term, velocity_term, last)
        return -tau + goal_term + velocity_term, False, last

    def batch_fast_step(
        self,
        tasks: list[Reacher5dEnv],
        actions: np.ndarray,
        rewards: np.ndarray,
        i: int,
        pos: np.ndarray,
        vel: np.ndarray,
    ) -> bool:
        """:meth:`fast_step` of each of ``tasks`` (Reacher5d envs with this one's ``batch_key``, all at the same
        step) with its action ``actions[i, j]`` (``[L, M, 5]``); writes the joint positions / velocities
        ``[M, 5]`` and returns whether the episode ended (:mod:`mp3rl.envs.segment_batch`). The rewards
        ``rewards [L, M]`` are computed once, at the segment's last step, vectorised over the batch and the segment
        from the recorded fingertip positions: the same values as :meth:`fast_step` bit for bit (both sum squares
        with ``add.reduce``, which adds <= 5 entries in order)."""
        length, m = rewards.shape
        if i == 0:
            if self._batch_tips.shape[:2] != (length, m):
                self._batch_tips, self._batch_targets = np.empty((length, m, 3)), np.empty((m, 3))
            for j, task in enumerate(tasks):  # the goal is fixed within an episode
                self._batch_targets[j] = task._batch_refs[-1]
        tips = self._batch_tips[i]
        step, kinematics = mujoco.mj_step, mujoco.mj_kinematics
        for j, task in enumerate(tasks):  # do_simulation, inlined
            ctrl, model, data, frame_skip, joint_pos, joint_vel, tip, _ = task._batch_refs
            ctrl[:] = actions[i, j]
            step(model, data, frame_skip)
            kinematics(model, data)
            task._steps += 1
            pos[j] = joint_pos
            vel[j] = joint_vel
            tips[j] = tip
        last = self._steps >= EPISODE_STEPS
        if i + 1 == length:
            self._segment_rewards(tasks, actions, self._batch_tips[:length], self._batch_targets, rewards, vel, last)
        return last

    def lone_segment_records(self) -> tuple[np.ndarray]:
        """The MjData view a lone segment records after every env step (mp_task contract): the fingertip ``[3]``."""
        return (self._batch_refs[-2],)

    def end_lone_segment(self, actions: np.ndarray, records: tuple[np.ndarray], rewards: np.ndarray) -> bool:
        """The end of a lone L-step segment tracked by :mod:`mp3rl.envs.segment_batch` (mp_task contract): from its
        actions ``[L, 5]`` and fingertip positions ``records[0]`` ``[L, 3]``, write the rewards ``[L]`` (vectorised,
        the lockstep path's computation for a batch of one: the same values as :meth:`fast_step` bit for bit) and
        return whether the episode ended."""
        self._steps += len(rewards)
        last = self._steps >= EPISODE_STEPS
        target = self._batch_refs[-1][None]  # [1, 3]: fixed within an episode
        tips = records[0][:, None]  # [L, 1, 3]
        vel = self._batch_refs[5][None]  # [1, 5]
        self._segment_rewards([self], actions[:, None], tips, target, rewards[:, None], vel, last)
        return last

    def _segment_rewards(
        self,
        tasks: list[Reacher5dEnv],
        actions: np.ndarray,
        tips: np.ndarray,
        targets: np.ndarray,
        rewards: np.ndarray,
        vel: np.ndarray,
        last: bool,
    ) -> None:
        """The rewards ``[L, M]`` (written into ``rewards``) of a segment of M tasks from their actions
        ``[L, M, 5]``, fingertip positions ``tips [L, M, 3]`` and targets ``[M, 3]``, and each task's values for
        :meth:`step_outputs`; ``vel`` ``[M, 5]`` is the joint velocity after the segment's last step."""
        m = rewards.shape[1]
        tau = _sum(actions * actions, 2)  # [L, M]
        gap = tips - targets
        r_goal = np.sqrt(_sum(gap * gap, 2))  # [L, M]
        # the scalar path's (-tau + goal_term) + velocity_term, term by term (+ 0.0 included: same rounding)
        np.negative(tau, rewards)
        final_goal, final_velocity = np.zeros(m), np.zeros(m)
        if not self.sparse:
            rewards -= r_goal
            final_goal = -r_goal[-1]
        rewards += 0.0
        if self.sparse and last:
            final_goal = -SPARSE_GOAL_WEIGHT * r_goal[-1]
            final_velocity = -SPARSE_VELOCITY_WEIGHT * _sum(vel * vel, 1)
            rewards[-1] = (-tau[-1] + final_goal) + final_velocity
        last_values = zip(tau[-1].tolist(), r_goal[-1].tolist(), final_goal.tolist(), final_velocity.tolist())
        for task, (tau_j, r_goal_j, goal_j, velocity_j) in zip(tasks, last_values):
            task._last_step = (tau_j, r_goal_j, goal_j, velocity_j, last)

    def step_outputs(self) -> tuple[np.ndarray, dict[str, Any]]:
        """(observation, info) of the last :meth:`fast_step` (module docstring)."""
        tau, r_goal, goal_term, velocity_term, last = self._last_step
        terms = {"action_cost": -tau, "goal_distance": goal_term, "velocity_penalty": velocity_term}
        info: dict[str, Any] = {"reward_terms": terms, "goal_distance": r_goal}
        if last:
            info["episode_metrics"] = {
                "final_distance": r_goal,
                "final_velocity_norm": float(np.linalg.norm(self.data.qvel[:N_LINKS])),
            }
        return self._get_obs(), info


_MP_DEFAULTS = {
    # Table 1 (MP3-BB): 5 basis functions, 1 zero basis. The table gives no MP type for this task; the zero basis
    # is the ProMP's zero-padded start ("zero_rbf" in fancy_gym, num_basis_zero_start = 1, linear phase), and is
    # ignored by the ProDMP. Controller: fancy_gym's PD defaults p = 1.0, d = 0.1.
    "black_box": {
        "mp": {"num_basis": 5, "num_basis_zero_start": 1},
        "controller": {"type": "pd", "p_gains": PD_P_GAIN, "d_gains": PD_D_GAIN},
        "segment": {},
    },
    # The paper runs no replanning on this task; this setting only serves `make(..., replan_every=k)`.
    "replan": {
        "mp": {"num_basis": 5},
        "controller": {"type": "pd", "p_gains": PD_P_GAIN, "d_gains": PD_D_GAIN},
        "segment": {"replan_every": 25},
    },
}

register_catalog_tasks("mp3rl.envs.tasks.reacher5d:Reacher5dEnv", EPISODE_STEPS, _MP_DEFAULTS)
