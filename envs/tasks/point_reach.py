"""PointReach: a pure-numpy 2-DoF point mass that reaches a goal (group "test": fast CI-sized learning and
integration runs for the algorithms and the platform; not a paper task).

Dynamics: a unit mass in the plane, double integrator with force actions, semi-implicit Euler
(v += a / m * dt; p += v * dt), dt = 0.02 s, T = 50 steps (1 s). Start at rest at the origin; the goal is drawn
uniformly from [-goal_range, goal_range]^2 at every reset (the context).

* Observation: [pos (2), vel (2), goal (2)], plus the normalised step t / T for the sparse variant (as the paper's
  sparse Reacher adds the step, D.1). Context (black-box observation) = the goal entries.
* Action: force in N, [-max_force, max_force]^2.
* Dense reward (like D.1): r_t = -||p - g|| - action_cost ||a||^2.
* Sparse reward (like D.1): r_t = -action_cost ||a||^2, and at the last step additionally
  -sparse_distance_weight ||p - g|| - sparse_velocity_weight ||v||^2 (the velocity penalty avoids overshooting).
* Goal switch variant: at step ``switch_step`` (40 % of T, i.e. after 20 steps) the goal jumps to a new random goal;
  the observation shows the current goal from then on (a replanning policy can react, a black-box one cannot).
* ``info["success"]``: distance to the current goal < 0.05 m; at the last step it is the episode's success.
  ``info["episode_metrics"] = {"final_distance": ...}`` at the last step.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from mp3rl.envs.registry import catalog_horizon, register_catalog_tasks

DT = 0.02
EPISODE_STEPS = catalog_horizon("mp3rl.envs.tasks.point_reach:PointReachEnv")
SUCCESS_DISTANCE = 0.05
SWITCH_FRACTION = 0.4


class PointReachEnv(gym.Env):
    """2-DoF point mass reaching a goal. See the module docstring for the task definition.

    Args:
        sparse: sparse reward (and t / T in the observation) instead of the dense one.
        goal_switch: switch to a new random goal after ``switch_step`` steps.
        episode_steps: horizon T.
        dt: seconds per step.
        goal_range: goals are drawn from [-goal_range, goal_range]^2 (m).
        max_force: action bound (N).
        mass: point mass (kg).
        action_cost: weight of ||a||^2 in the reward.
        sparse_distance_weight / sparse_velocity_weight: weights of the final distance / squared speed (sparse).
        switch_step: step count after which the goal switches; default round(0.4 T).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        sparse: bool = False,
        goal_switch: bool = False,
        episode_steps: int = EPISODE_STEPS,
        dt: float = DT,
        goal_range: float = 1.0,
        max_force: float = 10.0,
        mass: float = 1.0,
        action_cost: float = 1e-3,
        sparse_distance_weight: float = 10.0,
        sparse_velocity_weight: float = 1.0,
        switch_step: int | None = None,
    ):
        if episode_steps < 1:
            raise ValueError(f"episode_steps must be >= 1, got {episode_steps}")
        for name, value in (("dt", dt), ("goal_range", goal_range), ("max_force", max_force), ("mass", mass)):
            if not value > 0:
                raise ValueError(f"{name} must be > 0, got {value}")
        self.sparse = bool(sparse)
        self.goal_switch = bool(goal_switch)
        self.episode_steps = int(episode_steps)
        self.dt = float(dt)
        self.goal_range = float(goal_range)
        self.mass = float(mass)
        self.action_cost = float(action_cost)
        self.sparse_distance_weight = float(sparse_distance_weight)
        self.sparse_velocity_weight = float(sparse_velocity_weight)
        self.switch_step = int(round(SWITCH_FRACTION * episode_steps)) if switch_step is None else int(switch_step)
        if not 0 < self.switch_step < self.episode_steps and self.goal_switch:
            raise ValueError(f"switch_step must be in (0, {self.episode_steps}), got {self.switch_step}")
        self.mp_num_dof = 2
        obs_dim = 7 if self.sparse else 6
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-max_force, max_force, shape=(2,), dtype=np.float64)
        self.context_mask = np.zeros(obs_dim, dtype=bool)
        self.context_mask[4:6] = True
        self.observation_groups = {"goal": [4, 5]}  # e.g. segment={"replan_on_obs_change": "goal"}
        self.pos = np.zeros(2)
        self.vel = np.zeros(2)
        self.goal = np.zeros(2)
        self.steps = 0
        self._obs = np.zeros(obs_dim)

    # -- MP task contract ---------------------------------------------------------------------------------------------
    def mp_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (m) and velocity (m/s) of the point, each [2] (views: copy to keep)."""
        return self.pos, self.vel

    # -- gymnasium API ------------------------------------------------------------------------------------------------
    def _observation(self) -> np.ndarray:
        obs = self._obs
        obs[0:2] = self.pos
        obs[2:4] = self.vel
        obs[4:6] = self.goal
        if self.sparse:
            obs[6] = self.steps / self.episode_steps
        return obs.copy()

    def _sample_goal(self) -> np.ndarray:
        return self.np_random.uniform(-self.goal_range, self.goal_range, size=2)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.pos[:] = 0.0
        self.vel[:] = 0.0
        self.goal[:] = self._sample_goal()
        self.steps = 0
        return self._observation(), {}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        self.vel += action * (self.dt / self.mass)
        self.pos += self.vel * self.dt
        self.steps += 1
        last = self.steps >= self.episode_steps
        distance = float(np.linalg.norm(self.pos - self.goal))
        action_cost = self.action_cost * float(action @ action)
        if self.sparse:
            final = 0.0
            if last:
                final = self.sparse_distance_weight * distance + self.sparse_velocity_weight * float(
                    self.vel @ self.vel
                )
            reward = -action_cost - final
            terms = {"action_cost": -action_cost, "final": -final}
        else:
            reward = -distance - action_cost
            terms = {"distance": -distance, "action_cost": -action_cost}
        info: dict[str, Any] = {"success": distance < SUCCESS_DISTANCE, "reward_terms": terms, "distance": distance}
        if last:
            info["episode_metrics"] = {"final_distance": distance}
        if self.goal_switch and self.steps == self.switch_step:
            self.goal[:] = self._sample_goal()
        return self._observation(), reward, False, last, info


_CONTROLLER = {"type": "pd", "p_gains": 200.0, "d_gains": 28.0}
_MP_DEFAULTS = {
    # ProDMP over the whole episode; auto_scale_basis makes unit weights move the point by about a unit, and the
    # goal parameter is the target position in m.
    "black_box": {
        "mp": {"mp_type": "prodmp", "num_basis": 3, "alpha": 25.0, "alpha_phase": 3.0, "auto_scale_basis": True},
        "controller": _CONTROLLER,
        "segment": {},
    },
    "replan": {
        "mp": {"mp_type": "prodmp", "num_basis": 2, "alpha": 25.0, "alpha_phase": 3.0, "auto_scale_basis": True},
        "controller": _CONTROLLER,
        "segment": {},
    },
}

register_catalog_tasks("mp3rl.envs.tasks.point_reach:PointReachEnv", _MP_DEFAULTS)  # T and k: the CATALOG's
