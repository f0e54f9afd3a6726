"""The per-run background writer of MLflow metrics (platform/tracking_writer.py) and the tracker around it: the
training loop hands batches over without waiting, order is kept, a full queue blocks instead of dropping, flush means
"in the store", and a write that fails for good stops the trial with one clear error and a clean prefix in the run."""

from __future__ import annotations

import threading
import time

import pytest
from mlflow.entities import Metric

from mp3rl.platform.tracking_writer import MAX_METRICS_PER_CALL, BackgroundWriter, TrackingWriteError


class SlowStore:
    """A client whose ``log_batch`` takes ``delay_s`` and records each call's (step, key) list; fails on call
    number ``fail_on`` (1-based) with ``error``; waits for ``gate`` (if given) before each call."""

    def __init__(self, delay_s=0.0, fail_on=None, error=None, gate=None):
        self.delay_s, self.fail_on, self.error, self.gate = delay_s, fail_on, error, gate
        self.calls: list[list[tuple[int, str]]] = []
        self.started: list[float] = []  # time.monotonic() at each call's start
        self.attempts = 0

    def log_batch(self, run_id, metrics):
        self.started.append(time.monotonic())
        self.attempts += 1
        if self.gate is not None:
            self.gate.wait()
        time.sleep(self.delay_s)
        if self.fail_on is not None and self.attempts >= self.fail_on:
            raise self.error
        self.calls.append([(m.step, m.key) for m in metrics])


def batch(step: int, n: int = 40) -> list[Metric]:
    return [Metric(f"m{j}", float(step + j), 1000 + step, step) for j in range(n)]


def test_batches_are_handed_over_at_once_and_written_in_order_in_merged_calls():
    store = SlowStore(delay_s=0.05)
    writer = BackgroundWriter(store, "run0")
    t0 = time.perf_counter()
    for step in range(1, 101):
        writer.submit(batch(step))
    handover_s = time.perf_counter() - t0
    writer.flush()
    assert handover_s < 0.05 * 100 / 4  # the 100 hand-overs did not wait for 100 calls of 50 ms
    written = [item for call in store.calls for item in call]
    assert written == [(step, f"m{j}") for step in range(1, 101) for j in range(40)]  # all, once, in order
    assert all(len(call) <= MAX_METRICS_PER_CALL for call in store.calls)
    assert len(store.calls) < 100 / 2  # batches that waited were merged (25 of 40 metrics fit in one call)
    assert writer.pending == 0 and writer.written == 100 and writer.calls == len(store.calls)


def test_calls_keep_the_interval_unless_a_flush_or_a_full_call_asks():
    store = SlowStore()
    writer = BackgroundWriter(store, "run0", min_interval_s=0.6)
    writer.submit(batch(1))
    while writer.pending:  # the first call goes at once
        time.sleep(0.01)
    for step in (2, 3, 4):
        writer.submit(batch(step))
    while writer.pending:
        time.sleep(0.01)
    assert [sorted({s for s, _ in call}) for call in store.calls] == [[1], [2, 3, 4]]  # what waited went together
    assert store.started[1] - store.started[0] >= 0.6
    writer.submit(batch(5))  # within the interval of the last call: a flush sends it at once
    t0 = time.monotonic()
    writer.flush()
    assert time.monotonic() - t0 < 0.3 and [s for s, _ in store.calls[-1]] == [5] * 40
    t0 = time.monotonic()
    for step in range(6, 6 + MAX_METRICS_PER_CALL // 40):  # a full call goes without waiting for the interval
        writer.submit(batch(step))
    while writer.pending:
        time.sleep(0.01)
    assert time.monotonic() - t0 < 0.3 and len(store.calls[-1]) == MAX_METRICS_PER_CALL
    writer.close()
    with pytest.raises(ValueError, match="min_interval_s"):
        BackgroundWriter(store, "r", min_interval_s=-1)


def test_a_full_queue_blocks_the_caller_and_drops_nothing():
    gate = threading.Event()
    store = SlowStore(gate=gate)
    writer = BackgroundWriter(store, "run0", max_pending=2)
    for step in (1, 2, 3):  # 1 is taken by the thread (blocked on the gate), 2 and 3 wait
        writer.submit(batch(step, n=600))  # 600 metrics: no two batches fit one call
    third = threading.Thread(target=writer.submit, args=(batch(4, n=600),))
    third.start()
    third.join(0.3)
    assert third.is_alive(), "the fourth batch must wait for room in the queue"
    gate.set()
    third.join(10)
    assert not third.is_alive()
    writer.flush()
    assert [call[0][0] for call in store.calls] == [1, 2, 3, 4]


def test_a_failed_write_stops_the_writer_and_every_later_call_raises_the_same_error():
    gate = threading.Event()
    store = SlowStore(fail_on=2, error=RuntimeError("server gone"), gate=gate)
    writer = BackgroundWriter(store, "abcdef0123")
    writer.submit(batch(10, n=600))
    writer.submit(batch(20, n=600))  # call 2: fails
    writer.submit(batch(30, n=600))  # behind the failed one: must not be written
    gate.set()
    with pytest.raises(TrackingWriteError) as first:
        writer.flush()
    message = str(first.value)
    assert "abcdef0123" in message and "20-30" in message and "server gone" in message
    assert isinstance(first.value.__cause__, RuntimeError)
    with pytest.raises(TrackingWriteError) as again:
        writer.submit(batch(40))
    assert again.value is first.value
    assert [call[0][0] for call in store.calls] == [10]  # a prefix: nothing after the failed batch
    assert writer.pending == 0


def test_bad_arguments_are_refused_with_the_field_named():
    with pytest.raises(ValueError, match="max_pending"):
        BackgroundWriter(SlowStore(), "r", max_pending=0)
    with pytest.raises(ValueError, match="metrics: at most 1000"):
        BackgroundWriter(SlowStore(), "r").submit(batch(1, n=1001))


# ------------------------------------------------------------------------------------------- the run's tracker


def _tracker(tmp_path, **kwargs):
    from mp3rl.platform.sweep_spec import TrialSpec
    from mp3rl.platform.tracking import RunTracker

    trial = TrialSpec(
        trial_id="t0", label="ppo", algorithm="ppo", task="x", seed=0, overrides={}, grid={}, budget_env_steps=100
    )
    tracker = RunTracker(f"sqlite:///{tmp_path / 'mlflow.db'}", "writer", trial, {"lr": 0.1}, {}, **kwargs)
    tracker.start()
    return tracker


def _steps(tracker, metric="env_steps"):
    return sorted(m.step for m in tracker.client.get_metric_history(tracker.run_id, metric))


def test_tracker_calls_after_log_see_its_metrics_and_finish_writes_everything(tmp_path):
    tracker = _tracker(tmp_path)
    for step in range(10, 110, 10):
        tracker.log([(step, {"env_steps": step, "loss": 1.0 / step})])
    assert tracker.writer is not None
    tracker.set_tag("mp3rl.video", "none")  # a tag after the metrics: they are in the store before it
    assert _steps(tracker) == list(range(10, 110, 10))
    tracker.log([(110, {"env_steps": 110})])
    tracker.finish()
    run = tracker.client.get_run(tracker.run_id)
    assert run.info.status == "FINISHED" and _steps(tracker)[-1] == 110 and _steps(tracker, "loss")[-1] == 100


def test_a_server_down_past_the_retry_budget_fails_the_trial_with_one_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("MP3RL_MLFLOW_RETRY_S", "0.3")
    monkeypatch.setenv("MP3RL_MLFLOW_RETRY_BASE_S", "0.05")
    tracker = _tracker(tmp_path)
    tracker.log([(10, {"env_steps": 10})])
    tracker.flush()
    inner = tracker.client.inner
    real = inner.log_batch

    def unreachable(*args, **kwargs):
        raise ConnectionError("Connection refused")

    inner.log_batch = unreachable  # the server goes away (a transient error: retried until the budget is spent)
    tracker.log([(20, {"env_steps": 20})])
    deadline = time.monotonic() + 30
    with pytest.raises(TrackingWriteError) as failure:
        while time.monotonic() < deadline:  # the iteration loop: the error surfaces at a later hand-over
            tracker.log([(tracker.last_step + 10, {"env_steps": tracker.last_step + 10})])
            time.sleep(0.05)
    message = str(failure.value)
    assert "env steps 20-" in message and "still failing after" in message and "MP3RL_MLFLOW_RETRY_S" in message
    inner.log_batch = real  # the trial's failure is recorded once the store answers again
    tracker.fail(f"{type(failure.value).__name__}: {failure.value}")
    run = tracker.client.get_run(tracker.run_id)
    assert run.info.status == "FAILED" and run.data.tags["mp3rl.error"].startswith("TrackingWriteError: ")
    assert run.data.tags["mp3rl.failures"] == "1"
    assert _steps(tracker) == [10]  # nothing half-written: the steps before the failed batch only


def test_a_synchronous_tracker_writes_before_log_returns(tmp_path):
    tracker = _tracker(tmp_path, background=False)
    tracker.log([(10, {"env_steps": 10})])
    assert tracker.writer is None and _steps(tracker) == [10]


def test_a_checkpoint_carries_the_unwritten_records_and_a_restore_writes_each_step_once(tmp_path):
    """A checkpoint does not wait for the server: the store holds a prefix of the records, the checkpoint the rest
    (``unwritten_records``); the next attempt logs them and the run ends with every step exactly once."""
    tracker = _tracker(tmp_path, write_interval_s=0.0)
    tracker.log([(10, {"env_steps": 10, "loss": 0.1})])
    tracker.flush()  # step 10 is in the store
    inner = tracker.client.inner
    real, gate, landed = inner.log_batch, threading.Event(), []

    def lost_with_the_process(run_id, metrics=(), **kwargs):  # the attempt dies with this call in flight
        gate.wait()
        landed.append(sorted({m.step for m in metrics}))
        if metrics and metrics[0].step == 20:
            return real(run_id, metrics=metrics[:2], **kwargs)  # step 20 reached the store, the rest did not
        return None

    inner.log_batch = lost_with_the_process
    for step in (20, 30, 40):
        tracker.log([(step, {"env_steps": step, "loss": step / 100})])
    carried = tracker.unwritten_records()
    assert carried == [(s, {"env_steps": float(s), "loss": s / 100}) for s in (20, 30, 40)]  # in order, all
    gate.set()
    tracker.flush()
    inner.log_batch = real

    restored = _tracker(tmp_path)  # the next attempt: the same run, its last step read from the store
    assert restored.run_id == tracker.run_id and restored.last_step == 20
    assert restored.log(carried) == 2  # 30 and 40: the store lacks them; 20 is dropped
    restored.finish()
    assert _steps(restored) == [10, 20, 30, 40] and _steps(restored, "loss") == [10, 20, 30, 40]
    assert landed and restored.unwritten_records() == []


def test_closing_a_tracker_writes_what_waits_and_leaves_no_writer_thread(tmp_path):
    """A session's end (whatever ended it) ends its writer: no thread keeps writing this attempt's records while a
    later attempt of the trial in the same process logs the same steps."""
    tracker = _tracker(tmp_path)  # the platform's interval: the second record waits for it
    tracker.log([(10, {"env_steps": 10})])
    tracker.log([(20, {"env_steps": 20})])
    tracker.close()
    assert tracker.writer is None and _steps(tracker) == [10, 20]
    assert not [t for t in threading.enumerate() if t.name.startswith(f"mlflow-writer-{tracker.run_id[:8]}")]
    assert tracker.client.get_run(tracker.run_id).info.status == "RUNNING"  # the status is the caller's to set
