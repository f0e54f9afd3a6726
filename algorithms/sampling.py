"""The one sampler: M environments and an actor-side policy; returns batches of the kind the algorithm asks for.

:class:`RolloutWorker` is plain Python (no Ray, no MLflow). The platform wraps it with ``ray.remote`` as its rollout
actor (:mod:`mp3rl.platform.rollout` adds plugin loading and the Ray node id); the single-process training loop
:func:`mp3rl.algorithms.loop.train` (tests, examples, comparisons) drives the very same class in-process. One
decision of env n is one env step (``STEPS``), one MP segment (``SEGMENTS``: the segment wrapper executes up to k env
steps) or one whole episode (``EPISODES``: reset, one MP parameter vector, the wrapper runs the full episode).

Actions (the rule stated in :mod:`mp3rl.algorithms.base`): the policy's raw sample is what the batch stores (its
log-probability refers to it); ``env.step`` receives ``clip(a, action_space.low, action_space.high)`` for a Box
action space, in sampling and in evaluation (the deterministic mean is clipped too).

Envs: ``task`` is an env id or a zero-argument factory. An id registered with :mod:`mp3rl.envs` is built with
``mp3rl.envs.make(task, **env_kwargs)`` (step-based or MP variant); any other id falls back to
``gymnasium.make(task, **env_kwargs)`` (e.g. ``"Pendulum-v1"``); a factory is called as is (``env_kwargs`` must then
be empty). All envs of a worker, training and evaluation, come from the same source.

Seeding: env i of worker j is seeded from ``SeedSequence([trial_seed, j, i, generation])`` where
``generation`` is the iteration at which the worker was (re)started (0 at trial start), so a restarted worker does
not replay the contexts of the trial's first episodes; later resets continue each env's own RNG. Evaluation episode
e uses ``[trial_seed, EVAL_STREAM, e]``: every evaluation sees the same contexts. The policy's sampling noise is
seeded from ``[trial_seed, POLICY_STREAM, j, generation]``, the evaluation policy's from
``[trial_seed, POLICY_STREAM, EVAL_STREAM, j]``.
"""

from __future__ import annotations

import copy
import math
import os
import resource
import sys
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from mp3rl.algorithms.base import SampleKind, Transitions

EVAL_STREAM = 7919  # separates evaluation seeds from training seeds
POLICY_STREAM = 104729  # separates the policies' sampling-noise seeds from the env seeds

EnvSource = str | Callable[[], gym.Env]


def decisions_per_env(samples_per_iteration: int, num_envs: int) -> int:
    """Decisions each of ``num_envs`` envs makes per iteration: at least ``samples_per_iteration`` in all (the
    batch is ``[decisions, num_envs]``)."""
    return max(1, math.ceil(samples_per_iteration / num_envs))


def derived_seed(*entropy: int) -> int:
    """A 32-bit seed from integers (numpy SeedSequence: independent streams for different tuples)."""
    return int(np.random.SeedSequence(list(entropy)).generate_state(1)[0])


_STATUS = "/proc/self/status"


def peak_rss_mb() -> float:
    """Peak resident set size of this process in MiB since it started or since the last :func:`reset_peak_rss`
    (Linux: ``VmHWM`` of /proc/self/status; elsewhere ``ru_maxrss``, which cannot be reset)."""
    try:
        with open(_STATUS) as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return maxrss / 2**20 if sys.platform == "darwin" else maxrss / 1024.0  # bytes on macOS, KiB elsewhere


def reset_peak_rss() -> bool:
    """Start :func:`peak_rss_mb` afresh at the current RSS (a process reused for another trial reports that
    trial's peak, not its predecessors'). Linux >= 4.0 (``/proc/self/clear_refs``); returns whether it could."""
    try:
        with open("/proc/self/clear_refs", "w") as clear_refs:
            clear_refs.write("5")
        return True
    except OSError:
        return False


def make_env(task: EnvSource, env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """One env from ``task`` (see the module docstring: mp3rl id, other gymnasium id, or factory).

    Raises:
        ValueError: a factory with ``env_kwargs``; MP kwargs (``mp``, ``replan_every``) for a non-mp3rl id.
        KeyError: an id neither mp3rl nor gymnasium knows.
    """
    kwargs = dict(env_kwargs or {})
    if callable(task):
        if kwargs:
            raise ValueError(f"env_kwargs {sorted(kwargs)} given with an env factory: put them into the factory")
        return task()
    if not isinstance(task, str):
        raise TypeError(f"task must be an env id (str) or a zero-argument env factory, got {type(task).__name__}")
    from mp3rl.envs import make, task_spec

    try:
        task_spec(task)
    except KeyError:
        if task not in gym.registry:
            raise KeyError(
                f"unknown env id {task!r}: neither an mp3rl task (mp3rl.envs.list_tasks()) nor a "
                f"registered gymnasium id"
            ) from None
        mp_keys = sorted(set(kwargs) & {"mp", "replan_every", "mp_config", "controller", "segment"})
        if mp_keys:
            raise ValueError(
                f"env_kwargs {mp_keys} build an MP variant, which only mp3rl tasks have; "
                f"{task!r} is a plain gymnasium id"
            ) from None
        return gym.make(task, **kwargs)
    return make(task, **kwargs)


class RolloutWorker:
    """M envs of one task driven by one policy.

    Args:
        task: env id or zero-argument env factory (module docstring).
        env_kwargs: kwargs of ``mp3rl.envs.make`` (the platform's ``algorithm_catalog.env_kwargs``), or of
            ``gymnasium.make``.
        sample_kind: what one decision is (``SampleKind`` or its value).
        num_envs: M.
        worker_index: j, this worker's position in the trial (its envs are columns j*M .. j*M+M-1 of the batch).
        seed: the trial seed.
        policy: an actor-side policy (``Algorithm.make_policy()``), picklable; the worker seeds it and keeps a deep
            copy for evaluation.
        num_threads: torch threads (the worker's CPU share); ``None`` leaves torch's setting alone (in-process use).
        generation: iteration at which this worker is (re)started (enters the env seeds).

    Attributes:
        lockstep: step MP envs together (:func:`mp3rl.envs.segment_batch.step_segments`, the default) or, when set
            False, each through its own ``env.step`` (the same results; for code that intercepts ``env.step``).
    """

    def __init__(
        self,
        task: EnvSource,
        env_kwargs: dict[str, Any] | None,
        sample_kind: str | SampleKind,
        num_envs: int,
        worker_index: int,
        seed: int,
        policy: Any,
        num_threads: int | None = 1,
        generation: int = 0,
    ):
        if num_threads is not None:
            import torch

            torch.set_num_threads(max(1, int(num_threads)))
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.task, self.env_kwargs = task, dict(env_kwargs or {})
        self.num_envs, self.worker_index, self.seed = int(num_envs), worker_index, seed
        self.envs = [self._make() for _ in range(self.num_envs)]  # first: the policy may still be on its way
        self.kind = SampleKind(self._resolve(sample_kind))
        # Copies of one pickled policy would draw identical noise: each worker seeds its own. Evaluation gets its
        # own instance because stateful policies (NDP's per-env plans) must not see two sets of env columns.
        self.policy = self._resolve(policy)
        self.policy.seed(derived_seed(seed, POLICY_STREAM, worker_index, generation))
        self.eval_policy = copy.deepcopy(self.policy)
        self.eval_policy.seed(derived_seed(seed, POLICY_STREAM, EVAL_STREAM, worker_index))
        self._eval_weights_version = None
        space = self.envs[0].action_space
        self._bounds = (
            (np.asarray(space.low, np.float64), np.asarray(space.high, np.float64))
            if isinstance(space, gym.spaces.Box)
            else None
        )
        self.eval_envs: list = []
        # MP envs (segment wrappers) are stepped together; the module is only loaded if some env already needs it
        # (a step-based worker does not import the primitives and their torch backend)
        wrapper_module = sys.modules.get("mp3rl.envs.segment_wrapper")
        self.lockstep = True
        self._step_segments = None
        if wrapper_module is not None and isinstance(self.envs[0], wrapper_module.SegmentWrapper):
            from mp3rl.envs.segment_batch import step_segments

            self._step_segments = step_segments
        self.obs = np.stack(
            [env.reset(seed=derived_seed(seed, worker_index, i, generation))[0] for i, env in enumerate(self.envs)]
        )
        self.episode_start = np.ones(self.num_envs, dtype=bool)
        self._fresh = np.ones(self.num_envs, dtype=bool)  # obs comes from the seeded first reset, not yet used
        self.episode_return = np.zeros(self.num_envs)
        self.episode_length = np.zeros(self.num_envs, dtype=np.int64)
        self._weights_version = None

    # ------------------------------------------------------------------------------------------------ helpers

    def _make(self) -> gym.Env:
        return make_env(self.task, self.env_kwargs)

    def _resolve(self, value: Any) -> Any:
        """``sample_kind`` or ``policy`` as given. The platform's Ray actor overrides this to wait here, after its
        envs are built, for a value its trial's learner is still computing."""
        return value

    def pid(self) -> int:
        return os.getpid()

    def peak_rss_mb(self) -> float:
        return peak_rss_mb()

    def env_action(self, actions: np.ndarray) -> np.ndarray:
        """What ``env.step`` receives: the policy's raw actions ``[B, act_dim]`` clipped to the Box bounds
        (unchanged for other action spaces)."""
        return actions if self._bounds is None else np.clip(actions, *self._bounds)

    def _step_all(self, envs: list[gym.Env], actions: np.ndarray) -> list[tuple]:
        """``env.step(action)`` of each env, in order. MP envs go through
        :func:`mp3rl.envs.segment_batch.step_segments`, which tracks their segments in lockstep where it can (the
        same results bit for bit, faster: one PD law and reward computation for all M envs per env step)."""
        if self.lockstep and self._step_segments is not None:
            return self._step_segments(envs, actions)
        return [env.step(action) for env, action in zip(envs, actions)]

    def state(self) -> dict[str, Any]:
        """Everything the next :meth:`sample` depends on, as plain data packed into a few buffers
        (:class:`mp3rl.envs.snapshot.Packer`): each env (MuJoCo state, RNGs, the segment wrapper's plan and trigger
        state, the task's episode state), the policy (its noise generator, per-env state such as NDP's plans, the
        installed weights), the current observations, episode-start flags, partial-episode returns and lengths.

        Evaluation needs nothing of it: :meth:`evaluate` reseeds its envs and its policy on every call, so a worker
        restored with :meth:`load_state` evaluates exactly as the one it replaces."""
        from mp3rl.envs.snapshot import Packer, capture

        packer = Packer()
        return packer.pack(
            {
                "envs": [capture(env, packer) for env in self.envs],
                "policy": capture(self.policy, packer),
                "obs": packer.add(self.obs),
                "episode_start": packer.add(self.episode_start),
                "fresh": packer.add(self._fresh),
                "episode_return": packer.add(self.episode_return),
                "episode_length": packer.add(self.episode_length),
                "weights_version": self._weights_version,
            }
        )

    def load_state(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state` of a worker built with the same arguments (same task, env count, index):
        the next :meth:`sample` is then bit-identical to that worker's."""
        from mp3rl.envs.snapshot import SnapshotError, is_packed, restore, unpack

        if is_packed(state):  # what :meth:`state` returns; a checkpoint written before packing holds the tree
            state = unpack(state)
        if len(state["envs"]) != self.num_envs:
            raise SnapshotError(f"the state holds {len(state['envs'])} envs, this worker has {self.num_envs}")
        for env, env_state in zip(self.envs, state["envs"]):
            restore(env, env_state)
        restore(self.policy, state["policy"])
        self.obs = np.array(state["obs"])
        self.episode_start = np.array(state["episode_start"])
        self._fresh = np.array(state["fresh"])
        self.episode_return = np.array(state["episode_return"])
        self.episode_length = np.array(state["episode_length"])
        self._weights_version = state["weights_version"]

    def _load(self, weights: Any, version: int) -> None:
        if version != self._weights_version:
            self.policy.load_weights(weights)
            self._weights_version = version

    def close(self) -> None:
        for env in self.envs + self.eval_envs:
            env.close()

    # ---------------------------------------------------------------------------------------------- sampling

    def sample(self, weights: Any, version: int, decisions_per_env: int, total_envs: int, with_state: bool = False):
        """Collect ``decisions_per_env`` decisions from each of the M envs.

        Args:
            weights: ``Algorithm.policy_weights()`` of the current iteration; version: its iteration number
                (weights are installed only when it changes).
            decisions_per_env: T of the returned batch.
            total_envs: N*M over the whole trial (for ``sample_index = t * total_envs + n``).

            with_state: also return :meth:`state` after the batch (what a replacement of this worker continues
                from).

        Returns:
            ``(Transitions [T, M, ...], stats)`` (``+ (state,)`` with ``with_state``) with stats ``{"env_steps", "episode_returns", "episode_lengths",
            "episode_successes"}`` over the episodes that ended in this batch (successes only where reported;
            ``infos["success"]`` is NaN for decisions whose env reports none).
        """
        self._load(weights, version)
        T, M = decisions_per_env, self.num_envs
        column = self.worker_index * M + np.arange(M)
        envs, episodes = self.envs, self.kind is SampleKind.EPISODES
        # [T, M, ...] buffers written in place (one decision per row); the policy's outputs are stacked at the end
        obs_rows = np.empty((T, *self.obs.shape), dtype=self.obs.dtype)
        next_obs_rows = np.empty_like(obs_rows)
        rewards = np.zeros((T, M), dtype=np.float64)
        terminated = np.zeros((T, M), dtype=bool)
        truncated = np.zeros((T, M), dtype=bool)
        lengths = np.ones((T, M), dtype=np.int64)
        success = np.full((T, M), np.nan)
        actions_rows: list = []
        policy_info: dict[str, list] = {}
        finished_returns: list[float] = []
        finished_lengths: list[int] = []
        finished_success: list[float] = []
        for t in range(T):
            if episodes:
                # one decision per episode: a fresh context each time (the env's own seeded RNG stream)
                self.obs = np.stack([self.obs[i] if self._fresh[i] else env.reset()[0] for i, env in enumerate(envs)])
                self._fresh[:] = False
                self.episode_start[:] = True
            obs_rows[t] = self.obs
            actions, info = self.policy.act(
                self.obs,
                deterministic=False,
                episode_start=self.episode_start.copy(),
                sample_index=t * total_envs + column,
            )
            env_actions = self.env_action(actions)  # the raw sample stays in the batch (its log-prob)
            next_obs, rew, term, trunc = next_obs_rows[t], rewards[t], terminated[t], truncated[t]
            for i, (o, r, te, tr, step_info) in enumerate(self._step_all(envs, env_actions)):
                next_obs[i], rew[i], term[i], trunc[i] = o, r, te, tr
                if step_info:
                    if "segment_length" in step_info:
                        lengths[t, i] = int(step_info["segment_length"])
                    if "success" in step_info:
                        success[t, i] = float(step_info["success"])
            actions_rows.append(actions)
            for key, value in info.items():
                policy_info.setdefault(key, []).append(np.asarray(value))
            self.episode_return += rew
            self.episode_length += lengths[t]
            done = np.ones(M, dtype=bool) if episodes else term | trunc
            self.episode_start = done
            obs = next_obs.copy()
            for i in np.flatnonzero(done):
                finished_returns.append(float(self.episode_return[i]))
                finished_lengths.append(int(self.episode_length[i]))
                if not np.isnan(success[t, i]):
                    finished_success.append(float(success[t, i]))
                self.episode_return[i] = 0.0
                self.episode_length[i] = 0
                if not episodes:
                    obs[i] = envs[i].reset()[0]
            self.obs = obs
        batch = Transitions(
            obs=obs_rows,
            actions=np.stack(actions_rows),
            rewards=rewards,
            next_obs=next_obs_rows,
            terminated=terminated,
            truncated=truncated,
            lengths=lengths,
            policy_info={k: np.stack(v) for k, v in policy_info.items()},
            infos={"success": success},
        )
        stats = {
            "env_steps": batch.env_steps,
            "episode_returns": finished_returns,
            "episode_lengths": finished_lengths,
            "episode_successes": finished_success,
        }
        return (batch, stats, self.state()) if with_state else (batch, stats)

    # -------------------------------------------------------------------------------------------- evaluation

    def evaluate(self, weights: Any, version: int, episode_ids: list[int], deterministic: bool = True):
        """Run the evaluation episodes ``episode_ids`` (all at once, one env each) with the current policy.

        Episode e is reset with ``derived_seed(seed, EVAL_STREAM, e)``; actions are clipped as in sampling.

        Returns:
            one dict per episode: ``{"episode": id, "return", "length" (env steps), "success" (None if the task
            reports none), "metrics": info["episode_metrics"] of the last step}``.
        """
        if version != self._eval_weights_version:
            self.eval_policy.load_weights(weights)
            self._eval_weights_version = version
        # every evaluation starts from the same noise stream, as from the same contexts: an evaluation is a function
        # of the weights alone, whichever worker process runs it
        self.eval_policy.seed(derived_seed(self.seed, POLICY_STREAM, EVAL_STREAM, self.worker_index))
        while len(self.eval_envs) < len(episode_ids):
            self.eval_envs.append(self._make())
        envs = self.eval_envs[: len(episode_ids)]
        obs = np.stack(
            [env.reset(seed=derived_seed(self.seed, EVAL_STREAM, e))[0] for env, e in zip(envs, episode_ids)]
        )
        n = len(envs)
        active = np.ones(n, dtype=bool)
        start = np.ones(n, dtype=bool)
        returns, lengths = np.zeros(n), np.zeros(n, dtype=np.int64)
        results: list[dict | None] = [None] * n
        while active.any():
            idx = np.flatnonzero(active)
            actions, _ = self.eval_policy.act(
                obs[idx], deterministic=deterministic, episode_start=start[idx], sample_index=np.asarray(idx)
            )
            actions = self.env_action(actions)
            for i, step_result in zip(idx, self._step_all([envs[i] for i in idx], actions)):
                o, r, term, trunc, info = step_result
                returns[i] += r
                lengths[i] += int(info.get("segment_length", 1))
                obs[i] = o
                start[i] = False
                if term or trunc or self.kind is SampleKind.EPISODES:
                    active[i] = False
                    success = info.get("success")
                    results[i] = {
                        "episode": episode_ids[i],
                        "return": float(returns[i]),
                        "length": int(lengths[i]),
                        "success": None if success is None else float(bool(success)),
                        "metrics": {k: float(v) for k, v in (info.get("episode_metrics") or {}).items()},
                    }
        return results
