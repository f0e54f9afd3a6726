"""Tune state files cut short by a killed driver: repaired before ``Tuner.restore`` (no Ray cluster needed).

Tune's own readers (``_find_newest_experiment_checkpoint``, ``_load_newest_checkpoint``) decide what a restore would
load, so the tests ask them, not our code."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import pytest
import ray.cloudpickle as cloudpickle
from ray.tune.execution.experiment_state import _find_newest_experiment_checkpoint
from ray.tune.utils.util import _load_newest_checkpoint

from mp3rl.platform import tune_state
from mp3rl.platform.sweep_spec import SweepError

OLD, NEW = "2026-12-15_10-00-00", "2026-12-15_11-00-00"


def _write(path: Path, state: dict) -> None:
    """Written as Tune writes it: the experiment state as JSON, the searcher state as a cloudpickle."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.name.startswith("experiment_state-"):
        path.write_text(json.dumps(state))
    else:
        path.write_bytes(cloudpickle.dumps(state))


def _cut_short(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _run_dir(tmp_path: Path, sessions=(OLD, NEW)) -> Path:
    run_dir = tmp_path / "runs" / "sweepname"
    for s in sessions:
        _write(run_dir / f"experiment_state-{s}.json", {"trials": s})
        _write(run_dir / f"basic-variant-state-{s}.json", {"searcher": s})
    (run_dir / "tuner.pkl").write_bytes(b"x")
    return run_dir


def _what_tune_loads(run_dir: Path) -> tuple[str, dict | None]:
    newest = _find_newest_experiment_checkpoint(str(run_dir))
    searcher = _load_newest_checkpoint(str(run_dir), tune_state.SEARCHER_PATTERN)
    return Path(newest).name, searcher


def test_intact_state_is_left_alone(tmp_path):
    run_dir = _run_dir(tmp_path)
    before = sorted(p.name for p in run_dir.iterdir())
    assert tune_state.repair_before_restore(run_dir, roots=[tmp_path / "ray"]) == []
    assert sorted(p.name for p in run_dir.iterdir()) == before
    assert _what_tune_loads(run_dir) == (f"experiment_state-{NEW}.json", {"searcher": NEW})


def _stage(tmp_path: Path, sweep: str, job: str, states: dict[str, dict]) -> Path:
    staged = tmp_path / "ray" / "session_2026" / "artifacts" / job / sweep / "driver_artifacts"
    for name, state in states.items():
        _write(staged / name, state)
    return staged


def _stage_newest_pair(tmp_path: Path) -> Path:
    """Ray's complete staging copy of the newest session's pair (each file marked ``"staged": True``)."""
    return _stage(
        tmp_path,
        "sweepname",
        "job1",
        {
            f"experiment_state-{NEW}.json": {"trials": NEW, "staged": True},
            f"basic-variant-state-{NEW}.json": {"searcher": NEW, "staged": True},
        },
    )


def test_damaged_file_is_replaced_with_its_pair_from_rays_staging_copy(tmp_path):
    run_dir = _run_dir(tmp_path)
    staged = _stage_newest_pair(tmp_path)
    _cut_short(run_dir / f"basic-variant-state-{NEW}.json")
    with pytest.raises((EOFError, pickle.UnpicklingError)):  # what Tune's restore would have met
        _load_newest_checkpoint(str(run_dir), tune_state.SEARCHER_PATTERN)

    notes = tune_state.repair_before_restore(run_dir, roots=[tmp_path / "ray"])
    assert len(notes) == 1 and "cut short" in notes[0] and str(staged) in notes[0]
    assert _what_tune_loads(run_dir) == (f"experiment_state-{NEW}.json", {"searcher": NEW, "staged": True})
    # both files of the pair come from the same snapshot: the searcher never names trials the state lacks
    staged_trials = json.loads((run_dir / f"experiment_state-{NEW}.json").read_text())
    assert staged_trials == {"trials": NEW, "staged": True}
    assert not list(run_dir.glob("damaged-*")) and not list(run_dir.glob(".repair-*"))


def test_both_files_cut_short_are_named_and_restored(tmp_path):
    # the case CI met: the kill cut the experiment state short as well as the searcher state
    run_dir = _run_dir(tmp_path)
    staged = _stage_newest_pair(tmp_path)
    _cut_short(run_dir / f"experiment_state-{NEW}.json")
    _cut_short(run_dir / f"basic-variant-state-{NEW}.json")
    notes = tune_state.repair_before_restore(run_dir, roots=[tmp_path / "ray"])
    assert notes == [
        f"Tune state files experiment_state-{NEW}.json, basic-variant-state-{NEW}.json were cut short (driver "
        f"killed while copying): the state of session {NEW} restored from Ray's complete copy in {staged}"
    ]
    assert _what_tune_loads(run_dir) == (f"experiment_state-{NEW}.json", {"searcher": NEW, "staged": True})


def test_a_staging_folder_without_the_whole_pair_is_not_used(tmp_path):
    run_dir = _run_dir(tmp_path)
    _stage(tmp_path, "sweepname", "job1", {f"basic-variant-state-{NEW}.json": {"searcher": NEW}})  # half a pair
    _cut_short(run_dir / f"basic-variant-state-{NEW}.json")
    notes = tune_state.repair_before_restore(run_dir, roots=[tmp_path / "ray"])
    assert len(notes) == 1 and "set aside" in notes[0]
    assert _what_tune_loads(run_dir) == (f"experiment_state-{OLD}.json", {"searcher": OLD})


def test_damaged_newest_pair_without_copy_falls_back_to_the_session_before(tmp_path):
    run_dir = _run_dir(tmp_path)
    _cut_short(run_dir / f"experiment_state-{NEW}.json")
    other = {f"experiment_state-{NEW}.json": {"trials": "x"}, f"basic-variant-state-{NEW}.json": {"searcher": "x"}}
    _stage(tmp_path, "othersweep", "job1", other)  # another sweep's complete pair: not used

    notes = tune_state.repair_before_restore(run_dir, roots=[tmp_path / "ray"])
    assert len(notes) == 1 and NEW in notes[0] and "set aside" in notes[0]
    # both files of the damaged session go, so the trials and the searcher come from the same session
    assert _what_tune_loads(run_dir) == (f"experiment_state-{OLD}.json", {"searcher": OLD})
    assert sorted(p.name for p in run_dir.glob("damaged-*")) == [
        f"damaged-basic-variant-state-{NEW}.json",
        f"damaged-experiment_state-{NEW}.json",
    ]


def test_no_readable_state_left_is_a_clear_error(tmp_path):
    run_dir = _run_dir(tmp_path, sessions=(NEW,))
    _cut_short(run_dir / f"basic-variant-state-{NEW}.json")
    with pytest.raises(SweepError) as err:
        tune_state.repair_before_restore(run_dir, roots=[tmp_path / "ray"])
    assert err.value.field == "NAME" and "another name" in str(err.value)
    assert _find_newest_experiment_checkpoint(str(run_dir)) is None  # Tune would not try the damaged file
