"""Probabilistic dynamic movement primitive (ProDMP, paper section 3.1 and appendix B, eqs. 8-17).

In scaled time s = (t - t0) / tau the DMP of eq. (8) reads y'' = alpha (beta (g - y) - y') + x(s) b(s)^T w with
beta = alpha / 4 (critically damped), a = alpha / 2, complementary functions y1 = exp(-a s), y2 = s exp(-a s)
(eq. 12). Its solution (eqs. 13-16) is y = c1 y1 + c2 y2 + Phi(s)^T [w; g] with

* weight columns  y2 p2 - y1 p1 = int_0^s (s - s') exp(-a (s - s')) x(s') b(s') ds'   (eq. 15 inserted),
* goal column     y2 q2 - y1 q1 = 1 - (1 + a s) exp(-a s)                              (eq. 16, closed form).

Numerics (why they differ from a literal transcription): p1, p2 and q1, q2 contain exp(+a s) (up to e^75 for
alpha = 25 over 6 tau) that the products with y1, y2 cancel again; evaluated literally that loses all digits in
float32. We evaluate the equivalent convolution form directly: the weight columns come from the stable recursion
A_j = r A_{j-1} + I_j, B_j = r (B_{j-1} + h A_{j-1}) + J_j (r = exp(-a h), I_j, J_j the interval integrals by
4-point Gauss-Legendre), B = position basis, A - a B = velocity basis, on a grid of scaled step h, linearly
interpolated in between. ``basis_quadrature="trapezoid"`` instead reproduces MP_PyTorch 0.1.4 (cumulative
trapezoid of the eq.-15 integrands on the same grid), for cross-checks.

The initial-value problem at the replanning time t_b (eq. 17) is solved in the equivalent relative form
(sigma = s - s_b, r_b = y_b - Phi_b^T w_g, v_b = tau dy_b - dPhi_b^T w_g):
    y(s)  = r_b (1 + a sigma) e^{-a sigma} + v_b sigma e^{-a sigma} + Phi(s)^T w_g,
    y'(s) = -a^2 sigma e^{-a sigma} r_b + (1 - a sigma) e^{-a sigma} v_b + dPhi(s)^T w_g,   dy/dt = y'(s) / tau,
which is eq. (17) with the determinant y1_b dy2_b - y2_b dy1_b = e^{-2 a s_b} divided out analytically
(tests check it against eq. 17 evaluated literally in float64).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import torch
from scipy.integrate import cumulative_trapezoid
from scipy.signal import lfilter
from torch.autograd.function import once_differentiable

from mp3rl.envs.primitives._backend import Array, floor_index, is_torch, namespace, table
from mp3rl.envs.primitives.base import GoalPrimitive
from mp3rl.envs.primitives.basis import NormalizedRBFBasis
from mp3rl.envs.primitives.phase import make_phase, scaled_time

# Default scaled-time step of the basis grid (1e-4 tau). Grid values are exact to ~1e-13 whatever the step; between
# grid points the linear interpolation errs by < 5e-7 (positions) / 1.5e-6 (velocities) of a column's maximum
# (alpha = 25; measured against a twice finer grid).
DEFAULT_SCALED_STEP = 1e-4
_GAUSS_NODES, _GAUSS_WEIGHTS = np.polynomial.legendre.leggauss(4)
QUADRATURES = ("gauss", "trapezoid")
# CPU tensors of these dtypes take the numpy forward (ProDMP.trajectory)
_NUMPY_ROUTE_DTYPES = (torch.float32, torch.float64)
_NUMPY_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


@functools.lru_cache(maxsize=32)
def prodmp_weight_tables(
    phase: str,
    alpha_phase: float,
    num_basis: int,
    basis_bandwidth_factor: float,
    num_basis_outside: int,
    alpha: float,
    num_intervals_per_tau: int,
    length: float,
    quadrature: str,
) -> tuple[np.ndarray, np.ndarray]:
    """Position and scaled-velocity basis of the weights on the grid s_j = j / num_intervals_per_tau.

    Returns:
        pos [n + 1, num_basis], vel [n + 1, num_basis] (d/ds), float64, n = round(length * num_intervals_per_tau).
    Cached: every env of the same configuration shares the tables (read-only).
    """
    if quadrature not in QUADRATURES:
        raise ValueError(f"basis_quadrature: unknown {quadrature!r}; allowed: {QUADRATURES}")
    h = 1.0 / num_intervals_per_tau
    n = int(round(length * num_intervals_per_tau))
    s = np.arange(n + 1) * h
    a = 0.5 * alpha
    rbf = NormalizedRBFBasis(make_phase(phase, alpha_phase), num_basis, basis_bandwidth_factor, num_basis_outside)
    if num_basis == 0:
        empty = np.zeros((n + 1, 0))
        return empty, empty

    def forcing(points: np.ndarray) -> np.ndarray:  # x(s) b(s), [..., N]
        return rbf.phase.phase(points)[..., None] * rbf.basis(points)

    if quadrature == "trapezoid":
        y1 = np.exp(-a * s)
        y2 = s * y1
        dy1, dy2 = -a * y1, -a * y2 + y1
        u = forcing(s)
        growth = np.exp(a * s)[:, None]
        p1 = cumulative_trapezoid(s[:, None] * growth * u, s, axis=0, initial=0.0)
        p2 = cumulative_trapezoid(growth * u, s, axis=0, initial=0.0)
        pos, vel = p2 * y2[:, None] - p1 * y1[:, None], p2 * dy2[:, None] - p1 * dy1[:, None]
        pos.flags.writeable = vel.flags.writeable = False  # shared through the cache
        return pos, vel

    sigma = 0.5 * h * (1.0 + _GAUSS_NODES)  # node offsets inside an interval
    nodes = s[:-1, None] + sigma[None, :]  # [n, 4]
    u = forcing(nodes)  # [n, 4, N]
    kernel = np.exp(-a * (h - sigma)) * (0.5 * h) * _GAUSS_WEIGHTS  # [4]
    local_a = np.einsum("m,jmk->jk", kernel, u)
    local_b = np.einsum("m,jmk->jk", kernel * (h - sigma), u)
    r = np.exp(-a * h)
    acc_a = np.zeros((n + 1, num_basis))
    acc_a[1:] = lfilter([1.0], [1.0, -r], local_a, axis=0)
    drive = local_b + r * h * acc_a[:-1]
    acc_b = np.zeros((n + 1, num_basis))
    acc_b[1:] = lfilter([1.0], [1.0, -r], drive, axis=0)
    pos, vel = acc_b, acc_a - a * acc_b
    pos.flags.writeable = vel.flags.writeable = False  # shared through the cache
    return pos, vel


class ProDMP(GoalPrimitive):
    """ProDMP trajectory generator (batched, numpy or torch).

    Args (beyond :class:`~mp3rl.envs.primitives.base.GoalPrimitive`):
        alpha: DMP spring constant (beta = alpha / 4).
        basis_bandwidth_factor, num_basis_outside: RBF basis settings (see :mod:`.basis`). ``num_basis`` may be 0
            (only the goal basis, paper Figure 7's N = 0).
        goal_scale: factor on the goal parameter.
        auto_scale_basis: divide every basis column (weights and goal) by its maximum over the grid, so unit
            parameters move the trajectory by about one unit.
        relative_goal: the goal parameter is an offset from the position y_b at the (re)planning time.
        disable_goal: no goal parameter; the goal is y_b (the attractor holds the (re)planning position).
        basis_dt: basis grid step in s (scaled step 1 / round(tau / basis_dt), as MP_PyTorch); ``None``: 1e-4 tau.
        basis_quadrature: ``"gauss"`` (default, accurate) or ``"trapezoid"`` (MP_PyTorch 0.1.4's scheme).
        basis_length: pre-computed scaled-time range [0, basis_length] (in units of tau).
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
        auto_scale_basis: bool = False,
        relative_goal: bool = False,
        disable_goal: bool = False,
        learn_tau: bool = False,
        learn_delay: bool = False,
        tau_bound: tuple[float, float] = (0.5, 1.5),
        delay_bound: tuple[float, float] = (0.0, 0.0),
        basis_dt: float | None = None,
        basis_quadrature: str = "gauss",
        basis_length: float = 6.0,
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
        if basis_quadrature not in QUADRATURES:
            raise ValueError(f"basis_quadrature: unknown {basis_quadrature!r}; allowed: {QUADRATURES}")
        self.a = 0.5 * self.alpha
        self.auto_scale_basis = bool(auto_scale_basis)
        self.basis_length = float(basis_length)
        if basis_dt is None:
            self.intervals_per_tau = int(round(1.0 / DEFAULT_SCALED_STEP))
        else:
            if not basis_dt > 0:
                raise ValueError(f"basis_dt must be > 0 s, got {basis_dt}")
            self.intervals_per_tau = max(1, int(round(self.tau / basis_dt)))
        self.basis_step = 1.0 / self.intervals_per_tau
        self._pos_w, self._vel_w = prodmp_weight_tables(
            self.phase.name,
            getattr(self.phase, "alpha_phase", 0.0),
            self.num_basis,
            float(basis_bandwidth_factor),
            int(num_basis_outside),
            self.alpha,
            self.intervals_per_tau,
            self.basis_length,
            basis_quadrature,
        )
        self._last_row = self._pos_w.shape[0] - 1
        scale = self._goal_column_scale()
        if self.auto_scale_basis:
            if self.num_basis:
                scale[:-1] /= self._pos_w.max(axis=0)
            scale[-1] /= 1.0 - (1.0 + self.a * self.basis_length) * np.exp(-self.a * self.basis_length)
        self.column_scale = scale
        self._tables: dict = {}
        self._plan_cache: dict = {}
        self._plan_fast: tuple | None = None  # set by bind_time_grid when the plan has a fixed time grid
        self._basis_memo: dict = {}
        self._folded_memo: dict = {}

    # ----- basis ------------------------------------------------------------------------------------------------
    def basis(self, s: Array) -> tuple[Array, Array]:
        """Position basis Phi and scaled velocity basis dPhi/ds at scaled times ``s`` [...] -> [..., N + 1].

        Weight columns are interpolated from the grid, the goal column is exact (closed form of eq. 16).
        """
        torch_ = is_torch(s)
        if not torch_ and s.size <= 4096:
            # Memo for numpy queries: the same time grid comes back every call (fixed tau, env or policy grid).
            key = (s.dtype.str, s.shape, s.tobytes())
            hit = self._basis_memo.get(key)
            if hit is None:
                if len(self._basis_memo) >= 16:
                    self._basis_memo.clear()
                hit = self._basis_memo[key] = self._basis(s, False)
                for array in hit:
                    array.flags.writeable = False
            return hit
        return self._basis(s, torch_)

    def _basis(self, s: Array, torch_: bool) -> tuple[Array, Array]:
        xp = namespace(s)
        if (s.max() if not torch_ else s.detach().max()) > self.basis_length + 1e-9:
            raise ValueError(
                f"scaled time {float(s.max()):.3f} beyond the pre-computed ProDMP range "
                f"[0, {self.basis_length}] tau; raise basis_length"
            )
        pos_w = table(self._pos_w, torch_, s.dtype, self._tables)
        vel_w = table(self._vel_w, torch_, s.dtype, self._tables)
        idx = s / self.basis_step
        i0 = floor_index(idx, self._last_row - 1)
        frac = (idx - (i0 if torch_ else i0.astype(idx.dtype)))[..., None]
        phi_w = pos_w[i0] + frac * (pos_w[i0 + 1] - pos_w[i0])
        dphi_w = vel_w[i0] + frac * (vel_w[i0 + 1] - vel_w[i0])
        decay = xp.exp(-self.a * s)
        phi_g = (1.0 - (1.0 + self.a * s) * decay)[..., None]
        dphi_g = (self.a * self.a * s * decay)[..., None]
        cat = xp.concatenate if not torch_ else xp.cat
        return cat([phi_w, phi_g], -1), cat([dphi_w, dphi_g], -1)

    def _weights_goal(self, dof_params: Array, init_pos: Array) -> Array:
        """Scaled coefficients w_g [..., dof, N + 1] of the basis columns, goal made absolute."""
        xp = namespace(dof_params, init_pos)
        torch_ = is_torch(dof_params, init_pos)
        scale = table(self.column_scale, torch_, dof_params.dtype, self._tables)
        w, goal = self._weights_and_goal(dof_params, init_pos, scale)
        goal = goal[..., None]
        w = xp.broadcast_to(w, (*goal.shape[:-1], w.shape[-1])) if w.shape[:-1] != goal.shape[:-1] else w
        goal = xp.broadcast_to(goal, (*w.shape[:-1], 1)) if goal.shape[:-1] != w.shape[:-1] else goal
        return (xp.concatenate if not torch_ else xp.cat)([w, goal], -1)

    def _weights_goal_numpy(self, dof_params: np.ndarray, init_pos: np.ndarray) -> np.ndarray:
        """:meth:`_weights_goal` for numpy arrays (same arithmetic, without the backend dispatch)."""
        key = ("scale", dof_params.dtype.str)
        scale = self._tables.get(key)
        if scale is None:
            scale = self._tables[key] = self.column_scale.astype(dof_params.dtype)
        w, goal = self._weights_and_goal(dof_params, init_pos, scale)
        goal = goal[..., None]
        if w.shape[:-1] != goal.shape[:-1]:
            batch = np.broadcast_shapes(w.shape[:-1], goal.shape[:-1])
            w, goal = np.broadcast_to(w, (*batch, w.shape[-1])), np.broadcast_to(goal, (*batch, 1))
        return np.concatenate([w, goal], -1)

    # ----- trajectories -----------------------------------------------------------------------------------------
    def trajectory(self, params, times, init_time=0.0, init_pos=None, init_vel=None):
        """See :meth:`MovementPrimitive.trajectory`.

        numpy inputs run a numpy-specific path (per-sample time grids ``times [..., T]`` included). Torch inputs on
        the CPU run the same numpy code on zero-copy views (torch's per-op overhead dominates these small products)
        and come back as tensors; if a gradient is needed, :class:`_NumpyForwardTrajectory` recomputes the
        differentiable torch path in the backward pass (exact gradients for every input, tau and delay included).
        Tensors elsewhere (e.g. CUDA) run the torch path.
        """
        if init_pos is None or init_vel is None:
            raise ValueError("ProDMP.trajectory needs init_pos and init_vel (the state at init_time)")
        args = (params, times, init_time, init_pos, init_vel)
        views, any_tensor, needs_grad = [], False, False
        for x in args:
            if isinstance(x, torch.Tensor):
                if not x.is_cpu or x.dtype not in _NUMPY_ROUTE_DTYPES:
                    return self._trajectory_torch(*args)
                any_tensor = True
                if x.requires_grad:
                    needs_grad = True
                    x = x.detach()
                x = x.numpy()
            views.append(x)
        if not any_tensor:
            return self._trajectory_numpy(*args)
        if needs_grad and torch.is_grad_enabled():
            return _NumpyForwardTrajectory.apply(self, *args)
        pos, vel = self._trajectory_numpy(*views)
        return torch.from_numpy(pos), torch.from_numpy(vel)

    def _ivp_coefficients(self, params, init_time, init_pos, init_vel, xp):
        """(s-independent part) tau, delay, s_b [...], coeff [..., dof, K + 2] = [r_b, v_b, w_g] per DoF."""
        cat = torch.cat if xp is torch else np.concatenate
        tau, delay, dof_params = self.split_params(params)
        s_b = scaled_time(init_time[..., None], tau, delay)[..., 0]  # [] or [...]
        wg = self._weights_goal(dof_params, init_pos)  # [..., dof, K]
        phi_b, dphi_b = self.basis(s_b)  # [(...), K]
        tau_ = tau[..., None] if getattr(tau, "ndim", 0) else tau
        r_b = init_pos - (wg @ phi_b[..., None])[..., 0]  # [..., dof]
        v_b = init_vel * tau_ - (wg @ dphi_b[..., None])[..., 0]
        coeff = cat([r_b[..., None], v_b[..., None], wg], -1)  # [..., dof, K + 2]
        return tau, delay, s_b, coeff

    def _trajectory_numpy(self, params, times, init_time, init_pos, init_vel):
        """numpy trajectory: trajectory = E @ C with E = [IVP terms, basis] per time and C = [r_b, v_b, w_g] per DoF.

        A time grid shared by the batch (``times [T]``, fixed tau and delay, one t_b; also when that grid and t_b
        are given per sample, as MP_PyTorch takes them) uses the folded form of :meth:`_segment_matrices`,
        [pos; vel] = F [y_b, tau dy_b, w_g] with F [2T, K + 2] memoised per (grid, t_b, tau): one
        (B dof, K + 2) x (K + 2, 2T) product per call. Other grids build E^T [..., K + 2, T] row by row (one gather
        of the interpolation table) and multiply per sample.
        """
        dtype = params.dtype if isinstance(params, np.ndarray) and params.dtype in _NUMPY_FLOATS else self.dtype
        params, times, init_time, init_pos, init_vel = (
            np.asarray(x, dtype=dtype) for x in (params, times, init_time, init_pos, init_vel)
        )
        if init_pos.shape[-1] != self.num_dof or init_vel.shape[-1] != self.num_dof:
            raise ValueError(
                f"init_pos / init_vel: last dimension must be num_dof={self.num_dof}, got "
                f"{tuple(init_pos.shape)} / {tuple(init_vel.shape)}"
            )
        tau, delay, dof_params = self.split_params(params)
        s = scaled_time(times, tau, delay)  # [T] or [..., T]
        s_b = scaled_time(init_time[..., None], tau, delay)[..., 0]  # [] or [...]
        wg = self._weights_goal_numpy(dof_params, init_pos)  # [..., dof, K]
        scalar_tau = not getattr(tau, "ndim", 0)
        if (
            s.ndim > 1
            and scalar_tau
            and (s.shape[:-1] == wg.shape[:-2] or np.broadcast_shapes(s.shape[:-1], wg.shape[:-2]) == wg.shape[:-2])
        ):
            rows = s.reshape(-1, s.shape[-1])
            if (rows == rows[0]).all() and (s_b.ndim == 0 or (s_b == s_b.flat[0]).all()):
                # one time grid and one t_b for the whole batch, given per sample: the shared-grid product
                # below on the first row (the same numbers)
                s, s_b = rows[0], s_b.reshape(-1)[0]
        if s.ndim == 1 and s_b.ndim == 0:
            folded = self._folded_matrix(s, s_b, tau)  # [2T, K + 2]
            k = wg.shape[-1] + 2
            coeff = np.empty((*wg.shape[:-1], k), dtype=wg.dtype)  # [..., dof, K + 2]
            coeff[..., 0] = init_pos
            np.multiply(init_vel, tau, out=coeff[..., 1])
            coeff[..., 2:] = wg
            out = (coeff.reshape(-1, k) @ folded.T).reshape(*wg.shape[:-1], folded.shape[0])
            steps = s.shape[0]
            return out[..., :steps].swapaxes(-1, -2), out[..., steps:].swapaxes(-1, -2)  # [..., T, dof] views
        phi_b, dphi_b = self.basis(s_b)  # [(...), K]
        tau_ = tau if scalar_tau else tau[..., None]
        r_b = init_pos - (wg @ phi_b[..., None])[..., 0]  # [..., dof]
        v_b = init_vel * tau_ - (wg @ dphi_b[..., None])[..., 0]
        coeff = np.concatenate([r_b[..., None], v_b[..., None], wg], -1)  # [..., dof, K + 2]
        e_pos, e_vel = self._design_matrices(s, s_b)  # [..., K + 2, T]
        tau_ = tau if scalar_tau else tau[..., None, None]
        return np.matmul(coeff, e_pos).swapaxes(-1, -2), np.matmul(coeff / tau_, e_vel).swapaxes(-1, -2)

    def _folded_matrix(self, s: np.ndarray, s_b, tau) -> np.ndarray:
        """F [2T, K + 2] with [pos; vel] = F [y_b, tau dy_b, w_g] for the scaled times ``s [T]`` planned at ``s_b``
        (scalars s_b and tau): the IVP rows E_0, E_1 and the weight rows E_w - E_0 Phi_b^T - E_1 dPhi_b^T, velocity
        rows divided by tau. Memoised (read-only) per (grid, s_b, tau): the same grid comes back every call."""
        key = (s.dtype.str, s.tobytes(), float(s_b), float(tau))
        hit = self._folded_memo.get(key)
        if hit is not None:
            return hit
        phi, dphi = self.basis(s)  # [T, K]
        phi_b, dphi_b = self.basis(s_b)  # [K]
        a, steps = self.a, s.shape[0]
        sigma = s - s_b
        decay = np.exp(-a * sigma)
        folded = np.empty((2 * steps, phi.shape[-1] + 2), dtype=s.dtype)
        e_pos, e_vel = folded[:steps], folded[steps:]
        e_pos[:, 0] = (1.0 + a * sigma) * decay
        e_pos[:, 1] = sigma * decay
        e_pos[:, 2:] = phi
        e_vel[:, 0] = -a * a * sigma * decay
        e_vel[:, 1] = (1.0 - a * sigma) * decay
        e_vel[:, 2:] = dphi
        e_vel /= tau
        folded[:, 2:] -= folded[:, 0:1] * phi_b + folded[:, 1:2] * dphi_b
        folded.flags.writeable = False
        if len(self._folded_memo) >= 64:
            self._folded_memo.clear()
        self._folded_memo[key] = folded
        return folded

    def _design_matrices(self, s: np.ndarray, s_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """E_pos^T, E_vel^T [..., K + 2, T] (rows: the two IVP terms, the weight columns, the goal column; E_vel in
        scaled time) at scaled times ``s [..., T]`` for the (re)planning times ``s_b [...]``; numpy only.

        Same arithmetic as :meth:`_basis` (linear interpolation of the weight tables, closed-form goal column),
        laid out column-major so every step is one long contiguous ufunc call.
        """
        if s.max() > self.basis_length + 1e-9:
            raise ValueError(
                f"scaled time {float(s.max()):.3f} beyond the pre-computed ProDMP range "
                f"[0, {self.basis_length}] tau; raise basis_length"
            )
        a, n = self.a, self.num_basis
        key = ("interp", s.dtype.str)
        interp = self._tables.get(key)
        if interp is None:
            # per grid interval i: rows pos_i, pos_{i+1} - pos_i, vel_i, vel_{i+1} - vel_i (as _basis computes)
            pos_w, vel_w = self._pos_w.astype(s.dtype), self._vel_w.astype(s.dtype)
            interp = np.ascontiguousarray(
                np.concatenate([pos_w[:-1], pos_w[1:] - pos_w[:-1], vel_w[:-1], vel_w[1:] - vel_w[:-1]], -1).T
            )  # [4 N, grid]
            self._tables[key] = interp
        s = np.broadcast_to(s, np.broadcast_shapes(s.shape, (*s_b.shape, 1)))  # per-sample t_b, shared grid
        flat = s.reshape(-1)
        idx = flat / self.basis_step
        i0 = floor_index(idx, self._last_row - 1)
        frac = idx - i0.astype(idx.dtype)
        e_pos, e_vel = np.empty((n + 3, flat.shape[0]), s.dtype), np.empty((n + 3, flat.shape[0]), s.dtype)
        if n:
            rows = np.take(interp, i0, axis=1)  # [4 N, points]
            np.multiply(frac, rows[n : 2 * n], out=e_pos[2 : 2 + n])
            e_pos[2 : 2 + n] += rows[:n]
            np.multiply(frac, rows[3 * n :], out=e_vel[2 : 2 + n])
            e_vel[2 : 2 + n] += rows[2 * n : 3 * n]
        decay = np.exp(-a * flat)
        e_pos[-1] = 1.0 - (1.0 + a * flat) * decay
        e_vel[-1] = a * a * flat * decay
        sigma = (s - s_b[..., None]).reshape(-1)
        decay = np.exp(-a * sigma)
        e_pos[0] = (1.0 + a * sigma) * decay
        e_pos[1] = sigma * decay
        e_vel[0] = -a * a * sigma * decay
        e_vel[1] = (1.0 - a * sigma) * decay
        shape = (n + 3, *s.shape)
        return np.moveaxis(e_pos.reshape(shape), 0, -2), np.moveaxis(e_vel.reshape(shape), 0, -2)

    def _trajectory_torch(self, params, times, init_time, init_pos, init_vel):
        """Torch trajectory (differentiable in every input; any device). Same maths as :meth:`_trajectory_numpy`."""
        _, _, params, times, init_time, init_pos, init_vel = self._inputs(params, times, init_time, init_pos, init_vel)
        tau, delay, s_b, coeff = self._ivp_coefficients(params, init_time, init_pos, init_vel, torch)
        s = scaled_time(times, tau, delay)  # [T] or [..., T]
        phi, dphi = self.basis(s)  # [(...), T, K]
        tau_ = tau[..., None] if getattr(tau, "ndim", 0) else tau
        sigma = s - s_b[..., None]
        decay = torch.exp(-self.a * sigma)
        if sigma.shape != s.shape:  # a shared grid planned at per-sample t_b
            phi, dphi = (x.expand(*sigma.shape, x.shape[-1]) for x in (phi, dphi))
        e_pos = torch.cat([((1.0 + self.a * sigma) * decay)[..., None], (sigma * decay)[..., None], phi], -1)
        e_vel = torch.cat(
            [(-self.a * self.a * sigma * decay)[..., None], ((1.0 - self.a * sigma) * decay)[..., None], dphi], -1
        ) / (tau_[..., None] if getattr(tau_, "ndim", 0) else tau_)
        if e_pos.ndim == 2:  # time grid shared by the whole batch: a single (B dof, K+2) x (K+2, T) product
            flat = coeff.reshape(-1, coeff.shape[-1])
            shape = (*coeff.shape[:-1], e_pos.shape[0])
            pos, vel = (flat @ e_pos.T).reshape(shape), (flat @ e_vel.T).reshape(shape)
        else:
            pos, vel = coeff @ e_pos.swapaxes(-1, -2), coeff @ e_vel.swapaxes(-1, -2)
        return pos.swapaxes(-1, -2), vel.swapaxes(-1, -2)  # [..., T, dof] (views)

    # ----- env side fast path -----------------------------------------------------------------------------------
    def bind_time_grid(self, dt: float, num_steps: int) -> None:
        super().bind_time_grid(dt, num_steps)
        self._plan_cache = {}
        self._plan_fast = None
        if self.learn_tau or self.learn_delay:
            return
        grid = self._grid
        assert grid is not None  # set by super().bind_time_grid
        s = scaled_time(grid["times"], self.tau, self.delay)
        phi, dphi = self.basis(s)
        # coeff [K + 3, dof] = rows y_b, tau dy_b, w_g (the segment matrix times it gives the trajectory).
        coeff = np.empty((self.num_basis + 3, self.num_dof))
        grid.update(
            s=s,
            phi=phi,
            dphi=dphi,
            coeff=coeff,
            param_shape=(self.num_params,),
            dof_shape=(self.num_dof, self.params_per_dof),
            out=np.empty((2 * num_steps, self.num_dof)),
        )
        scale = self.column_scale if not self.disable_goal else self.column_scale[:-1]
        # What plan() reads on every call, unpacked in one go (it runs once per segment); the column scale as a
        # [K + 1, 1] column and tau as a [dof] vector make the products plain same-shape / broadcast ufunc calls.
        self._plan_fast = (
            num_steps,
            grid["param_shape"],
            grid["dof_shape"],
            coeff,
            grid["out"],
            np.ascontiguousarray(scale[:, None]),
            np.full(self.num_dof, self.tau),
        )

    def _segment_matrices(self, start: int, length: int) -> np.ndarray:
        """[2 L, K + 3]: rows 0..L-1 give positions, L..2L-1 velocities of t_{start+1..start+L} from coeff.

        With r_b = y_b - Phi_b^T w_g and v_b = tau dy_b - dPhi_b^T w_g (module docstring), the segment is
        E [r_b, v_b, w_g] = E_0 y_b + E_1 tau dy_b + (E_w - E_0 Phi_b^T - E_1 dPhi_b^T) w_g: folding the
        (re)planning-time basis rows into the matrix (once per (start, length), cached) leaves one matmul per plan.
        """
        key = (start, length)
        mats = self._plan_cache.get(key)
        if mats is None:
            g = self._grid
            assert g is not None  # reached from the fast path of plan(), which bind_time_grid sets up
            rows = slice(start + 1, start + 1 + length)
            sigma = g["s"][rows] - g["s"][start]
            decay = np.exp(-self.a * sigma)
            mats = np.empty((2 * length, self.num_basis + 3))
            e_pos, e_vel = mats[:length], mats[length:]
            e_pos[:, 0] = (1.0 + self.a * sigma) * decay
            e_pos[:, 1] = sigma * decay
            e_pos[:, 2:] = g["phi"][rows]
            e_vel[:, 0] = -self.a * self.a * sigma * decay
            e_vel[:, 1] = (1.0 - self.a * sigma) * decay
            e_vel[:, 2:] = g["dphi"][rows]
            e_vel /= self.tau
            mats[:, 2:] -= mats[:, 0:1] * g["phi"][start] + mats[:, 1:2] * g["dphi"][start]
            if len(self._plan_cache) > 4096:
                self._plan_cache.clear()
            self._plan_cache[key] = mats
        return mats

    def plan(self, params, start_step, num_steps, init_pos, init_vel):
        fast = self._plan_fast
        if fast is None:
            return super().plan(params, start_step, num_steps, init_pos, init_vel)
        grid_steps, param_shape, dof_shape, coeff, out, scale, tau = fast
        if start_step < 0 or start_step + num_steps > grid_steps:
            raise ValueError(f"plan: steps {start_step}+{num_steps} outside the bound grid of {grid_steps}")
        if params.shape != param_shape:
            raise ValueError(f"params: expected shape {param_shape}, got {params.shape}")
        coeff[0] = init_pos
        np.multiply(init_vel, tau, coeff[1])
        dof_params = params.reshape(dof_shape).T  # [K + 1, dof] (K without a goal column)
        if self.disable_goal:
            np.multiply(dof_params, scale, coeff[2:-1])
            coeff[-1] = init_pos
        else:
            np.multiply(dof_params, scale, coeff[2:])
            if self.relative_goal:
                coeff[-1] += init_pos
        out = out[: 2 * num_steps]
        np.matmul(self._segment_matrices(start_step, num_steps), coeff, out)
        return out[:num_steps], out[num_steps:]


def _to_numpy(args):
    """Tensors as zero-copy numpy views (detached), everything else unchanged."""
    return [x.detach().numpy() if isinstance(x, torch.Tensor) else x for x in args]


class _NumpyForwardTrajectory(torch.autograd.Function):
    """ProDMP trajectory with the numpy forward and the torch path's exact gradients.

    Forward: :meth:`ProDMP._trajectory_numpy` on zero-copy views of the CPU tensors (a few numpy calls instead of
    dozens of small torch ops). Backward: the differentiable :meth:`ProDMP._trajectory_torch` is recomputed on the
    saved inputs and differentiated with autograd, so every input that requires a gradient (parameters, tau and
    delay when learned, times, t_b, initial state) gets the same gradient as the torch path gives. First-order
    gradients only.
    """

    @staticmethod
    def forward(ctx, mp, params, times, init_time, init_pos, init_vel):
        args = (params, times, init_time, init_pos, init_vel)
        ctx.mp = mp
        ctx.is_tensor = [isinstance(x, torch.Tensor) for x in args]
        ctx.constants = [None if t else x for x, t in zip(args, ctx.is_tensor)]
        ctx.save_for_backward(*[x for x, t in zip(args, ctx.is_tensor) if t])
        pos, vel = mp._trajectory_numpy(*_to_numpy(args))
        return torch.from_numpy(pos), torch.from_numpy(vel)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_pos, grad_vel):
        saved = iter(ctx.saved_tensors)
        args = [next(saved) if t else c for t, c in zip(ctx.is_tensor, ctx.constants)]
        needs = ctx.needs_input_grad[1:]
        with torch.enable_grad():
            leaves = [x.detach().requires_grad_(True) if need else x for x, need in zip(args, needs)]
            pos, vel = ctx.mp._trajectory_torch(*leaves)
            wanted = [leaf for leaf, need in zip(leaves, needs) if need]
            grads = iter(torch.autograd.grad((pos, vel), wanted, (grad_pos, grad_vel), allow_unused=True))
        out = [next(grads) if need else None for need in needs]
        out = [torch.zeros_like(x) if need and g is None else g for x, g, need in zip(args, out, needs)]
        return (None, *out)
