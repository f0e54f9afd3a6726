"""Helpers building the same primitive in mp3rl and in MP_PyTorch 0.1.4 (the reference implementation)."""

from __future__ import annotations

import numpy as np
import torch
from mp_pytorch.mp import MPFactory

from mp3rl.envs.primitives import ProDMP


def mpp_init(mp_type, num_dof, tau, mp_args, dtype=torch.float64, **kwargs):
    """``MPFactory.init_mp`` of MP_PyTorch (float64 unless ``dtype``); ``kwargs``: delay, learn_tau, learn_delay."""
    return MPFactory.init_mp(mp_type=mp_type, num_dof=num_dof, tau=tau, dtype=dtype, mp_args=mp_args, **kwargs)


# The ProDMP settings both builders take (keyword arguments), with their defaults.
PRODMP_SETTINGS = dict(
    delay=0.0,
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
)


def _prodmp_settings(kwargs: dict) -> dict:
    unknown = sorted(set(kwargs) - set(PRODMP_SETTINGS))
    if unknown:
        raise TypeError(f"unknown ProDMP settings {unknown}; allowed: {sorted(PRODMP_SETTINGS)}")
    return {**PRODMP_SETTINGS, **kwargs}


def mpp_prodmp(num_dof, num_basis, tau, dt=0.01, dtype=torch.float64, **settings):
    """MP_PyTorch's ProDMP (basis on its grid of step ``dt``); ``settings``: :data:`PRODMP_SETTINGS`."""
    s = _prodmp_settings(settings)
    mp_args = dict(
        num_basis=num_basis,
        basis_bandwidth_factor=s["bandwidth"],
        num_basis_outside=s["outside"],
        alpha=s["alpha"],
        alpha_phase=s["alpha_phase"],
        dt=dt,
        weights_scale=s["weights_scale"],
        goal_scale=s["goal_scale"],
        auto_scale_basis=s["auto_scale_basis"],
        relative_goal=s["relative_goal"],
        disable_goal=s["disable_goal"],
    )
    learn = dict(delay=s["delay"], learn_tau=s["learn_tau"], learn_delay=s["learn_delay"])
    return mpp_init("prodmp", num_dof, tau, mp_args, dtype, **learn)


def ours_prodmp(num_dof, num_basis, tau, dt=None, quadrature="gauss", **settings):
    """mp3rl's ProDMP with the same settings (``dt``: its basis grid step, None = exact basis)."""
    s = _prodmp_settings(settings)
    return ProDMP(
        num_dof,
        num_basis,
        tau=tau,
        delay=s["delay"],
        alpha=s["alpha"],
        alpha_phase=s["alpha_phase"],
        basis_bandwidth_factor=s["bandwidth"],
        num_basis_outside=s["outside"],
        weights_scale=s["weights_scale"],
        goal_scale=s["goal_scale"],
        auto_scale_basis=s["auto_scale_basis"],
        relative_goal=s["relative_goal"],
        disable_goal=s["disable_goal"],
        learn_tau=s["learn_tau"],
        learn_delay=s["learn_delay"],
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
    """MP_PyTorch's ProMP, or its zero-padding ProMP with ``zero_start`` / ``zero_goal`` (which takes no delay and
    no outside basis)."""
    learn = dict(learn_tau=learn_tau, learn_delay=learn_delay)
    mp_args = dict(num_basis=num_basis, basis_bandwidth_factor=bandwidth, weights_scale=weights_scale)
    if zero_start or zero_goal:
        mp_args.update(num_basis_outside=0, num_basis_zero_start=zero_start, num_basis_zero_goal=zero_goal)
        return mpp_init("zero_padding_promp", num_dof, tau, mp_args, **learn)
    return mpp_init("promp", num_dof, tau, {**mp_args, "num_basis_outside": outside}, delay=delay, **learn)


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
