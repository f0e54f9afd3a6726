"""``mp3rl reproduce RUN_ID``: rerun one run from its MLflow record alone and say whether it comes out the same.

The record names everything the run depended on: the sweep file (artifact
:data:`~mp3rl.platform.provenance.SWEEP_FILE_ARTIFACT`, which gives the task, algorithm entry, seeds, budget and the
evaluation / resources sections) and the trial id (tag), so the trial is rebuilt exactly as the sweep built it. Its
resolved config (artifact ``config.yaml``) is compared with what the same entry resolves to with this code, and
its provenance with this machine's. The rerun goes into a scratch MLflow store (a temporary SQLite file) and never
touches the recorded one; every logged metric at every step up to ``--until`` is compared for equality, leaving out
the measurements of the run itself (:func:`mp3rl.analysis.run_schema.is_measurement`).
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from mp3rl.analysis import run_schema as schema
from mp3rl.platform import provenance


class ReproduceError(RuntimeError):
    """The run cannot be rerun from its record (no such run, a record without its sweep file, ...)."""


@dataclass
class Comparison:
    """The outcome of a rerun.

    Attributes:
        identical: every compared metric equal at every compared step.
        first_difference: ``(step, metric, recorded, rerun)`` at the smallest step that differs (``None`` values
            where one side has no value), or ``None``.
        compared_steps: env steps compared; compared_metrics: metric names compared.
        config_changes: ``[(key, recorded, now)]`` of the resolved config (flattened keys).
        provenance_changes: ``[(tag, recorded, this machine)]`` of the compared provenance tags.
    """

    identical: bool
    first_difference: tuple[int, str, float | None, float | None] | None
    compared_steps: int
    compared_metrics: int
    config_changes: list[tuple[str, Any, Any]] = field(default_factory=list)
    provenance_changes: list[tuple[str, str, str]] = field(default_factory=list)


def histories(client: Any, run_id: str, until: int | None = None) -> dict[str, dict[int, float]]:
    """``{metric: {step: value}}`` of a run's metrics but the measurements, steps up to ``until``."""
    keys = sorted(k for k in client.get_run(run_id).data.metrics if not schema.is_measurement(k))
    out = {}
    for key in keys:
        points = client.get_metric_history(run_id, key)
        out[key] = {int(m.step): m.value for m in points if until is None or m.step <= until}
    return out


def first_difference(
    recorded: dict[str, dict[int, float]], rerun: dict[str, dict[int, float]]
) -> tuple[int, str, float | None, float | None] | None:
    """The smallest ``(step, metric)`` at which the two histories differ (a value missing on one side counts),
    ``None`` if they are equal. NaN equals NaN."""
    found = []
    for key in sorted(set(recorded) | set(rerun)):
        a, b = recorded.get(key, {}), rerun.get(key, {})
        for step in sorted(set(a) | set(b)):
            x, y = a.get(step), b.get(step)
            same = x is not None and y is not None and (x == y or (x != x and y != y))
            if not same:
                found.append((step, key, x, y))
                break
    return min(found, key=lambda d: (d[0], d[1])) if found else None


def _recorded_trial(client: Any, run_id: str):
    """``(run, validated sweep, trial spec)`` rebuilt from the run's record."""
    from mp3rl.platform.sweep_spec import SweepError, parse_sweep_text, validate_sweep

    try:
        run = client.get_run(run_id)
    except Exception as err:
        raise ReproduceError(f"RUN_ID: no run {run_id!r} in the tracking store ({type(err).__name__})") from None
    trial_id = run.data.tags.get(schema.TRIAL_ID_TAG)
    if trial_id is None:
        raise ReproduceError(f"RUN_ID: run {run_id} is not an mp3rl trial run (no tag {schema.TRIAL_ID_TAG})")
    scratch = tempfile.mkdtemp(prefix="mp3rl-record-")
    try:
        try:
            path = client.download_artifacts(run_id, provenance.SWEEP_FILE_ARTIFACT, scratch)
        except Exception:
            raise ReproduceError(
                f"run {run_id} has no {provenance.SWEEP_FILE_ARTIFACT} artifact (made before runs recorded their "
                "sweep file): it cannot be rerun from its record"
            ) from None
        text = Path(path).read_text()
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    try:
        sweep = validate_sweep(parse_sweep_text(text))
    except SweepError as err:
        raise ReproduceError(f"the recorded sweep file no longer validates with this code: {err}") from None
    trial = next((t for t in sweep.trials if t.trial_id == trial_id), None)
    if trial is None:
        raise ReproduceError(
            f"the recorded sweep file, validated with this code, has no trial {trial_id} (its expansion into trials "
            "changed)"
        )
    return run, sweep, trial


def _config_changes(client: Any, run_id: str, now: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    from mp3rl.platform.algorithm_catalog import flatten

    scratch = tempfile.mkdtemp(prefix="mp3rl-record-")
    try:
        recorded = yaml.safe_load(Path(client.download_artifacts(run_id, schema.CONFIG_ARTIFACT, scratch)).read_text())
    except Exception:
        return []
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    a, b = flatten(recorded or {}), flatten(yaml.safe_load(yaml.safe_dump(now, sort_keys=True)))
    return [(k, a.get(k, "-"), b.get(k, "-")) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def reproduce(run_id: str, tracking_uri: str, until: int | None = None, log=print) -> Comparison:
    """Rerun ``run_id`` of store ``tracking_uri`` in a scratch store (this process drives it, on the Ray that
    :func:`~mp3rl.platform.ray_cluster.init_ray` finds) and compare; ``until``: stop at the first iteration that
    reaches this env step and compare up to it."""
    from mp3rl.platform import algorithm_catalog
    from mp3rl.platform.ray_cluster import init_ray
    from mp3rl.platform.tracking import client as tracking_client
    from mp3rl.platform.trial import TrialSession
    from mp3rl.platform.trial_loop import TrialSettings

    client = tracking_client(tracking_uri)
    run, sweep, trial = _recorded_trial(client, run_id)
    if until is not None and until <= 0:
        raise ReproduceError(f"--until: must be a positive env step, got {until}")
    resolved = algorithm_catalog.resolve(trial.algorithm, trial.task, trial.overrides)
    config_changes = _config_changes(client, run_id, algorithm_catalog.config_to_dict(resolved.config))
    here, _ = provenance.run_provenance()
    provenance_changes = provenance.differences(run.data.tags, here)
    for key, a, b in config_changes:
        log(f"config {key}: recorded {a!r}, this code resolves {b!r}")
    log(
        f"rerunning {trial.run_name} (trial {trial.trial_id}) of sweep {sweep.spec.name!r}"
        + (f" up to env step {until:,}" if until else f", {trial.budget_env_steps:,} env steps")
    )

    scratch = Path(tempfile.mkdtemp(prefix="mp3rl-reproduce-"))
    scratch_uri = f"sqlite:///{scratch / 'mlflow.db'}"
    try:
        init_ray()
        settings = TrialSettings.of(sweep.spec)
        # the video is no metric: not rendered again
        settings = replace(settings, evaluation=settings.evaluation.model_copy(update={"video": False}))
        session = TrialSession(
            sweep.spec.name,
            trial,
            settings,
            scratch_uri,
            provenance={"source_name": f"mp3rl reproduce {run_id}", "sweep_file": None},
        )
        try:
            while not session.done and (until is None or session.env_steps < until):
                session.step()
            session.pending.extend(session.loop.flush())  # an overlapped evaluation still held at --until
            session.commit()
            session.tracker.flush()
        finally:
            session.close()
        rerun_client = tracking_client(scratch_uri)
        limit = None if until is None else session.env_steps  # the iteration that reached --until, whole
        recorded = histories(client, run_id, limit)
        again = histories(rerun_client, session.tracker.run_id, limit)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    diff = first_difference(recorded, again)
    steps = {s for h in recorded.values() for s in h}
    return Comparison(diff is None, diff, len(steps), len(recorded), config_changes, provenance_changes)


def describe(result: Comparison) -> list[str]:
    """The lines ``mp3rl reproduce`` prints for ``result``."""
    lines = []
    if result.identical:
        lines.append(f"identical: {result.compared_metrics} metrics at {result.compared_steps} env steps")
    else:
        step, key, a, b = result.first_difference
        lines.append(f"differs: first at env step {step:,}, metric {key}: recorded {a!r}, rerun {b!r}")
    if result.provenance_changes:
        lines.append("provenance that differs between the record and this machine:")
        lines += [f"  {k}: recorded {a}, here {b}" for k, a, b in result.provenance_changes]
    return lines
