"""One trial as a run: a :class:`~mp3rl.platform.trial_loop.TrialLoop` with its MLflow run, checkpoints and
evaluation video.

:class:`TrialSession` logs every iteration's records (:mod:`mp3rl.platform.tracking`), writes and reads the
checkpoint format (:mod:`mp3rl.platform.checkpoints`), records the run's provenance, and is what both the Tune
trainable (:mod:`mp3rl.platform.tune_trainable`) and ``mp3rl train`` drive.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

from mp3rl.analysis import run_schema as schema
from mp3rl.platform import algorithm_catalog, checkpoints
from mp3rl.platform.sweep_spec import TrialSpec, replan_trigger
from mp3rl.platform.trial_loop import TrialLoop, TrialProcesses, TrialSettings


class TrialSession:
    """A :class:`~mp3rl.platform.trial_loop.TrialLoop` with its MLflow run and checkpoints (what Tune's trainable
    and ``mp3rl train`` use).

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
        try:
            self._open_run(existing, provenance)
        except BaseException as err:
            # the processes hold the trial's placement-group bundles: a retry in this trainable could not start
            # its own while they live
            self.close()
            if self.tracker.run_id is not None:
                try:
                    self.tracker.fail(f"{type(err).__name__}: {err}")
                except Exception:
                    pass
            raise

    def _open_run(self, existing: Any, provenance: dict[str, Any] | None) -> None:
        """Start (or re-open) the MLflow run with the loop's config, tags, provenance and layout."""
        from mp3rl.platform import provenance as provenance_of

        self.tracker.config = self.loop.config_dict
        self.tracker.extra_tags = {schema.EXPERIMENT_TAG: algorithm_catalog.experiment_of(self.trial.task)}
        trigger = replan_trigger(self.trial.task, self.loop.env_kwargs)  # "fixed: k=10", "event: ...", "black-box"
        if trigger is not None:
            self.tracker.extra_tags[schema.REPLAN_TRIGGER_TAG] = trigger
        given = provenance or {}
        tags, artifacts = provenance_of.run_provenance(given.get("source_name"), given.get("sweep_file"))
        if existing is None:
            self.tracker.extra_tags.update(tags)  # set as the run is created: one call fewer in the start burst
        self.tracker.start(existing=existing)
        self._record_provenance(tags, artifacts, existing)
        self.tracker.log_dict(self.loop.layout(), schema.LAYOUT_ARTIFACT)

    def _record_provenance(self, tags: dict[str, str], artifacts: dict[str, str], existing: Any) -> None:
        """Record :func:`mp3rl.platform.provenance.run_provenance` (``tags``, ``artifacts``) on the run; a new run got
        the tags at its creation. A re-opened run (``existing``) keeps its first attempt's provenance; the compared
        fields in which this attempt differs are named in :data:`~mp3rl.platform.provenance.CHANGED_ON_RESUME_TAG`."""
        from mlflow.entities import RunTag

        from mp3rl.platform import provenance

        client, run_id = self.tracker.client, self.tracker.run_id
        if existing is not None:
            recorded = existing.data.tags
            if provenance.GIT_COMMIT_TAG in recorded:
                changed = sorted({k for k, _, _ in provenance.differences(recorded, tags)})
                before = recorded.get(provenance.CHANGED_ON_RESUME_TAG, "")
                names = sorted(set(filter(None, before.split(","))) | set(changed))
                if names:
                    client.set_tag(run_id, provenance.CHANGED_ON_RESUME_TAG, ",".join(names))
                return
            client.log_batch(run_id, tags=[RunTag(k, v) for k, v in sorted(tags.items())])  # a run made before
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
        the MLflow run id, the metric step, the metric records not yet in the store) into ``directory``.

        The checkpoint does not wait for the tracking server: the store holds a prefix of the records handed over
        and the checkpoint the rest (:meth:`~.tracking.RunTracker.unwritten_records`), so that after a restore
        :meth:`load` writes what the store lacks and every record up to the checkpoint is in the run exactly once."""
        if self.already_finished:
            checkpoints.write_state(directory, {"already_finished": True, "run_id": self.tracker.run_id})
            return
        self.commit()
        state = {
            "loop": self.loop.state_dict(directory),
            "run_id": self.tracker.run_id,
            "trial": asdict(self.trial),
            "metric_step": self.tracker.last_step,
            "last_metrics": self.last_metrics,
            "unwritten_metrics": self.tracker.unwritten_records(),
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
        # what the attempt that saved it had not yet written: the tracker drops the steps the store holds
        self.tracker.log(state.get("unwritten_metrics", []))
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
        """Kill the processes this session still owns, then write the metrics handed over and end the tracker's
        writer (:meth:`~.tracking.RunTracker.close`)."""
        if self.loop is not None:
            self.loop.close()
        if self.unused_processes is not None:
            self.unused_processes.kill()
            self.unused_processes = None
        self.tracker.close()
