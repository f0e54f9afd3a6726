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

    ray.init(
        address=address or "local",
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=True,
        logging_level="WARNING",
    )
    # The MLflow credentials: a local Ray's workers inherit them from this process (its raylet is started from here);
    # a cluster's workers on other nodes do not. Not through the job's runtime env: Ray's runtime-env agent logs a
    # job's runtime env, env vars included, on every node (session folder, logs/runtime_env_agent.log). A named actor
    # of this job holds them in its memory instead, and each trial process takes them from it (adopt_credentials).
    credentials = credentials_env() if address else {}
    if credentials:
        _publish_credentials(credentials)


#: The name of the actor of a sweep's job that holds its MLflow credentials for the trial processes (a cluster).
CREDENTIALS_ACTOR = "mp3rl-tracking-credentials"
_credentials_holder = None  # the driver's handle: the actor lives as long as this job's driver


class TrackingCredentials:
    """Holds the sweep driver's MLflow credentials (``{variable: value}``) for the trial processes of its job."""

    def __init__(self) -> None:
        self._values: dict[str, str] = {}

    def put(self, values: dict[str, str]) -> None:
        self._values = dict(values)

    def get(self) -> dict[str, str]:
        return dict(self._values)


def _publish_credentials(credentials: dict[str, str]) -> None:
    global _credentials_holder
    import ray

    holder = ray.remote(num_cpus=0)(TrackingCredentials).options(name=CREDENTIALS_ACTOR).remote()
    ray.get(holder.put.remote(credentials))
    _credentials_holder = holder


def adopt_credentials() -> bool:
    """(In a trial process of a sweep on a cluster.) Set the MLflow credentials in this process's environment from
    the job's :data:`CREDENTIALS_ACTOR` where it lacks them; returns whether it set any. Without the actor (a local
    Ray, whose workers inherited the driver's variables, or no credentials) nothing changes."""
    import ray

    from mp3rl.platform.tracking_server import PASSWORD_ENV, USERNAME_ENV

    if os.environ.get(USERNAME_ENV) and os.environ.get(PASSWORD_ENV):
        return False
    try:
        holder = ray.get_actor(CREDENTIALS_ACTOR)
    except ValueError:
        return False
    values = ray.get(holder.get.remote())
    os.environ.update(values)
    return bool(values)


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
