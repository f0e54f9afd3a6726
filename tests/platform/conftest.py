"""Platform test fixtures: the test algorithm plugin on every process, one Ray instance for the whole session.

``plugin_algorithms`` (beside this file) is made importable and named in ``MP3RL_ALGORITHM_PLUGINS`` at import
time, before any Ray worker or CLI subprocess starts, so all of them inherit it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
os.environ["MP3RL_ALGORITHM_PLUGINS"] = "plugin_algorithms"
os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH", "")]))
os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
os.environ.setdefault("TUNE_GLOBAL_CHECKPOINT_S", "1")
os.environ.setdefault("TUNE_WARN_EXCESSIVE_EXPERIMENT_CHECKPOINT_SYNC_THRESHOLD_S", "0")
os.environ.setdefault("RAY_DEDUP_LOGS", "0")
os.environ.pop("MLFLOW_TRACKING_URI", None)


@pytest.fixture(scope="session")
def ray_address():
    """One local Ray (2 CPUs) shared by every platform test; yields its GCS address for subprocesses."""
    import ray

    if not ray.is_initialized():
        # "local": a fresh instance even when another process's cluster left /tmp/ray/ray_current_cluster behind
        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """An empty current directory (mlflow.db, mlruns/ and runs/ land here)."""
    monkeypatch.chdir(tmp_path)
    return tmp_path
