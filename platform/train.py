"""``mp3rl train``: one trial in this process, without Tune (same :class:`TrialSession` as a Tune trial).

Checkpoints go to ``<storage_path>/<name>/<trial_id>/checkpoint_<iteration>`` every ``checkpoint.every``
iterations (the newest ``checkpoint.keep`` are kept); metrics reach MLflow at the end of every iteration.

The same command run again continues its trial: an unfinished MLflow run (found by sweep name + trial id) with a
checkpoint of that run under the trial's folder resumes from its newest checkpoint (metrics already in MLflow are
not logged again); a FINISHED run is not trained again.
"""

from __future__ import annotations

import sys
from pathlib import Path

from mp3rl.analysis import run_schema as schema
from mp3rl.platform import checkpoints, provenance
from mp3rl.platform.sweep_spec import ValidatedSweep
from mp3rl.platform.tracking import absolute_tracking_uri, ensure_experiment


def train_one_trial(sweep: ValidatedSweep) -> int:
    """Run the (single) trial of ``sweep`` in this process; returns the exit status (0 finished, 1 failed)."""
    from mp3rl.platform.ray_cluster import init_ray
    from mp3rl.platform.trial import TrialSession
    from mp3rl.platform.trial_loop import TrialSettings

    spec = sweep.spec
    trial = sweep.trials[0]
    uri = absolute_tracking_uri(spec.tracking_uri)
    ensure_experiment(uri, spec.name)
    init_ray()
    ckpt_root = Path(spec.storage_path).resolve() / spec.name / trial.trial_id
    recorded = {"source_name": provenance.command_line(), "sweep_file": sweep.source_text}
    session = TrialSession(spec.name, trial, TrialSettings.of(spec), uri, provenance=recorded)
    kept = _continue_from_checkpoint(session, ckpt_root, spec.name)
    try:
        while not session.done:
            metrics = session.step()
            it = int(metrics.get(schema.ITERATION_METRIC, 0))
            success = metrics.get(schema.EVAL_SUCCESS_RATE)
            # with evaluation.overlap the newest evaluation is the previous iteration's: say which step it is of
            at = session.latest_eval_step
            of_step = f" (of env step {at:,})" if at is not None and at != session.env_steps else ""
            print(
                f"[{spec.name}] {trial.run_name}: iteration {it}, env steps {session.env_steps:,}/"
                f"{trial.budget_env_steps:,}"
                + (f", eval success {success:.2f}" if success is not None else "")
                + (f", eval return {metrics[schema.EVAL_RETURN]:.2f}" if schema.EVAL_RETURN in metrics else "")
                + (of_step if schema.EVAL_RETURN in metrics else ""),
                flush=True,
            )
            if not session.done and it % spec.checkpoint.every == 0:
                path = ckpt_root / checkpoints.folder_name(it)
                session.save(path)
                kept.append(path)
                checkpoints.keep_newest(kept, spec.checkpoint.keep)
    except Exception as err:
        session.fail(err)
        print(f"mp3rl train: trial failed: {type(err).__name__}: {err}", file=sys.stderr)
        return 1
    finally:
        session.close()
    print(f"[{spec.name}] {trial.run_name}: finished, MLflow run {session.tracker.run_id} ({uri})")
    return 0


def _continue_from_checkpoint(session, ckpt_root: Path, sweep_name: str) -> list[Path]:
    """Load the newest readable checkpoint of ``session``'s own (unfinished) MLflow run, if any; returns the
    checkpoint folders still counted, oldest first (they count against ``checkpoint.keep``).

    A checkpoint that cannot be read (truncated, not a checkpoint, another trial's) is set aside as
    ``trial_state.pt.unreadable`` with a message, and the one before it is tried, as a Tune trial's retry does."""
    existing = checkpoints.checkpoint_folders(ckpt_root)
    if session.already_finished:
        return existing
    while existing:
        newest = existing[-1]
        try:
            saved_run = checkpoints.read_checkpoint(newest, session.trial.trial_id).get("run_id")
        except checkpoints.CheckpointError as err:
            checkpoints.set_aside(newest)
            existing.pop()
            print(f"[{sweep_name}] {err}; set aside, trying the checkpoint before it", file=sys.stderr, flush=True)
            continue
        if saved_run != session.tracker.run_id:
            # a checkpoint of another MLflow run (e.g. the tracking store was replaced): starting afresh is honest
            print(
                f"[{sweep_name}] {newest} belongs to MLflow run {saved_run}, not {session.tracker.run_id}: "
                "not resuming from it",
                flush=True,
            )
            return existing
        session.load(newest)
        print(
            f"[{sweep_name}] {session.trial.run_name}: continuing from {newest.name} (env steps {session.env_steps:,})",
            flush=True,
        )
        return existing
    return existing
