"""Trust-region projection layers (TRPL; paper section 3.3 and appendix C): KL (diagonal and full covariance),
commutative W2 and Frobenius, exact, batched over states and differentiable.

Parameterisation: mean ``[..., d]``; full covariance as its lower Cholesky factor ``[..., d, d]``, diagonal as a
std vector ``[..., d]``; batch dims broadcast (a non-contextual covariance is a batch of 1).
KL convention: both parts carry the factor 1/2 (authors' code; appendix F's eps values are in this convention).
"""

from .closed_form import interpolate_mean, project_frobenius_cov, project_mean, project_w2_cov
from .distances import frobenius_distance, gaussian_kl, kl_cov_part, w2_distance
from .entropy import EntropySchedule, project_entropy
from .gaussian import covariance, entropy, log_det, mahalanobis
from .kl_cov import project_kl_cov
from .layer import PROJECTION_KINDS, TrustRegionProjection

__all__ = [
    "EntropySchedule",
    "PROJECTION_KINDS",
    "TrustRegionProjection",
    "covariance",
    "entropy",
    "frobenius_distance",
    "gaussian_kl",
    "interpolate_mean",
    "kl_cov_part",
    "log_det",
    "mahalanobis",
    "project_entropy",
    "project_frobenius_cov",
    "project_kl_cov",
    "project_mean",
    "project_w2_cov",
    "w2_distance",
]
