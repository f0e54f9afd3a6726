"""One segment of each of M MP envs, tracked in lockstep: the rollout actor's step of its M envs.

``step_segments(envs, params)`` returns what ``[env.step(p) for env, p in zip(envs, params)]`` returns, result for
result. Where it can, it tracks the M plans together, one env step of all M envs at a time:

* the PD law and the clip to the action bounds run once on the ``[M, dof]`` batch (elementwise, so each env's
  action is the one its own controller computes, bit for bit),
* the task's ``batch_fast_step`` advances every env's physics and computes the rewards (Reacher5d vectorised over
  the batch and the segment, once at its end; box pushing calls each env's ``fast_step``),
* at the end each wrapper gets its rows (actions, measured states, rewards) and finishes its segment
  (:meth:`~mp3rl.envs.segment_wrapper.SegmentWrapper.end_segment`) as if it had tracked the plan alone.

Why: a Reacher5d env step is ~17 us of physics, and per-env Python (controller, reward, bookkeeping) costs about a
third of that; over a batch those ufunc calls are shared by the M envs (issue 17, goal 1).

An env tracked on its own (a group of one, or ``SegmentWrapper.step`` through :func:`step_one`) whose task has a
lone segment (``end_lone_segment``: Reacher5d) runs no task code per step (:func:`_track_alone`): the PD law
clipped straight into ``data.ctrl``, ``mj_step`` and ``mj_kinematics``, copies of the action, the measured state
and the task's ``lone_segment_records`` views; the task computes the rewards once at the segment's end. Any other
env tracked alone takes :meth:`~mp3rl.envs.segment_wrapper.SegmentWrapper.track_plan`.

Envs are tracked together when they have the same task class with ``batch_fast_step`` and equal ``batch_key``, a PD
controller without bias with the same gains, the same action bounds and trajectory recording, start their
segments at the same env step with the same length, use the fast path, and have no event triggers (those read
every env's state per step; such segments are tracked one env at a time, as is any env that fits no group).
Tasks with ``batch_fast_step`` end episodes only at the horizon (no termination inside a segment).

The task contract (:mod:`mp3rl.envs.mp_task`):
``batch_fast_step(tasks, actions [L, M, nu], rewards [L, M], i, pos [M, dof], vel [M, dof]) -> last`` is called on
``tasks[0]`` once per step i = 0 .. L-1 of the segment: it takes each task's env step with its action
``actions[i, j]``, writes the measured positions / velocities of the controlled DoF into ``pos`` / ``vel``, and
returns whether this was the episode's last step (the same for all: they step in lockstep from the same step). The
rewards ``rewards[:, j]`` must be written by the segment's last call (i = L-1), which may compute them for the
whole segment at once; afterwards each task answers ``step_outputs()`` for its last step.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from mp3rl.envs.controllers import PDController, clip_into
from mp3rl.envs.segment_wrapper import SegmentPlan, SegmentWrapper

_multiply, _subtract = np.multiply, np.subtract


def step_segments(envs: Sequence[Any], params: Sequence[np.ndarray] | np.ndarray) -> list[tuple]:
    """``[env.step(p) for env, p in zip(envs, params)]``, with the plans of compatible MP envs tracked in lockstep
    (module docstring). ``envs`` may mix any gymnasium envs; those that are not segment wrappers are stepped as is.

    Returns:
        one ``(observation, reward, terminated, truncated, info)`` per env, in the order of ``envs``.
    """
    if len(envs) != len(params):
        raise ValueError(f"step_segments: {len(envs)} envs but {len(params)} parameter vectors")
    if len({id(env) for env in envs}) != len(envs):  # an env listed twice takes its steps one after the other
        return [env.step(p) for env, p in zip(envs, params)]
    results: list[tuple | None] = [None] * len(envs)
    groups: dict[tuple, list[tuple[int, SegmentWrapper, SegmentPlan]]] = {}
    for j, (env, p) in enumerate(zip(envs, params)):
        if not isinstance(env, SegmentWrapper):
            results[j] = env.step(p)
            continue
        plan = env.begin_segment(p)
        if not isinstance(plan, SegmentPlan):  # rejected by the task: already finished
            results[j] = plan
            continue
        groups.setdefault(_group_key(env, plan), []).append((j, env, plan))
    for key, members in groups.items():
        if key[0] is None or len(members) == 1:
            for j, env, plan in members:
                results[j] = env.end_segment(plan, _track_one(env, plan, key))
            continue
        for (j, env, plan), tracked in zip(members, _track_together(members)):
            results[j] = env.end_segment(plan, tracked)
    return results  # type: ignore[return-value]


def step_one(env: SegmentWrapper, params: np.ndarray) -> tuple:
    """``step_segments([env], [params])[0]`` for one segment wrapper, without the grouping: what
    ``SegmentWrapper.step`` does with the fast path on."""
    plan = env.begin_segment(params)
    if not isinstance(plan, SegmentPlan):  # rejected by the task: already finished
        return plan
    return env.end_segment(plan, _track_one(env, plan, _group_key(env, plan)))


def _track_one(env: SegmentWrapper, plan: SegmentPlan, key: tuple) -> tuple:
    """The ``track_plan`` result of an env tracked on its own (``key``: its :func:`_group_key`): through its task's
    lone segment (:func:`_track_alone`) where the task has one and the env fits the lockstep path, else
    :meth:`~mp3rl.envs.segment_wrapper.SegmentWrapper.track_plan`."""
    if key[0] is not None and hasattr(key[0], "end_lone_segment"):
        return _track_alone(env, plan)
    return env.track_plan(plan)


def _group_key(env: SegmentWrapper, plan: SegmentPlan) -> tuple:
    """Envs with equal keys can be tracked together; a key starting with None means "track this one alone"."""
    if plan.events or not env.use_fast_path or env._obs_change_idx is not None:
        return (None, id(env))
    static = env.__dict__.get("_lockstep_key")
    if static is None:  # what never changes for an env: computed once
        static = env._lockstep_key = _static_key(env)
    if static[0] is None:
        return (None, id(env))
    return (*static, plan.t0, plan.length)


def _static_key(env: SegmentWrapper) -> tuple:
    """The part of :func:`_group_key` fixed at the env's construction (task, controller, bounds, recording)."""
    task, controller = env.task, env.controller
    if (
        env.env is not task
        or getattr(task, "batch_fast_step", None) is None
        or type(controller) is not PDController
        or controller.bias is not None
    ):
        return (None,)
    return (
        type(task),
        getattr(task, "batch_key", None),
        controller.p_gains.tobytes(),  # read-only arrays: fixed for the controller's life
        controller.d_gains.tobytes(),
        env._act_low.tobytes(),
        env._act_high.tobytes(),
        bool(env.segment_config.return_trajectories),
    )


def _tiled_gains(controller: PDController, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The controller's gains tiled to ``[m, dof]`` (a flat elementwise product is faster than a broadcast over rows
    of dof entries), made once per batch size and kept on the controller (its gains are read-only)."""
    cache = controller.__dict__.setdefault("_lockstep_gains", {})
    if m not in cache:
        cache[m] = (np.tile(controller.p_gains, (m, 1)), np.tile(controller.d_gains, (m, 1)))
    return cache[m]


def _track_alone(env: SegmentWrapper, plan: SegmentPlan) -> tuple:
    """Track the plan of one env whose task has ``end_lone_segment`` (mp_task contract): per env step only the PD
    law (clipped straight into ``data.ctrl``), ``do_simulation`` inlined (``mj_step`` of ``frame_skip`` steps, then
    ``mj_kinematics``) and copies of the measured state and of the task's ``lone_segment_records`` views; the task
    computes the segment's rewards from those rows at its end. Fills the wrapper's action / measured-state / reward
    rows; returns the ``track_plan`` result."""
    task, controller = env.task, env.controller
    length = plan.length
    controller.prepare(plan.des_pos, plan.des_vel)
    feedforward = controller.feedforward
    pos, vel = task.mp_state()  # views of MjData (contract): the measured state after every step
    model, data, nstep = task.model, task.data, task.frame_skip
    ctrl = data.ctrl
    sources = task.lone_segment_records()  # views of MjData: asked for every segment (never kept)
    cache = env.__dict__.setdefault("_lone_records", {})  # per segment length: the record buffers and their rows
    if length not in cache:
        buffers = tuple(np.empty((length, *source.shape)) for source in sources)
        cache[length] = (buffers, tuple(list(rows) for rows in buffers))
    records, record_rows = cache[length]
    pairs = tuple(zip(sources, record_rows))
    # the wrapper's buffers as lists of row views: "row[...] = x" is half the cost of "buffer[i] = x"
    action_rows, pos_rows = env._action_rows, env._measured_pos_rows
    vel_rows = env._measured_vel_rows if env.segment_config.return_trajectories else None
    torque, scratch = np.empty(pos.shape), np.empty(pos.shape)
    p_gains, d_gains, unit_p = controller.p_gains, controller.d_gains, controller.unit_p
    low, high = env._act_low, env._act_high
    step, kinematics = mujoco.mj_step, mujoco.mj_kinematics
    # The PD law of PDController.step_clipped (as in _track_together), the action clipped into data.ctrl.
    for i in range(length):
        if unit_p:
            _subtract(feedforward[i], pos, torque)
        else:
            _multiply(p_gains, pos, scratch)
            _subtract(feedforward[i], scratch, torque)
        _multiply(d_gains, vel, scratch)
        _subtract(torque, scratch, torque)
        clip_into(torque, low, high, ctrl)
        step(model, data, nstep)
        kinematics(model, data)
        action_rows[i][...] = ctrl
        pos_rows[i][...] = pos
        if vel_rows is not None:
            vel_rows[i][...] = vel
        for source, rows in pairs:
            rows[i][...] = source
    last = task.end_lone_segment(env._actions[:length], records, env._rewards[:length])
    obs, info = task.step_outputs()
    return (obs, length, "horizon", False, bool(last), info)


def _track_together(members: list[tuple[int, SegmentWrapper, SegmentPlan]]) -> list[tuple]:
    """Track the plans of ``members`` (one group of :func:`_group_key`) one env step of all at a time; fill each
    wrapper's action / measured-state / reward rows. Returns each member's ``track_plan`` result."""
    wrappers = [env for _, env, _ in members]
    first = wrappers[0]
    length, m, dof = members[0][2].length, len(members), first.num_dof
    controller: PDController = first.controller  # type: ignore[assignment]
    feedforward = np.empty((length, m, dof))
    pos, vel = np.empty((m, dof)), np.empty((m, dof))
    for g, (_, env, plan) in enumerate(members):
        env.controller.prepare(plan.des_pos, plan.des_vel)
        feedforward[:, g] = env.controller.feedforward
        pos[g], vel[g] = env.task.mp_state()
    record = bool(first.segment_config.return_trajectories)
    actions = np.empty((length, m, first._act_low.shape[0]))
    rewards = np.empty((length, m))
    pos_rows = np.empty((length, m, dof))
    vel_rows = np.empty((length, m, dof)) if record else None
    torque, scratch = np.empty((m, dof)), np.empty((m, dof))
    tasks = [env.task for env in wrappers]
    batch_step = tasks[0].batch_fast_step
    p_gains, d_gains = _tiled_gains(controller, m)
    unit_p = controller.unit_p
    low, high = first._act_low, first._act_high
    last = False
    # The PD law of PDController.step_clipped, elementwise over the batch, then every env's step.
    for i in range(length):
        if unit_p:
            _subtract(feedforward[i], pos, torque)
        else:
            _multiply(p_gains, pos, scratch)
            _subtract(feedforward[i], scratch, torque)
        _multiply(d_gains, vel, scratch)
        _subtract(torque, scratch, torque)
        clip_into(torque, low, high, actions[i])
        last = batch_step(tasks, actions, rewards, i, pos, vel)
        pos_rows[i] = pos
        if vel_rows is not None:
            vel_rows[i] = vel
    tracked = []
    for g, env in enumerate(wrappers):
        env._actions[:length] = actions[:, g]
        env._rewards[:length] = rewards[:, g]
        env._measured_pos[:length] = pos_rows[:, g]
        if vel_rows is not None:
            env._measured_vel[:length] = vel_rows[:, g]
        obs, info = env.task.step_outputs()
        tracked.append((obs, length, "horizon", False, bool(last), info))
    return tracked
