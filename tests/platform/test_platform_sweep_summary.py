"""The end-of-sweep summary: an interrupted sweep (Ctrl-C makes Tune return without errors) is not reported as
finished, and ``mp3rl sweep|resume`` exit non-zero for it."""

from __future__ import annotations

from ray.tune import Result

from mp3rl.platform.tune_sweep import _summarise, exit_code, summary_line


def _result(done: bool | None, error: Exception | None = None) -> Result:
    metrics = {} if done is None else {"env_steps": 100, "done": done}
    return Result(metrics=metrics, checkpoint=None, error=error, path="/nowhere")


def test_complete_sweep():
    summary = _summarise([_result(True), _result(True)])
    assert summary == {"finished": 2, "failed": 0}
    assert exit_code(summary) == 0
    assert summary_line("s", summary, 2) == "[s] finished 2, failed 0 of 2"


def test_interrupted_sweep_is_not_finished():
    # one trial at its budget, one stopped mid-way, one never started (no result at all)
    summary = _summarise([_result(True), _result(False), _result(None)])
    assert summary == {"finished": 1, "failed": 0, "unfinished": 2}
    assert exit_code(summary) == 130
    line = summary_line("s", summary, 3)
    assert line.startswith("[s] finished 1, failed 0 of 3; 2 unfinished") and "mp3rl resume s" in line


def test_a_failure_wins_over_interruption():
    summary = _summarise([_result(False, RuntimeError("boom")), _result(False)])
    assert summary == {"finished": 0, "failed": 1, "unfinished": 1}
    assert exit_code(summary) == 1
