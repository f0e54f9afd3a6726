"""A non-editable install: the wheel built from this tree, installed into a fresh virtual
environment, gives a working ``mp3rl`` from any directory: ``mp3rl envs``, ``mp3rl validate`` of shipped sweeps (by
name: they are package data), and a one-iteration ``mp3rl train``.

``full``: it downloads and installs every dependency (torch first, as the Makefile does) into the new venv, which
takes minutes.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd: list[str], cwd: Path, env: dict, timeout: int = 1800) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd}: exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.mark.full
@pytest.mark.timeout(3600)  # installing torch and every dependency into the new venv
def test_wheel_in_a_fresh_venv_runs_envs_validate_and_train(tmp_path):
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("PYTHONPATH", "MP3RL_ALGORITHM_PLUGINS", "MLFLOW_TRACKING_URI", "VIRTUAL_ENV")
    }
    # the source as a fresh checkout would have it (tracked and new files, nothing ignored), built outside the repo
    src = tmp_path / "src"
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.splitlines()
    for name in files:
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    _run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(tmp_path / "dist"),
            str(src),
        ],
        tmp_path,
        env,
    )
    wheel = next((tmp_path / "dist").glob("mp3rl-*.whl"))

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], tmp_path, env)
    py, mp3rl = venv / "bin" / "python", venv / "bin" / "mp3rl"
    _run([str(py), "-m", "pip", "install", "-q", "torch==2.13.0"], tmp_path, env)
    _run([str(py), "-m", "pip", "install", "-q", str(wheel)], tmp_path, env)

    work = tmp_path / "elsewhere"  # neither the repository nor the source copy
    work.mkdir()
    where = _run(
        [
            str(py),
            "-c",
            "import json, mp3rl.envs, mp3rl.platform.cli as c; print(json.dumps("
            "[mp3rl.envs.__file__, str(c.DEMO_SWEEP), c.DEMO_SWEEP.is_file()]))",
        ],
        work,
        env,
    )
    envs_file, demo, demo_exists = json.loads(where.stdout.strip().splitlines()[-1])
    site = str(venv / "lib")
    assert envs_file.startswith(site) and demo.startswith(site) and demo_exists  # package data, not the source

    listing = _run([str(mp3rl), "envs"], work, env).stdout
    assert "mp3rl/BoxPushingDense-ProDMPReplan-v0" in listing and "mp3rl/MetaWorld-reach-v3" in listing
    for sweep in ("box_pushing_dense.yaml", "sweeps/demo.yaml", "small/metaworld5.yaml"):
        out = _run([str(mp3rl), "validate", sweep], work, env).stdout
        assert ": valid sweep" in out, out
    train = _run(
        [
            str(mp3rl),
            "train",
            "--algorithm",
            "ppo",
            "--task",
            "mp3rl/PointReach-v0",
            "--seed",
            "0",
            "--env-steps",
            "1",
            "--rollout-actors",
            "1",
            "--envs-per-actor",
            "1",
            "--cpus-per-actor",
            "0.5",
            "--learner-cpus",
            "0.5",
            "--eval-episodes",
            "1",
            "--name",
            "wheel",
        ],
        work,
        env,
    )
    assert ": iteration 1" in train.stdout, train.stdout
    status = _run(
        [
            str(py),
            "-c",
            "from mlflow.tracking import MlflowClient; c = MlflowClient('sqlite:///mlflow.db');"
            " e = c.get_experiment_by_name('wheel'); r = c.search_runs([e.experiment_id])[0];"
            " print(r.info.status, int(r.data.metrics['iteration']))",
        ],
        work,
        env,
    )
    assert status.stdout.split()[-2:] == ["FINISHED", "1"]
