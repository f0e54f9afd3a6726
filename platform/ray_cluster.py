"""The Ray cluster a sweep runs on: starting or joining it, and refusing sweeps it cannot run before any compute
(missing tracking credentials, trials that fit on no node)."""

from __future__ import annotations

import os

from mp3rl.platform.sweep_spec import SweepError, ValidatedSweep


def init_ray() -> None:
    """Connect to ``RAY_ADDRESS`` if set (a cluster), else start a local Ray with this machine's CPUs."""
    import ray

    if ray.is_initialized():
        return
    address = os.environ.get("RAY_ADDRESS")
    # "local", not None: None would attach to whatever cluster `ray start` (or a test cluster) last recorded in
    # /tmp/ray/ray_current_cluster
    from mp3rl.platform.tracking_server import credentials_env

    # The MLflow credentials: a local Ray's workers inherit them from this process (its raylet is started from here);
    # a cluster's workers on other nodes do not, so they travel in the job's runtime env. Ray keeps that in its GCS
    # and its runtime-env agent logs it (session folder, logs/runtime_env_agent.log, on every node): hence only on a
    # cluster, where exporting them on every node before `ray start` is the alternative (docs/cluster.md).
    credentials = credentials_env() if address else {}
    ray.init(
        address=address or "local",
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=True,
        logging_level="WARNING",
        runtime_env={"env_vars": credentials} if credentials else None,
    )


def check_credentials(tracking_uri: str) -> None:
    """:class:`SweepError` on ``tracking_uri`` (one line naming the variable) when the tracking server wants
    credentials that ``MLFLOW_TRACKING_USERNAME`` / ``MLFLOW_TRACKING_PASSWORD`` do not give: before any compute."""
    from mp3rl.platform.tracking_server import credentials_problem

    problem = credentials_problem(tracking_uri)
    if problem is not None:
        raise SweepError("tracking_uri", problem)


def node_cpus() -> list[float]:
    """CPUs of each alive node of the cluster the sweep will run on. A local Ray that is not started yet is not
    started for this: its CPUs are this machine's, as Ray itself counts them (cgroup limits included)."""
    import ray

    if not ray.is_initialized() and not os.environ.get("RAY_ADDRESS"):
        try:  # Ray's own count (cgroup limits included); Ray has no public API for it
            from ray._private.utils import get_num_cpus
        except ImportError:  # pragma: no cover - Ray moved it
            return [float(os.cpu_count() or 1)]
        return [float(get_num_cpus())]
    init_ray()
    return [float(node["Resources"].get("CPU", 0.0)) for node in ray.nodes() if node.get("Alive")]


def check_cluster_fits(sweep: ValidatedSweep, cpus: list[float] | None = None) -> None:
    """Refuse a sweep whose trials can never be placed on the cluster (Tune would wait for them forever):
    :class:`SweepError` on ``resources`` with the numbers. ``cpus``: CPUs per node, default the cluster's."""
    res = sweep.spec.resources
    nodes = sorted(node_cpus() if cpus is None else cpus, reverse=True)
    total, largest = sum(nodes), (nodes[0] if nodes else 0.0)
    need = res.cpus_per_trial
    parts = (
        f"driver_cpus {res.driver_cpus:g} + learner_cpus {res.learner_cpus:g} + rollout_actors "
        f"{res.rollout_actors} x cpus_per_actor {res.cpus_per_actor:g}"
    )
    where = f"the Ray cluster has {total:g} CPUs" + (
        f" on {len(nodes)} nodes (largest {largest:g})" if len(nodes) > 1 else ""
    )
    if need > total + 1e-9:
        raise SweepError(
            "resources",
            f"one trial needs {need:g} CPUs ({parts}) but {where}; lower the trial's resources or add nodes",
        )
    bundle = max(float(res.driver_cpus), float(res.learner_cpus), float(res.cpus_per_actor))
    if bundle > largest + 1e-9:
        raise SweepError("resources", f"a {bundle:g}-CPU actor of the trial fits on no node: {where}")
    if res.placement_strategy == "STRICT_PACK" and need > largest + 1e-9:
        raise SweepError(
            "resources.placement_strategy",
            f"STRICT_PACK puts the whole trial ({need:g} CPUs: {parts}) on one node but {where}",
        )
    bundles = 1 + res.rollout_actors + (1 if res.driver_cpus > 0 else 0)
    if res.placement_strategy == "STRICT_SPREAD" and bundles > len(nodes):
        raise SweepError(
            "resources.placement_strategy",
            f"STRICT_SPREAD puts each of the trial's {bundles} actors on "
            f"its own node but the Ray cluster has {len(nodes)} node(s)",
        )
