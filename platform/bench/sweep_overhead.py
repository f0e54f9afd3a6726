"""``mp3rl bench sweep-overhead``: what the platform costs per trial, the driver's memory over a long sweep, and the
report on a Meta-World-sized MLflow store.

1. **Sweep** - ``--trials`` (default 500) one-iteration trials of PPO on the test task ``mp3rl/PointReach-v0``
   (32 env steps, one evaluation episode, the checkpoint at the end; processes reused from trial to trial unless
   ``--no-reuse``), run by the platform's own
   :func:`~mp3rl.platform.tune_sweep.run_sweep` in this process (this process is the Tune driver). Printed:
   wall time per trial amortised over the sweep (the goal: <= 1.5 s on 2 cores) and the part of it that is not the
   trial's own iteration (``time/iteration_s`` summed over trials, divided by the concurrency), and the driver's RSS
   after trial 100 and after the last trial (goal: <= 10 % growth).
2. **Parts** - each per-trial platform step timed alone, in this process, ``--parts-repeats`` times: placement group
   (create + ready + remove, the sweep's bundles), actor start (the learner and the rollout actor of the sweep's
   trial, started until they answer), actor reset (the same two reset for another trial, as with
   ``resources.reuse_processes``, then killed), MLflow run creation (``RunTracker.start`` + ``layout.json``: run,
   tags, params, ``config.yaml``), checkpoint (``TrialSession.save`` + the final checkpoint's upload).
3. **Report** - a synthetic MLflow SQLite store of ``--report-runs`` (default 8,000 = 8 labels x 50 tasks x 20 seeds)
   runs with ``--report-evals`` evaluations each, tagged as the platform tags them, written straight into MLflow's
   tables (MLflow's own schema, created by MLflow; minutes faster than 24,000 client calls); then ``mp3rl report``
   on it, timed (goal: <= 2 minutes), with the loading part timed alone.

Everything lands in ``--out`` (default a temp folder, deleted unless ``--keep``). ``--skip sweep,parts,report``
leaves parts out.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from mp3rl.analysis import run_schema as schema
from mp3rl.platform.bench import figure

TASK = "mp3rl/PointReach-v0"
ALGORITHM = "ppo"
# one iteration of 32 env steps: one minibatch, one epoch of each network
OVERRIDES = {"num_samples": 32, "epochs": 1, "epochs_critic": 1, "num_minibatches": 1}
ENV_STEPS = 32
REPORT_METRIC = schema.EVAL_SUCCESS_RATE


def _rss_mb() -> float:
    import psutil

    return psutil.Process().memory_info().rss / 2**20


def sweep_document(
    name: str, trials: int, out: Path, tracking_uri: str, cpus: float, reuse: bool = True
) -> dict[str, Any]:
    """The benchmark's sweep: ``trials`` seeds of one-iteration PPO on the test task; ``cpus`` per trial (learner
    and rollout actor take half each); ``reuse``: ``resources.reuse_processes``."""
    return {
        "name": name,
        "tasks": [TASK],
        "algorithms": [{"algorithm": ALGORITHM, "overrides": OVERRIDES}],
        "seeds": trials,
        "budget": {"env_steps": ENV_STEPS},
        "evaluation": {"every": 1, "episodes": 1},
        "resources": {
            "rollout_actors": 1,
            "envs_per_actor": 1,
            "cpus_per_actor": cpus / 2,
            "learner_cpus": cpus / 2,
            "reuse_processes": reuse,
        },
        "checkpoint": {"every": 1, "keep": 1},
        "failure": {"max_failures": 0},
        "tracking_uri": tracking_uri,
        "storage_path": str(out / "runs"),
    }


def bench_sweep(
    trials: int, out: Path, tracking_uri: str | None, cpus: float, rss_at: int, reuse: bool = True
) -> dict[str, float]:
    """Run the sweep; returns its figures (seconds, MiB)."""
    import ray
    from ray.tune import Callback

    from mp3rl.platform.sweep_spec import validate_sweep
    from mp3rl.platform.tune_sweep import run_sweep

    uri = tracking_uri or f"sqlite:///{out / 'mlflow.db'}"
    name = f"bench-sweep-{uuid.uuid4().hex[:8]}"
    sweep = validate_sweep(sweep_document(name, trials, out, uri, cpus, reuse))
    state: dict[str, Any] = {"done": 0, "rss": {}, "iteration_s": [], "first_start": None, "starts": 0}

    class Meter(Callback):
        """Counts finished trials and samples the driver's RSS when the ``rss_at``-th and the last one finish."""

        def on_trial_start(self, iteration, trials, trial, **info):
            state["first_start"] = state["first_start"] or time.perf_counter()
            state["starts"] += 1

        def on_trial_result(self, iteration, trials, trial, result, **info):
            if "time/iteration_s" in result:
                state["iteration_s"].append(float(result["time/iteration_s"]))

        def on_trial_complete(self, iteration, trials, trial, **info):
            state["done"] += 1
            if state["done"] in (rss_at, trials_total) or state["done"] % 50 == 0:
                state["rss"][state["done"]] = _rss_mb()
                print(
                    f"  [bench] {state['done']}/{trials_total} trials, driver RSS {_rss_mb():.0f} MiB, "
                    f"{time.perf_counter() - t0:.0f} s",
                    flush=True,
                )

    trials_total = trials
    t0 = time.perf_counter()
    summary = run_sweep(sweep, extra_callbacks=[Meter()])
    wall = time.perf_counter() - t0
    cluster_cpus = float(ray.cluster_resources().get("CPU", 0.0))
    concurrency = max(1.0, min(trials, cluster_cpus // cpus if cpus > 0 else trials))
    per_trial = wall / trials
    compute = sum(state["iteration_s"]) / concurrency / trials
    rss_first, rss_last = state["rss"].get(rss_at, float("nan")), state["rss"].get(trials, float("nan"))
    return {
        "trials": trials,
        "finished": summary["finished"],
        "failed": summary["failed"],
        "wall_s": wall,
        "per_trial_s": per_trial,
        "iteration_s_per_trial": compute,
        "overhead_s_per_trial": per_trial - compute,
        "concurrency": concurrency,
        "cluster_cpus": cluster_cpus,
        "rss_at": rss_at,
        "rss_first_mb": rss_first,
        "rss_last_mb": rss_last,
        "rss_growth": rss_last / rss_first - 1.0,
        "worker_rss": _worker_rss(uri, name, rss_at),
        "uri": uri,
        "name": name,
    }


def _worker_rss(uri: str, sweep_name: str, rss_at: int) -> dict[str, tuple[float, float]]:
    """Peak RSS (MiB) of each trial process kind (``driver``, ``learner``, ``rollout0``) as logged by the
    ``rss_at``-th and by the last trial to start: ``{kind: (at rss_at, at the last)}``. With process reuse the
    same processes serve many trials, so growth between the two shows memory they keep from trial to trial."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(uri)
    experiment = client.get_experiment_by_name(sweep_name)
    runs = client.search_runs([experiment.experiment_id], max_results=50_000, order_by=["attributes.start_time ASC"])
    if len(runs) < rss_at:
        return {}
    first, last = runs[rss_at - 1].data.metrics, runs[-1].data.metrics
    kinds = sorted(k[len(schema.PEAK_RSS_PREFIX) :] for k in last if k.startswith(schema.PEAK_RSS_PREFIX))
    return {
        kind: (first.get(schema.PEAK_RSS_PREFIX + kind, float("nan")), last[schema.PEAK_RSS_PREFIX + kind])
        for kind in kinds
    }


def bench_parts(repeats: int, out: Path, cpus: float) -> dict[str, float]:
    """Each per-trial platform step alone, median seconds over ``repeats``."""
    import ray
    from ray.util.placement_group import placement_group, remove_placement_group

    from mp3rl.platform.ray_cluster import init_ray
    from mp3rl.platform.sweep_spec import TrialSpec, validate_sweep
    from mp3rl.platform.trial import TrialSession
    from mp3rl.platform.trial_loop import TrialLoop, TrialSettings, bundles_for

    init_ray()
    uri = f"sqlite:///{out / 'parts-mlflow.db'}"
    sweep = validate_sweep(sweep_document("bench-parts", 1, out, uri, cpus))
    spec = sweep.spec
    settings = TrialSettings.of(spec)
    trial: TrialSpec = sweep.trials[0]
    bundles = [b for b in bundles_for(spec.resources) if b["CPU"] > 0]
    times: dict[str, list[float]] = {
        "placement_group_s": [],
        "actor_start_s": [],
        "actor_reset_s": [],
        "mlflow_run_s": [],
        "checkpoint_s": [],
    }
    for i in range(repeats):
        t = time.perf_counter()
        pg = placement_group(bundles, strategy="PACK")
        ray.get(pg.ready())
        remove_placement_group(pg)
        times["placement_group_s"].append(time.perf_counter() - t)

        t = time.perf_counter()
        loop = TrialLoop(dataclasses.replace(trial, seed=i), settings, None)
        ray.get([a.pid.remote() for a in loop.actors])
        times["actor_start_s"].append(time.perf_counter() - t)

        # the same processes reset for another trial (resources.reuse_processes)
        t = time.perf_counter()
        reused = TrialLoop(dataclasses.replace(trial, seed=repeats + i), settings, None, loop.detach())
        ray.get([a.pid.remote() for a in reused.actors])
        times["actor_reset_s"].append(time.perf_counter() - t)
        reused.close()

    # MLflow run creation and the checkpoint, timed inside real trial sessions (this process only: the methods of
    # RunTracker / TrialSession are wrapped with a timer while the sessions run)
    from mp3rl.platform import tracking
    from mp3rl.platform import trial as trial_module

    current: dict[str, float] = {}

    def timed(cls, method: str, key: str):
        original = getattr(cls, method)

        def wrapper(self, *a, **k):
            t0 = time.perf_counter()
            try:
                return original(self, *a, **k)
            finally:
                current[key] = current.get(key, 0.0) + time.perf_counter() - t0

        setattr(cls, method, wrapper)
        return original

    originals = [
        (tracking.RunTracker, "start", timed(tracking.RunTracker, "start", "mlflow_run_s")),
        (tracking.RunTracker, "log_dict", timed(tracking.RunTracker, "log_dict", "mlflow_run_s")),
        (tracking.RunTracker, "log_artifacts", timed(tracking.RunTracker, "log_artifacts", "checkpoint_s")),
        (trial_module.TrialSession, "save", timed(trial_module.TrialSession, "save", "checkpoint_s")),
    ]
    tracking.ensure_experiment(uri, "bench-parts")
    try:
        for i in range(repeats):
            one = dataclasses.replace(trial, seed=1000 + i, trial_id=f"{trial.trial_id}-parts{i}")
            current.clear()
            session = TrialSession("bench-parts", one, settings, uri, None)
            session.step()  # the one iteration; the budget is reached: final checkpoint uploaded, run FINISHED
            session.save(out / f"parts-ckpt-{i}")  # what Tune's checkpoint at the end does
            session.close()
            times["mlflow_run_s"].append(current.get("mlflow_run_s", float("nan")))
            times["checkpoint_s"].append(current.get("checkpoint_s", float("nan")))
    finally:
        for cls, method, original in originals:
            setattr(cls, method, original)
    return {k: float(np.median(v)) for k, v in times.items()}


# ------------------------------------------------------------------------------------------------------ report


def write_synthetic_store(
    path: Path, runs: int, evals: int, labels: int = 8, tasks: int = 50, budget: int = 1_000_000, seed: int = 0
) -> tuple[str, str]:
    """A SQLite MLflow store at ``path`` with one experiment of ``runs`` FINISHED runs (``labels`` x ``tasks`` x
    seeds), each with the platform's tags and ``evals`` points of ``eval/success_rate`` and ``env_steps`` (step =
    env steps, the last at ``budget``). Rows go straight into MLflow's tables (runs, tags, metrics, latest_metrics)
    inside one transaction. Returns (tracking URI, experiment name)."""
    import sqlalchemy as sa
    from mlflow.store.tracking.dbmodels.models import SqlLatestMetric, SqlMetric, SqlRun, SqlTag
    from mlflow.tracking import MlflowClient

    uri = f"sqlite:///{path}"
    name = "bench-report"
    client = MlflowClient(uri)
    experiment_id = client.create_experiment(name)  # MLflow creates its schema and the experiment row
    artifact_root = client.get_experiment(experiment_id).artifact_location
    seeds = max(1, runs // (labels * tasks))
    rng = np.random.default_rng(seed)
    steps = np.linspace(budget / evals, budget, evals).astype(np.int64)
    run_rows, tag_rows, metric_rows, latest_rows = [], [], [], []
    made = 0
    now = int(time.time() * 1000)
    for li in range(labels):
        for ti in range(tasks):
            difficulty = rng.uniform(0.2, 0.9)
            task = f"mp3rl/MetaWorld-task{ti:02d}-v3"
            for s in range(seeds):
                if made >= runs:
                    break
                made += 1
                run_id = uuid.uuid4().hex
                label = f"algo{li}"
                run_name = f"{label}/{task}/seed{s}"
                run_rows.append(
                    {
                        "run_uuid": run_id,
                        "name": run_name,
                        "source_type": "LOCAL",
                        "source_name": "",
                        "entry_point_name": "",
                        "user_id": "bench",
                        "status": "FINISHED",
                        "start_time": now,
                        "end_time": now + 1,
                        "source_version": "",
                        "lifecycle_stage": "active",
                        "artifact_uri": f"{artifact_root}/{run_id}/artifacts",
                        "experiment_id": int(experiment_id),
                    }
                )
                tags = {
                    "mlflow.runName": run_name,
                    schema.SWEEP_TAG: name,
                    schema.ALGORITHM_TAG: label,
                    schema.LABEL_TAG: label,
                    schema.TASK_TAG: task,
                    schema.EXPERIMENT_TAG: "metaworld",
                    schema.SEED_TAG: str(s),
                    schema.TRIAL_ID_TAG: f"{li}_{ti}_{s}",
                    schema.BUDGET_TAG: str(budget),
                    schema.FAILURES_TAG: "0",
                }
                tag_rows.extend({"key": k, "value": v, "run_uuid": run_id} for k, v in tags.items())
                ceiling = float(np.clip(rng.normal(1.0 - difficulty * (0.5 + 0.05 * li), 0.15), 0.0, 1.0))
                values = np.round(ceiling / (1 + np.exp(-10 * (steps / budget - 0.4))) * 10) / 10
                for i, (step, value) in enumerate(zip(steps, values)):
                    for key, v in ((REPORT_METRIC, float(value)), (schema.ENV_STEPS_METRIC, float(step))):
                        metric_rows.append(
                            {
                                "key": key,
                                "value": v,
                                "timestamp": now + i,
                                "step": int(step),
                                "is_nan": False,
                                "run_uuid": run_id,
                            }
                        )
                for key, v in ((REPORT_METRIC, float(values[-1])), (schema.ENV_STEPS_METRIC, float(steps[-1]))):
                    latest_rows.append(
                        {
                            "key": key,
                            "value": v,
                            "timestamp": now + evals - 1,
                            "step": int(steps[-1]),
                            "is_nan": False,
                            "run_uuid": run_id,
                        }
                    )
    engine = sa.create_engine(uri)
    with engine.begin() as conn:
        conn.execute(sa.insert(SqlRun.__table__), run_rows)
        conn.execute(sa.insert(SqlTag.__table__), tag_rows)
        for i in range(0, len(metric_rows), 50_000):
            conn.execute(sa.insert(SqlMetric.__table__), metric_rows[i : i + 50_000])
        conn.execute(sa.insert(SqlLatestMetric.__table__), latest_rows)
    engine.dispose()
    return uri, name


def bench_report(runs: int, evals: int, out: Path, reps: int) -> dict[str, float]:
    from mp3rl.analysis.loading import load_runs
    from mp3rl.analysis.report_cli import main as report_main

    t = time.perf_counter()
    uri, name = write_synthetic_store(out / "report-mlflow.db", runs, evals)
    write_s = time.perf_counter() - t
    t = time.perf_counter()
    data = load_runs(name, REPORT_METRIC, tracking_uri=uri)
    load_s = time.perf_counter() - t
    assert len(data.runs) == runs and len(data.history) == runs * evals, (len(data.runs), len(data.history))
    t = time.perf_counter()
    args = [name, "--metric", REPORT_METRIC, "--tracking-uri", uri, "--out", str(out / "report")]
    if reps:
        args += ["--reps", str(reps)]
    code = report_main(args)
    report_s = time.perf_counter() - t
    if code != 0:
        raise RuntimeError(f"mp3rl report exited {code}")
    return {"runs": runs, "evals": evals, "write_s": write_s, "load_s": load_s, "report_s": report_s}


# -------------------------------------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mp3rl bench sweep-overhead", description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=500, help="one-iteration trials in the sweep (default 500)")
    parser.add_argument("--rss-at", type=int, default=100, help="the trial after which the first RSS is taken")
    parser.add_argument(
        "--cpus-per-trial",
        type=float,
        default=0.5,
        help="CPUs per trial (learner + rollout actor; default 0.5: 4 trials at once on 2 CPUs)",
    )
    parser.add_argument("--tracking-uri", default=None, help="tracking store of the sweep (default: SQLite in --out)")
    parser.add_argument(
        "--no-reuse",
        action="store_true",
        help="run the sweep with resources.reuse_processes: false (every trial in fresh processes)",
    )
    parser.add_argument("--parts-repeats", type=int, default=5)
    parser.add_argument("--report-runs", type=int, default=8000)
    parser.add_argument("--report-evals", type=int, default=50)
    parser.add_argument("--report-reps", type=int, default=0, help="bootstrap reps of the report (0: its default)")
    parser.add_argument("--skip", default="", help="comma-separated parts to leave out: sweep, parts, report")
    parser.add_argument("--out", default=None, help="folder for the stores and the report (default: a temp folder)")
    parser.add_argument("--keep", action="store_true", help="keep --out (a temp folder is deleted otherwise)")
    args = parser.parse_args(argv)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    unknown = skip - {"sweep", "parts", "report"}
    if unknown:
        print(
            f"mp3rl bench sweep-overhead: error: --skip: unknown parts {sorted(unknown)}; allowed: sweep, parts, "
            "report",
            file=sys.stderr,
        )
        return 2
    if args.trials < 1 or not 1 <= args.rss_at <= args.trials:
        print(
            "mp3rl bench sweep-overhead: error: --trials must be >= 1 and --rss-at within 1..--trials", file=sys.stderr
        )
        return 2
    out = Path(args.out).resolve() if args.out else Path(tempfile.mkdtemp(prefix="mp3rl-bench-sweep-"))
    out.mkdir(parents=True, exist_ok=True)
    print(f"load before: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} CPUs; output in {out}", flush=True)
    try:
        if "sweep" not in skip:
            r = bench_sweep(args.trials, out, args.tracking_uri, args.cpus_per_trial, args.rss_at, not args.no_reuse)
            print(
                f"sweep: {r['finished']} finished, {r['failed']} failed of {r['trials']} one-iteration trials in "
                f"{r['wall_s']:.0f} s on {r['cluster_cpus']:g} Ray CPUs ({r['concurrency']:g} at once), processes "
                f"{'fresh per trial' if args.no_reuse else 'reused'}; load {os.getloadavg()[0]:.2f}"
            )
            print(
                f"  per trial amortised: {r['per_trial_s']:.2f} s wall, of which the iteration "
                f"{r['iteration_s_per_trial']:.2f} s, platform overhead {r['overhead_s_per_trial']:.2f} s "
                f"(goal <= 1.5 s)"
            )
            print(
                f"  driver RSS after trial {r['rss_at']}: {r['rss_first_mb']:.0f} MiB, after trial {r['trials']}: "
                f"{r['rss_last_mb']:.0f} MiB, growth {100 * r['rss_growth']:+.1f} % (goal <= 10 %)",
                flush=True,
            )
            if r["worker_rss"]:
                print(
                    f"  trial processes' peak RSS (trial {r['rss_at']} -> last): "
                    + ", ".join(f"{kind} {a:.0f} -> {b:.0f} MiB" for kind, (a, b) in r["worker_rss"].items()),
                    flush=True,
                )
                for kind, (a, b) in r["worker_rss"].items():
                    figure(f"sweep.trial_process.{kind}_rss_growth", b / a - 1.0, "fraction")
            figure("sweep.per_trial_s", r["per_trial_s"], "s")
            figure("sweep.overhead_s_per_trial", r["overhead_s_per_trial"], "s")
            figure("sweep.driver_rss_growth", r["rss_growth"], "fraction")
        if "parts" in skip and "report" in skip:
            return 0
        if "parts" not in skip:
            p = bench_parts(args.parts_repeats, out, args.cpus_per_trial)
            print(
                f"parts (median of {args.parts_repeats}, alone): placement group {p['placement_group_s']:.2f} s, "
                f"actor start (learner + rollout actor) {p['actor_start_s']:.2f} s, the same actors reset for "
                f"another trial {p['actor_reset_s']:.2f} s, MLflow run creation "
                f"{p['mlflow_run_s']:.2f} s, checkpoint (save + upload) {p['checkpoint_s']:.2f} s",
                flush=True,
            )
            for part in ("placement_group_s", "actor_start_s", "actor_reset_s", "mlflow_run_s", "checkpoint_s"):
                figure(f"sweep.parts.{part}", p[part], "s")
        if "report" not in skip:
            r = bench_report(args.report_runs, args.report_evals, out, args.report_reps)
            print(
                f"report: {r['runs']:,} synthetic runs x {r['evals']} evaluations: store written in "
                f"{r['write_s']:.0f} s; loading {r['load_s']:.1f} s; mp3rl report {r['report_s']:.1f} s in all "
                f"(goal <= 120 s); load {os.getloadavg()[0]:.2f}",
                flush=True,
            )
            figure("sweep.report.load_s", r["load_s"], "s")
            figure("sweep.report.report_s", r["report_s"], "s")
    finally:
        if not args.out and not args.keep:
            shutil.rmtree(out, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
