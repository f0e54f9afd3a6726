"""Beer Pong (paper appendix D.4): a 7-DoF WAM throws a ball into a cup placed anywhere on a big table.

Scene: ``assets/beer_pong.xml`` (robot on a pedestal at the origin facing -y, table x in [-1.5, 1.5] m,
y in [-4.3, -1.3] m, top at z = 0.8 m, cup and ball geometry documented there).

Facts (paper D.4 and table 5; the authors' fancy_gym ``BeerPongEnv`` where the paper is silent):

* Episode: T = 300 env steps; dt = 0.01 s = 0.005 s physics x frame skip 2. No early termination.
* Action (step-based): motor commands a in [-1, 1]^7 (torque = gear * command, gears 150, 200, 50, 60, 5, 5, 2 N m).
  Gravity (and Coriolis) compensation is added inside the env at every physics step, as the authors do:
  ctrl = clip(a + qfrc_bias / gear, -1, 1) (MuJoCo does the clip: the motors are ctrl-limited).
* Tracking controller of the MP variant: PD on the command, p = [1.5, 5, 2.55, 3, 2, 2, 1.25],
  d = [0.0233, 0.1, 0.0625, 0.08, 0.03, 0.03, 0.0125].
* Initial arm state q = [0, 1.35, 0, 1.18, 0, -0.786, -1.59] rad at rest (the authors'); the ball sits in the hand.
* Ball release: the ball is carried with the hand (position and velocity of the hand's "ball_hold" site) during the
  first ceil(B / dt) env steps, then flies freely. B is the release time in s: 0.62 s for the step-based env (the
  authors' fixed release step 62), and for the MP variant the learned trajectory duration tau (set through the
  segment wrapper's ``on_plan`` hook: paper D.4, "the duration of the throwing trajectory, i.e. the ball release
  time"). MP parameters: ProMP with 2 basis functions + 2 zero basis at the start per joint, plus tau = 15.
* Context: cup position x in [-1.42, 1.42] m, y in [-4.05, -1.25] m on the table (uniform).
* Reward (D.4), with tau_t = (1/K) sum_i a_t,i^2 (K = 7, the agent's commands a, without the compensation):
  t < T: r_t = -1e-2 tau_t.  t = T: r_T = R_task + R_release with tau = mean_t tau_t over the episode, and with
  D_top = min_t ||p_top - p_b,t||^2, D_T = ||p_bottom - p_b,T||^2, D_k = ||p_bottom - p_b,k||^2:
  cond. 1 (the ball touched the floor before the table): R_task = -4 - D_top - 0.5 D_T - 2 D_k - 1e-4 tau
  cond. 2 (not in the cup, no table contact):            R_task = -4 - D_top - 0.5 D_T - 1e-4 tau
  cond. 3 (not in the cup, table contact):               R_task = -2 - D_top - 0.5 D_T - 1e-4 tau
  cond. 4 (ball in the cup):                             R_task = -D_T - 1e-4 tau
  R_release = -30 - 10 (B - 0.1)^2 if B < 0.1 s, -30 - 10 (B - 1)^2 if B > 1 s, else 0.
  p_top / p_bottom: sites "cup_top" (rim centre) and "cup_bottom" (inner bottom centre); p_b,k: the contact point of
  the ball's first floor contact. min_t runs over the states after each env step t = 1..T.
  Where the authors' code differs, the paper is followed: it measures the floor-contact term to the cup top (paper:
  bottom), counts contacts with the cup's outside and the wall as "table contact" (paper: the table only), and its
  final action cost uses the last step's torques only (paper: the mean over the rollout).
* Contacts (``data.contact`` with geom ids, after every physics step once the ball is released): table, floor
  (first, before any table contact: cond. 1), cup bottom (the ball enters the cup). "In the cup" = the ball has touched
  the cup's inner bottom and, since then, nothing but cup geoms (a ball that bounces out and touches the table,
  floor or wall is out again).
* Success: the ball is in the cup at T.

Observation (float64), index by index (paper D.4's list):

====== ================================================ =========
index  entry                                            context
====== ================================================ =========
0-6    cos(q_1..q_7)                                    no
7-13   sin(q_1..q_7)                                    no
14-20  joint velocities (rad/s)                         no
21-23  p_ball - p_bottom, x y z (m)                     no
24-26  p_ball - p_top, x y z (m)                        no
27-28  cup position x, y (m)                            **yes**
29     env steps taken so far, 0..300                   no
====== ================================================ =========

``info``: ``reward_terms`` (``action_cost`` = -1e-2 tau_t for t < T; at T ``offset`` (-4 / -2 / 0),
``min_top_distance``, ``final_bottom_distance``, ``floor_contact_distance``, ``mean_action_cost``,
``release_time_penalty``; they sum to the reward), ``success``, ``condition`` (1-4 at T, else 0), ``ball_released``,
and at T ``episode_metrics``: ``ball_in_cup``, ``table_contact``, ``floor_contact_first``, ``final_bottom_distance``
(m), ``min_top_distance`` (m), ``release_time`` (s).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from mp3rl.envs.registry import catalog_horizon, register_catalog_tasks
from mp3rl.envs.tasks.mujoco_base import MujocoTaskEnv, contacts_of

EPISODE_STEPS = catalog_horizon("mp3rl.envs.tasks.beer_pong:BeerPongEnv")
FRAME_SKIP = 2
NUM_DOF = 7
PD_P_GAINS = [1.5, 5.0, 2.55, 3.0, 2.0, 2.0, 1.25]
PD_D_GAINS = [0.02333333, 0.1, 0.0625, 0.08, 0.03, 0.03, 0.0125]
INIT_QPOS = np.array([0.0, 1.35, 0.0, 1.18, 0.0, -0.786, -1.59])
CUP_X_RANGE = (-1.42, 1.42)
CUP_Y_RANGE = (-4.05, -1.25)
STEP_BASED_RELEASE_TIME = 0.62  # s: the authors' fixed release step 62 at dt = 0.01 s
RELEASE_TIME_BOUNDS = (0.1, 1.0)  # s: B_min, B_max of R_release
RELEASE_PENALTY_OFFSET = 30.0
RELEASE_PENALTY_WEIGHT = 10.0
STEP_ACTION_COST_WEIGHT = 1e-2  # alpha_t
FINAL_ACTION_COST_WEIGHT = 1e-4  # alpha_T
# Learned release time tau: wide bounds so that R_release (not a clip) keeps B in [0.1, 1] s.
MP_TAU_BOUND = (0.02, 2.0)


def release_time_penalty(release_time: float) -> float:
    """R_release of D.4 for the release time B (s)."""
    low, high = RELEASE_TIME_BOUNDS
    if release_time < low:
        return -RELEASE_PENALTY_OFFSET - RELEASE_PENALTY_WEIGHT * (release_time - low) ** 2
    if release_time > high:
        return -RELEASE_PENALTY_OFFSET - RELEASE_PENALTY_WEIGHT * (release_time - high) ** 2
    return 0.0


class BeerPongEnv(MujocoTaskEnv):
    """Beer pong with the 7-DoF WAM (paper D.4).

    Args:
        render_mode: ``None`` or ``"rgb_array"``.
    """

    def __init__(self, render_mode: str | None = None) -> None:
        super().__init__("beer_pong.xml", frame_skip=FRAME_SKIP, mp_qpos_idx=slice(0, NUM_DOF), render_mode=render_mode)
        m = self.model
        geom = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        self._ball_geom = geom("ball")
        self._table_geom = geom("table")
        self._floor_geom = geom("floor")
        self._cup_bottom_geom = geom("cup_bottom")
        self._cup_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "cup")
        self._cup_geoms = frozenset(int(i) for i in np.flatnonzero(m.geom_bodyid == self._cup_body))
        self._ball_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "ball")
        self._hold_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool/ball_hold")
        self._top_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "cup_top")
        self._bottom_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "cup_bottom")
        ball_joint = m.body_jntadr[self._ball_body]
        qadr, vadr = int(m.jnt_qposadr[ball_joint]), int(m.jnt_dofadr[ball_joint])
        self._ball_qpos = slice(qadr, qadr + 3)
        self._ball_quat = slice(qadr + 3, qadr + 7)
        self._ball_qvel = slice(vadr, vadr + 3)
        self._ball_qvel_ang = slice(vadr + 3, vadr + 6)
        self._gear = m.actuator_gear[:, 0].copy()

        obs_dim = 3 * NUM_DOF + 3 + 3 + 2 + 1
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        mask = np.zeros(obs_dim, dtype=bool)
        mask[27:29] = True
        self.context_mask = mask

        self.release_time = STEP_BASED_RELEASE_TIME
        self._site_vel = np.zeros(6)
        self._reset_episode_state()

    # -- episode bookkeeping -----------------------------------------------------------------------------------------
    def _reset_episode_state(self) -> None:
        self._steps = 0
        self._released = False
        self._table_contact = False
        self._floor_first = False
        self._floor_contact_pos: np.ndarray | None = None
        self._in_cup = False
        self._min_top_dist_sq = np.inf
        self._tau_sum = 0.0

    @property
    def release_step(self) -> int:
        """Env steps during which the ball is carried: ceil(B / dt)."""
        return int(np.ceil(self.release_time / self.dt - 1e-9))

    def set_release_time(self, release_time: float) -> None:
        """Set the release time B (s) of the current episode (``reset`` restores the step-based 0.62 s)."""
        release_time = float(release_time)
        if not np.isfinite(release_time) or release_time < 0.0:
            raise ValueError(f"release_time must be a finite number of seconds >= 0, got {release_time!r}")
        self.release_time = release_time

    def on_plan(self, tau: float, delay: float, pos: np.ndarray, vel: np.ndarray) -> None:
        """Segment-wrapper hook: the learned trajectory duration ``tau`` (s) is the release time B (D.4).

        Only the plan made at the episode start sets it (the paper's black-box setting has only that one); later
        plans of a replanning variant (not in the paper) leave the release time alone.
        """
        if self._steps == 0:
            self.set_release_time(tau)

    # -- constructed states (tests) ------------------------------------------------------------------------------------
    def set_cup_position(self, xy: np.ndarray) -> None:
        """Put the cup at ``xy`` [2] (m) on the table."""
        self.model.body_pos[self._cup_body, :2] = xy
        mujoco.mj_forward(self.model, self.data)

    def set_ball_state(self, pos: np.ndarray, vel: np.ndarray) -> None:
        """Place the (released) ball at ``pos`` [3] (m) with velocity ``vel`` [3] (m/s), no spin."""
        qpos, qvel = self.data.qpos.copy(), self.data.qvel.copy()
        qpos[self._ball_qpos] = pos
        qpos[self._ball_quat] = (1.0, 0.0, 0.0, 0.0)
        qvel[self._ball_qvel] = vel
        qvel[self._ball_qvel_ang] = 0.0
        self.set_state(qpos, qvel)

    def ball_position(self) -> np.ndarray:
        return self.data.qpos[self._ball_qpos].copy()

    def cup_top(self) -> np.ndarray:
        return self.data.site_xpos[self._top_site].copy()

    def cup_bottom(self) -> np.ndarray:
        return self.data.site_xpos[self._bottom_site].copy()

    # -- simulation ----------------------------------------------------------------------------------------------------
    def _carry_ball(self) -> None:
        """Put the ball on the hand: hold-site position and linear velocity, extrapolated over the last physics step.

        After ``mj_step`` the site quantities are those of the state before the integration; one Euler step with the
        site's velocity brings the position to the current time.
        """
        m, d = self.model, self.data
        mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, self._hold_site, self._site_vel, 0)
        lin = self._site_vel[3:]
        d.qpos[self._ball_qpos] = d.site_xpos[self._hold_site] + lin * m.opt.timestep
        d.qpos[self._ball_quat] = (1.0, 0.0, 0.0, 0.0)
        d.qvel[self._ball_qvel] = lin
        d.qvel[self._ball_qvel_ang] = 0.0

    def _check_contacts(self) -> None:
        for other, c in contacts_of(self.data, self._ball_geom):
            if other == self._cup_bottom_geom:
                self._in_cup = True
            elif other in self._cup_geoms:
                continue
            else:
                self._in_cup = False  # touched something outside the cup: not (or no longer) in it
                if other == self._table_geom:
                    self._table_contact = True
                elif other == self._floor_geom and not self._table_contact and not self._floor_first:
                    self._floor_first = True
                    self._floor_contact_pos = np.array(c.pos)

    def _get_obs(self) -> np.ndarray:
        d = self.data
        obs = np.empty(self.observation_space.shape[0])
        q = d.qpos[:NUM_DOF]
        ball = d.qpos[self._ball_qpos]
        np.cos(q, out=obs[0:7])
        np.sin(q, out=obs[7:14])
        obs[14:21] = d.qvel[:NUM_DOF]
        np.subtract(ball, d.site_xpos[self._bottom_site], out=obs[21:24])
        np.subtract(ball, d.site_xpos[self._top_site], out=obs[24:27])
        obs[27:29] = self.model.body_pos[self._cup_body, :2]
        obs[29] = self._steps
        return obs

    # -- gymnasium API -----------------------------------------------------------------------------------------------
    def reset_model(self) -> np.ndarray:
        cup_xy = self.np_random.uniform([CUP_X_RANGE[0], CUP_Y_RANGE[0]], [CUP_X_RANGE[1], CUP_Y_RANGE[1]])
        self._reset_episode_state()
        self.release_time = STEP_BASED_RELEASE_TIME
        self.model.body_pos[self._cup_body, :2] = cup_xy
        qpos = self.init_qpos.copy()
        qpos[:NUM_DOF] = INIT_QPOS
        self.set_state(qpos, np.zeros_like(self.init_qvel))
        self._carry_ball()  # at rest: the site velocity is zero, so this is the hold position
        mujoco.mj_forward(self.model, self.data)
        return self._get_obs()

    def step(self, action: np.ndarray):
        if self._steps >= EPISODE_STEPS:
            raise RuntimeError(f"step() called after the episode's {EPISODE_STEPS} steps; call reset()")
        m, d = self.model, self.data
        action = np.asarray(action, dtype=np.float64)
        carried = self._steps < self.release_step
        # Once the ball touched the floor first, cond. 1 holds whatever else it touches: contacts are settled.
        watch_contacts = not carried and not self._floor_first
        for _ in range(self.frame_skip):
            # MuJoCo clamps ctrl to ctrlrange [-1, 1] (ctrllimited): no clip needed here.
            np.divide(d.qfrc_bias[:NUM_DOF], self._gear, out=d.ctrl)
            d.ctrl += action
            mujoco.mj_step(m, d)
            if carried:
                self._carry_ball()
            elif watch_contacts and d.ncon:
                self._check_contacts()
        self._released = not carried
        self._steps += 1
        last = self._steps >= EPISODE_STEPS

        tau_t = float(action @ action) / NUM_DOF
        self._tau_sum += tau_t
        ball = d.qpos[self._ball_qpos]
        gap = d.site_xpos[self._top_site] - ball
        self._min_top_dist_sq = min(self._min_top_dist_sq, float(gap @ gap))

        info: dict[str, Any] = {"ball_released": self._released, "condition": 0}
        if not last:
            terms = {"action_cost": -STEP_ACTION_COST_WEIGHT * tau_t}
            info.update(reward_terms=terms, success=False)
            return self._get_obs(), terms["action_cost"], False, False, info

        terms, condition = self._final_reward()
        info.update(reward_terms=terms, success=condition == 4, condition=condition)
        bottom_gap = d.site_xpos[self._bottom_site] - ball
        info["episode_metrics"] = {
            "ball_in_cup": float(condition == 4),
            "table_contact": float(self._table_contact),
            "floor_contact_first": float(self._floor_first),
            "final_bottom_distance": float(np.sqrt(bottom_gap @ bottom_gap)),
            "min_top_distance": float(np.sqrt(self._min_top_dist_sq)),
            "release_time": self.release_time,
        }
        return self._get_obs(), float(sum(terms.values())), False, True, info

    def _final_reward(self) -> tuple[dict[str, float], int]:
        """R_task + R_release of D.4 at t = T, as signed terms, and the condition (1-4)."""
        d = self.data
        ball = d.qpos[self._ball_qpos]
        bottom = d.site_xpos[self._bottom_site]
        final_sq = float((bottom - ball) @ (bottom - ball))
        terms = {
            "offset": 0.0,
            "min_top_distance": 0.0,
            "final_bottom_distance": 0.0,
            "floor_contact_distance": 0.0,
            "mean_action_cost": -FINAL_ACTION_COST_WEIGHT * self._tau_sum / self._steps,
            "release_time_penalty": release_time_penalty(self.release_time),
        }
        if self._floor_first:
            condition = 1
            floor_gap = bottom - self._floor_contact_pos
            terms["floor_contact_distance"] = -2.0 * float(floor_gap @ floor_gap)
        elif self._in_cup:
            condition = 4
        elif self._table_contact:
            condition = 3
        else:
            condition = 2
        if condition == 4:
            terms["final_bottom_distance"] = -final_sq
        else:
            terms["offset"] = -2.0 if condition == 3 else -4.0
            terms["min_top_distance"] = -self._min_top_dist_sq
            terms["final_bottom_distance"] = -0.5 * final_sq
        return terms, condition


_MP_DEFAULTS = {
    # Table 5 (BBRL): ProMP, 2 basis functions + 2 zero basis per joint (zero-padded at the start, fancy_gym's
    # "zero_rbf" with num_basis_zero_start = 2, linear phase), and the learned duration tau = the release time: 15
    # parameters. The paper runs no replanning on this task; make(..., replan_every=k) falls back to these values.
    "black_box": {
        "mp": {
            "num_basis": 2,
            "num_basis_zero_start": 2,
            "phase": "linear",
            "learn_tau": True,
            "tau_bound": MP_TAU_BOUND,
        },
        "controller": {"type": "pd", "p_gains": PD_P_GAINS, "d_gains": PD_D_GAINS},
        "segment": {},
    },
}

register_catalog_tasks("mp3rl.envs.tasks.beer_pong:BeerPongEnv", _MP_DEFAULTS)  # T and k: the CATALOG's
