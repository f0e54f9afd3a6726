"""The MLflow retry layer (``platform/mlflow_retry.py``): which errors are retried, the backoff, the bound, and that a
repeated ``create_run`` never makes a second run. The end-to-end case (a tracking server restarted under a running
sweep) is in ``test_platform_postgres.py`` (``full``)."""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
from pathlib import Path

import pytest
from mlflow.exceptions import MlflowException
from mlflow.protos.databricks_pb2 import INVALID_PARAMETER_VALUE
from mlflow.tracking import MlflowClient

from mp3rl.platform.mlflow_retry import RetriesExhausted, RetryingClient, RetryPolicy, call_with_retry, is_transient


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """One SQLite store for the module (creating one runs MLflow's migrations: seconds), in /dev/shm where there is
    one (no fsync per call)."""
    shm = Path("/dev/shm")
    folder = (
        Path(tempfile.mkdtemp(prefix="mp3rl-retry-", dir=shm))
        if shm.is_dir() and os.access(shm, os.W_OK)
        else tmp_path_factory.mktemp("retry")
    )
    try:
        yield MlflowClient(f"sqlite:///{folder / 'mlflow.db'}")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _unreachable_error(monkeypatch) -> Exception:
    """The real exception MLflow raises when nothing listens at the tracking URI (its own retries off)."""
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(MlflowException) as info:
        MlflowClient(f"http://127.0.0.1:{port}").get_experiment_by_name("x")
    return info.value


def test_transient_and_permanent_errors_are_told_apart(monkeypatch, store):
    assert is_transient(_unreachable_error(monkeypatch))
    client = store
    with pytest.raises(MlflowException) as missing:
        client.get_run("0" * 32)
    assert not is_transient(missing.value)  # RESOURCE_DOES_NOT_EXIST: repeating cannot help
    exp = client.create_experiment("e")
    with pytest.raises(MlflowException) as duplicate:
        client.create_experiment("e")
    assert not is_transient(duplicate.value)
    with pytest.raises(MlflowException) as bad:
        client.log_param(client.create_run(exp).info.run_id, "", "v")
    assert not is_transient(bad.value)
    assert not is_transient(ValueError("bad input"))


def test_backoff_doubles_up_to_the_cap_and_gives_up_after_the_bound(monkeypatch):
    error = _unreachable_error(monkeypatch)
    calls, waits = [], []

    def flaky():
        calls.append(1)
        if len(calls) <= 4:
            raise error
        return "ok"

    policy = RetryPolicy(total_s=60.0, base_s=1.0, max_s=3.0)
    assert call_with_retry(flaky, "get_run", policy, sleep=waits.append) == "ok"
    assert len(calls) == 5
    expected = [1.0, 2.0, 3.0, 3.0]  # 1, 2, 4 -> capped at 3
    assert all(e <= w <= 1.25 * e for w, e in zip(waits, expected, strict=True)), waits

    def always():
        raise error

    with pytest.raises(RetriesExhausted, match=r"MLflow log_batch: still failing after \d+ attempts"):
        # waits are not really slept here, so the bound is reached by a tiny total_s
        call_with_retry(always, "log_batch", RetryPolicy(total_s=0.5, base_s=1.0, max_s=1.0), sleep=lambda s: None)

    permanent = []

    def bad():
        permanent.append(1)
        raise MlflowException("bad", error_code=INVALID_PARAMETER_VALUE)

    with pytest.raises(MlflowException, match="bad"):
        call_with_retry(bad, "log_param", policy, sleep=waits.append)
    assert len(permanent) == 1  # not repeated


def test_policy_from_environment_names_a_bad_value(monkeypatch):
    monkeypatch.setenv("MP3RL_MLFLOW_RETRY_S", "12")
    monkeypatch.setenv("MP3RL_MLFLOW_RETRY_BASE_S", "0.5")
    assert RetryPolicy.from_env() == RetryPolicy(12.0, 0.5, 30.0)
    monkeypatch.setenv("MP3RL_MLFLOW_RETRY_MAX_S", "soon")
    with pytest.raises(ValueError, match="MP3RL_MLFLOW_RETRY_MAX_S"):
        RetryPolicy.from_env()


class _LostAnswer:
    """An MlflowClient whose named call is carried out and then fails as if the answer was lost on the way back
    (the server did the work, the connection broke): what a server restart in mid-request does."""

    def __init__(self, inner: MlflowClient, name: str, error: Exception, times: int = 1):
        self.inner, self.name, self.error, self.left = inner, name, error, times

    def __getattr__(self, attr):
        target = getattr(self.inner, attr)
        if attr != self.name:
            return target

        def call(*args, **kwargs):
            result = target(*args, **kwargs)
            if self.left > 0:
                self.left -= 1
                raise self.error
            return result

        return call


def test_a_repeated_create_run_returns_the_run_the_lost_attempt_made(monkeypatch, store):
    monkeypatch.setenv("MP3RL_MLFLOW_RETRY_BASE_S", "0.01")
    error = _unreachable_error(monkeypatch)
    inner = store
    exp = inner.create_experiment("sweep")
    client = RetryingClient(_LostAnswer(inner, "create_run", error))
    run = client.create_run(exp, tags={"mp3rl.trial_id": "t1"}, run_name="a/b/seed0")
    runs = inner.search_runs([exp])
    assert [r.info.run_id for r in runs] == [run.info.run_id]  # one run, the one the lost attempt created
    assert run.data.tags["mp3rl.trial_id"] == "t1"

    # create_experiment and delete_tag after a lost answer: "already exists" / "does not exist" mean done
    client = RetryingClient(_LostAnswer(inner, "create_experiment", error))
    new_id = client.create_experiment("other")
    assert inner.get_experiment_by_name("other").experiment_id == new_id
    inner.set_tag(run.info.run_id, "mp3rl.error", "x")
    RetryingClient(_LostAnswer(inner, "delete_tag", error)).delete_tag(run.info.run_id, "mp3rl.error")
    assert "mp3rl.error" not in inner.get_run(run.info.run_id).data.tags


def test_a_repeated_log_batch_stores_each_metric_once(monkeypatch, store):
    from mlflow.entities import Metric

    monkeypatch.setenv("MP3RL_MLFLOW_RETRY_BASE_S", "0.01")
    error = _unreachable_error(monkeypatch)
    inner = store
    run_id = inner.create_run(inner.create_experiment("log_batch")).info.run_id
    metrics = [Metric("env_steps", float(s), 1000, s) for s in (10, 20)]
    RetryingClient(_LostAnswer(inner, "log_batch", error, times=2)).log_batch(run_id, metrics=metrics)
    history = inner.get_metric_history(run_id, "env_steps")
    assert sorted(m.step for m in history) == [10, 20]


def _pool_exhausted_answer() -> bytes:
    """The body ``mlflow server`` answers (HTTP 400) when its SQLAlchemy pool runs dry: SQLAlchemy's own
    ``TimeoutError``, wrapped as MLflow's session maker wraps every non-operational SQLAlchemy error."""
    import sqlite3

    import sqlalchemy.exc
    import sqlalchemy.pool
    from mlflow.protos.databricks_pb2 import BAD_REQUEST

    pool = sqlalchemy.pool.QueuePool(lambda: sqlite3.connect(":memory:"), pool_size=1, max_overflow=0, timeout=0.01)
    held = pool.connect()  # the only connection, taken
    try:
        with pytest.raises(sqlalchemy.exc.TimeoutError) as info:
            pool.connect()
    finally:
        held.close()
        pool.dispose()
    return MlflowException(message=info.value, error_code=BAD_REQUEST).serialize_as_json().encode()


def test_a_server_whose_connection_pool_ran_dry_is_waited_for(monkeypatch):
    """'QueuePool limit ... reached' comes as 400 BAD_REQUEST, though the request never ran: it is repeated (the
    call succeeds once the server has a connection again); a real bad request is still raised at once."""
    import http.server
    import json
    import threading

    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    dry = _pool_exhausted_answer()
    assert b"QueuePool limit" in dry and b"BAD_REQUEST" in dry
    bad = MlflowException("Invalid value", error_code=INVALID_PARAMETER_VALUE).serialize_as_json().encode()
    seen: list[str] = []
    answers = {"dry": 2}

    class Handler(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args):
            pass

        def do_GET(self):
            seen.append(self.path)
            if "bad-name" in self.path:
                status, body = 400, bad
            elif answers["dry"] > 0:
                answers["dry"] -= 1
                status, body = 400, dry
            else:
                experiment = {"experiment_id": "7", "name": "x", "lifecycle_stage": "active"}
                status, body = 200, json.dumps({"experiment": experiment}).encode()
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        uri = f"http://127.0.0.1:{server.server_address[1]}"
        client = RetryingClient(MlflowClient(uri), RetryPolicy(total_s=30.0, base_s=0.01, max_s=0.05))
        assert client.get_experiment_by_name("x").experiment_id == "7"
        assert len(seen) == 3  # two dry answers, then the real one
        with pytest.raises(MlflowException, match="Invalid value"):
            client.get_experiment_by_name("bad-name")
        assert len(seen) == 4  # not repeated
    finally:
        server.shutdown()
        server.server_close()
