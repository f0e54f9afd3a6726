"""The platform's rollout actor: :class:`mp3rl.algorithms.sampling.RolloutWorker` plus what only Ray processes need.

The sampling and evaluation code (action clipping, seeding scheme, batch layout) lives in the Ray-free
:mod:`mp3rl.algorithms.sampling`, so the single-process training loop (:mod:`mp3rl.algorithms.loop`) and the
tests run exactly the code a trial runs. This subclass adds the two platform concerns: it imports the algorithm
plugins before building envs (``MP3RL_ALGORITHM_PLUGINS`` modules may register test envs, and a Ray actor is a
fresh process), reports the Ray node it runs on, and can be reset to serve the next trial in the same process
(``resources.reuse_processes``). :mod:`mp3rl.platform.trial_loop` wraps it with ``ray.remote``.
"""

from __future__ import annotations

from typing import Any

from mp3rl.algorithms import sampling
from mp3rl.algorithms.sampling import EVAL_STREAM, POLICY_STREAM, derived_seed, peak_rss_mb, reset_peak_rss
from mp3rl.platform import algorithm_catalog

__all__ = [
    "EVAL_STREAM",
    "POLICY_STREAM",
    "FromLearner",
    "RolloutWorker",
    "derived_seed",
    "peak_rss_mb",
    "reset_peak_rss",
]


class FromLearner:
    """A value the trial's learner actor is still computing (``ref``: its Ray ObjectRef; ``key``: the entry of the
    dict it returns, or None for the whole value). Handed to a rollout actor's constructor in place of
    ``sample_kind`` or ``policy`` so the actor's process starts, imports and builds its envs while the learner builds
    the algorithm; Ray would otherwise wait for a top-level ref argument before starting the actor at all. The ref
    sits in a list because Ray resolves only top-level arguments."""

    def __init__(self, ref: Any, key: str | None = None):
        self.refs, self.key = [ref], key

    def get(self) -> Any:
        import ray

        value = ray.get(self.refs[0])
        return value if self.key is None else value[self.key]


class RolloutWorker(sampling.RolloutWorker):
    """The rollout actor class (arguments as :class:`mp3rl.algorithms.sampling.RolloutWorker`; ``sample_kind`` and
    ``policy`` may be :class:`FromLearner`)."""

    def __init__(
        self,
        task: Any,
        env_kwargs: dict[str, Any],
        sample_kind: str,
        num_envs: int,
        worker_index: int,
        seed: int,
        policy: Any,
        num_threads: int = 1,
        generation: int = 0,
    ):
        algorithm_catalog.load_plugins()  # they may register test envs
        super().__init__(task, env_kwargs, sample_kind, num_envs, worker_index, seed, policy, num_threads, generation)

    def reset(self, *args: Any) -> None:
        """Serve another trial in this process (arguments as the constructor's): the envs are closed, the peak-RSS
        count restarts, and the worker is built exactly as a fresh one (same seeds, same envs)."""
        self.close()
        reset_peak_rss()
        self.__init__(*args)

    def _resolve(self, value: Any) -> Any:
        return value.get() if isinstance(value, FromLearner) else value

    def node_id(self) -> str:
        """The Ray node this actor runs on."""
        import ray

        return ray.get_runtime_context().get_node_id()

    def timed_evaluate(self, weights: Any, version: int, episode_ids: list[int], deterministic: bool = True):
        """:meth:`evaluate`, with the seconds it took in this actor: ``(episodes, seconds)``. The trial overlaps
        evaluation with the learner's update, so only the actor can tell how long the evaluation itself ran."""
        import time

        start = time.perf_counter()
        episodes = self.evaluate(weights, version, episode_ids, deterministic)
        return episodes, time.perf_counter() - start
