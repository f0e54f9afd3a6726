"""One trial: N rollout actors + one learner actor, the iteration loop, checkpoints and its MLflow run.

:class:`TrialLoop` is the compute (no MLflow, no files): per iteration it sends the current weights' object ref to
every rollout actor, gathers their batches (re-sampling the batch of an actor that died, on a fresh actor in the
same placement-group bundle), hands the batch refs to the learner, evaluates every ``evaluation.every`` iterations
on the rollout actors, and returns the records (metrics keyed by env steps) that the iteration completed. With
``evaluation.overlap`` the evaluation of iteration i's policy is queued on the rollout actors behind sample i+1
(same weights) and runs while the learner runs update i+1; iteration i's record is completed then.

:class:`TrialSession` adds the MLflow run (:mod:`mp3rl.platform.tracking`) and the checkpoint format, and is what
both the Tune trainable (:mod:`mp3rl.platform.tune_sweep`) and ``mp3rl train`` drive.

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
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mp3rl.algorithms.loop import iteration_metrics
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
    replan_trigger,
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
        self.decisions_per_env = max(1, math.ceil(self.samples_per_iteration / self.total_envs))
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

        def sample(actor, j):
            return list(
                actor.sample.options(num_returns=3).remote(
                    self.weights_ref, self.iteration, self.decisions_per_env, self.total_envs, True
                )
            )

        started = self._dispatch(sample)
        held, self.held = self.held, None
        evaluation = self._start_evaluation() if held is not None else None  # queued behind the samples
        out = self._gather(started, sample)
        batch_refs = [r[0] for r in out]
        stats = self.ray.get([r[1] for r in out])
        # held by the driver (not as refs): a replacement on another node must still find them
        self.actor_states = self.ray.get([r[2] for r in out])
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
        bad = sorted(k for k, v in alg_metrics.items() if not math.isfinite(v))
        sampled = sum(s["env_steps"] for s in stats)
        if bad:
            raise FloatingPointError(
                f"non-finite update metrics {bad} at iteration {self.iteration + 1} "
                f"(env step {self.env_steps + sampled})"
            )
        self.iteration += 1
        self.env_steps += sampled
        self.weights_ref = self.learner.policy_weights.remote()

        # the learning metrics are the single-process loop's (one definition); the rest measures this trial's run
        metrics = iteration_metrics(alg_metrics, stats, self.env_steps, self.iteration)
        metrics[schema.ACTOR_RESTARTS_METRIC] = float(self.actor_restarts)
        metrics[schema.RESAMPLED_BATCHES_METRIC] = float(self.actor_restarts - restarts_before)
        metrics[schema.EVAL_TIME_METRIC] = 0.0
        due = self.iteration % self.eval_cfg.every == 0 or self.done
        if due and not self.done and self.eval_cfg.overlap:
            self.held = (self.env_steps, metrics)  # evaluated behind the next sample, completed by the next step
        elif due:
            metrics.update(self.evaluate())
            metrics.update(self.memory())
        metrics[schema.SAMPLE_TIME_METRIC] = t1 - t0
        metrics[schema.UPDATE_TIME_METRIC] = t2 - t1
        metrics[schema.ITERATION_TIME_METRIC] = time.perf_counter() - t0
        metrics[schema.ENV_STEPS_PER_S_METRIC] = sampled / max(t1 - t0, 1e-9)
        if self.held is None:
            records.append((self.env_steps, metrics))
        return records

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
        """Where the trial's processes run: node ids and pids of the learner and the rollout actors."""
        nodes = self.ray.get([a.node_id.remote() for a in self.actors])
        pids = self.ray.get([a.pid.remote() for a in self.actors])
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


class TrialSession:
    """A :class:`TrialLoop` with its MLflow run and checkpoints (what Tune's trainable and ``mp3rl train`` use).

    Every iteration's metrics go to MLflow when the iteration ends (a live dashboard); after a restore, steps the
    failed attempt logged beyond the checkpoint are not logged again (see :mod:`mp3rl.platform.tracking`, tag
    ``mp3rl.superseded_steps``).

    Args:
        sweep: sweep name; trial: the trial; settings: the sweep's sections; tracking_uri: resolved URI;
        placement_group: the trial's placement group or ``None``; processes: a previous trial's learner and
        rollout actors to reuse (see :class:`TrialLoop`).
    """

    def __init__(
        self,
        sweep: str,
        trial: TrialSpec,
        settings: TrialSettings,
        tracking_uri: str,
        placement_group: Any = None,
        processes: TrialProcesses | None = None,
        provenance: dict[str, Any] | None = None,
    ):
        from mp3rl.platform.tracking import RunTracker

        self.sweep, self.trial, self.settings = sweep, trial, settings
        self.tracker = RunTracker(tracking_uri, sweep, trial, {}, {})
        self.already_finished = False
        self.unused_processes: TrialProcesses | None = None  # handed on untouched when nothing is trained
        self.pending: list[tuple[int, dict[str, float]]] = []
        self.last_metrics: dict[str, float] = {}
        self.latest_eval_step: int | None = None  # env step of the evaluation in last_metrics (see step)
        existing = self.tracker.find_existing()
        if existing is not None and existing.info.status == "FINISHED":
            # finished before (e.g. Tune lost track of it when its driver died): never train it again
            self.already_finished = True
            self.tracker.run_id = existing.info.run_id
            self.last_metrics = dict(existing.data.metrics)
            self.loop = None
            self.unused_processes = processes
            return
        self.loop = TrialLoop(trial, settings, placement_group, processes)
        self.tracker.config = self.loop.config_dict
        self.tracker.extra_tags = {schema.EXPERIMENT_TAG: algorithm_catalog.experiment_of(trial.task)}
        trigger = replan_trigger(trial.task, self.loop.env_kwargs)  # "fixed: k=10", "event: ...", "black-box"
        if trigger is not None:
            self.tracker.extra_tags[schema.REPLAN_TRIGGER_TAG] = trigger
        self.tracker.start(existing.info.run_id if existing is not None else None)
        self._record_provenance(provenance or {}, reopened=existing is not None)
        self.tracker.log_dict(self.loop.layout(), schema.LAYOUT_ARTIFACT)

    def _record_provenance(self, given: dict[str, Any], reopened: bool) -> None:
        """Tag the run with :func:`mp3rl.platform.provenance.run_provenance` (``given``: ``source_name``,
        ``sweep_file``). A re-opened run keeps its first attempt's provenance; the compared fields in which this
        attempt differs are named in :data:`~mp3rl.platform.provenance.CHANGED_ON_RESUME_TAG`."""
        from mlflow.entities import RunTag

        from mp3rl.platform import provenance

        tags, artifacts = provenance.run_provenance(given.get("source_name"), given.get("sweep_file"))
        client, run_id = self.tracker.client, self.tracker.run_id
        if reopened:
            recorded = client.get_run(run_id).data.tags
            if provenance.GIT_COMMIT_TAG in recorded:
                changed = sorted({k for k, _, _ in provenance.differences(recorded, tags)})
                before = recorded.get(provenance.CHANGED_ON_RESUME_TAG, "")
                names = sorted(set(filter(None, before.split(","))) | set(changed))
                if names:
                    client.set_tag(run_id, provenance.CHANGED_ON_RESUME_TAG, ",".join(names))
                return
        client.log_batch(run_id, tags=[RunTag(k, v) for k, v in sorted(tags.items())])
        for path, text in artifacts.items():
            client.log_text(run_id, text, path)

    @property
    def done(self) -> bool:
        return self.already_finished or self.loop.done

    @property
    def env_steps(self) -> int:
        return int(self.last_metrics.get(schema.ENV_STEPS_METRIC, 0)) if self.loop is None else self.loop.env_steps

    def step(self) -> dict[str, float]:
        """One iteration; returns its metrics for Tune and the console. With ``evaluation.overlap`` the evaluation
        metrics in them are the newest ones completed (the previous evaluated iteration's) until the last
        iteration, which is evaluated at once; MLflow gets every record at its own step."""
        if self.already_finished:
            return dict(self.last_metrics)
        records = self.loop.step()
        self.pending.extend(records)
        metrics = self.loop.held[1] if self.loop.held is not None else records[-1][1]
        evaluated = [(step, m) for step, m in records if schema.EVAL_RETURN in m]
        if evaluated:
            self.latest_eval_step = evaluated[-1][0]
            latest_eval = {k: v for k, v in evaluated[-1][1].items() if k.startswith(schema.EVAL_PREFIX)}
        else:
            latest_eval = {k: v for k, v in self.last_metrics.items() if k.startswith(schema.EVAL_PREFIX)}
        self.last_metrics = {**latest_eval, **metrics}
        self.commit()  # live: visible in MLflow before the next iteration starts
        if self.loop.done:
            self.finalize()
        return dict(self.last_metrics)

    def commit(self) -> None:
        """Write the metrics not yet written to MLflow (steps already in the run are dropped by the tracker)."""
        if self.pending:
            self.tracker.log(self.pending)
            self.pending = []

    def save(self, directory: str | Path) -> None:
        """Commit metrics, then write the checkpoint (algorithm state incl. optimisers / normalisers / RNG, counters,
        the MLflow run id, the metric step) into ``directory``."""
        if self.already_finished:
            checkpoints.write_state(directory, {"already_finished": True, "run_id": self.tracker.run_id})
            return
        self.commit()
        self.tracker.flush()  # a checkpoint is declared only with every metric before it in the store
        state = {
            "loop": self.loop.state_dict(directory),
            "run_id": self.tracker.run_id,
            "trial": asdict(self.trial),
            "metric_step": self.tracker.last_step,
            "last_metrics": self.last_metrics,
        }
        checkpoints.write_state(directory, state)

    def load(self, directory: str | Path) -> None:
        """Continue from the checkpoint in ``directory`` (:class:`~.checkpoints.CheckpointError` if it is not a
        usable one)."""
        state = checkpoints.read_checkpoint(directory, self.trial.trial_id)
        if state.get("already_finished") or self.already_finished:
            return
        self.loop.load_state_dict(state["loop"])
        self.last_metrics = dict(state["last_metrics"])
        self.pending = []
        self.tracker.set_tag(schema.RESTORED_ITERATION_TAG, self.loop.iteration)
        self.tracker.set_tag(schema.RESUME_TAG, schema.RESUME_EXACT if self.loop.exact else schema.RESUME_APPROXIMATE)
        restored, logged = self.loop.env_steps, self.tracker.last_step
        if logged > restored:
            # the failed attempt logged steps (restored, logged] after this checkpoint; they stay, and the tracker
            # drops this attempt's records up to `logged`, so no step is logged twice
            self.tracker.append_to_tag(schema.SUPERSEDED_STEPS_TAG, f"{restored}-{logged}")

    def finalize(self) -> None:
        """Commit everything, attach the final checkpoint as artifacts ``checkpoint/``, the evaluation video (sweep
        key ``evaluation.video``, see :meth:`log_video`), mark the run FINISHED."""
        self.pending.extend(self.loop.flush())  # nothing is held after the last iteration; kept for safety
        self.commit()
        tmp = tempfile.mkdtemp(prefix="mp3rl-final-")
        try:
            self.save(tmp)
            self.tracker.log_artifacts(tmp, schema.CHECKPOINT_ARTIFACT_DIR)
            if self.settings.evaluation.video:
                self.log_video(tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        self.tracker.finish()

    def log_video(self, checkpoint_dir: str) -> None:
        """Render evaluation episode 0 of the final policy (``python -m mp3rl.platform.render`` in a subprocess with
        ``MUJOCO_GL=egl`` unless set) and log ``evaluation/video.mp4`` (+ ``evaluation/trajectory.png`` for MP
        policies). Never fails the trial: the tag ``mp3rl.video`` says what happened (the artifact path, "not
        available: ..." for a task without a MuJoCo scene, or "failed: <the renderer's error line>")."""
        import subprocess
        import sys

        from mp3rl.platform.render import renderable

        why_not = renderable(self.trial.task)
        if why_not:
            self.tracker.set_tag(schema.VIDEO_TAG, f"not available: {why_not}")
            return
        out = Path(tempfile.mkdtemp(prefix="mp3rl-video-"))
        try:
            env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
            cmd = [
                sys.executable,
                "-m",
                "mp3rl.platform.render",
                checkpoint_dir,
                "--out",
                str(out / "video.mp4"),
                "--trajectory-out",
                str(out / "trajectory.png"),
            ]
            try:
                proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
                error = (
                    None
                    if proc.returncode == 0
                    else ((proc.stderr or proc.stdout).strip().splitlines() or [f"exit status {proc.returncode}"])[-1]
                )
            except subprocess.TimeoutExpired:
                error = "rendering took longer than 900 s"
            if error is None and (out / "video.mp4").is_file():
                self.tracker.log_artifacts(str(out), schema.VIDEO_ARTIFACT_DIR)
                self.tracker.set_tag(schema.VIDEO_TAG, schema.VIDEO_ARTIFACT)
            else:
                self.tracker.set_tag(schema.VIDEO_TAG, f"failed: {error or 'no video written'}"[:500])
        finally:
            shutil.rmtree(out, ignore_errors=True)

    def fail(self, error: BaseException) -> None:
        """Write the records that were complete when the iteration failed (the previous iteration's, evaluated
        during the failed update), record the error in MLflow and mark the run FAILED (a Tune retry re-opens it)."""
        if self.loop is not None and self.loop.unreported:
            self.pending.extend(self.loop.unreported)
            self.loop.unreported = []
            try:
                self.commit()
            except Exception:  # the failure itself is what must reach MLflow
                pass
        if self.tracker.run_id is not None:
            self.tracker.fail(f"{type(error).__name__}: {error}")

    def detach(self) -> TrialProcesses | None:
        """The learner and rollout actors, handed on to the next trial (``None`` if there are none); this session
        no longer owns them."""
        if self.loop is not None:
            return self.loop.detach()
        processes, self.unused_processes = self.unused_processes, None
        return processes

    def close(self) -> None:
        """Kill the processes this session still owns."""
        if self.loop is not None:
            self.loop.close()
        if self.unused_processes is not None:
            self.unused_processes.kill()
            self.unused_processes = None
