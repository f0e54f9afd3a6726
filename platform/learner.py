"""Learner: holds the trial's :class:`~mp3rl.algorithms.base.Algorithm` and runs its updates.

A Ray actor in the trial (``ray.remote(Learner)``). Rollout batches arrive as object refs and are resolved by Ray
straight into this process; the new policy weights leave through the object store (``policy_weights`` is called
as a remote task, the rollout actors receive its ref), so neither passes through the trial driver. With process
reuse (``resources.reuse_processes``) the same actor serves the trial's successor after :meth:`Learner.reset`.
"""

from __future__ import annotations

from typing import Any

from mp3rl.algorithms.base import Transitions
from mp3rl.platform import algorithm_catalog, checkpoints
from mp3rl.platform.algorithm_catalog import ResolvedAlgorithm
from mp3rl.platform.rollout import peak_rss_mb, reset_peak_rss


class Learner:
    """Builds the resolved algorithm for its task (spaces from one env built here) and updates it.

    Args:
        resolved: the algorithm, its config and env kwargs for the task; seed: the trial seed; num_threads: torch
        threads (the learner's CPU share).
    """

    def __init__(self, resolved: ResolvedAlgorithm, seed: int, num_threads: int = 1):
        import torch

        torch.set_num_threads(max(1, int(num_threads)))
        algorithm_catalog.load_plugins()  # a fresh process: plugin modules may register the task's env
        self.algorithm = resolved.build(seed)

    def reset(self, resolved: ResolvedAlgorithm, seed: int, num_threads: int = 1) -> None:
        """Serve another trial in this process: drop the algorithm, restart the peak-RSS count, build the new one
        exactly as the constructor does (a fresh process and a reset one give the same algorithm)."""
        self.algorithm = None
        reset_peak_rss()
        self.__init__(resolved, seed, num_threads)

    def describe(self) -> dict[str, Any]:
        """``sample_kind`` (value), ``samples_per_iteration``, node id, pid."""
        import os

        import ray

        return {
            "sample_kind": self.algorithm.sample_kind.value,
            "samples_per_iteration": int(self.algorithm.samples_per_iteration),
            "node_id": ray.get_runtime_context().get_node_id(),
            "pid": os.getpid(),
        }

    def make_policy(self) -> Any:
        return self.algorithm.make_policy()

    def policy_weights(self) -> Any:
        return self.algorithm.policy_weights()

    def update(self, *batches: Transitions) -> dict[str, float]:
        """One update from the rollout actors' batches, joined along the env axis in actor order."""
        batch = batches[0] if len(batches) == 1 else Transitions.concatenate(list(batches))
        return {k: float(v) for k, v in self.algorithm.update(batch).items()}

    def state_dict(self) -> dict[str, Any]:
        return self.algorithm.state_dict()

    def checkpoint_state(self) -> tuple[dict[str, Any], dict[str, Any]]:
        """``(state_dict(), process_rng_state())`` in one call: what a trial checkpoint holds of the learner (Ray
        serialises it on return, so it need not be a copy)."""
        return self.algorithm.checkpoint_state_dict(), self.process_rng_state()

    def write_checkpoint_state(self, path: str) -> dict[str, Any]:
        """Write :meth:`state_dict` to ``path`` (a checkpoint's :data:`~mp3rl.platform.checkpoints.LEARNER_STATE_FILE`
        on this node's disk) and return :meth:`process_rng_state`: the checkpoint of a learner on the driver's node,
        whose state (a full replay buffer: 0.2-0.3 GB) then never crosses Ray's object store."""
        checkpoints.write_file(path, self.algorithm.checkpoint_state_dict())
        return self.process_rng_state()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.algorithm.load_state_dict(state)

    def process_rng_state(self) -> dict[str, Any]:
        """The process-wide generators (torch's, numpy's legacy global, Python's ``random``) as plain data. The
        algorithms draw from generators of their own (in :meth:`state_dict`); these are kept too so that code
        drawing from a global one (a plugin algorithm, a library) also continues exactly after a restore."""
        import random

        import numpy as np
        import torch

        kind, keys, pos, has_gauss, cached = np.random.get_state()
        return {
            "torch": torch.get_rng_state(),
            "numpy": {"keys": keys, "pos": int(pos), "has_gauss": int(has_gauss), "cached_gaussian": float(cached)},
            "python": {"internal": list(random.getstate()[1]), "gauss_next": random.getstate()[2]},
        }

    def load_process_rng_state(self, state: dict[str, Any]) -> None:
        """Set the generators :meth:`process_rng_state` returned."""
        import random

        import numpy as np
        import torch

        torch.set_rng_state(state["torch"])
        n = state["numpy"]
        np.random.set_state(("MT19937", n["keys"], n["pos"], n["has_gauss"], n["cached_gaussian"]))
        random.setstate((3, tuple(state["python"]["internal"]), state["python"]["gauss_next"]))

    def peak_rss_mb(self) -> float:
        return peak_rss_mb()
