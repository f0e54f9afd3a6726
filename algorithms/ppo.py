"""PPO (Schulman et al. 2017), step-based: one decision per env step, clipped importance ratio.

The whole update loop lives in :class:`mp3rl.algorithms.onpolicy.OnPolicyAlgorithm`; PPO contributes its loss:

    L = -E[min(r A, clip(r, 1 - eps, 1 + eps) A)] - c_H E[H(pi)],    r = pi(a|s) / pi_old(a|s)

and the clipped critic loss (``critic_clip``, table rows "critic clip" / "importance ratio clip").
"""

from __future__ import annotations

import torch

from mp3rl.algorithms.base import SampleKind
from mp3rl.algorithms.config import PPOConfig
from mp3rl.algorithms.networks import gaussian_entropy, gaussian_log_prob
from mp3rl.algorithms.onpolicy import OnPolicyAlgorithm


class PPO(OnPolicyAlgorithm):
    name = "ppo"
    sample_kind = SampleKind.STEPS
    config: PPOConfig

    def policy_loss(self, data: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        mean, scale = self.distribution(data)
        log_prob = gaussian_log_prob(data["actions"], mean, scale, self.policy.full)
        ratio = torch.exp(log_prob - data["old_log_prob"])
        adv = data["advantages"]
        eps = self.config.ratio_clip
        surrogate = torch.minimum(ratio * adv, ratio.clamp(1 - eps, 1 + eps) * adv)
        entropy = gaussian_entropy(scale, self.policy.full).mean()
        loss = -surrogate.mean() - self.config.entropy_coef * entropy
        clip_fraction = ((ratio - 1).abs() > eps).float().mean()
        return loss, {"loss/clip_fraction": clip_fraction, "loss/ratio_mean": ratio.mean().detach()}
