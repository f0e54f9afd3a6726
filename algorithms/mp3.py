"""MP3 and MP3-BB (paper sections 3.2-3.4): a Gaussian policy over movement-primitive weights, trained with TRPL.

A decision is one MP segment: the policy sees s_t, samples weights w_t ~ pi(.|s_t), the segment wrapper turns them
into a desired trajectory that the controller tracks for k env steps, and returns the segment reward R_t^k (eq. 1)
and s_{t+k}. The samples are therefore ``(s_t, w_t, R_t^k, s_{t+k}, done, k)``, exactly the fields of
:class:`mp3rl.algorithms.base.Transitions` with ``lengths = k``.

* **MP3** (``replan_every = k < T``): ``SampleKind.SEGMENTS``. The critic V(s_t) is fit on segment starts
  (eq. 7); advantages use GAE over segments discounting by gamma^k of each segment's own length (segments may be
  shorter at the episode end or under event triggers), see :func:`mp3rl.algorithms.gae.segment_gae`. The time
  limit is terminal here (the observation contains t / T).
* **MP3-BB** (k = T): ``SampleKind.EPISODES``; one context -> one weight vector -> one episode return. With a
  critic (tables 2 and 6) A = R - V(c); without (tables 1, 3, 4, 5) A = R; both standardised over the batch.

The update itself (epochs over minibatches, projection of every minibatch's Gaussian onto the trust region around
the old policy, ratio of the projected policy, trust-region loss) is step-based TRPL's (:mod:`.trpl`). Neither the
MP nor the controller appears here: the policy update never needs them (section 3.3).
"""

from __future__ import annotations

from mp3rl.algorithms.base import SampleKind
from mp3rl.algorithms.config import MP3Config
from mp3rl.algorithms.trpl import TRPL


class MP3(TRPL):
    """MP3 with replanning every k steps: TRPL on segment samples."""

    name = "mp3"
    sample_kind = SampleKind.SEGMENTS
    config: MP3Config


class MP3BB(TRPL):
    """MP3-BB: black-box (one segment per episode), TRPL on episode samples."""

    name = "mp3-bb"
    sample_kind = SampleKind.EPISODES
    config: MP3Config
