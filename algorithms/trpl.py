"""TRPL (Otto et al. 2021), step-based: trust-region projection layers instead of PPO's clipping (appendix C).

The update loop is :class:`mp3rl.algorithms.onpolicy.OnPolicyAlgorithm`'s; TRPL contributes its loss. For every
minibatch, the network's Gaussian (mu, Sigma) is projected into the trust region around the old policy
(mu_old, Sigma_old), per state, with :class:`mp3rl.algorithms.projections.TrustRegionProjection`:

    (mu~, Sigma~) = proj(mu, Sigma; mu_old, Sigma_old)          d_mean <= eps_mean, d_cov <= eps_cov
    L = -E[pi~(a|s) / pi_old(a|s) A] + w E[d(pi, sg(pi~))]      (w = trust_region_loss_weight)

The importance ratio uses the *projected* policy; the trust-region loss pulls the network output towards its own
projection, so that the unprojected network, which the actors sample from in the next iteration, also respects
the bounds (approximately; the projected policy respects them exactly). A state-independent covariance is
projected once (batch of 1) instead of once per state: all states share it; it is not regressed but set to its
projection after the policy epochs (as in the authors' code), so it respects eps_cov exactly.
"""

from __future__ import annotations

import torch

from mp3rl.algorithms.base import SampleKind
from mp3rl.algorithms.config import TRPLConfig
from mp3rl.algorithms.networks import gaussian_log_prob
from mp3rl.algorithms.onpolicy import OnPolicyAlgorithm
from mp3rl.algorithms.projections import TrustRegionProjection


class TRPL(OnPolicyAlgorithm):
    name = "trpl"
    sample_kind = SampleKind.STEPS
    config: TRPLConfig

    def __init__(self, obs_space, action_space, config: TRPLConfig, seed: int) -> None:
        super().__init__(obs_space, action_space, config, seed)
        self.projection = TrustRegionProjection(
            config.projection,
            config.eps_mean,
            config.eps_cov,
            diag=not self.policy.full,
            loss_weight=config.trust_region_loss_weight,
        )

    def project(self, mean, scale, old_mean, old_scale) -> tuple[torch.Tensor, torch.Tensor]:
        """Projected (mean, scale) for a batch; a shared covariance is projected once and broadcast back."""
        if self.config.contextual_std:
            return self.projection(mean, scale, old_mean, old_scale)
        proj_mean, proj_scale = self.projection(mean, scale[:1], old_mean, old_scale[:1])
        return proj_mean, proj_scale.expand_as(scale)

    def policy_loss(self, data: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        mean, scale = self.distribution(data)
        proj_mean, proj_scale = self.project(mean, scale, data["old_mean"], data["old_scale"])
        log_prob = gaussian_log_prob(data["actions"], proj_mean, proj_scale, self.policy.full)
        ratio = torch.exp(log_prob - data["old_log_prob"])
        surrogate = -(ratio * data["advantages"]).mean()
        # A shared covariance is not regressed: after the epochs it is set to its projection (after_policy_epochs),
        # as in the authors' code. A contextual one is pulled towards its projection by the loss.
        tr_loss = self.projection.trust_region_loss(
            mean, scale, proj_mean, proj_scale, include_cov=self.config.contextual_std
        )
        return surrogate + tr_loss, {"loss/surrogate": surrogate.detach(), "loss/trust_region": tr_loss.detach()}

    @torch.no_grad()
    def after_policy_epochs(self, data: dict[str, torch.Tensor]) -> None:
        """Set a state-independent covariance to its projection, so the covariance the actors sample from next
        respects eps_cov exactly (the authors' ``set_std`` after the policy epochs)."""
        if self.config.contextual_std:
            return
        mean, scale = self.distribution({k: v[:1] for k, v in data.items()})
        _, proj_scale = self.project(mean, scale, data["old_mean"][:1], data["old_scale"][:1])
        self.policy.set_shared_scale(proj_scale[0])

    @torch.no_grad()
    def change_metrics(self, data: dict[str, torch.Tensor]) -> dict[str, float]:
        """The projection's metrics of the final network vs the old policy: KL parts of the network output and of
        its projection (``..._projected``), projected fractions, entropies."""
        mean, scale = self.distribution(data)
        proj_mean, proj_scale = self.project(mean, scale, data["old_mean"], data["old_scale"])
        return self.projection.metrics(mean, scale, data["old_mean"], data["old_scale"], proj_mean, proj_scale)
