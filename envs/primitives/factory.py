"""Build a movement primitive from an :class:`~mp3rl.envs.mp_config.MPConfig`.

Which config fields apply to which primitive (the others are ignored, so one task default can serve every MP
type, e.g. a ProMP's zero basis under a ProDMP):

* every primitive: num_basis, phase, alpha_phase, tau, delay, learn_tau / learn_delay, tau_bound / delay_bound,
  basis_bandwidth_factor, num_basis_outside, weights_scale, relative_goal (ProMP: weights relative to y_b);
* ProDMP and DMP: alpha, goal_scale, disable_goal;
* ProDMP only: auto_scale_basis, basis_dt;
* ProMP only: num_basis_zero_start, num_basis_zero_goal.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mp3rl.envs.mp_config import MPConfig
from mp3rl.envs.primitives.base import MovementPrimitive
from mp3rl.envs.primitives.dmp import DMP
from mp3rl.envs.primitives.prodmp import ProDMP
from mp3rl.envs.primitives.promp import ProMP

MP_TYPES = ("prodmp", "promp", "dmp")


def build_primitive(
    config: MPConfig, num_dof: int | None = None, duration: float | None = None, dtype: Any = np.float64
) -> MovementPrimitive:
    """The primitive of ``config``.

    Args:
        config: MP settings (``config.num_dof`` unless ``num_dof`` is given).
        num_dof: controlled DoF (overrides ``config.num_dof``).
        duration: seconds used for ``tau`` when ``config.tau`` is ``None`` (the episode duration T * dt).
        dtype: float32 or float64.
    """
    if config.mp_type not in MP_TYPES:
        raise ValueError(f"mp.mp_type: unknown {config.mp_type!r}; allowed: {MP_TYPES}")
    if config.phase not in (None, "exp", "linear"):
        raise ValueError(f"mp.phase: unknown {config.phase!r}; allowed: 'exp', 'linear', None (the MP type's own)")
    phase = config.phase or ("linear" if config.mp_type == "promp" else "exp")
    tau = config.tau if config.tau is not None else duration
    if tau is None:
        raise ValueError("mp.tau is None and no episode duration was given")
    common: dict[str, Any] = dict(
        num_dof=num_dof if num_dof is not None else config.num_dof,
        num_basis=config.num_basis,
        tau=tau,
        delay=config.delay,
        phase=phase,
        alpha_phase=config.alpha_phase,
        learn_tau=config.learn_tau,
        learn_delay=config.learn_delay,
        tau_bound=tuple(config.tau_bound),
        delay_bound=tuple(config.delay_bound),
        weights_scale=config.weights_scale,
        dtype=dtype,
    )
    rbf: dict[str, Any] = dict(
        basis_bandwidth_factor=config.basis_bandwidth_factor, num_basis_outside=config.num_basis_outside
    )
    if config.mp_type == "prodmp":
        # Pre-compute the basis over the whole episode even for the shortest learnable tau (MP_PyTorch's fixed
        # 6 tau would fail, e.g., for table tennis: a 0.8 s tau in a 7 s episode).
        length = 6.0
        if duration is not None:
            tau_low = config.tau_bound[0] if config.learn_tau else tau
            delay_low = config.delay_bound[0] if config.learn_delay else config.delay
            length = max(length, float(np.ceil(max(duration - delay_low, 0.0) / tau_low)) + 1.0)
        return ProDMP(
            **common,
            **rbf,
            alpha=config.alpha,
            goal_scale=config.goal_scale,
            auto_scale_basis=config.auto_scale_basis,
            relative_goal=config.relative_goal,
            disable_goal=config.disable_goal,
            basis_dt=config.basis_dt,
            basis_length=length,
        )
    if config.mp_type == "dmp":
        return DMP(
            **common,
            **rbf,
            alpha=config.alpha,
            goal_scale=config.goal_scale,
            relative_goal=config.relative_goal,
            disable_goal=config.disable_goal,
        )
    return ProMP(
        **common,
        **rbf,
        num_basis_zero_start=config.num_basis_zero_start,
        num_basis_zero_goal=config.num_basis_zero_goal,
        relative_goal=config.relative_goal,
    )
