"""Configuration of an MP task: movement primitive, tracking controller and segment (replanning) settings.

These are the keys of a task's ``mp_defaults`` (see :mod:`mp3rl.envs.registry`) and of user overrides. Every field
has the paper's (or, where the paper is silent, the authors' code's) value as default; the per-task values live in
the task modules. Units: seconds for times, env steps for ``replan_every``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Literal


@dataclass
class MPConfig:
    """Movement primitive (paper section 3.1, appendix B).

    Attributes:
        mp_type: ``"prodmp"``, ``"promp"`` or ``"dmp"``.
        num_dof: controlled DoF (set from the task env).
        phase: ``"exp"`` (exponential decay x = exp(-alpha_phase t / tau)) or ``"linear"`` (x = t / tau);
            ``None``: the MP type's usual one (exp for ProDMP / DMP, linear for ProMP, as fancy_gym).
        alpha_phase: phase decay rate (exp phase).
        tau: trajectory duration in s; ``None`` means the episode duration T * dt.
        delay: start time t0 in s (trajectory holds its initial state before it).
        learn_tau / learn_delay: append tau / delay to the parameter vector (table tennis, beer pong release time).
        tau_bound / delay_bound: (low, high) in s for the learned values.
        num_basis: RBF basis functions per DoF (ProDMP: the goal basis comes on top).
        basis_bandwidth_factor: RBF width relative to the centre spacing.
        num_basis_outside: extra centres beyond the phase range.
        num_basis_zero_start / num_basis_zero_goal: ProMP zero-padded basis at the start / end ("number zero basis").
        alpha: DMP spring constant (beta = alpha / 4, critically damped).
        weights_scale / goal_scale: multiply the weights / the goal parameter.
        auto_scale_basis: divide each ProDMP basis column by its maximum.
        relative_goal: the goal is an offset from the position at the (re)planning time (ProMP: the weights are).
        disable_goal: the goal is not learned: it is the position at the (re)planning time.
        basis_dt: time step of the ProDMP basis pre-computation grid in s; ``None`` picks the default (1e-4 tau;
            the basis integrals are exact per grid interval, so the grid only sets the interpolation error).

    Which fields apply to which MP type: see :mod:`mp3rl.envs.primitives.factory` (fields that do not apply are
    ignored, so one task default serves every MP type). Parameter vector layout: [tau] [delay] then per DoF its
    weights and (ProDMP / DMP, unless disable_goal) its goal.
    """

    mp_type: Literal["prodmp", "promp", "dmp"] = "prodmp"
    num_dof: int = 1
    phase: Literal["exp", "linear"] | None = None
    alpha_phase: float = 3.0
    tau: float | None = None
    delay: float = 0.0
    learn_tau: bool = False
    learn_delay: bool = False
    tau_bound: tuple[float, float] = (0.5, 1.5)
    delay_bound: tuple[float, float] = (0.0, 0.0)
    num_basis: int = 5
    basis_bandwidth_factor: float = 3.0
    num_basis_outside: int = 0
    num_basis_zero_start: int = 0
    num_basis_zero_goal: int = 0
    alpha: float = 25.0
    weights_scale: float = 1.0
    goal_scale: float = 1.0
    auto_scale_basis: bool = False
    relative_goal: bool = False
    disable_goal: bool = False
    basis_dt: float | None = None


@dataclass
class ControllerConfig:
    """Tracking controller turning the desired trajectory into env actions.

    Attributes:
        type: ``"pd"`` (torque = p (q_d - q) + d (dq_d - dq)), ``"position"`` (action = q_d), ``"velocity"``
            (action = dq_d) or ``"metaworld"`` (end-effector position delta + gripper command).
        p_gains / d_gains: scalar or per-DoF gains.
        gain: proportional factor of the Meta-World controller.
    """

    type: Literal["pd", "position", "velocity", "metaworld"] = "pd"
    p_gains: float | list[float] = 1.0
    d_gains: float | list[float] = 0.1
    gain: float = 1.0


@dataclass
class SegmentConfig:
    """When to replan and what the policy sees (paper section 3.2-3.4; event triggers: section 5's limitation).

    Attributes:
        replan_every: planning horizon k in env steps; ``None`` is black-box (k = T, one segment per episode).
        max_plans: at most this many plans per episode (the last segment then runs to the episode end; event
            triggers do not cut it).
        condition_on_desired: start a new plan from the last desired position / velocity instead of the measured
            one (``False``: the paper's appendix B, "the current robot state"; ``True``: fancy_gym's
            ``condition_on_desired``). With ``True`` the replanning observation gains that desired state (2 x dof
            entries before t / T), since the plan depends on it.
        gamma: discount inside a segment, R = sum_i gamma^i r_{t+i} (eq. 1). The algorithms' env kwargs
            (:func:`mp3rl.algorithms.registry.env_kwargs`) set it to the method's discount factor; 1 (fancy_gym's
            plain sum) where a method has none.
        tracking_error_threshold: also replan when ||q_d - q|| exceeds this (rad or m); ``None`` disables it.
        replan_on_obs_change: observation indices whose change triggers a replan (e.g. the goal entries), or the
            name of an index group the task declares in ``observation_groups`` (e.g. ``"goal"``).
        return_trajectories: add per-step rewards and desired / actual trajectories to ``info``.
    """

    replan_every: int | None = None
    max_plans: int | None = None
    condition_on_desired: bool = False
    gamma: float = 1.0
    tracking_error_threshold: float | None = None
    replan_on_obs_change: list[int] | str | None = None
    return_trajectories: bool = False


def from_dict(cls: type, values: dict[str, Any] | None, where: str) -> Any:
    """Build dataclass ``cls`` from ``values``; unknown keys raise ``ValueError`` naming ``where`` and the keys."""
    values = dict(values or {})
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(known)}")
    return cls(**values)


@dataclass
class MPTaskConfig:
    """The three parts together, as resolved for one env."""

    mp: MPConfig = field(default_factory=MPConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    segment: SegmentConfig = field(default_factory=SegmentConfig)
