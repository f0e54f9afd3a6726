"""Trust-region projections: bounds, pass-through, equality with per-state scipy solutions, gradients, positive
definiteness and near-singular inputs.

Test Gaussians are built with numpy/scipy only: "far" states are independent random Gaussians (parts far above the
bounds); "just" states lie on a geodesic from the old Gaussian at a point solved (brentq) so that each part is
1.001 times its bound.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
import torch
from scipy.optimize import brentq, minimize

from mp3rl.algorithms.projections import (
    EntropySchedule,
    TrustRegionProjection,
    entropy,
    frobenius_distance,
    gaussian_kl,
    project_entropy,
    project_frobenius_cov,
    project_kl_cov,
    project_mean,
    project_w2_cov,
    w2_distance,
)
from mp3rl.platform.bench.projection_reference import kl_cov_projection_scipy, kl_var_projection_scipy

EPS_MEAN, EPS_COV = 0.05, 0.01
JUST_OUTSIDE = 1.0 + 1e-3
REL_TOL = 1e-5
DIMS = (1, 7, 35, 63)


# ---------------------------------------------------------------------------------------------------------------
# independent test data (numpy / scipy)


def random_spd(rng, d, min_eig=0.05, max_eig=3.0):
    """Random SPD matrix with log-uniform eigenvalues in [min_eig, max_eig] and a random eigenbasis."""
    q, _ = np.linalg.qr(rng.standard_normal((d, d)))
    eig = np.exp(rng.uniform(np.log(min_eig), np.log(max_eig), d))
    return (q * eig) @ q.T


def kl_cov_np(cov, old_cov):
    d = cov.shape[0]
    return 0.5 * (
        np.trace(np.linalg.solve(old_cov, cov)) - d + np.linalg.slogdet(old_cov)[1] - np.linalg.slogdet(cov)[1]
    )


def _geodesic_cov(rng, old_cov, eps, diag):
    """Sigma = L_o expm(t H) L_o^T (H random symmetric; diagonal if diag) with KL_cov(Sigma || old) = 1.001 eps."""
    d = old_cov.shape[0]
    if diag:
        mu, v = rng.standard_normal(d), np.eye(d)
    else:
        h = rng.standard_normal((d, d))
        mu, v = np.linalg.eigh(h + h.T)
    kl = lambda t: 0.5 * np.sum(np.exp(t * mu) - 1.0 - t * mu) - JUST_OUTSIDE * eps
    hi = 1e-3
    while kl(hi) < 0:
        hi *= 2.0
    t = brentq(kl, 0.0, hi, xtol=1e-15)
    chol_old = np.linalg.cholesky(old_cov)
    return chol_old @ ((v * np.exp(t * mu)) @ v.T) @ chol_old.T


def gaussians(n, d, diag, regime, seed=0, dtype=torch.float64, eps_mean=EPS_MEAN, eps_cov=EPS_COV):
    """(mean, scale, old_mean, old_scale) torch tensors; scale = Cholesky factor [n,d,d] or std [n,d]."""
    rng = np.random.default_rng(seed)
    means, old_means, covs, old_covs = [], [], [], []
    for _ in range(n):
        old_cov = random_spd(rng, d)
        if diag:
            old_cov = np.diag(np.diag(old_cov))
        old_mean = rng.standard_normal(d)
        direction = rng.standard_normal(d)
        maha = direction @ np.linalg.solve(old_cov, direction)
        if regime == "far":
            cov = random_spd(rng, d)
            cov = np.diag(np.diag(cov)) if diag else cov
            while kl_cov_np(cov, old_cov) <= 10.0 * eps_cov:
                cov = 3.0 * cov
            mean = old_mean + direction * np.sqrt(2.0 * 50.0 * eps_mean / maha)
        elif regime == "just":
            cov = _geodesic_cov(rng, old_cov, eps_cov, diag)
            mean = old_mean + direction * np.sqrt(2.0 * JUST_OUTSIDE * eps_mean / maha)
        else:
            raise ValueError(regime)
        means.append(mean)
        old_means.append(old_mean)
        covs.append(cov)
        old_covs.append(old_cov)
    covs, old_covs = np.stack(covs), np.stack(old_covs)
    t = lambda x: torch.as_tensor(np.asarray(x), dtype=dtype)
    if diag:
        scale = np.sqrt(np.diagonal(covs, axis1=1, axis2=2))
        old_scale = np.sqrt(np.diagonal(old_covs, axis1=1, axis2=2))
    else:
        scale, old_scale = np.linalg.cholesky(covs), np.linalg.cholesky(old_covs)
    return t(means), t(scale), t(old_means), t(old_scale)


def to_cov(scale, diag):
    s = scale.detach().to(torch.float64).numpy()
    if diag:
        return np.stack([np.diag(v**2) for v in s.reshape(-1, s.shape[-1])])
    s = s.reshape(-1, s.shape[-1], s.shape[-1])
    return s @ np.swapaxes(s, -1, -2)


def kl_parts_np(mean, scale, old_mean, old_scale, diag):
    covs, old_covs = to_cov(scale, diag), to_cov(old_scale, diag)
    diff = (mean - old_mean).detach().numpy()
    mean_part = np.array([0.5 * x @ np.linalg.solve(c, x) for x, c in zip(diff, old_covs)])
    cov_part = np.array([kl_cov_np(c, co) for c, co in zip(covs, old_covs)])
    return mean_part, cov_part


def _tril_params(x):
    """Free parameters -> lower Cholesky factor (used so gradcheck perturbs only real parameters)."""
    return x.tril()


# ---------------------------------------------------------------------------------------------------------------
# KL: bounds, pass-through, scipy equality


@pytest.mark.parametrize("diag", [False, True], ids=["full", "diag"])
@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("regime", ["far", "just"])
def test_kl_projection_meets_bounds(d, diag, regime):
    n = 8 if d >= 35 else 16
    mean, scale, old_mean, old_scale = gaussians(n, d, diag, regime, seed=d)
    before_mean, before_cov = kl_parts_np(mean, scale, old_mean, old_scale, diag)
    assert (before_mean > EPS_MEAN).all() and (before_cov > EPS_COV).all()
    layer = TrustRegionProjection("kl", EPS_MEAN, EPS_COV, diag)
    proj_mean, proj_scale = layer(mean, scale, old_mean, old_scale)
    after_mean, after_cov = kl_parts_np(proj_mean, proj_scale, old_mean, old_scale, diag)
    # outside before -> exactly on the bound after (the projection moves as little as possible)
    np.testing.assert_allclose(after_mean, EPS_MEAN, rtol=REL_TOL)
    np.testing.assert_allclose(after_cov, EPS_COV, rtol=REL_TOL)
    # the package's own KL agrees with the numpy one
    m, c = gaussian_kl(proj_mean, proj_scale, old_mean, old_scale, diag)
    np.testing.assert_allclose(m.numpy(), after_mean, rtol=1e-9)
    np.testing.assert_allclose(c.numpy(), after_cov, rtol=1e-7)


def test_dual_solver_converges_for_extreme_spectra():
    """The scalar solve on relative eigenvalues spanning up to 1e-8..1e8 and bounds 1e-6..10 nats: every active
    state ends on the bound (relative 1e-10, feasible side), every inactive one has tau = 1."""
    from mp3rl.algorithms.projections.kl_cov import solve_tau

    rng = np.random.default_rng(0)
    for _ in range(60):
        d = int(rng.choice([1, 2, 7, 35, 63]))
        span = rng.uniform(0.0, 8.0)
        lam = 10.0 ** rng.uniform(-span, span, (32, d))
        eps = float(10.0 ** rng.uniform(-6, 1))
        tau = solve_tau(torch.from_numpy(lam), eps)[0].numpy()
        full_step = 0.5 * (lam - 1.0 - np.log(lam)).sum(-1)
        active = full_step > eps
        assert (tau[~active] == 1.0).all() and (tau[active] < 1.0).all()
        # f(tau) from the closed form of the projected eigenvalues s = lam / ((1 - tau) lam + tau)
        s = lam / ((1.0 - tau[:, None]) * lam + tau[:, None])
        f = 0.5 * (s - 1.0 - np.log(s)).sum(-1)
        np.testing.assert_allclose(f[active], eps, rtol=1e-9)


@pytest.mark.parametrize("diag", [False, True], ids=["full", "diag"])
def test_single_state_path_equals_batched_path(diag):
    """A batch of one (the non-contextual covariance) takes a scalar solver path; it must agree with the batch."""
    _, scale, _, old_scale = gaussians(6, 35, diag, "far", seed=12)
    batched = project_kl_cov(scale, old_scale, EPS_COV, diag)
    for i in range(6):
        alone = project_kl_cov(scale[i : i + 1], old_scale[i : i + 1], EPS_COV, diag)
        torch.testing.assert_close(alone[0], batched[i], rtol=1e-10, atol=1e-12)


def test_full_kl_projection_in_chunks_equals_one_call_bit_for_bit(monkeypatch):
    """Large batches run in chunks of states (kl_cov.CHUNK_BYTES per [n, d, d] tensor); per state, the values and
    both gradients are those of one call over the whole batch, with states inside the bound in some chunks."""
    from mp3rl.algorithms.projections import kl_cov

    _, scale, _, old_scale = gaussians(11, 7, False, "far", seed=21)
    scale[[0, 5, 6]] = old_scale[[0, 5, 6]] * (1.0 + 1e-4)  # inside the bound
    weights = torch.randn(11, 7, 7, dtype=scale.dtype, generator=torch.Generator().manual_seed(2))

    def run():
        s, o = scale.clone().requires_grad_(True), old_scale.clone().requires_grad_(True)
        out = project_kl_cov(s, o, EPS_COV, False)
        return out.detach(), *torch.autograd.grad((out * weights).sum(), (s, o))

    whole = run()
    monkeypatch.setattr(kl_cov, "CHUNK_BYTES", 3 * 7 * 7 * 8)  # chunks of 3 states: 3, 3, 3, 2
    calls = []
    apply = kl_cov._KLCovProjectFull.apply
    monkeypatch.setattr(kl_cov._KLCovProjectFull, "apply", lambda *a: calls.append(a[0].shape[0]) or apply(*a))
    chunked = run()
    assert calls == [3, 3, 3, 2]
    for a, b in zip(whole, chunked):
        assert torch.equal(a, b)
    _, s, _, o = _gradcheck_inputs(False, n=5)
    assert torch.autograd.gradcheck(
        lambda s, o: project_kl_cov(_tril_params(s), _tril_params(o), EPS_COV, False), (s, o)
    )


@pytest.mark.parametrize("diag", [False, True], ids=["full", "diag"])
@pytest.mark.parametrize("kind", ["kl", "w2", "frob"])
def test_states_inside_pass_through_bitwise(kind, diag):
    d = 7
    mean, scale, old_mean, old_scale = gaussians(6, d, diag, "far", seed=3)
    # states 0, 2, 4 are made identical to the old policy up to a tiny step: inside every bound
    inside = torch.tensor([0, 2, 4])
    mean[inside] = old_mean[inside] + 1e-4
    scale[inside] = old_scale[inside] * (1.0 + 1e-4)
    layer = TrustRegionProjection(kind, EPS_MEAN, EPS_COV, diag)
    proj_mean, proj_scale = layer(mean, scale, old_mean, old_scale)
    assert torch.equal(proj_mean[inside], mean[inside])
    assert torch.equal(proj_scale[inside], scale[inside])
    outside = torch.tensor([1, 3, 5])
    assert not torch.equal(proj_scale[outside], scale[outside])
    assert not torch.equal(proj_mean[outside], mean[outside])


@pytest.mark.parametrize("diag", [False, True], ids=["full", "diag"])
def test_batch_entirely_inside_is_identity_with_identity_gradient(diag):
    _, _, _, old_scale = gaussians(5, 7, diag, "far", seed=13)
    scale = (old_scale * 1.001).requires_grad_(True)
    proj = project_kl_cov(scale, old_scale, EPS_COV, diag)
    assert torch.equal(proj, scale)
    weights = torch.randn_like(proj)
    (grad,) = torch.autograd.grad((proj * weights).sum(), scale)
    torch.testing.assert_close(grad, weights if diag else weights.tril(), rtol=0, atol=0)


@pytest.mark.parametrize("d", DIMS)
def test_kl_cov_equals_scipy_dual_solution_full(d):
    for regime in ("far", "just"):
        _, scale, _, old_scale = gaussians(4, d, False, regime, seed=10 + d)
        proj = project_kl_cov(scale, old_scale, EPS_COV, diag=False)
        covs, old_covs, proj_covs = to_cov(scale, False), to_cov(old_scale, False), to_cov(proj, False)
        for i in range(len(covs)):
            ref, eta = kl_cov_projection_scipy(covs[i], old_covs[i], EPS_COV)
            assert eta > 0.0
            np.testing.assert_allclose(proj_covs[i], ref, rtol=0, atol=REL_TOL * np.abs(ref).max())
            np.testing.assert_allclose(
                proj[i].numpy(), np.linalg.cholesky(ref), rtol=0, atol=REL_TOL * np.abs(ref).max() ** 0.5
            )


@pytest.mark.parametrize("diag", [False, True], ids=["full", "diag"])
@pytest.mark.parametrize("d", DIMS)
def test_kl_cov_equals_scipy_to_1e10(d, diag):
    """Issue 17's exactness bar: projected covariances equal the independent per-state scipy dual solution to 1e-10
    of their largest entry (float64, both regimes; measured <= 6e-14)."""
    for regime in ("far", "just"):
        _, scale, _, old_scale = gaussians(4, d, diag, regime, seed=40 + d)
        proj = project_kl_cov(scale, old_scale, EPS_COV, diag=diag)
        covs, old_covs, proj_covs = to_cov(scale, diag), to_cov(old_scale, diag), to_cov(proj, diag)
        for i in range(len(covs)):
            if diag:
                ref = np.diag(kl_var_projection_scipy(np.diag(covs[i]), np.diag(old_covs[i]), EPS_COV)[0])
            else:
                ref = kl_cov_projection_scipy(covs[i], old_covs[i], EPS_COV)[0]
            np.testing.assert_allclose(proj_covs[i], ref, rtol=0, atol=1e-10 * np.abs(ref).max())


@pytest.mark.parametrize("d", [1, 7, 35, 63])
def test_kl_cov_equals_scipy_dual_solution_diag(d):
    _, scale, _, old_scale = gaussians(6, d, True, "far", seed=20 + d)
    proj = project_kl_cov(scale, old_scale, EPS_COV, diag=True)
    for i in range(scale.shape[0]):
        ref, eta = kl_var_projection_scipy(scale[i].numpy() ** 2, old_scale[i].numpy() ** 2, EPS_COV)
        assert eta > 0.0
        np.testing.assert_allclose(proj[i].numpy() ** 2, ref, rtol=REL_TOL)


def test_kl_cov_equals_scipy_primal_solution():
    """Independent of the dual: SLSQP on the primal over Cholesky parameters, d = 3."""
    d = 3
    _, scale, _, old_scale = gaussians(3, d, False, "far", seed=5)
    proj = project_kl_cov(scale, old_scale, EPS_COV, diag=False)
    rows, cols = np.tril_indices(d)
    for i in range(3):
        cov, old_cov = to_cov(scale[i : i + 1], False)[0], to_cov(old_scale[i : i + 1], False)[0]

        def unpack(x):
            chol = np.zeros((d, d))
            chol[rows, cols] = x
            return chol @ chol.T

        res = minimize(
            lambda x: kl_cov_np(unpack(x), cov),
            np.linalg.cholesky(old_cov)[rows, cols],
            method="SLSQP",
            constraints=[{"type": "ineq", "fun": lambda x: EPS_COV - kl_cov_np(unpack(x), old_cov)}],
            options={"ftol": 1e-15, "maxiter": 1000},
        )
        # status 8 ("positive directional derivative for linesearch"): SLSQP (scipy >= 1.16's C port) stopped because
        # no step improves at this ftol, i.e. at the precision limit; the point must then still be feasible
        assert res.success or res.status == 8, res.message
        assert kl_cov_np(unpack(res.x), old_cov) <= EPS_COV + 1e-9
        ref = unpack(res.x)
        np.testing.assert_allclose(to_cov(proj[i : i + 1], False)[0], ref, atol=1e-5 * np.abs(ref).max())
        # the torch solution is at least as good as SLSQP's (same constraint, objective not larger)
        assert kl_cov_np(to_cov(proj[i : i + 1], False)[0], cov) <= res.fun + 1e-9


def test_kl_mean_projection_closed_form_matches_scipy():
    d = 5
    mean, scale, old_mean, old_scale = gaussians(4, d, False, "far", seed=6)
    proj = project_mean(mean, old_mean, old_scale, EPS_MEAN, diag=False)
    for i in range(4):
        prec = np.linalg.inv(to_cov(old_scale[i : i + 1], False)[0])
        mu, mu_old = mean[i].numpy(), old_mean[i].numpy()
        res = minimize(
            lambda m: (mu - m) @ prec @ (mu - m),
            mu_old,
            method="SLSQP",
            constraints=[{"type": "ineq", "fun": lambda m: EPS_MEAN - 0.5 * (m - mu_old) @ prec @ (m - mu_old)}],
            options={"ftol": 1e-15, "maxiter": 500},
        )
        np.testing.assert_allclose(proj[i].numpy(), res.x, atol=1e-5)


# ---------------------------------------------------------------------------------------------------------------
# W2 and Frobenius


def _sqrtm_np(cov):
    return np.real(scipy.linalg.sqrtm(cov))


def _just_outside_on_line(part_of, new, old, eps):
    """old + c (new - old) with c such that the (quadratic in c) part equals 1.001 eps."""
    c = np.sqrt(JUST_OUTSIDE * eps / part_of(new))
    return old + c * (new - old)


@pytest.mark.parametrize("diag", [False, True], ids=["full", "diag"])
@pytest.mark.parametrize("d", DIMS)
def test_w2_and_frobenius_just_outside_land_on_bound(d, diag):
    eps = 0.05
    mean, scale, old_mean, old_scale = gaussians(4, d, diag, "far", seed=35 + d)
    covs, old_covs = to_cov(scale, diag), to_cov(old_scale, diag)
    for kind in ("w2", "frob"):
        new_scales = []
        for cov, old_cov in zip(covs, old_covs):
            if kind == "w2":
                s_old = _sqrtm_np(old_cov)
                part = lambda s: np.sum((np.linalg.solve(s_old, s) - np.eye(d)) ** 2)
                s_new = _just_outside_on_line(part, _sqrtm_np(cov), s_old, eps)
                c = s_new @ s_new
            else:
                c = _just_outside_on_line(lambda x: np.sum((x - old_cov) ** 2), cov, old_cov, eps)
            new_scales.append(np.sqrt(np.diag(c)) if diag else np.linalg.cholesky(c))
        new_scale = torch.as_tensor(np.stack(new_scales))
        dist = w2_distance if kind == "w2" else frobenius_distance
        _, before = dist(mean, new_scale, old_mean, old_scale, diag)
        np.testing.assert_allclose(before.numpy(), JUST_OUTSIDE * eps, rtol=1e-8)
        _, proj = TrustRegionProjection(kind, EPS_MEAN, eps, diag)(mean, new_scale, old_mean, old_scale)
        _, after = dist(mean, proj, old_mean, old_scale, diag)
        np.testing.assert_allclose(after.numpy(), eps, rtol=REL_TOL)


@pytest.mark.parametrize("diag", [False, True], ids=["full", "diag"])
@pytest.mark.parametrize("d", [1, 7, 35])
@pytest.mark.parametrize("scale_prec", [True, False])
def test_w2_projection_meets_bound_and_matches_numpy(d, diag, scale_prec):
    mean, scale, old_mean, old_scale = gaussians(6, d, diag, "far", seed=30 + d)
    eps = 0.05
    proj = project_w2_cov(scale, old_scale, eps, diag, scale_prec=scale_prec)
    for i in range(scale.shape[0]):
        s = _sqrtm_np(to_cov(scale[i : i + 1], diag)[0])
        s_old = _sqrtm_np(to_cov(old_scale[i : i + 1], diag)[0])
        metric = np.linalg.inv(s_old) if scale_prec else np.eye(d)
        part = np.sum((metric @ (s - s_old)) ** 2)
        if part <= eps:
            assert torch.equal(proj[i], scale[i])
            continue
        eta = np.sqrt(part / eps) - 1.0
        ref_sqrt = (s + eta * s_old) / (1.0 + eta)
        ref = ref_sqrt @ ref_sqrt
        got = to_cov(proj[i : i + 1], diag)[0]
        np.testing.assert_allclose(got, ref, atol=1e-8 * np.abs(ref).max())
        got_s = _sqrtm_np(got)
        np.testing.assert_allclose(np.sum((metric @ (got_s - s_old)) ** 2), eps, rtol=REL_TOL)
    _, cov_part = w2_distance(mean, proj, old_mean, old_scale, diag, scale_prec)
    assert (cov_part.numpy() <= eps * (1 + REL_TOL)).all()
    _, before = w2_distance(mean, scale, old_mean, old_scale, diag, scale_prec)
    np.testing.assert_allclose(cov_part.numpy()[before > eps], eps, rtol=REL_TOL)


def test_w2_distance_is_exact_w2_for_commuting_covariances():
    rng = np.random.default_rng(0)
    d = 4
    q, _ = np.linalg.qr(rng.standard_normal((d, d)))
    cov, old_cov = (q * rng.uniform(0.2, 2, d)) @ q.T, (q * rng.uniform(0.2, 2, d)) @ q.T
    mean, old_mean = rng.standard_normal(d), rng.standard_normal(d)
    root_old = _sqrtm_np(old_cov)
    w2_sq = np.sum((mean - old_mean) ** 2) + np.trace(cov + old_cov - 2 * _sqrtm_np(root_old @ cov @ root_old))
    t = lambda x: torch.as_tensor(x)[None]
    m, c = w2_distance(
        t(mean), t(np.linalg.cholesky(cov)), t(old_mean), t(np.linalg.cholesky(old_cov)), False, scale_prec=False
    )
    np.testing.assert_allclose(float(m + c), w2_sq, rtol=1e-10)


@pytest.mark.parametrize("diag", [False, True], ids=["full", "diag"])
@pytest.mark.parametrize("d", [1, 7, 35])
def test_frobenius_projection_meets_bound_and_matches_numpy(d, diag):
    mean, scale, old_mean, old_scale = gaussians(6, d, diag, "far", seed=40 + d)
    eps = 0.05
    proj = project_frobenius_cov(scale, old_scale, eps, diag)
    covs, old_covs = to_cov(scale, diag), to_cov(old_scale, diag)
    for i in range(scale.shape[0]):
        part = np.sum((covs[i] - old_covs[i]) ** 2)
        if part <= eps:
            assert torch.equal(proj[i], scale[i])
            continue
        eta = np.sqrt(part / eps) - 1.0
        ref = (covs[i] + eta * old_covs[i]) / (1.0 + eta)
        np.testing.assert_allclose(to_cov(proj[i : i + 1], diag)[0], ref, atol=1e-10 * np.abs(ref).max())
    _, cov_part = frobenius_distance(mean, proj, old_mean, old_scale, diag)
    assert (cov_part.numpy() <= eps * (1 + REL_TOL)).all()
    _, before = frobenius_distance(mean, scale, old_mean, old_scale, diag)
    np.testing.assert_allclose(cov_part.numpy()[before > eps], eps, rtol=REL_TOL)


def test_gaussian_kl_sums_to_torch_kl_divergence():
    mean, scale, old_mean, old_scale = gaussians(5, 6, False, "far", seed=7)
    m, c = gaussian_kl(mean, scale, old_mean, old_scale, diag=False)
    ref = torch.distributions.kl_divergence(
        torch.distributions.MultivariateNormal(mean, scale_tril=scale),
        torch.distributions.MultivariateNormal(old_mean, scale_tril=old_scale),
    )
    torch.testing.assert_close(m + c, ref, rtol=1e-10, atol=1e-12)
    md, cd = gaussian_kl(mean, scale.diagonal(dim1=-2, dim2=-1), old_mean, old_scale.diagonal(dim1=-2, dim2=-1), True)
    ref_d = torch.distributions.kl_divergence(
        torch.distributions.Independent(torch.distributions.Normal(mean, scale.diagonal(dim1=-2, dim2=-1)), 1),
        torch.distributions.Independent(torch.distributions.Normal(old_mean, old_scale.diagonal(dim1=-2, dim2=-1)), 1),
    )
    torch.testing.assert_close(md + cd, ref_d, rtol=1e-10, atol=1e-12)


# ---------------------------------------------------------------------------------------------------------------
# gradients


def _gradcheck_inputs(diag, d=3, n=4, seed=0):
    mean, scale, old_mean, old_scale = gaussians(n, d, diag, "far", seed=seed)
    # state 0 inside the bound (eta* = 0 branch), state 1 just outside, others far outside
    scale[0] = old_scale[0] * (1.0 + 1e-3)
    mean[0] = old_mean[0] + 1e-3
    _, s1, _, o1 = gaussians(1, d, diag, "just", seed=seed + 1)
    scale[1], old_scale[1] = s1[0], o1[0]
    return [x.clone().requires_grad_(True) for x in (mean, scale, old_mean, old_scale)]


@pytest.mark.parametrize("diag", [False, True], ids=["full", "diag"])
@pytest.mark.parametrize("kind", ["kl", "w2", "frob"])
def test_cov_projection_gradcheck(kind, diag):
    _, scale, _, old_scale = _gradcheck_inputs(diag)
    fn = {"kl": project_kl_cov, "w2": project_w2_cov, "frob": project_frobenius_cov}[kind]
    wrap = (lambda x: x) if diag else _tril_params
    assert torch.autograd.gradcheck(lambda s, o: fn(wrap(s), wrap(o), EPS_COV, diag), (scale, old_scale))


@pytest.mark.parametrize("diag", [False, True], ids=["full", "diag"])
def test_mean_projection_and_layer_gradcheck(diag):
    mean, scale, old_mean, old_scale = _gradcheck_inputs(diag)
    wrap = (lambda x: x) if diag else _tril_params
    assert torch.autograd.gradcheck(
        lambda m, mo, o: project_mean(m, mo, wrap(o), EPS_MEAN, diag), (mean, old_mean, old_scale)
    )
    layer = TrustRegionProjection("kl", EPS_MEAN, EPS_COV, diag)
    assert torch.autograd.gradcheck(
        lambda m, s: layer(m, wrap(s), old_mean.detach(), wrap(old_scale).detach()), (mean, scale)
    )


def test_kl_full_gradcheck_dim_7_and_repeated_eigenvalues():
    mean, scale, old_mean, old_scale = gaussians(3, 7, False, "far", seed=11)
    s = scale.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: project_kl_cov(x.tril(), old_scale, EPS_COV, False), (s,))
    # Sigma = c^2 Sigma_old: all relative eigenvalues equal; and the W2 square root at Sigma = sigma^2 I
    s2 = (2.0 * old_scale).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: project_kl_cov(x.tril(), old_scale, EPS_COV, False), (s2,))
    iso = (1.5 * torch.eye(4, dtype=torch.float64)).expand(2, 4, 4).clone().requires_grad_(True)
    old_iso = torch.eye(4, dtype=torch.float64).expand(2, 4, 4)
    assert torch.autograd.gradcheck(lambda x: project_w2_cov(x.tril(), old_iso, EPS_COV, False), (iso,))


def test_entropy_projection_and_trust_region_loss_gradcheck():
    mean, scale, old_mean, old_scale = _gradcheck_inputs(False)
    beta = float(entropy(scale.detach(), False).max()) + 0.1
    assert torch.autograd.gradcheck(lambda s: project_entropy(s.tril(), beta, False), (scale,))
    layer = TrustRegionProjection("kl", EPS_MEAN, EPS_COV, False)
    pm, ps = layer(mean.detach(), scale.detach(), old_mean.detach(), old_scale.detach())
    assert torch.autograd.gradcheck(lambda m, s: layer.trust_region_loss(m, s.tril(), pm, ps), (mean, scale))


# ---------------------------------------------------------------------------------------------------------------
# positive definiteness, near-singular inputs, float32


@pytest.mark.parametrize("kind", ["kl", "w2", "frob"])
def test_projected_covariances_positive_definite(kind):
    for diag in (False, True):
        mean, scale, old_mean, old_scale = gaussians(16, 35, diag, "far", seed=50)
        _, proj = TrustRegionProjection(kind, EPS_MEAN, EPS_COV, diag)(mean, scale, old_mean, old_scale)
        diag_entries = proj if diag else torch.diagonal(proj, dim1=-2, dim2=-1)
        assert (diag_entries > 0).all()
        if not diag:
            assert torch.equal(proj, proj.tril())
        assert np.linalg.eigvalsh(to_cov(proj, diag)).min() > 0


def _near_singular(n, d, seed, dtype=torch.float64):
    rng = np.random.default_rng(seed)
    covs = []
    for _ in range(n):
        q, _ = np.linalg.qr(rng.standard_normal((d, d)))
        eig = np.exp(rng.uniform(np.log(1e-3), np.log(3.0), d))
        eig[0] = 1e-8
        covs.append((q * eig) @ q.T)
    return torch.as_tensor(np.linalg.cholesky(np.stack(covs)), dtype=dtype)


@pytest.mark.parametrize("kind", ["kl", "w2", "frob"])
def test_near_singular_inputs_no_nan(kind):
    d = 7
    mean, scale, old_mean, old_scale = gaussians(4, d, False, "far", seed=60)
    for s, o in (
        (_near_singular(4, d, 1), old_scale),
        (scale, _near_singular(4, d, 2)),
        (_near_singular(4, d, 3), _near_singular(4, d, 4)),
    ):
        s = s.clone().requires_grad_(True)
        m = mean.clone().requires_grad_(True)
        layer = TrustRegionProjection(kind, EPS_MEAN, EPS_COV, False)
        pm, ps = layer(m, s, old_mean, o)
        assert torch.isfinite(pm).all() and torch.isfinite(ps).all()
        assert (torch.diagonal(ps, dim1=-2, dim2=-1) > 0).all()
        (pm.sum() + ps.sum()).backward()
        assert torch.isfinite(s.grad).all() and torch.isfinite(m.grad).all()
        if kind == "kl":
            # the eigenvalues of Sigma relative to Sigma_old are only accurate to about cond * 1e-16 here (cond up
            # to 1e8 on both sides), so the bound holds to 1e-4 instead of 1e-5
            _, c = gaussian_kl(pm, ps, old_mean, o, False)
            assert (c.detach().numpy() <= EPS_COV * (1 + 1e-4)).all()


def test_near_singular_diag_no_nan():
    std = torch.tensor([[1e-4, 1.0, 2.0], [1.0, 1e-4, 0.5]], dtype=torch.float64, requires_grad=True)
    old = torch.tensor([[1.0, 1.0, 1.0], [1e-4, 1.0, 1.0]], dtype=torch.float64)
    for kind in ("kl", "w2", "frob"):
        proj = TrustRegionProjection(kind, EPS_MEAN, EPS_COV, True)(torch.zeros(2, 3), std, torch.zeros(2, 3), old)[1]
        assert torch.isfinite(proj).all() and (proj > 0).all()
        (grad,) = torch.autograd.grad(proj.sum(), std)
        assert torch.isfinite(grad).all()


def test_kl_float32_meets_bound():
    mean, scale, old_mean, old_scale = gaussians(32, 35, False, "far", seed=70, dtype=torch.float32)
    pm, ps = TrustRegionProjection("kl", EPS_MEAN, EPS_COV, False)(mean, scale, old_mean, old_scale)
    assert ps.dtype == torch.float32
    m, c = kl_parts_np(pm.double(), ps.double(), old_mean.double(), old_scale.double(), False)
    np.testing.assert_allclose(c, EPS_COV, rtol=1e-3)
    np.testing.assert_allclose(m, EPS_MEAN, rtol=1e-4)


# ---------------------------------------------------------------------------------------------------------------
# layer: non-contextual covariance, loss, metrics, entropy control, errors


def test_non_contextual_covariance_is_projected_once():
    n, d = 10, 5
    mean, scale, old_mean, old_scale = gaussians(n, d, False, "far", seed=80)
    layer = TrustRegionProjection("kl", EPS_MEAN, EPS_COV, False)
    pm, ps = layer(mean, scale[:1], old_mean, old_scale[:1])
    assert pm.shape == (n, d) and ps.shape == (1, d, d)
    torch.testing.assert_close(ps, project_kl_cov(scale[:1], old_scale[:1], EPS_COV, False))
    # a contextual old covariance with a single new one broadcasts to one projection per state
    ps_ctx = layer(mean, scale[:1], old_mean, old_scale)[1]
    assert ps_ctx.shape == (n, d, d)
    torch.testing.assert_close(ps_ctx[3], project_kl_cov(scale[:1], old_scale[3:4], EPS_COV, False)[0])


def test_trust_region_loss_values():
    mean, scale, old_mean, old_scale = gaussians(8, 4, False, "far", seed=90)
    layer = TrustRegionProjection("kl", EPS_MEAN, EPS_COV, False, loss_weight=10.0)
    pm, ps = layer(mean, scale, old_mean, old_scale)
    loss = layer.trust_region_loss(mean, scale, pm, ps)
    m, c = kl_parts_np(mean, scale, pm, ps, False)
    np.testing.assert_allclose(float(loss), 10.0 * np.mean(m + c), rtol=1e-9)
    assert float(layer.trust_region_loss(pm, ps, pm, ps)) == pytest.approx(0.0, abs=1e-10)
    no_cov = layer.trust_region_loss(mean, scale, pm, ps, include_cov=False)
    np.testing.assert_allclose(float(no_cov), 10.0 * np.mean(m), rtol=1e-9)


def test_metrics_report_parts_before_and_after():
    mean, scale, old_mean, old_scale = gaussians(8, 4, False, "far", seed=91)
    layer = TrustRegionProjection("kl", EPS_MEAN, EPS_COV, False)
    pm, ps = layer(mean, scale, old_mean, old_scale)
    metrics = layer.metrics(mean, scale, old_mean, old_scale, pm, ps)
    m, c = kl_parts_np(mean, scale, old_mean, old_scale, False)
    assert metrics["trust_region/kl_mean"] == pytest.approx(m.mean(), rel=1e-9)
    assert metrics["trust_region/kl_cov_max"] == pytest.approx(c.max(), rel=1e-9)
    assert metrics["trust_region/kl_cov_projected_max"] == pytest.approx(EPS_COV, rel=REL_TOL)
    assert metrics["trust_region/kl_mean_projected"] == pytest.approx(EPS_MEAN, rel=REL_TOL)
    assert metrics["trust_region/cov_projected_fraction"] == 1.0
    assert all(k.startswith("trust_region/") and isinstance(v, float) for k, v in metrics.items())


def test_entropy_control_keeps_entropy_above_schedule():
    mean, scale, old_mean, old_scale = gaussians(8, 4, False, "far", seed=92)
    h0 = float(entropy(old_scale, False).mean())
    schedule = EntropySchedule("linear", target=h0 - 4.0, total_steps=100)
    layer = TrustRegionProjection("kl", EPS_MEAN, EPS_COV, False, entropy_schedule=schedule)
    small = 0.3 * scale  # much lower entropy than the old policy
    for step, bound in ((0, h0), (50, h0 - 2.0), (100, h0 - 4.0), (500, h0 - 4.0)):
        _, ps = layer(mean, small, old_mean, old_scale, step=step)  # the first call fixes H0 = old entropy
        assert schedule(step) == pytest.approx(bound)
        ent = entropy(ps, False)
        plain = entropy(project_kl_cov(small, old_scale, EPS_COV, False), False)
        assert (ent >= bound - 1e-9).all()
        torch.testing.assert_close(ent, torch.clamp(plain, min=bound))
    exp_schedule = EntropySchedule("exp", target=-1.0, total_steps=10, temperature=0.5, initial=3.0)
    assert exp_schedule(0) == pytest.approx(3.0) and exp_schedule(10) == pytest.approx(4.0 * 0.5**10 - 1.0)
    with pytest.raises(ValueError, match="step"):
        layer(mean, small, old_mean, old_scale)


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(ValueError, match="kind.*kl.*w2.*frob"):
        TrustRegionProjection("trpo", 0.1, 0.1, False)
    with pytest.raises(ValueError, match="eps_cov"):
        TrustRegionProjection("kl", 0.1, 0.0, False)
    with pytest.raises(ValueError, match="eps_mean"):
        project_mean(torch.zeros(2, 3), torch.zeros(2, 3), torch.ones(2, 3), -1.0, True)
    with pytest.raises(ValueError, match="scale"):
        project_kl_cov(torch.ones(2, 3, 4), torch.ones(2, 3, 4), 0.1, False)
    with pytest.raises(ValueError, match="mean"):
        gaussian_kl(torch.zeros(2, 4), torch.ones(2, 3), torch.zeros(2, 3), torch.ones(2, 3), True)
    with pytest.raises(ValueError, match="kind"):
        EntropySchedule("cosine", 0.0, 10)
    # a diverged policy (NaN scale) gets a clear error instead of a LAPACK failure
    bad = torch.eye(3, dtype=torch.float64).repeat(2, 1, 1) * 2.0
    bad[0, 1, 1] = float("nan")
    for fn in (project_kl_cov, project_w2_cov, project_frobenius_cov):
        with pytest.raises(ValueError, match="scale contains non-finite"):
            fn(bad, torch.eye(3, dtype=torch.float64), 0.01, False)
    with pytest.raises(ValueError, match="scale contains non-finite"):
        project_kl_cov(torch.tensor([[1.0, float("nan")]]), torch.ones(1, 2), 0.01, True)


# ---------------------------------------------------------------------------------------------------------------
# exhaustive sweeps (make test-full)


@pytest.mark.full
@pytest.mark.parametrize("diag", [False, True], ids=["full", "diag"])
@pytest.mark.parametrize("d", DIMS)
def test_kl_sweep_many_states_against_scipy(d, diag):
    for seed in range(3):
        for regime in ("far", "just"):
            mean, scale, old_mean, old_scale = gaussians(48, d, diag, regime, seed=100 + seed)
            proj_mean, proj = TrustRegionProjection("kl", EPS_MEAN, EPS_COV, diag)(mean, scale, old_mean, old_scale)
            after_mean, after_cov = kl_parts_np(proj_mean, proj, old_mean, old_scale, diag)
            np.testing.assert_allclose(after_mean, EPS_MEAN, rtol=REL_TOL)
            np.testing.assert_allclose(after_cov, EPS_COV, rtol=REL_TOL)
            covs, old_covs, proj_covs = to_cov(scale, diag), to_cov(old_scale, diag), to_cov(proj, diag)
            for i in range(len(covs)):
                ref, _ = kl_cov_projection_scipy(covs[i], old_covs[i], EPS_COV)
                np.testing.assert_allclose(proj_covs[i], ref, rtol=0, atol=REL_TOL * np.abs(ref).max())


@pytest.mark.full
def test_kl_full_gradcheck_dim_35():
    _, scale, _, old_scale = gaussians(2, 35, False, "far", seed=7)
    s, o = scale.clone().requires_grad_(True), old_scale.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(
        lambda a, b: project_kl_cov(a.tril(), b.tril(), EPS_COV, False), (s, o), fast_mode=True
    )


@pytest.mark.full
@pytest.mark.parametrize("d", DIMS)
def test_kl_float32_sweep(d):
    for diag in (False, True):
        mean, scale, old_mean, old_scale = gaussians(64, d, diag, "far", seed=200 + d, dtype=torch.float32)
        pm, ps = TrustRegionProjection("kl", EPS_MEAN, EPS_COV, diag)(mean, scale, old_mean, old_scale)
        assert torch.isfinite(ps).all()
        _, c = kl_parts_np(pm.double(), ps.double(), old_mean.double(), old_scale.double(), diag)
        np.testing.assert_allclose(c, EPS_COV, rtol=1e-3)


@pytest.mark.parametrize("kind", ["kl", "w2", "frob"])
def test_projected_gradient_descent_moves_to_target_within_trust_regions(kind):
    """TRPL-style loop on a non-contextual full Gaussian (float32): every iteration's projected policy stays in the
    trust region of the previous one (KL parts, or the kind's own parts), and the projected policy reaches a target
    Gaussian it is pulled towards (loss: KL(pi~ || target) + trust-region loss)."""
    torch.manual_seed(0)
    d = 5
    target_mean = torch.randn(1, d)
    target_scale = torch.linalg.cholesky(torch.eye(d) * 0.3 + 0.1)
    mean = torch.zeros(1, d, requires_grad=True)
    raw_scale = torch.eye(d).clone().requires_grad_(True)  # scale = tril(raw) with positive diagonal
    eps_mean, eps_cov = 0.05, 0.02
    layer = TrustRegionProjection(kind, eps_mean, eps_cov, diag=False, loss_weight=10.0)
    optimizer = torch.optim.Adam([mean, raw_scale], lr=0.05)
    scale_of = lambda raw: raw.tril(-1) + torch.diag_embed(torch.nn.functional.softplus(raw.diagonal()) + 1e-3)
    binding_mean = binding_cov = 0  # iterations that ended on the bound: the projection really constrained them
    for _ in range(40):
        old_mean, old_scale = mean.detach().clone(), scale_of(raw_scale).detach().clone()
        for _ in range(5):
            s = scale_of(raw_scale)
            proj_mean, proj_scale = layer(mean, s[None], old_mean, old_scale[None])
            kl_m, kl_c = gaussian_kl(proj_mean, proj_scale, target_mean, target_scale[None], False)
            loss = (kl_m + kl_c).mean() + layer.trust_region_loss(mean, s[None], proj_mean, proj_scale)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            assert torch.isfinite(mean).all() and torch.isfinite(raw_scale).all()
        with torch.no_grad():
            part_mean, part_cov = layer.distance(proj_mean, proj_scale, old_mean, old_scale[None])
            assert float(part_mean) <= eps_mean * (1 + 1e-4) and float(part_cov) <= eps_cov * (1 + 1e-4)
            binding_mean += float(part_mean) >= 0.999 * eps_mean
            binding_cov += float(part_cov) >= 0.999 * eps_cov
    assert binding_mean >= 3 and binding_cov >= 3
    final_m, final_c = gaussian_kl(proj_mean.detach(), proj_scale.detach(), target_mean, target_scale[None], False)
    start_m, start_c = gaussian_kl(torch.zeros(1, d), torch.eye(d)[None], target_mean, target_scale[None], False)
    assert float(final_m + final_c) < 0.05 * float(start_m + start_c)
