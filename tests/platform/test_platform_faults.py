"""Faults under Tune: retry from checkpoint, retries used up (FAILED in MLflow), NaN, dead driver + resume."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from platform_helpers import (
    assert_clean_steps,
    mlflow_client,
    runs_by_label,
    step_history,
    sweep_doc,
    train_args,
    write_sweep,
)

from mp3rl.platform import cli

PER_ITERATION = 20  # num_samples 20 on 2 envs: 10 decisions x 2 envs x 1 env step


def test_retry_from_checkpoint_and_failed_runs(ray_address, workdir):
    marker = workdir / "markers"
    doc = sweep_doc(
        "faults",
        [
            {
                "algorithm": "test-linear",
                "label": "flaky",
                "overrides": {
                    "num_samples": 20,
                    "fail_at_update": 3,
                    "fail_times": 1,
                    "fail_marker_dir": str(marker / "a"),
                },
            },
            {
                "algorithm": "test-linear",
                "label": "broken",
                "overrides": {
                    "num_samples": 20,
                    "fail_at_update": 3,
                    "fail_times": 99,
                    "fail_marker_dir": str(marker / "b"),
                },
            },
            {"algorithm": "test-linear", "label": "nan", "overrides": {"num_samples": 20, "nan_at_update": 2}},
        ],
        env_steps=6 * PER_ITERATION,
        max_failures=1,
    )
    code = cli.main(["sweep", str(write_sweep(workdir, doc))])
    assert code == 1  # two trials failed for good
    _assert_tune_params_hold_the_settings(workdir / "runs" / "faults", doc)

    client = mlflow_client(workdir)
    runs = runs_by_label(client, "faults")
    assert {k: len(v) for k, v in runs.items()} == {"flaky": 1, "broken": 1, "nan": 1}  # retries reuse the run

    flaky = runs["flaky"][0]
    assert flaky.info.status == "FINISHED"
    assert flaky.data.tags["mp3rl.failures"] == "1"
    assert "mp3rl.error" not in flaky.data.tags
    assert flaky.data.tags["mp3rl.restored_iteration"] == "2"  # the checkpoint before the failing update 3
    assert len(list((marker / "a").glob("failed-*"))) == 1
    assert_clean_steps(step_history(client, flaky.info.run_id), PER_ITERATION)
    assert step_history(client, flaky.info.run_id)[-1] == 6 * PER_ITERATION
    # the retried run's algorithm continued from the checkpoint: its update counter has no restart in it
    updates = client.get_metric_history(flaky.info.run_id, "train/updates")
    assert [int(m.value) for m in sorted(updates, key=lambda m: m.step)] == [1, 2, 3, 4, 5, 6]

    broken = runs["broken"][0]
    assert broken.info.status == "FAILED"
    assert "injected failure at update 3" in broken.data.tags["mp3rl.error"]
    assert broken.data.tags["mp3rl.failures"] == "2"  # first try + one retry (max_failures=1)
    assert broken.data.tags["mp3rl.restored_iteration"] == "2"
    assert_clean_steps(step_history(client, broken.info.run_id), PER_ITERATION)

    nan = runs["nan"][0]
    assert nan.info.status == "FAILED"
    assert "non-finite update metrics ['loss/policy']" in nan.data.tags["mp3rl.error"]


def _assert_tune_params_hold_the_settings(run_dir: Path, doc: dict) -> None:
    """Every trial's Tune config (params.json, and params.pkl: what the trainables and their retries received
    through Ray) holds the sweep's settings, which validate back into the same TrialSettings."""
    import json

    import cloudpickle

    from mp3rl.platform.sweep_spec import validate_sweep
    from mp3rl.platform.trial_loop import TrialSettings

    expected = TrialSettings.of(validate_sweep(doc).spec)
    trial_dirs = sorted(p.parent for p in run_dir.glob("*/params.pkl"))
    assert len(trial_dirs) == 3, sorted(p.name for p in run_dir.iterdir())
    for trial_dir in trial_dirs:
        pickled = cloudpickle.loads((trial_dir / "params.pkl").read_bytes())
        params = json.loads((trial_dir / "params.json").read_text())
        assert params["settings"] == pickled["settings"] and params["trial"] == pickled["trial"]
        settings = TrialSettings.from_config(params["settings"])
        assert settings == expected and settings.evaluation.every == 3 and settings.checkpoint.keep == 2


#: Seconds per env step of the trials that a test kills mid-run (1-2 s an iteration), so that such a trial is still
#: running when its progress shows in the store: a run's writer sends at most one call every 5 s, so the store shows
#: iteration 2 some 5 s after iteration 1.
SLOW_STEP_S = 0.1


def _wait_for(predicate, timeout_s: float, what: str, driver: tuple[subprocess.Popen, Path] | None = None):
    """``predicate()``'s first true value within ``timeout_s``. With ``driver`` (a background driver and its output
    file), a driver that exits first fails at once, and either failure's message ends with the driver's output."""
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        value = predicate()
        if value:
            return value
        if driver is not None and driver[0].poll() is not None:
            raise AssertionError(f"the driver exited ({driver[0].returncode}) before {what}:\n{_tail(driver[1])}")
        time.sleep(0.5)
    output = f"; the driver's output ends:\n{_tail(driver[1])}" if driver else ""
    raise AssertionError(f"timed out waiting for {what}{output}")


def _tail(log: Path) -> str:
    return log.read_text(errors="replace")[-4000:]


def _start_driver(exe: Path, sweep_file: Path, ray_address: str, log) -> subprocess.Popen:
    """``mp3rl sweep FILE`` in the background on the tests' Ray, in its own session (killed by its PID only), in the
    sweep file's folder, output to ``log``."""
    return subprocess.Popen(
        [str(exe), "sweep", str(sweep_file)],
        cwd=sweep_file.parent,
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**os.environ, "RAY_ADDRESS": ray_address},
        start_new_session=True,
    )


def test_driver_killed_then_resume(ray_address, workdir, capsys):
    """SIGKILL the sweep driver mid-sweep; `mp3rl resume` finishes it without rerunning finished trials."""
    doc = sweep_doc(
        "resumable",
        [
            {"algorithm": "test-linear", "label": "quick", "overrides": {"num_samples": 20}},
            {
                "algorithm": "test-linear",
                "label": "slow",
                "overrides": {"num_samples": 20, "step_sleep_s": SLOW_STEP_S},
            },
        ],
        env_steps=8 * PER_ITERATION,
        checkpoint_every=2,
    )
    doc["resources"]["max_concurrent_trials"] = 2
    path = write_sweep(workdir, doc)
    exe = Path(sys.executable).parent / "mp3rl"
    log = open(workdir / "driver.log", "w")
    driver = _start_driver(exe, path, ray_address, log)
    client = mlflow_client(workdir)

    def state():
        if not (workdir / "mlflow.db").exists():
            return None
        try:
            runs = runs_by_label(client, "resumable")
        except Exception:
            return None
        quick, slow = runs.get("quick", []), runs.get("slow", [])
        if (
            quick
            and quick[0].info.status == "FINISHED"
            and slow
            and slow[0].data.metrics.get("env_steps", 0) >= 2 * PER_ITERATION
        ):
            return quick[0], slow[0]
        return None

    try:
        quick, slow = _wait_for(
            state, 240, "one finished trial and one with a checkpoint", (driver, workdir / "driver.log")
        )
    finally:
        os.kill(driver.pid, signal.SIGKILL)  # the driver only, by PID
        driver.wait(timeout=30)
        log.close()
    assert client.get_run(slow.info.run_id).info.status == "RUNNING"  # the driver died under it
    quick_history = step_history(client, quick.info.run_id)
    time.sleep(2.0)  # the dead job's trial actors are being torn down by Ray
    # a driver killed while Tune copies its state into the run folder leaves a file cut short there (seen under
    # load): resume takes Ray's complete staging copy instead of letting Tune's restore fail and start over
    searcher_state = max((workdir / "runs" / "resumable").glob("basic-variant-state-*.json"))
    searcher_state.write_bytes(searcher_state.read_bytes()[:20])

    assert cli.main(["resume", "resumable"]) == 0
    # the experiment state may be cut short by the kill itself (seen on CI): then the note names both files
    repaired = re.search(r"Tune state files? (.*?) (?:was|were) cut short", capsys.readouterr().out)
    assert repaired and searcher_state.name in repaired.group(1).split(", ")
    assert not list(searcher_state.parent.glob("damaged-*"))  # repaired from Ray's copy, not set aside

    runs = runs_by_label(client, "resumable")
    assert {k: [r.info.run_id for r in v] for k, v in runs.items()} == {
        "quick": [quick.info.run_id],
        "slow": [slow.info.run_id],
    }
    assert all(r.info.status == "FINISHED" for v in runs.values() for r in v)
    assert step_history(client, quick.info.run_id) == quick_history  # not rerun: not one more metric
    slow_steps = step_history(client, slow.info.run_id)
    assert_clean_steps(slow_steps, PER_ITERATION)
    assert slow_steps[-1] == 8 * PER_ITERATION

    # the same sweep file started again continues the (finished) sweep: nothing is rerun
    assert cli.main(["sweep", str(path)]) == 0
    again = runs_by_label(client, "resumable")
    assert {k: [r.info.run_id for r in v] for k, v in again.items()} == {
        "quick": [quick.info.run_id],
        "slow": [slow.info.run_id],
    }
    assert step_history(client, slow.info.run_id) == slow_steps


def _train_args(marker: Path, *extra: str) -> list[str]:
    sets = {"num_samples": 20, "fail_at_update": 3, "fail_marker_dir": marker}
    flags = {"checkpoint_every": 2, "eval_every": 3, "eval_episodes": 4}
    return train_args(6 * PER_ITERATION, sets, **flags) + list(extra)


def test_train_rerun_continues_from_its_checkpoint(ray_address, workdir, capsys):
    """`mp3rl train` dies at update 3 (after the checkpoint of iteration 2); the same command again continues from
    that checkpoint in the same MLflow run: no update is redone, env steps strictly increase without duplicates."""
    marker = workdir / "markers"
    assert cli.main(_train_args(marker)) == 1  # the injected failure (once, counted in marker/)
    first = capsys.readouterr()
    assert "injected failure at update 3" in first.err
    names = [p.name for p in (workdir / "runs").iterdir()]
    assert len(names) == 1 and names[0].startswith("train-test-linear-mp3rl_PlatformTestLine-v0-seed0-set")

    assert cli.main(_train_args(marker)) == 0
    second = capsys.readouterr().out
    assert "continuing from checkpoint_000002 (env steps 40)" in second
    iterations = [
        int(line.split("iteration ")[1].split(",")[0]) for line in second.splitlines() if ": iteration " in line
    ]
    assert iterations == [3, 4, 5, 6]  # iterations 1-2 are not trained again

    client = mlflow_client(workdir)
    runs = runs_by_label(client, names[0])
    assert len(runs["test-linear"]) == 1  # the rerun reopened the failed run
    run = runs["test-linear"][0]
    assert run.info.status == "FINISHED" and "mp3rl.error" not in run.data.tags
    assert run.data.tags["mp3rl.restored_iteration"] == "2"
    assert_clean_steps(step_history(client, run.info.run_id), PER_ITERATION)
    assert step_history(client, run.info.run_id)[-1] == 6 * PER_ITERATION
    updates = client.get_metric_history(run.info.run_id, "train/updates")
    assert [int(m.value) for m in sorted(updates, key=lambda m: m.step)] == [1, 2, 3, 4, 5, 6]

    # a third run of the same command finds the FINISHED run and trains nothing
    assert cli.main(_train_args(marker)) == 0
    assert ": iteration " not in capsys.readouterr().out
    assert step_history(client, run.info.run_id)[-1] == 6 * PER_ITERATION


def test_train_default_name_separates_tasks_and_overrides():
    name = cli.default_train_name
    assert name("mp3", "mp3rl/BoxPushingDense-v0", 3, {}) == "train-mp3-mp3rl_BoxPushingDense-v0-seed3"
    assert name("mp3", "mp3rl/BoxPushingDense-v0", 3, {}) != name("mp3", "mp3rl/BoxPushingTemporalSparse-v0", 3, {})
    with_set = name("mp3", "mp3rl/BoxPushingDense-v0", 3, {"lr": 1e-3, "epochs": 5})
    assert with_set == name("mp3", "mp3rl/BoxPushingDense-v0", 3, {"epochs": 5, "lr": 1e-3})  # order-free
    assert with_set != name("mp3", "mp3rl/BoxPushingDense-v0", 3, {"lr": 1e-4, "epochs": 5})
    prefix = "train-mp3-mp3rl_BoxPushingDense-v0-seed3-set"
    assert with_set.startswith(prefix) and len(with_set) == len(prefix) + 8
    long = name("mp3", "x" * 200, 12, {"lr": 1})
    assert len(long) == 100 and long.startswith("train-mp3-xxx") and long[-21:-8] == "xx-seed12-set"


def test_train_no_video_turns_the_video_off_and_the_default_document_is_unchanged():
    """``--no-video`` is ``evaluation.video: false`` in the trial's sweep document; without it the document has no
    video key (the key's default, on), so a default command's document and its record stay what they were."""
    base = ["train", "--algorithm", "ppo", "--task", "mp3rl/Reacher5d-v0", "--env-steps", "16000"]
    default = cli.train_sweep_document(cli.build_parser().parse_args(base))
    off = cli.train_sweep_document(cli.build_parser().parse_args([*base, "--no-video"]))
    assert default["evaluation"] == {"every": 1, "episodes": 10}
    assert off["evaluation"] == {"every": 1, "episodes": 10, "video": False}
    from mp3rl.platform.sweep_spec import validate_sweep

    assert validate_sweep(off).spec.evaluation.video is False
    assert validate_sweep(default).spec.evaluation.video is True


def test_resume_says_in_one_line_that_trials_without_results_are_pending(ray_address, workdir):
    """Driver killed while trial 1 of 2 runs (one at a time), before Tune wrote out its result files (removed here
    to make that certain): Tune's restore logs FileNotFoundError('Could not fetch metrics ...') for it; resume says
    in one line that it is pending, and finishes both trials."""
    doc = sweep_doc(
        "pending",
        [
            {"algorithm": "test-linear", "label": name, "overrides": {"num_samples": 20, "step_sleep_s": SLOW_STEP_S}}
            for name in ("first", "second")
        ],
        env_steps=6 * PER_ITERATION,
        checkpoint_every=2,
    )
    doc["resources"]["max_concurrent_trials"] = 1
    path = write_sweep(workdir, doc)
    exe = Path(sys.executable).parent / "mp3rl"
    env = {**os.environ, "RAY_ADDRESS": ray_address}
    with open(workdir / "driver.log", "w") as log:
        driver = _start_driver(exe, path, ray_address, log)
        client = mlflow_client(workdir)

        def started():
            if not (workdir / "mlflow.db").exists():
                return None
            try:
                first = runs_by_label(client, "pending").get("first", [])
            except Exception:
                return None
            return first and first[0].data.metrics.get("env_steps", 0) >= 2 * PER_ITERATION

        try:
            _wait_for(started, 240, "the first trial's first checkpoint", (driver, workdir / "driver.log"))
        finally:
            os.kill(driver.pid, signal.SIGKILL)  # the driver only, by PID
            driver.wait(timeout=30)
    assert set(runs_by_label(client, "pending")) == {"first"}  # the second never started
    for name in ("result.json", "progress.csv"):
        for f in (workdir / "runs" / "pending").glob(f"*/{name}"):
            f.unlink()
    time.sleep(2.0)

    proc = subprocess.run(
        [str(exe), "resume", "pending"], cwd=workdir, capture_output=True, text=True, env=env, timeout=600
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "Could not fetch metrics" not in out and "FileNotFoundError" not in out, out
    assert [line for line in out.splitlines() if "pending" in line and "had no results" in line] == [
        "[pending] 1 trial (t0000) had no results written out by Tune when the driver stopped: it is pending, "
        "continuing from the last checkpoint if any (metrics are in MLflow)"
    ], out
    runs = runs_by_label(client, "pending")
    assert {k: len(v) for k, v in runs.items()} == {"first": 1, "second": 1}
    assert all(v[0].info.status == "FINISHED" for v in runs.values())
    assert_clean_steps(step_history(client, runs["first"][0].info.run_id), PER_ITERATION)


def test_unsaved_results_note_replaces_tunes_warning_only(capsys, caplog):
    """Tune's exact warning format (ray/tune/analysis/experiment_analysis.py): only an all-FileNotFoundError
    warning is replaced; any other failure is let through."""
    import logging

    from mp3rl.platform.tune_sweep import unsaved_results_note

    logger = logging.getLogger("ray.tune.analysis.experiment_analysis")
    trial = "TrialTrainable_9f314_{0:05d}"
    path = "/x/runs/s/TrialTrainable_9f314_{0:05d}_{0}_trial=trial_id_t{0:04d}_label_a_2026"
    missing = "\n".join(
        f"- {trial.format(i)}: FileNotFoundError('Could not fetch metrics for {trial.format(i)}: both "
        f"result.json and progress.csv were not found at {path.format(i)}')"
        for i in (3, 1)
    )
    with caplog.at_level(logging.WARNING, logger=logger.name), unsaved_results_note("s"):
        logger.warning(f"Failed to fetch metrics for 2 trial(s):\n{missing}")
        logger.warning("Failed to fetch metrics for 1 trial(s):\n- T_00002: JSONDecodeError('Expecting value')")
    assert [r.getMessage().splitlines()[1] for r in caplog.records] == ["- T_00002: JSONDecodeError('Expecting value')"]
    assert capsys.readouterr().out == (
        "[s] 2 trials (t0001, t0003) had no results written out by Tune when the driver "
        "stopped: pending, continuing from the last checkpoint if any (metrics are in "
        "MLflow)\n"
    )
    assert not logger.filters


def test_unreadable_checkpoint_fails_the_trial_and_the_retry_uses_the_previous_one(ray_address, workdir):
    """At update 5 (checkpoints after iterations 2 and 4, keep 2) the trial fails and its newest checkpoint is
    damaged. "truncated": the retry finds checkpoint 2 of 2 cut in half, fails with a clear error, sets it aside,
    and the next retry continues from the previous checkpoint (iteration 2) to the end. "garbage": both
    checkpoints are random bytes, the retries are used up, the run is FAILED with the checkpoint error."""
    marker, root = workdir / "markers", workdir / "runs" / "corrupt"

    def entry(label, mode):
        return {
            "algorithm": "test-linear",
            "label": label,
            "overrides": {
                "num_samples": 20,
                "fail_at_update": 5,
                "fail_times": 1,
                "fail_marker_dir": str(marker / label),
                "corrupt_checkpoints": mode,
                "checkpoint_root": str(root),
            },
        }

    doc = sweep_doc(
        "corrupt",
        [entry("truncated", "truncate-newest"), entry("garbage", "garbage-all")],
        env_steps=6 * PER_ITERATION,
        checkpoint_every=2,
        max_failures=2,
    )
    assert cli.main(["sweep", str(write_sweep(workdir, doc))]) == 1  # "garbage" failed for good

    client = mlflow_client(workdir)
    runs = {label: v for label, v in runs_by_label(client, "corrupt").items()}
    assert {k: len(v) for k, v in runs.items()} == {"truncated": 1, "garbage": 1}

    ok = runs["truncated"][0]
    assert ok.info.status == "FINISHED" and "mp3rl.error" not in ok.data.tags
    assert ok.data.tags["mp3rl.failures"] == "2"  # the injected failure, then the unreadable checkpoint
    assert ok.data.tags["mp3rl.unreadable_checkpoints"] == "checkpoint_000001"
    assert ok.data.tags["mp3rl.restored_iteration"] == "2"  # the previous checkpoint, kept by checkpoint.keep
    steps = step_history(client, ok.info.run_id)
    assert_clean_steps(steps, PER_ITERATION)
    assert steps[-1] == 6 * PER_ITERATION
    assert len(list(root.glob("*/checkpoint_000001/trial_state.pt.unreadable"))) == 1

    bad = runs["garbage"][0]
    assert bad.info.status == "FAILED"
    assert bad.data.tags["mp3rl.failures"] == "3"
    assert bad.data.tags["mp3rl.unreadable_checkpoints"] == "checkpoint_000001,checkpoint_000000"
    error = bad.data.tags["mp3rl.error"]
    assert (
        error.startswith("CheckpointError: ")
        and "checkpoint_000000/trial_state.pt is unreadable, truncated or not a checkpoint (UnpicklingError: " in error
    ), error
    assert error.endswith(
        "set aside as trial_state.pt.unreadable; a retry continues from nothing (no other readable checkpoint is kept)"
    ), error


def test_read_checkpoint_names_what_is_wrong(tmp_path):
    import numpy as np
    import pytest
    import torch

    from mp3rl.platform.checkpoints import STATE_FILE, CheckpointError, read_checkpoint

    good = {"loop": {"iteration": 3}, "run_id": "r", "trial": {"trial_id": "t0001"}, "last_metrics": {}}
    cases = {
        "missing": None,
        "truncated": "truncate",
        "garbage": np.random.default_rng(0).bytes(4096),
        "list": [1, 2],
        "keys": {"loop": {}},
        "other": {**good, "trial": {"trial_id": "t0002"}},
        "good": good,
        "finished": {"already_finished": True, "run_id": "r"},
    }
    for name, content in cases.items():
        folder = tmp_path / name
        folder.mkdir()
        if content is None:
            continue
        if isinstance(content, bytes):
            (folder / STATE_FILE).write_bytes(content)
        elif content == "truncate":
            torch.save(good, folder / STATE_FILE)
            data = (folder / STATE_FILE).read_bytes()
            (folder / STATE_FILE).write_bytes(data[: len(data) // 2])
        else:
            torch.save(content, folder / STATE_FILE)
    expected = {
        "missing": r"trial_state.pt: no such file \(not an mp3rl trial checkpoint\)",
        "truncated": r"trial_state.pt is unreadable, truncated or not a checkpoint \(RuntimeError: ",
        "garbage": r"trial_state.pt is unreadable, truncated or not a checkpoint \(UnpicklingError: ",
        "list": "holds a list, not an mp3rl trial checkpoint",
        "keys": r"is not an mp3rl trial checkpoint: keys \['last_metrics', 'run_id', 'trial'\] missing",
        "other": "belongs to trial t0002, not t0001",
    }
    for name, message in expected.items():
        with pytest.raises(CheckpointError, match=message):
            read_checkpoint(tmp_path / name, "t0001")
    assert read_checkpoint(tmp_path / "good", "t0001") == good
    assert read_checkpoint(tmp_path / "finished", "t0001")["already_finished"] is True


def test_sweep_through_an_actor_kill_a_driver_kill_and_resume_logs_the_calm_histories(ray_address, workdir, capsys):
    """The same sweep run calmly, and with a rollout actor SIGKILLed mid-trial, then its driver SIGKILLed and the
    sweep finished by `mp3rl resume`: every trial's metrics, at every step, equal the calm run's (leaving out the
    measurements of the run itself: timings, memory, restart counts)."""
    from mp3rl.analysis.run_schema import TRIAL_ID_TAG
    from mp3rl.platform.bench.chaos import trial_processes
    from mp3rl.platform.reproduce import first_difference, histories

    def doc_of(name: str) -> dict:
        doc = sweep_doc(
            name,
            [
                {"algorithm": "test-linear", "label": "quick", "overrides": {"num_samples": 20}},
                {
                    "algorithm": "test-linear",
                    "label": "slow",
                    "overrides": {"num_samples": 20, "step_sleep_s": SLOW_STEP_S},
                },
            ],
            seeds=1,
            env_steps=8 * PER_ITERATION,
            checkpoint_every=1,
            eval_every=1,
            max_failures=3,
        )
        doc["resources"]["max_concurrent_trials"] = 2
        return doc

    assert cli.main(["sweep", str(write_sweep(workdir, doc_of("calm")))]) == 0
    path = write_sweep(workdir, doc_of("chaos"))
    log = open(workdir / "driver.log", "w")
    driver = _start_driver(Path(sys.executable).parent / "mp3rl", path, ray_address, log)
    client = mlflow_client(workdir)

    def slow_running():
        try:
            runs = runs_by_label(client, "chaos").get("slow", [])
        except Exception:
            return None
        return next((r for r in runs if r.data.metrics.get("env_steps", 0) >= 2 * PER_ITERATION), None)

    try:
        _wait_for(slow_running, 240, "a slow trial past its second checkpoint", (driver, workdir / "driver.log"))
        workers = [pid for pid, kind, _ in trial_processes(ray_address) if kind == "RolloutWorker"]
        assert workers, "no rollout actor found to kill"
        os.kill(workers[0], signal.SIGKILL)
        time.sleep(1.5)  # the trial replaces it and goes on
    finally:
        os.kill(driver.pid, signal.SIGKILL)
        driver.wait(timeout=30)
        log.close()
    time.sleep(2.0)
    assert cli.main(["resume", "chaos"]) == 0

    def by_trial(sweep: str) -> dict:
        return {r.data.tags[TRIAL_ID_TAG]: r for rs in runs_by_label(client, sweep).values() for r in rs}

    calm, chaos = by_trial("calm"), by_trial("chaos")
    assert sorted(calm) == sorted(chaos) and len(calm) == 2
    assert all(r.info.status == "FINISHED" for r in chaos.values())
    for trial_id, run in calm.items():
        expected = histories(client, run.info.run_id)
        assert len(expected["env_steps"]) == 8
        assert first_difference(expected, histories(client, chaos[trial_id].info.run_id)) is None, trial_id
    restarts = [r.data.metrics.get("rollout/actor_restarts", 0) for r in chaos.values()]
    resumed = [r for r in chaos.values() if "mp3rl.restored_iteration" in r.data.tags]
    assert max(restarts) >= 1 or resumed, "neither the actor kill nor the driver kill interrupted a trial"
