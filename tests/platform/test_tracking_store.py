"""A new SQLite tracking store opened by a sweep and by another process at once (a dashboard, a notebook, a test
polling it): MLflow creates a new store's tables on the first open, and two first opens at the same time collide."""

from __future__ import annotations

import multiprocessing
from pathlib import Path

import pytest

ROUNDS = 4


def _plain_open(uri: str, start, wait_for_file: Path | None, out) -> None:
    """A plain MLflow client of the store (no mp3rl code), at the same moment as the sweep's."""
    from mlflow.tracking import MlflowClient

    start.wait()
    try:
        if wait_for_file is not None:
            while not wait_for_file.exists():
                pass
        MlflowClient(tracking_uri=uri).search_experiments(max_results=1)
        out.put("ok")
    except Exception as err:
        out.put(f"plain client: {type(err).__name__}: {str(err)[:160]}")


def _sweep_open(uri: str, start, out) -> None:
    from mp3rl.platform.tracking import ensure_experiment

    start.wait()
    try:
        ensure_experiment(uri, "sweep")
        out.put("ok")
    except Exception as err:
        out.put(f"sweep: {type(err).__name__}: {str(err)[:160]}")


def _race(tmp_path: Path, *, plain_waits_for_the_file: bool) -> list[str]:
    import mlflow.store.tracking.sqlalchemy_store  # noqa: F401  (imported once, before the forks)

    import mp3rl.platform.tracking  # noqa: F401

    context = multiprocessing.get_context("fork")
    answers = []
    for round_ in range(ROUNDS):
        path = tmp_path / f"store{round_}" / "mlflow.db"
        path.parent.mkdir()
        uri = f"sqlite:///{path}"
        start, out = context.Barrier(2), context.Queue()
        processes = [
            context.Process(target=_sweep_open, args=(uri, start, out)),
            context.Process(target=_plain_open, args=(uri, start, path if plain_waits_for_the_file else None, out)),
        ]
        for process in processes:
            process.start()
        for process in processes:
            process.join(timeout=120)
        answers += [out.get(timeout=5) for _ in processes]
    return answers


@pytest.mark.parametrize("plain_waits_for_the_file", [True, False], ids=["reader-polls-the-file", "both-create"])
def test_a_new_store_opened_by_a_sweep_and_a_plain_client_at_once(tmp_path, plain_waits_for_the_file):
    """reader-polls-the-file: the other process opens the store as soon as its file exists (it never sees a store
    without tables: the sweep links it into place complete). both-create: the other process creates the store
    itself at the same moment; the sweep waits until its tables are there instead of failing."""
    answers = _race(tmp_path, plain_waits_for_the_file=plain_waits_for_the_file)
    assert answers == ["ok"] * (2 * ROUNDS), answers
    assert not list(tmp_path.glob("*/.*building"))  # no temporary store left behind


def _complete_store(tmp_path: Path) -> Path:
    from mlflow.tracking import MlflowClient

    path = tmp_path / "complete.db"
    MlflowClient(tracking_uri=f"sqlite:///{path}").search_experiments(max_results=1)
    return path


def test_a_store_being_built_is_waited_for_until_every_table_is_there(tmp_path, monkeypatch):
    """The wait before the first open: a store whose tables are still appearing (another process's migrations)
    is waited for until MLflow's whole set is there; one whose partial set stays put, or a file that is no SQLite
    database, is not waited for beyond the rest time."""
    import sqlite3
    import threading
    import time

    from mp3rl.platform import tracking

    complete = _complete_store(tmp_path)
    with sqlite3.connect(complete) as db:
        tables = [r[0] for r in db.execute("SELECT sql FROM sqlite_master WHERE type = 'table' AND sql IS NOT NULL")]
    monkeypatch.setattr(tracking, "_TABLES_AT_REST_S", 0.5)

    growing = tmp_path / "growing.db"
    sqlite3.connect(growing).close()
    done = threading.Event()

    def build():  # one table every 0.05 s, as a migration does (faster than the rest time)
        for statement in tables:
            with sqlite3.connect(growing) as db:
                db.execute(statement)
            time.sleep(0.05)
        done.set()

    builder = threading.Thread(target=build)
    builder.start()
    tracking._wait_until_built(growing, time.monotonic() + 60)
    import mlflow.store.db.utils  # noqa: F401  (every ORM table registered)
    from mlflow.store.db.base_sql_model import Base

    assert set(Base.metadata.tables) <= tracking._table_names(growing)  # returned only once all were there
    builder.join()
    assert done.is_set()

    at_rest = tmp_path / "partial.db"
    with sqlite3.connect(at_rest) as db:
        db.execute(tables[0])
    start = time.monotonic()
    tracking._wait_until_built(at_rest, time.monotonic() + 60)
    assert 0.4 < time.monotonic() - start < 5

    foreign = tmp_path / "notes.db"
    foreign.write_text("not a database, " * 100)
    start = time.monotonic()
    tracking._wait_until_built(foreign, time.monotonic() + 60)
    tracking._wait_until_built(complete, time.monotonic() + 60)
    tracking._wait_until_built(tmp_path / "absent.db", time.monotonic() + 60)
    assert time.monotonic() - start < 0.5
