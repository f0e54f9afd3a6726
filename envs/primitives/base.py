"""Common part of every movement primitive: parameter layout, bounds, time mapping and the env-side plan call.

Parameter vector layout (same as MP_PyTorch 0.1.4, so parameters are interchangeable):
``[tau]`` (if learned) ``[delay]`` (if learned), then per DoF the weights of that DoF (and its goal, where the
primitive has one): ``[w_1^1 .. w_N^1, g^1, w_1^2 .. w_N^2, g^2, ...]``.

Times are in seconds. The trajectory starts at t0 = delay and lasts tau (scaled time s = (t - delay) / tau).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mp3rl.envs.primitives._backend import Array, as_array, is_torch, numpy_dtype
from mp3rl.envs.primitives.phase import make_phase


class MovementPrimitive:
    """Base class. Subclasses implement :meth:`trajectory` (batched, numpy or torch).

    Args:
        num_dof: controlled degrees of freedom.
        num_basis: learned basis functions per DoF.
        tau: duration in s (the initial value when ``learn_tau``).
        delay: start time in s (the initial value when ``learn_delay``).
        phase: ``"exp"`` or ``"linear"``; alpha_phase: decay rate of the exponential phase.
        learn_tau / learn_delay: prepend tau / delay to the parameter vector.
        tau_bound / delay_bound: (low, high) in s of the learned tau / delay (parameter bounds).
        weights_scale: scalar or [num_basis] factor on the weights.
        dtype: float32 or float64, the dtype of numpy outputs when the inputs are not floating arrays.
    """

    has_goal = False
    # A primitive holds its configuration, the time grid it is bound to and memoised tables of them; no episode
    # state (plans live in the segment wrapper). A freshly built one plans the same (mp3rl.envs.snapshot).
    snapshot_stateless = True

    def __init__(
        self,
        num_dof: int,
        num_basis: int,
        tau: float = 1.0,
        delay: float = 0.0,
        phase: str = "exp",
        alpha_phase: float = 3.0,
        learn_tau: bool = False,
        learn_delay: bool = False,
        tau_bound: tuple[float, float] = (0.5, 1.5),
        delay_bound: tuple[float, float] = (0.0, 0.0),
        weights_scale: float | list[float] = 1.0,
        dtype: Any = np.float64,
    ):
        if int(num_dof) != num_dof or num_dof < 1:
            raise ValueError(f"num_dof must be a positive integer, got {num_dof!r}")
        if not tau > 0:
            raise ValueError(f"tau must be > 0 s, got {tau}")
        if delay < 0:
            raise ValueError(f"delay must be >= 0 s, got {delay}")
        for name, bound, low_ok in (
            ("tau_bound", tau_bound, lambda v: v > 0),
            ("delay_bound", delay_bound, lambda v: v >= 0),
        ):
            if len(bound) != 2 or not low_ok(bound[0]) or bound[1] < bound[0]:
                raise ValueError(
                    f"{name} must be (low, high) with low {'> 0' if name == 'tau_bound' else '>= 0'}"
                    f" and high >= low, got {bound!r}"
                )
        self.num_dof = int(num_dof)
        self.num_basis = int(num_basis)
        self.tau = float(tau)
        self.delay = float(delay)
        self.phase = make_phase(phase, alpha_phase)
        self.learn_tau = bool(learn_tau)
        self.learn_delay = bool(learn_delay)
        self.tau_bound = (float(tau_bound[0]), float(tau_bound[1]))
        self.delay_bound = (float(delay_bound[0]), float(delay_bound[1]))
        ws = np.asarray(weights_scale, dtype=np.float64)
        if ws.ndim > 1 or (ws.ndim == 1 and ws.shape[0] != self.num_basis):
            raise ValueError(
                f"weights_scale must be a scalar or a list of num_basis={self.num_basis} values, got shape {ws.shape}"
            )
        self.weights_scale = ws
        self.dtype = numpy_dtype(dtype)
        self._grid: dict[str, Any] | None = None

    # ----- parameters -------------------------------------------------------------------------------------------
    @property
    def num_phase_params(self) -> int:
        """Number of leading phase parameters (learned tau and delay)."""
        return int(self.learn_tau) + int(self.learn_delay)

    @property
    def params_per_dof(self) -> int:
        """Parameters per DoF (weights, plus the goal where learned)."""
        return self.num_basis

    @property
    def num_params(self) -> int:
        """Length P of the parameter vector."""
        return self.num_phase_params + self.num_dof * self.params_per_dof

    def param_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high), each [P]: tau / delay bounds, +-inf for weights and goals."""
        low = np.full(self.num_params, -np.inf)
        high = np.full(self.num_params, np.inf)
        i = 0
        if self.learn_tau:
            low[i], high[i] = self.tau_bound
            i += 1
        if self.learn_delay:
            low[i], high[i] = self.delay_bound
        return low, high

    def default_params(self) -> np.ndarray:
        """A parameter vector [P] with the configured tau / delay and zero weights and goals."""
        p = np.zeros(self.num_params)
        i = 0
        if self.learn_tau:
            p[i] = self.tau
            i += 1
        if self.learn_delay:
            p[i] = self.delay
        return p

    def split_params(self, params: Array) -> tuple[Array | float, Array | float, Array]:
        """tau ([...] or float), delay ([...] or float), per-DoF parameters [..., num_dof, params_per_dof]."""
        if params.shape[-1] != self.num_params:
            raise ValueError(
                f"params: last dimension must be {self.num_params} (learned tau/delay "
                f"{self.num_phase_params} + {self.num_dof} DoF x {self.params_per_dof}), "
                f"got shape {tuple(params.shape)}"
            )
        i = 0
        tau: Array | float = self.tau
        delay: Array | float = self.delay
        if self.learn_tau:
            tau = params[..., i]
            i += 1
        if self.learn_delay:
            delay = params[..., i]
            i += 1
        rest = params[..., i:]
        return tau, delay, rest.reshape(*rest.shape[:-1], self.num_dof, self.params_per_dof)

    # ----- inputs -----------------------------------------------------------------------------------------------
    def _inputs(self, params, times, init_time, init_pos, init_vel):
        """Convert inputs to one backend and dtype (torch if any input is a tensor)."""
        torch_ = is_torch(params, times, init_time, init_pos, init_vel)
        dtype = self.dtype
        if torch_ or isinstance(params, np.ndarray):
            d = getattr(params, "dtype", None)
            try:
                dtype = numpy_dtype(d) if d is not None else dtype
            except (ValueError, KeyError, TypeError):
                dtype = self.dtype
        conv = [as_array(x, torch_, dtype) for x in (params, times, init_time, init_pos, init_vel)]
        params, times, init_time, init_pos, init_vel = conv
        if init_pos.shape[-1] != self.num_dof or init_vel.shape[-1] != self.num_dof:
            raise ValueError(
                f"init_pos / init_vel: last dimension must be num_dof={self.num_dof}, got "
                f"{tuple(init_pos.shape)} / {tuple(init_vel.shape)}"
            )
        return torch_, dtype, params, times, init_time, init_pos, init_vel

    def trajectory(
        self,
        params: Array,
        times: Array,
        init_time: Array | float = 0.0,
        init_pos: Array | None = None,
        init_vel: Array | None = None,
    ) -> tuple[Array, Array]:
        """Desired positions and velocities at ``times``.

        Args:
            params: [..., P] parameter vectors.
            times: [T] or [..., T] query times in s.
            init_time: scalar or [...], the (re)planning time t_b in s.
            init_pos / init_vel: [..., num_dof] state at t_b (position units, position units / s).
        Returns:
            pos, vel: [..., T, num_dof]. numpy in, numpy out; torch in, torch out (differentiable).
        """
        raise NotImplementedError

    # ----- env side: fixed time grid, batch 1 ---------------------------------------------------------------------
    def bind_time_grid(self, dt: float, num_steps: int) -> None:
        """Fix the env's time grid t_i = i * dt, i = 0..num_steps, for :meth:`plan`."""
        if not dt > 0 or num_steps < 1:
            raise ValueError(f"bind_time_grid: need dt > 0 and num_steps >= 1, got {dt}, {num_steps}")
        self._grid = {
            "dt": float(dt),
            "num_steps": int(num_steps),
            "times": np.arange(num_steps + 1, dtype=np.float64) * dt,
        }

    def plan(
        self, params: np.ndarray, start_step: int, num_steps: int, init_pos: np.ndarray, init_vel: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One desired segment for the env: times t_{start+1} .. t_{start+num_steps}, planned at t_start.

        Args:
            params: [P] float64 numpy parameter vector.
            start_step: index of the (re)planning time on the bound grid.
            num_steps: segment length (desired states returned).
            init_pos / init_vel: [num_dof] state at t_start.
        Returns:
            pos, vel: [num_steps, num_dof]; may be views of internal buffers, valid until the next call.
        """
        if self._grid is None:
            raise RuntimeError("plan: call bind_time_grid(dt, num_steps) first")
        times = self._grid["times"]
        if start_step < 0 or start_step + num_steps > self._grid["num_steps"]:
            raise ValueError(
                f"plan: steps {start_step}+{num_steps} outside the bound grid of {self._grid['num_steps']} steps"
            )
        return self.trajectory(
            params, times[start_step + 1 : start_step + 1 + num_steps], times[start_step], init_pos, init_vel
        )


class GoalPrimitive(MovementPrimitive):
    """A primitive with a goal attractor of spring constant ``alpha`` (DMP, ProDMP): per DoF N weights and, unless
    ``disable_goal``, the goal g (times ``goal_scale``; with ``relative_goal`` an offset from the position y_b at the
    (re)planning time; with ``disable_goal`` the goal is y_b)."""

    has_goal = True

    def _set_goal(self, alpha: float, goal_scale: float, relative_goal: bool, disable_goal: bool) -> None:
        if not alpha > 0:
            raise ValueError(f"alpha must be > 0, got {alpha}")
        self.alpha = float(alpha)
        self.goal_scale = float(goal_scale)
        self.relative_goal = bool(relative_goal)
        self.disable_goal = bool(disable_goal)

    @property
    def params_per_dof(self) -> int:
        return self.num_basis + (0 if self.disable_goal else 1)

    def _goal_column_scale(self) -> np.ndarray:
        """Scale of every basis column [N + 1]: ``weights_scale`` on the weights, ``goal_scale`` on the goal."""
        scale = np.empty(self.num_basis + 1)
        scale[:-1] = self.weights_scale
        scale[-1] = self.goal_scale
        return scale

    def _weights_and_goal(self, dof_params: Array, init_pos: Array, scale: Array) -> tuple[Array, Array]:
        """Scaled weights w [..., dof, N] and absolute goal g [..., dof] from the per-DoF parameters
        [..., dof, params_per_dof] (``split_params``), the state y_b [..., dof] and the column scale [N + 1] (same
        backend)."""
        if self.disable_goal:
            return dof_params * scale[:-1], init_pos
        w = dof_params[..., :-1] * scale[:-1]
        goal = dof_params[..., -1] * scale[-1]
        return w, (goal + init_pos if self.relative_goal else goal)
