"""KL covariance projection (TRPL, Otto et al. 2021; paper appendix C), batched over states, exact and differentiable.

Problem per state: min_S KL_cov(S || Sigma) s.t. KL_cov(S || Sigma_old) <= eps, with the 1/2 convention
KL_cov(A || B) = 1/2 (tr(B^-1 A) - d + log|B| - log|A|). Its solution has the projected precision

    S^-1 = (eta Sigma_old^-1 + Sigma^-1) / (eta + 1) = (1 - tau) Sigma_old^-1 + tau Sigma^-1,   tau = 1 / (eta + 1),

with eta* >= 0 the minimiser of the convex dual g(eta) = eta eps - eta/2 log|Sigma_old| + (eta+1)/2 log|Q(eta)^-1|,
g'(eta) = eps - KL_cov(S(eta) || Sigma_old). So a state outside the bound has KL_cov(S(tau*) || Sigma_old) = eps,
a state inside has eta* = 0 (tau* = 1, S = Sigma, passed through bitwise).

Solving for tau, vectorised over states. Whiten with the old factor: B = L_old^-1 L and let lambda_i be the
eigenvalues of B^T B (Sigma relative to Sigma_old; one float64 `eigvalsh` per state, the dominant cost). In that
basis S is diagonal with s_i = lambda_i / D_i, D_i = (1 - tau) lambda_i + tau, and

    f(tau) = KL_cov(S(tau) || Sigma_old) = 1/2 sum_i (x_i - log(1 + x_i)),   x_i = s_i - 1 = tau (lambda_i - 1) / D_i
    f'(tau) = tau/2 sum_i (1 - lambda_i)^2 / D_i^2  > 0,

so every evaluation is O(d). f rises from f(0) = 0 to f(1) = KL_cov(Sigma || Sigma_old); we find f(tau*) = eps by
Newton on log f over log tau (f ~ tau^2 near 0, so this is almost linear) kept inside a bracket [lo, hi] with
bisection in log tau as the fallback, a fixed iteration cap and a per-state convergence mask (float64 numpy; only
unconverged states are iterated; typically 3-6 iterations). The bracket starts at tau_lo = sqrt(2 eps / C),
C = sum_i (lambda_i - 1)^2 / (lambda_i min(lambda_i, 1)), where f <= eps is guaranteed (from
x - log(1+x) <= x^2 / (1+x)), and at tau_hi = 1; the returned tau is the largest iterate known to be feasible (or
converged to a relative 1e-12).

Projected factor without inverting a covariance: S = L M^-1 L^T with M = tau I + (1 - tau) B^T B (M >= tau I). With
the "upper" Cholesky M = U U^T (U upper triangular, from the Cholesky of the flipped matrix), S = (L U^-T)(L U^-T)^T
and L U^-T is lower triangular with positive diagonal: it is the projected Cholesky factor, formed as the product
L (U^-1)^T with the triangular inverse U^-1, which the backward reuses.

Cost floor (``mp3rl bench projections`` measures it against one batched float64 ``eigvalsh`` of the same states;
figures in docs/benchmarks.md): forward+backward cannot reach that eigvalsh. The dual needs the relative spectrum
(that eigvalsh itself), or, without eigenvalues, a Cholesky and a triangular inverse of M per Newton evaluation, of
which a safeguarded Newton needs 3-6; and the Cholesky, triangular inverse, solves and products for the factor and
its gradient alone cost more than the eigvalsh, in float64 more than in float32 (batched float64 products of small
matrices are slower than float32 ones, while the eigvalsh floor is float64 either way).

Backward: the full-covariance projection is one custom autograd Function with a hand-derived reverse pass through
that chain (see `_KLCovProjectFull`); tau* is differentiated implicitly through the active constraint
F(tau, B) = f(tau; eig(B^T B)) - eps = 0: dtau/dB = -(dF/dB) / f'(tau) with dF/dB = tau^2 (B - B^-T) M^-2;
states inside the bound (eta* = 0) get no tau term. Gradients reach the new and the old scale. The diagonal case
uses a Function for tau*(lambda) only (dF/dlambda_i = tau^2 (lambda_i - 1) / (2 lambda_i D_i^2)) and autograd for
the rest.

Accuracy: the bound holds to ~1e-12 relative in float64 for well-conditioned inputs; with near-singular inputs on
both sides (condition numbers ~1e8) the relative eigenvalues are only accurate to ~cond * 1e-16 and the bound holds
to ~1e-5.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch.autograd.function import once_differentiable

from .gaussian import broadcast_scales, check_bound, check_scale, raise_for_non_finite

# Newton iterations are capped; typical states converge in 3-6, hard ones (near-singular covariances) in < 15.
MAX_ITERATIONS = 40
# Convergence: |log f(tau) - log eps| below this (relative error of the bound), or the bracket closed in log tau.
LOG_TOLERANCE = 1e-12
_TINY = np.finfo(np.float64).tiny
# The full-covariance projection runs on chunks of states whose [n, d, d] tensors take at most this many bytes each:
# glibc serves allocations above 32 MiB with a fresh mmap, so every temporary of a large batch would pay its page
# faults again; chunks keep each temporary below that and the heap reuses it. Results are the same per state bit
# for bit.
CHUNK_BYTES = 8 << 20


def _kl_terms(tau: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """f(tau) and f'(tau) per state, for eigenvalues ``lam [N, d]`` and ``tau [N]`` (float64)."""
    return _kl_terms_from(tau, lam, 1.0 - lam)


def _kl_terms_from(tau: np.ndarray, lam: np.ndarray, one_minus_lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # D = (1 - tau) lam + tau;  r = (1 - lam) / D;  x = tau (lam - 1) / D = -tau r
    t = tau[:, None]
    r = one_minus_lam / (lam + t * one_minus_lam)
    x = -t * r
    f = 0.5 * (x - np.log1p(x)).sum(-1)
    df = 0.5 * tau * (r * r).sum(-1)
    return f, df


def _solve_tau_one(lam: np.ndarray, eps: float, max_iterations: int) -> tuple[float, float]:
    """The same safeguarded Newton iteration as :func:`solve_tau` for one state ``lam [d]``, with Python scalars
    for the per-state quantities (a single non-contextual covariance: a few microseconds per iteration)."""
    oml = 1.0 - lam
    if 0.5 * float((lam - 1.0 - np.log(lam)).sum()) <= eps:
        return 1.0, 0.0
    log_eps = math.log(eps)
    spread = float((oml * oml / (lam * np.minimum(lam, 1.0))).sum())
    lo = math.log(min(math.sqrt(2.0 * eps / spread), 1.0))
    hi, u, feasible = 0.0, lo, lo
    for _ in range(max_iterations):
        t = math.exp(u)
        r = oml / (lam + t * oml)
        x = -t * r
        f = 0.5 * float((x - np.log1p(x)).sum())
        df = 0.5 * t * float(r @ r)
        residual = math.log(max(f, _TINY)) - log_eps
        converged = abs(residual) <= LOG_TOLERANCE
        if residual <= 0.0:
            lo = max(lo, u)
        else:
            hi = min(hi, u)
        if residual <= 0.0 or converged:
            feasible = u
        if converged or hi - lo <= LOG_TOLERANCE:
            break
        newton = u - residual * f / max(t * df, _TINY)
        u = newton if lo < newton < hi else 0.5 * (lo + hi)
    t = math.exp(feasible)
    r = oml / (lam + t * oml)
    return t, 0.5 * t * float(r @ r)


def solve_tau(lam: torch.Tensor, eps: float, max_iterations: int = MAX_ITERATIONS) -> tuple[torch.Tensor, torch.Tensor]:
    """tau* in (0, 1] per state from relative eigenvalues ``lam [N, d]`` (Sigma relative to Sigma_old).

    Runs in float64 numpy (the scalar problem per state is tiny; numpy has less per-call overhead than torch, which
    matters for a single non-contextual covariance). Converged states leave the working set.
    Returns ``(tau [N], dfdtau [N])`` as float64 tensors: tau exactly 1.0 (and f' = 0) where
    KL_cov(Sigma || Sigma_old) <= eps (inside the bound), else the root of f(tau) = eps on its feasible side
    (f(tau) <= eps (1 + LOG_TOLERANCE)), with f'(tau) there for the implicit backward.
    """
    lam_np = np.maximum(lam.detach().cpu().to(torch.float64).numpy(), _TINY)
    if lam_np.shape[0] == 1:
        tau_one, df_one = _solve_tau_one(lam_np[0], eps, max_iterations)
        return (
            torch.tensor([tau_one], dtype=torch.float64, device=lam.device),
            torch.tensor([df_one], dtype=torch.float64, device=lam.device),
        )
    tau = np.ones(lam_np.shape[0])
    dfdtau = np.zeros(lam_np.shape[0])
    active = np.nonzero(0.5 * (lam_np - 1.0 - np.log(lam_np)).sum(-1) > eps)[0]
    if active.size:
        lam_a = lam_np[active]
        oml_a = 1.0 - lam_a
        log_eps = np.log(eps)
        spread = (np.square(oml_a) / (lam_a * np.minimum(lam_a, 1.0))).sum(-1)
        # working set (shrinks as states converge); w_index maps it back into the active states
        w_index = np.arange(active.size)
        w_lam, w_oml = lam_a, oml_a
        lo = np.log(np.minimum(np.sqrt(2.0 * eps / spread), 1.0))  # log tau with f <= eps
        hi = np.zeros_like(lo)  # log 1, where f > eps
        u = lo.copy()
        feasible = lo.copy()  # per active state
        w_feasible = lo.copy()
        for _ in range(max_iterations):
            tau_u = np.exp(u)
            f, df = _kl_terms_from(tau_u, w_lam, w_oml)
            # f > 0 and f' > 0 for every active state (some lambda_i != 1, tau >= its positive lower bound); the
            # floors only keep the arithmetic warning-free
            residual = np.log(np.maximum(f, _TINY)) - log_eps
            below = residual <= 0.0
            converged = np.abs(residual) <= LOG_TOLERANCE
            lo = np.where(below, np.maximum(lo, u), lo)
            hi = np.where(below, hi, np.minimum(hi, u))
            # a converged iterate counts as feasible: it exceeds the bound by at most a relative LOG_TOLERANCE
            w_feasible = np.where(below | converged, u, w_feasible)
            # Newton on log f over log tau: d log f / d log tau = tau f' / f
            newton = u - residual * f / np.maximum(tau_u * df, _TINY)
            inside = (newton > lo) & (newton < hi) & np.isfinite(newton)
            u = np.where(inside, newton, 0.5 * (lo + hi))
            done = converged | (hi - lo <= LOG_TOLERANCE)
            if done.any():
                feasible[w_index[done]] = w_feasible[done]
                keep = ~done
                if not keep.any():
                    break
                w_index, w_lam, w_oml = w_index[keep], w_lam[keep], w_oml[keep]
                lo, hi, u, w_feasible = lo[keep], hi[keep], u[keep], w_feasible[keep]
        else:
            feasible[w_index] = w_feasible
        tau_a = np.exp(feasible)
        tau[active] = tau_a
        dfdtau[active] = _kl_terms_from(tau_a, lam_a, oml_a)[1]
    return torch.from_numpy(tau).to(lam.device), torch.from_numpy(dfdtau).to(lam.device)


class _KLCovProjectFull(torch.autograd.Function):
    """Full-covariance KL projection ``(L [N,d,d], L_old [N,d,d]) -> L~ [N,d,d]`` with a hand-derived backward.

    Forward: B = L_old^-1 L, A = B^T B, tau* from eig(A), M = tau I + (1 - tau) A = U U^T, L~ = L U^-T (U^-1 kept
    for the backward).
    Backward (reverse mode through the same chain; only lower-triangular entries are parameters):
        L~ = L U^-T          ->  Lbar = Gbar U^-1,   Ubar = -U^-T Gbar^T L~
        M = U U^T            ->  Mbar = U^-T sym(Psi(U^T Ubar)) U^-1   (Psi: upper triangle, halved diagonal)
        M(tau, A)            ->  taubar = tr(Mbar) - <Mbar, A>,   Abar = (1 - tau) Mbar
        tau*(A) implicit     ->  Abar -= taubar / f'(tau) * dF/dA,   2 B dF/dA = tau^2 (B - B^-T) M^-2
        A = B^T B            ->  Bbar = 2 B Abar
        B = L_old^-1 L       ->  Lbar += L_old^-T Bbar,   L_oldbar = -L_old^-T Bbar B^T
    States inside the bound (tau = 1) have M = U = I exactly, so the chain reduces to Lbar = Gbar; their tau term
    is masked out (eta* = 0 is not an active constraint). First-order gradients only (no double backward).
    """

    @staticmethod
    def forward(ctx, scale: torch.Tensor, old_scale: torch.Tensor, eps: float) -> torch.Tensor:
        whitened = torch.linalg.solve_triangular(old_scale, scale, upper=False)
        gram = whitened.mT @ whitened
        if gram.dtype == torch.float64:
            gram64 = gram
            whitened64 = whitened
        else:
            # the eigenvalues need the float64 Gram matrix of B: a float32 B^T B would square B's rounding error
            # and lose every relative eigenvalue below ~1e-7 (a std ratio below ~3e-4)
            whitened64 = whitened.to(torch.float64)
            gram64 = whitened64.mT @ whitened64
        # KL_cov(Sigma || Sigma_old) = 1/2 (||B||_F^2 - d - 2 log|det B|) needs no eigenvalues: states inside the
        # bound skip the eigendecomposition (the dominant cost) and the solver
        diag64 = torch.diagonal(whitened64, dim1=-2, dim2=-1)
        full_step = 0.5 * (
            torch.diagonal(gram64, dim1=-2, dim2=-1).sum(-1) - gram64.shape[-1] - 2.0 * torch.log(diag64.abs()).sum(-1)
        )
        active = full_step > eps
        ctx.all_inside = not bool(active.any())
        if ctx.all_inside:
            return scale.clone()
        if bool(active.all()):
            tau64, dfdtau = solve_tau(torch.linalg.eigvalsh(gram64), eps)
        else:
            tau64 = torch.ones(gram64.shape[0], dtype=torch.float64, device=gram64.device)
            dfdtau = torch.zeros_like(tau64)
            tau64[active], dfdtau[active] = solve_tau(torch.linalg.eigvalsh(gram64[active]), eps)
        tau = tau64.to(scale.dtype)
        # M = tau I + (1 - tau) B^T B, built flipped for the upper Cholesky factor (flip(I) = I)
        m_flipped = gram.flip(-2, -1) * (1.0 - tau)[:, None, None]
        m_flipped.diagonal(dim1=-2, dim2=-1).add_(tau[:, None])
        upper = torch.linalg.cholesky(m_flipped).flip(-2, -1)
        # U^-1 once (the backward needs it too), then L U^-T as a product: exactly lower triangular (every entry
        # above the diagonal is a sum of products with a structural zero factor)
        eye = torch.eye(upper.shape[-1], dtype=upper.dtype, device=upper.device)
        upper_inv = torch.linalg.solve_triangular(upper, eye, upper=True)
        projected = scale @ upper_inv.mT
        projected_mask = tau64 < 1.0
        if not bool(projected_mask.all()):
            projected = torch.where(projected_mask[:, None, None], projected, scale)
        ctx.save_for_backward(old_scale, whitened, gram, upper_inv, projected, tau64, dfdtau)
        return projected

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_projected: torch.Tensor):
        if ctx.all_inside:  # identity map: the projection returned its input
            return grad_projected.tril(), None, None
        old_scale, whitened, gram, upper_inv, projected, tau64, df = ctx.saved_tensors
        tau = tau64.to(whitened.dtype)[:, None, None]
        g = grad_projected.tril()
        # U^T Ubar = -Gbar^T L~; Mbar = U^-T sym(Psi(U^T Ubar)) U^-1 = -1/2 U^-T (psi + psi^T) U^-1, psi = Psi(Gbar^T L~)
        psi = (g.mT @ projected).triu_()
        psi.diagonal(dim1=-2, dim2=-1).mul_(0.5)
        minus_2_grad_m = upper_inv.mT @ (psi + psi.mT) @ upper_inv
        active = tau64 < 1.0
        # Bbar = 2 (1 - tau) B Mbar + w (B - B^-T) M^-2 with w = -taubar tau^2 / f'(tau)
        coeff = -(1.0 - tau)
        if bool(active.any()):
            # taubar = tr(Mbar) - <Mbar, B^T B>
            grad_tau = -0.5 * (
                torch.diagonal(minus_2_grad_m, dim1=-2, dim2=-1).sum(-1) - (minus_2_grad_m * gram).sum((-2, -1))
            )
            weight = torch.where(active, -grad_tau.to(torch.float64) / torch.where(active, df, 1.0), 0.0)
            weight = weight.to(whitened.dtype)[:, None, None] * tau.square()
            m_inv = upper_inv.mT @ upper_inv
            m_inv_sq = m_inv @ m_inv
            # B^-T M^-2 as one triangular solve with B^T (upper)
            grad_whitened = whitened @ torch.addcmul(coeff * minus_2_grad_m, weight, m_inv_sq)
            grad_whitened.sub_(weight * torch.linalg.solve_triangular(whitened.mT, m_inv_sq, upper=True))
        else:
            grad_whitened = whitened @ (coeff * minus_2_grad_m)
        back = torch.linalg.solve_triangular(old_scale.mT, grad_whitened, upper=True)
        grad_scale = torch.baddbmm(back, g, upper_inv).tril_()
        grad_old = (back @ whitened.mT).tril_().neg_()
        return grad_scale, grad_old, None


class _KLCovTauDiag(torch.autograd.Function):
    """tau*(lambda) for diagonal covariances, lambda = (sigma / sigma_old)^2 ``[N, d]``; implicit backward
    dtau/dlambda_i = -(dF/dlambda_i) / f'(tau), dF/dlambda_i = tau^2 (lambda_i - 1) / (2 lambda_i D_i^2)."""

    @staticmethod
    def forward(ctx, lam: torch.Tensor, eps: float) -> torch.Tensor:
        tau, dfdtau = solve_tau(lam, eps)
        ctx.save_for_backward(lam, tau, dfdtau)
        return tau.to(lam.dtype)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_tau: torch.Tensor):
        lam, tau, dfdtau = ctx.saved_tensors
        active = tau < 1.0
        lam64 = lam.to(torch.float64).clamp_min(torch.finfo(torch.float64).tiny)
        t = tau[:, None]
        denom = (1.0 - t) * lam64 + t
        dF_dlam = 0.5 * t.square() * (lam64 - 1.0) / (lam64 * denom.square())
        weight = torch.where(active, -grad_tau.to(torch.float64) / torch.where(active, dfdtau, 1.0), 0.0)
        return (weight[:, None] * dF_dlam).to(lam.dtype), None


def project_kl_cov(scale: torch.Tensor, old_scale: torch.Tensor, eps_cov: float, diag: bool) -> torch.Tensor:
    """KL covariance projection: the scale of argmin_S KL_cov(S || Sigma) s.t. KL_cov(S || Sigma_old) <= eps_cov.

    KL_cov carries the factor 1/2: ``1/2 (tr(Sigma_old^-1 S) - d + log|Sigma_old| - log|S|)`` (authors' convention,
    with which the paper's eps values were tuned).

    Args:
        scale: new policy's lower Cholesky factor ``[..., d, d]`` (or std ``[..., d]`` if ``diag``).
        old_scale: old policy's, same layout; batch dims broadcast against ``scale``'s.
        eps_cov: bound on the covariance part, nats.
    Returns:
        projected scale over the broadcast batch shape, lower triangular with positive diagonal (or positive std).
        States already inside the bound are returned bitwise unchanged. Differentiable in ``scale`` and
        ``old_scale`` (implicit differentiation through eta*).
    """
    check_bound(eps_cov, "eps_cov")
    d = check_scale(scale, diag, "scale")
    if check_scale(old_scale, diag, "old_scale") != d:
        raise ValueError(f"old_scale has dimension {old_scale.shape[-1]}, scale has {d}")
    scale, old_scale = broadcast_scales(scale, old_scale, diag)
    batch = scale.shape[:-1] if diag else scale.shape[:-2]
    if diag:
        lam = (scale / old_scale).square()
        if not bool(torch.isfinite(lam).all()):
            raise_for_non_finite(ValueError("std ratio is not finite"), scale=scale, old_scale=old_scale)
        tau = _KLCovTauDiag.apply(lam.reshape(-1, d), eps_cov).reshape(batch)
        t = tau.unsqueeze(-1)
        # 1/s^2 = (1 - tau)/sigma_old^2 + tau/sigma^2
        projected = scale * old_scale * torch.rsqrt((1.0 - t) * scale.square() + t * old_scale.square())
        return torch.where(t < 1.0, projected, scale)
    shape = scale.shape
    try:
        flat, flat_old = scale.reshape(-1, d, d), old_scale.reshape(-1, d, d)
        per_chunk = max(1, CHUNK_BYTES // (d * d * flat.element_size()))
        if flat.shape[0] <= per_chunk:
            projected = _KLCovProjectFull.apply(flat, flat_old, eps_cov)
        else:  # split / cat: one gradient concatenation in the backward, no per-chunk full-size buffers
            chunks = zip(flat.split(per_chunk), flat_old.split(per_chunk))
            projected = torch.cat([_KLCovProjectFull.apply(a, b, eps_cov) for a, b in chunks])
    except torch.linalg.LinAlgError as error:
        raise_for_non_finite(error, scale=scale, old_scale=old_scale)
    return projected.reshape(shape)
