"""Symmetric positive-definite matrix square root with a backward that stays finite for repeated eigenvalues.

The eigh backward has 1/(lambda_i - lambda_j) terms and is infinite for a covariance like sigma^2 I (the usual
initial policy). The square root's own derivative solves the Sylvester equation S dS + dS S = dSigma, which in the
eigenbasis is dS_ij = dSigma_ij / (sqrt(lambda_i) + sqrt(lambda_j)): always finite for positive-definite inputs.
"""

from __future__ import annotations

import torch


class _SymmetricSqrtm(torch.autograd.Function):
    @staticmethod
    def forward(ctx, cov: torch.Tensor) -> torch.Tensor:
        eigvals, eigvecs = torch.linalg.eigh(cov)
        root = eigvals.clamp_min(0.0).sqrt()
        ctx.save_for_backward(root, eigvecs)
        return (eigvecs * root.unsqueeze(-2)) @ eigvecs.mT

    @staticmethod
    def backward(ctx, grad_sqrt: torch.Tensor) -> torch.Tensor:
        root, eigvecs = ctx.saved_tensors
        grad_eig = eigvecs.mT @ grad_sqrt @ eigvecs
        denom = root.unsqueeze(-1) + root.unsqueeze(-2)
        grad_eig = grad_eig / denom.clamp_min(torch.finfo(root.dtype).tiny)
        grad_cov = eigvecs @ grad_eig @ eigvecs.mT
        # Sigma is symmetric: the gradient w.r.t. a symmetric input is the symmetric part.
        return 0.5 * (grad_cov + grad_cov.mT)


def symmetric_sqrtm(cov: torch.Tensor) -> torch.Tensor:
    """Symmetric square root ``S`` of a symmetric positive-definite ``cov [..., d, d]`` (``S S = cov``)."""
    return _SymmetricSqrtm.apply(cov)
