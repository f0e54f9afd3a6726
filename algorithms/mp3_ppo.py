"""MP3-PPO and MP3-BB-PPO (paper section 4, appendix A Q3): MP3 / MP3-BB with PPO's clipped objective instead of
the trust-region projection.

Samples and advantages are MP3's (:mod:`.mp3`): segments with GAE over their own lengths, or whole episodes; the
loss is PPO's (:mod:`.ppo`), including the clipped critic loss when a critic is used.
"""

from __future__ import annotations

from mp3rl.algorithms.base import SampleKind
from mp3rl.algorithms.config import MP3PPOConfig
from mp3rl.algorithms.ppo import PPO


class MP3PPO(PPO):
    """MP3-PPO: replanning every k steps, PPO on segment samples."""

    name = "mp3-ppo"
    sample_kind = SampleKind.SEGMENTS
    config: MP3PPOConfig


class MP3BBPPO(PPO):
    """MP3-BB-PPO: black-box, PPO on episode samples."""

    name = "mp3-bb-ppo"
    sample_kind = SampleKind.EPISODES
    config: MP3PPOConfig
