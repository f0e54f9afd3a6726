"""Per-state reference solutions with numpy/scipy (slow, independent of the batched torch code): the scipy baseline
of ``mp3rl bench projections`` and the reference of tests/algorithms/test_projections.py (it ships with the
benchmark, which needs it in an installed copy; the tests import it from here).

KL covariance projection on the dual: eta* >= 0 is the root of g'(eta) = eps - KL_cov(S(eta) || Sigma_old) with
S(eta) = ((eta Sigma_old^-1 + Sigma^-1) / (eta + 1))^-1, found by scipy's brentq on an expanding bracket; every
evaluation forms S(eta) with explicit inverses and log-determinants (no eigendecomposition).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq


def _kl_cov(cov: np.ndarray, old_cov: np.ndarray, old_prec: np.ndarray) -> float:
    d = cov.shape[0]
    _, logdet = np.linalg.slogdet(cov)
    _, logdet_old = np.linalg.slogdet(old_cov)
    return 0.5 * (float(np.trace(old_prec @ cov)) - d + logdet_old - logdet)


def kl_cov_projection_scipy(
    cov: np.ndarray, old_cov: np.ndarray, eps: float, xtol: float = 1e-14
) -> tuple[np.ndarray, float]:
    """One state: returns (projected covariance ``[d, d]``, eta*). eta* = 0 and the input when inside the bound."""
    old_prec = np.linalg.inv(old_cov)
    prec = np.linalg.inv(cov)

    def projected(eta: float) -> np.ndarray:
        return np.linalg.inv((eta * old_prec + prec) / (eta + 1.0))

    def dual_derivative(eta: float) -> float:
        return eps - _kl_cov(projected(eta), old_cov, old_prec)

    if dual_derivative(0.0) >= 0.0:
        return cov.copy(), 0.0
    hi = 1.0
    while dual_derivative(hi) < 0.0:
        hi *= 10.0
    eta = brentq(dual_derivative, 0.0, hi, xtol=xtol, rtol=4 * np.finfo(float).eps, maxiter=500)
    return projected(eta), float(eta)


def kl_cov_projection_scipy_batch(covs: np.ndarray, old_covs: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """Python loop of :func:`kl_cov_projection_scipy` over states ``[N, d, d]``; returns (covs, etas)."""
    out = np.empty_like(covs)
    etas = np.empty(covs.shape[0])
    for i in range(covs.shape[0]):
        out[i], etas[i] = kl_cov_projection_scipy(covs[i], old_covs[i], eps)
    return out, etas


def kl_var_projection_scipy(var: np.ndarray, old_var: np.ndarray, eps: float) -> tuple[np.ndarray, float]:
    """Diagonal version for one state, variances ``[d]``: returns (projected variances, eta*)."""

    def projected(eta: float) -> np.ndarray:
        return (eta + 1.0) / (eta / old_var + 1.0 / var)

    def dual_derivative(eta: float) -> float:
        v = projected(eta)
        return eps - 0.5 * float(np.sum(v / old_var - 1.0 + np.log(old_var) - np.log(v)))

    if dual_derivative(0.0) >= 0.0:
        return var.copy(), 0.0
    hi = 1.0
    while dual_derivative(hi) < 0.0:
        hi *= 10.0
    eta = brentq(dual_derivative, 0.0, hi, xtol=1e-14, rtol=4 * np.finfo(float).eps, maxiter=500)
    return projected(eta), float(eta)
