"""``mp3rl reproduce``: a run rebuilt from its MLflow record alone comes out identical; with a default changed in
between, the first metric and env step that differ are named (and the config key that changed). Also: every run
carries its provenance (commit, versions, BLAS, sweep file and its hash)."""

from __future__ import annotations

import hashlib
from pathlib import Path

from platform_helpers import mlflow_client, runs_by_label

from mp3rl.platform import algorithm_catalog, cli, provenance

ARGS = [
    "train",
    "--algorithm",
    "ppo",
    "--task",
    "mp3rl/PointReach-v0",
    "--seed",
    "2",
    "--env-steps",
    "600",
    "--set",
    "num_samples=200",
    "--set",
    "num_minibatches=2",
    "--envs-per-actor",
    "2",
    "--cpus-per-actor",
    "0.5",
    "--learner-cpus",
    "0.5",
    "--eval-episodes",
    "2",
    "--name",
    "reproduced",
]


def test_a_run_reproduces_from_its_record_and_a_changed_default_is_named(ray_address, workdir, capsys, monkeypatch):
    assert cli.main(ARGS) == 0
    client = mlflow_client(workdir)
    (run,) = runs_by_label(client, "reproduced")["ppo"]
    tags = run.data.tags
    assert len(tags[provenance.GIT_COMMIT_TAG]) == 40 and tags[provenance.DIRTY_TAG] in ("true", "false")
    assert tags[f"{provenance.VERSIONS_PREFIX}torch"].startswith("2.13.0")
    assert tags[f"{provenance.VERSIONS_PREFIX}mujoco"] == "3.3.0"
    assert any(k.startswith(provenance.BLAS_PREFIX) and "openblas" in v for k, v in tags.items())
    assert tags[provenance.SOURCE_NAME_TAG].startswith("mp3rl train --algorithm ppo")
    sweep_file = Path(client.download_artifacts(run.info.run_id, provenance.SWEEP_FILE_ARTIFACT, str(workdir)))
    assert tags[provenance.SWEEP_FILE_HASH_TAG] == hashlib.sha256(sweep_file.read_bytes()).hexdigest()
    capsys.readouterr()

    assert cli.main(["reproduce", run.info.run_id]) == 0
    out = capsys.readouterr().out
    assert "identical:" in out and "differs" not in out, out

    real_resolve = algorithm_catalog.resolve

    def changed_default(algorithm, task, overrides):  # as if the preset's learning rate had changed since
        return real_resolve(algorithm, task, {"lr": 2e-3, **overrides})

    monkeypatch.setattr(algorithm_catalog, "resolve", changed_default)
    assert cli.main(["reproduce", run.info.run_id, "--until", "400"]) == 1
    out = capsys.readouterr().out
    assert "config lr: recorded 0.001, this code resolves 0.002" in out, out
    # the first iteration samples with the initial weights: its train/ metrics agree, its update's do not
    assert "differs: first at env step 200, metric " in out, out


def test_reproduce_names_what_is_wrong_with_the_record(workdir, capsys):
    assert cli.main(["reproduce", "0123456789abcdef", "--tracking-uri", f"sqlite:///{workdir / 'x.db'}"]) == 2
    assert "RUN_ID: no run '0123456789abcdef'" in capsys.readouterr().err


def test_a_run_restored_from_a_results_record_reproduces(ray_address, workdir, capsys):
    """A results section keeps its runs as a record (Parquet) only: restored into an empty store, a run still has
    what ``mp3rl reproduce`` rebuilds it from (the sweep file and the resolved config), and reruns identical."""
    from mp3rl.platform.results_record import export_record, restore_record

    args = [a if a != "reproduced" else "recorded" for a in ARGS]
    assert cli.main(args) == 0
    counts = export_record(f"sqlite:///{workdir / 'mlflow.db'}", ["recorded"], workdir / "record")
    assert counts["runs"] == 1
    restored_uri = f"sqlite:///{workdir / 'restored.db'}"
    (restored_id,) = restore_record(workdir / "record", restored_uri).values()
    capsys.readouterr()
    assert cli.main(["reproduce", restored_id, "--tracking-uri", restored_uri]) == 0
    out = capsys.readouterr().out
    assert "identical:" in out and "differs" not in out and "config " not in out, out
