"""The segment engine: one planned segment of each of M MP envs, tracked in lockstep (paper section 3, Figure 1).

The segment wrapper (:mod:`mp3rl.envs.segment_wrapper`) plans a segment and turns a tracked one into its step result;
this module tracks the plans. ``SegmentWrapper.step(params)`` tracks its one plan with its own
:class:`SegmentTracker` of M = 1 envs; :func:`step_segments` (the rollout actor's step of its M envs) tracks the plans
of compatible envs with one tracker of M envs. Either way each env's segment is the one of the generic per-step path
(the task's ``step`` at every env step, ``SegmentWrapper.track_plan``), bit for bit.

Per env step i = 0 .. L-1 of the M plans, a :class:`SegmentTracker`

1. computes the commands a_i = clip(f(q^d_{t+i+1}, q_{t+i})) of the M envs into the hook's ``ctrl`` ``[M, nu]`` from
   its measured state ``pos`` / ``vel`` ``[M, dof]``: the PD law once on the batch where the M controllers are PD
   controllers with the same gains (elementwise, so each env's command is the one its own controller computes, bit
   for bit), else each env's controller;
2. calls the hook's ``step``: each env still running takes its env step with its command, and its measured state
   lands in ``pos`` / ``vel`` (a reward the hook computes per step in the rewards record ``[M, L]``); the tracker
   copies the commands and positions (and the velocities where a lane records them) into its records
   ``[M, L, ...]``;
3. ends an env's segment after this step when its episode ended (terminated / truncated), its plan is done, or, where
   the plan allows events, the tracking error ||q^d - q|| exceeds ``segment.tracking_error_threshold`` or a watched
   observation entry changed since the segment start.

When every env's segment has ended, the hook's ``end`` fills the rewards it did not write per step (a task may compute
a segment's rewards at once from what its ``step`` recorded) and gives each env's observation, info, terminated and
truncated of its last step.

The hook (the contract in :mod:`mp3rl.envs.mp_task`): a task class with ``segment_hook(tasks)`` makes the hook of M of
its envs (Reacher5d: only the physics per step, the rewards at the segment's end; box pushing: no observation or
info per step). Every other env, and an env watched for observation changes (its observation is needed every step) or
wrapped in gymnasium wrappers below the segment wrapper, gets :class:`StepHook`: each env's own ``step`` per env step.
Which arrays a hook hands the engine is the hook's choice: one env with live views of its state hands MuJoCo's own
(:func:`state_arrays`; Reacher5d also its ``data.ctrl``), so that nothing is copied between the engine and MuJoCo.

Envs are tracked together (:func:`step_segments`) when their :func:`lane_key` is equal: the same task class and hook
(``segment_key`` of a task with a hook), the same controller gains (PD) or controller class, and the same action
bounds. Their plans may differ in start step and length.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from mp3rl.envs.controllers import PDController, clip_into

_multiply, _subtract = np.multiply, np.subtract


class SegmentPlan(NamedTuple):
    """A planned segment, between ``SegmentWrapper.begin_segment`` and ``SegmentWrapper.end_segment``.

    Attributes:
        t0: env step index the segment starts at. length: L, env steps planned.
        des_pos, des_vel: the desired positions / velocities ``[L, dof]`` for the env times t0+1 .. t0+L.
        events: whether event triggers may cut the segment (never for the last allowed plan).
        watched: the watched observation entries at the segment start (``segment.replan_on_obs_change``), or None.
    """

    t0: int
    length: int
    des_pos: np.ndarray
    des_vel: np.ndarray
    events: bool
    watched: np.ndarray | None = None


class Lane(NamedTuple):
    """What the engine needs of one MP env, fixed when its segment wrapper is built.

    Attributes:
        env: what the wrapper steps (the task env, or a gymnasium wrapper stack over it).
        task: ``env.unwrapped`` (implements :class:`~mp3rl.envs.mp_task.MPTaskEnv`).
        controller: the tracking controller (``prepare`` / ``step_clipped``, :mod:`mp3rl.envs.controllers`).
        action_low, action_high: the env's action bounds ``[nu]``.
        tracking_error_threshold: ||q^d - q|| above which an event ends the segment, or None.
        watch: the observation indices whose change ends the segment, or None.
        record_velocity: whether the segment's measured velocities are recorded (``Tracked.vel``; the wrapper
            returns them with ``segment.return_trajectories``).
    """

    env: Any
    task: Any
    controller: Any
    action_low: np.ndarray
    action_high: np.ndarray
    tracking_error_threshold: float | None
    watch: np.ndarray | None
    record_velocity: bool = True


class Tracked(NamedTuple):
    """One env's tracked segment. The arrays are views of the tracker's records, valid until its next segment.

    Attributes:
        obs, info: the observation and info of the segment's last env step.
        executed: n, the env steps taken. trigger: ``"horizon"`` or the event that cut the segment.
        terminated, truncated: as the last env step returned them.
        actions: ``[n, nu]`` the executed (clipped) commands. pos, vel: ``[n, dof]`` the measured state after each step
            (``vel`` None where no lane of the tracker records velocities, :attr:`Lane.record_velocity`).
        rewards: ``[n]`` the env steps' rewards.
    """

    obs: Any
    executed: int
    trigger: str
    terminated: Any
    truncated: Any
    info: dict[str, Any]
    actions: np.ndarray
    pos: np.ndarray
    vel: np.ndarray | None
    rewards: np.ndarray


def state_arrays(tasks: Sequence[Any]) -> tuple[np.ndarray, np.ndarray, bool]:
    """The measured-state arrays ``pos`` / ``vel`` ``[M, dof]`` a hook of M envs hands the engine, and whether they are
    live. One env with live views of its state (``mp_state_views``, :mod:`mp3rl.envs.mp_task`: MuJoCo's own arrays)
    hands those views as ``[1, dof]``: the engine reads the state straight from them and nothing is copied per step.
    Otherwise buffers, into which the hook copies each env's ``mp_state`` after its step."""
    views = getattr(tasks[0], "mp_state_views", None) if len(tasks) == 1 else None
    if views is not None:
        return views[0][None], views[1][None], True
    dof = int(tasks[0].mp_num_dof)
    return np.zeros((len(tasks), dof)), np.zeros((len(tasks), dof)), False


class StepHook:
    """The per-step hook of every task without ``segment_hook``: each env's own ``step`` at every env step.

    Each env's ``step`` gets its row of the buffer ``ctrl`` ``[M, nu]``; the measured state is :func:`state_arrays`'
    (an env's ``mp_state`` copied into its rows after its step, unless the views are live).

    Args:
        lanes: the M envs' lanes.

    Attributes:
        last: per env, (observation, info, terminated, truncated) of its last env step (the observation-change
            trigger reads the observation).
    """

    def __init__(self, lanes: Sequence[Lane]):
        self.envs = [lane.env for lane in lanes]
        self._states = [lane.task.mp_state for lane in lanes]
        m, nu = len(self.envs), lanes[0].action_low.shape[0]
        self.ctrl = np.zeros((m, nu))
        self.pos, self.vel, self._live = state_arrays([lane.task for lane in lanes])
        self.last: list[tuple] = [(None, {}, False, False)] * m
        self._refs: list[tuple] = []

    def begin(self, length: int, actions: np.ndarray, rewards: np.ndarray) -> None:
        """Called once per segment: each env's ``step`` is looked up here (a recorder may shadow it); the start state
        into the buffers."""
        rows = zip(self.envs, self.ctrl, self.pos, self.vel, self._states, rewards)
        self._refs = [(env.step, ctrl, pos, vel, state, reward) for env, ctrl, pos, vel, state, reward in rows]
        if not self._live:
            for _, _, pos, vel, state, _ in self._refs:
                p, v = state()
                pos[...] = p
                vel[...] = v

    def step(self, i: int, active: list[int]) -> Sequence[int]:
        """Env step ``i`` of each env in ``active`` with its row of ``ctrl``: its reward into ``rewards[j, i]``, its
        measured state into its rows of ``pos`` / ``vel`` (buffers); returns the envs whose episode ended."""
        ended: Sequence[int] = ()
        refs, last, live = self._refs, self.last, self._live
        for j in active:
            env_step, ctrl, pos, vel, state, reward = refs[j]
            obs, reward[i], terminated, truncated, info = env_step(ctrl)
            if not live:
                p, v = state()
                pos[...] = p
                vel[...] = v
            last[j] = (obs, info, terminated, truncated)
            if terminated or truncated:
                ended = [*ended, j]
        return ended

    def end(self, lengths: list[int]) -> list[tuple]:
        """(observation, info, terminated, truncated) of each env's last step (the rewards are all written)."""
        return self.last


def lane_key(lane: Lane) -> tuple:
    """Lanes with equal keys can be tracked by one tracker: the same hook and task class, controller gains (PD) or
    controller class, and action bounds."""
    task, controller = lane.task, lane.controller
    own_hook = lane.env is task and lane.watch is None and getattr(task, "segment_hook", None) is not None
    hook = ("task", type(task), getattr(task, "segment_key", None)) if own_hook else ("step", type(task))
    if type(controller) is PDController and controller.bias is None:
        # read-only arrays: fixed for the controller's life
        control: tuple = ("pd", controller.p_gains.tobytes(), controller.d_gains.tobytes())
    else:
        control = ("own", type(controller))
    return (*hook, *control, lane.action_low.tobytes(), lane.action_high.tobytes())


class SegmentTracker:
    """Tracks one planned segment of each of M envs in lockstep (module docstring); owns the records.

    Args:
        lanes: the M envs' lanes, with equal :func:`lane_key`.
    """

    # records and scratch, written before they are read in every segment; the lanes and the hook are configuration
    snapshot_skip = frozenset(
        {"lanes", "hook", "_pd", "_bounds", "_rows", "_records", "_torque", "_scratch", "_err", "_record_velocity"}
    )

    def __init__(self, lanes: Sequence[Lane]):
        self.lanes = tuple(lanes)
        if not self.lanes:
            raise ValueError("SegmentTracker: no lanes")
        keys = {lane_key(lane) for lane in self.lanes}
        if len(keys) != 1:
            raise ValueError("SegmentTracker: the lanes differ in hook, controller or action bounds")
        first = self.lanes[0]
        m, dof = len(self.lanes), int(first.task.mp_num_dof)
        if lane_key(first)[0] == "task":
            self.hook = type(first.task).segment_hook([lane.task for lane in self.lanes])
        else:
            self.hook = StepHook(self.lanes)
        controller = first.controller
        self._pd = None
        if type(controller) is PDController and controller.bias is None:
            # gains tiled to [M, dof]: a flat elementwise product is faster than a broadcast over rows of dof entries
            self._pd = (np.tile(controller.p_gains, (m, 1)), np.tile(controller.d_gains, (m, 1)), controller.unit_p)
        # the action bounds tiled to [M, nu] likewise: a clip that broadcasts [nu] bounds costs ~3x one of equal shapes
        self._bounds = (np.tile(first.action_low, (m, 1)), np.tile(first.action_high, (m, 1)))
        # per env, its rows of the hook's arrays and of the bounds (the controllers of other classes take [dof] rows)
        self._rows = list(zip(self.hook.ctrl, self.hook.pos, self.hook.vel, *self._bounds))
        self._record_velocity = any(lane.record_velocity for lane in self.lanes)
        self._torque, self._scratch = np.zeros((m, dof)), np.zeros((m, dof))
        self._records: tuple = ()  # the record buffers, grown to the longest segment, and their views
        self._grow(0)
        self._err = np.zeros(dof)

    def _grow(self, length: int) -> tuple:
        """The records for segments of up to ``length`` env steps (zeros at first: rows an env did not reach stay
        finite): feedforward, actions, positions, velocities (None where not recorded) ``[M, capacity, ...]``,
        rewards ``[M, capacity]``, the per-step ``[M, ...]`` views of the first four, and per env its views of the
        actions, positions, velocities and rewards (what :class:`Tracked` slices)."""
        m, dof = len(self.lanes), self._torque.shape[1]
        nu = self.lanes[0].action_low.shape[0]
        ff, actions, pos = np.zeros((m, length, dof)), np.zeros((m, length, nu)), np.zeros((m, length, dof))
        vel = np.zeros((m, length, dof)) if self._record_velocity else None
        arrays = (ff, actions, pos, vel, np.zeros((m, length)))
        rows = tuple(None if a is None else list(a.transpose(1, 0, 2)) for a in arrays[:4])
        per_env = list(zip(actions, pos, [None] * m if vel is None else vel, arrays[4]))
        self._records = (*arrays, *rows, per_env)
        return self._records

    def track(self, plans: Sequence[SegmentPlan]) -> list[Tracked]:
        """Track plan j on env j (module docstring, steps 1-3); one :class:`Tracked` per env."""
        lanes, hook, m = self.lanes, self.hook, len(self.lanes)
        if len(plans) != m:
            raise ValueError(f"SegmentTracker.track: {m} envs but {len(plans)} plans")
        lengths = [plan.length for plan in plans]
        length = max(lengths)
        records = self._records
        if records[4].shape[1] < length:  # grown to the longest segment
            records = self._grow(length)
        ff, actions, _, _, rewards, ff_rows, act_rows, pos_rows, vel_rows, per_env = records
        pd = self._pd
        for j, (lane, plan) in enumerate(zip(lanes, plans)):
            lane.controller.prepare(plan.des_pos, plan.des_vel)
            if pd is not None:
                ff[j, : plan.length] = lane.controller.feedforward
        active = list(range(m))
        executed, triggers = list(lengths), ["horizon"] * m
        # per step only where a segment can end before the longest plan: an event, or plans of unequal length
        checking = min(lengths) != length or any([plan.events for plan in plans])
        # the hook's arrays: the commands are clipped into ctrl, the measured state is read from pos / vel
        ctrl, pos, vel = hook.ctrl, hook.pos, hook.vel
        torque, scratch = self._torque, self._scratch
        low, high = self._bounds
        hook.begin(length, actions, rewards)
        step = hook.step
        p_gains, d_gains, unit_p = pd if pd is not None else (None, None, False)
        controllers = None if pd is not None else [lane.controller for lane in lanes]
        rows = self._rows
        for i in range(length):
            if controllers is None:  # PDController.step_clipped on the [M, dof] batch
                if unit_p:
                    _subtract(ff_rows[i], pos, torque)
                else:
                    _multiply(p_gains, pos, scratch)
                    _subtract(ff_rows[i], scratch, torque)
                _multiply(d_gains, vel, scratch)
                _subtract(torque, scratch, torque)
                clip_into(torque, low, high, ctrl)
            else:
                for j in active:
                    ctrl_row, pos_row, vel_row, low_row, high_row = rows[j]
                    controllers[j].step_clipped(i, pos_row, vel_row, low_row, high_row, ctrl_row)
            ended = step(i, active)
            act_rows[i][...] = ctrl
            pos_rows[i][...] = pos
            if vel_rows is not None:
                vel_rows[i][...] = vel
            if ended or checking:
                active = self._still_running(i, active, ended, plans, executed, triggers, pos)
                if not active:
                    break
        outputs = hook.end(executed)
        results = []
        for n, trigger, (obs, info, terminated, truncated), (act, pos_j, vel_j, rew) in zip(
            executed, triggers, outputs, per_env
        ):
            velocities = None if vel_j is None else vel_j[:n]
            results.append(
                Tracked(obs, n, trigger, terminated, truncated, info, act[:n], pos_j[:n], velocities, rew[:n])
            )
        return results

    def _still_running(self, i, active, ended, plans, executed, triggers, pos) -> list[int]:
        """The envs of ``active`` whose segment goes on after env step ``i``; for the others, the steps executed and
        the trigger (an ended episode first, then the plan's end, then an event: tracking error before an
        observation change)."""
        running = []
        for j in active:
            plan = plans[j]
            stop = j in ended or i + 1 >= plan.length
            if not stop and plan.events:
                trigger = self._event(j, plan.des_pos[i], pos[j], plan.watched)
                if trigger is not None:
                    stop, triggers[j] = True, trigger
            if stop:
                executed[j] = i + 1
            else:
                running.append(j)
        return running

    def _event(self, j: int, desired: np.ndarray, pos: np.ndarray, watched: np.ndarray | None) -> str | None:
        """:func:`event_trigger` of env ``j`` (a watched env has the StepHook: :func:`lane_key`)."""
        lane = self.lanes[j]
        obs = self.hook.last[j][0] if lane.watch is not None else None
        return event_trigger(lane, desired, pos, obs, watched, self._err)


def event_trigger(lane: Lane, desired, pos, obs, watched, err: np.ndarray) -> str | None:
    """The event that ends a segment after an env step, if any: ``"tracking_error"`` (||q^d - q|| of the desired and
    measured positions ``[dof]`` above ``lane.tracking_error_threshold``) or ``"observation_change"`` (an entry of
    ``obs`` at ``lane.watch`` differs from ``watched``, its value at the segment start); ``err`` is a ``[dof]``
    scratch."""
    threshold = lane.tracking_error_threshold
    if threshold is not None:
        np.subtract(desired, pos, out=err)
        if math.sqrt(float(err @ err)) > threshold:
            return "tracking_error"
    if lane.watch is not None and not np.array_equal(np.asarray(obs).reshape(-1)[lane.watch], watched):
        return "observation_change"
    return None


# Trackers of the groups step_segments has seen, by the ids of their envs (the tracker holds the envs, so an id is
# not reused while it is cached); cleared when it outgrows a rollout actor's few groups.
_TRACKERS: dict[tuple[int, ...], SegmentTracker] = {}
_MAX_TRACKERS = 64


def step_segments(envs: Sequence[Any], params: Sequence[np.ndarray] | np.ndarray) -> list[tuple]:
    """``[env.step(p) for env, p in zip(envs, params)]``, with the plans of MP envs of equal :func:`lane_key` tracked
    by one tracker (module docstring). ``envs`` may mix any gymnasium envs; those that are not segment wrappers (no
    ``lane``), or have the fast path off (``use_fast_path``), are stepped as they are.

    Returns:
        one ``(observation, reward, terminated, truncated, info)`` per env, in the order of ``envs``.
    """
    if len(envs) != len(params):
        raise ValueError(f"step_segments: {len(envs)} envs but {len(params)} parameter vectors")
    if len({id(env) for env in envs}) != len(envs):  # an env listed twice takes its steps one after the other
        return [env.step(p) for env, p in zip(envs, params)]
    results: list[tuple | None] = [None] * len(envs)
    groups: dict[tuple, list[tuple[int, Any, np.ndarray]]] = {}
    for j, (env, p) in enumerate(zip(envs, params)):
        key = getattr(env, "lane_key", None)
        if key is None or not env.use_fast_path:
            results[j] = env.step(p)
        else:
            groups.setdefault(key, []).append((j, env, p))
    for members in groups.values():
        if len(members) == 1:  # the env's own tracker (M = 1)
            j, env, p = members[0]
            results[j] = env.step(p)
            continue
        planned = []
        for j, env, p in members:
            plan = env.begin_segment(p)
            if isinstance(plan, SegmentPlan):
                planned.append((j, env, plan))
            else:  # rejected by the task: already finished
                results[j] = plan
        if planned:
            for (j, env, plan), tracked in zip(planned, _track_together(planned)):
                results[j] = env.end_segment(plan, tracked)
    return results  # type: ignore[return-value]


def _track_together(members: list[tuple[int, Any, SegmentPlan]]) -> list[Tracked]:
    """The plans of ``members`` ((index, wrapper, plan) of envs with equal :func:`lane_key`) tracked by one tracker."""
    envs = [env for _, env, _ in members]
    key = tuple(id(env) for env in envs)
    tracker = _TRACKERS.get(key)
    if tracker is None or any(a is not env.lane for a, env in zip(tracker.lanes, envs)):
        if len(_TRACKERS) >= _MAX_TRACKERS:
            _TRACKERS.clear()
        tracker = _TRACKERS[key] = SegmentTracker([env.lane for env in envs])
    return tracker.track([plan for _, _, plan in members])
