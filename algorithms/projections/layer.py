"""Trust-region projection layer: projects a Gaussian policy's output into the trust region around the old policy,
provides the trust-region (regression) loss and the logging metrics."""

from __future__ import annotations

import torch

from .closed_form import interpolate_mean, project_frobenius_cov, project_mean, project_w2_cov
from .distances import frobenius_distance, gaussian_kl, w2_distance
from .entropy import EntropySchedule, project_entropy
from .gaussian import check_bound, entropy, mahalanobis
from .kl_cov import project_kl_cov

PROJECTION_KINDS = ("kl", "w2", "frob")


class TrustRegionProjection:
    """TRPL projection for one distance kind (Otto et al. 2021; paper section 3.3, appendix C).

    Args:
        kind: "kl" (the paper's MP3 choice), "w2" (commutative Wasserstein, square-root parameterisation) or "frob".
        eps_mean: bound on the mean part of the distance. KL: 1/2 Mahalanobis under Sigma_old; W2 and Frobenius:
            the Mahalanobis distance without 1/2 (squared Euclidean with ``scale_prec=False``), as the authors' code.
        eps_cov: bound on the covariance part. KL: 1/2 (tr(Sigma_old^-1 Sigma) - d + log|Sigma_old| - log|Sigma|);
            W2: ||S_old^-1 S - I||_F^2 (``||S - S_old||_F^2`` without ``scale_prec``), S the symmetric square root;
            Frobenius: ||Sigma - Sigma_old||_F^2.
        diag: scale is a std vector ``[..., d]`` (True) or a lower Cholesky factor ``[..., d, d]`` (False).
        loss_weight: "trust region loss weight" of appendix F (coefficient of ``trust_region_loss``).
        entropy_schedule: optional :class:`EntropySchedule`; if given, the projected policy's entropy is kept
            >= the schedule's bound (applied after the trust-region projection, as the authors' default).
        scale_prec: W2 / Frobenius only: measure the mean (and the W2 covariance) part in the old precision metric
            (authors' default True). KL always uses it.
    """

    def __init__(
        self,
        kind: str,
        eps_mean: float,
        eps_cov: float,
        diag: bool,
        loss_weight: float = 10.0,
        entropy_schedule: EntropySchedule | None = None,
        scale_prec: bool = True,
    ):
        if kind not in PROJECTION_KINDS:
            raise ValueError(f"projection kind must be one of {PROJECTION_KINDS}, got {kind!r}")
        self.kind = kind
        self.eps_mean = check_bound(eps_mean, "eps_mean")
        self.eps_cov = check_bound(eps_cov, "eps_cov")
        self.diag = bool(diag)
        loss_weight = float(loss_weight)
        if not loss_weight >= 0.0:
            raise ValueError(f"loss_weight must be >= 0, got {loss_weight}")
        self.loss_weight = loss_weight
        if entropy_schedule is not None and not isinstance(entropy_schedule, EntropySchedule):
            raise TypeError("entropy_schedule must be an EntropySchedule or None")
        self.entropy_schedule = entropy_schedule
        self.scale_prec = bool(scale_prec)

    def distance(self, mean, scale, old_mean, old_scale) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean part, cov part) per state of this projection's distance from the old policy."""
        if self.kind == "kl":
            return gaussian_kl(mean, scale, old_mean, old_scale, self.diag)
        if self.kind == "w2":
            return w2_distance(mean, scale, old_mean, old_scale, self.diag, self.scale_prec)
        return frobenius_distance(mean, scale, old_mean, old_scale, self.diag, self.scale_prec)

    def _project_mean(self, mean, old_mean, old_scale) -> torch.Tensor:
        if self.kind == "kl":
            return project_mean(mean, old_mean, old_scale, self.eps_mean, self.diag)
        if self.scale_prec:
            part = mahalanobis(mean, old_mean, old_scale, self.diag)
        else:
            part = (mean - old_mean).square().sum(-1)
        return interpolate_mean(mean, old_mean, part, self.eps_mean)

    def _project_cov(self, scale, old_scale) -> torch.Tensor:
        if self.kind == "kl":
            return project_kl_cov(scale, old_scale, self.eps_cov, self.diag)
        if self.kind == "w2":
            return project_w2_cov(scale, old_scale, self.eps_cov, self.diag, self.scale_prec)
        return project_frobenius_cov(scale, old_scale, self.eps_cov, self.diag)

    def __call__(
        self,
        mean: torch.Tensor,
        scale: torch.Tensor,
        old_mean: torch.Tensor,
        old_scale: torch.Tensor,
        step: int | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Project (mean, scale) into the trust region around (old_mean, old_scale).

        Args: ``mean``/``old_mean`` ``[..., d]``; scales Cholesky ``[..., d, d]`` or std ``[..., d]`` (a single
            non-contextual covariance as a batch of 1); ``step`` for the entropy schedule (required if one is set).
        Returns: ``(proj_mean, proj_scale)``; a non-contextual covariance (batch 1, old batch 1) stays batch 1.
        Differentiable w.r.t. mean and scale (and the old ones).
        """
        proj_mean = self._project_mean(mean, old_mean, old_scale)
        proj_scale = self._project_cov(scale, old_scale)
        if self.entropy_schedule is not None:
            if step is None:
                raise ValueError("TrustRegionProjection: step is required when an entropy_schedule is set")
            with torch.no_grad():
                self.entropy_schedule.set_initial(float(entropy(old_scale, self.diag).mean()))
            proj_scale = project_entropy(proj_scale, self.entropy_schedule(step), self.diag)
        return proj_mean, proj_scale

    def trust_region_loss(
        self,
        mean: torch.Tensor,
        scale: torch.Tensor,
        proj_mean: torch.Tensor,
        proj_scale: torch.Tensor,
        include_cov: bool = True,
    ) -> torch.Tensor:
        """``loss_weight * mean_states(d_mean(pi, sg(pi~)) + d_cov(pi, sg(pi~)))`` with this kind's distance and the
        projected policy (gradient stopped) as the reference. Scalar tensor.

        ``include_cov=False`` drops the covariance part, as the authors' code does for a non-contextual covariance.
        """
        mean_part, cov_part = self.distance(mean, scale, proj_mean.detach(), proj_scale.detach())
        total = mean_part + cov_part if include_cov else mean_part
        return self.loss_weight * total.mean()

    @torch.no_grad()
    def metrics(
        self,
        mean: torch.Tensor,
        scale: torch.Tensor,
        old_mean: torch.Tensor,
        old_scale: torch.Tensor,
        proj_mean: torch.Tensor,
        proj_scale: torch.Tensor,
    ) -> dict[str, float]:
        """KL parts (1/2 convention) before and after projection, this kind's constraint parts, entropies and the
        fraction of states that were projected, as floats named ``trust_region/...``."""
        kl_mean, kl_cov = gaussian_kl(mean, scale, old_mean, old_scale, self.diag)
        kl_mean_p, kl_cov_p = gaussian_kl(proj_mean, proj_scale, old_mean, old_scale, self.diag)
        c_mean, c_cov = self.distance(mean, scale, old_mean, old_scale)
        out = {
            "trust_region/kl_mean": kl_mean.mean(),
            "trust_region/kl_cov": kl_cov.mean(),
            "trust_region/kl_mean_max": kl_mean.max(),
            "trust_region/kl_cov_max": kl_cov.max(),
            "trust_region/kl_mean_projected": kl_mean_p.mean(),
            "trust_region/kl_cov_projected": kl_cov_p.mean(),
            "trust_region/kl_mean_projected_max": kl_mean_p.max(),
            "trust_region/kl_cov_projected_max": kl_cov_p.max(),
            "trust_region/mean_constraint": c_mean.mean(),
            "trust_region/cov_constraint": c_cov.mean(),
            "trust_region/mean_projected_fraction": (c_mean > self.eps_mean).to(mean.dtype).mean(),
            "trust_region/cov_projected_fraction": (c_cov > self.eps_cov).to(mean.dtype).mean(),
            "trust_region/entropy": entropy(scale, self.diag).mean(),
            "trust_region/entropy_projected": entropy(proj_scale, self.diag).mean(),
        }
        return {k: float(v) for k, v in out.items()}
