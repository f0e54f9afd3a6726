"""Probabilistic movement primitive (ProMP, paper section 3.1): y(t) = b(x(s))^T w, per DoF.

With zero-padded basis functions (``num_basis_zero_start`` / ``num_basis_zero_goal``, paper table "number zero
basis") or ``relative_goal`` the weights are offsets from the position at the planning time, y(t) = y_b + b^T w
(as MP_PyTorch 0.1.4 does with its zero-padding basis): the zero start basis then pins the trajectory to y_b.

Velocity: the analytic derivative dy/dt = (db/ds) w / tau (MP_PyTorch uses a forward difference of the positions
instead; the tests show its difference to ours vanishing with the time step). A ProMP is not conditioned on the
measured velocity, so replanning with it can jump (paper Figure 8a/b: why MP3 uses ProDMPs).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mp3rl.envs.primitives._backend import namespace, table
from mp3rl.envs.primitives.base import MovementPrimitive
from mp3rl.envs.primitives.basis import NormalizedRBFBasis
from mp3rl.envs.primitives.phase import scaled_time


class ProMP(MovementPrimitive):
    """ProMP trajectory generator (batched, numpy or torch).

    Args (beyond :class:`MovementPrimitive`):
        basis_bandwidth_factor, num_basis_outside: RBF settings.
        num_basis_zero_start / num_basis_zero_goal: zero-weight basis functions at the start / end.
        relative_goal: weights are offsets from y_b even without zero padding.
    """

    def __init__(
        self,
        num_dof: int,
        num_basis: int = 5,
        tau: float = 1.0,
        delay: float = 0.0,
        phase: str = "linear",
        alpha_phase: float = 3.0,
        basis_bandwidth_factor: float = 3.0,
        num_basis_outside: int = 0,
        num_basis_zero_start: int = 0,
        num_basis_zero_goal: int = 0,
        weights_scale: float | list[float] = 1.0,
        relative_goal: bool = False,
        learn_tau: bool = False,
        learn_delay: bool = False,
        tau_bound: tuple[float, float] = (0.5, 1.5),
        delay_bound: tuple[float, float] = (0.0, 0.0),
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
        if num_basis < 1:
            raise ValueError(f"ProMP needs num_basis >= 1, got {num_basis}")
        self.rbf = NormalizedRBFBasis(
            self.phase, num_basis, basis_bandwidth_factor, num_basis_outside, num_basis_zero_start, num_basis_zero_goal
        )
        self.relative = bool(relative_goal) or num_basis_zero_start > 0 or num_basis_zero_goal > 0
        self.column_scale = np.broadcast_to(self.weights_scale, (self.num_basis,)).astype(np.float64)
        self._tables: dict = {}
        self._plan_fast: tuple | None = None  # set by bind_time_grid when tau and delay are fixed
        self._plan_cache: dict = {}

    def trajectory(self, params, times, init_time=0.0, init_pos=None, init_vel=None):
        if init_pos is None:
            init_pos = np.zeros(self.num_dof)
        if init_vel is None:
            init_vel = np.zeros(self.num_dof)
        torch_, dtype, params, times, init_time, init_pos, init_vel = self._inputs(
            params, times, init_time, init_pos, init_vel
        )
        xp = namespace(params)
        tau, delay, w = self.split_params(params)
        w = w * table(self.column_scale, torch_, params.dtype, self._tables)
        s = scaled_time(times, tau, delay)
        b, db = self.rbf.basis_and_derivative(s)  # [..., T, N]
        delay_ = delay[..., None] if getattr(delay, "ndim", 0) else delay
        db = db * (times >= delay_)[..., None]  # held before the start time
        pos = xp.einsum("...tk,...dk->...td", b, w)
        tau_ = tau[..., None, None] if getattr(tau, "ndim", 0) else tau
        vel = xp.einsum("...tk,...dk->...td", db, w) / tau_
        if self.relative:
            pos = pos + init_pos[..., None, :]
        # (+ 0 * init_vel: gives vel the batch shape of the initial state, as pos gets it from init_pos)
        return pos, vel + 0.0 * init_vel[..., None, :]

    # ----- env side fast path -----------------------------------------------------------------------------------
    def bind_time_grid(self, dt: float, num_steps: int) -> None:
        """As the base class; with fixed tau and delay also tabulates the basis (and its held-before-start
        derivative) on the whole env grid once, so :meth:`plan` is a table lookup and one matmul per segment."""
        super().bind_time_grid(dt, num_steps)
        self._plan_fast = None
        self._plan_cache = {}
        if self.learn_tau or self.learn_delay:
            return
        assert self._grid is not None  # set by super().bind_time_grid
        times = self._grid["times"]
        b, db = self.rbf.basis_and_derivative(scaled_time(times, self.tau, self.delay))  # [T + 1, N]
        db = db * (times >= self.delay)[:, None]
        weights_t = np.empty((b.shape[1], self.num_dof))  # scaled w^T [N, dof]
        self._plan_fast = (
            num_steps,
            (self.num_params,),
            (self.num_dof, self.params_per_dof),
            b,
            db,
            weights_t,
            np.ascontiguousarray(self.column_scale[:, None]),
            np.empty((2 * num_steps, self.num_dof)),
        )

    def plan(self, params, start_step, num_steps, init_pos, init_vel):
        fast = self._plan_fast
        if fast is None:
            return super().plan(params, start_step, num_steps, init_pos, init_vel)
        grid_steps, param_shape, dof_shape, b, db, weights_t, scale, out = fast
        if start_step < 0 or start_step + num_steps > grid_steps:
            raise ValueError(f"plan: steps {start_step}+{num_steps} outside the bound grid of {grid_steps}")
        if params.shape != param_shape:
            raise ValueError(f"params: expected shape {param_shape}, got {params.shape}")
        key = (start_step, num_steps)
        basis = self._plan_cache.get(key)
        if basis is None:  # [2 L, N]: the position basis rows of t_{start+1..start+L}, then the derivative rows
            rows = slice(start_step + 1, start_step + 1 + num_steps)
            if len(self._plan_cache) > 4096:
                self._plan_cache.clear()
            basis = self._plan_cache[key] = np.concatenate([b[rows], db[rows]])
        np.multiply(params.reshape(dof_shape).T, scale, weights_t)
        out = out[: 2 * num_steps]
        np.matmul(basis, weights_t, out)
        pos, vel = out[:num_steps], out[num_steps:]
        vel /= self.tau
        if self.relative:
            pos += init_pos
        return pos, vel
