"""Shared helpers of the platform tests: small sweep documents and MLflow read-back."""

from __future__ import annotations

from pathlib import Path

import yaml
from mlflow.tracking import MlflowClient

TASK = "mp3rl/PlatformTestLine-v0"


def sweep_doc(
    name: str,
    algorithms: list[dict],
    *,
    seeds=1,
    env_steps=120,
    checkpoint_every=2,
    eval_every=3,
    max_failures=1,
    resources: dict | None = None,
) -> dict:
    return {
        "name": name,
        "tasks": [TASK],
        "algorithms": algorithms,
        "seeds": seeds,
        "budget": {"env_steps": env_steps},
        "evaluation": {"every": eval_every, "episodes": 4},
        "resources": resources
        or {"rollout_actors": 1, "envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 0.5},
        "checkpoint": {"every": checkpoint_every, "keep": 2},
        "failure": {"max_failures": max_failures},
    }


def write_sweep(directory: Path, doc: dict) -> Path:
    path = directory / f"{doc['name']}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def mlflow_client(directory: Path) -> MlflowClient:
    return MlflowClient(tracking_uri=f"sqlite:///{directory / 'mlflow.db'}")


def runs_by_label(client: MlflowClient, sweep: str) -> dict[str, list]:
    exp = client.get_experiment_by_name(sweep)
    out: dict[str, list] = {}
    for run in client.search_runs([exp.experiment_id], max_results=1000):
        out.setdefault(run.data.tags["mp3rl.label"], []).append(run)
    return out


def step_history(client: MlflowClient, run_id: str, metric: str = "env_steps") -> list[int]:
    """The env steps at which ``metric`` was logged, in logging order."""
    history = client.get_metric_history(run_id, metric)
    return [int(m.step) for m in sorted(history, key=lambda m: (m.timestamp, m.step))]


def assert_clean_steps(steps: list[int], per_iteration: int) -> None:
    """Strictly increasing, no duplicate, no gap: exactly per_iteration, 2*per_iteration, ..."""
    assert steps == sorted(set(steps)), f"not strictly increasing / duplicated: {steps}"
    assert steps == [per_iteration * (i + 1) for i in range(len(steps))], f"gap in {steps}"


def train_args(env_steps: int, sets: dict, *, algorithm: str = "test-linear", task: str = TASK, **flags) -> list[str]:
    """``mp3rl train`` arguments for a small trial: seed 0, 1 rollout actor x 2 envs on 0.5 CPU, learner 0.5 CPU,
    ``--set key=value`` per entry of ``sets``; ``flags`` add ``--flag-name value`` (``checkpoint_every=2`` ->
    ``--checkpoint-every 2``)."""
    args = ["train", "--algorithm", algorithm, "--task", task, "--seed", "0", "--env-steps", str(env_steps)]
    for key, value in sets.items():
        args += ["--set", f"{key}={value}"]
    flags = {"envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 0.5, **flags}
    for flag, value in flags.items():
        args += ["--" + flag.replace("_", "-"), str(value)]
    return args


def same_state(a, b) -> bool:
    """Deep equality of nested states: dicts, lists, tuples, tensors, numpy arrays, numbers."""
    import numpy as np
    import torch

    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same_state(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(same_state(x, y) for x, y in zip(a, b))
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    return a == b or (a != a and b != b)
