"""The one interface every learning method implements, so the platform drives all of them the same way.

Roles (RLlib-style split): a *learner* holds an :class:`Algorithm` and runs ``update``; *rollout actors* hold a
lightweight :class:`Policy` made by ``Algorithm.make_policy()``, receive ``Algorithm.policy_weights()`` through the
object store, and return :class:`Transitions`. Nothing here knows about Ray or MLflow.

Action semantics (the rule of Stable-Baselines3, CleanRL and RLlib): a policy samples its *unbounded* distribution
(a Gaussian for every method but SAC, whose tanh squash is already in bounds) and returns that raw sample from
``Policy.act``; the rollout worker keeps it unchanged in ``Transitions.actions`` (and the policy's ``log_prob`` in
``policy_info`` is the log-density of that raw sample), and passes ``clip(a, action_space.low, action_space.high)``
to ``env.step``, in training and in evaluation alike (the deterministic mean is clipped too). The env and its
rewards (e.g. a control cost sum a^2) therefore only ever see in-bound actions. For the MP methods the action is the
MP parameter vector and the bounds are the MP env's (learned tau / delay; weights are unbounded); the segment
wrapper clips them once more before they reach the primitive.

Sample kinds (what a rollout worker returns for one decision of the policy):
    STEPS     one env step per decision (PPO, TRPL, SAC, NDP) on the step-based env.
    SEGMENTS  one MP segment per decision (MP3, MP3-PPO) on the replanning MP env; segments may differ in length.
    EPISODES  one decision per episode (MP3-BB, MP3-BB-PPO, ES, CMORE) on the black-box MP env (k = T).
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np


class SampleKind(str, enum.Enum):  # noqa: UP042 (StrEnum would change str() of members)
    STEPS = "steps"
    SEGMENTS = "segments"
    EPISODES = "episodes"


@dataclass
class Transitions:
    """Time-major samples of N parallel envs over T decisions; every array is ``[T, N, ...]``.

    Column n is one env for the whole batch, in time order, so GAE can run down the columns. With several rollout
    actors the platform concatenates their batches along axis 1 (actor j's envs after actor j-1's).

    Attributes:
        obs: ``[T, N, obs_dim]`` raw (unnormalised) observation the decision was made on.
        actions: ``[T, N, act_dim]`` the raw sampled action as ``Policy.act`` returned it, *before* the clip to the
            action space that the env received (MP parameters for MP methods); log-probabilities refer to it.
        rewards: ``[T, N]`` the decision's reward: step reward, or segment reward R_t^k (eq. 1).
        next_obs: ``[T, N, obs_dim]`` observation after the decision; at an episode end the final observation
            (before any auto-reset).
        terminated: ``[T, N]`` bool, the episode ended in a terminal state (no bootstrap).
        truncated: ``[T, N]`` bool, the episode was cut by the time limit (bootstrap from ``next_obs``).
        lengths: ``[T, N]`` int, env steps the decision took (1 for STEPS; k or fewer for SEGMENTS; T for EPISODES).
        policy_info: ``[T, N, ...]`` arrays that ``Policy.act`` returned (e.g. ``log_prob``, ``mean``, ``std``).
        infos: optional ``[T, N]`` per-decision scalars the env reported (e.g. ``success``) for train metrics.
    """

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    lengths: np.ndarray
    policy_info: dict[str, np.ndarray] = field(default_factory=dict)
    infos: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def env_steps(self) -> int:
        """Env steps this batch consumed."""
        return int(self.lengths.sum())

    @property
    def num_decisions(self) -> int:
        return int(self.rewards.size)

    @staticmethod
    def concatenate(batches: list[Transitions]) -> Transitions:
        """Join batches of equal T along the env axis (axis 1)."""
        first = batches[0]

        def cat(name: str) -> np.ndarray:
            return np.concatenate([getattr(b, name) for b in batches], axis=1)

        return Transitions(
            obs=cat("obs"),
            actions=cat("actions"),
            rewards=cat("rewards"),
            next_obs=cat("next_obs"),
            terminated=cat("terminated"),
            truncated=cat("truncated"),
            lengths=cat("lengths"),
            policy_info={k: np.concatenate([b.policy_info[k] for b in batches], axis=1) for k in first.policy_info},
            infos={k: np.concatenate([b.infos[k] for b in batches], axis=1) for k in first.infos},
        )


class Policy(Protocol):
    """Actor-side policy: picklable, cheap, numpy in and out, ``torch.no_grad`` inside."""

    def act(
        self,
        obs: np.ndarray,
        *,
        deterministic: bool = False,
        episode_start: np.ndarray | None = None,
        sample_index: np.ndarray | None = None,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Choose actions for a batch of envs.

        Args:
            obs: ``[B, obs_dim]`` raw observations (the policy applies its own normaliser).
            deterministic: evaluation mode: the mean action (ES: the unperturbed parameters).
            episode_start: ``[B]`` bool, True where this is the first decision of an episode (stateful policies
                such as NDP reset their per-env state there).
            sample_index: ``[B]`` int, index of this decision inside the iteration's sample budget, t * N + n
                (ES maps it to its antithetic perturbation).

        Returns:
            actions ``[B, act_dim]``, the raw (unclipped) sample or mean, and a dict of ``[B, ...]`` arrays stored
            in ``Transitions.policy_info``. The caller clips the actions to the env's Box before ``env.step`` and
            stores them unclipped (module docstring, "Action semantics").
        """
        ...

    def load_weights(self, weights: Any) -> None:
        """Install weights produced by ``Algorithm.policy_weights()`` (network and normaliser state)."""
        ...

    def seed(self, seed: int) -> None:
        """Seed the policy's own sampling noise. Every rollout actor calls it once with its own derived seed:
        copies of one pickled policy would otherwise draw identical noise. Stateful policies (NDP keeps per-env
        plan state) need one instance per set of env columns: use a separate instance for evaluation."""
        ...


class Algorithm(ABC):
    """A learning method. Subclasses set ``name`` and ``sample_kind`` and take a typed config.

    Args (of every subclass constructor):
        obs_space, action_space: gymnasium spaces of the env the algorithm learns on (for MP methods the MP env:
            the action space is the MP parameter space).
        config: the algorithm's config dataclass instance (see ``presets``).
        seed: seeds every random generator the algorithm owns.
    """

    name: ClassVar[str]
    sample_kind: ClassVar[SampleKind]

    @property
    @abstractmethod
    def samples_per_iteration(self) -> int:
        """Decisions to collect per iteration (the tables' "number samples")."""

    @abstractmethod
    def make_policy(self) -> Policy:
        """A fresh actor-side policy; call ``load_weights(policy_weights())`` before use."""

    @abstractmethod
    def policy_weights(self) -> Any:
        """Everything a rollout actor needs to act like the current policy (picklable, small)."""

    @abstractmethod
    def update(self, batch: Transitions) -> dict[str, float]:
        """One iteration's update from ``batch``; returns metrics named ``loss/...``, ``trust_region/...``,
        ``train/...`` (floats)."""

    @abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly: networks, optimisers, normalisers, RNG states, counters.

        Built only of tensors, numpy arrays and scalars, dicts, lists, tuples, numbers, strings and ``None``
        (RNG states as ``bit_generator.state`` dicts, not generator objects): checkpoints are read with
        ``torch.load(weights_only=True)``, which refuses every other class (``mp3rl.platform.checkpoints``)."""

    def checkpoint_state_dict(self) -> dict[str, Any]:
        """:meth:`state_dict` for serialising at once (a checkpoint, Ray's transfer of it): it may hold views of
        live arrays instead of copies, so it must be written before the next ``update``. Default:
        :meth:`state_dict`; SAC leaves out the copy of its replay buffer (0.2-0.3 GB when full)."""
        return self.state_dict()

    @abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Inverse of :meth:`state_dict`; the next ``update`` is then bit-identical."""
