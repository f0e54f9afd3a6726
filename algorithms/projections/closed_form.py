"""Closed-form projections: the mean (any distance), and the W2 and Frobenius covariance projections.

Each one moves the new parameter on the straight line towards the old one, which is the exact projection because
each constraint is a (weighted) squared norm of the difference: with part = distance(new, old) > eps,
    eta = sqrt(part / eps) - 1,   projected = (new + eta old) / (1 + eta),
so distance(projected, old) = part / (1 + eta)^2 = eps. States inside their bound pass through bitwise.
"""

from __future__ import annotations

import torch

from .distances import frobenius_cov_part, sqrt_of_scale, w2_cov_part_from_sqrt
from .gaussian import (
    broadcast_scales,
    check_bound,
    check_mean,
    check_scale,
    covariance,
    mahalanobis,
    raise_for_non_finite,
)


def interpolate_mean(
    mean: torch.Tensor, old_mean: torch.Tensor, mean_part: torch.Tensor, eps_mean: float
) -> torch.Tensor:
    """Move ``mean [..., d]`` towards ``old_mean`` so that a quadratic ``mean_part [...]`` (of ``mean - old_mean``)
    drops to ``eps_mean``; states with ``mean_part <= eps_mean`` are unchanged."""
    active = mean_part > eps_mean
    # Inactive states get omega = 0 through a safe value, so no NaN reaches the gradient of torch.where.
    omega = torch.sqrt(torch.where(active, mean_part, torch.full_like(mean_part, eps_mean)) / eps_mean) - 1.0
    omega = omega.unsqueeze(-1)
    projected = (mean + omega * old_mean) / (1.0 + omega)
    return torch.where(active.unsqueeze(-1), projected, mean.expand_as(projected))


def project_mean(
    mean: torch.Tensor, old_mean: torch.Tensor, old_scale: torch.Tensor, eps_mean: float, diag: bool
) -> torch.Tensor:
    """KL mean projection: argmin_m (mu - m)^T Sigma_old^-1 (mu - m) s.t. 1/2 (m - mu_old)^T Sigma_old^-1 (m - mu_old)
    <= eps_mean (the KL mean part with its factor 1/2, authors' convention).

    Closed form: with m0 = 1/2 Mahalanobis > eps_mean, omega = sqrt(m0 / eps_mean) - 1,
    projected = (mu + omega mu_old) / (1 + omega).
    Args: ``mean``, ``old_mean`` ``[..., d]``; ``old_scale`` Cholesky ``[..., d, d]`` or std ``[..., d]``.
    Returns: projected mean over the broadcast batch shape ``[..., d]``; differentiable.
    """
    check_bound(eps_mean, "eps_mean")
    d = check_scale(old_scale, diag, "old_scale")
    check_mean(mean, d, "mean")
    check_mean(old_mean, d, "old_mean")
    return interpolate_mean(mean, old_mean, 0.5 * mahalanobis(mean, old_mean, old_scale, diag), eps_mean)


def _interpolation_weight(part: torch.Tensor, eps: float) -> tuple[torch.Tensor, torch.Tensor]:
    active = part > eps
    eta = torch.sqrt(torch.where(active, part, torch.full_like(part, eps)) / eps) - 1.0
    return active, eta


def _check_pair(scale, old_scale, eps_cov, diag) -> int:
    check_bound(eps_cov, "eps_cov")
    d = check_scale(scale, diag, "scale")
    if check_scale(old_scale, diag, "old_scale") != d:
        raise ValueError(f"old_scale has dimension {old_scale.shape[-1]}, scale has {d}")
    return d


def project_w2_cov(
    scale: torch.Tensor, old_scale: torch.Tensor, eps_cov: float, diag: bool, scale_prec: bool = True
) -> torch.Tensor:
    """Commutative W2 covariance projection in the square-root parameterisation (TRPL).

    Constraint: ``||S_old^-1 S - I||_F^2 <= eps_cov`` (``scale_prec``, authors' default) or ``||S - S_old||_F^2``,
    S the symmetric square root of Sigma; solution S~ = (S + eta S_old) / (1 + eta), eta = sqrt(part / eps) - 1.
    Takes and returns Cholesky factors ``[..., d, d]`` (returned: the Cholesky factor of S~ S~) or stds ``[..., d]``.
    """
    _check_pair(scale, old_scale, eps_cov, diag)
    scale, old_scale = broadcast_scales(scale, old_scale, diag)
    try:
        return _project_w2_cov(scale, old_scale, eps_cov, diag, scale_prec)
    except torch.linalg.LinAlgError as error:
        raise_for_non_finite(error, scale=scale, old_scale=old_scale)
        raise  # not reached: raise_for_non_finite always raises


def _project_w2_cov(scale, old_scale, eps_cov, diag, scale_prec):
    sqrt, old_sqrt = sqrt_of_scale(scale, diag), sqrt_of_scale(old_scale, diag)
    active, eta = _interpolation_weight(w2_cov_part_from_sqrt(sqrt, old_sqrt, diag, scale_prec), eps_cov)
    if diag:
        eta = eta.unsqueeze(-1)
        projected = (sqrt + eta * old_sqrt) / (1.0 + eta)
        return torch.where(active.unsqueeze(-1), projected, scale)
    eta = eta[..., None, None]
    proj_sqrt = (sqrt + eta * old_sqrt) / (1.0 + eta)
    projected = torch.linalg.cholesky(proj_sqrt @ proj_sqrt)
    return torch.where(active[..., None, None], projected, scale)


def project_frobenius_cov(scale: torch.Tensor, old_scale: torch.Tensor, eps_cov: float, diag: bool) -> torch.Tensor:
    """Frobenius covariance projection: ``||Sigma - Sigma_old||_F^2 <= eps_cov``;
    Sigma~ = (Sigma + eta Sigma_old) / (1 + eta), eta = sqrt(part / eps) - 1 (a convex combination, so positive
    definite). Takes and returns Cholesky factors ``[..., d, d]`` or stds ``[..., d]``."""
    _check_pair(scale, old_scale, eps_cov, diag)
    scale, old_scale = broadcast_scales(scale, old_scale, diag)
    try:
        return _project_frobenius_cov(scale, old_scale, eps_cov, diag)
    except torch.linalg.LinAlgError as error:
        raise_for_non_finite(error, scale=scale, old_scale=old_scale)
        raise  # not reached: raise_for_non_finite always raises


def _project_frobenius_cov(scale, old_scale, eps_cov, diag):
    active, eta = _interpolation_weight(frobenius_cov_part(scale, old_scale, diag), eps_cov)
    cov, old_cov = covariance(scale, diag), covariance(old_scale, diag)
    if diag:
        eta = eta.unsqueeze(-1)
        projected = torch.sqrt((cov + eta * old_cov) / (1.0 + eta))
        return torch.where(active.unsqueeze(-1), projected, scale)
    eta = eta[..., None, None]
    projected = torch.linalg.cholesky((cov + eta * old_cov) / (1.0 + eta))
    return torch.where(active[..., None, None], projected, scale)
