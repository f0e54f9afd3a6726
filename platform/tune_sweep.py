"""Tune orchestration of a validated sweep: one Tune trial per :class:`TrialSpec`, resume after a dead driver.

* Each trial is :class:`TrialTrainable` (a class trainable: ``step`` = one iteration) with the placement group of
  :func:`mp3rl.platform.trial.bundles_for`; checkpoints every ``checkpoint.every`` iterations and at the end;
  ``FailureConfig(max_failures)`` retries a raising trial from its latest checkpoint. With
  ``resources.reuse_processes`` (default) Tune reuses a finished trial's trainable, and with it the learner and
  rollout actors, for the next trial (``reuse_actors``; see :mod:`mp3rl.platform.trial`).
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
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import yaml

from mp3rl.analysis import run_schema as schema
from mp3rl.analysis.eta import PLAN_TAG, EtaTracker, plan_tag
from mp3rl.platform import checkpoints, provenance, tune_state
from mp3rl.platform.sweep_spec import SweepError, SweepSpec, TrialSpec, ValidatedSweep, load_sweep_file
from mp3rl.platform.tracking import absolute_tracking_uri, client, ensure_experiment

SWEEP_COPY = "sweep.yaml"
# the metrics a trial reports to Tune (every metric goes to MLflow)
TUNE_RESULT_KEYS = (
    schema.EVAL_SUCCESS_RATE,
    schema.EVAL_RETURN,
    schema.ITERATION_METRIC,
    schema.ITERATION_TIME_METRIC,
)


def _make_trainable():
    from ray import tune

    class TrialTrainable(tune.Trainable):
        """One mp3rl trial (any algorithm) under Tune: a :class:`~mp3rl.platform.trial.TrialSession` driven one
        iteration per ``step``. Config (:func:`tune_config_of`): ``sweep`` (name), ``trial`` (the
        :class:`TrialSpec` as a dict: Tune names the trial's folder after it), ``settings``
        (:meth:`mp3rl.platform.trial.TrialSettings.to_config`), ``tracking_uri``."""

        def setup(self, config: dict[str, Any]) -> None:
            """No side effects: the trial's session (its MLflow run, its processes) opens at the first ``step`` or
            ``restore``. Tune may start a trainable for a pending trial and then give the trial to a cached
            (reused) trainable instead; the discarded one must not have opened the trial's run."""
            import torch

            torch.set_num_threads(1)
            self._trial_config = config
            self._session = None
            self._processes = None  # a previous trial's learner and rollout actors, reset by the next session

        @property
        def session(self):
            """The trial's :class:`~mp3rl.platform.trial.TrialSession`, opened on first use."""
            if self._session is None:
                import ray

                from mp3rl.platform.trial import TrialSession, TrialSettings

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
            try:
                metrics = self.session.step()
            except Exception as err:
                self.session.fail(err)
                raise
            # Tune gets only what it and the progress line use: MLflow has every metric. Tune keeps per-trial
            # statistics of every number it is given for the whole sweep (``Trial.run_metadata``), ~1.4 KB per
            # metric per trial in the driver; the full record would make the driver grow ~100 KB per trial.
            result = {k: metrics[k] for k in TUNE_RESULT_KEYS if k in metrics}
            result[schema.ENV_STEPS_METRIC] = int(self.session.env_steps)
            result["done"] = self.session.done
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

    return TrialTrainable


def _progress_callback(sweep_name: str, total: int, plan: dict[str, tuple[str, int]] | None = None):
    """``plan``: every trial's (label, budget env steps) by trial id, for the ETA (:mod:`mp3rl.analysis.eta`)."""
    from ray.tune import Callback

    class Progress(Callback):
        """Prints trials done / running / failed, env steps, the latest success, the elapsed time and the ETA (from
        the measured rates of the finished and running trials per label), at most every 2 s."""

        def __init__(self):
            self.latest: dict[str, dict] = {}
            self.last_print = 0.0
            self.eta = EtaTracker(dict(plan or {}), time.monotonic)

        def _line(self, trials, note: str = "") -> None:
            done = sum(t.status == "TERMINATED" for t in trials)
            running = sum(t.status == "RUNNING" for t in trials)
            failed = sum(t.status == "ERROR" for t in trials)
            steps = sum(int(r.get(schema.ENV_STEPS_METRIC, 0)) for r in self.latest.values())
            succ = [r[schema.EVAL_SUCCESS_RATE] for r in self.latest.values() if schema.EVAL_SUCCESS_RATE in r]
            success = f" | latest eval success {succ[-1]:.2f}" if succ else ""
            print(
                f"[{sweep_name}] trials done {done}/{total}, running {running}, failed {failed} | "
                f"env steps {steps:,}{success} | {self.eta.text()}{note}",
                file=sys.stdout,
                flush=True,
            )  # looked up per call: the callback is pickled
            self.last_print = time.time()

        def on_trial_start(self, iteration, trials, trial, **info):
            if trial.checkpoint is None:  # a restored trial counts from its first result (its env steps then)
                self.eta.started(trial.config["trial"]["trial_id"])

        def on_trial_result(self, iteration, trials, trial, result, **info):
            name = trial.config["trial"]
            self.latest[trial.trial_id] = result
            self.eta.result(name["trial_id"], int(result.get(schema.ENV_STEPS_METRIC, 0)))
            if time.time() - self.last_print > 2.0:
                self._line(
                    trials,
                    f" | {name['label']}/{name['task']}/seed{name['seed']} at {int(result.get(schema.ENV_STEPS_METRIC, 0)):,}",
                )

        def on_trial_complete(self, iteration, trials, trial, **info):
            self.eta.finished(trial.config["trial"]["trial_id"])
            self._line(trials)

        def on_trial_error(self, iteration, trials, trial, **info):
            self.eta.failed(trial.config["trial"]["trial_id"])
            self._line(trials, f" | trial {trial.config['trial']['trial_id']} failed")

    return Progress()


TRIM_EVERY_TRIALS = 20


def _memory_trim_callback():
    from ray.tune import Callback

    class MemoryTrim(Callback):
        """Hands the driver's freed heap back to the OS every ``TRIM_EVERY_TRIALS`` finished trials (glibc
        ``malloc_trim(0)``; nothing elsewhere). Tune's per-trial bookkeeping frees most of what it allocates, but
        glibc keeps the freed memory, and the driver's RSS would grow with every trial of a long sweep (``mp3rl
        bench sweep-overhead`` measures it; figures in docs/benchmarks.md, "Sweep overhead")."""

        def __init__(self):
            self.finished = 0

        def on_trial_complete(self, iteration, trials, trial, **info):
            self.finished += 1
            if self.finished % TRIM_EVERY_TRIALS == 0:
                release_freed_memory()

    return MemoryTrim()


def release_freed_memory() -> bool:
    """``malloc_trim(0)``: return the freed memory glibc still holds to the OS; False where there is no glibc."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.malloc_trim(0)  # returns 1 if it released memory, 0 if there was none to release
    except (OSError, AttributeError):
        return False
    return True


def _quiet_tune() -> None:
    """Save Tune's experiment state at most every second (a killed driver loses little) and keep Tune's own
    console output (and its warning about frequent snapshots, which we want) out of the progress lines."""
    os.environ.setdefault("TUNE_GLOBAL_CHECKPOINT_S", "1")
    os.environ.setdefault("TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S", "0")
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")


def init_ray() -> None:
    """Connect to ``RAY_ADDRESS`` if set (a cluster), else start a local Ray with this machine's CPUs."""
    import ray

    if ray.is_initialized():
        return
    address = os.environ.get("RAY_ADDRESS")
    # "local", not None: None would attach to whatever cluster `ray start` (or a test cluster) last recorded in
    # /tmp/ray/ray_current_cluster
    from mp3rl.platform.tracking_server import credentials_env

    # The MLflow credentials: a local Ray's workers inherit them from this process (its raylet is started from here);
    # a cluster's workers on other nodes do not, so they travel in the job's runtime env. Ray keeps that in its GCS
    # and its runtime-env agent logs it (session folder, logs/runtime_env_agent.log, on every node): hence only on a
    # cluster, where exporting them on every node before `ray start` is the alternative (docs/cluster.md).
    credentials = credentials_env() if address else {}
    ray.init(
        address=address or "local",
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=True,
        logging_level="WARNING",
        runtime_env={"env_vars": credentials} if credentials else None,
    )


def check_credentials(tracking_uri: str) -> None:
    """:class:`SweepError` on ``tracking_uri`` (one line naming the variable) when the tracking server wants
    credentials that ``MLFLOW_TRACKING_USERNAME`` / ``MLFLOW_TRACKING_PASSWORD`` do not give: before any compute."""
    from mp3rl.platform.tracking_server import credentials_problem

    problem = credentials_problem(tracking_uri)
    if problem is not None:
        raise SweepError("tracking_uri", problem)


def _node_cpus() -> list[float]:
    """CPUs of each alive node of the cluster the sweep will run on. A local Ray that is not started yet is not
    started for this: its CPUs are this machine's, as Ray itself counts them (cgroup limits included)."""
    import ray

    if not ray.is_initialized() and not os.environ.get("RAY_ADDRESS"):
        try:  # Ray's own count (cgroup limits included); Ray has no public API for it
            from ray._private.utils import get_num_cpus
        except ImportError:  # pragma: no cover - Ray moved it
            return [float(os.cpu_count() or 1)]
        return [float(get_num_cpus())]
    init_ray()
    return [float(node["Resources"].get("CPU", 0.0)) for node in ray.nodes() if node.get("Alive")]


def check_cluster_fits(sweep: ValidatedSweep, node_cpus: list[float] | None = None) -> None:
    """Refuse a sweep whose trials can never be placed on the cluster (Tune would wait for them forever):
    :class:`SweepError` on ``resources`` with the numbers. ``node_cpus``: CPUs per node, default the cluster's."""
    res = sweep.spec.resources
    nodes = sorted(_node_cpus() if node_cpus is None else node_cpus, reverse=True)
    total, largest = sum(nodes), (nodes[0] if nodes else 0.0)
    need = res.cpus_per_trial
    parts = (
        f"driver_cpus {res.driver_cpus:g} + learner_cpus {res.learner_cpus:g} + rollout_actors "
        f"{res.rollout_actors} x cpus_per_actor {res.cpus_per_actor:g}"
    )
    where = f"the Ray cluster has {total:g} CPUs" + (
        f" on {len(nodes)} nodes (largest {largest:g})" if len(nodes) > 1 else ""
    )
    if need > total + 1e-9:
        raise SweepError(
            "resources",
            f"one trial needs {need:g} CPUs ({parts}) but {where}; lower the trial's resources or add nodes",
        )
    bundle = max(float(res.driver_cpus), float(res.learner_cpus), float(res.cpus_per_actor))
    if bundle > largest + 1e-9:
        raise SweepError("resources", f"a {bundle:g}-CPU actor of the trial fits on no node: {where}")
    if res.placement_strategy == "STRICT_PACK" and need > largest + 1e-9:
        raise SweepError(
            "resources.placement_strategy",
            f"STRICT_PACK puts the whole trial ({need:g} CPUs: {parts}) on one node but {where}",
        )
    bundles = 1 + res.rollout_actors + (1 if res.driver_cpus > 0 else 0)
    if res.placement_strategy == "STRICT_SPREAD" and bundles > len(nodes):
        raise SweepError(
            "resources.placement_strategy",
            f"STRICT_SPREAD puts each of the trial's {bundles} actors on "
            f"its own node but the Ray cluster has {len(nodes)} node(s)",
        )


def tune_config_of(sweep: ValidatedSweep, tracking_uri: str) -> dict[str, Any]:
    """The Tune config of the sweep's trials (what :class:`TrialTrainable` reads), with ``trials``: every trial as a
    dict (the caller grid-searches over them as ``trial``)."""
    from mp3rl.platform.trial import TrialSettings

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

    from mp3rl.platform.trial import bundles_for

    spec = sweep.spec
    resources = tune.PlacementGroupFactory(bundles_for(spec.resources), strategy=spec.resources.placement_strategy)
    trainable = tune.with_resources(_make_trainable(), resources)
    run_config = tune.RunConfig(
        name=spec.name,
        storage_path=str(Path(spec.storage_path).resolve()),
        verbose=0,
        failure_config=tune.FailureConfig(max_failures=spec.failure.max_failures),
        checkpoint_config=tune.CheckpointConfig(
            num_to_keep=spec.checkpoint.keep, checkpoint_frequency=spec.checkpoint.every, checkpoint_at_end=True
        ),
        callbacks=[
            _progress_callback(
                spec.name, len(sweep.trials), {t.trial_id: (t.label, t.budget_env_steps) for t in sweep.trials}
            ),
            _memory_trim_callback(),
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
