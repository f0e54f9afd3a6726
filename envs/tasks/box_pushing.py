"""Box Pushing (paper appendix D.2): a 7-DoF Franka Panda with a rod pushes a box to a goal position and orientation.

Variants: dense reward, temporal-sparse reward, and goal switching (dense and sparse) -- the last does not exist in
the authors' fancy_gym (its issue #54).

Facts (paper D.2; the authors' fancy_gym ``BoxPushingEnvBase`` where the paper is silent, marked "code"):

* Episode: T = 100 env steps; dt = 0.02 s = 0.002 s physics x frame skip 10.
* Action: a in [-1, 1]^7; joint torque = 10 a + gravity compensation, clipped to [90, 90, 90, 90, 12, 12, 12] N m
  (code: the x10 scaling and the clip). The gravity compensation is MuJoCo's (``gravcomp`` on every robot body,
  routed through the actuators with ``actuatorgravcomp`` so the clip applies to the sum), evaluated in every physics
  sub-step; the code adds ``qfrc_bias`` (gravity *and* Coriolis) once per env step. The paper asks for gravity
  compensation only (D.2: "add gravity compensation in each time step, that does not have to be learnt"), so the
  step-based and MP methods see the same env.
* Tracking controller of the MP variants (code): PD on the action, p = 0.01 [120, 120, 120, 120, 50, 30, 10],
  d = 0.01 [10, 10, 10, 10, 6, 5, 3] (i.e. 10x these in N m/rad and N m s/rad after the action scaling).
* Initial state: box at (0.4, 0.3, -0.01) m rotated by pi about z (code); the arm by inverse kinematics with the
  TCP 0.15 m above the box centre, pointing down (rod tip inside the box, code).
* Goal: x in [0.3, 0.6] m, y in [-0.45, 0.45] m, z = -0.01 m (box resting on the table), theta uniform in [0, 2 pi]
  about z (paper); re-drawn until it lies >= 0.3 m from the initial box position (code). The code's
  ``rot_to_quat`` swaps the quaternion's sin/cos (its theta is a rotation by pi - theta; same distribution); we use
  q = (cos theta/2, 0, 0, sin theta/2).
* Success (paper): at the last step, position error ||p_box - p_goal|| <= 0.05 m and rotation error
  2 arccos|r . r_goal| <= 0.5 rad. ``info["success"]`` is this test on the current state at every step.
* Goal switching (paper D.2): after env step 20 (20 % of T) the goal moves to [x, y] + [dx, dy] with dx, dy uniform
  in [-0.25, 0.2] m and a new theta uniform in [0, 2 pi]; no clipping to the goal range (the paper gives none). The
  reward of step 20 still uses the old goal; the observation returned by step 20 shows the new one, and
  ``info["goal_switched"]`` is True on that step only. Both draws are taken at reset, so the episode is fixed by the
  seed.

Reward terms (paper D.2), with p the box position, h_pos the rod tip, h_rot the rod orientation, h_0 = (0, 1, 0, 0):

* R_goal = ||p - p_goal||, R_rotation = arccos|r . r_goal| / pi,
* R_rod = clip(||p - h_pos||, 0.05, 10), R_rod_rotation = clip(2 arccos|h_rot . h_0| / pi, 0.25, 2),
* err(q, qdot) = sum_i max(q_i - q_i^max, 0) + max(q_i^min - q_i, 0) + sum_j max(|qdot_j| - qdot_j^max, 0) with the
  manufacturer's joint position and velocity limits (the paper writes it with |q_i| > |q_i^b|, which for the
  asymmetric ranges of joints 4 and 6 only makes sense as the two-sided bound used here and in the code),
* tau_t = sum_i (10 a_i)^2: the squared commanded torque (code; the paper writes a_t, our a is torque / 10).

dense:  r_t = -R_rod - R_rod_rotation - 5e-4 tau_t - err - 3.5 R_goal - 2 R_rotation
sparse: r_t = -R_rod - R_rod_rotation - 0.02 tau_t - err, and at t = T additionally - 350 R_goal - 200 R_rotation.

The code differs in places; the paper is followed: it weights R_rod by 2 (clip 0.05..100), replaces
R_rod_rotation by an inclination penalty that is 0 below pi/4, and adds -50 ||qdot_T|| to the sparse final reward.
``info["reward_terms"]`` holds the signed contributions (they sum to the reward): ``rod_distance``,
``rod_rotation``, ``energy``, ``joint_limit``, ``goal_distance``, ``goal_rotation``.
``info["episode_metrics"]`` at the last step: ``final_position_error`` (m), ``final_rotation_error`` (rad),
``episode_energy`` (sum of tau_t).

Observation (float64, 28 entries), index by index (code layout):

====== ========================================================= =========
index  entry                                                     context
====== ========================================================= =========
0-6    joint positions q_1..q_7 (rad)                            no
7-13   joint velocities qdot_1..qdot_7 (rad/s)                   no
14-16  box position x y z (m)                                    no
17-20  box orientation quaternion w x y z                        no
21-23  goal position x y z (m)                                   **yes**
24-27  goal orientation quaternion w x y z                       **yes**
====== ========================================================= =========

The black-box context is the goal pose, indices 21-27 (code; the paper's x, y, theta in this parameterisation).

MP variants: ``mp3rl.envs.make("mp3rl/BoxPushingDense-v0", mp="promp")`` is Table 2's MP3-BB (ProMP, 5 basis +
1 zero basis, k = T = 100); ``mp3rl.envs.make(id, mp="prodmp", replan_every=25)`` is its MP3 (ProDMP, 4 basis,
alpha 10, tau 1.5 s, k = 25, i.e. 4 plans, each plan starting from the measured state). The settings are in ``_MP_DEFAULTS`` below; any
of them can be overridden with ``mp_config={...}``, ``controller={...}``, ``segment={...}``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from mp3rl.envs.controllers import clip_into as _clip
from mp3rl.envs.registry import catalog_horizon, register_catalog_tasks
from mp3rl.envs.segment_batch import state_arrays
from mp3rl.envs.tasks.mujoco_base import MujocoTaskEnv

EPISODE_STEPS = catalog_horizon("mp3rl.envs.tasks.box_pushing:BoxPushingEnv")
FRAME_SKIP = 10
N_JOINTS = 7
TORQUE_SCALE = 10.0  # N m per unit action (motor gear)
TORQUE_LIMIT = np.array([90.0, 90.0, 90.0, 90.0, 12.0, 12.0, 12.0])  # N m, applied in the MJCF
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
QDOT_MAX = np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100])
PD_P_GAINS = [0.01 * g for g in (120.0, 120.0, 120.0, 120.0, 50.0, 30.0, 10.0)]
PD_D_GAINS = [0.01 * g for g in (10.0, 10.0, 10.0, 10.0, 6.0, 5.0, 3.0)]

GOAL_LOW = np.array([0.3, -0.45])
GOAL_HIGH = np.array([0.6, 0.45])
GOAL_Z = -0.01
MIN_GOAL_DISTANCE = 0.3  # m from the initial box position (code)
BOX_INIT_POS = np.array([0.4, 0.3, -0.01])
BOX_INIT_QUAT = np.array([0.0, 0.0, 0.0, 1.0])  # rotation by pi about z (code)
TCP_ABOVE_BOX = 0.15  # m
TCP_DOWN_QUAT = np.array([0.0, 1.0, 0.0, 0.0])
DESIRED_ROD_QUAT = np.array([0.0, 1.0, 0.0, 0.0])  # h_0 of D.2
SUCCESS_POSITION = 0.05  # m
SUCCESS_ROTATION = 0.5  # rad
SWITCH_FRACTION = 0.2
SWITCH_DELTA = (-0.25, 0.2)  # m, range of dx and dy

# info["reward_terms"] keys, in the order the step's reward sums them
REWARD_TERMS = ("rod_distance", "rod_rotation", "energy", "joint_limit", "goal_distance", "goal_rotation")
DENSE_WEIGHTS = {"energy": 5e-4, "goal_distance": 3.5, "goal_rotation": 2.0}
SPARSE_WEIGHTS = {"energy": 0.02, "goal_distance": 350.0, "goal_rotation": 200.0}
# Initial guess of the IK (elbow up, flange down, hand aligned with x): close to the code's null-space posture.
IK_SEED = np.array([0.0, 0.17, 0.0, -2.0, 0.0, 2.2, 0.785])
_sum = np.add.reduce


def yaw_quat(theta: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``theta`` rad about z."""
    return np.array([np.cos(theta / 2.0), 0.0, 0.0, np.sin(theta / 2.0)])


def rotation_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    """Angle (rad, in [0, pi]) of the rotation between unit quaternions ``q1`` and ``q2``: 2 arccos|q1 . q2|."""
    return 2.0 * float(np.arccos(min(abs(float(np.dot(q1, q2))), 1.0)))


def joint_limit_error(q: np.ndarray, qdot: np.ndarray) -> float:
    """err(q, qdot) of D.2: summed excess over the joint position and velocity limits (rad, rad/s)."""
    # add.reduce, the ufunc behind ndarray.sum (the same sums, without the method's wrapper)
    return float(
        _sum(np.maximum(q - Q_MAX, 0.0))
        + _sum(np.maximum(Q_MIN - q, 0.0))
        + _sum(np.maximum(np.abs(qdot) - QDOT_MAX, 0.0))
    )


class BoxPushingEnv(MujocoTaskEnv):
    """Panda box pushing (paper D.2).

    Args:
        reward: ``"dense"`` or ``"temporal_sparse"``.
        goal_switching: move the goal once, after step ``round(0.2 T)`` (paper D.2, Figure 6a).
        render_mode: ``None`` or ``"rgb_array"``.
    """

    REWARDS = ("dense", "temporal_sparse")

    def __init__(self, reward: str = "dense", goal_switching: bool = False, render_mode: str | None = None) -> None:
        if reward not in self.REWARDS:
            raise ValueError(f"reward must be one of {self.REWARDS}, got {reward!r}")
        super().__init__(
            "box_pushing.xml", frame_skip=FRAME_SKIP, mp_qpos_idx=slice(0, N_JOINTS), render_mode=render_mode
        )
        self.reward_type = reward
        self.weights = DENSE_WEIGHTS if reward == "dense" else SPARSE_WEIGHTS
        self.goal_switching = bool(goal_switching)
        self.switch_step = int(round(SWITCH_FRACTION * EPISODE_STEPS))

        self._box_id = self.model.body("box_0").id
        self._rod_id = self.model.body("push_rod").id
        self._tcp_id = self.model.body("tcp").id
        self._tip_site = self.model.site("rod_tip").id
        self._box_qpos = self.model.jnt_qposadr[self.model.joint("box_joint").id]
        self._box_qvel = self.model.jnt_dofadr[self.model.joint("box_joint").id]
        self._goal_mocap = int(self.model.body_mocapid[self.model.body("goal").id])

        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(28,), dtype=np.float64)
        mask = np.zeros(28, dtype=bool)
        mask[21:28] = True
        self.context_mask = mask

        self._ik_data = mujoco.MjData(self.model)
        # The initial box pose is fixed, so the initial arm configuration is too: solve it once.
        self.init_arm_qpos = self.solve_ik(BOX_INIT_POS + np.array([0.0, 0.0, TCP_ABOVE_BOX]), TCP_DOWN_QUAT)
        self._steps = 0
        self._energy = 0.0
        self._next_goal: tuple[np.ndarray, np.ndarray] | None = None
        self._action = np.empty(N_JOINTS)  # the clipped action of the current step
        self.segment_key = ("box_pushing", self.reward_type, self.goal_switching)  # envs sharing a segment hook
        # What the reward reads, as views of MjData rows (its buffers are never reallocated): box position and
        # orientation, goal position and orientation (mocap), rod tip, rod orientation, joint positions, velocities.
        data = self.data
        self._reward_views = (
            data.xpos[self._box_id],
            data.xquat[self._box_id],
            data.mocap_pos[self._goal_mocap],
            data.mocap_quat[self._goal_mocap],
            data.site_xpos[self._tip_site],
            data.xquat[self._rod_id],
            data.qpos[:N_JOINTS],
            data.qvel[:N_JOINTS],
        )
        self._last_step: tuple = ((0.0,) * 8, False, False)  # the last step's values, for _outputs

    # -- kinematics ---------------------------------------------------------------------------------------------------
    def solve_ik(
        self, tcp_pos: np.ndarray, tcp_quat: np.ndarray, q_init: np.ndarray | None = None, iters: int = 300
    ) -> np.ndarray:
        """Joint angles ``[7]`` (rad) placing the TCP at ``tcp_pos`` (m) with orientation ``tcp_quat`` (w x y z).

        Damped least squares on a scratch ``MjData`` (the env's state is untouched), clipped to the joint limits.
        """
        d = self._ik_data
        q = (IK_SEED if q_init is None else np.asarray(q_init, dtype=np.float64)).copy()
        jacp = np.zeros((3, self.model.nv))
        jacr = np.zeros((3, self.model.nv))
        err = np.zeros(6)
        neg = np.zeros(4)
        qerr = np.zeros(4)
        for _ in range(iters):
            d.qpos[:N_JOINTS] = q
            mujoco.mj_kinematics(self.model, d)
            mujoco.mj_comPos(self.model, d)
            err[:3] = tcp_pos - d.xpos[self._tcp_id]
            mujoco.mju_negQuat(neg, d.xquat[self._tcp_id])
            mujoco.mju_mulQuat(qerr, tcp_quat, neg)
            mujoco.mju_quat2Vel(err[3:], qerr, 1.0)
            if np.linalg.norm(err) < 1e-9:
                break
            mujoco.mj_jacBody(self.model, d, jacp, jacr, self._tcp_id)
            jac = np.vstack([jacp[:, :N_JOINTS], jacr[:, :N_JOINTS]])
            dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-6 * np.eye(6), err)
            q = np.clip(q + dq, Q_MIN, Q_MAX)
        return q

    # -- task quantities ----------------------------------------------------------------------------------------------
    @property
    def goal_pos(self) -> np.ndarray:
        """Goal position ``[3]`` (m), a view of the mocap body."""
        return self.data.mocap_pos[self._goal_mocap]

    @property
    def goal_quat(self) -> np.ndarray:
        """Goal orientation ``[4]`` (w x y z), a view of the mocap body."""
        return self.data.mocap_quat[self._goal_mocap]

    def set_goal(self, pos_xy: np.ndarray, theta: float) -> None:
        """Place the goal at ``pos_xy`` ``[2]`` (m), z = -0.01 m, rotated by ``theta`` (rad) about z."""
        self.data.mocap_pos[self._goal_mocap] = (pos_xy[0], pos_xy[1], GOAL_Z)
        self.data.mocap_quat[self._goal_mocap] = yaw_quat(theta)
        mujoco.mj_kinematics(self.model, self.data)

    def set_box_pose(self, pos: np.ndarray, quat: np.ndarray) -> None:
        """Place the box at ``pos`` ``[3]`` (m) with orientation ``quat`` ``[4]``, at rest (for constructed states)."""
        a, v = self._box_qpos, self._box_qvel
        self.data.qpos[a : a + 3] = pos
        self.data.qpos[a + 3 : a + 7] = quat
        self.data.qvel[v : v + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def box_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Box position ``[3]`` (m) and orientation ``[4]`` (copies)."""
        return self.data.xpos[self._box_id].copy(), self.data.xquat[self._box_id].copy()

    def rod_tip(self) -> np.ndarray:
        """Rod tip position ``[3]`` (m), a copy."""
        return self.data.site_xpos[self._tip_site].copy()

    def position_error(self) -> float:
        """||p_box - p_goal|| (m)."""
        return float(np.linalg.norm(self.data.xpos[self._box_id] - self.goal_pos))

    def rotation_error(self) -> float:
        """Rotation angle between box and goal (rad)."""
        return rotation_angle(self.data.xquat[self._box_id], self.goal_quat)

    def is_success(self) -> bool:
        """The success rule of D.2 on the current state."""
        return self.position_error() <= SUCCESS_POSITION and self.rotation_error() <= SUCCESS_ROTATION

    def reward_terms(self, action: np.ndarray, last: bool) -> dict[str, float]:
        """Signed reward contributions of D.2 for the current state after ``action`` ``[7]`` (in [-1, 1])."""
        return self._evaluate(np.asarray(action, dtype=np.float64), last)[0]

    def _evaluate(self, action: np.ndarray, last: bool) -> tuple[dict[str, float], float, float]:
        """(reward terms, position error in m, rotation error in rad) of the current state."""
        values = self._evaluate_values(action, last)
        return dict(zip(REWARD_TERMS, values[:6])), values[6], values[7]

    def _evaluate_values(self, action: np.ndarray, last: bool) -> tuple[float, ...]:
        """The reward terms of :data:`REWARD_TERMS` (in that order), then the position error (m) and rotation error
        (rad) of the current state; scalar math only, since this runs every env step."""
        box, box_q, goal, goal_q, tip, rod_q, joint_pos, joint_vel = self._reward_views
        d = box - goal
        pos_err = math.sqrt(float(d @ d))
        rot_err = 2.0 * math.acos(min(abs(float(box_q @ goal_q)), 1.0))
        d = box - tip
        rod_dist = math.sqrt(float(d @ d))
        # h_0 = (0, 1, 0, 0), so |h_rot . h_0| = |h_rot[1]|
        rod_rot = 2.0 / math.pi * math.acos(min(abs(float(rod_q[1])), 1.0))
        limit_err = joint_limit_error(joint_pos, joint_vel)
        energy = TORQUE_SCALE * TORQUE_SCALE * float(action @ action)
        w = self.weights
        goal_distance = goal_rotation = 0.0
        if self.reward_type == "dense" or last:
            goal_distance = -w["goal_distance"] * pos_err
            goal_rotation = -w["goal_rotation"] * rot_err / (2.0 * math.pi)
        return (
            -min(max(rod_dist, 0.05), 10.0),
            -min(max(rod_rot, 0.25), 2.0),
            -w["energy"] * energy,
            -limit_err,
            goal_distance,
            goal_rotation,
            pos_err,
            rot_err,
        )

    def _get_obs(self) -> np.ndarray:
        return np.concatenate(
            [
                self.data.qpos[:N_JOINTS],
                self.data.qvel[:N_JOINTS],
                self.data.xpos[self._box_id],
                self.data.xquat[self._box_id],
                self.goal_pos,
                self.goal_quat,
            ]
        )

    # -- gymnasium API ------------------------------------------------------------------------------------------------
    def _sample_goal(self) -> tuple[np.ndarray, float]:
        while True:
            xy = self.np_random.uniform(GOAL_LOW, GOAL_HIGH)
            if np.linalg.norm(xy - BOX_INIT_POS[:2]) >= MIN_GOAL_DISTANCE:
                break
        return xy, float(self.np_random.uniform(0.0, 2.0 * np.pi))

    def reset_model(self) -> np.ndarray:
        xy, theta = self._sample_goal()
        self._next_goal = None
        if self.goal_switching:
            delta = self.np_random.uniform(SWITCH_DELTA[0], SWITCH_DELTA[1], size=2)
            self._next_goal = (xy + delta, float(self.np_random.uniform(0.0, 2.0 * np.pi)))
        qpos = self.init_qpos.copy()
        qpos[:N_JOINTS] = self.init_arm_qpos
        qpos[self._box_qpos : self._box_qpos + 3] = BOX_INIT_POS
        qpos[self._box_qpos + 3 : self._box_qpos + 7] = BOX_INIT_QUAT
        self.set_goal(xy, theta)
        self.set_state(qpos, np.zeros(self.model.nv))
        self._steps = 0
        self._energy = 0.0
        return self._get_obs()

    def step(self, action: np.ndarray):
        reward = self.segment_step(np.asarray(action, dtype=np.float64))
        obs, info, terminated, truncated = self.segment_outputs()
        return obs, reward, terminated, truncated, info

    def segment_step(self, action: np.ndarray) -> float:
        """The first half of :meth:`step` (what the segment hook calls per env step): the env step with a float64
        ``action`` ``[7]``, without its observation and info (:meth:`segment_outputs`, the second half, builds them
        once per segment); returns the reward."""
        a = _clip(action, -1.0, 1.0, self._action)
        self.do_simulation(a)
        self._steps += 1
        last = self._steps >= EPISODE_STEPS
        values = self._evaluate_values(a, last)
        rod_distance, rod_rotation, energy, joint_limit, goal_distance, goal_rotation = values[:6]
        reward = rod_distance + rod_rotation + energy + joint_limit + goal_distance + goal_rotation
        self._energy += TORQUE_SCALE * TORQUE_SCALE * float(a @ a)
        switched = self._next_goal is not None and self._steps == self.switch_step
        if switched:
            self.set_goal(*self._next_goal)
        self._last_step = (values, last, switched)
        return reward

    def segment_outputs(self) -> tuple[np.ndarray, dict[str, Any], bool, bool]:
        """(observation, info, terminated, truncated) of the last :meth:`segment_step` (module docstring)."""
        values, last, switched = self._last_step
        pos_err, rot_err = values[6], values[7]
        info: dict[str, Any] = {
            "reward_terms": dict(zip(REWARD_TERMS, values[:6])),
            "success": pos_err <= SUCCESS_POSITION and rot_err <= SUCCESS_ROTATION,
            "position_error": pos_err,
            "rotation_error": rot_err,
            "goal_switched": switched,
        }
        if last:
            info["episode_metrics"] = {
                "final_position_error": pos_err,
                "final_rotation_error": rot_err,
                "episode_energy": self._energy,
            }
        return self._get_obs(), info, False, last

    @classmethod
    def segment_hook(cls, tasks: list[BoxPushingEnv]) -> BoxPushingSegments:
        """The segment hook of ``tasks`` (mp_task contract): :class:`BoxPushingSegments`."""
        return BoxPushingSegments(tasks)


class BoxPushingSegments:
    """The segment hook of M box pushing envs (:mod:`mp3rl.envs.segment_batch`): per env step each env's
    :meth:`BoxPushingEnv.step` without its observation and info (one env at a time: the contact physics of each
    step dwarfs the reward's Python here), which are built once, at the segment's end. The commands come in a
    buffer ``ctrl`` ``[M, 7]`` (the step clips them into the env's own action buffer); one env hands MuJoCo's joint
    position / velocity views as its measured state, M envs buffers that each env step fills
    (:func:`~mp3rl.envs.segment_batch.state_arrays`).

    Args:
        tasks: the M envs.
    """

    def __init__(self, tasks: list[BoxPushingEnv]):
        self.tasks = list(tasks)
        self.pos, self.vel, self._live = state_arrays(self.tasks)
        self.ctrl = np.zeros((len(self.tasks), N_JOINTS))
        self._rewards: list[np.ndarray] = []  # per env, its reward record row [capacity]
        # per env: its step, its command row, its state rows (MuJoCo's views themselves where live), MuJoCo's views
        views = [task.mp_state() for task in self.tasks]
        rows = [views[0]] if self._live else list(zip(self.pos, self.vel))
        self._refs = [
            (task.segment_step, ctrl_row, *state_rows, *view)
            for task, ctrl_row, state_rows, view in zip(self.tasks, self.ctrl, rows, views)
        ]

    def begin(self, length: int, actions: np.ndarray, rewards: np.ndarray) -> None:
        """Before a segment: the engine's reward record ``[M, >= length]``, and the start state into the buffers."""
        self._rewards = list(rewards)
        if not self._live:
            for _, _, pos, vel, joint_pos, joint_vel in self._refs:
                pos[...] = joint_pos
                vel[...] = joint_vel

    def step(self, i: int, active: list[int]) -> tuple:
        """Env step ``i`` of the envs in ``active`` with their rows of ``ctrl``; writes the rewards ``rewards[:, i]``
        and (buffers) the joint positions / velocities. No episode ends inside a segment."""
        refs, rewards = self._refs, self._rewards
        for j in active:
            advance, command, pos, vel, joint_pos, joint_vel = refs[j]
            rewards[j][i] = advance(command)
            if pos is not joint_pos:  # buffers (M envs), not MuJoCo's arrays
                pos[...] = joint_pos
                vel[...] = joint_vel
        return ()

    def end(self, lengths: list[int]) -> list[tuple]:
        """(observation, info, terminated, truncated) of each env's last step."""
        return [task.segment_outputs() for task in self.tasks]


# MP settings (Table 2 of the paper; the authors' code where the table is silent; docs/deviations.md 4.4, 4.9):
#  * black-box (MP3-BB): the table gives ProMP with 5 basis functions and 1 zero basis, and no weight scale
#    ("n.a."). The ProMP's other values are fancy_gym's box-pushing ProMP (paper-era registry, 2023-05, and
#    ``box_pushing/mp_wrapper.py``): weights_scale 1 (MP_PyTorch's default) and basis_bandwidth_factor 2
#    (``mp_by_type["promp"]``). The common values are the authors' MP3-era black-box ProDMP setting (4 basis
#    functions there): bandwidth 3, alpha_phase 3, weights and goal scaled by 0.3, auto-scaled basis; they
#    serve mp="prodmp" / "dmp" (the code's ProDMP black-box is mp="prodmp", mp_config={"num_basis": 4}).
#  * replanning (MP3): ProDMP, 4 basis functions (the code uses 5: override mp={"num_basis": 5}), 0 zero basis,
#    k = 25; the code's max_planning_times 4 is T / k at k = 25, so no plan limit here gives the same 4 plans
#    and keeps other k meaningful (Figure 7's ablation, k = 1 ... 100). The ProDMP's alpha = 10 and phase tau = 1.5 s (``mp_by_type["prodmp"]``) are
#    fancy_gym's ProDMP registry defaults, which its box-pushing replanning ids inherit (``_BB_DEFAULTS["ProDMP"]``,
#    the same in the paper-era registry); the paper gives neither. The new plan starts from the measured state (the paper's
#    appendix B); the code's condition_on_desired is segment={"condition_on_desired": True}, which then also puts
#    the desired state at t_b into the observation. The goal is learned: appendix A counts (N + 1) x DoF replanning
#    parameters and N = 0 means "only the goal basis" (the code's disable_goal would leave N = 0 with nothing to
#    learn; it stays reachable as mp_config={"disable_goal": True}).
_CONTROLLER = {"type": "pd", "p_gains": PD_P_GAINS, "d_gains": PD_D_GAINS}
_MP_DEFAULTS = {
    "black_box": {
        "mp": {
            "num_basis": 5,
            "num_basis_zero_start": 1,
            "basis_bandwidth_factor": 3.0,
            "alpha_phase": 3.0,
            "weights_scale": 0.3,
            "goal_scale": 0.3,
            "auto_scale_basis": True,
        },
        "mp_by_type": {"promp": {"weights_scale": 1.0, "basis_bandwidth_factor": 2.0}},
        "controller": _CONTROLLER,
        "segment": {},
    },
    "replan": {
        "mp": {
            "num_basis": 4,
            "num_basis_zero_start": 0,
            "basis_bandwidth_factor": 3.0,
            "alpha_phase": 3.0,
            "weights_scale": 0.3,
            "goal_scale": 0.3,
            "auto_scale_basis": True,
        },
        "mp_by_type": {"prodmp": {"alpha": 10.0, "tau": 1.5}},
        "controller": _CONTROLLER,
        "segment": {"max_plans": None, "condition_on_desired": False},
    },
}

register_catalog_tasks("mp3rl.envs.tasks.box_pushing:BoxPushingEnv", _MP_DEFAULTS)  # T and k: the CATALOG's
