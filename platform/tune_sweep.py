"""Tune orchestration of a validated sweep: one Tune trial per :class:`TrialSpec`, resume after a dead driver.

* Each trial is :class:`~mp3rl.platform.tune_trainable.TrialTrainable` (a class trainable: ``step`` = one
  iteration) with the placement group of :func:`mp3rl.platform.trial_loop.bundles_for`; checkpoints every ``checkpoint.every`` iterations and at the end;
  ``FailureConfig(max_failures)`` retries a raising trial from its latest checkpoint. With
  ``resources.reuse_processes`` (default) Tune reuses a finished trial's trainable, and with it the learner and
  rollout actors, for the next trial (``reuse_actors``; see :mod:`mp3rl.platform.trial_loop`).
* Tune state lives in ``<storage_path>/<sweep name>``; ``sweep.yaml`` beside it records the validated sweep so that
  ``mp3rl resume NAME`` needs only the name. Resume uses ``Tuner.restore(resume_unfinished=True)``: finished trials
  are not run again (and a trial whose MLflow run is already FINISHED refuses to train, in case Tune's experiment
  state is older than MLflow's).
* The experiment state is saved at most every second (``TUNE_GLOBAL_CHECKPOINT_S``), so a killed driver loses little.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
from dataclasses import asdict
from pathlib import Path
from typing import Any

import yaml

from mp3rl.analysis.eta import PLAN_TAG, plan_tag
from mp3rl.platform import provenance, tune_state
from mp3rl.platform.ray_cluster import check_cluster_fits, check_credentials, init_ray
from mp3rl.platform.sweep_spec import SweepError, SweepSpec, ValidatedSweep, load_sweep_file
from mp3rl.platform.tracking import absolute_tracking_uri, client, ensure_experiment

SWEEP_COPY = "sweep.yaml"


def _quiet_tune() -> None:
    """Save Tune's experiment state at most every second (a killed driver loses little) and keep Tune's own
    console output (and its warning about frequent snapshots, which we want) out of the progress lines."""
    os.environ.setdefault("TUNE_GLOBAL_CHECKPOINT_S", "1")
    os.environ.setdefault("TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S", "0")
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")


def tune_config_of(sweep: ValidatedSweep, tracking_uri: str) -> dict[str, Any]:
    """The Tune config of the sweep's trials (what :class:`TrialTrainable` reads), with ``trials``: every trial as a
    dict (the caller grid-searches over them as ``trial``)."""
    from mp3rl.platform.trial_loop import TrialSettings

    spec = sweep.spec
    return {
        "sweep": spec.name,
        "settings": TrialSettings.of(spec).to_config(),
        "tracking_uri": tracking_uri,
        "trials": [asdict(t) for t in sweep.trials],
        # what every run records of where it came from (mp3rl.platform.provenance)
        "provenance": {"source_name": provenance.command_line(), "sweep_file": sweep.source_text},
    }


def _tuner_parts(sweep: ValidatedSweep):
    from ray import tune

    from mp3rl.platform.trial_loop import bundles_for
    from mp3rl.platform.tune_callbacks import MemoryTrim, Progress
    from mp3rl.platform.tune_trainable import TrialTrainable

    spec = sweep.spec
    resources = tune.PlacementGroupFactory(bundles_for(spec.resources), strategy=spec.resources.placement_strategy)
    trainable = tune.with_resources(TrialTrainable, resources)
    run_config = tune.RunConfig(
        name=spec.name,
        storage_path=str(Path(spec.storage_path).resolve()),
        verbose=0,
        failure_config=tune.FailureConfig(max_failures=spec.failure.max_failures),
        checkpoint_config=tune.CheckpointConfig(
            num_to_keep=spec.checkpoint.keep, checkpoint_frequency=spec.checkpoint.every, checkpoint_at_end=True
        ),
        callbacks=[
            Progress(spec.name, len(sweep.trials), {t.trial_id: (t.label, t.budget_env_steps) for t in sweep.trials}),
            MemoryTrim(),
        ],
    )
    return trainable, run_config


def _saved_spec(saved: Any) -> dict[str, Any] | None:
    """The spec of a ``sweep.yaml`` copy as this version would write it: read through :class:`SweepSpec` again, so
    that a key added since (with its default) does not make the same sweep look different. ``None`` if the copy
    no longer validates."""
    try:
        return SweepSpec.model_validate(saved["spec"]).model_dump(mode="json")
    except Exception:
        return None


def run_sweep(sweep: ValidatedSweep, extra_callbacks: list | None = None) -> dict[str, int]:
    """Run every trial of ``sweep`` under Tune; returns ``{"finished": n, "failed": m}``.

    The same sweep started again in the same place continues it (as ``resume``); a different sweep under an
    existing name is refused (:class:`SweepError` on ``name``)."""
    from ray import tune

    spec = sweep.spec
    _quiet_tune()
    run_dir = Path(spec.storage_path).resolve() / spec.name
    if (run_dir / SWEEP_COPY).is_file():
        saved = yaml.safe_load((run_dir / SWEEP_COPY).read_text())
        if _saved_spec(saved) != spec.model_dump(mode="json"):
            raise SweepError(
                "name",
                f"a different sweep named {spec.name!r} already ran in {run_dir}; give this one "
                f"another name, or remove {run_dir} (its MLflow experiment keeps the old runs)",
            )
        if tune.Tuner.can_restore(str(run_dir)):
            print(f"[{spec.name}] this sweep ran here before: continuing it (finished trials are kept)", flush=True)
            return resume_sweep(spec.name, spec.storage_path)
    uri = absolute_tracking_uri(spec.tracking_uri)
    check_credentials(uri)
    check_cluster_fits(sweep)  # before the MLflow experiment or the run folder exist
    experiment_id = ensure_experiment(uri, spec.name)  # creates the sqlite store once, before trials race to do it
    # the trials by label, so that `mp3rl report` on the running sweep counts those not started yet in its ETA
    client(uri).set_experiment_tag(
        experiment_id, PLAN_TAG, plan_tag((t.label, t.budget_env_steps) for t in sweep.trials)
    )
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / SWEEP_COPY).write_text(
        yaml.safe_dump({"spec": spec.model_dump(mode="json"), "tracking_uri": uri}, sort_keys=False)
    )
    init_ray()
    cfg = tune_config_of(sweep, uri)
    trials = cfg.pop("trials")
    param_space = {**cfg, "trial": tune.grid_search(trials)}
    trainable, run_config = _tuner_parts(sweep)
    run_config.callbacks = list(run_config.callbacks) + list(extra_callbacks or [])
    tuner = tune.Tuner(
        trainable,
        param_space=param_space,
        run_config=run_config,
        tune_config=tune.TuneConfig(
            max_concurrent_trials=spec.resources.max_concurrent_trials,
            reuse_actors=spec.resources.reuse_processes,
        ),
    )
    return _summarise(tuner.fit())


def resume_sweep(name: str, storage_path: str = "runs") -> dict[str, int]:
    """Finish sweep ``name`` whose driver died: unfinished trials continue from their last checkpoints."""
    from ray import tune

    from mp3rl.platform.sweep_spec import validate_sweep

    _quiet_tune()
    run_dir = Path(storage_path).resolve() / name
    copy = run_dir / SWEEP_COPY
    if not copy.is_file():
        known = sorted(p.name for p in Path(storage_path).resolve().glob("*") if (p / SWEEP_COPY).is_file())
        raise SweepError(
            "NAME",
            f"no sweep {name!r} under {Path(storage_path).resolve()}; known sweeps: {', '.join(known) or '(none)'}",
        )
    saved = yaml.safe_load(copy.read_text())
    sweep = validate_sweep(saved["spec"])
    # every check on the input comes before Ray starts: a bad NAME costs nothing and leaves nothing running
    if not tune.Tuner.can_restore(str(run_dir)):
        raise SweepError("NAME", f"sweep {name!r} has no Tune state in {run_dir} to resume from")
    for note in tune_state.repair_before_restore(run_dir):
        print(f"[{name}] {note}", flush=True)
    check_credentials(saved.get("tracking_uri") or absolute_tracking_uri(sweep.spec.tracking_uri))
    check_cluster_fits(sweep)  # e.g. resumed on a smaller cluster than the one it started on
    init_ray()
    trainable, run_config = _tuner_parts(sweep)
    with unsaved_results_note(name):
        tuner = tune.Tuner.restore(str(run_dir), trainable=trainable, resume_unfinished=True, resume_errored=False)
    # the restored run config has no callbacks and Tuner.restore takes no run config (Ray 2.60 has no public way):
    # the progress printer comes back through this private attribute
    try:
        tuner._local_tuner._run_config.callbacks = run_config.callbacks
    except AttributeError:
        pass
    return _summarise(tuner.fit())


@contextlib.contextmanager
def unsaved_results_note(sweep_name: str):
    """While Tune restores an experiment: its warning "Failed to fetch metrics for N trial(s)" with one
    ``FileNotFoundError('Could not fetch metrics ...')`` per trial (a trial whose result files Tune had not written
    out when the driver died) becomes one line saying those trials are pending. Nothing is lost: a trial's metrics
    live in MLflow, its state in its checkpoints."""
    found: list[str] = []

    class Note(logging.Filter):
        def filter(self, record: logging.LogRecord) -> bool:
            text = record.getMessage()
            if not text.startswith("Failed to fetch metrics for"):
                return True
            lines = [line for line in text.splitlines()[1:] if "Could not fetch metrics" in line]
            if len(lines) != len(text.splitlines()) - 1:
                return True  # some other failure among them: let Tune's message through
            for line in lines:
                ours = re.search(r"trial_id_(t\d+)", line)
                found.append(ours.group(1) if ours else line.split(":", 1)[0].lstrip("- ").strip())
            return False

    note = Note()
    logger = logging.getLogger("ray.tune.analysis.experiment_analysis")
    logger.addFilter(note)
    try:
        yield
    finally:
        logger.removeFilter(note)
    if found:
        ids = ", ".join(sorted(found))
        if len(found) == 1:
            what = f"1 trial ({ids}) had no results written out by Tune when the driver stopped: it is pending"
        else:
            what = f"{len(found)} trials ({ids}) had no results written out by Tune when the driver stopped: pending"
        print(f"[{sweep_name}] {what}, continuing from the last checkpoint if any (metrics are in MLflow)", flush=True)


def _summarise(results) -> dict[str, int]:
    """``{"finished": n, "failed": m}`` of a Tune result grid, plus ``"unfinished": u`` when some trials neither
    reached their budget nor failed (the driver was interrupted, e.g. Ctrl-C: Tune then returns without an error)."""
    failed = sum(r.error is not None for r in results)
    finished = sum(r.error is None and bool((r.metrics or {}).get("done")) for r in results)
    summary = {"finished": finished, "failed": failed}
    unfinished = len(results) - finished - failed
    if unfinished:
        summary["unfinished"] = unfinished
    return summary


def summary_line(name: str, summary: dict[str, int], total: int | None = None) -> str:
    """The one line ``mp3rl sweep|resume|demo`` print at the end of a sweep."""
    of = f" of {total}" if total is not None else ""
    line = f"[{name}] finished {summary['finished']}, failed {summary['failed']}{of}"
    if summary.get("unfinished"):
        line += f"; {summary['unfinished']} unfinished (interrupted): `mp3rl resume {name}` continues them"
    return line


def exit_code(summary: dict[str, int]) -> int:
    """0 when every trial finished; 1 when one failed; 130 (the shell's code for Ctrl-C) when the sweep was
    interrupted with none failed. (2 is bad input, before anything runs.)"""
    if summary["failed"]:
        return 1
    return 130 if summary.get("unfinished") else 0


def load_and_run(path: str) -> dict[str, int]:
    return run_sweep(load_sweep_file(path))
