"""Shape checks and elementary quantities of Gaussians in the projection layers' parameterisation.

Parameterisation (every function of this package):
    mean   ``[..., d]``
    scale  full covariance: lower Cholesky factor ``L`` with ``Sigma = L L^T``, shape ``[..., d, d]``
           diagonal covariance: standard deviations ``sigma``, ``Sigma = diag(sigma^2)``, shape ``[..., d]``
Leading dims are batch dims (one per state) and broadcast against each other, so a single non-contextual
covariance is a batch of one (``[1, d, d]`` or ``[1, d]``) beside a mean of shape ``[N, d]``.
"""

from __future__ import annotations

import math

import torch


def check_scale(scale: torch.Tensor, diag: bool, name: str = "scale") -> int:
    """Validate a scale tensor; returns the dimension d. Raises ValueError naming ``name`` on a bad shape."""
    if not isinstance(scale, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(scale).__name__}")
    if diag:
        if scale.dim() < 1:
            raise ValueError(f"{name}: diagonal scale (std) must have shape [..., d], got {tuple(scale.shape)}")
        return scale.shape[-1]
    if scale.dim() < 2 or scale.shape[-1] != scale.shape[-2]:
        raise ValueError(
            f"{name}: full scale (lower Cholesky factor) must have shape [..., d, d], got {tuple(scale.shape)}"
        )
    return scale.shape[-1]


def check_mean(mean: torch.Tensor, d: int, name: str = "mean") -> None:
    """Validate a mean tensor ``[..., d]`` against the scale's dimension d."""
    if not isinstance(mean, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(mean).__name__}")
    if mean.dim() < 1 or mean.shape[-1] != d:
        raise ValueError(f"{name} must have shape [..., {d}] to match the scale, got {tuple(mean.shape)}")


def check_bound(value: float, name: str) -> float:
    """A trust-region bound must be a finite positive number."""
    value = float(value)
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be a finite number > 0, got {value}")
    return value


def batch_shape(*shapes: torch.Size) -> torch.Size:
    """Broadcast batch shape of several tensors' batch dims."""
    return torch.broadcast_shapes(*shapes)


def broadcast_scales(scale: torch.Tensor, old_scale: torch.Tensor, diag: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """Expand two scales to their common batch shape (views, no copies)."""
    if scale.shape == old_scale.shape:
        return scale, old_scale
    event = scale.shape[-1:] if diag else scale.shape[-2:]
    n_event = len(event)
    shape = torch.broadcast_shapes(scale.shape[:-n_event], old_scale.shape[:-n_event]) + event
    return scale.expand(shape), old_scale.expand(shape)


def covariance(scale: torch.Tensor, diag: bool) -> torch.Tensor:
    """Covariance ``[..., d, d]`` (full) or variances ``[..., d]`` (diag)."""
    return scale.square() if diag else scale @ scale.mT


def log_det(scale: torch.Tensor, diag: bool) -> torch.Tensor:
    """``log|Sigma|`` per state ``[...]`` (= 2 sum log diag L, or 2 sum log sigma)."""
    diag_entries = scale if diag else torch.diagonal(scale, dim1=-2, dim2=-1)
    return 2.0 * torch.log(diag_entries).sum(-1)


def mahalanobis(mean: torch.Tensor, old_mean: torch.Tensor, old_scale: torch.Tensor, diag: bool) -> torch.Tensor:
    """Squared Mahalanobis distance ``(mean - old_mean)^T Sigma_old^{-1} (mean - old_mean)`` per state ``[...]``
    (no factor 1/2)."""
    diff = mean - old_mean
    if diag:
        return (diff / old_scale).square().sum(-1)
    shape = torch.broadcast_shapes(diff.shape[:-1], old_scale.shape[:-2])
    whitened = torch.linalg.solve_triangular(
        old_scale.expand(shape + old_scale.shape[-2:]), diff.expand(shape + diff.shape[-1:]).unsqueeze(-1), upper=False
    )
    return whitened.squeeze(-1).square().sum(-1)


def entropy(scale: torch.Tensor, diag: bool) -> torch.Tensor:
    """Differential entropy in nats per state ``[...]``: ``d/2 (1 + log 2 pi) + 1/2 log|Sigma|``."""
    d = scale.shape[-1]
    return 0.5 * d * (1.0 + math.log(2.0 * math.pi)) + 0.5 * log_det(scale, diag)


def raise_for_non_finite(error: Exception, **tensors: torch.Tensor) -> None:
    """Called when a factorisation failed: raise a ValueError naming the input with NaN/inf entries, if any (a
    diverged policy), else re-raise ``error``. Costs nothing on the normal path."""
    for name, tensor in tensors.items():
        if not bool(torch.isfinite(tensor).all()):
            raise ValueError(f"{name} contains non-finite values (NaN or inf); the policy has diverged") from error
    raise error
