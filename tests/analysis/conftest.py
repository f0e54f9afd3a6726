"""Fixtures of the analysis tests: the synthetic MLflow store of ``analysis_store.py``, built once per session."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from analysis_store import METRIC, build_store


@pytest.fixture(scope="session", params=["sqlite", pytest.param("postgres", marks=pytest.mark.full)])
def synthetic_store(request, tmp_path_factory):
    """Built once per session and backend: SQLite, and (``full``) an MLflow tracking server on a throwaway PostgreSQL
    (``platform/tracking_server.py``), so every analysis check runs against both. SQLite in /dev/shm where there
    is one: SQLite's fsync per MLflow call makes a disk-backed store ~4x slower to write (measured 20 s vs 5 s for
    these 58 runs on a busy 2-core machine)."""
    if request.param == "postgres":
        from mp3rl.platform.tracking_server import TrackingServer, throwaway_postgres

        with throwaway_postgres() as database:
            with TrackingServer(database.uri, tmp_path_factory.mktemp("artifacts") / "store") as server:
                yield build_store(None, uri=server.uri)
        return
    shm = Path("/dev/shm")
    if shm.is_dir() and os.access(shm, os.W_OK):
        folder = tempfile.mkdtemp(prefix="mp3rl-analysis-store-", dir=shm)
        try:
            yield build_store(folder)
        finally:
            shutil.rmtree(folder, ignore_errors=True)
    else:
        yield build_store(tmp_path_factory.mktemp("mlflow_store"))


@pytest.fixture(scope="session")
def demo_data(synthetic_store):
    from mp3rl.analysis import load_runs

    return load_runs(["demo", "mw", "abl"], METRIC, tracking_uri=synthetic_store.uri)
