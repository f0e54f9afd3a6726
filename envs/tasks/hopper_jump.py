"""Hopper Jump (paper appendix D.3): jump as high as possible and land on a goal point; non-Markovian and step rewards.

Ids: ``mp3rl/HopperJump-v0`` has the paper's non-Markovian reward (fancy_gym calls it ``HopperJumpSparse-v0``);
``mp3rl/HopperJumpStepReward-v0`` the step-based reward designed for PPO (fancy_gym's ``HopperJump-v0``).

Facts (paper D.3; the authors' fancy_gym ``HopperJumpEnv`` where the paper is silent, marked "code"):

* Episode: T = 250 env steps; dt = 0.008 s = 0.002 s physics (RK4) x frame skip 4. Never terminates early (code:
  ``terminate_when_unhealthy=False``).
* Hopper: gymnasium's Hopper (3 hinge joints thigh / leg / foot, gear-200 motors, action in [-1, 1]^3). Initial
  state (code): torso height qpos[1] = 1.5 m (0.25 m above the model's rest height), and the joint angles
  theta (thigh) ~ U[-0.5, 0], gamma (leg) ~ U[-0.2, 0], phi (foot) ~ U[0, 0.785] rad (paper's context ranges);
  zero velocity.
* Goal: landing point (x, 0, 0) with x ~ U[0.3, 1.35] m (paper).
* Tracking controller of the MP variants: PD on the torque action, p = 1.0, d = 0.1 (code's default).
* Height h_t: z of the torso's centre of mass (code; the torso frame origin is its capsule's centre of mass).
  h_max: the maximum over the steps of the episode (measured after each step; the initial state is not counted).
* Foot: the heel site ``foot_site`` (bottom of the foot capsule under the ankle). Landing contact (code's
  bookkeeping): the first step with foot-floor contact after the foot has touched the floor once and then left it;
  p_foot,contact is the heel position at that step. If the hopper never lands, R_cdist = 5 m (code).
* Healthy (gymnasium Hopper, paper's modified ranges): torso z = qpos[1] >= 0.5 m, no angle bound, and every entry
  of (qpos[2:], qvel) inside (-100, 100).

Rewards (tau_t = 1e-3 sum_i a_t,i^2):

* non-Markovian: r_t = -tau_t for t < T and r_T = -tau_T + 10 h_max - 3 R_gdist - 2 R_cdist + 2 [healthy_T],
  R_gdist = ||p_foot,T - p_goal||, R_cdist = ||p_foot,contact - p_goal||.
* step-based: r_t = -tau_t + 3 h_t - 3 ||p_foot,t - p_goal|| + 1 [healthy_t].

The paper prints the distance terms with a plus sign and no weights, which would reward landing far from the goal;
the code's signed weights (-3 and -2, step-based -3) are used and are constructor arguments. ``info["reward_terms"]``
holds the signed contributions (they sum to the reward): ``action_cost``, ``height``, ``goal_distance``,
``contact_distance``, ``healthy``. No success rule in the paper (no ``info["success"]``);
``info["episode_metrics"]`` at the last step: ``max_height`` (m), ``goal_distance`` (m, heel to goal at T),
``contact_distance`` (m, heel to goal at landing; 5 if it never landed) and ``landed`` (1.0 / 0.0).

Observation (float64, 16 entries), index by index (gym Hopper's with the x position kept, plus the goal; code):

====== ===================================================== =========
index  entry                                                 context
====== ===================================================== =========
0      rootx: torso x (m)                                    no
1      rootz: torso z (m)                                    no
2      rooty: torso pitch (rad)                              no
3      thigh joint angle theta (rad)                         **yes**
4      leg joint angle gamma (rad)                           **yes**
5      foot joint angle phi (rad)                            **yes**
6-11   qvel of the six joints above, clipped to [-10, 10]    no
12-14  p_foot - p_goal, x y z (m)                            no
15     goal x (m)                                            **yes**
====== ===================================================== =========

The black-box context is the initial joint angles and the goal x, indices 3, 4, 5, 15 (paper D.3).

MP variants: ``mp3rl.envs.make("mp3rl/HopperJump-v0", mp="promp")`` is Table 4's MP3-BB (ProMP, 5 basis + 1 zero
basis per joint: 15 parameters, k = T = 250); ``replan_every=k`` gives a replanning variant (not in the paper).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from mp3rl.envs.registry import catalog_horizon, register_catalog_tasks
from mp3rl.envs.tasks.mujoco_base import MujocoTaskEnv

EPISODE_STEPS = catalog_horizon("mp3rl.envs.tasks.hopper_jump:HopperJumpEnv")
FRAME_SKIP = 4
INIT_TORSO_Z = 1.5  # m (code)
INIT_ANGLE_LOW = np.array([-0.5, -0.2, 0.0])  # theta, gamma, phi (rad)
INIT_ANGLE_HIGH = np.array([0.0, 0.0, 0.785])
GOAL_X_RANGE = (0.3, 1.35)
CTRL_COST_WEIGHT = 1e-3
HEALTHY_Z_MIN = 0.5
HEALTHY_STATE_BOUND = 100.0
NO_LANDING_DISTANCE = 5.0  # m, R_cdist when the hopper never lands (code)
OBS_VEL_CLIP = 10.0
PD_P_GAIN = 1.0
PD_D_GAIN = 0.1


class HopperJumpEnv(MujocoTaskEnv):
    """Hopper Jump (paper D.3).

    Args:
        reward: ``"non_markovian"`` (episode reward at T) or ``"step"`` (per-step reward for step-based RL).
        height_weight: weight of the height term (10 non-Markovian on h_max, 3 step-based on h_t).
        goal_distance_weight: weight of the heel-to-goal distance (3 in both).
        contact_distance_weight: weight of the landing distance (2 non-Markovian; unused step-based).
        healthy_reward: reward while healthy (2 at T non-Markovian, 1 per step step-based).
        render_mode: ``None`` or ``"rgb_array"``.
    """

    REWARDS = ("non_markovian", "step")

    def __init__(
        self,
        reward: str = "non_markovian",
        height_weight: float | None = None,
        goal_distance_weight: float = 3.0,
        contact_distance_weight: float = 2.0,
        healthy_reward: float | None = None,
        render_mode: str | None = None,
    ) -> None:
        if reward not in self.REWARDS:
            raise ValueError(f"reward must be one of {self.REWARDS}, got {reward!r}")
        super().__init__("hopper_jump.xml", frame_skip=FRAME_SKIP, mp_qpos_idx=slice(3, 6), render_mode=render_mode)
        self.reward_type = reward
        markov = reward == "step"
        self.height_weight = (3.0 if markov else 10.0) if height_weight is None else float(height_weight)
        self.healthy_reward = (1.0 if markov else 2.0) if healthy_reward is None else float(healthy_reward)
        self.goal_distance_weight = float(goal_distance_weight)
        self.contact_distance_weight = float(contact_distance_weight)

        self._torso_id = self.model.body("torso").id
        self._foot_site = self.model.site("foot_site").id
        self._floor_geom = self.model.geom("floor").id
        self._foot_geom = self.model.geom("foot_geom").id
        self._contact_pair = [self._floor_geom, self._foot_geom]
        self._contact_pair_swapped = [self._foot_geom, self._floor_geom]
        self._goal_mocap = int(self.model.body_mocapid[self.model.body("goal").id])
        self.init_qpos[1] = INIT_TORSO_Z

        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(16,), dtype=np.float64)
        mask = np.zeros(16, dtype=bool)
        mask[[3, 4, 5, 15]] = True
        self.context_mask = mask

        self.goal = np.zeros(3)
        self._steps = 0
        self.max_height = 0.0
        self._touched = False  # foot touched the floor at least once
        self._left = False  # ... and then left it
        self.contact_distance: float | None = None  # heel-goal distance at the landing step

    # -- task quantities ----------------------------------------------------------------------------------------------
    def torso_height(self) -> float:
        """z of the torso's centre of mass (m)."""
        return float(self.data.xipos[self._torso_id, 2])

    def foot_position(self) -> np.ndarray:
        """Heel site position ``[3]`` (m), a copy."""
        return self.data.site_xpos[self._foot_site].copy()

    def foot_floor_contact(self) -> bool:
        """Whether the foot capsule touches the floor (contacts of the last physics step)."""
        n = self.data.ncon
        if n == 0:
            return False
        pairs = self.data.contact.geom[:n].tolist()  # a handful of contacts: list search beats numpy masks
        return self._contact_pair in pairs or self._contact_pair_swapped in pairs

    def is_healthy(self) -> bool:
        """gymnasium Hopper's health test with z >= 0.5 m and no angle bound."""
        data = self.data
        return bool(
            data.qpos[1] >= HEALTHY_Z_MIN
            and np.abs(data.qpos[2:]).max() < HEALTHY_STATE_BOUND
            and np.abs(data.qvel).max() < HEALTHY_STATE_BOUND
        )

    def set_goal_x(self, x: float) -> None:
        """Put the goal landing point at (x, 0, 0)."""
        self.goal = np.array([float(x), 0.0, 0.0])
        self.data.mocap_pos[self._goal_mocap] = self.goal
        mujoco.mj_kinematics(self.model, self.data)

    def _get_obs(self) -> np.ndarray:
        return np.concatenate(
            [
                self.data.qpos,
                np.clip(self.data.qvel, -OBS_VEL_CLIP, OBS_VEL_CLIP),
                self.data.site_xpos[self._foot_site] - self.goal,
                self.goal[:1],
            ]
        )

    # -- gymnasium API ------------------------------------------------------------------------------------------------
    def reset_model(self) -> np.ndarray:
        self.set_goal_x(self.np_random.uniform(*GOAL_X_RANGE))
        qpos = self.init_qpos.copy()
        qpos[3:6] += self.np_random.uniform(INIT_ANGLE_LOW, INIT_ANGLE_HIGH)
        self.set_state(qpos, np.zeros(self.model.nv))
        self._steps = 0
        self.max_height = 0.0
        self._touched = self._left = False
        self.contact_distance = None
        return self._get_obs()

    def _update_contact_bookkeeping(self, goal_dist: float) -> None:
        if self.contact_distance is not None:
            return
        contact = self.foot_floor_contact()
        if not self._touched:
            self._touched = contact
        elif not self._left:
            self._left = not contact
        elif contact:
            self.contact_distance = goal_dist

    def step(self, action: np.ndarray):
        a = np.asarray(action, dtype=np.float64)
        self.do_simulation(a)
        self._steps += 1
        last = self._steps >= EPISODE_STEPS

        height = self.torso_height()
        self.max_height = max(self.max_height, height)
        goal_dist = float(np.linalg.norm(self.data.site_xpos[self._foot_site] - self.goal))
        self._update_contact_bookkeeping(goal_dist)
        contact_dist = NO_LANDING_DISTANCE if self.contact_distance is None else self.contact_distance
        healthy = self.is_healthy()

        terms = {
            "action_cost": -CTRL_COST_WEIGHT * float(np.dot(a, a)),
            "height": 0.0,
            "goal_distance": 0.0,
            "contact_distance": 0.0,
            "healthy": 0.0,
        }
        if self.reward_type == "step":
            terms["height"] = self.height_weight * height
            terms["goal_distance"] = -self.goal_distance_weight * goal_dist
            terms["healthy"] = self.healthy_reward * healthy
        elif last:
            terms["height"] = self.height_weight * self.max_height
            terms["goal_distance"] = -self.goal_distance_weight * goal_dist
            terms["contact_distance"] = -self.contact_distance_weight * contact_dist
            terms["healthy"] = self.healthy_reward * healthy
        reward = float(sum(terms.values()))

        info: dict[str, Any] = {
            "reward_terms": terms,
            "height": height,
            "max_height": self.max_height,
            "goal_distance": goal_dist,
            "healthy": healthy,
        }
        if last:
            info["episode_metrics"] = {
                "max_height": self.max_height,
                "goal_distance": goal_dist,
                "contact_distance": contact_dist,
                "landed": float(self.contact_distance is not None),
            }
        return self._get_obs(), reward, False, last, info


# Table 4 (MP3-BB): 5 basis functions per joint (15 weights, D.3) and 1 zero basis; fancy_gym's HopperJump ProMP is
# its default ProMP (linear phase, zero-start RBF basis, bandwidth 3) with PD p = 1.0, d = 0.1.
_CONTROLLER = {"type": "pd", "p_gains": PD_P_GAIN, "d_gains": PD_D_GAIN}
_MP_DEFAULTS = {
    "black_box": {"mp": {"num_basis": 5, "num_basis_zero_start": 1}, "controller": _CONTROLLER, "segment": {}},
    # The paper runs no replanning on this task; this setting only serves `make(..., replan_every=k)`.
    "replan": {"mp": {"num_basis": 5}, "controller": _CONTROLLER, "segment": {}},
}

register_catalog_tasks("mp3rl.envs.tasks.hopper_jump:HopperJumpEnv", _MP_DEFAULTS)  # T and k: the CATALOG's
