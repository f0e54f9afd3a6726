"""The same sweep on a two-node Ray cluster (``ray.cluster_utils.Cluster``) via ``RAY_ADDRESS``: one trial's two
rollout actors end up on both nodes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from platform_helpers import mlflow_client, runs_by_label, sweep_doc, write_sweep


def test_trial_spans_two_nodes(workdir):
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, connect=False, head_node_args={"num_cpus": 2, "include_dashboard": False})
    try:
        worker = cluster.add_node(num_cpus=1)
        nodes = {cluster.head_node.node_id, worker.node_id}
        # bundles [learner 0.5, actor 1, actor 1] over nodes with 2 + 1 CPUs: SPREAD puts an actor on each node
        doc = sweep_doc(
            "cluster",
            [{"algorithm": "test-linear", "overrides": {"num_samples": 20}}],
            env_steps=40,
            eval_every=1,
            resources={
                "rollout_actors": 2,
                "envs_per_actor": 1,
                "cpus_per_actor": 1.0,
                "learner_cpus": 0.5,
                "placement_strategy": "SPREAD",
            },
        )
        exe = Path(sys.executable).parent / "mp3rl"
        proc = subprocess.run(
            [str(exe), "sweep", str(write_sweep(workdir, doc))],
            cwd=workdir,
            capture_output=True,
            text=True,
            timeout=400,
            env={**os.environ, "RAY_ADDRESS": cluster.address},
        )
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    finally:
        cluster.shutdown()
    client = mlflow_client(workdir)
    (run,) = runs_by_label(client, "cluster")["test-linear"]
    assert run.info.status == "FINISHED"
    layout = json.loads(Path(client.download_artifacts(run.info.run_id, "layout.json", str(workdir))).read_text())
    assert set(layout["rollout_nodes"]) == nodes, layout
    assert layout["learner_node"] in nodes
