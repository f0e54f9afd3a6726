"""The segment wrapper: MP parameters in, k env steps out (paper section 3, Figure 1, eqs. 1-3).

One ``step(params)``:

1. clips ``params`` to the MP parameter bounds (learned tau / delay),
2. takes the (re)planning state: the measured state after the last env step, or with ``condition_on_desired``
   the last desired state (reset on every ``reset()``: fancy_gym's issue #55 reused a stale one),
3. generates the desired positions / velocities for the env times t+1 .. t+L (L = k, or the rest of the episode
   for the last allowed plan, at most T - t),
4. optionally rejects the trajectory with the task's ``check_trajectory`` (paper D.5: invalid -> not simulated,
   the penalty is the reward and the episode ends), calls the task's ``on_plan`` hook,
5. tracks it with the controller, one env step per desired state: a_i = controller(q^d_{t+i+1}, q_{t+i}), clipped to
   the env's action space, until L steps are done, the episode terminates / is truncated, or an event trigger
   fires (tracking error above a threshold, or a change of named observation entries such as the goal),
6. returns the segment reward R = sum_i gamma^i r_{t+i} (eq. 1; gamma = ``segment.gamma``, which
   :func:`mp3rl.algorithms.registry.env_kwargs` sets to the algorithm's discount factor), the observation at the
   segment end (black-box: the task context; replanning: the full observation, then with ``condition_on_desired``
   the desired position and velocity the next plan starts from, then t / T), terminated / truncated of the episode,
   and info.

Replanning with ``max_plans``: the last allowed plan runs to the episode end and no event trigger can cut it (so an
episode never has more than ``max_plans`` plans, whatever the triggers).

Conditioning state of a replan (``segment.condition_on_desired``): ``False`` (the default, the paper's appendix B:
"the current robot state") plans from the measured position / velocity, which the observation already holds;
``True`` (fancy_gym's ``condition_on_desired``) plans from the last desired state at t_b, and that state is appended
to the replanning observation (``[obs, desired_pos (dof), desired_vel (dof), t / T]``; at reset, before any plan,
the measured state), so the policy sees what its plan depends on.

``info`` keys: ``segment_length`` (env steps executed), ``segment_start`` (env step index t), ``trigger`` (why the
segment ended: ``"horizon"``, ``"episode_end"``, ``"tracking_error"``, ``"observation_change"``,
``"invalid_trajectory"``), ``success`` (the task's, as of the last step; absent for tasks without a success
rule), ``tracking_error`` (mean over the segment of ||q^d - q|| after each step), ``control_cost`` (sum of
||a||^2 of the executed actions), the last env step's other info entries (``episode_metrics`` at the episode end,
``reward_terms``; at the episode's last segment ``episode_metrics`` also holds ``plans_per_episode``, the number of
plans of the episode including a rejected one, merged into the task's own episode metrics), and with
``return_trajectories``: ``step_rewards`` [L], ``desired_pos`` / ``desired_vel`` / ``actual_pos`` /
``actual_vel`` [L, dof] (actual = measured after each step).

The wrapper drives the task env directly (no gymnasium wrapper stack between them) and enforces the horizon T
itself (truncated at step T). It plans (steps 1-4) and finishes (step 6) a segment; step 5, the tracking, is the
segment engine's (:mod:`mp3rl.envs.segment_batch`): the wrapper's own :class:`~mp3rl.envs.segment_batch.SegmentTracker`
of one env, or with :func:`~mp3rl.envs.segment_batch.step_segments` one tracker for the M envs of a rollout actor. The
engine calls the task through its segment hook (:mod:`mp3rl.envs.mp_task`). :meth:`SegmentWrapper.track_plan`, the
generic per-step path (the task's ``step`` at every env step, ``use_fast_path = False``), gives the same episodes bit
for bit and is the engine's test oracle.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import gymnasium as gym
import numpy as np

from mp3rl.envs.controllers import clip_into as _clip
from mp3rl.envs.controllers import make_controller
from mp3rl.envs.mp_config import ControllerConfig, MPConfig, SegmentConfig, from_dict
from mp3rl.envs.primitives import MP_TYPES, build_primitive
from mp3rl.envs.segment_batch import Lane, SegmentPlan, SegmentTracker, Tracked, event_trigger, lane_key

__all__ = ["SegmentPlan", "SegmentWrapper", "build_mp_env"]

_sum = np.add.reduce


class SegmentWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Gymnasium wrapper whose action is the MP parameter vector (see the module docstring).

    Args:
        env: the task env; ``env.unwrapped`` implements :class:`~mp3rl.envs.mp_task.MPTaskEnv`.
        mp: MP settings (``num_dof`` is taken from the task; ``tau=None`` means the episode duration T * dt).
        controller: tracking controller settings.
        segment: replanning settings (``replan_every=None``: k = T, black-box).
        episode_steps: horizon T; default ``env.spec.max_episode_steps``.

    Attributes:
        primitive: the :class:`~mp3rl.envs.primitives.MovementPrimitive`.
        controller: the tracking controller.
        episode_steps: T. replan_every: k. black_box: True when the policy sees only the context (k = T and no
            event trigger).
        use_fast_path: the segment engine (default True); False: the generic path, the task's ``step`` at every env
            step (:meth:`track_plan`; what a recorder that intercepts it needs; the same episodes bit for bit).
        lane: what the segment engine needs of this env (:class:`~mp3rl.envs.segment_batch.Lane`); lane_key: its
            :func:`~mp3rl.envs.segment_batch.lane_key` (envs with equal keys are tracked together).
    """

    # configuration fixed at construction and the engine's records (scratch, written before they are read)
    snapshot_skip = frozenset({"lane", "lane_key", "_tracker"})

    def __init__(
        self,
        env: gym.Env,
        mp: MPConfig,
        controller: ControllerConfig,
        segment: SegmentConfig,
        episode_steps: int | None = None,
    ):
        gym.utils.RecordConstructorArgs.__init__(
            self, mp=mp, controller=controller, segment=segment, episode_steps=episode_steps
        )
        gym.Wrapper.__init__(self, env)
        self.task = task = _mp_task(env)
        self.dt = float(task.dt)
        self.num_dof = int(task.mp_num_dof)
        self.episode_steps = _horizon(env, episode_steps)
        self.mp_config, self.controller_config, self.segment_config = mp, controller, segment
        self.replan_every = _replan_every(segment, self.episode_steps)
        obs_dim = int(np.prod(env.observation_space.shape))
        self._obs_change_idx = _watched_indices(task, segment.replan_on_obs_change, obs_dim)
        self.black_box = (
            self.replan_every >= self.episode_steps
            and self._obs_change_idx is None
            and segment.tracking_error_threshold is None
        )
        self._has_events = segment.tracking_error_threshold is not None or self._obs_change_idx is not None
        self._build_primitive(mp)
        self._build_controller(controller)
        self.use_fast_path = True
        self._check_trajectory = getattr(task, "check_trajectory", None)
        self._on_plan = getattr(task, "on_plan", None)
        self._set_spaces(obs_dim)
        self._allocate_buffers()
        self.lane = Lane(
            self.env,
            task,
            self.controller,
            self._act_low,
            self._act_high,
            segment.tracking_error_threshold,
            self._obs_change_idx,
            bool(segment.return_trajectories),
        )
        self.lane_key = lane_key(self.lane)
        self._tracker = SegmentTracker([self.lane])

    # ----- construction ---------------------------------------------------------------------------------------------
    def _build_primitive(self, mp: MPConfig) -> None:
        """The primitive over the episode duration T * dt, bound to the env's time grid."""
        self.primitive = build_primitive(mp, num_dof=self.num_dof, duration=self.episode_steps * self.dt)
        self.primitive.bind_time_grid(self.dt, self.episode_steps)

    def _build_controller(self, controller: ControllerConfig) -> None:
        """The controller and ``_track``, the one call per env step: the controller's command clipped to the action
        bounds, written into the action row (the controller's fused ``step_clipped`` where it has one)."""
        self.controller = make_controller(controller, self.num_dof, bias=getattr(self.task, "controller_bias", None))
        self._track = getattr(self.controller, "step_clipped", None)
        if self._track is None:
            controller_step = self.controller.step

            def track(i, pos, vel, low, high, out):
                return _clip(controller_step(i, pos, vel), low, high, out)

            self._track = track

    def _set_spaces(self, obs_dim: int) -> None:
        """Action space = the MP parameter bounds; observation space = the context (black-box) or the full
        observation [+ desired position, velocity] + t / T (replanning); the env's action bounds [dof]. Refuses a
        primitive without parameters (the policy would have nothing to choose)."""
        self._num_params = self.primitive.num_params
        if self._num_params == 0:
            raise ValueError(
                "mp_config: the primitive has no parameters (num_basis 0 with disable_goal and nothing "
                "learned): the policy would have nothing to choose"
            )
        low, high = self.primitive.param_bounds()
        self.action_space = gym.spaces.Box(low=low, high=high, dtype=np.float64)
        self._param_low, self._param_high = low, high
        self._clip_params = bool(np.isfinite(low).any() or np.isfinite(high).any())
        self._context_mask = np.asarray(self.task.context_mask, dtype=bool)
        if self._context_mask.shape != (obs_dim,):
            raise ValueError(f"context_mask has shape {self._context_mask.shape}, the observation {obs_dim} entries")
        base = self.env.observation_space
        # With condition_on_desired the next plan starts from the last desired state: the replanning observation
        # carries it (position, velocity: 2 dof entries before t / T) so that the policy sees what the plan depends on.
        self._observe_desired = bool(self.segment_config.condition_on_desired) and not self.black_box
        if self.black_box:
            self.observation_space = gym.spaces.Box(
                low=base.low.reshape(-1)[self._context_mask],
                high=base.high.reshape(-1)[self._context_mask],
                dtype=base.dtype,
            )
        else:
            extra = np.full(2 * self.num_dof if self._observe_desired else 0, np.inf)
            self.observation_space = gym.spaces.Box(
                low=np.concatenate([base.low.reshape(-1), -extra, [0.0]]),
                high=np.concatenate([base.high.reshape(-1), extra, [1.0]]),
                dtype=base.dtype,
            )
        act = self.env.action_space
        self._act_low = np.asarray(act.low, dtype=np.float64).reshape(-1)
        self._act_high = np.asarray(act.high, dtype=np.float64).reshape(-1)
        if self._act_low.shape[0] != self.num_dof:
            raise ValueError(
                f"{type(self.task).__name__}: the controller gives {self.num_dof} commands (mp_num_dof) but "
                f"the action space has {self._act_low.shape[0]} entries"
            )

    def _allocate_buffers(self) -> None:
        """The generic path's buffers [T, ...], written in place every step (no per-step allocation), and the
        episode state (``reset()`` starts an episode)."""
        T, dof = self.episode_steps, self.num_dof
        self._actions = np.empty((T, self._act_low.shape[0]))
        self._measured_pos = np.empty((T, dof))
        self._measured_vel = np.empty((T, dof))
        self._rewards = np.empty(T)
        self._gap = np.empty((T, dof))
        self._init_pos = np.empty(dof)
        self._init_vel = np.empty(dof)
        # Row views made once: indexing a list is several times cheaper than indexing an array per step.
        self._action_rows = list(self._actions)
        self._measured_pos_rows = list(self._measured_pos)
        self._measured_vel_rows = list(self._measured_vel)
        self._discounts = self.segment_config.gamma ** np.arange(T)
        self._err = np.empty(dof)
        self._t = 0
        self._plans = 0
        self._last_desired: tuple[np.ndarray, np.ndarray] | None = None
        self._episode_over = True

    # ----- observations ---------------------------------------------------------------------------------------------
    def _observe(self, obs: np.ndarray) -> np.ndarray:
        flat = np.asarray(obs).reshape(-1)
        if self.black_box:
            return flat[self._context_mask]
        n = flat.shape[0]
        if not self._observe_desired:
            out = np.empty(n + 1, dtype=flat.dtype)
            out[:-1] = flat
            out[-1] = self._t / self.episode_steps
            return out
        dof = self.num_dof
        out = np.empty(n + 2 * dof + 1, dtype=flat.dtype)
        out[:n] = flat
        if self._last_desired is not None:
            des_pos, des_vel = self._last_desired
        else:  # before the first plan: the measured state, which the first plan starts from
            des_pos, des_vel = self.task.mp_state()
        out[n : n + dof] = des_pos
        out[n + dof : n + 2 * dof] = des_vel
        out[-1] = self._t / self.episode_steps
        return out

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._t = 0
        self._plans = 0
        self._last_desired = None
        self._episode_over = False
        self._last_obs = np.asarray(obs).reshape(-1)
        return self._observe(obs), info

    # ----- one segment ----------------------------------------------------------------------------------------------
    def step(self, params):
        """One segment (steps 1-6 of the module docstring): plan from ``params`` [num_params], track the plan for
        up to L env steps. Returns (observation, segment reward R, terminated, truncated, info).

        With the fast path on (``use_fast_path``) the plan is tracked by the segment engine (this env's own tracker,
        M = 1), else by :meth:`track_plan`: the same episodes bit for bit (tests/envs/test_fast_segment_path.py)."""
        plan = self.begin_segment(params)
        if not isinstance(plan, SegmentPlan):  # rejected: the finished step result
            return plan
        tracked = self._tracker.track((plan,))[0] if self.use_fast_path else self.track_plan(plan)
        return self.end_segment(plan, tracked)

    def begin_segment(self, params) -> SegmentPlan | tuple:
        """Steps 1-4 of the module docstring: the segment's :class:`SegmentPlan`, or the finished step result of a
        plan the task's ``check_trajectory`` rejected. :func:`mp3rl.envs.segment_batch.step_segments` tracks the
        plans of several envs together between this and :meth:`end_segment`."""
        params = self._checked_params(params)
        seg = self.segment_config
        t0 = self._t
        self._plans += 1
        last_plan = seg.max_plans is not None and self._plans >= seg.max_plans
        remaining = self.episode_steps - t0
        length = remaining if last_plan else min(self.replan_every, remaining)
        init_pos, init_vel = self._plan_start()
        des_pos, des_vel = self.primitive.plan(params, t0, length, init_pos, init_vel)
        if self._check_trajectory is not None:
            valid, penalty = self._check_trajectory(des_pos, des_vel)
            if not valid:
                return self._reject(t0, des_pos, des_vel, penalty)
        if self._on_plan is not None:
            tau, delay = self._phase_values(params)
            self._on_plan(tau, delay, des_pos, des_vel)
        events = self._has_events and not last_plan  # the last plan runs to the episode end
        watch = self._obs_change_idx
        watched = self._last_obs[watch].copy() if events and watch is not None else None
        return SegmentPlan(t0, length, des_pos, des_vel, events, watched)

    def end_segment(self, plan: SegmentPlan, tracked: Tracked):
        """Step 6 of the module docstring: the step result of ``plan`` once tracked (by the segment engine or
        :meth:`track_plan`)."""
        obs, executed, trigger, terminated, truncated, info = tracked[:6]
        seg = self.segment_config
        t0, des_pos, des_vel = plan.t0, plan.des_pos, plan.des_vel
        self._t = t = t0 + executed
        if terminated or truncated or t >= self.episode_steps:
            trigger = "episode_end"
            if t >= self.episode_steps and not terminated:
                truncated = True
        self._episode_over = terminated or truncated
        self._last_obs = np.asarray(obs).reshape(-1)
        if seg.condition_on_desired:  # only read by the next plan in that case
            self._last_desired = (np.array(des_pos[executed - 1]), np.array(des_vel[executed - 1]))
        step_rewards = tracked.rewards
        total = float(step_rewards @ self._discounts[:executed] if seg.gamma != 1.0 else _sum(step_rewards))  # eq. 1
        out = self._segment_info(tracked, info, t0, trigger, des_pos, des_vel)
        return self._observe(obs), total, terminated, truncated, out

    def _checked_params(self, params) -> np.ndarray:
        """``params`` as a float64 vector [num_params], clipped to the parameter bounds (learned tau / delay)."""
        if self._episode_over:
            raise RuntimeError("SegmentWrapper.step called after the episode ended: call reset()")
        params = np.asarray(params, dtype=np.float64).reshape(-1)
        if params.shape[0] != self._num_params:
            raise ValueError(f"action: expected {self._num_params} MP parameters, got {params.shape[0]}")
        if self._clip_params:
            params = np.clip(params, self._param_low, self._param_high)
        return params

    def _plan_start(self) -> tuple[np.ndarray, np.ndarray]:
        """The (position, velocity) [dof] the plan starts from: the last desired state with
        ``condition_on_desired`` (after the first plan), else the measured one."""
        if self.segment_config.condition_on_desired and self._last_desired is not None:
            return self._last_desired
        pos, vel = self.task.mp_state()
        init_pos, init_vel = self._init_pos, self._init_vel  # copies: mp_state gives views of MjData
        init_pos[...] = pos
        init_vel[...] = vel
        return init_pos, init_vel

    def _reject(self, t0: int, des_pos: np.ndarray, des_vel: np.ndarray, penalty: float):
        """The step result of a plan the task's ``check_trajectory`` rejected: nothing simulated, the penalty is the
        reward, the episode ends (terminated)."""
        self._episode_over = True
        info: dict[str, Any] = {
            "segment_length": 0,
            "segment_start": t0,
            "trigger": "invalid_trajectory",
            "success": False,
            "tracking_error": 0.0,
            "control_cost": 0.0,
            "episode_metrics": {"plans_per_episode": float(self._plans)},
        }
        if self.segment_config.return_trajectories:
            info.update(
                step_rewards=np.zeros(0),
                desired_pos=np.array(des_pos),
                desired_vel=np.array(des_vel),
                actual_pos=np.zeros((0, self.num_dof)),
                actual_vel=np.zeros((0, self.num_dof)),
            )
        return self._observe(self._last_obs), float(penalty), True, False, info

    def track_plan(self, plan: SegmentPlan) -> Tracked:
        """Step 5 of the module docstring on the generic path, the segment engine's test oracle: track the plan's
        ``des_pos`` / ``des_vel`` [L, dof] with the controller, the env's ``step`` at every env step, until its L
        steps are done, the episode terminates / is truncated, or (with ``plan.events``) an event trigger fires.
        The returned arrays are views of this wrapper's buffers, valid until its next segment."""
        des_pos, length, events = plan.des_pos, plan.length, plan.events
        env_step, mp_state, track = self.env.step, self.task.mp_state, self._track
        low, high = self._act_low, self._act_high
        action_rows, pos_rows, vel_rows = self._action_rows, self._measured_pos_rows, self._measured_vel_rows
        rewards = self._rewards
        self.controller.prepare(plan.des_pos, plan.des_vel)
        pos, vel = mp_state()
        obs, terminated, truncated, info = self._last_obs, False, False, {}
        executed, trigger = length, "horizon"
        # The per-step loop: controller + clip (into the action record), env step, measured state. Nothing else.
        for i in range(length):
            act = track(i, pos, vel, low, high, action_rows[i])
            obs, reward, terminated, truncated, info = env_step(act)
            rewards[i] = reward
            pos, vel = mp_state()
            pos_rows[i][...] = pos
            vel_rows[i][...] = vel
            if terminated or truncated:
                executed = i + 1
                break
            if events and i + 1 < length:
                event = event_trigger(self.lane, des_pos[i], pos, obs, plan.watched, self._err)
                if event is not None:
                    executed, trigger = i + 1, event
                    break
        n = executed
        views = (self._actions[:n], self._measured_pos[:n], self._measured_vel[:n], rewards[:n])
        return Tracked(obs, n, trigger, terminated, truncated, info, *views)

    def _segment_info(
        self, tracked: Tracked, info: dict[str, Any], t0: int, trigger: str, des_pos: np.ndarray, des_vel: np.ndarray
    ) -> dict[str, Any]:
        """The segment's info (module docstring): the last env step's ``info`` with the segment's entries."""
        executed = tracked.executed
        gap = self._gap[:executed]
        np.subtract(des_pos[:executed], tracked.pos, gap)
        gap *= gap
        distances = _sum(gap, 1)
        np.sqrt(distances, distances)
        tracking = float(_sum(distances)) / executed
        executed_actions = tracked.actions.reshape(-1)  # contiguous rows: a view
        control = float(executed_actions @ executed_actions)
        out = dict(info)
        out.update(
            segment_length=executed, segment_start=t0, trigger=trigger, tracking_error=tracking, control_cost=control
        )
        if self._episode_over:  # merged into the task's own metrics (a new dict: the task's is left as it was)
            out["episode_metrics"] = {**(info.get("episode_metrics") or {}), "plans_per_episode": float(self._plans)}
        if "success" in info:  # only tasks with a success rule report one (the reacher has none)
            out["success"] = bool(info["success"])
        if self.segment_config.return_trajectories:
            out.update(
                step_rewards=tracked.rewards.copy(),
                desired_pos=np.array(des_pos[:executed]),
                desired_vel=np.array(des_vel[:executed]),
                actual_pos=tracked.pos.copy(),
                actual_vel=tracked.vel.copy(),
            )
        return out

    def _phase_values(self, params: np.ndarray) -> tuple[float, float]:
        """(tau, delay) in s of the plan with ``params``."""
        mp = self.primitive
        i = 0
        tau, delay = mp.tau, mp.delay
        if mp.learn_tau:
            tau = float(params[i])
            i += 1
        if mp.learn_delay:
            delay = float(params[i])
        return tau, delay


def _mp_task(env: gym.Env):
    """``env.unwrapped``, checked to implement :class:`~mp3rl.envs.mp_task.MPTaskEnv`."""
    task = env.unwrapped
    for member in ("dt", "mp_num_dof", "context_mask", "mp_state"):
        if not hasattr(task, member):
            raise TypeError(
                f"{type(task).__name__} lacks {member!r}: it does not implement mp3rl.envs.mp_task.MPTaskEnv"
            )
    return task


def _horizon(env: gym.Env, episode_steps: int | None) -> int:
    """The horizon T: ``episode_steps``, else the env spec's ``max_episode_steps``."""
    if episode_steps is None:
        episode_steps = getattr(getattr(env, "spec", None), "max_episode_steps", None)
    if not episode_steps or episode_steps < 1:
        raise ValueError("SegmentWrapper needs episode_steps (the horizon T) or an env spec with max_episode_steps")
    return int(episode_steps)


def _replan_every(segment: SegmentConfig, episode_steps: int) -> int:
    """k in env steps (``replan_every=None`` is T), after checking the segment settings' ranges.

    A k above T is refused, as the sweep validation refuses it: no plan can be longer than the episode, and a clamp
    would record a k that never ran (the paper's black-box setting is k = T, ``replan_every=None``).
    """
    k = segment.replan_every if segment.replan_every is not None else episode_steps
    if int(k) != k or k < 1:
        raise ValueError(f"segment.replan_every must be a positive integer (env steps) or None, got {k!r}")
    if k > episode_steps:
        raise ValueError(
            f"segment.replan_every must be at most the episode length T = {episode_steps} env steps, got {k!r}; "
            "None is black-box (k = T)"
        )
    if segment.max_plans is not None and (int(segment.max_plans) != segment.max_plans or segment.max_plans < 1):
        raise ValueError(f"segment.max_plans must be a positive integer or None, got {segment.max_plans!r}")
    if not 0.0 < segment.gamma <= 1.0:
        raise ValueError(f"segment.gamma must be in (0, 1], got {segment.gamma}")
    if segment.tracking_error_threshold is not None and not segment.tracking_error_threshold > 0:
        raise ValueError(
            f"segment.tracking_error_threshold must be > 0 or None, got {segment.tracking_error_threshold}"
        )
    return int(k)


def _watched_indices(task, watch, obs_dim: int) -> np.ndarray | None:
    """The observation indices [n] of ``segment.replan_on_obs_change`` (a list of indices or the name of one of
    the task's ``observation_groups``); None when nothing is watched."""
    original = watch
    if isinstance(watch, str):
        groups = getattr(task, "observation_groups", {}) or {}
        if watch not in groups:
            raise ValueError(
                f"segment.replan_on_obs_change: {type(task).__name__} has no observation group "
                f"{watch!r}; its groups: {sorted(groups)}"
            )
        watch = groups[watch]
    if watch is None or not len(watch):
        return None
    idx = np.asarray(watch, dtype=np.intp)
    if idx.ndim != 1 or idx.min() < -obs_dim or idx.max() >= obs_dim:
        raise ValueError(f"segment.replan_on_obs_change: indices must lie in [0, {obs_dim}), got {original!r}")
    return idx


_OVERRIDE_KEYS = ("mp_config", "controller", "segment", "env_kwargs")


def _merged(defaults: dict[str, Any], setting: str, part: str) -> dict[str, Any]:
    out = dict(defaults.get("black_box", {}).get(part, {}))
    if setting == "replan":
        out.update(defaults.get("replan", {}).get(part, {}))
    return out


def build_mp_env(
    spec, mp: str | dict[str, Any] = "prodmp", replan_every: int | None = None, **overrides: Any
) -> SegmentWrapper:
    """The MP variant of a registered task (called by :func:`mp3rl.envs.registry.make`).

    Args:
        spec: the task's :class:`~mp3rl.envs.registry.TaskSpec`.
        mp: ``"prodmp"``, ``"promp"`` or ``"dmp"`` (overrides the task default's ``mp_type``), or a dict of
            :class:`MPConfig` overrides (its ``mp_type``, if any, else the task default's type).
        replan_every: k in env steps; ``None`` is black-box (k = T) with the task's "black_box" defaults, an
            integer uses its "replan" defaults (falling back to "black_box" values) with k overridden.
        **overrides: ``mp_config`` (dict of MPConfig fields), ``controller`` (ControllerConfig fields),
            ``segment`` (SegmentConfig fields), ``env_kwargs`` (constructor kwargs of the task env).

    MP values, later ones winning: the task's "black_box" ``mp`` defaults, its "replan" ones (replanning only), the
    setting's ``mp_by_type[<type>]`` entries for the chosen MP type (same order), then ``mp`` / ``mp_config``.
    """
    unknown = sorted(set(overrides) - set(_OVERRIDE_KEYS))
    if unknown:
        raise ValueError(
            f"make({spec.env_id!r}, mp=...): unknown keyword(s) {unknown}; allowed: "
            f"{list(_OVERRIDE_KEYS)} (and mp, replan_every)"
        )
    setting = "black_box" if replan_every is None else "replan"
    defaults = spec.mp_defaults or {}
    mp_values = _mp_values(defaults, setting, _user_mp(mp, overrides.get("mp_config")))
    controller_values = _merged(defaults, setting, "controller")
    controller_values.update(overrides.get("controller") or {})
    segment_values = _merged(defaults, setting, "segment")
    segment_values.update(overrides.get("segment") or {})
    if replan_every is not None:
        segment_values["replan_every"] = replan_every
    else:
        segment_values.setdefault("replan_every", None)
    mp_cfg = from_dict(MPConfig, mp_values, f"{spec.env_id} mp")
    controller_cfg = from_dict(ControllerConfig, controller_values, f"{spec.env_id} controller")
    segment_cfg = from_dict(SegmentConfig, segment_values, f"{spec.env_id} segment")
    env = gym.make(spec.env_id, **dict(overrides.get("env_kwargs") or {})).unwrapped
    wrapper = SegmentWrapper(env, mp_cfg, controller_cfg, segment_cfg, episode_steps=spec.max_episode_steps)
    wrapper.resolved_config = {
        "mp": asdict(mp_cfg),
        "controller": asdict(controller_cfg),
        "segment": asdict(segment_cfg),
    }
    return wrapper


def _user_mp(mp: str | dict[str, Any], mp_config: dict[str, Any] | None) -> dict[str, Any]:
    """The caller's MP values: ``mp`` (a type name or a dict of MPConfig fields), then ``mp_config``; a type name
    that ``mp_config["mp_type"]`` contradicts is refused."""
    user_mp: dict[str, Any] = {}
    if isinstance(mp, dict):
        user_mp.update(mp)
    elif isinstance(mp, str):
        if mp not in MP_TYPES:
            raise ValueError(f"mp: unknown MP type {mp!r}; allowed: {MP_TYPES} (or None for the step-based env)")
        user_mp["mp_type"] = mp
    else:
        raise ValueError(f"mp must be one of {MP_TYPES} or a dict of MPConfig fields, got {mp!r}")
    extra_mp = dict(mp_config or {})
    if isinstance(mp, str) and extra_mp.get("mp_type", mp) != mp:
        raise ValueError(f"mp={mp!r} contradicts mp_config['mp_type']={extra_mp['mp_type']!r}")
    user_mp.update(extra_mp)
    return user_mp


def _mp_values(defaults: dict[str, Any], setting: str, user_mp: dict[str, Any]) -> dict[str, Any]:
    """The MP values of the setting, later ones winning (see :func:`build_mp_env`). Task defaults of the chosen MP
    type ("mp_by_type": {type: {...}} in a setting) come after the setting's common "mp" values and before the
    user's: e.g. box pushing's black-box ProMP has its own weights scale and bandwidth."""
    mp_values = _merged(defaults, setting, "mp")
    mp_type = user_mp.get("mp_type", mp_values.get("mp_type", MPConfig.mp_type))
    by_type = dict(defaults.get("black_box", {}).get("mp_by_type", {}).get(mp_type, {}))
    if setting == "replan":
        by_type.update(defaults.get("replan", {}).get("mp_by_type", {}).get(mp_type, {}))
    mp_values.update(by_type)
    mp_values.update(user_mp)
    return mp_values
