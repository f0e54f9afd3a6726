"""The compute of one trial: N rollout actors + one learner actor and the iteration loop (no MLflow, no files).

:class:`TrialLoop`: per iteration it sends the current weights' object ref to every rollout actor, gathers their
batches (re-sampling the batch of an actor that died, on a fresh actor in the same placement-group bundle), hands
the batch refs to the learner, evaluates every ``evaluation.every`` iterations on the rollout actors, and returns
the records (metrics keyed by env steps) that the iteration completed. With ``evaluation.overlap`` the evaluation
of iteration i's policy is queued on the rollout actors behind sample i+1 (same weights) and runs while the learner
runs update i+1; iteration i's record is completed then. Its :meth:`~TrialLoop.state_dict` is the compute part of a
trial checkpoint (the learner's, every rollout actor's state, the counters).

Placement: inside Tune the trial's placement group holds bundles ``[driver?, learner, actor 0, ..., actor N-1]``
(the driver bundle is dropped when ``driver_cpus`` is 0); every actor is pinned to its bundle.

Process reuse (``resources.reuse_processes``, on by default): starting a trial's processes (Tune's trainable, the
learner, the rollout actors: each a fresh Python importing torch) costs seconds, far more than a short trial's
work. A finished trial hands its learner and rollout actors on (:meth:`TrialLoop.detach`, a
:class:`TrialProcesses`); the next trial in the same Tune trainable (same placement group) resets them in place
(``Learner.reset``, ``RolloutWorker.reset``: built exactly as fresh ones, same seeds) instead of starting new ones.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mp3rl.algorithms.loop import iteration_metrics
from mp3rl.algorithms.sampling import decisions_per_env
from mp3rl.analysis import run_schema as schema
from mp3rl.platform import algorithm_catalog, checkpoints
from mp3rl.platform.rollout import peak_rss_mb
from mp3rl.platform.sweep_spec import (
    Checkpointing,
    Evaluation,
    Failure,
    Resources,
    SweepSpec,
    TrialSpec,
)


@dataclass(frozen=True)
class TrialSettings:
    """The sweep's sections a trial runs by (the validated, frozen pydantic models of :mod:`.sweep_spec`).

    In Tune's config it travels as :meth:`to_config` (plain JSON values): Tune replaces every other kind of config
    value by a placeholder, and a trial that was still pending when the driver died got the bare placeholder
    (a tuple) back after ``Tuner.restore`` (Ray 2.60). :meth:`from_config` validates it back into the models.
    """

    evaluation: Evaluation
    resources: Resources
    failure: Failure
    checkpoint: Checkpointing

    @classmethod
    def of(cls, spec: SweepSpec) -> TrialSettings:
        """The settings of every trial of sweep ``spec``."""
        return cls(spec.evaluation, spec.resources, spec.failure, spec.checkpoint)

    def to_config(self) -> dict[str, dict[str, Any]]:
        """``{section: {field: value}}`` (JSON values), the inverse of :meth:`from_config`."""
        return {
            "evaluation": self.evaluation.model_dump(mode="json"),
            "resources": self.resources.model_dump(mode="json"),
            "failure": self.failure.model_dump(mode="json"),
            "checkpoint": self.checkpoint.model_dump(mode="json"),
        }

    @classmethod
    def from_config(cls, config: dict[str, dict[str, Any]]) -> TrialSettings:
        """The settings that :meth:`to_config` wrote, validated again (pydantic ``ValidationError`` if not)."""
        return cls(
            Evaluation.model_validate(config["evaluation"]),
            Resources.model_validate(config["resources"]),
            Failure.model_validate(config["failure"]),
            Checkpointing.model_validate(config["checkpoint"]),
        )


def bundles_for(resources: Resources) -> list[dict[str, float]]:
    """The trial's placement-group bundles: ``[{CPU: driver}, {CPU: learner}, {CPU: actor} x N]``."""
    return [{"CPU": float(resources.driver_cpus)}, {"CPU": float(resources.learner_cpus)}] + [
        {"CPU": float(resources.cpus_per_actor)} for _ in range(resources.rollout_actors)
    ]


@dataclass
class TrialProcesses:
    """A finished trial's learner and rollout actors (Ray actor handles), handed on to the next trial."""

    learner: Any
    actors: list[Any]

    def kill(self) -> None:
        """Kill every one of them (already dead or ``None``: skipped)."""
        import ray

        for actor in [a for a in [*self.actors, self.learner] if a is not None]:
            try:
                ray.kill(actor, no_restart=True)
            except Exception:
                pass


def _mean(values) -> float:
    return float(np.mean(values)) if len(values) else float("nan")


class TrialLoop:
    """The actors and the iteration loop of one trial.

    Args:
        trial: the trial to run.
        settings: the sweep's sections (evaluation, resources, failure) the trial runs by.
        placement_group: the trial's Ray placement group (Tune), or ``None`` to schedule by resources only.
        processes: a previous trial's learner and rollout actors (same placement group) to reset and use instead
            of starting new ones; they are killed and new ones started if their number does not fit or one of
            them is dead.
    """

    def __init__(
        self,
        trial: TrialSpec,
        settings: TrialSettings,
        placement_group: Any = None,
        processes: TrialProcesses | None = None,
    ):
        import ray

        self.ray = ray
        self.trial, self.settings = trial, settings
        self.res, self.eval_cfg = settings.resources, settings.evaluation
        self.max_restarts = settings.failure.max_actor_restarts
        self.pg = placement_group
        # Tune drops an empty head bundle, which shifts the remaining bundles down by one
        self._bundle_offset = 1 if self.res.driver_cpus > 0 else 0

        self.resolved = algorithm_catalog.resolve(trial.algorithm, trial.task, trial.overrides)
        self.config, self.env_kwargs = self.resolved.config, self.resolved.env_kwargs
        self.config_dict = algorithm_catalog.config_to_dict(self.config)

        self.num_actors, self.envs_per_actor = self.res.rollout_actors, self.res.envs_per_actor
        self.total_envs = self.num_actors * self.envs_per_actor
        self.iteration = 0
        self.env_steps = 0
        self.actor_restarts = 0
        self.learner: Any = None
        self.actors: list[Any] = []
        # per rollout actor, its state (RolloutWorker.state) after its last gathered batch: what a replacement
        # continues from, and what a checkpoint holds of the actors; None before an actor's first batch (a fresh
        # actor built with generation 0 is then the same)
        self.actor_states: list[dict[str, Any] | None] = [None] * self.num_actors
        # False once the trial continued from a checkpoint without actor states (written before they were kept):
        # its actors then restarted with fresh env seeds, and the history is not the uninterrupted one
        self.exact = True
        if processes is not None and len(processes.actors) != self.num_actors:
            processes.kill()
            processes = None
        try:
            info = self._start_processes(processes)
        except Exception:
            self.close()
            raise
        self.sample_kind, self.samples_per_iteration = info["sample_kind"], info["samples_per_iteration"]
        self.learner_node = info["node_id"]
        # T decisions per env: the batch is [T, N*M], at least samples_per_iteration decisions
        self.decisions_per_env = decisions_per_env(self.samples_per_iteration, self.total_envs)
        self.weights_ref = self.learner.policy_weights.remote()
        # the record (env steps, metrics) of the last iteration while its evaluation is still to run (overlap)
        self.held: tuple[int, dict[str, float]] | None = None
        # records completed by an iteration that then failed (its update raised), for TrialSession.fail to write
        self.unreported: list[tuple[int, dict[str, float]]] = []

    # ------------------------------------------------------------------------------------------------ actors

    def _start_processes(self, processes: TrialProcesses | None) -> dict[str, Any]:
        """Start the learner and the rollout actors, or reset ``processes`` for this trial (a dead reused learner:
        all of them are killed and fresh ones started). Returns the learner's :meth:`Learner.describe`."""
        from ray.exceptions import RayActorError

        from mp3rl.platform.learner import Learner
        from mp3rl.platform.rollout import FromLearner

        learner_cpus = float(self.res.learner_cpus)
        learner_args = (self.resolved, self.trial.seed, max(1, int(learner_cpus)))
        self.reused = processes is not None
        if processes is not None:
            self.learner = processes.learner
            learner_ready = self.learner.reset.remote(*learner_args)  # runs before describe / make_policy
        else:
            self.learner = (
                self.ray.remote(Learner)
                .options(num_cpus=learner_cpus, max_restarts=0, **self._placement(0))
                .remote(*learner_args)
            )
        info_ref, policy_ref = self.learner.describe.remote(), self.learner.make_policy.remote()
        # the rollout actors start (or reset) together with the learner (each process starting and importing takes
        # seconds): they build their envs, then wait for the learner's sample kind and policy (FromLearner)
        self.sample_kind: Any = FromLearner(info_ref, "sample_kind")
        self.policy: Any = FromLearner(policy_ref)
        if processes is None:
            self.actors = [self._start_actor(j, generation=0) for j in range(self.num_actors)]
            info = self.ray.get(info_ref)
            self.policy = self.ray.get(policy_ref)  # a replacement actor gets the value itself
            return info
        self.actors = list(processes.actors)
        resets = [actor.reset.remote(*self._actor_args(j, 0)) for j, actor in enumerate(self.actors)]
        try:
            self.ray.get(learner_ready)
        except RayActorError:
            self.close()
            return self._start_processes(None)
        info = self.ray.get(info_ref)
        self.policy = self.ray.get(policy_ref)
        self._finish_resets(resets)
        return info

    def _placement(self, slot: int) -> dict[str, Any]:
        """Ray options pinning slot 0 (learner) / 1+j (rollout actor j) to its bundle."""
        if self.pg is None:
            return {}
        from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy

        return {
            "scheduling_strategy": PlacementGroupSchedulingStrategy(
                placement_group=self.pg, placement_group_bundle_index=self._bundle_offset + slot
            )
        }

    def _actor_args(self, j: int, generation: int) -> tuple:
        """Constructor (and ``reset``) arguments of rollout actor j."""
        cpus = float(self.res.cpus_per_actor)
        return (
            self.trial.task,
            self.env_kwargs,
            self.sample_kind,
            self.envs_per_actor,
            j,
            self.trial.seed,
            self.policy,
            max(1, int(cpus)),
            generation,
        )

    def _start_actor(self, j: int, generation: int):
        from mp3rl.platform.rollout import RolloutWorker

        cpus = float(self.res.cpus_per_actor)
        return (
            self.ray.remote(RolloutWorker)
            .options(num_cpus=cpus, max_restarts=0, **self._placement(1 + j))
            .remote(*self._actor_args(j, generation))
        )

    def _finish_resets(self, resets: list[Any]) -> None:
        """Wait for the reused rollout actors' resets; one that died in between is replaced by a fresh actor (not
        counted as a restart of this trial: it never served it)."""
        from ray.exceptions import RayActorError

        for j, ref in enumerate(resets):
            try:
                self.ray.get(ref)
            except RayActorError:
                self.ray.kill(self.actors[j], no_restart=True)
                self.actors[j] = self._start_actor(j, generation=0)

    def detach(self) -> TrialProcesses:
        """Hand the learner and the rollout actors on (for the next trial); this loop no longer owns them."""
        processes = TrialProcesses(self.learner, list(self.actors))
        self.learner, self.actors = None, []
        return processes

    def _replace_actor(self, j: int, err: Exception) -> None:
        """Start rollout actor j afresh (same bundle) after it died, continuing from its state after its last
        gathered batch, so that it samples exactly what the dead actor would have; too many restarts fail the
        trial."""
        self.actor_restarts += 1
        if self.actor_restarts > self.max_restarts:
            raise RuntimeError(
                f"rollout actor {j} died and the restart limit failure.max_actor_restarts="
                f"{self.max_restarts} is used up: {err}"
            ) from err
        self.ray.kill(self.actors[j], no_restart=True)
        self._restart_actor(j)

    def _restart_actor(self, j: int) -> None:
        """A new rollout actor j that continues from :attr:`actor_states` ``[j]`` (actor calls from this driver run
        in order: the state is loaded before any call made after this one). Without a kept state (a trial
        continued from a checkpoint that holds none) it starts with fresh env seeds instead."""
        state = self.actor_states[j]
        if state is None and not self.exact:
            self.actors[j] = self._start_actor(j, generation=self.iteration + 1000 * self.actor_restarts)
            return
        self.actors[j] = self._start_actor(j, generation=0)
        if state is not None:
            self.actors[j].load_state.remote(state)

    def _dispatch(self, call) -> list[tuple[Any, Any]]:
        """Start ``call(actor, j) -> refs`` on every rollout actor; returns ``[(actor, refs)]`` for :meth:`_gather`."""
        return [(actor, call(actor, j)) for j, actor in enumerate(self.actors)]

    def _gather(self, started: list[tuple[Any, Any]], call) -> list[Any]:
        """Wait for the calls :meth:`_dispatch` started; the call of an actor that died is run again on a fresh
        actor (one that another call already replaced is not replaced twice). Returns the refs, one per actor."""
        from ray.exceptions import RayActorError

        results = []
        for j, (actor, refs) in enumerate(started):
            while True:
                try:
                    # a sample call returns [batch, stats, state]: waiting on the last is enough to see it die
                    self.ray.get(refs[-1] if isinstance(refs, list) else refs)
                    results.append(refs)
                    break
                except RayActorError as err:
                    if actor is self.actors[j]:
                        self._replace_actor(j, err)
                    actor = self.actors[j]
                    refs = call(actor, j)
        return results

    def _on_all_actors(self, call) -> list[Any]:
        """``call(actor, j) -> refs`` on every actor; returns the results, re-running the call of dead actors."""
        return self._gather(self._dispatch(call), call)

    # -------------------------------------------------------------------------------------------- iteration

    @property
    def done(self) -> bool:
        return self.env_steps >= self.trial.budget_env_steps

    def step(self) -> list[tuple[int, dict[str, float]]]:
        """One iteration: sample, update, (evaluate).

        Returns the records ``(env_steps, metrics)`` this iteration completed, in step order: the previous
        iteration's when its evaluation ran overlapped with this update, then this iteration's unless its own
        evaluation is now held for the next iteration (:attr:`held`). The last iteration is always evaluated at
        once, so nothing is held when :attr:`done`.
        """
        t0 = time.perf_counter()
        restarts_before = self.actor_restarts
        held, self.held = self.held, None
        batch_refs, stats, evaluation = self._sample(evaluate_held=held is not None)
        t1 = time.perf_counter()
        update_ref = self.learner.update.remote(*batch_refs)
        records: list[tuple[int, dict[str, float]]] = []
        if held is not None:
            held[1].update(self._finish_evaluation(evaluation))  # while the learner updates
            records.append(held)
        try:
            alg_metrics = self.ray.get(update_ref)
        except BaseException:
            self.unreported = records  # complete although this iteration failed: TrialSession.fail writes them
            raise
        t2 = time.perf_counter()
        if held is not None:
            held[1].update(self.memory())
        sampled = sum(s["env_steps"] for s in stats)
        self._check_finite(alg_metrics, sampled)
        self.iteration += 1
        self.env_steps += sampled
        self.weights_ref = self.learner.policy_weights.remote()

        metrics = self._record(alg_metrics, stats, restarts_before)
        metrics[schema.SAMPLE_TIME_METRIC] = t1 - t0
        metrics[schema.UPDATE_TIME_METRIC] = t2 - t1
        metrics[schema.ITERATION_TIME_METRIC] = time.perf_counter() - t0
        metrics[schema.ENV_STEPS_PER_S_METRIC] = sampled / max(t1 - t0, 1e-9)
        if self.held is None:
            records.append((self.env_steps, metrics))
        return records

    def _sample(self, evaluate_held: bool) -> tuple[list[Any], list[dict[str, Any]], Any]:
        """Every rollout actor samples its share of the batch with the current weights (an actor that dies is
        replaced and samples again); with ``evaluate_held`` the held iteration's evaluation is queued on the actors
        behind the samples. Returns the batch refs (actor order), the actors' sample stats and the evaluation
        started (``None`` without one); the actors' states after the batch are kept in :attr:`actor_states`."""

        def sample(actor, j):
            return list(
                actor.sample.options(num_returns=3).remote(
                    self.weights_ref, self.iteration, self.decisions_per_env, self.total_envs, True
                )
            )

        started = self._dispatch(sample)
        evaluation = self._start_evaluation() if evaluate_held else None  # queued behind the samples
        out = self._gather(started, sample)
        stats = self.ray.get([r[1] for r in out])
        # held by the driver (not as refs): a replacement on another node must still find them
        self.actor_states = self.ray.get([r[2] for r in out])
        return [r[0] for r in out], stats, evaluation

    def _check_finite(self, alg_metrics: dict[str, float], sampled: int) -> None:
        bad = sorted(k for k, v in alg_metrics.items() if not math.isfinite(v))
        if bad:
            raise FloatingPointError(
                f"non-finite update metrics {bad} at iteration {self.iteration + 1} "
                f"(env step {self.env_steps + sampled})"
            )

    def _record(
        self, alg_metrics: dict[str, float], stats: list[dict[str, Any]], restarts_before: int
    ) -> dict[str, float]:
        """The metrics of the iteration just counted: the learning metrics (the single-process loop's, one
        definition), the fault counters, and the evaluation when it is due and not held for the next iteration
        (with ``evaluation.overlap`` it runs behind the next sample and :meth:`step` completes the record then)."""
        metrics = iteration_metrics(alg_metrics, stats, self.env_steps, self.iteration)
        metrics[schema.ACTOR_RESTARTS_METRIC] = float(self.actor_restarts)
        metrics[schema.RESAMPLED_BATCHES_METRIC] = float(self.actor_restarts - restarts_before)
        metrics[schema.EVAL_TIME_METRIC] = 0.0
        due = self.iteration % self.eval_cfg.every == 0 or self.done
        if due and not self.done and self.eval_cfg.overlap:
            self.held = (self.env_steps, metrics)
        elif due:
            metrics.update(self.evaluate())
            metrics.update(self.memory())
        return metrics

    def flush(self) -> list[tuple[int, dict[str, float]]]:
        """Evaluate the held iteration now (no overlap) and return its record; ``[]`` if none is held."""
        if self.held is None:
            return []
        held, self.held = self.held, None
        held[1].update(self.evaluate())
        held[1].update(self.memory())
        return [held]

    def _start_evaluation(self):
        """Start evaluating the current weights (``evaluation.episodes`` episodes spread over the rollout actors);
        returns what :meth:`_finish_evaluation` needs."""
        n_eps = self.eval_cfg.episodes
        ids = [[e for e in range(n_eps) if e % self.num_actors == j] for j in range(self.num_actors)]
        weights_ref, version = self.weights_ref, self.iteration

        def call(actor, j):
            if not ids[j]:
                return self.ray.put(([], 0.0))
            return actor.timed_evaluate.remote(weights_ref, version, ids[j], self.eval_cfg.deterministic)

        return self._dispatch(call), call

    def _finish_evaluation(self, evaluation) -> dict[str, float]:
        """The evaluation metrics of the run :meth:`_start_evaluation` started (waits for it)."""
        started, call = evaluation
        chunks = self.ray.get(self._gather(started, call))
        episodes = [e for chunk, _ in chunks for e in chunk]
        metrics = {
            schema.EVAL_RETURN: _mean([e["return"] for e in episodes]),
            schema.EVAL_EPISODE_LENGTH: _mean([e["length"] for e in episodes]),
            schema.EVAL_TIME_METRIC: max(seconds for _, seconds in chunks),
        }
        successes = [e["success"] for e in episodes if e["success"] is not None]
        if successes:
            metrics[schema.EVAL_SUCCESS_RATE] = _mean(successes)
        names = sorted({k for e in episodes for k in e["metrics"]})
        for name in names:
            metrics[f"{schema.EVAL_PREFIX}{name}"] = _mean(
                [e["metrics"][name] for e in episodes if name in e["metrics"]]
            )
        return metrics

    def evaluate(self) -> dict[str, float]:
        """``evaluation.episodes`` episodes of the current policy, spread over the rollout actors (waits for them).
        ``time/eval_s`` is the longest actor's evaluation time."""
        return self._finish_evaluation(self._start_evaluation())

    def memory(self) -> dict[str, float]:
        """Peak RSS (MiB) of the trial driver, the learner and each rollout actor (an actor that died since its
        last batch is replaced first, as for any other call: it continues from its state)."""
        learner = self.learner.peak_rss_mb.remote()
        rollout = self.ray.get(self._on_all_actors(lambda actor, j: actor.peak_rss_mb.remote()))
        metrics = {
            f"{schema.PEAK_RSS_PREFIX}driver": peak_rss_mb(),
            f"{schema.PEAK_RSS_PREFIX}learner": self.ray.get(learner),
        }
        metrics.update({f"{schema.PEAK_RSS_PREFIX}rollout{j}": v for j, v in enumerate(rollout)})
        return metrics

    def layout(self) -> dict[str, Any]:
        """Where the trial's processes run: node ids and pids of the learner and the rollout actors (an actor that
        died meanwhile is replaced first, as for any other call)."""
        nodes = self.ray.get(self._on_all_actors(lambda actor, j: actor.node_id.remote()))
        pids = self.ray.get(self._on_all_actors(lambda actor, j: actor.pid.remote()))
        return {
            "learner_node": self.learner_node,
            "rollout_nodes": nodes,
            "rollout_pids": pids,
            "driver_node": self.ray.get_runtime_context().get_node_id(),
            "driver_pid": os.getpid(),
        }

    # ------------------------------------------------------------------------------------------------- state

    def state_dict(self, directory: str | Path | None = None) -> dict[str, Any]:
        """The loop's state (the learner's, every rollout actor's, the counters). With ``directory`` (the checkpoint
        folder being written) and the learner on this node, the learner writes its own state there and the dict
        refers to that file (:func:`~.checkpoints.file_reference`)."""
        if directory is not None and self.learner_node == self.ray.get_runtime_context().get_node_id():
            path = Path(directory) / checkpoints.LEARNER_STATE_FILE
            learner_rng = self.ray.get(self.learner.write_checkpoint_state.remote(str(path)))
            algorithm: Any = checkpoints.file_reference(checkpoints.LEARNER_STATE_FILE)
        else:
            algorithm, learner_rng = self.ray.get(self.learner.checkpoint_state.remote())
        return {
            "algorithm": algorithm,
            "learner_rng": learner_rng,
            "iteration": self.iteration,
            "env_steps": self.env_steps,
            "actor_restarts": self.actor_restarts,
            "held": self.held,  # its evaluation runs after the restore, with the same (restored) weights
            "actors": self.actor_states,
            "exact": self.exact,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Continue from ``state``: learner restored, each rollout actor loads its state (the trial goes on as if
        never interrupted). A checkpoint written before actor states were kept has none: the actors then restart
        with fresh env seeds and :attr:`exact` turns False."""
        from ray.exceptions import RayActorError

        self.ray.get(self.learner.load_state_dict.remote(state["algorithm"]))
        if "learner_rng" in state:
            self.ray.get(self.learner.load_process_rng_state.remote(state["learner_rng"]))
        self.iteration, self.env_steps = int(state["iteration"]), int(state["env_steps"])
        self.actor_restarts = int(state["actor_restarts"])
        held = state.get("held")  # absent in checkpoints written before evaluation overlapped
        self.held = None if held is None else (int(held[0]), dict(held[1]))
        self.weights_ref = self.learner.policy_weights.remote()
        actor_states = state.get("actors")
        self.exact = bool(state.get("exact", True)) and actor_states is not None
        if actor_states is None:
            actor_states = [None] * self.num_actors
            for j, actor in enumerate(self.actors):
                self.ray.kill(actor, no_restart=True)
                self.actors[j] = self._start_actor(j, generation=self.iteration)
            self.actor_states = actor_states
            return
        if len(actor_states) != self.num_actors:
            raise checkpoints.CheckpointError(
                f"the checkpoint holds {len(actor_states)} rollout actors' states, the trial has "
                f"resources.rollout_actors={self.num_actors}"
            )
        self.actor_states = list(actor_states)
        loads = [
            actor.load_state.remote(s) if s is not None else actor.reset.remote(*self._actor_args(j, 0))
            for j, (actor, s) in enumerate(zip(self.actors, self.actor_states))
        ]
        for j, ref in enumerate(loads):
            try:
                self.ray.get(ref)
            except RayActorError:  # died meanwhile: a new one continues from the same state
                self.ray.kill(self.actors[j], no_restart=True)
                self._restart_actor(j)

    def close(self) -> None:
        """Kill the learner and the rollout actors (nothing after :meth:`detach`)."""
        self.detach().kill()
