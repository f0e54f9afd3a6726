"""One MLflow run's metric writes, made by a thread of their own so that a trial's training loop never waits on
the tracking server.

:class:`BackgroundWriter` takes metric batches (:meth:`~BackgroundWriter.submit`) and writes them with
``client.log_batch`` in the order they were handed over. What is waiting when the thread is free is merged into as
few calls as MLflow's batch limit allows (:data:`MAX_METRICS_PER_CALL` metrics per ``log_batch``), so the writes keep
up with any iteration rate above ``metrics per iteration / 1000`` calls per round trip, however slow the server
answers: with 40 metrics an iteration and a server that takes 1 s per call, 25 iterations a second.

Calls are at least ``min_interval_s`` apart (:data:`DEFAULT_MIN_INTERVAL_S`): what is handed over in between is sent
as one call when the interval ends, a call fills up (:data:`MAX_METRICS_PER_CALL`) or a :meth:`~BackgroundWriter.flush`
asks for it. A server's cost is mostly per call (request, transaction, the run's latest-metric rows), so a run that
iterates every second costs the server a fifth of the calls; the price is a dashboard that is up to
``min_interval_s`` behind the trial. A flush (the run's end, a tag that must follow the metrics) never waits for
the interval.

Guarantees:

* **order** - the thread is the run's only metric writer and sends batches in the order they were submitted; a
  merged call holds consecutive batches only;
* **bounded memory, never a drop** - at most ``max_pending`` batches wait; :meth:`submit` then blocks until the
  thread has written one (back-pressure on the training loop instead of unbounded growth or a lost batch);
* **durable on demand** - :meth:`flush` returns once everything submitted is acknowledged by the store (at the
  run's end); :meth:`unacknowledged` returns what is not, so that a checkpoint can carry it instead of waiting;
* **nothing half-written** - a call that fails past the client's retry budget (:mod:`.mlflow_retry`) stops the
  writer: the batches behind it are discarded, so the run holds a prefix of what was submitted, and every later
  :meth:`submit` / :meth:`flush` raises one :class:`TrackingWriteError` that names the run, the steps that did not
  reach the store and the cause.

The thread exists only while batches wait: it ends when it has written everything, and the next :meth:`submit`
starts a new one, so a run that is dropped without :meth:`close` leaves no thread behind.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Sequence
from typing import Any

#: MLflow's limit on the metrics of one ``log_batch`` call (``MAX_METRICS_PER_BATCH`` of mlflow.utils.validation).
MAX_METRICS_PER_CALL = 1000
#: Batches (iterations' metrics) that may wait before :meth:`BackgroundWriter.submit` blocks: minutes of a trial's
#: iterations, a few MiB of Metric objects.
DEFAULT_MAX_PENDING = 256
#: Seconds between the starts of two calls of one run's writer (0: each call as soon as the previous one is answered).
DEFAULT_MIN_INTERVAL_S = 5.0


class TrackingWriteError(RuntimeError):
    """A metric write failed for good (the server stayed down past the retry budget, or it refused the batch); the
    message names the run, the steps that are not in the store, and the cause."""


class BackgroundWriter:
    """The metric writes of run ``run_id`` through ``client`` (an ``MlflowClient`` or the platform's
    :class:`~mp3rl.platform.mlflow_retry.RetryingClient`), in a thread.

    Args:
        client: anything with ``log_batch(run_id, metrics=[mlflow.entities.Metric])``.
        run_id: the MLflow run.
        max_pending: batches that may wait before :meth:`submit` blocks (>= 1).
        min_interval_s: seconds between the starts of two calls (>= 0), unless a flush or a full call ends the wait.
    """

    def __init__(
        self,
        client: Any,
        run_id: str,
        max_pending: int = DEFAULT_MAX_PENDING,
        min_interval_s: float = DEFAULT_MIN_INTERVAL_S,
    ):
        if max_pending < 1:
            raise ValueError(f"max_pending: expected >= 1 batches, got {max_pending}")
        if not min_interval_s >= 0:
            raise ValueError(f"min_interval_s: expected >= 0 seconds, got {min_interval_s}")
        self.client, self.run_id, self.max_pending = client, run_id, max_pending
        self.min_interval_s = float(min_interval_s)
        self._cond = threading.Condition()
        self._waiting: collections.deque[list[Any]] = collections.deque()
        self._waiting_metrics = 0  # metrics in self._waiting
        self._in_flight = 0  # batches taken by the thread and not yet acknowledged
        self._in_flight_metrics: list[Any] = []  # their metrics, in order
        self._flushes = 0  # callers inside flush(): the thread sends without waiting for the interval
        self._next_call = 0.0  # time.monotonic() before which the thread does not start a call
        self._thread: threading.Thread | None = None
        self._error: TrackingWriteError | None = None
        self.calls = 0  # log_batch calls made (merged batches count once)
        self.written = 0  # batches acknowledged by the store

    # ---------------------------------------------------------------------------------------- the caller's side

    def submit(self, metrics: Sequence[Any]) -> None:
        """Hand over one batch (``mlflow.entities.Metric`` objects, at most :data:`MAX_METRICS_PER_CALL`); returns
        at once unless ``max_pending`` batches wait (then when one is written). Raises :class:`TrackingWriteError`
        if an earlier write failed for good."""
        if len(metrics) > MAX_METRICS_PER_CALL:
            raise ValueError(f"metrics: at most {MAX_METRICS_PER_CALL} per batch, got {len(metrics)}")
        if not metrics:
            return
        with self._cond:
            while self._error is None and len(self._waiting) >= self.max_pending:
                self._cond.wait()
            self._raise_if_failed()
            self._waiting.append(list(metrics))
            self._waiting_metrics += len(metrics)
            if self._waiting_metrics >= MAX_METRICS_PER_CALL:
                self._cond.notify_all()  # a full call need not wait for the interval
            if self._thread is None:
                self._thread = threading.Thread(
                    target=self._drain, name=f"mlflow-writer-{self.run_id[:8]}", daemon=True
                )
                self._thread.start()

    def flush(self, timeout_s: float | None = None) -> None:
        """Wait until every submitted batch is in the store. Raises :class:`TrackingWriteError` if a write failed
        for good, :class:`TimeoutError` after ``timeout_s`` seconds (None: no limit; the client's retry budget bounds
        the wait)."""
        with self._cond:
            self._flushes += 1
            self._cond.notify_all()  # end the thread's wait for the interval
            try:
                done = self._cond.wait_for(
                    lambda: self._error is not None or not (self._waiting or self._in_flight), timeout_s
                )
            finally:
                self._flushes -= 1
            self._raise_if_failed()
            if not done:
                raise TimeoutError(
                    f"MLflow run {self.run_id}: {len(self._waiting) + self._in_flight} metric batches still unwritten "
                    f"after {timeout_s:g} s"
                )

    @property
    def pending(self) -> int:
        """Batches submitted and not yet acknowledged."""
        with self._cond:
            return len(self._waiting) + self._in_flight

    def unacknowledged(self) -> list[Any]:
        """Every metric submitted and not yet acknowledged by the store, in submission order: the call in flight's,
        then the waiting batches'. The store holds a prefix of what was submitted, so it and this list together are
        everything (a checkpoint that carries the list needs no flush). Raises :class:`TrackingWriteError` if a write
        failed for good."""
        with self._cond:
            self._raise_if_failed()
            return [*self._in_flight_metrics, *(m for batch in self._waiting for m in batch)]

    @property
    def error(self) -> TrackingWriteError | None:
        """The write failure that stopped the writer (None while it works)."""
        return self._error

    def close(self) -> None:
        """:meth:`flush`, then wait for the thread to end."""
        self.flush()
        with self._cond:
            thread = self._thread
        if thread is not None:
            thread.join()

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            raise self._error

    # ------------------------------------------------------------------------------------------- the thread

    def _take(self) -> list[Any]:
        """Consecutive waiting batches, merged up to the per-call limit (called with the lock held)."""
        merged: list[Any] = []
        while self._waiting and len(merged) + len(self._waiting[0]) <= MAX_METRICS_PER_CALL:
            batch = self._waiting.popleft()
            merged.extend(batch)
            self._waiting_metrics -= len(batch)
            self._in_flight += 1
        self._in_flight_metrics = merged
        return merged

    def _wait_for_interval(self) -> None:
        """Until ``min_interval_s`` after the previous call's start, a flush, or a full call (lock held)."""
        while not (self._flushes or self._waiting_metrics >= MAX_METRICS_PER_CALL):
            left = self._next_call - time.monotonic()
            if left <= 0:
                return
            self._cond.wait(left)

    def _drain(self) -> None:
        while True:
            with self._cond:
                if self._waiting:
                    self._wait_for_interval()
                metrics = self._take()
                if not metrics:
                    self._thread = None  # a later submit starts a new thread
                    return
                self._cond.notify_all()  # room in the queue for a blocked submit
                self._next_call = time.monotonic() + self.min_interval_s
            try:
                self.client.log_batch(self.run_id, metrics=metrics)
            except Exception as err:  # the client has retried what a retry can cure: this write failed for good
                with self._cond:
                    lost = [m.step for m in metrics] + [m.step for batch in self._waiting for m in batch]
                    self._error = TrackingWriteError(
                        f"MLflow run {self.run_id}: writing metrics failed for good, env steps {min(lost)}-{max(lost)} "
                        f"did not reach the store: {type(err).__name__}: {err}"
                    )
                    self._error.__cause__ = err
                    self._waiting.clear()
                    self._waiting_metrics = 0
                    self._in_flight = 0
                    self._in_flight_metrics = []
                    self._thread = None
                    self._cond.notify_all()
                return
            with self._cond:
                self.calls += 1
                self.written += self._in_flight
                self._in_flight = 0
                self._in_flight_metrics = []
                self._cond.notify_all()
