"""Dynamic movement primitive (DMP), paper eq. (8), integrated numerically:

    tau^2 ddy = alpha (beta (g - y) - tau dy) + f(x),   f(x) = x b(x)^T w,   beta = alpha / 4,

from the state (y_b, dy_b) at the planning time t_b with classical Runge-Kutta (RK4), ``substeps`` steps per
query-time spacing. Before the start time t0 = delay the state is held. The same code runs on torch tensors and
is then differentiable (the NDP baseline backpropagates through it). This is the reference the ProDMP's closed
form is checked against; MP_PyTorch 0.1.4 uses one semi-implicit Euler step per time step instead.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from mp3rl.envs.primitives._backend import namespace, table
from mp3rl.envs.primitives.base import GoalPrimitive
from mp3rl.envs.primitives.basis import NormalizedRBFBasis
from mp3rl.envs.primitives.phase import scaled_time


class DMP(GoalPrimitive):
    """DMP trajectory generator (batched, numpy or torch).

    Args (beyond :class:`~mp3rl.envs.primitives.base.GoalPrimitive`):
        alpha: spring constant (beta = alpha / 4).
        basis_bandwidth_factor, num_basis_outside: RBF settings.
        goal_scale, relative_goal, disable_goal: as for :class:`~mp3rl.envs.primitives.prodmp.ProDMP`.
        substeps: RK4 steps per spacing of the query times.
    """

    def __init__(
        self,
        num_dof: int,
        num_basis: int = 5,
        tau: float = 1.0,
        delay: float = 0.0,
        alpha: float = 25.0,
        phase: str = "exp",
        alpha_phase: float = 3.0,
        basis_bandwidth_factor: float = 3.0,
        num_basis_outside: int = 0,
        weights_scale: float | list[float] = 1.0,
        goal_scale: float = 1.0,
        relative_goal: bool = False,
        disable_goal: bool = False,
        learn_tau: bool = False,
        learn_delay: bool = False,
        tau_bound: tuple[float, float] = (0.5, 1.5),
        delay_bound: tuple[float, float] = (0.0, 0.0),
        substeps: int = 10,
        dtype: Any = np.float64,
    ):
        super().__init__(
            num_dof,
            num_basis,
            tau,
            delay,
            phase,
            alpha_phase,
            learn_tau,
            learn_delay,
            tau_bound,
            delay_bound,
            weights_scale,
            dtype,
        )
        self._set_goal(alpha, goal_scale, relative_goal, disable_goal)
        if int(substeps) != substeps or substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
        self.beta = self.alpha / 4.0
        self.substeps = int(substeps)
        self.rbf = NormalizedRBFBasis(self.phase, num_basis, basis_bandwidth_factor, num_basis_outside)
        self.column_scale = self._goal_column_scale()
        self._tables: dict = {}

    def trajectory(self, params, times, init_time=0.0, init_pos=None, init_vel=None):
        """See :meth:`MovementPrimitive.trajectory`. ``times`` must be equally spaced, the first at
        ``init_time`` + m * spacing for an integer m >= 0 (the same m for the whole batch)."""
        if init_pos is None or init_vel is None:
            raise ValueError("DMP.trajectory needs init_pos and init_vel (the state at init_time)")
        torch_, dtype, params, times, init_time, init_pos, init_vel = self._inputs(
            params, times, init_time, init_pos, init_vel
        )
        xp = namespace(params)
        tau, delay, dof_params = self.split_params(params)
        scale = table(self.column_scale, torch_, params.dtype, self._tables)
        w, goal = self._weights_and_goal(dof_params, init_pos, scale)
        num_times = times.shape[-1]
        t_b = init_time[..., None] if getattr(init_time, "ndim", 0) else init_time
        spacing = (times[..., 1:2] - times[..., 0:1]) if num_times > 1 else (times[..., 0:1] - t_b)
        lead = (times[..., 0:1] - t_b) / spacing
        lead_steps = np.unique(np.round(np.asarray(lead.detach().cpu() if torch_ else lead)).astype(int))
        if lead_steps.size != 1 or lead_steps[0] < 0:
            raise ValueError("DMP.trajectory: times must start at init_time + m * spacing with one integer m >= 0")
        h = spacing / self.substeps  # [..., 1] or [1]
        tau_ = tau[..., None] if getattr(tau, "ndim", 0) else tau
        delay_ = delay[..., None] if getattr(delay, "ndim", 0) else delay

        total = (int(lead_steps[0]) + num_times - 1) * self.substeps
        record_from = int(lead_steps[0]) * self.substeps
        # The forcing term depends on time only: evaluate it at every RK4 stage time (step starts, midpoints, ends)
        # at once, before the loop; the loop then only does the linear spring-damper part.
        half_steps = (
            xp.arange(2 * total + 1, dtype=h.dtype) if not torch_ else torch.arange(2 * total + 1, dtype=h.dtype)
        )
        stage_times = t_b + 0.5 * h * half_steps  # [..., 2 total + 1]
        s = scaled_time(stage_times, tau, delay)
        forcing = self.phase.phase(s)[..., None] * xp.einsum("...tk,...dk->...td", self.rbf.basis(s), w)
        # A whole step is held or integrated (by its midpoint), so a start time on the step grid is exact.
        active = stage_times[..., 1::2] > delay_  # [..., total]
        inv_tau2 = 1.0 / (tau_ * tau_)  # [..., 1] or float, against [..., dof]
        stiffness = self.alpha * self.beta * inv_tau2
        damping = self.alpha / tau_

        def accel(y, v, f):
            return stiffness * (goal - y) - damping * v + f * inv_tau2

        y, v = init_pos + 0.0 * h, init_vel + 0.0 * h
        pos_out, vel_out = [], []
        if record_from == 0:
            pos_out.append(y)
            vel_out.append(v)
        for step in range(1, total + 1):
            j = 2 * (step - 1)
            f0, f1, f2 = forcing[..., j, :], forcing[..., j + 1, :], forcing[..., j + 2, :]
            on = active[..., step - 1 : step]
            a1, d1 = accel(y, v, f0), v
            a2, d2 = accel(y + 0.5 * h * d1, v + 0.5 * h * a1, f1), v + 0.5 * h * a1
            a3, d3 = accel(y + 0.5 * h * d2, v + 0.5 * h * a2, f1), v + 0.5 * h * a2
            a4, d4 = accel(y + h * d3, v + h * a3, f2), v + h * a3
            y = y + on * (h / 6.0) * (d1 + 2 * d2 + 2 * d3 + d4)
            v = v + on * (h / 6.0) * (a1 + 2 * a2 + 2 * a3 + a4)
            if step >= record_from and (step - record_from) % self.substeps == 0:
                pos_out.append(y)
                vel_out.append(v)
        stack = xp.stack
        return stack(pos_out, -2), stack(vel_out, -2)
