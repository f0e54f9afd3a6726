"""A sweep on a two-node Ray cluster tracked in SQLite or in an MLflow server on PostgreSQL, with faults.

Both backends, the same sweep and the same checks of the MLflow contract: 6 concurrent small trials on a two-node
``ray.cluster_utils.Cluster``; the worker node is removed while trials run on it (its trials are retried from their
checkpoints on the head node); with the server, the tracking server is also restarted right then, so the trials'
MLflow writes wait for it. Afterwards: one FINISHED run per trial, tags/params/artifacts per the contract, every
metric history strictly increasing without a step twice, ``mp3rl.failures`` counting the lost attempts, and
``mp3rl report`` reading the store. Everything here is ``full``: PostgreSQL (Debian ``postgresql``), psycopg2
(``pip install 'mp3rl[server]'``) and minutes of a loaded machine.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from platform_helpers import TASK, assert_clean_steps, step_history, sweep_doc, write_sweep

pytestmark = pytest.mark.full

PER_ITERATION = 10  # num_samples 10 on one env: 10 decisions of one env step
ITERATIONS = 20
SEEDS = 6


@pytest.fixture(scope="module")
def postgres_server(tmp_path_factory):
    """A throwaway PostgreSQL cluster on 127.0.0.1 and an MLflow server on it (one worker, own process group)."""
    from mp3rl.platform.tracking_server import TrackingServer, postgres_bin_dir, throwaway_postgres

    try:
        postgres_bin_dir()
        import psycopg2  # noqa: F401
    except Exception as err:  # the test cannot run here: say why (it is never silently green)
        pytest.fail(
            f"the PostgreSQL tests need `apt-get install -y postgresql` and `pip install 'mp3rl[server]'`: {err}"
        )
    with throwaway_postgres() as database:
        server = TrackingServer(database.uri, tmp_path_factory.mktemp("artifacts") / "store")
        server.start()
        try:
            yield server
        finally:
            server.stop()


def test_server_is_bound_to_loopback_in_its_own_group(postgres_server):
    import psutil

    proc = psutil.Process(postgres_server.proc.pid)
    assert os.getpgid(proc.pid) == proc.pid != os.getpgid(os.getpid())  # a process group of its own
    listening = [
        c
        for c in psutil.net_connections("tcp")
        if c.laddr and c.laddr.port == postgres_server.port and c.status == psutil.CONN_LISTEN
    ]
    assert listening and all(c.laddr.ip == "127.0.0.1" for c in listening)
    from mlflow.tracking import MlflowClient

    client = MlflowClient(postgres_server.uri)
    assert client._tracking_client.store.__class__.__name__ == "RestStore"
    exp = client.get_experiment(client.create_experiment("loopback-check"))
    assert exp.artifact_location.startswith("mlflow-artifacts:")  # proxied: every node reaches it via the server


# ----------------------------------------------------------------------------------------------- the contract


def check_contract(client, sweep: str, per_iteration: int, budget: int, seeds: int) -> dict:
    """The platform -> MLflow -> analysis contract on every run of ``sweep`` (the checks of the SQLite tests):
    one FINISHED run per trial, its tags, params, artifacts, and metric histories with clean env-step steps.
    Returns the runs by seed."""
    exp = client.get_experiment_by_name(sweep)
    runs = client.search_runs([exp.experiment_id], max_results=1000)
    by_seed = {int(r.data.tags["mp3rl.seed"]): r for r in runs}
    assert len(runs) == seeds == len(by_seed), sorted(r.info.run_name for r in runs)  # no run twice
    assert len({r.data.tags["mp3rl.trial_id"] for r in runs}) == seeds
    for seed, run in sorted(by_seed.items()):
        tags, params = run.data.tags, run.data.params
        assert run.info.status == "FINISHED", (seed, run.info.status, tags.get("mp3rl.error"))
        assert run.info.run_name == f"test-linear/{TASK}/seed{seed}"
        assert tags["mp3rl.sweep"] == sweep and tags["mp3rl.algorithm"] == "test-linear"
        assert tags["mp3rl.label"] == "test-linear" and tags["mp3rl.task"] == TASK
        assert tags["mp3rl.experiment"] == "test" and tags["mp3rl.budget_env_steps"] == str(budget)
        assert "mp3rl.error" not in tags
        assert params["num_samples"] == "10"
        assert {a.path for a in client.list_artifacts(run.info.run_id)} >= {"config.yaml", "checkpoint", "layout.json"}
        steps = step_history(client, run.info.run_id)
        assert_clean_steps(steps, per_iteration)
        assert steps[-1] == budget
        # the algorithm continued from each checkpoint: its update counter never restarts or repeats
        updates = client.get_metric_history(run.info.run_id, "train/updates")
        assert [int(m.value) for m in sorted(updates, key=lambda m: m.step)] == list(
            range(1, budget // per_iteration + 1)
        )
        for metric in ("iteration", "loss/policy", "eval/return"):
            history = step_history(client, run.info.run_id, metric)
            assert history == sorted(set(history)), (metric, history)  # no step logged twice
    return by_seed


def _layout(client, run_id: str, folder: Path) -> dict | None:
    try:
        return json.loads(Path(client.download_artifacts(run_id, "layout.json", str(folder))).read_text())
    except Exception:
        return None


# ------------------------------------------------------------------------------------------ node loss sweep


def _two_node_cluster(attempts: int = 3):
    """Head (2 CPUs) + worker (2 CPUs). Ray gives a node 30 s to register (fixed in ray/_private/node.py): on a
    loaded machine that can run out, so the start is tried again, after stopping what the failed try left."""
    from ray.cluster_utils import Cluster

    for attempt in range(attempts):
        cluster = Cluster(initialize_head=False, connect=False)
        try:
            cluster.add_node(num_cpus=2, include_dashboard=False)
            return cluster, cluster.add_node(num_cpus=2)
        except Exception as err:
            cluster.shutdown()
            if "timed out during startup" not in str(err) or attempt == attempts - 1:
                raise
    raise AssertionError("unreachable")


@pytest.mark.timeout(5400)  # minutes on an idle machine; a loaded 2-core one needs far more
@pytest.mark.parametrize("backend", ["sqlite", "postgres"])
def test_sweep_survives_node_loss(backend, request, workdir, monkeypatch):
    from mlflow.tracking import MlflowClient

    server = request.getfixturevalue("postgres_server") if backend == "postgres" else None
    uri = server.uri if server else f"sqlite:///{workdir / 'mlflow.db'}"
    # MLflow's own HTTP retries off: the platform's retry layer alone must carry the trials over the restart
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    monkeypatch.setenv("MP3RL_MLFLOW_RETRY_MAX_S", "5")
    name = f"nodeloss-{backend}"
    doc = sweep_doc(
        name,
        # 1 s an iteration: the store shows a trial's progress up to 5 s late (a run's writer sends at most one
        # call every 5 s), so a trial chosen by its progress there is still well before its end
        [{"algorithm": "test-linear", "overrides": {"num_samples": 10, "step_sleep_s": 0.1}}],
        seeds=SEEDS,
        env_steps=ITERATIONS * PER_ITERATION,
        checkpoint_every=2,
        eval_every=5,
        max_failures=3,
        resources={"rollout_actors": 1, "envs_per_actor": 1, "cpus_per_actor": 0.25, "learner_cpus": 0.25},
    )
    doc["tracking_uri"] = uri
    path = write_sweep(workdir, doc)

    # 2 + 2 CPUs, 0.5 CPU per trial: all 6 trials run at once, on both nodes
    cluster, worker = _two_node_cluster()
    log = open(workdir / "driver.log", "w")
    driver = None
    client = MlflowClient(uri)
    removed: dict = {}
    try:
        head_id, worker_id = cluster.head_node.node_id, worker.node_id
        exe = Path(sys.executable).parent / "mp3rl"
        driver = subprocess.Popen(
            [str(exe), "sweep", str(path)],
            cwd=workdir,
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**os.environ, "RAY_ADDRESS": cluster.address},
        )

        def victims() -> dict | None:
            """Runs with a process on the worker and a committed checkpoint, not yet finished, once >= 5 of the 6
            runs are RUNNING at the same time."""
            try:
                exp = client.get_experiment_by_name(name)
                runs = client.search_runs([exp.experiment_id]) if exp else []
            except Exception:
                return None
            on_worker, concurrent = {}, 0
            for run in runs:
                if run.info.status != "RUNNING":
                    continue
                concurrent += 1
                steps = run.data.metrics.get("env_steps", 0)
                if not 2 * PER_ITERATION <= steps <= (ITERATIONS - 6) * PER_ITERATION:
                    continue
                layout = _layout(client, run.info.run_id, workdir / "layouts" / run.info.run_id)
                if layout and worker_id in (layout["driver_node"], layout["learner_node"], *layout["rollout_nodes"]):
                    on_worker[int(run.data.tags["mp3rl.seed"])] = (steps, layout)
            removed["max_concurrent"] = max(removed.get("max_concurrent", 0), concurrent)
            # the node goes only while (nearly) all six trials run: each opens its run at its first iteration,
            # so a trial that started late may not show in MLflow yet
            return on_worker if on_worker and concurrent >= 5 else None

        deadline = time.time() + 2400
        while time.time() < deadline and driver.poll() is None:
            found = victims()
            if found:
                break
            time.sleep(1.0)
        assert driver.poll() is None, (
            "the sweep ended before any trial ran on the worker node: " + (workdir / "driver.log").read_text()[-3000:]
        )
        assert found, "no trial with a checkpoint ran on the worker node"
        removed["victims"] = found
        cluster.remove_node(worker, allow_graceful=False)
        removed["at"] = time.time()
        if server is not None:
            # the tracking server goes down under the running trials and comes back on the same port
            server.restart(down_s=5.0)
            removed["server_back"] = time.time()
            assert server.healthy()
        code = driver.wait(timeout=2400)
        driver = None
        out = (workdir / "driver.log").read_text()
        assert code == 0, out[-4000:]
    finally:
        if driver is not None and driver.poll() is None:
            driver.kill()
        log.close()
        cluster.shutdown()

    budget = ITERATIONS * PER_ITERATION
    runs = check_contract(MlflowClient(uri), name, PER_ITERATION, budget, SEEDS)
    assert removed["max_concurrent"] >= 5, removed  # (polled: at least 5 of the 6 seen RUNNING at one moment)
    for seed, (_, layout) in removed["victims"].items():
        tags = runs[seed].data.tags
        final_layout = _layout(client, runs[seed].info.run_id, workdir / "final" / str(seed))
        if worker_id in (layout["driver_node"], layout["learner_node"]):
            # the trial itself died with the node: retried from its checkpoint, on the remaining node
            assert int(tags["mp3rl.failures"]) >= 1, tags
            assert int(tags["mp3rl.restored_iteration"]) >= 2, tags
            assert final_layout["driver_node"] == head_id and final_layout["learner_node"] == head_id
        else:
            # only a rollout actor was there: replaced in its bundle, or the trial retried
            metrics = runs[seed].data.metrics
            assert metrics.get("rollout/actor_restarts", 0) >= 1 or int(tags["mp3rl.failures"]) >= 1, tags
        assert set(final_layout["rollout_nodes"]) == {head_id}

    # the report reads the same store
    report_dir = workdir / "report"
    exe = Path(sys.executable).parent / "mp3rl"
    proc = subprocess.run(
        [
            str(exe),
            "report",
            name,
            "--metric",
            "eval/return",
            "--tracking-uri",
            uri,
            "--reps",
            "50",
            "--out",
            str(report_dir),
        ],
        cwd=workdir,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert (report_dir / "index.html").is_file()
    from mp3rl.analysis.loading import load_runs

    data = load_runs(name, "eval/return", tracking_uri=uri)
    assert len(data.runs) == SEEDS and not data.partial and data.runs["excluded"].isna().all()
    evals = sorted(set(data.history["env_steps"]))
    assert evals == [5 * PER_ITERATION * i for i in range(1, ITERATIONS // 5 + 1)]
