"""Decomposed distances between Gaussians, each returned as (mean part, covariance part) per state ``[...]``.

The first Gaussian is the new policy pi, the second the reference ("old") one; see ``gaussian.py`` for the
parameterisation (lower Cholesky factor or std vector, batch dims broadcast).
"""

from __future__ import annotations

import torch

from .gaussian import broadcast_scales, check_mean, check_scale, covariance, log_det, mahalanobis
from .sqrtm import symmetric_sqrtm


def _check(mean, scale, old_mean, old_scale, diag) -> int:
    d = check_scale(scale, diag, "scale")
    if check_scale(old_scale, diag, "old_scale") != d:
        raise ValueError(f"old_scale has dimension {old_scale.shape[-1]}, scale has {d}")
    check_mean(mean, d, "mean")
    check_mean(old_mean, d, "old_mean")
    return d


def kl_cov_part(scale: torch.Tensor, old_scale: torch.Tensor, diag: bool) -> torch.Tensor:
    """Covariance part of KL(pi || pi_old) with factor 1/2:
    ``1/2 (tr(Sigma_old^-1 Sigma) - d + log|Sigma_old| - log|Sigma|)`` per state ``[...]``."""
    d = scale.shape[-1]
    scale, old_scale = broadcast_scales(scale, old_scale, diag)
    if diag:
        trace = (scale / old_scale).square().sum(-1)
    else:
        # tr(Sigma_old^-1 Sigma) = ||L_old^-1 L||_F^2
        trace = torch.linalg.solve_triangular(old_scale, scale, upper=False).square().sum((-2, -1))
    return 0.5 * (trace - d + log_det(old_scale, diag) - log_det(scale, diag))


def gaussian_kl(
    mean: torch.Tensor, scale: torch.Tensor, old_mean: torch.Tensor, old_scale: torch.Tensor, diag: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """KL(pi || pi_old) split as in the TRPL authors' code, both parts with the factor 1/2 (the convention the
    epsilon values of the paper's appendix F were tuned with):

        mean part = 1/2 (mu - mu_old)^T Sigma_old^-1 (mu - mu_old)
        cov part  = 1/2 (tr(Sigma_old^-1 Sigma) - d + log|Sigma_old| - log|Sigma|)

    Args: ``mean [..., d]``, ``scale`` (Cholesky ``[..., d, d]`` or std ``[..., d]``), the same for the old policy.
    Returns: ``(mean_part, cov_part)``, each ``[...]`` in nats (cov part over the scales' batch shape).
    """
    _check(mean, scale, old_mean, old_scale, diag)
    return 0.5 * mahalanobis(mean, old_mean, old_scale, diag), kl_cov_part(scale, old_scale, diag)


def sqrt_of_scale(scale: torch.Tensor, diag: bool) -> torch.Tensor:
    """Symmetric square root ``S`` of the covariance (``S S = Sigma``) for the W2 projection; the std itself when
    diagonal."""
    return scale if diag else symmetric_sqrtm(covariance(scale, diag))


def w2_cov_part_from_sqrt(sqrt: torch.Tensor, old_sqrt: torch.Tensor, diag: bool, scale_prec: bool) -> torch.Tensor:
    """Commutative W2 covariance part from symmetric square roots: ``||S - S_old||_F^2``
    (= tr(Sigma + Sigma_old - 2 S_old S)), or with ``scale_prec`` ``||S_old^-1 S - I||_F^2``
    (= tr(I + S_old^-1 Sigma S_old^-1 - 2 S_old^-1 S))."""
    sqrt, old_sqrt = broadcast_scales(sqrt, old_sqrt, diag)
    if diag:
        diff = sqrt / old_sqrt - 1.0 if scale_prec else sqrt - old_sqrt
        return diff.square().sum(-1)
    if scale_prec:
        eye = torch.eye(sqrt.shape[-1], dtype=sqrt.dtype, device=sqrt.device)
        diff = torch.linalg.solve(old_sqrt, sqrt) - eye
    else:
        diff = sqrt - old_sqrt
    return diff.square().sum((-2, -1))


def _mean_part(
    mean: torch.Tensor, old_mean: torch.Tensor, old_scale: torch.Tensor, diag: bool, scale_prec: bool
) -> torch.Tensor:
    """``(mu - mu_old)^T Sigma_old^-1 (mu - mu_old)`` with ``scale_prec``, else ``||mu - mu_old||^2``; ``[...]``."""
    if scale_prec:
        return mahalanobis(mean, old_mean, old_scale, diag)
    return (mean - old_mean).square().sum(-1)


def w2_distance(
    mean: torch.Tensor,
    scale: torch.Tensor,
    old_mean: torch.Tensor,
    old_scale: torch.Tensor,
    diag: bool,
    scale_prec: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Commutative 2-Wasserstein distance of the TRPL paper in the square-root parameterisation, no factor 1/2.

    With ``scale_prec`` (the authors' default) both parts are measured in the old policy's metric:
        mean part = (mu - mu_old)^T Sigma_old^-1 (mu - mu_old)
        cov part  = ||S_old^-1 S - I||_F^2
    without it: mean part ``||mu - mu_old||^2``, cov part ``||S - S_old||_F^2``, with S the symmetric square root of
    Sigma. Under commuting covariances the unscaled sum is the exact squared W2 distance.
    Returns ``(mean_part, cov_part)``, each ``[...]``.
    """
    _check(mean, scale, old_mean, old_scale, diag)
    mean_part = _mean_part(mean, old_mean, old_scale, diag, scale_prec)
    cov_part = w2_cov_part_from_sqrt(sqrt_of_scale(scale, diag), sqrt_of_scale(old_scale, diag), diag, scale_prec)
    return mean_part, cov_part


def frobenius_cov_part(scale: torch.Tensor, old_scale: torch.Tensor, diag: bool) -> torch.Tensor:
    """``||Sigma - Sigma_old||_F^2`` per state ``[...]``."""
    scale, old_scale = broadcast_scales(scale, old_scale, diag)
    diff = covariance(scale, diag) - covariance(old_scale, diag)
    return diff.square().sum(-1) if diag else diff.square().sum((-2, -1))


def frobenius_distance(
    mean: torch.Tensor,
    scale: torch.Tensor,
    old_mean: torch.Tensor,
    old_scale: torch.Tensor,
    diag: bool,
    scale_prec: bool = True,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Frobenius distance of the TRPL paper, no factor 1/2:
        mean part = (mu - mu_old)^T Sigma_old^-1 (mu - mu_old)   (``||mu - mu_old||^2`` without ``scale_prec``)
        cov part  = ||Sigma - Sigma_old||_F^2
    Returns ``(mean_part, cov_part)``, each ``[...]``.
    """
    _check(mean, scale, old_mean, old_scale, diag)
    mean_part = _mean_part(mean, old_mean, old_scale, diag, scale_prec)
    return mean_part, frobenius_cov_part(scale, old_scale, diag)
