"""ProDMP, ProMP and DMP against MP_PyTorch 0.1.4 (the authors' reference implementation), float64.

* Same basis grid (``basis_dt`` = MP_PyTorch's ``dt``, ``basis_quadrature="trapezoid"``): <= 1e-5 of the range.
* Our default basis (exact per grid interval, 1e-4 tau grid): the difference is MP_PyTorch's trapezoid error and
  shrinks with its grid step (quadratically).
* Learned tau / delay put the query times between MP_PyTorch's grid points, where it interpolates y1, y2 and the
  goal basis linearly (ours evaluates them in closed form): the difference shrinks with the grid step.
* Where we differ on purpose (documented here): ProMP velocity (analytic derivative vs its forward difference),
  DMP integration (RK4 vs its one semi-implicit Euler step per time step), ``disable_goal`` without
  ``relative_goal`` (goal = position at the planning time vs its goal = 0), ProDMP float32 at late replanning times,
  and MP_PyTorch's time-to-grid mapping when tau / dt is not an integer (its bug: off the ODE by ~0.1-0.5 %).
"""

import logging

import numpy as np
import pytest
import torch
from mpp_reference import mpp_init, mpp_prodmp, mpp_promp, mpp_trajectory, ours_prodmp, rel_max_diff

from mp3rl.envs.primitives import DMP, ProDMP, ProMP

logging.getLogger().setLevel(logging.ERROR)  # MP_PyTorch logs a warning per padded / relative primitive
DOF = 3
TIMES = np.arange(1, 101) * 0.01

PRODMP_CASES = {
    "default": (dict(num_basis=5, tau=1.0), 100.0, 0.0, False),
    "weights/goal scale, relative goal, auto_scale_basis": (
        dict(num_basis=5, tau=1.0, weights_scale=0.3, goal_scale=0.3, auto_scale_basis=True, relative_goal=True),
        1.0,
        0.0,
        False,
    ),
    "num_basis_outside": (dict(num_basis=6, tau=1.0, outside=1), 100.0, 0.0, False),
    "replanning with non-zero init velocity": (dict(num_basis=5, tau=1.0), 100.0, 0.4, True),
    "disable_goal + relative_goal (box pushing replan)": (
        dict(num_basis=4, tau=1.0, disable_goal=True, relative_goal=True, auto_scale_basis=True, weights_scale=0.3),
        1.0,
        0.3,
        True,
    ),
    "delay (start time)": (dict(num_basis=5, tau=0.8, delay=0.2), 100.0, 0.0, False),
    "two basis, exp phase (bandwidth rule)": (dict(num_basis=2, tau=1.0), 100.0, 0.0, False),
    "tau 2, alpha 10, alpha_phase 2": (dict(num_basis=3, tau=2.0, alpha=10.0, alpha_phase=2.0), 100.0, 0.5, True),
}


def _case_inputs(seed, num_params, scale, t_b, with_vel):
    rng = np.random.default_rng(seed)
    params = rng.normal(size=num_params) * scale
    y0 = rng.normal(size=DOF)
    v0 = rng.normal(size=DOF) * 3.0 if with_vel else np.zeros(DOF)
    times = t_b + np.arange(1, 61) * 0.01
    return params, times, y0, v0


@pytest.mark.parametrize("name", list(PRODMP_CASES))
def test_prodmp_matches_mp_pytorch_on_the_same_grid(name):
    kw, scale, t_b, with_vel = PRODMP_CASES[name]
    ours = ours_prodmp(DOF, dt=0.01, quadrature="trapezoid", **kw)
    ref = mpp_prodmp(DOF, dt=0.01, **kw)
    params, times, y0, v0 = _case_inputs(7, ours.num_params, scale, t_b, with_vel)
    p_ref, v_ref = mpp_trajectory(ref, params, times, t_b, y0, v0)
    pos, vel = ours.trajectory(params, times, t_b, y0, v0)
    assert rel_max_diff(pos, p_ref) <= 1e-5 and rel_max_diff(vel, v_ref) <= 1e-5
    assert rel_max_diff(pos, p_ref) < 1e-12  # in fact the same numbers up to rounding


@pytest.mark.parametrize("batch", [1, 64])
def test_prodmp_issue_config_matches_mp_pytorch_in_every_call_convention(batch):
    """Issue 17's config (7 DoF, 5 basis, 100 steps, replanning from t_b = 0.5 s with non-zero velocity): numpy and
    torch, inputs in MP_PyTorch's convention (times [B, T], t_b [B]) and ours (times [T]), on MP_PyTorch's grid and
    quadrature: the same numbers to ~1e-14 of the trajectory range (measured <= 1.5e-14)."""
    rng = np.random.default_rng(17)
    ours = ours_prodmp(7, 5, 1.0, dt=0.01, quadrature="trapezoid")
    params = rng.normal(size=(batch, ours.num_params)) * 100
    y0, v0 = rng.normal(size=(batch, 7)), rng.normal(size=(batch, 7))
    times = 0.5 + np.arange(1, 101) * 0.01
    times_b, t_b = np.tile(times, (batch, 1)), np.full(batch, 0.5)
    p_ref, v_ref = mpp_trajectory(mpp_prodmp(7, 5, 1.0), params, times_b, t_b, y0, v0)

    def as_t(*xs):
        return [torch.tensor(x) for x in xs]

    for pos, vel in (
        ours.trajectory(params, times_b, t_b, y0, v0),
        ours.trajectory(params, times, 0.5, y0, v0),
        ours.trajectory(*as_t(params, times_b, t_b, y0, v0)),
        ours.trajectory(*as_t(params, times, 0.5, y0, v0)),
    ):
        pos, vel = np.asarray(pos), np.asarray(vel)
        assert pos.shape == p_ref.shape
        assert rel_max_diff(pos, p_ref) < 5e-14 and rel_max_diff(vel, v_ref) < 5e-14


@pytest.mark.parametrize("name", ["default", "replanning with non-zero init velocity", "num_basis_outside"])
def test_prodmp_default_basis_difference_shrinks_with_the_grid_step(name):
    kw, scale, t_b, with_vel = PRODMP_CASES[name]
    ours = ours_prodmp(DOF, **kw)  # default: exact interval integrals on a 1e-4 tau grid
    params, times, y0, v0 = _case_inputs(11, ours.num_params, scale, t_b, with_vel)
    pos, vel = ours.trajectory(params, times, t_b, y0, v0)
    diffs = []
    for dt in (0.01, 0.005, 0.0025):
        p_ref, v_ref = mpp_trajectory(mpp_prodmp(DOF, dt=dt, **kw), params, times, t_b, y0, v0)
        diffs.append((rel_max_diff(pos, p_ref), rel_max_diff(vel, v_ref)))
    for (p0, v0_), (p1, v1) in zip(diffs, diffs[1:]):
        assert p1 < p0 / 3 and v1 < v0_ / 3  # trapezoid error ~ dt^2: a factor ~4 per halving
    assert diffs[0][0] < 1e-4 and diffs[-1][0] <= 1e-5 and diffs[-1][1] <= 1e-5


def test_prodmp_learned_tau_and_delay_difference_shrinks_with_the_grid_step():
    kw = dict(num_basis=5, tau=1.0, learn_tau=True, learn_delay=True)
    ours = ours_prodmp(DOF, **kw)
    rng = np.random.default_rng(3)
    params = rng.normal(size=(4, ours.num_params)) * 100
    params[:, 0] = rng.uniform(0.6, 1.4, 4)
    params[:, 1] = rng.uniform(0.0, 0.2, 4)
    y0, v0 = rng.normal(size=(4, DOF)), np.zeros((4, DOF))
    times = np.broadcast_to(TIMES, (4, 100))
    pos, vel = ours.trajectory(params, times, np.zeros(4), y0, v0)
    diffs = []
    for dt in (0.01, 0.005, 0.0025):
        p_ref, v_ref = mpp_trajectory(mpp_prodmp(DOF, dt=dt, **kw), params, times, np.zeros(4), y0, v0)
        diffs.append((rel_max_diff(pos, p_ref), rel_max_diff(vel, v_ref)))
    for (p0, v0_), (p1, v1) in zip(diffs, diffs[1:]):
        assert p1 < p0 / 2.5 and v1 < v0_ / 2.5
    assert diffs[-1][0] < 1e-4


PROMP_CASES = {
    "linear phase": dict(num_basis=5, tau=1.0),
    "num_basis_outside, delay": dict(num_basis=6, tau=0.8, delay=0.1, outside=1),
    "zero basis 2 + 1 (beer pong / Meta-World style)": dict(num_basis=4, tau=1.0, zero_start=2, zero_goal=1),
    "weights_scale vector": dict(num_basis=3, tau=1.0, weights_scale=[1.0, 10.0, 0.1]),
}


@pytest.mark.parametrize("name", list(PROMP_CASES))
def test_promp_matches_mp_pytorch(name):
    kw = PROMP_CASES[name]
    ref = mpp_promp(DOF, **kw)
    ours = ProMP(
        DOF,
        kw["num_basis"],
        tau=kw["tau"],
        delay=kw.get("delay", 0.0),
        phase="linear",
        num_basis_outside=kw.get("outside", 0),
        num_basis_zero_start=kw.get("zero_start", 0),
        num_basis_zero_goal=kw.get("zero_goal", 0),
        weights_scale=kw.get("weights_scale", 1.0),
    )
    rng = np.random.default_rng(5)
    params, y0 = rng.normal(size=ours.num_params), rng.normal(size=DOF)
    p_ref, v_ref = mpp_trajectory(ref, params, TIMES, 0.0, y0, np.zeros(DOF))
    pos, vel = ours.trajectory(params, TIMES, 0.0, y0, np.zeros(DOF))
    assert rel_max_diff(pos, p_ref) < 1e-12
    # MP_PyTorch's velocity is the forward difference of the positions (last one repeated); ours is the analytic
    # derivative dPhi/dt w (the paper's velocity). Our positions, differenced the same way, give exactly its values:
    fd = np.empty_like(pos)
    fd[:-1] = np.diff(pos, axis=0) / 0.01
    fd[-1] = fd[-2]
    assert rel_max_diff(fd, v_ref) < 1e-10
    # and its forward difference converges to our derivative (first order in the step):
    errs = []
    for dt in (0.01, 0.005, 0.0025):
        t = np.arange(1, int(round(0.9 / dt)) + 1) * dt
        _, v_ref = mpp_trajectory(ref, params, t, 0.0, y0, np.zeros(DOF))
        _, vel = ours.trajectory(params, t, 0.0, y0, np.zeros(DOF))
        errs.append(rel_max_diff(v_ref[:-1], vel[:-1]))
    assert errs[2] < errs[1] < errs[0]


def test_promp_learned_tau_and_delay_match_mp_pytorch():
    ref = mpp_promp(DOF, 5, tau=1.0, learn_tau=True, learn_delay=True)
    ours = ProMP(
        DOF, 5, tau=1.0, phase="linear", learn_tau=True, learn_delay=True, tau_bound=(0.1, 5.0), delay_bound=(0.0, 1.0)
    )
    rng = np.random.default_rng(8)
    params = rng.normal(size=(3, ours.num_params))
    params[:, 0] = rng.uniform(0.6, 1.4, 3)
    params[:, 1] = rng.uniform(0.0, 0.2, 3)
    times = np.broadcast_to(TIMES, (3, 100))
    p_ref, _ = mpp_trajectory(ref, params, times, np.zeros(3), np.zeros((3, DOF)), np.zeros((3, DOF)))
    pos, _ = ours.trajectory(params, times, np.zeros(3), np.zeros((3, DOF)), np.zeros((3, DOF)))
    assert rel_max_diff(pos, p_ref) < 1e-12


def test_dmp_mp_pytorch_euler_converges_to_our_rk4():
    """Same ODE (eq. 8); MP_PyTorch integrates one semi-implicit Euler step per time step, we use RK4 substeps."""
    ours = DMP(DOF, 5, tau=1.0, alpha=25.0, substeps=20)
    rng = np.random.default_rng(9)
    params, y0, v0 = rng.normal(size=ours.num_params) * 100, rng.normal(size=DOF), rng.normal(size=DOF)
    errs = []
    for dt in (0.01, 0.005, 0.0025):
        times = np.arange(0, int(round(1.0 / dt)) + 1) * dt
        dmp_args = dict(num_basis=5, basis_bandwidth_factor=3, num_basis_outside=0, alpha=25.0, alpha_phase=3.0)
        ref = mpp_init("dmp", DOF, 1.0, dmp_args)
        p_ref, _ = mpp_trajectory(ref, params, times, 0.0, y0, v0)
        pos, _ = ours.trajectory(params, times, 0.0, y0, v0)
        errs.append(rel_max_diff(p_ref, pos))
    assert errs[0] > 1e-3  # its Euler error is visible at the env's step size
    assert errs[1] < errs[0] / 1.7 and errs[2] < errs[1] / 1.7  # first order: a factor ~2 per halving
    # and our DMP is the ODE's solution: it agrees with the ProDMP closed form
    prodmp = ProDMP(DOF, 5, tau=1.0, alpha=25.0)
    times = np.arange(0, 101) * 0.01
    assert (
        rel_max_diff(ours.trajectory(params, times, 0.0, y0, v0)[0], prodmp.trajectory(params, times, 0.0, y0, v0)[0])
        < 1e-8
    )


def test_disable_goal_without_relative_goal_differs_on_purpose():
    """MP_PyTorch's disable_goal without relative_goal fixes the goal to 0 (it warns that this 'may lead to wrong
    learning results'); ours fixes it to the position at the planning time (MPConfig: 'the goal is not learned: it
    is the position at the (re)planning time'). With relative_goal both agree (see the same-grid test)."""
    kw = dict(num_basis=3, tau=1.0, disable_goal=True)
    ours = ours_prodmp(DOF, dt=0.01, quadrature="trapezoid", **kw)
    ref = mpp_prodmp(DOF, dt=0.01, **kw)
    y0 = np.array([0.5, -0.3, 0.8])
    p_ref, _ = mpp_trajectory(ref, np.zeros(ours.num_params), TIMES, 0.0, y0, np.zeros(DOF))
    pos, _ = ours.trajectory(np.zeros(ours.num_params), TIMES, 0.0, y0, np.zeros(DOF))
    np.testing.assert_allclose(pos, np.broadcast_to(y0, pos.shape), atol=1e-12)  # ours holds y0
    assert np.abs(p_ref[-1]).max() < 0.05 * np.abs(y0).max()  # theirs converges to 0


def test_prodmp_float32_where_mp_pytorch_loses_digits():
    """At a late replanning time MP_PyTorch's float32 ProDMP is off by about 1 % (its eq.-17 determinant
    exp(-2 a s_b) and the exp(+a s) integrals); ours stays within 1e-5 of the float64 result."""
    rng = np.random.default_rng(2)
    params, y0, v0 = rng.normal(size=DOF * 6) * 100, rng.normal(size=DOF), rng.normal(size=DOF)
    t_b = 4.0
    times = t_b + np.arange(1, 51) * 0.01
    p64, _ = mpp_trajectory(mpp_prodmp(DOF, 5, 1.0), params, times, t_b, y0, v0)
    ref32 = mpp_prodmp(DOF, 5, 1.0, dtype=torch.float32)
    f32 = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float32))
    ref32.update_inputs(times=f32(times), params=f32(params), init_time=f32(t_b), init_pos=f32(y0), init_vel=f32(v0))
    theirs = ref32.get_traj_pos().double().numpy()
    ours = ProDMP(DOF, 5, tau=1.0, basis_dt=0.01, basis_quadrature="trapezoid")
    mine = ours.trajectory(*[np.asarray(x, np.float32) for x in (params, times, t_b, y0, v0)])[0]
    assert rel_max_diff(theirs, p64) > 1e-3
    assert rel_max_diff(mine, p64) < 1e-5


@pytest.mark.parametrize("tau", [1.234, 0.555])
def test_mp_pytorch_time_mapping_is_off_when_tau_over_dt_is_not_an_integer(tau):
    """MP_PyTorch builds its grid with step 1 / round(tau / dt) but maps times to indices with dt / tau: unless
    tau / dt is an integer, every query lands beside its grid point and its trajectory is off by ~0.1-0.5 % of the
    range from the ODE (eq. 8) it solves. Ours (same trapezoid scheme and grid) stays on the ODE solution."""
    ours = ours_prodmp(DOF, 5, tau=tau, dt=0.01, quadrature="trapezoid")
    rng = np.random.default_rng(4)
    params, y0, v0 = rng.normal(size=ours.num_params) * 100, rng.normal(size=DOF), np.zeros(DOF)
    times = np.arange(1, int(tau / 0.01)) * 0.01
    p_ref, _ = mpp_trajectory(mpp_prodmp(DOF, 5, tau=tau, dt=0.01), params, times, 0.0, y0, v0)
    pos, _ = ours.trajectory(params, times, 0.0, y0, v0)
    ode, _ = DMP(DOF, 5, tau=tau, substeps=20).trajectory(params, np.r_[0.0, times], 0.0, y0, v0)
    assert rel_max_diff(p_ref, ode[1:]) > 1e-3
    assert rel_max_diff(pos, ode[1:]) < 2e-5
    exact = ours_prodmp(DOF, 5, tau=tau).trajectory(params, times, 0.0, y0, v0)[0]
    assert rel_max_diff(exact, ode[1:]) < 1e-8


@pytest.mark.full
def test_prodmp_matches_mp_pytorch_on_random_configurations():
    """40 random configurations (basis count, outside basis, alpha, phase rate, tau, delay, scales, goal modes,
    replanning time and velocity) on MP_PyTorch's own grid: <= 1e-5 of the range (in fact ~1e-12)."""
    rng = np.random.default_rng(2024)
    worst = 0.0
    for _ in range(40):
        num_basis = int(rng.integers(1, 7))
        kw = dict(
            num_basis=num_basis,
            outside=int(rng.integers(0, 2)) if num_basis >= 4 else 0,
            alpha=float(rng.uniform(10, 30)),
            alpha_phase=float(rng.uniform(1, 5)),
            tau=float(rng.integers(50, 200)) * 0.01,
            delay=float(rng.integers(0, 20)) * 0.01,
            weights_scale=float(rng.uniform(0.2, 2)),
            goal_scale=float(rng.uniform(0.2, 2)),
            auto_scale_basis=bool(rng.integers(0, 2)),
            relative_goal=bool(rng.integers(0, 2)),
        )
        kw["disable_goal"] = kw["relative_goal"] and bool(rng.integers(0, 2))
        ours = ours_prodmp(DOF, dt=0.01, quadrature="trapezoid", **kw)
        t_b = kw["delay"] + float(rng.integers(0, 50)) * 0.01
        params = rng.normal(size=ours.num_params) * (1.0 if kw["auto_scale_basis"] else 50.0)
        y0, v0 = rng.normal(size=DOF), rng.normal(size=DOF)
        times = t_b + np.arange(1, 81) * 0.01
        p_ref, v_ref = mpp_trajectory(mpp_prodmp(DOF, dt=0.01, **kw), params, times, t_b, y0, v0)
        pos, vel = ours.trajectory(params, times, t_b, y0, v0)
        worst = max(worst, rel_max_diff(pos, p_ref), rel_max_diff(vel, v_ref))
    assert worst <= 1e-5
