"""Bounded retries with exponential backoff around every MLflow client call of the platform.

A sweep's trials write to one tracking store for hours: a tracking server that restarts, a database that is briefly
unreachable, a busy SQLite file ("database is locked") must make a trial wait, not fail. :class:`RetryingClient`
wraps an ``MlflowClient``: each call that fails with a *transient* error (see :func:`is_transient`) is repeated after
``base_s * 2**(k-1)`` seconds (capped at ``max_s``, with up to 25 % random jitter) until it succeeds or ``total_s``
seconds have passed since the first attempt; then the last error is raised. Errors that repeating cannot fix (a bad
parameter, a missing run) are raised at once.

Two layers retry: MLflow's own HTTP client repeats a request a few times inside one call (``MLFLOW_HTTP_REQUEST_*``
environment variables; it resends a non-idempotent write such as ``CreateRun`` only when the server did not process
it), and this one repeats the whole call. Repeating a whole call is safe for the calls the platform makes:

* ``log_batch`` - the SQL store (behind a server too) drops a metric already stored with the same key, step,
  timestamp and value, and the platform logs each batch with one fixed timestamp, so a repeat stores nothing twice;
  params and tags are upserts;
* ``set_tag``, ``update_run``, ``set_terminated``, artifact uploads - overwrite with the same value;
* ``create_run`` - not idempotent: after a failed attempt, before trying again, the run is looked up by its
  ``mp3rl.trial_id`` tag, and one that an earlier attempt created after all is returned instead of a second run;
* ``create_experiment`` - an "already exists" answer after a failed attempt returns the existing experiment's id;
* ``delete_tag`` - a "does not exist" answer after a failed attempt means the earlier attempt deleted it.

Settings (environment, read at each call): ``MP3RL_MLFLOW_RETRY_S`` (``total_s``, default 600 s),
``MP3RL_MLFLOW_RETRY_BASE_S`` (default 1 s), ``MP3RL_MLFLOW_RETRY_MAX_S`` (default 30 s).
"""

from __future__ import annotations

import os
import random
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mp3rl.analysis.run_schema import TRIAL_ID_TAG

# MLflow error codes that a repeat can cure (server busy, database unreachable, rate limit, internal error while
# the database restarts); everything else (INVALID_PARAMETER_VALUE, RESOURCE_DOES_NOT_EXIST, ...) is permanent.
TRANSIENT_CODES = frozenset(
    {
        "TEMPORARILY_UNAVAILABLE",
        "INTERNAL_ERROR",
        "REQUEST_LIMIT_EXCEEDED",
        "DEADLINE_EXCEEDED",
        "SERVICE_UNDER_MAINTENANCE",
        "ABORTED",
        "UNAVAILABLE",
    }
)
TRANSIENT_TEXT = (
    "database is locked",
    "connection refused",
    "failed with exception",
    "max retries exceeded",
    "could not connect",
    "server closed the connection",
    "connection reset",
    "timed out",
    "remote end closed",
    "temporarily unavailable",
    "terminating connection",
)
#: Answers that are transient whatever their error code: the server's connection pool ran dry (SQLAlchemy's
#: ``TimeoutError``, which MLflow answers as ``400 BAD_REQUEST`` although the request was never run) or the database
#: refuses more connections for now. The request touched no data, so repeating it is safe.
TRANSIENT_ANY_CODE_TEXT = (
    "queuepool limit",
    "too many clients already",
    "remaining connection slots are reserved",
)


@dataclass(frozen=True)
class RetryPolicy:
    """``total_s``: give up this many seconds after the first attempt; ``base_s``: first wait; ``max_s``: cap on
    one wait (seconds)."""

    total_s: float = 600.0
    base_s: float = 1.0
    max_s: float = 30.0

    @classmethod
    def from_env(cls) -> RetryPolicy:
        def read(name: str, default: float) -> float:
            text = os.environ.get(name)
            if text is None or text == "":
                return default
            try:
                value = float(text)
            except ValueError:
                raise ValueError(f"{name}: expected a number of seconds, got {text!r}") from None
            if value < 0:
                raise ValueError(f"{name}: expected seconds >= 0, got {text!r}")
            return value

        return cls(
            read("MP3RL_MLFLOW_RETRY_S", cls.total_s),
            read("MP3RL_MLFLOW_RETRY_BASE_S", cls.base_s),
            read("MP3RL_MLFLOW_RETRY_MAX_S", cls.max_s),
        )

    def wait_s(self, attempt: int) -> float:
        """The wait before attempt ``attempt + 1`` (``attempt`` >= 1 failed attempts so far), without jitter."""
        return min(self.max_s, self.base_s * 2.0 ** (attempt - 1))


def _error_code(err: BaseException) -> str | None:
    code = getattr(err, "error_code", None)
    return str(code) if code is not None else None


def is_transient(err: BaseException) -> bool:
    """Whether repeating the call may succeed: connection failures, time-outs, 5xx answers, a locked or unreachable
    database, a server whose connection pool ran dry (:data:`TRANSIENT_ANY_CODE_TEXT`); not bad input, missing or
    duplicate objects, or a permission error."""
    import requests
    from mlflow.exceptions import MlflowException

    if isinstance(err, (ConnectionError, TimeoutError, requests.ConnectionError, requests.Timeout)):
        return True
    if isinstance(err, requests.HTTPError):
        status = getattr(err.response, "status_code", None)
        return status is not None and (status >= 500 or status in (408, 429))
    text = str(err).lower()
    if any(t in text for t in TRANSIENT_ANY_CODE_TEXT):
        return True
    if isinstance(err, MlflowException):
        code = _error_code(err)
        if code in TRANSIENT_CODES:
            return True
        return code is None and any(t in text for t in TRANSIENT_TEXT)
    try:
        import sqlalchemy.exc

        if isinstance(err, (sqlalchemy.exc.OperationalError, sqlalchemy.exc.InterfaceError)):
            return True
    except ImportError:  # pragma: no cover - sqlalchemy comes with mlflow
        pass
    return isinstance(err, OSError) and any(t in text for t in TRANSIENT_TEXT)


class RetriesExhausted(RuntimeError):
    """A transient error outlasted the retry budget; the message says which call, how often, for how long."""


def call_with_retry(
    fn: Callable[[], Any],
    what: str,
    policy: RetryPolicy | None = None,
    before_retry: Callable[[], tuple[bool, Any]] | None = None,
    after_transient: Callable[[BaseException], tuple[bool, Any]] | None = None,
    sleep: Callable[[float], None] = time.sleep,
) -> Any:
    """``fn()``, repeated on transient errors (see the module docstring).

    before_retry: called before each repeat; ``(True, value)`` ends the call with ``value`` (the earlier attempt
        did succeed after all, e.g. the run exists), ``(False, _)`` goes on with the repeat.
    after_transient: called with a permanent error that follows a transient one; ``(True, value)`` turns it into
        the result ``value`` (e.g. "already exists" after an attempt that did create it).
    """
    policy = policy or RetryPolicy.from_env()
    start = time.monotonic()
    attempt, had_transient = 0, False
    while True:
        attempt += 1
        try:
            return fn()
        except Exception as err:
            if not is_transient(err):
                if had_transient and after_transient is not None:
                    done, value = after_transient(err)
                    if done:
                        return value
                raise
            had_transient = True
            elapsed = time.monotonic() - start
            wait = policy.wait_s(attempt) * (1.0 + 0.25 * random.random())
            if elapsed + wait > policy.total_s:
                raise RetriesExhausted(
                    f"MLflow {what}: still failing after {attempt} attempts over {elapsed:.0f} s "
                    f"(MP3RL_MLFLOW_RETRY_S={policy.total_s:g}): {type(err).__name__}: "
                    f"{str(err)[:500]}"
                ) from err
            print(
                f"mp3rl: MLflow {what} failed ({type(err).__name__}: {str(err)[:200]}); attempt {attempt + 1} "
                f"in {wait:.1f} s",
                file=sys.stderr,
                flush=True,
            )
            sleep(wait)
            if before_retry is not None:
                try:
                    done, value = before_retry()
                except Exception as check_err:  # the check itself may fail while the store is down: just retry
                    if not is_transient(check_err):
                        raise
                else:
                    if done:
                        return value


class RetryingClient:
    """An ``MlflowClient`` whose every method call goes through :func:`call_with_retry`.

    Attributes that are not methods (``tracking_uri``) are passed through; ``inner`` is the wrapped client.
    """

    def __init__(self, inner: Any, policy: RetryPolicy | None = None):
        self.inner = inner
        self._policy = policy

    @property
    def policy(self) -> RetryPolicy:
        return self._policy or RetryPolicy.from_env()

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self.inner, name)
        if not callable(attr) or name.startswith("_"):
            return attr

        def call(*args, **kwargs):
            return call_with_retry(lambda: attr(*args, **kwargs), name, self.policy)

        call.__name__ = name
        return call

    # ------------------------------------------------------------------------ calls that are not idempotent

    def create_run(
        self,
        experiment_id: str,
        start_time: int | None = None,
        tags: dict[str, str] | None = None,
        run_name: str | None = None,
    ):
        """``MlflowClient.create_run``; a repeat first looks for the run an earlier attempt may have created (same
        experiment, same ``mp3rl.trial_id`` tag) and returns that one."""
        trial_id = (tags or {}).get(TRIAL_ID_TAG)

        def already_created() -> tuple[bool, Any]:
            if trial_id is None:
                return False, None
            runs = self.inner.search_runs(
                [experiment_id], filter_string=f"tags.`{TRIAL_ID_TAG}` = '{trial_id}'", max_results=1
            )
            return (True, runs[0]) if runs else (False, None)

        return call_with_retry(
            lambda: self.inner.create_run(experiment_id, start_time=start_time, tags=tags, run_name=run_name),
            "create_run",
            self.policy,
            before_retry=already_created,
        )

    def create_experiment(self, name: str, *args, **kwargs) -> str:
        def exists(err: BaseException) -> tuple[bool, Any]:
            if _error_code(err) != "RESOURCE_ALREADY_EXISTS":
                return False, None
            exp = self.inner.get_experiment_by_name(name)
            return (True, exp.experiment_id) if exp is not None else (False, None)

        return call_with_retry(
            lambda: self.inner.create_experiment(name, *args, **kwargs),
            "create_experiment",
            self.policy,
            after_transient=exists,
        )

    def delete_tag(self, run_id: str, key: str) -> None:
        def gone(err: BaseException) -> tuple[bool, Any]:
            return _error_code(err) == "RESOURCE_DOES_NOT_EXIST", None

        return call_with_retry(
            lambda: self.inner.delete_tag(run_id, key), "delete_tag", self.policy, after_transient=gone
        )
