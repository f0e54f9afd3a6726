"""Helpers building the same primitive in mp3rl and in MP_PyTorch 0.1.4 (the reference implementation)."""

from __future__ import annotations

import numpy as np
import torch
from mp_pytorch.mp import MPFactory

from mp3rl.envs.primitives import ProDMP


def mpp_prodmp(
    num_dof,
    num_basis,
    tau,
    delay=0.0,
    dt=0.01,
    alpha=25.0,
    alpha_phase=3.0,
    bandwidth=3.0,
    outside=0,
    weights_scale=1.0,
    goal_scale=1.0,
    auto_scale_basis=False,
    relative_goal=False,
    disable_goal=False,
    learn_tau=False,
    learn_delay=False,
):
    return MPFactory.init_mp(
        mp_type="prodmp",
        num_dof=num_dof,
        tau=tau,
        delay=delay,
        learn_tau=learn_tau,
        learn_delay=learn_delay,
        dtype=torch.float64,
        mp_args=dict(
            num_basis=num_basis,
            basis_bandwidth_factor=bandwidth,
            num_basis_outside=outside,
            alpha=alpha,
            alpha_phase=alpha_phase,
            dt=dt,
            weights_scale=weights_scale,
            goal_scale=goal_scale,
            auto_scale_basis=auto_scale_basis,
            relative_goal=relative_goal,
            disable_goal=disable_goal,
        ),
    )


def ours_prodmp(
    num_dof,
    num_basis,
    tau,
    delay=0.0,
    dt=None,
    alpha=25.0,
    alpha_phase=3.0,
    bandwidth=3.0,
    outside=0,
    weights_scale=1.0,
    goal_scale=1.0,
    auto_scale_basis=False,
    relative_goal=False,
    disable_goal=False,
    learn_tau=False,
    learn_delay=False,
    quadrature="gauss",
):
    return ProDMP(
        num_dof,
        num_basis,
        tau=tau,
        delay=delay,
        alpha=alpha,
        alpha_phase=alpha_phase,
        basis_bandwidth_factor=bandwidth,
        num_basis_outside=outside,
        weights_scale=weights_scale,
        goal_scale=goal_scale,
        auto_scale_basis=auto_scale_basis,
        relative_goal=relative_goal,
        disable_goal=disable_goal,
        learn_tau=learn_tau,
        learn_delay=learn_delay,
        tau_bound=(0.1, 10.0),
        delay_bound=(0.0, 10.0),
        basis_dt=dt,
        basis_quadrature=quadrature,
    )


def mpp_promp(
    num_dof,
    num_basis,
    tau,
    delay=0.0,
    bandwidth=3.0,
    outside=0,
    weights_scale=1.0,
    zero_start=0,
    zero_goal=0,
    learn_tau=False,
    learn_delay=False,
):
    if zero_start or zero_goal:
        return MPFactory.init_mp(
            mp_type="zero_padding_promp",
            num_dof=num_dof,
            tau=tau,
            learn_tau=learn_tau,
            learn_delay=learn_delay,
            dtype=torch.float64,
            mp_args=dict(
                num_basis=num_basis,
                basis_bandwidth_factor=bandwidth,
                num_basis_outside=0,
                num_basis_zero_start=zero_start,
                num_basis_zero_goal=zero_goal,
                weights_scale=weights_scale,
            ),
        )
    return MPFactory.init_mp(
        mp_type="promp",
        num_dof=num_dof,
        tau=tau,
        delay=delay,
        learn_tau=learn_tau,
        learn_delay=learn_delay,
        dtype=torch.float64,
        mp_args=dict(
            num_basis=num_basis,
            basis_bandwidth_factor=bandwidth,
            num_basis_outside=outside,
            weights_scale=weights_scale,
        ),
    )


def mpp_trajectory(mp, params, times, init_time, init_pos, init_vel):
    """pos, vel [..., T, dof] of an MP_PyTorch primitive, as numpy float64."""
    t = lambda x: torch.tensor(np.array(x, dtype=np.float64))
    mp.reset()
    mp.update_inputs(
        times=t(times), params=t(params), init_time=t(init_time), init_pos=t(init_pos), init_vel=t(init_vel)
    )
    return mp.get_traj_pos().numpy(), mp.get_traj_vel().numpy()


def rel_max_diff(a, b):
    """max |a - b| divided by the range of b (the issues' "of the trajectory range")."""
    return float(np.abs(a - b).max() / np.ptp(b))
