"""The Tune trainable of an mp3rl trial: one :class:`~mp3rl.platform.trial.TrialSession` driven one iteration per
Tune ``step``, its checkpoints, its retries after a failure and its process reuse (``reset_config``).

Imported by :func:`mp3rl.platform.tune_sweep.run_sweep` when a sweep starts (it imports Ray Tune) and by Ray's workers
by name (the class is pickled by reference).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ray import tune

from mp3rl.analysis import run_schema as schema
from mp3rl.platform import checkpoints
from mp3rl.platform.sweep_spec import TrialSpec

# the metrics a trial reports to Tune (every metric goes to MLflow)
TUNE_RESULT_KEYS = (
    schema.EVAL_SUCCESS_RATE,
    schema.EVAL_RETURN,
    schema.ITERATION_METRIC,
    schema.ITERATION_TIME_METRIC,
)


class TrialTrainable(tune.Trainable):
    """One mp3rl trial (any algorithm) under Tune: a :class:`~mp3rl.platform.trial.TrialSession` driven one
    iteration per ``step``. Config (:func:`mp3rl.platform.tune_sweep.tune_config_of`): ``sweep`` (name), ``trial`` (the
    :class:`TrialSpec` as a dict: Tune names the trial's folder after it), ``settings``
    (:meth:`mp3rl.platform.trial_loop.TrialSettings.to_config`), ``tracking_uri``."""

    def setup(self, config: dict[str, Any]) -> None:
        """No side effects: the trial's session (its MLflow run, its processes) opens at the first ``step`` or
        ``restore``. Tune may start a trainable for a pending trial and then give the trial to a cached
        (reused) trainable instead; the discarded one must not have opened the trial's run."""
        import torch

        from mp3rl.platform.ray_cluster import adopt_credentials

        torch.set_num_threads(1)
        adopt_credentials()  # a trial on another node of a cluster: the sweep's MLflow credentials
        self._trial_config = config
        self._session = None
        self._processes = None  # a previous trial's learner and rollout actors, reset by the next session

    @property
    def session(self):
        """The trial's :class:`~mp3rl.platform.trial.TrialSession`, opened on first use."""
        if self._session is None:
            import ray

            from mp3rl.platform.trial import TrialSession
            from mp3rl.platform.trial_loop import TrialSettings

            config = self._trial_config
            os.environ["MP3RL_TRIAL"] = config["trial"]["trial_id"]
            processes, self._processes = self._processes, None
            self._session = TrialSession(
                config["sweep"],
                TrialSpec(**config["trial"]),
                TrialSettings.from_config(config["settings"]),
                config["tracking_uri"],
                ray.util.get_current_placement_group(),
                processes,
                provenance=config.get("provenance"),
            )
        return self._session

    def reset_config(self, new_config: dict[str, Any]) -> bool:
        """Serve the next trial in this process (``resources.reuse_processes``: Tune reuses a trainable whose
        trial finished for a pending trial with the same placement group). The finished trial's learner and
        rollout actors stay alive and are reset by the new trial's session; its MLflow run is closed already
        (FINISHED by the last ``step``)."""
        from mp3rl.platform.rollout import reset_peak_rss

        if self._session is not None:
            processes = self._session.detach()
            self._session.close()
            self._session = None
            if processes is not None:
                if self._processes is not None:
                    self._processes.kill()
                self._processes = processes
        self._trial_config = new_config
        reset_peak_rss()
        return True

    def step(self) -> dict[str, Any]:
        session = self.session  # a session that fails to open has closed its processes and failed its run itself
        try:
            metrics = session.step()
        except Exception as err:
            session.fail(err)
            raise
        # Tune gets only what it and the progress line use: MLflow has every metric. Tune keeps per-trial
        # statistics of every number it is given for the whole sweep (``Trial.run_metadata``), ~1.4 KB per
        # metric per trial in the driver; the full record would make the driver grow ~100 KB per trial.
        result = {k: metrics[k] for k in TUNE_RESULT_KEYS if k in metrics}
        result[schema.ENV_STEPS_METRIC] = int(session.env_steps)
        result["done"] = session.done
        return result

    def save_checkpoint(self, checkpoint_dir: str) -> None:
        self.session.save(checkpoint_dir)

    def load_checkpoint(self, checkpoint: str) -> None:
        """Load a checkpoint; one that is truncated or not a checkpoint fails the trial with a clear
        ``mp3rl.error`` and is set aside (``trial_state.pt.unreadable``), so that Tune's retry continues from
        the previous one (``checkpoint.keep`` >= 2 keeps it)."""
        try:
            self.session.load(checkpoint)
        except checkpoints.CheckpointError as err:
            raise self._unusable(Path(checkpoint), err) from None

    def _unusable(self, folder: Path, err: Exception) -> Exception:
        if checkpoints.set_aside(folder):  # a checkpoint of the trial's folder
            previous = checkpoints.newest_checkpoint(folder.parent)
            then = (
                f"set aside as {checkpoints.STATE_FILE}{checkpoints.UNREADABLE_SUFFIX}; a retry continues from "
                f"{previous.name if previous else 'nothing (no other readable checkpoint is kept)'}"
            )
            tracker = self.session.tracker
            if tracker.run_id is not None:
                tracker.append_to_tag(schema.UNREADABLE_CHECKPOINTS_TAG, folder.name)
        else:
            then = "not set aside (not a checkpoint folder of the trial)"
        error = checkpoints.CheckpointError(f"{err}; {then}")
        self.session.fail(error)
        return error

    def restore(self, checkpoint_path):
        """Tune's restore, made safe for a resume after the driver died and for unusable checkpoints: Tune's
        saved experiment state may be older than the trial, pointing at a checkpoint that the trial has since
        replaced (``checkpoint.keep``) or belonging to a trial that has finished since (its MLflow run says
        FINISHED); the checkpoint Tune names may have been set aside as unreadable (see
        :meth:`load_checkpoint`). Then the newest readable checkpoint of the trial is used."""
        if self.session.already_finished:
            return None  # step() reports done at once; nothing is trained again
        ckpt = getattr(checkpoint_path, "checkpoint", None)
        if (
            ckpt is not None
            and ckpt.filesystem.type_name == "local"
            and not (Path(ckpt.path) / checkpoints.STATE_FILE).is_file()
        ):
            newest = checkpoints.newest_checkpoint(Path(ckpt.path).parent)
            if newest is None:
                error = checkpoints.CheckpointError(
                    f"{Path(ckpt.path) / checkpoints.STATE_FILE} is gone (set aside or removed) and no "
                    f"other readable checkpoint of the trial is kept in {Path(ckpt.path).parent}"
                )
                self.session.fail(error)
                raise error
            checkpoint_path = checkpoints.tune_restore_argument(newest)
        return super().restore(checkpoint_path)

    def cleanup(self) -> None:
        if self._session is not None:
            self._session.close()
        if self._processes is not None:
            self._processes.kill()
