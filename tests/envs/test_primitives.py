"""Movement primitives: ProDMP against the DMP ODE it solves, eq. (17), replanning continuity, batching, numpy vs
torch, float32, the configuration options, and errors on bad input."""

import numpy as np
import pytest
import torch

from mp3rl.envs.mp_config import MPConfig
from mp3rl.envs.primitives import DMP, ProDMP, ProMP, build_primitive
from mp3rl.envs.primitives.basis import NormalizedRBFBasis
from mp3rl.envs.primitives.phase import ExpDecayPhase, LinearPhase


def rel_max_diff(a, b):
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / np.ptp(np.asarray(b)))


RNG = np.random.default_rng(1234)


# ----- ProDMP == the DMP ODE (eq. 8) it solves in closed form ------------------------------------------------------
@pytest.mark.parametrize(
    "case",
    [
        dict(kw={}, t_b=0.0),
        dict(kw=dict(tau=2.0, alpha=10.0, alpha_phase=2.0), t_b=0.0),
        dict(kw=dict(delay=0.2, tau=0.8), t_b=0.0),
        dict(kw=dict(relative_goal=True, goal_scale=0.5, weights_scale=2.0), t_b=0.3),
        dict(kw=dict(phase="linear", num_basis=4, num_basis_outside=1), t_b=0.25),
        dict(kw=dict(disable_goal=True), t_b=0.5),
    ],
)
def test_prodmp_equals_finely_integrated_dmp(case):
    """Same ODE, same parameters, same initial state (non-zero velocity): <= 1e-3 of the range (issue), and in fact
    close to machine precision, because the ProDMP basis integrals are exact per grid interval."""
    kw = dict(dict(num_dof=3, num_basis=5), **case["kw"])
    prodmp, dmp = ProDMP(**kw), DMP(**kw, substeps=40)
    params = RNG.normal(size=prodmp.num_params) * 150.0
    y0, v0 = RNG.normal(size=3), RNG.normal(size=3)
    times = case["t_b"] + np.arange(0, 101) * 0.01
    p1, v1 = prodmp.trajectory(params, times, case["t_b"], y0, v0)
    p2, v2 = dmp.trajectory(params, times, case["t_b"], y0, v0)
    assert rel_max_diff(p1, p2) <= 1e-3
    assert rel_max_diff(p1, p2) < 1e-8 and rel_max_diff(v1, v2) < 1e-7


def test_prodmp_relative_form_equals_eq17_literally():
    """The implementation's relative-time IVP solution equals eq. (17) + eq. (3.1) evaluated term by term."""
    mp = ProDMP(num_dof=2, num_basis=4, tau=1.2, alpha=25.0)
    params = RNG.normal(size=mp.num_params) * 80
    t_b, y_b, dy_b = 0.35, np.array([0.3, -0.4]), np.array([1.5, 0.7])
    times = t_b + np.arange(1, 60) * 0.01
    pos, vel = mp.trajectory(params, times, t_b, y_b, dy_b)

    a, tau = mp.a, mp.tau
    s, s_b = times / tau, t_b / tau
    y1, y2 = np.exp(-a * s), s * np.exp(-a * s)  # eq. (12) in scaled time
    dy1, dy2 = -a * y1, (1 - a * s) * np.exp(-a * s)
    y1b, y2b, dy1b, dy2b = (
        np.exp(-a * s_b),
        s_b * np.exp(-a * s_b),
        -a * np.exp(-a * s_b),
        (1 - a * s_b) * np.exp(-a * s_b),
    )
    phi, dphi = mp.basis(s)
    phi_b, dphi_b = mp.basis(np.array(s_b))
    wg = params.reshape(2, 5) * mp.column_scale
    det = y1b * dy2b - y2b * dy1b
    dyb_scaled = dy_b * tau  # the ODE in scaled time takes tau * dy/dt
    c1 = (dy2b * y_b - y2b * dyb_scaled) / det + (y2b * dphi_b - dy2b * phi_b) @ wg.T / det
    c2 = (y1b * dyb_scaled - dy1b * y_b) / det + (dy1b * phi_b - y1b * dphi_b) @ wg.T / det
    pos_ref = c1 * y1[:, None] + c2 * y2[:, None] + phi @ wg.T
    vel_ref = (c1 * dy1[:, None] + c2 * dy2[:, None] + dphi @ wg.T) / tau
    assert rel_max_diff(pos, pos_ref) < 1e-10 and rel_max_diff(vel, vel_ref) < 1e-10


def test_goal_basis_is_eq16_closed_form():
    mp = ProDMP(num_dof=1, num_basis=3, alpha=25.0)
    s = np.linspace(0.0, 1.5, 31)
    a = mp.a
    q1 = (a * s - 1) * np.exp(a * s) + 1
    q2 = a * (np.exp(a * s) - 1)
    goal_col = s * np.exp(-a * s) * q2 - np.exp(-a * s) * q1  # y2 q2 - y1 q1 (eq. 13)
    np.testing.assert_allclose(mp.basis(s)[0][:, -1], goal_col, atol=1e-12)


# ----- replanning continuity -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype,tol", [(np.float64, 1e-6), (np.float32, 1e-4)])
def test_replanning_is_continuous_in_position_and_velocity(dtype, tol):
    mp = ProDMP(num_dof=4, num_basis=5, tau=1.0, dtype=dtype)
    times = (np.arange(0, 101) * 0.01).astype(dtype)
    y0, v0 = RNG.normal(size=4).astype(dtype), np.zeros(4, dtype)
    first = (RNG.normal(size=mp.num_params) * 100).astype(dtype)
    pos1, vel1 = mp.trajectory(first, times, dtype(0.0), y0, v0)
    for b in (17, 40, 73):
        second = (RNG.normal(size=mp.num_params) * 100).astype(dtype)
        pos2, vel2 = mp.trajectory(second, times[b:], times[b], pos1[b], vel1[b])
        scale_p, scale_v = np.ptp(pos1), np.ptp(vel1)
        assert np.abs(pos2[0] - pos1[b]).max() <= tol * max(1.0, scale_p)
        assert np.abs(vel2[0] - vel1[b]).max() <= tol * max(1.0, scale_v)
        assert not np.allclose(pos2[5:], pos1[b + 5 :])  # and it is a different trajectory afterwards


def _assert_plan_equals_trajectory(mp, num_dof: int) -> None:
    """``mp.plan`` on a bound grid of 100 steps of 0.02 s equals ``mp.trajectory`` on the same times, for segments
    at the start, the middle, the end and of one step (random parameters and initial state from ``RNG``)."""
    mp.bind_time_grid(0.02, 100)
    params = RNG.normal(size=mp.num_params)
    y, v = RNG.normal(size=num_dof), RNG.normal(size=num_dof)
    for start, length in ((0, 100), (25, 25), (80, 20), (99, 1)):
        p1, v1 = mp.plan(params, start, length, y, v)
        p2, v2 = mp.trajectory(params, np.arange(start + 1, start + length + 1) * 0.02, start * 0.02, y, v)
        np.testing.assert_allclose(p1, p2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(v1, v2, rtol=0, atol=1e-11)


def test_plan_fast_path_equals_trajectory():
    mp = ProDMP(num_dof=7, num_basis=5, tau=2.0, relative_goal=True, auto_scale_basis=True)
    _assert_plan_equals_trajectory(mp, 7)
    learned = ProDMP(num_dof=2, num_basis=3, learn_tau=True, tau_bound=(0.5, 2.0))
    learned.bind_time_grid(0.02, 50)
    params = np.concatenate([[0.8], RNG.normal(size=8)])
    p1, _ = learned.plan(params, 10, 20, np.ones(2), np.zeros(2))
    p2, _ = learned.trajectory(params, np.arange(11, 31) * 0.02, 0.2, np.ones(2), np.zeros(2))
    np.testing.assert_allclose(p1, p2, atol=1e-12)


@pytest.mark.parametrize(
    "kw",
    [
        dict(),
        dict(num_basis_zero_start=1),
        dict(num_basis_zero_start=2, delay=0.1),
        dict(relative_goal=True, weights_scale=10.0, num_basis_outside=1),
    ],
)
def test_promp_plan_fast_path_equals_trajectory(kw):
    """ProMP's env-side plan (basis tabulated on the env grid) against the general trajectory(), segment by
    segment; the initial state only matters through relative_goal."""
    mp = ProMP(num_dof=4, num_basis=5, tau=2.0, **kw)
    _assert_plan_equals_trajectory(mp, 4)


# ----- batching, numpy vs torch, dtypes --------------------------------------------------------------------------------
def _batched_case(cls, **kw):
    mp = cls(
        num_dof=3, num_basis=4, learn_tau=True, learn_delay=True, tau_bound=(0.5, 1.5), delay_bound=(0.0, 0.3), **kw
    )
    B = (2, 3)
    params = RNG.normal(size=(*B, mp.num_params)) * 10
    params[..., 0] = RNG.uniform(0.6, 1.4, B)
    params[..., 1] = RNG.uniform(0.0, 0.2, B)
    t_b = RNG.uniform(0.2, 0.3, B)
    times = t_b[..., None] + np.arange(1, 41) * 0.02
    y0, v0 = RNG.normal(size=(*B, 3)), RNG.normal(size=(*B, 3))
    return mp, params, times, t_b, y0, v0


@pytest.mark.parametrize(
    "cls,kw",
    [
        (ProDMP, {}),
        (ProDMP, dict(relative_goal=True, auto_scale_basis=True)),
        (ProMP, dict(num_basis_zero_start=1)),
        (DMP, dict(substeps=3)),
    ],
)
def test_batched_equals_per_sample(cls, kw):
    mp, params, times, t_b, y0, v0 = _batched_case(cls, **kw)
    pos, vel = mp.trajectory(params, times, t_b, y0, v0)
    assert pos.shape == vel.shape == (2, 3, 40, 3)
    for i in range(2):
        for j in range(3):
            p1, v1 = mp.trajectory(params[i, j], times[i, j], t_b[i, j], y0[i, j], v0[i, j])
            np.testing.assert_allclose(pos[i, j], p1, rtol=0, atol=1e-12)
            np.testing.assert_allclose(vel[i, j], v1, rtol=0, atol=1e-12)


@pytest.mark.parametrize("cls,kw", [(ProDMP, dict(relative_goal=True)), (ProMP, {}), (DMP, dict(substeps=3))])
def test_torch_equals_numpy_and_is_differentiable(cls, kw):
    mp, params, times, t_b, y0, v0 = _batched_case(cls, **kw)
    pos, vel = mp.trajectory(params, times, t_b, y0, v0)
    tp = torch.tensor(params, requires_grad=True)
    tpos, tvel = mp.trajectory(tp, torch.tensor(times), torch.tensor(t_b), torch.tensor(y0), torch.tensor(v0))
    assert isinstance(tpos, torch.Tensor) and tpos.dtype == torch.float64
    np.testing.assert_allclose(tpos.detach().numpy(), pos, atol=1e-12)
    np.testing.assert_allclose(tvel.detach().numpy(), vel, atol=1e-12)
    # gradient of a weight entry against central finite differences
    (tpos[..., -1, :].sum() + tvel.sum()).backward()
    k, h = mp.num_phase_params + 1, 1e-6
    plus, minus = params.copy(), params.copy()
    plus[..., k] += h
    minus[..., k] -= h
    fp, fv = mp.trajectory(plus, times, t_b, y0, v0)
    mp_, mv = mp.trajectory(minus, times, t_b, y0, v0)
    numeric = ((fp[..., -1, :].sum(-1) + fv.sum((-1, -2))) - (mp_[..., -1, :].sum(-1) + mv.sum((-1, -2)))) / (2 * h)
    np.testing.assert_allclose(tp.grad[..., k].numpy(), numeric, rtol=1e-5, atol=1e-6)


def _prodmp_layouts():
    """(name, mp, params, times, t_b, y0, v0) for every branch of ProDMP's numpy path: a shared grid, one grid and
    one t_b given per sample (MP_PyTorch's convention), per-sample grids and t_b, a shared grid with per-sample
    t_b, learned tau and delay, and the goal options / N = 0."""
    rng = np.random.default_rng(77)
    out = []
    for name, kw in (
        ("plain", {}),
        ("relative goal", dict(relative_goal=True, auto_scale_basis=True)),
        ("disable goal", dict(disable_goal=True)),
        ("goal only", dict(num_basis=0)),
    ):
        mp = ProDMP(num_dof=3, **{"num_basis": 4, **kw})
        B = 5
        params = rng.normal(size=(B, mp.num_params)) * 10
        y0, v0 = rng.normal(size=(B, 3)), rng.normal(size=(B, 3))
        grid = 0.5 + np.arange(1, 31) * 0.01
        t_b = rng.uniform(0.1, 0.5, B)
        out.append((name + ", shared grid", mp, params, grid, 0.5, y0, v0))
        out.append((name + ", grid per sample", mp, params, np.tile(grid, (B, 1)), np.full(B, 0.5), y0, v0))
        out.append((name + ", per-sample grids", mp, params, t_b[:, None] + np.arange(1, 31) * 0.01, t_b, y0, v0))
        out.append((name + ", per-sample t_b", mp, params, grid, t_b, y0, v0))
        out.append((name + ", unbatched", mp, params[0], grid, 0.5, y0[0], v0[0]))
    mp, params, times, t_b, y0, v0 = _batched_case(ProDMP)
    out.append(("learned tau and delay", mp, params, times, t_b, y0, v0))
    return out


@pytest.mark.parametrize("case", _prodmp_layouts(), ids=lambda c: c[0])
def test_prodmp_numpy_paths_equal_the_torch_path(case):
    """The numpy path (folded shared-grid product, per-sample design matrices) and the CPU tensor route through it
    equal the differentiable torch path (the one on other devices and in every backward pass)."""
    _, mp, params, times, t_b, y0, v0 = case
    args = [np.asarray(x, dtype=np.float64) for x in (params, times, t_b, y0, v0)]
    ref_pos, ref_vel = (x.numpy() for x in mp._trajectory_torch(*[torch.tensor(x) for x in args]))
    for pos, vel in (mp.trajectory(*args), [x.numpy() for x in mp.trajectory(*[torch.tensor(x) for x in args])]):
        assert pos.shape == vel.shape == ref_pos.shape
        assert rel_max_diff(pos, ref_pos) < 1e-13 and rel_max_diff(vel, ref_vel) < 1e-13


@pytest.mark.parametrize(
    "case", [c for c in _prodmp_layouts() if c[0].startswith(("plain", "relative", "learned"))], ids=lambda c: c[0]
)
def test_prodmp_tensor_route_gradients_equal_the_torch_path(case):
    """CPU tensors with requires_grad go through the numpy forward; the backward recomputes the torch path, so every
    input (parameters incl. tau/delay, times, t_b, initial state) gets the torch path's gradient; gradcheck."""
    _, mp, params, times, t_b, y0, v0 = case
    leaves = [torch.tensor(np.asarray(x, dtype=np.float64), requires_grad=True) for x in (params, times, t_b, y0, v0)]
    weights = [torch.tensor(RNG.normal(size=mp.trajectory(params, times, t_b, y0, v0)[0].shape)) for _ in range(2)]

    def loss(out):
        return (out[0] * weights[0]).sum() + (out[1] * weights[1]).sum()

    got = torch.autograd.grad(loss(mp.trajectory(*leaves)), leaves)
    ref = torch.autograd.grad(loss(mp._trajectory_torch(*leaves)), leaves)
    for g, r in zip(got, ref):
        torch.testing.assert_close(g, r, rtol=1e-12, atol=1e-12)
    # times between basis grid points (the interpolated basis has kinks at the grid points, 1e-4 tau apart)
    off_grid = [x.detach() + 3.3e-5 if i in (1, 2) else x.detach() for i, x in enumerate(leaves)]
    off_grid = [x.clone().requires_grad_(True) for x in off_grid]
    assert torch.autograd.gradcheck(lambda *xs: mp.trajectory(*xs), tuple(off_grid), fast_mode=True)


@pytest.mark.parametrize("cls", [ProDMP, ProMP, DMP])
def test_float32_paths_keep_float32_and_agree(cls):
    mp, params, times, t_b, y0, v0 = _batched_case(cls)
    pos64, vel64 = mp.trajectory(params, times, t_b, y0, v0)
    args32 = [x.astype(np.float32) for x in (params, times, t_b, y0, v0)]
    pos32, vel32 = mp.trajectory(*args32)
    assert pos32.dtype == vel32.dtype == np.float32
    assert rel_max_diff(pos32, pos64) < 1e-5 and rel_max_diff(vel32, vel64) < 1e-4
    tpos, _ = mp.trajectory(*[torch.tensor(x) for x in args32])
    assert tpos.dtype == torch.float32
    np.testing.assert_allclose(tpos.numpy(), pos32, rtol=0, atol=1e-4 * np.ptp(pos64))


def test_prodmp_float32_stays_accurate_at_late_replanning_times():
    """det = y1 dy2 - y2 dy1 = exp(-2 a s_b) underflows float32 at late t_b in eq. (17) taken literally; the
    relative form does not (MP_PyTorch float32 is off by 1 % at t_b = 4 s, see test_primitives_reference)."""
    mp = ProDMP(num_dof=3, num_basis=5, tau=1.0, dtype=np.float32)
    params = RNG.normal(size=mp.num_params) * 100
    y0, v0 = RNG.normal(size=3), RNG.normal(size=3)
    for t_b in (1.0, 3.0, 4.5):
        times = t_b + np.arange(1, 51) * 0.01
        p64, v64 = mp.trajectory(params, times, t_b, y0, v0)
        p32, v32 = mp.trajectory(*[np.asarray(x, np.float32) for x in (params, times, t_b, y0, v0)])
        assert rel_max_diff(p32, p64) < 1e-5 and rel_max_diff(v32, v64) < 1e-4


# ----- options --------------------------------------------------------------------------------------------------------
def test_goal_options_set_the_attractor():
    y_b = np.array([0.4, -0.2])
    long_times = np.array([5.5])  # 5.5 tau: the attractor has converged (exp(-12.5 * 5.5) ~ 1e-30)
    zero_w = lambda mp, g: np.concatenate([np.r_[np.zeros(mp.num_basis), gi] for gi in g])
    absolute = ProDMP(num_dof=2, num_basis=3)
    np.testing.assert_allclose(
        absolute.trajectory(zero_w(absolute, [1.0, 2.0]), long_times, 0, y_b, np.zeros(2))[0], [[1.0, 2.0]], atol=1e-9
    )
    relative = ProDMP(num_dof=2, num_basis=3, relative_goal=True, goal_scale=0.5)
    np.testing.assert_allclose(
        relative.trajectory(zero_w(relative, [1.0, 2.0]), long_times, 0, y_b, np.zeros(2))[0],
        [y_b + 0.5 * np.array([1.0, 2.0])],
        atol=1e-9,
    )
    disabled = ProDMP(num_dof=2, num_basis=3, disable_goal=True)
    assert disabled.num_params == 2 * 3
    pos, vel = disabled.trajectory(np.zeros(6), np.linspace(0.01, 2.0, 50), 0, y_b, np.zeros(2))
    np.testing.assert_allclose(pos, np.broadcast_to(y_b, pos.shape), atol=1e-12)  # holds y_b
    np.testing.assert_allclose(vel, 0.0, atol=1e-12)


def test_weights_scale_and_auto_scale_basis():
    base = ProDMP(num_dof=1, num_basis=4)
    vec = ProDMP(num_dof=1, num_basis=4, weights_scale=[1.0, 2.0, 3.0, 4.0])
    w = RNG.normal(size=5)
    times = np.arange(1, 51) * 0.02
    scaled_w = w * np.r_[1.0, 2.0, 3.0, 4.0, 1.0]
    np.testing.assert_allclose(
        vec.trajectory(w, times, 0, [0.0], [0.0])[0], base.trajectory(scaled_w, times, 0, [0.0], [0.0])[0], atol=1e-12
    )
    auto = ProDMP(num_dof=1, num_basis=4, auto_scale_basis=True)
    s = np.arange(0, 60001) * 1e-4
    phi, _ = auto.basis(s)
    np.testing.assert_allclose((phi * auto.column_scale).max(axis=0), 1.0, rtol=1e-12)


def test_zero_basis_prodmp_uses_only_the_goal_basis():
    mp = ProDMP(num_dof=2, num_basis=0)
    assert mp.num_params == 2
    pos, _ = mp.trajectory(np.array([1.0, -1.0]), np.array([0.5, 6.0 - 1e-9]), 0.0, np.zeros(2), np.zeros(2))
    a = mp.a
    np.testing.assert_allclose(pos[0], (1 - (1 + a * 0.5) * np.exp(-a * 0.5)) * np.array([1.0, -1.0]), atol=1e-12)


def test_learned_tau_and_delay_equal_the_fixed_ones():
    times = np.arange(1, 61) * 0.02
    fixed = ProDMP(num_dof=2, num_basis=3, tau=0.9, delay=0.1)
    learned = ProDMP(
        num_dof=2, num_basis=3, learn_tau=True, learn_delay=True, tau_bound=(0.5, 1.5), delay_bound=(0.0, 0.3)
    )
    w = RNG.normal(size=8) * 50
    assert learned.num_params == 10
    np.testing.assert_array_equal(learned.param_bounds()[0][:2], [0.5, 0.0])
    a = fixed.trajectory(w, times, 0.0, np.ones(2), np.zeros(2))
    b = learned.trajectory(np.r_[0.9, 0.1, w], times, 0.0, np.ones(2), np.zeros(2))
    np.testing.assert_allclose(a[0], b[0], atol=1e-12)
    # before the start time t0 = delay the trajectory holds the initial position
    early = times < 0.1 - 1e-12
    np.testing.assert_allclose(a[0][early], 1.0, atol=1e-12)


def test_rbf_basis_is_normalised_and_zero_padding_drops_columns():
    full = NormalizedRBFBasis(LinearPhase(), num_basis=7, basis_bandwidth_factor=3.0)
    padded = NormalizedRBFBasis(
        LinearPhase(), num_basis=4, basis_bandwidth_factor=3.0, num_basis_zero_start=2, num_basis_zero_goal=1
    )
    s = np.linspace(0.0, 1.0, 21)
    np.testing.assert_allclose(full.basis(s).sum(-1), 1.0, atol=1e-12)
    np.testing.assert_allclose(padded.basis(s), full.basis(s)[:, 2:6], atol=1e-12)
    b, db = NormalizedRBFBasis(ExpDecayPhase(3.0), 5).basis_and_derivative(np.array([0.3, 0.6]))
    h = 1e-6
    basis = NormalizedRBFBasis(ExpDecayPhase(3.0), 5)
    np.testing.assert_allclose(
        db, (basis.basis(np.array([0.3, 0.6]) + h) - basis.basis(np.array([0.3, 0.6]) - h)) / (2 * h), atol=1e-7
    )


def test_promp_velocity_is_the_time_derivative():
    mp = ProMP(num_dof=2, num_basis=5, tau=1.5, delay=0.1, num_basis_zero_start=1)
    w = RNG.normal(size=mp.num_params)
    t = np.array([0.4, 0.9, 1.3])
    h = 1e-6
    pos, vel = mp.trajectory(w, t, 0.0, np.ones(2), np.zeros(2))
    plus, _ = mp.trajectory(w, t + h, 0.0, np.ones(2), np.zeros(2))
    minus, _ = mp.trajectory(w, t - h, 0.0, np.ones(2), np.zeros(2))
    np.testing.assert_allclose(vel, (plus - minus) / (2 * h), atol=1e-6)


def test_build_primitive_from_config():
    cfg = MPConfig(mp_type="promp", num_basis=5, num_basis_zero_start=1, phase="linear", weights_scale=10.0)
    mp = build_primitive(cfg, num_dof=4, duration=6.25)
    assert isinstance(mp, ProMP) and mp.tau == 6.25 and mp.num_params == 20
    assert build_primitive(MPConfig(mp_type="promp"), num_dof=1, duration=1.0).phase.name == "linear"  # default
    assert build_primitive(MPConfig(mp_type="prodmp"), num_dof=1, duration=1.0).phase.name == "exp"
    prodmp = build_primitive(MPConfig(num_basis=3, disable_goal=True, learn_tau=True), num_dof=2, duration=1.0)
    assert isinstance(prodmp, ProDMP) and prodmp.num_params == 1 + 2 * 3  # zero basis is ignored by the ProDMP
    assert isinstance(build_primitive(MPConfig(mp_type="dmp"), num_dof=1, duration=1.0), DMP)


# ----- errors on bad input --------------------------------------------------------------------------------------------
def test_bad_inputs_raise_clear_errors():
    mp = ProDMP(num_dof=2, num_basis=3)
    with pytest.raises(ValueError, match="last dimension must be 8"):
        mp.trajectory(np.zeros(7), np.array([0.1]), 0.0, np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="beyond the pre-computed ProDMP range"):
        mp.trajectory(np.zeros(8), np.array([7.0]), 0.0, np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="num_dof"):
        mp.trajectory(np.zeros(8), np.array([0.1]), 0.0, np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="basis_quadrature"):
        ProDMP(num_dof=1, basis_quadrature="simpson")
    with pytest.raises(ValueError, match="mp.mp_type"):
        build_primitive(MPConfig(mp_type="vmp"), num_dof=1, duration=1.0)
    with pytest.raises(ValueError, match="phase"):
        build_primitive(MPConfig(phase="sigmoid"), num_dof=1, duration=1.0)
    with pytest.raises(ValueError, match="weights_scale"):
        ProDMP(num_dof=1, num_basis=3, weights_scale=[1.0, 2.0])
    with pytest.raises(ValueError, match="tau_bound"):
        ProDMP(num_dof=1, learn_tau=True, tau_bound=(0.0, 1.0))
    with pytest.raises(ValueError, match="num_basis_outside"):
        ProMP(num_dof=1, num_basis=3, num_basis_outside=1)


def test_basis_covers_the_episode_for_the_shortest_learnable_tau():
    cfg = MPConfig(num_basis=3, learn_tau=True, learn_delay=True, tau_bound=(0.8, 1.5), delay_bound=(0.05, 0.15))
    mp = build_primitive(cfg, num_dof=2, duration=7.0)  # table tennis: 7 s episode, tau >= 0.8 s
    assert mp.basis_length >= (7.0 - 0.05) / 0.8
    mp.bind_time_grid(0.02, 350)
    params = np.r_[0.8, 0.05, RNG.normal(size=8)]
    pos, vel = mp.plan(params, 0, 350, np.zeros(2), np.zeros(2))
    assert np.all(np.isfinite(pos)) and pos.shape == (350, 2)
