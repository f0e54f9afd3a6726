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
