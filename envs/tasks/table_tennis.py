"""Table Tennis (paper appendix D.5): a 7-DoF WAM returns an incoming ball to a goal on the opponent's half.

Variants: ``mp3rl/TableTennis-v0``, ``mp3rl/TableTennisGoalSwitch-v0`` (goal switching) and ``mp3rl/TableTennisWind-v0``
(constant lateral wind on the ball). Scene: ``assets/table_tennis.xml`` (frame, table and ball documented there;
the robot's half is x > 0, the opponent's half x < 0).

Facts (paper D.5 and table 6; the authors' fancy_gym ``TableTennisEnv`` where the paper is silent):

* Episode: at most T = 350 env steps; dt = 0.008 s = 0.002 s physics x frame skip 4.
* Action (step-based): motor commands in [-1, 1], torque = gear * action, gears 150, 125, 40, 60, 5, 5, 2 N m.
  **No gravity compensation** (D.5).
* Tracking controller of the MP variants: PD on the motor command, p = 0.5 [1, 4, 2, 4, 1, 4, 1],
  d = 0.5 [0.1, 0.4, 0.2, 0.4, 0.1, 0.4, 0.1] (fancy_gym's values), no gravity compensation.
* Initial arm state q = [0, 0, 0, 1.5, 0, 0, 1.5] rad at rest (fancy_gym's).
* Context: initial ball position x in [-1, -0.2] m, y in [-0.65, 0.65] m (z = 1.85 m, velocity (2.5, 0, 0.5) m/s, as
  fancy_gym, whose "1.75" is a joint position 0.1 m below the world z); goal x in [-1.2, -0.2] m, y in [-0.6, 0.6] m. Every such ball crosses the net and bounces on the robot's
  half (checked by :func:`incoming_ball_is_valid`, so no rejection sampling is needed).
* Goal switching (D.5): the initial goal has y in [-0.65, 0] (left half); before the 100th env step (after 99 steps,
  ``steps == 99``) the goal moves with probability 0.5 to a new goal with y in [0, 0.65] (right half). The paper writes
  x in [-1.2, 0.2] for both: we read 0.2 as -0.2 (a goal at x > 0 lies on the robot's own half where no return can
  succeed) and use x in [-1.2, -0.2]. The switch decision and the new goal are drawn at reset from the episode's
  generator, so they do not depend on the actions.
* Wind (D.5): a force f ~ U[-0.1, 0.1] N, drawn at reset, acts on the ball at every physics step along the table's
  lateral axis y (``data.xfrc_applied``; the authors' code applies it to the ball's y joint). The observation gains
  the ball velocity.
* Physics (the authors' model, docs/deviations.md 4.5): ball radius 0.025 m on three slide joints (no spin), condim 4,
  friction 0.1 (a table bounce keeps ~85 % of the horizontal speed), table surface at 0.77 m; the authors' WAM link
  inertias (forearm 0.5 kg, wrist 1.05 kg), no armature, joint ranges of their ``table_tennis_utils`` (joint 5
  [-4.8, 1.3], joint 7 [-2.2, 2.2]) and their paddle. See ``assets/table_tennis.xml``.
* Contacts (``data.contact`` with geom ids, checked after every physics step): a hit is a contact of the ball with the
  racket (blade, its back layer or the handle); the landing point is the contact point of the first ball-table or ball-floor contact after
  the hit (the opponent's side is x < 0).
* Termination (D.5): a ball-floor contact without a hit; the first ball-table or ball-floor contact after a hit. At
  T the episode is truncated (``truncated=True``), as the other mp3rl tasks do at their horizon.
* Reward (D.5), with d_rb = min over all physics steps of ||p_r - p_b|| (racket centre to ball) and
  d_lg = ||p_l - p_goal|| (x, y):
  cond. 1 (not the end of the episode) r = 0; cond. 2 (end, no hit) r = 0.2 - 0.2 tanh(d_rb^2);
  cond. 3 (hit) r = 3 - 2 tanh(d_rb^2) - tanh(d_lg^2); cond. 4 (hit, landed on the table)
  r = 6 - 2 tanh(d_rb^2) - 4 tanh(d_lg^2); cond. 5 (landed on the opponent's half)
  r = 7 - 2 tanh(d_rb^2) - 4 tanh(d_lg^2).
  In cond. 3 the ball may never land (T reached in the air): p_l is then the point of the ball's path after the hit
  closest to the goal in x, y (fancy_gym's choice). The paper's reward tops out at 7; fancy_gym adds +1 for success.
  The paper's own rule wins here: no success bonus.
* Success: cond. 5 and d_lg <= 0.2 m.
* r_traj (D.5, black-box): a desired joint trajectory outside the joint limits is not simulated; its reward is
  r_traj = -sum_{i,j} (violation of q_ij beyond the limit of joint j), limits = the model's joint ranges (the authors'
  ``table_tennis_utils`` limits). The paper writes |tau_ij| - |q_j^b| for symmetric limits; the limits of joints 4 and 5 are not
  symmetric, so each side is checked against its own bound. Exposed as :meth:`TableTennisEnv.check_trajectory` (the
  segment wrapper's validity hook).

Observation (float64), index by index:

========= ================================================= ================================
index     entry                                             context (black-box observation)
========= ================================================= ================================
0-6       joint positions q_1..q_7 (rad)                    no
7-13      joint velocities (rad/s)                          no
14-16     ball position x, y, z (m)                         x, y (14, 15): **yes** (at reset
                                                            they are the initial ball position)
17-19     (Wind only) ball velocity x, y, z (m/s)           no
last 2    goal x, y (m) (15-16 of the 19, 20-21 of the 22)  **yes**
========= ================================================= ================================

``info``: ``reward_terms`` (``base``: 0 / 0.2 / 3 / 6 / 7, ``racket_ball_distance``: -c tanh(d_rb^2),
``landing_distance``: -c tanh(d_lg^2); they sum to the reward), ``success``, ``hit``, ``goal_switched`` (True on the
step whose start moved the goal), and at the last step ``episode_metrics``: ``hit``, ``landed_on_table``,
``returned`` (landed on the opponent's half), ``landing_distance`` (d_lg, m; for an episode without a hit the distance
of the floor landing point to the goal), ``min_racket_ball_distance`` (d_rb, m), ``episode_steps``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from mp3rl.envs.registry import catalog_horizon, register_catalog_tasks
from mp3rl.envs.tasks.mujoco_base import MujocoTaskEnv, contacts_of

EPISODE_STEPS = catalog_horizon("mp3rl.envs.tasks.table_tennis:TableTennisEnv")
FRAME_SKIP = 4
NUM_DOF = 7
PD_P_GAINS = (0.5 * np.array([1.0, 4.0, 2.0, 4.0, 1.0, 4.0, 1.0])).tolist()
PD_D_GAINS = (0.5 * np.array([0.1, 0.4, 0.2, 0.4, 0.1, 0.4, 0.1])).tolist()
INIT_QPOS = np.array([0.0, 0.0, 0.0, 1.5, 0.0, 0.0, 1.5])

BALL_INIT_Z = 1.85  # m (world z; fancy_gym's qpos 1.75 of a ball body placed 0.1 m up)
BALL_INIT_VEL = np.array([2.5, 0.0, 0.5])  # m/s
BALL_X_RANGE = (-1.0, -0.2)
BALL_Y_RANGE = (-0.65, 0.65)
GOAL_X_RANGE = (-1.2, -0.2)
GOAL_Y_RANGE = (-0.6, 0.6)
SWITCH_INITIAL_GOAL_Y_RANGE = (-0.65, 0.0)
SWITCH_NEW_GOAL_Y_RANGE = (0.0, 0.65)
GOAL_SWITCH_STEP = 99  # the goal may move when this many env steps are done
GOAL_SWITCH_PROBABILITY = 0.5
WIND_FORCE_RANGE = (-0.1, 0.1)  # N, along y
SUCCESS_RADIUS = 0.2  # m

TABLE_HEIGHT = 0.77  # m, playing surface (the authors' table; ITTF: 0.76)
TABLE_HALF_LENGTH = 1.37
TABLE_HALF_WIDTH = 0.7625
NET_HEIGHT = 0.1525
GRAVITY = 9.81


BALL_RADIUS = 0.025  # m (the authors' ball; ITTF: 0.02)


def incoming_ball_is_valid(pos: np.ndarray, vel: np.ndarray, radius: float = BALL_RADIUS) -> bool:
    """Whether a ball thrown from ``pos`` [3] (m) with ``vel`` [3] (m/s) clears the net and bounces on the robot's half.

    Ballistic flight without drag: it must come from the opponent's half moving towards the robot, pass x = 0 above
    the net, and first touch the table surface at 0 < x < table end and |y| < half width.
    """
    x, y, z = pos
    vx, vy, vz = vel
    if x >= 0.0 or vx <= 0.0:
        return False
    t_net = -x / vx
    if z + vz * t_net - 0.5 * GRAVITY * t_net**2 - radius <= TABLE_HEIGHT + NET_HEIGHT:
        return False
    drop = z - radius - TABLE_HEIGHT
    t_land = (vz + np.sqrt(vz**2 + 2.0 * GRAVITY * drop)) / GRAVITY
    x_land, y_land = x + vx * t_land, y + vy * t_land
    return bool(0.0 < x_land < TABLE_HALF_LENGTH and abs(y_land) < TABLE_HALF_WIDTH)


class TableTennisEnv(MujocoTaskEnv):
    """Table tennis with the 7-DoF WAM (paper D.5).

    Args:
        goal_switching: the goal-switching variant (initial goal on the left half; may move at step 99).
        wind: the wind variant (constant lateral force on the ball; the observation gains the ball velocity).
        render_mode: ``None`` or ``"rgb_array"``.
    """

    def __init__(self, goal_switching: bool = False, wind: bool = False, render_mode: str | None = None) -> None:
        super().__init__(
            "table_tennis.xml", frame_skip=FRAME_SKIP, mp_qpos_idx=slice(0, NUM_DOF), render_mode=render_mode
        )
        self.goal_switching = bool(goal_switching)
        self.wind = bool(wind)
        m = self.model
        geom = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)  # noqa: E731
        self._ball_geom = geom("ball")
        self._floor_geom = geom("floor")
        self._table_geom = geom("table")
        self._racket_geoms = frozenset((geom("tool/blade"), geom("tool/back"), geom("tool/handle")))
        self._ball_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "ball")
        self._racket_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool/center")
        self._goal_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "goal")
        ball_joint = m.body_jntadr[self._ball_body]
        self._ball_qpos = slice(int(m.jnt_qposadr[ball_joint]), int(m.jnt_qposadr[ball_joint]) + 3)
        self._ball_qvel = slice(int(m.jnt_dofadr[ball_joint]), int(m.jnt_dofadr[ball_joint]) + 3)
        self.ball_mass = float(m.body_mass[self._ball_body])
        self.joint_low = m.jnt_range[:NUM_DOF, 0].copy()
        self.joint_high = m.jnt_range[:NUM_DOF, 1].copy()

        obs_dim = 2 * NUM_DOF + 3 + (3 if self.wind else 0) + 2
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        mask = np.zeros(obs_dim, dtype=bool)
        mask[2 * NUM_DOF : 2 * NUM_DOF + 2] = True  # initial ball x, y
        mask[-2:] = True  # goal x, y
        self.context_mask = mask

        self.goal = np.zeros(2)
        self.wind_force = 0.0
        self._switch_goal: np.ndarray | None = None
        self._reset_episode_state()

    # -- episode bookkeeping -----------------------------------------------------------------------------------------
    def _reset_episode_state(self) -> None:
        self._steps = 0
        self._hit = False
        self._landed = False  # first table/floor contact after the hit
        self._landed_on_table = False
        self._landing_pos: np.ndarray | None = None  # x, y of that contact
        self._floor_pos_no_hit: np.ndarray | None = None
        self._min_racket_ball = np.inf
        self._post_hit_ball_xy: list[np.ndarray] = []
        self._terminated = False

    # -- constructed states (tests, curricula) -----------------------------------------------------------------------
    def set_ball_state(self, pos: np.ndarray, vel: np.ndarray) -> None:
        """Place the ball at ``pos`` [3] (m) with linear velocity ``vel`` [3] (m/s) (the ball cannot spin)."""
        qpos, qvel = self.data.qpos.copy(), self.data.qvel.copy()
        qpos[self._ball_qpos] = pos
        qvel[self._ball_qvel] = vel
        self.set_state(qpos, qvel)

    def set_goal(self, goal: np.ndarray) -> None:
        """Move the goal to ``goal`` [2] (m, x and y on the table)."""
        self.goal = np.asarray(goal, dtype=np.float64).copy()
        self.model.site_pos[self._goal_site, :2] = self.goal

    @property
    def pending_goal_switch(self) -> np.ndarray | None:
        """The goal [2] (m) this episode switches to at step 99, or None (no switch, or already switched)."""
        return None if self._switch_goal is None else self._switch_goal.copy()

    def ball_position(self) -> np.ndarray:
        """Ball centre (m), [3] (a copy)."""
        return self.data.qpos[self._ball_qpos].copy()

    def racket_position(self) -> np.ndarray:
        """Racket centre p_r (m), [3] (a copy)."""
        return self.data.site_xpos[self._racket_site].copy()

    # -- MP hook: r_traj -----------------------------------------------------------------------------------------------
    def check_trajectory(self, pos: np.ndarray, vel: np.ndarray) -> tuple[bool, float]:
        """r_traj of D.5 for a desired joint trajectory ``pos`` [T, 7] (rad); ``vel`` [T, 7] is not checked.

        Returns ``(valid, r_traj)``: ``r_traj = -sum`` of the amounts by which positions exceed the joint limits
        (0 if none do; the trajectory is valid iff nothing exceeds them).
        """
        pos = np.asarray(pos, dtype=np.float64)
        excess = np.maximum(pos - self.joint_high, 0.0) + np.maximum(self.joint_low - pos, 0.0)
        penalty = -float(excess.sum())
        return penalty == 0.0, penalty

    # -- observation ---------------------------------------------------------------------------------------------------
    def _get_obs(self) -> np.ndarray:
        d = self.data
        parts = [d.qpos[:NUM_DOF], d.qvel[:NUM_DOF], d.qpos[self._ball_qpos]]
        if self.wind:
            parts.append(d.qvel[self._ball_qvel])
        parts.append(self.goal)
        return np.concatenate(parts)

    # -- gymnasium API -----------------------------------------------------------------------------------------------
    def reset_model(self) -> np.ndarray:
        rng = self.np_random
        ball_xy = rng.uniform([BALL_X_RANGE[0], BALL_Y_RANGE[0]], [BALL_X_RANGE[1], BALL_Y_RANGE[1]])
        goal_y_range = SWITCH_INITIAL_GOAL_Y_RANGE if self.goal_switching else GOAL_Y_RANGE
        goal = rng.uniform([GOAL_X_RANGE[0], goal_y_range[0]], [GOAL_X_RANGE[1], goal_y_range[1]])
        self._switch_goal = None
        if self.goal_switching:
            switch = rng.uniform() < GOAL_SWITCH_PROBABILITY
            new_goal = rng.uniform(
                [GOAL_X_RANGE[0], SWITCH_NEW_GOAL_Y_RANGE[0]], [GOAL_X_RANGE[1], SWITCH_NEW_GOAL_Y_RANGE[1]]
            )
            self._switch_goal = new_goal if switch else None
        self.wind_force = float(rng.uniform(*WIND_FORCE_RANGE)) if self.wind else 0.0

        self._reset_episode_state()
        self.set_goal(goal)
        qpos = self.init_qpos.copy()
        qvel = np.zeros_like(self.init_qvel)
        qpos[:NUM_DOF] = INIT_QPOS
        qpos[self._ball_qpos] = (ball_xy[0], ball_xy[1], BALL_INIT_Z)
        qvel[self._ball_qvel] = BALL_INIT_VEL
        self.data.xfrc_applied[self._ball_body, 1] = self.wind_force
        self.set_state(qpos, qvel)
        self._min_racket_ball = float(np.linalg.norm(self.racket_position() - self.ball_position()))
        return self._get_obs()

    def _check_contacts(self) -> None:
        """Update hit / landing / termination from the contacts of the last physics step."""
        for other, c in contacts_of(self.data, self._ball_geom):
            if other in self._racket_geoms:
                self._hit = True
            elif other == self._floor_geom or other == self._table_geom:
                if self._hit:
                    if not self._landed:
                        self._landed = True
                        self._landed_on_table = other == self._table_geom
                        self._landing_pos = np.array(c.pos[:2])
                        self._terminated = True
                elif other == self._floor_geom:
                    self._floor_pos_no_hit = np.array(c.pos[:2])
                    self._terminated = True

    def step(self, action: np.ndarray):
        if self._terminated:
            raise RuntimeError("step() called after the episode terminated; call reset()")
        goal_switched = False
        if self._switch_goal is not None and self._steps == GOAL_SWITCH_STEP:
            self.set_goal(self._switch_goal)
            self._switch_goal = None
            goal_switched = True

        d, m = self.data, self.model
        d.ctrl[:] = action
        for _ in range(self.frame_skip):
            mujoco.mj_step(m, d)
            if d.ncon:
                self._check_contacts()
            # site_xpos is from the start of this physics step, as the contacts are.
            gap = d.site_xpos[self._racket_site] - d.xpos[self._ball_body]
            dist = float(np.sqrt(gap @ gap))
            if dist < self._min_racket_ball:
                self._min_racket_ball = dist
            if self._hit and not self._landed:
                self._post_hit_ball_xy.append(d.xpos[self._ball_body, :2].copy())
            if self._terminated:
                break
        self._steps += 1
        truncated = self._steps >= EPISODE_STEPS and not self._terminated
        done = self._terminated or truncated

        terms, success, landing_distance = self._task_reward(done)
        reward = terms["base"] + terms["racket_ball_distance"] + terms["landing_distance"]
        info: dict[str, Any] = {
            "reward_terms": terms,
            "success": success,
            "hit": self._hit,
            "goal_switched": goal_switched,
        }
        if done:
            info["episode_metrics"] = {
                "hit": float(self._hit),
                "landed_on_table": float(self._landed_on_table),
                "returned": float(self._landed_on_table and self._landing_pos[0] < 0.0),
                "landing_distance": landing_distance,
                "min_racket_ball_distance": self._min_racket_ball,
                "episode_steps": float(self._steps),
            }
        return self._get_obs(), reward, self._terminated, truncated, info

    def _task_reward(self, done: bool) -> tuple[dict[str, float], bool, float]:
        """Reward terms of D.5 (cond. 1-5), the success flag and d_lg (m; NaN before the end)."""
        terms = {"base": 0.0, "racket_ball_distance": 0.0, "landing_distance": 0.0}
        if not done:  # cond. 1
            return terms, False, float("nan")
        racket_term = float(np.tanh(self._min_racket_ball**2))
        if not self._hit:  # cond. 2
            terms["base"], terms["racket_ball_distance"] = 0.2, -0.2 * racket_term
            landing = self._floor_pos_no_hit if self._floor_pos_no_hit is not None else self.ball_position()[:2]
            return terms, False, float(np.linalg.norm(landing - self.goal))
        if self._landing_pos is not None:
            d_lg = float(np.linalg.norm(self._landing_pos - self.goal))
        else:  # T reached with the ball in the air: the closest point of its path after the hit
            path = np.asarray(self._post_hit_ball_xy) if self._post_hit_ball_xy else self.ball_position()[None, :2]
            d_lg = float(np.min(np.linalg.norm(path - self.goal, axis=1)))
        landing_term = float(np.tanh(d_lg**2))
        terms["racket_ball_distance"] = -2.0 * racket_term
        if not self._landed_on_table:  # cond. 3
            terms["base"], terms["landing_distance"] = 3.0, -1.0 * landing_term
            return terms, False, d_lg
        opponent_side = bool(self._landing_pos[0] < 0.0)
        terms["base"] = 7.0 if opponent_side else 6.0  # cond. 5 / cond. 4
        terms["landing_distance"] = -4.0 * landing_term
        return terms, opponent_side and d_lg <= SUCCESS_RADIUS, d_lg


_CONTROLLER = {"type": "pd", "p_gains": PD_P_GAINS, "d_gains": PD_D_GAINS}
# What both settings learn and use alike (D.5, the authors' code): the duration tau in [0.8, 1.5] s and the start
# time (delay) in [0.05, 0.15] s of every plan, alpha_phase 3, alpha 25, bandwidth 3.
_TIMING_AND_ATTRACTOR = {
    "learn_tau": True,
    "tau_bound": (0.8, 1.5),
    "learn_delay": True,
    "delay_bound": (0.05, 0.15),
    "alpha_phase": 3.0,
    "alpha": 25.0,
    "basis_bandwidth_factor": 3.0,
}
_MP_DEFAULTS = {
    # Black-box (table 6, BBRL/MP3-BB): 3 basis functions per joint, 1 zero basis (ProMP; ignored by the ProDMP); the
    # start time t0 in [0.05, 0.15] s and the duration T in [0.8, 1.5] s are learned (D.5). ProDMP settings from the
    # authors' code: alpha_phase 3, alpha 25, bandwidth 3, weights scale 0.7, auto-scaled basis, goal = position at
    # the planning time. The ProMP (the table's BBRL columns; no weight scale given) adds fancy_gym's table-tennis
    # ProMP zero-goal basis beside the table's zero basis at the start (``mp_by_type["promp"]``; the table's
    # "number zero basis" is the start padding: beer pong's 2 are fancy_gym's num_basis_zero_start 2). It keeps the
    # weights scale 0.7, not fancy_gym's ProMP scale 1 (docs/deviations.md 4.4): that scale goes with its ProMP's
    # fixed 2.8 s duration, while D.5 learns the duration in [0.8, 1.5] s, which compresses the same weights into
    # faster, larger strokes; a cross-entropy search over one context (the full test's, 1500 episodes) returned
    # the ball 33 times within 0.2 m of the goal with 0.7 and never with 1.
    "black_box": {
        "mp": {
            "num_basis": 3,
            "num_basis_zero_start": 1,
            **_TIMING_AND_ATTRACTOR,
            "weights_scale": 0.7,
            "auto_scale_basis": True,
            "relative_goal": True,
            "disable_goal": True,
        },
        "mp_by_type": {"promp": {"num_basis_zero_goal": 1}},
        "controller": _CONTROLLER,
        "segment": {},
    },
    # Replanning (table 6, MP3; docs/deviations.md 4.3): ProDMP with 3 basis functions (the table; the authors'
    # TT_MPWrapper_Replan uses 2: mp_config={"num_basis": 2}), replanning every 50 steps (the table's k). Where the
    # table is silent, the authors' replanning wrapper: every plan learns its own duration tau in [0.8, 1.5] s and
    # start time (delay) in [0.05, 0.15] s, at most 3 plans (the third runs to the episode end), alpha 25,
    # bandwidth 3, alpha_phase 3, weights scale 1, learned goal, auto-scaled basis (its current mp_wrapper; the
    # paper-era registry had auto_scale_basis False). Every black-box key is restated (the shared ones through
    # _TIMING_AND_ATTRACTOR) because the registry merges "replan" over "black_box".
    "replan": {
        "mp": {
            "num_basis": 3,
            "num_basis_zero_start": 0,
            **_TIMING_AND_ATTRACTOR,
            "weights_scale": 1.0,
            "auto_scale_basis": True,
            "relative_goal": False,
            "disable_goal": False,
        },
        "controller": _CONTROLLER,
        "segment": {"max_plans": 3},
    },
}

register_catalog_tasks("mp3rl.envs.tasks.table_tennis:TableTennisEnv", _MP_DEFAULTS)  # T and k: the CATALOG's
