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

from mp3rl.envs.registry import catalog_horizon, register_catalog_tasks
from mp3rl.envs.segment_batch import state_arrays
from mp3rl.envs.tasks.mujoco_base import MujocoTaskEnv

EPISODE_STEPS = catalog_horizon("mp3rl.envs.tasks.reacher5d:Reacher5dEnv")
N_LINKS = 5
GOAL_RADIUS = 0.5  # m; goals are sampled with ||goal|| < GOAL_RADIUS and y >= 0
SPARSE_GOAL_WEIGHT = 200.0
SPARSE_VELOCITY_WEIGHT = 10.0
PD_P_GAIN = 1.0
PD_D_GAIN = 0.1
_sum = np.add.reduce
_mj_step, _mj_kinematics = mujoco.mj_step, mujoco.mj_kinematics  # one lookup each in the per-step loop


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
        self._last_step = (0.0, 0.0, 0.0, 0.0, False)  # the last step's reward terms, for _outputs
        self.segment_key = ("reacher5d", self.sparse)  # envs with equal keys share a segment hook (mp_task)
        # Views of MjData rows (its buffers are never reallocated), read by the observation, the reward and the
        # segment hook: the fingertip and target positions [3] (m).
        self.fingertip_xpos, self.target_xpos = self.data.xpos[self._tip_id], self.data.xpos[self._target_id]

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
        sparse), written part by part into one new array."""
        theta, joint_vel = self.mp_state()
        n = 3 * N_LINKS + 5
        obs = np.empty(n + 1 if self.sparse else n)
        np.cos(theta, obs[:N_LINKS])
        np.sin(theta, obs[N_LINKS : 2 * N_LINKS])
        obs[2 * N_LINKS : 2 * N_LINKS + 2] = self.target_xpos[:2]
        obs[2 * N_LINKS + 2 : 3 * N_LINKS + 2] = joint_vel
        np.subtract(self.fingertip_xpos, self.target_xpos, obs[3 * N_LINKS + 2 : n])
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
        action = np.asarray(action, dtype=np.float64)
        self.do_simulation(action)
        self._steps += 1
        last = self._steps >= EPISODE_STEPS
        # Sums of squares with add.reduce, as the segment hook's vectorised rewards take them: the two agree bit for
        # bit on any machine (a BLAS dot may round differently).
        tau = float(_sum(action * action))
        gap = self.fingertip_xpos - self.target_xpos
        reward = self._finish_step(tau, math.sqrt(float(_sum(gap * gap))), last)
        obs, info = self._outputs()
        return obs, reward, False, last, info

    def reward_terms_of(self, tau, r_goal, last: bool):
        """(reward, goal term, velocity term) of D.1 from tau_t and R_goal (floats, or arrays of any shape: the
        same formula, elementwise), ``last`` whether this is the episode's last step (then the velocity term reads
        the current joint velocities)."""
        goal_term = velocity_term = 0.0
        if not self.sparse:
            goal_term = -r_goal
        elif last:
            qdot = self.data.qvel[:N_LINKS]
            goal_term = -SPARSE_GOAL_WEIGHT * r_goal
            velocity_term = -SPARSE_VELOCITY_WEIGHT * float(_sum(qdot * qdot))
        return -tau + goal_term + velocity_term, goal_term, velocity_term

    def _finish_step(self, tau: float, r_goal: float, last: bool) -> float:
        """The reward of the env step just taken, from its tau_t and R_goal; keeps its terms for :meth:`_outputs`."""
        reward, goal_term, velocity_term = self.reward_terms_of(tau, r_goal, last)
        self._last_step = (tau, r_goal, goal_term, velocity_term, last)
        return reward

    def finish_segment(self, steps: int, tau: float, r_goal: float) -> tuple:
        """The end of a segment of ``steps`` env steps that :class:`Reacher5dSegments` took: the step count moves
        on, and the last step's reward comes from its tau_t and R_goal. Returns (last step's reward, observation,
        info, terminated, truncated)."""
        self._steps += steps
        last = self._steps >= EPISODE_STEPS
        reward = self._finish_step(float(tau), float(r_goal), last)
        return (reward, *self._outputs(), False, last)

    def _outputs(self) -> tuple[np.ndarray, dict[str, Any]]:
        """(observation, info) of the last env step (module docstring)."""
        tau, r_goal, goal_term, velocity_term, last = self._last_step
        terms = {"action_cost": -tau, "goal_distance": goal_term, "velocity_penalty": velocity_term}
        info: dict[str, Any] = {"reward_terms": terms, "goal_distance": r_goal}
        if last:
            info["episode_metrics"] = {
                "final_distance": r_goal,
                "final_velocity_norm": float(np.linalg.norm(self.data.qvel[:N_LINKS])),
            }
        return self._get_obs(), info

    @classmethod
    def segment_hook(cls, tasks: list[Reacher5dEnv]) -> Reacher5dSegments:
        """The segment hook of ``tasks`` (mp_task contract): :class:`Reacher5dSegments`."""
        return Reacher5dSegments(tasks)


class Reacher5dSegments:
    """The segment hook of M Reacher5d envs of one ``segment_key`` (:mod:`mp3rl.envs.segment_batch`): per env step
    only the physics (``do_simulation`` inlined: ``mj_step`` of ``frame_skip`` steps, ``mj_kinematics``) and a copy
    of the fingertip; the rewards of the whole segment at its end, vectorised over the M envs and the L steps (the
    same values as :meth:`Reacher5dEnv.step`, bit for bit: both sum squares with ``add.reduce``, which adds <= 5
    entries in order, and share :meth:`Reacher5dEnv.reward_terms_of`).

    The arrays handed to the engine: one env hands MuJoCo's own (``data.ctrl``, the joint position / velocity views,
    :func:`~mp3rl.envs.segment_batch.state_arrays`), so the engine clips the command straight into
    ``data.ctrl`` and reads the state MuJoCo wrote; M envs hand buffers, and each env step copies an env's command
    in and its state out.

    Args:
        tasks: the M envs.
    """

    def __init__(self, tasks: list[Reacher5dEnv]):
        self.tasks = list(tasks)
        m = len(self.tasks)
        self.pos, self.vel, live = state_arrays(self.tasks)
        self.ctrl = self.tasks[0].data.ctrl[None] if live else np.zeros((m, N_LINKS))
        self._live = live
        self._targets = np.zeros((m, 3))
        self._tips = np.zeros((m, 0, 3))
        self._tip_rows: list[np.ndarray] = []  # per env step, the fingertips [M, 3]: grown with the record
        self._records: tuple = ()  # the segment's length and the engine's action / reward records
        self.step = self._live_step() if live else self._copying_step()

    def _live_step(self):
        """``step`` of one env on MuJoCo's arrays: the physics and the fingertip's copy, nothing else."""
        task, tip_rows = self.tasks[0], self._tip_rows
        model, data, frame_skip, tip = task.model, task.data, task.frame_skip, task.fingertip_xpos

        def step(i: int, active: list[int]) -> tuple:
            _mj_step(model, data, frame_skip)
            _mj_kinematics(model, data)
            tip_rows[i][...] = tip
            return ()

        return step

    def _copying_step(self):
        """``step`` of M envs on the hook's buffers: env j's command row into its ``data.ctrl``, its joint state out
        after the physics."""
        tip_rows = self._tip_rows
        refs = [
            (ctrl_row, pos_row, vel_row, t.data.ctrl, t.model, t.data, t.frame_skip, *t.mp_state(), t.fingertip_xpos)
            for t, ctrl_row, pos_row, vel_row in zip(self.tasks, self.ctrl, self.pos, self.vel)
        ]

        def step(i: int, active: list[int]) -> tuple:
            tips = tip_rows[i]
            for j in active:
                command, pos, vel, ctrl, model, data, frame_skip, joint_pos, joint_vel, tip = refs[j]
                ctrl[...] = command
                _mj_step(model, data, frame_skip)
                _mj_kinematics(model, data)
                pos[...] = joint_pos
                vel[...] = joint_vel
                tips[j] = tip
            return ()

        return step

    def begin(self, length: int, actions: np.ndarray, rewards: np.ndarray) -> None:
        """Before a segment of ``length`` env steps: the engine's action and reward records ``[M, >= L, ...]`` (the
        rewards are written at the end), the start state into the buffers, the fingertip record ``[M, L, 3]`` and
        the targets ``[M, 3]`` (fixed within an episode)."""
        self._records = (length, actions, rewards)
        if self._tips.shape[1] < length:
            self._tips = np.zeros((len(self.tasks), length, 3))
            self._tip_rows[:] = list(self._tips.transpose(1, 0, 2))  # in place: the step functions hold the list
        for j, task in enumerate(self.tasks):
            self._targets[j] = task.target_xpos
            if not self._live:
                self.pos[j], self.vel[j] = task.mp_state()

    def end(self, lengths: list[int]) -> list[tuple]:
        """The rewards ``[M, L]`` from the actions ``[M, L, 5]`` and the recorded fingertips (env j's first
        ``lengths[j]`` steps); (observation, info, terminated, truncated) of each env's last step."""
        length, actions, rewards = self._records
        actions, rewards = actions[:, :length], rewards[:, :length]
        tau = _sum(actions * actions, 2)  # [M, L]
        gap = self._tips[:, :length] - self._targets[:, None]
        r_goal = np.sqrt(_sum(gap * gap, 2))  # [M, L]
        # every step but an episode's last: the same formula as Reacher5dEnv.step's, elementwise
        rewards[...] = self.tasks[0].reward_terms_of(tau, r_goal, False)[0]
        out = []
        for j, (task, n) in enumerate(zip(self.tasks, lengths)):
            rewards[j, n - 1], *outputs = task.finish_segment(n, tau[j, n - 1], r_goal[j, n - 1])
            out.append(tuple(outputs))
        return out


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
        "segment": {},
    },
}

register_catalog_tasks("mp3rl.envs.tasks.reacher5d:Reacher5dEnv", _MP_DEFAULTS)  # T and k: the CATALOG's
