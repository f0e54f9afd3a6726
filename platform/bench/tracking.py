"""``mp3rl bench tracking``: the tracking server under a cluster's load, and a trial's speed with a slow server.

1. **Load** - ``--trials`` (e.g. ``8,64,256``) simulated trials at once, each a thread that replays the platform's
   own write pattern through the platform's own :class:`~mp3rl.platform.tracking.RunTracker` (its retrying client
   and background writer): the run-creation burst (experiment lookup, ``create_run`` with the ``mp3rl.*`` tags,
   :data:`PARAMS` config params in batches of 100, ``config.yaml``, the overrides tag, ``layout.json``); then one
   batch of :data:`ITERATION_METRICS` metrics per iteration every ``--iteration-s`` seconds (evaluation metrics every
   ``--eval-every``-th), sent by the run's writer at most once every ``--write-interval-s`` (the platform's 5 s; 0:
   each call as soon as the previous one is answered), a checkpoint every ``--checkpoint-every`` iterations (what
   :meth:`~mp3rl.platform.trial.TrialSession.save` asks of the tracker: the records not yet in the store, no call);
   at the end the final checkpoint's upload (``--checkpoint-kb``) and ``FINISHED``. A trial runs
   ``--iterations`` iterations or ``--duration-s`` seconds of them after its run exists, whichever comes first; the
   whole load is cut off ``--duration-s`` + ``--grace-s`` after it started. Printed per trial count: MLflow calls/s (every attempt the retrying client made),
   latency p50/p99 of a call, failed attempts, trials that failed, the time the training loops waited on tracking
   (hand-overs) as a share of their wall time, and whether every write is in the store
   afterwards (each run FINISHED with all its params, tags, metric keys and every step of ``env_steps`` and of one
   evaluation metric). The benchmark's own process runs every simulated trial (threads): its CPU time is printed
   too, since on this machine it shares the cores with the server and the database.
2. **Delay** - one real trial (the platform's :class:`~mp3rl.platform.trial.TrialSession`: Ray actors, PPO on the
   demo's task) against the fast server and against the same server behind a loopback proxy that holds every
   request ``--delay-s`` seconds, alternating, ``--delay-rounds`` times. Printed: env steps/s over the iteration
   loop (every iteration but the first, whose actors warm up, and the last, which uploads the final checkpoint;
   checkpoints every ``--trial-checkpoint-every`` iterations included, each carrying the records not yet in the
   store), the
   ratio delayed / fast, and the same with ``--sync`` writes (each ``log`` waits for its call: the platform before
   the background writer) for comparison.

3. **Report** - ``mp3rl report`` on a synthetic store shaped like the paper's Meta-World sweep with full histories
   (:func:`write_metaworld_store`: ``--report-runs`` x ``--report-iterations`` x the 43 metrics above), timed with
   its loading of the one metric it reports (``eval/success_rate``) timed alone. ``--report-full-share`` writes the
   full histories for a share of the runs only (the full store is about 60 GB of SQLite); several shares give a store
   each, written, measured and deleted in turn, so that the rows show what the other metrics' volume adds. Both are
   timed from a cold page cache (the store's pages dropped from memory first), with the bytes the process read.

The server: by default what ``mp3rl server`` runs (:mod:`~mp3rl.platform.tracking_server`: a throwaway PostgreSQL on
127.0.0.1 and ``mlflow server`` in front of it), started for the benchmark and stopped after it; ``--tracking-uri``
uses a running one instead (loopback only). ``--skip load,delay`` leaves parts out.
"""

from __future__ import annotations

import argparse
import contextlib
import http.server
import os
import sys
import tempfile
import threading
import time
import urllib.parse
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mp3rl.analysis import run_schema as schema
from mp3rl.platform.bench import figure
from mp3rl.platform.tracking_writer import DEFAULT_MIN_INTERVAL_S

#: The metrics of one iteration: the platform's own keys (:mod:`~mp3rl.analysis.run_schema`) and a PPO-family
#: learner's, 40 in all (a trial's iteration logs 35-45 depending on the algorithm and its rollout actors).
ITERATION_METRICS = (
    schema.ENV_STEPS_METRIC,
    schema.ITERATION_METRIC,
    *schema.TRAIN_KEYS,
    schema.ACTOR_RESTARTS_METRIC,
    schema.RESAMPLED_BATCHES_METRIC,
    schema.SAMPLE_TIME_METRIC,
    schema.UPDATE_TIME_METRIC,
    schema.EVAL_TIME_METRIC,
    schema.ITERATION_TIME_METRIC,
    schema.ENV_STEPS_PER_S_METRIC,
    *(f"{schema.PEAK_RSS_PREFIX}{p}" for p in ("driver", "learner", "rollout0", "rollout1", "rollout2", "rollout3")),
    *(f"loss/{k}" for k in ("policy", "critic", "surrogate", "trust_region", "ratio_mean", "grad_norm")),
    *(f"loss/{k}" for k in ("clip_fraction", "dual_success", "entropy", "kl_mean", "kl_max", "value_mean")),
    *(f"train/{k}" for k in ("entropy", "return_mean", "return_max", "decision_reward", "theta_norm", "updates")),
    *(f"train/{k}" for k in ("advantage_mean", "advantage_std", "value_target_mean", "explained_variance")),
)
#: Evaluation metrics, logged with every ``--eval-every``-th iteration's batch.
EVAL_METRICS = (schema.EVAL_RETURN, schema.EVAL_SUCCESS_RATE, schema.EVAL_EPISODE_LENGTH)
PARAMS = 60  #: config params of a trial (a preset's flattened config has 50-70)
LOOPBACK = ("127.0.0.1", "localhost", "::1")
DEMO_TASK = "mp3rl/Reacher5dSparse-v0"
PARTS = frozenset({"load", "delay", "report"})


# ------------------------------------------------------------------------------------------- a delaying proxy


class DelayProxy:
    """An HTTP proxy on 127.0.0.1 that forwards every request to ``upstream`` after holding it ``delay_s`` seconds
    (a tracking server that answers every call ``delay_s`` late). Bodies are read whole and forwarded with their
    length; the answer's body likewise (MLflow's REST calls and artifact uploads are plain requests)."""

    HOP_BY_HOP = frozenset(
        {"connection", "keep-alive", "transfer-encoding", "content-encoding", "content-length", "host", "upgrade"}
    )

    def __init__(self, upstream: str, delay_s: float):
        if delay_s < 0:
            raise ValueError(f"delay_s: expected seconds >= 0, got {delay_s}")
        self.upstream, self.delay_s = upstream.rstrip("/"), delay_s
        self.requests = 0
        proxy = self
        local = threading.local()

        class Handler(http.server.BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def log_message(self, *args):  # quiet: the benchmark prints its own figures
                pass

            def _forward(self):
                import requests

                session = getattr(local, "session", None)
                if session is None:
                    session = local.session = requests.Session()
                length = int(self.headers.get("Content-Length") or 0)
                body = self.rfile.read(length) if length else None
                headers = {k: v for k, v in self.headers.items() if k.lower() not in proxy.HOP_BY_HOP}
                time.sleep(proxy.delay_s)
                proxy.requests += 1
                try:
                    answer = session.request(
                        self.command, proxy.upstream + self.path, data=body, headers=headers, allow_redirects=False
                    )
                except requests.RequestException as err:
                    self.send_error(502, f"upstream: {type(err).__name__}")
                    return
                content = answer.content
                self.send_response(answer.status_code)
                for key, value in answer.headers.items():
                    if key.lower() not in proxy.HOP_BY_HOP:
                        self.send_header(key, value)
                self.send_header("Content-Length", str(len(content)))
                self.end_headers()
                if self.command != "HEAD":
                    self.wfile.write(content)

            do_GET = do_POST = do_PUT = do_PATCH = do_DELETE = do_HEAD = _forward

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, name="delay-proxy", daemon=True)

    @property
    def uri(self) -> str:
        return f"http://127.0.0.1:{self.server.server_address[1]}"

    def __enter__(self) -> DelayProxy:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.server.shutdown()
        self.server.server_close()


# ---------------------------------------------------------------------------------------------- the server


def check_loopback(uri: str) -> None:
    """Refuse a tracking URI that is not on this machine (the benchmark loads a server hard: never a shared one)."""
    parsed = urllib.parse.urlparse(uri)
    if parsed.scheme in ("http", "https") and parsed.hostname not in LOOPBACK:
        raise ValueError(f"--tracking-uri: {uri!r} is not a loopback address ({', '.join(LOOPBACK)})")


@contextlib.contextmanager
def tracking_server(uri: str | None, out: Path, workers: int | None = None):
    """``uri`` as it is, or a throwaway PostgreSQL + ``mlflow server`` as ``mp3rl server`` starts them, with
    ``workers`` workers (default: ``mp3rl server``'s for this machine) and the connection pools that go with them
    (stopped on exit); yields ``(tracking URI, what serves it, CPU seconds the server and its database have used
    so far: a function giving ``{"server": s, "database": s}``, None for a given URI)``."""
    if uri is not None:
        check_loopback(uri)
        yield uri, "given by --tracking-uri", None
        return
    from mp3rl.platform.tracking_server import ServerSizing, TrackingServer, throwaway_postgres

    sizing = ServerSizing.for_machine(workers)
    with throwaway_postgres(max_connections=sizing.postgres_connections) as database:
        with TrackingServer(
            database.uri, out / "artifacts", log_path=out / "mlflow-server.log", sizing=sizing
        ) as server:
            postmaster = int((database.data / "postmaster.pid").read_text().split()[0])
            roots = [server.proc.pid, postmaster]
            yield (
                server.uri,
                f"mp3rl server: PostgreSQL, {sizing.describe()}",
                lambda: {"server": tree_cpu_s(roots[:1]), "database": tree_cpu_s(roots[1:])},
            )


def tree_cpu_s(pids: list[int]) -> float:
    """CPU seconds (user + system) the processes ``pids`` and their descendants have used, the ended ones among
    them included (each live process's own times and those of its children that it has waited for)."""
    import psutil

    total = 0.0
    for pid in pids:
        try:
            root = psutil.Process(pid)
            tree = [root, *root.children(recursive=True)]
        except psutil.NoSuchProcess:
            continue
        for proc in tree:
            try:
                t = proc.cpu_times()
            except psutil.NoSuchProcess:
                continue
            total += t.user + t.system + t.children_user + t.children_system
    return total


# ------------------------------------------------------------------------------------------- load: the trials


@dataclass
class CallStats:
    """Every MLflow attempt of the load: (start s, latency s, ok) and the trials' time spent waiting on tracking."""

    lock: threading.Lock = field(default_factory=threading.Lock)
    calls: list[tuple[float, float, bool]] = field(default_factory=list)
    names: list[str] = field(default_factory=list)  # the client method of each entry of calls
    iterations: int = 0  # iterations handed over by every trial, those still running at the cut-off included

    def add(self, start: float, latency: float, ok: bool, name: str = "") -> None:
        with self.lock:
            self.calls.append((start, latency, ok))
            self.names.append(name)


class TimedClient:
    """An ``MlflowClient`` whose method calls are timed into :class:`CallStats` (one entry per attempt: it sits
    under the platform's retrying client)."""

    def __init__(self, inner: Any, stats: CallStats):
        self.inner, self.stats = inner, stats

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self.inner, name)
        if not callable(attr) or name.startswith("_"):
            return attr

        def call(*args, **kwargs):
            t = time.perf_counter()
            ok = False
            try:
                result = attr(*args, **kwargs)
                ok = True
                return result
            finally:
                self.stats.add(t, time.perf_counter() - t, ok, name)

        return call


@dataclass
class TrialResult:
    run_id: str | None = None
    steps: list[int] = field(default_factory=list)  # env steps handed over, in order
    evaluated: list[int] = field(default_factory=list)  # the steps that carried the evaluation metrics
    wall_s: float = 0.0  # from the first iteration to the end of the last one
    waited_s: float = 0.0  # of which in tracker calls (hand-over, a checkpoint's records not yet in the store)
    error: str | None = None


def simulated_trial(
    uri: str,
    sweep: str,
    index: int,
    stats: CallStats,
    iteration_s: float,
    iterations: int,
    duration_s: float,
    eval_every: int,
    checkpoint_every: int,
    checkpoint_kb: int,
    background: bool,
    start_gate: threading.Event,
    write_interval_s: float = DEFAULT_MIN_INTERVAL_S,
) -> TrialResult:
    """One simulated trial (see the module docstring); never raises: a failure is in ``TrialResult.error``."""
    from mp3rl.platform.sweep_spec import TrialSpec
    from mp3rl.platform.tracking import RunTracker

    result = TrialResult()
    trial = TrialSpec(
        trial_id=f"{index:05d}",
        label="bench",
        algorithm="ppo",
        task="mp3rl/MetaWorld-bench-v3",
        seed=index,
        overrides={"lr": 3e-4},
        grid={},
        budget_env_steps=iterations * 1000,
    )
    config = {"section": {f"key{j:02d}": j * 0.5 for j in range(PARAMS)}}
    rng = np.random.default_rng(index)
    start_gate.wait()
    tracker = RunTracker(
        uri, sweep, trial, config, {schema.EXPERIMENT_TAG: "bench"}, background, write_interval_s=write_interval_s
    )
    tracker.client.inner = TimedClient(tracker.client.inner, stats)
    try:
        tracker.start()
        tracker.log_dict({"learner": {"node": "bench"}, "rollout": [{"node": "bench"}]}, schema.LAYOUT_ARTIFACT)
        t0 = time.perf_counter()
        deadline = t0 + duration_s
        for it in range(1, iterations + 1):
            if time.perf_counter() >= deadline:
                break
            time.sleep(iteration_s)  # the iteration's sampling and update
            step = it * 1000
            values = {k: float(rng.normal()) for k in ITERATION_METRICS}
            values[schema.ENV_STEPS_METRIC], values[schema.ITERATION_METRIC] = float(step), float(it)
            if it % eval_every == 0:
                values.update({k: float(rng.uniform()) for k in EVAL_METRICS})
                result.evaluated.append(step)
            w = time.perf_counter()
            tracker.log([(step, values)])
            result.steps.append(step)
            with stats.lock:
                stats.iterations += 1
            if it % checkpoint_every == 0:  # what TrialSession.save asks of the tracker
                tracker.unwritten_records()
            result.waited_s += time.perf_counter() - w
        result.wall_s = time.perf_counter() - t0
        with tempfile.TemporaryDirectory(prefix="mp3rl-bench-ckpt-") as tmp:
            (Path(tmp) / "trial_state.pt").write_bytes(os.urandom(checkpoint_kb * 1024))
            tracker.log_artifacts(tmp, schema.CHECKPOINT_ARTIFACT_DIR)
        tracker.finish()
    except Exception as err:
        result.error = f"{type(err).__name__}: {str(err)[:300]}"
    result.run_id = tracker.run_id
    return result


def verify(uri: str, results: list[TrialResult], threads: int = 8) -> list[str]:
    """What is missing from the store: per trial, its run FINISHED with every param, tag, metric key, every step of
    ``env_steps`` and of the evaluation metric. Returns one line per problem (empty: all there)."""
    from mp3rl.platform.tracking import client as make_client

    c = make_client(uri)

    def check(r: TrialResult) -> list[str]:
        if r.run_id is None:
            return [f"trial without a run ({r.error})"]
        run = c.get_run(r.run_id)
        problems = []
        if run.info.status != "FINISHED":
            problems.append(f"{r.run_id}: status {run.info.status}")
        if len(run.data.params) != PARAMS:
            problems.append(f"{r.run_id}: {len(run.data.params)} of {PARAMS} params")
        for tag in (schema.TRIAL_ID_TAG, schema.OVERRIDES_TAG, schema.SEED_TAG):
            if tag not in run.data.tags:
                problems.append(f"{r.run_id}: tag {tag} missing")
        keys = set(ITERATION_METRICS) | (set(EVAL_METRICS) if r.evaluated else set())
        if r.steps and set(run.data.metrics) != keys:
            problems.append(f"{r.run_id}: metric keys differ by {sorted(keys ^ set(run.data.metrics))}")
        for metric, expected in ((schema.ENV_STEPS_METRIC, r.steps), (schema.EVAL_SUCCESS_RATE, r.evaluated)):
            got = sorted(m.step for m in c.get_metric_history(r.run_id, metric)) if expected else []
            if got != expected:
                problems.append(f"{r.run_id}: {metric} has {len(got)} of {len(expected)} steps")
        return problems

    with ThreadPoolExecutor(max_workers=threads) as pool:
        return [p for problems in pool.map(check, results) for p in problems]


def run_load(
    uri: str,
    trials: int,
    iteration_s: float,
    iterations: int,
    duration_s: float,
    grace_s: float,
    eval_every: int,
    checkpoint_every: int,
    checkpoint_kb: int,
    background: bool = True,
    server_cpu: Any = None,
    write_interval_s: float = DEFAULT_MIN_INTERVAL_S,
) -> dict[str, Any]:
    """``trials`` simulated trials at once against ``uri``, each in a new experiment; returns the figures.
    ``server_cpu``: a function giving the CPU seconds the server and its database have used so far (``None``: not
    known), read before and after the trials. ``write_interval_s``: the trials' writers' least time between calls."""
    sweep = f"bench-tracking-{trials}-{os.getpid()}-{int(time.time())}"
    from mp3rl.platform.tracking import ensure_experiment

    ensure_experiment(uri, sweep)
    stats = CallStats()
    gate = threading.Event()
    server0 = server_cpu() if server_cpu is not None else None
    cpu0, t0 = time.process_time(), time.perf_counter()
    deadline = t0 + duration_s  # and the runs' creation: each trial iterates duration_s after its run exists
    pool = ThreadPoolExecutor(max_workers=trials, thread_name_prefix="trial")
    futures = [
        pool.submit(
            simulated_trial,
            uri,
            sweep,
            i,
            stats,
            iteration_s,
            iterations,
            duration_s,
            eval_every,
            checkpoint_every,
            checkpoint_kb,
            background,
            gate,
            write_interval_s,
        )
        for i in range(trials)
    ]
    gate.set()  # every trial starts at once: the run-creation burst of a sweep's first wave
    results, unfinished = [], 0
    for f in futures:
        remaining = deadline + grace_s - time.perf_counter()
        try:
            results.append(f.result(timeout=max(0.0, remaining)))
        except TimeoutError:
            unfinished += 1
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    server_s = {k: v - server0[k] for k, v in server_cpu().items()} if server0 is not None else {}
    pool.shutdown(wait=False, cancel_futures=True)
    with stats.lock:
        calls, names = list(stats.calls), list(stats.names)
    by_method: dict[str, list[float]] = {}
    for (_, lat, _), name in zip(calls, names, strict=True):
        by_method.setdefault(name, []).append(lat)
    latencies = np.array([lat for _, lat, _ in calls]) if calls else np.zeros(1)
    failed_attempts = sum(1 for *_, ok in calls if not ok)
    problems = verify(uri, [r for r in results if r.error is None]) if not unfinished else []
    waited = sum(r.waited_s for r in results)
    loop_wall = sum(r.wall_s for r in results)
    return {
        "trials": trials,
        "background": background,
        "wall_s": wall,
        "calls": len(calls),
        "calls_per_s": len(calls) / wall,
        "p50_s": float(np.percentile(latencies, 50)),
        "p99_s": float(np.percentile(latencies, 99)),
        "failed_attempts": failed_attempts,
        "failed_trials": sum(1 for r in results if r.error is not None),
        "unfinished": unfinished,
        "errors": sorted({r.error for r in results if r.error})[:3],
        "iterations": stats.iterations,
        "waited_share": waited / loop_wall if loop_wall else 0.0,
        "missing": problems,
        # None: not checked, trials were still running at the cut-off
        "all_written": None if unfinished else not problems and all(r.error is None for r in results),
        "cpu_s": cpu,
        "server_cpu_s": server_s["server"] if server0 is not None else float("nan"),
        "database_cpu_s": server_s["database"] if server0 is not None else float("nan"),
        "methods": {
            name: (len(lats), float(np.percentile(lats, 50)), float(np.percentile(lats, 99)))
            for name, lats in sorted(by_method.items(), key=lambda kv: -len(kv[1]))
        },
        "server_ms_per_call": 1000 * sum(server_s.values()) / max(1, len(calls)) if server0 else float("nan"),
        "trial_s": loop_wall,
        "load_avg": os.getloadavg()[0],  # the machine's 1-minute load at the end: the run's last minute
    }


def written(r: dict[str, Any]) -> str:
    """``yes`` / ``NO`` / ``not checked`` (trials were still running when the load was cut off)."""
    return "not checked" if r["all_written"] is None else "yes" if r["all_written"] else "NO"


def method_line(r: dict[str, Any]) -> str:
    """Server CPU split and the calls by client method (count, p50 / p99 s) of one load row."""
    methods = ", ".join(f"{name} {n} ({p50:.2f} / {p99:.2f} s)" for name, (n, p50, p99) in r["methods"].items())
    return (
        f"server CPU {r['server_cpu_s']:.0f} s + database {r['database_cpu_s']:.0f} s; calls by method "
        f"(count, p50 / p99): {methods}"
    )


def print_load(rows: list[dict[str, Any]], iteration_s: float) -> None:
    print(
        f"\nload: simulated trials at once, {len(ITERATION_METRICS)} metrics per iteration every {iteration_s:g} s "
        "(MLflow calls: every attempt of the retrying client)"
    )
    print(
        f"{'trials':>7} {'wall s':>7} {'calls':>7} {'calls/s':>8} {'p50 s':>7} {'p99 s':>7} {'failed':>7} "
        f"{'failed':>7} {'running':>7} {'iters':>7} {'loop':>6} {'bench':>6} {'server':>7} {'server':>7}  all written"
    )
    print(
        f"{'':>7} {'':>7} {'':>7} {'':>8} {'':>7} {'':>7} {'calls':>7} {'trials':>7} {'at end':>7} {'':>7} {'waits':>6} {'CPU s':>6} "
        f"{'CPU s':>7} {'ms/call':>7}"
    )
    for r in rows:
        print(
            f"{r['trials']:>7}{'' if r['background'] else ' (sync)'} {r['wall_s']:>7.1f} {r['calls']:>7} {r['calls_per_s']:>8.1f} {r['p50_s']:>7.3f} "
            f"{r['p99_s']:>7.3f} {r['failed_attempts']:>7} {r['failed_trials']:>7} {r['unfinished']:>7} "
            f"{r['iterations']:>7} "
            f"{100 * r['waited_share']:>5.1f}% {r['cpu_s']:>6.0f} {r['server_cpu_s'] + r['database_cpu_s']:>7.0f} "
            f"{r['server_ms_per_call']:>7.1f}  {written(r)}"
        )
        for line in r["errors"] + r["missing"][:5]:
            print(f"{'':>9}{line}")
        print(f"{'':>9}{method_line(r)}")
        n = f"t{r['trials']}" if r["background"] else f"sync.t{r['trials']}"
        figure(f"tracking.load.{n}.calls_per_s", r["calls_per_s"], "calls/s")
        figure(f"tracking.load.{n}.p50_s", r["p50_s"], "s")
        figure(f"tracking.load.{n}.p99_s", r["p99_s"], "s")
        figure(f"tracking.load.{n}.failed_calls", r["failed_attempts"], "calls")
        figure(f"tracking.load.{n}.failed_trials", r["failed_trials"], "trials")
        figure(f"tracking.load.{n}.loop_wait_share", r["waited_share"], "fraction")
        figure(f"tracking.load.{n}.unfinished_trials", r["unfinished"], "trials")
        if r["all_written"] is not None:
            figure(f"tracking.load.{n}.all_written", float(r["all_written"]), "bool")
        if r["server_cpu_s"] == r["server_cpu_s"]:  # known (not NaN): the server was started here
            figure(f"tracking.load.{n}.server_cpu_ms_per_call", r["server_ms_per_call"], "ms")


# --------------------------------------------------------------------------------- delay: one real trial


def delay_sweep_document(uri: str, out: Path, iterations: int, checkpoint_every: int) -> dict[str, Any]:
    """PPO on the demo's task with the demo's layout (one rollout actor of 8 envs, 0.5 CPU each), ``iterations``
    iterations of the preset's 16,000 env steps, no video."""
    return {
        "name": f"bench-tracking-delay-{os.getpid()}",
        "tasks": [DEMO_TASK],
        "algorithms": [{"algorithm": "ppo", "label": "PPO"}],
        "seeds": 1,
        "budget": {"env_steps": 16_000 * iterations},
        "evaluation": {"every": 1, "episodes": 10, "deterministic": True, "video": False},
        "resources": {"rollout_actors": 1, "envs_per_actor": 8, "cpus_per_actor": 0.5, "learner_cpus": 0.5},
        "checkpoint": {"every": checkpoint_every, "keep": 2},
        "failure": {"max_failures": 0},
        "tracking_uri": uri,
        "storage_path": str(out / "runs"),
    }


def run_trial(
    uri: str, out: Path, iterations: int, checkpoint_every: int, background: bool, seed: int, name: str = ""
) -> dict:
    """One trial as ``mp3rl train`` runs it (a checkpoint every ``checkpoint_every`` iterations, each followed by
    the records not yet in the store), in a sweep of its own (``name`` tells the runs of one call apart: the fast and the delayed
    server write into the same store, and a sweep whose trial is FINISHED already is not trained again); returns env
    steps/s over iterations 2..n-1, the whole trial's wall time and the time its checkpoints' saves took."""
    from mp3rl.platform.ray_cluster import init_ray
    from mp3rl.platform.sweep_spec import validate_sweep
    from mp3rl.platform.trial import TrialSession
    from mp3rl.platform.trial_loop import TrialSettings

    doc = delay_sweep_document(uri, out, iterations, checkpoint_every)
    doc["name"] += f"-{seed}-{'bg' if background else 'sync'}{'-' + name if name else ''}"
    sweep = validate_sweep(doc)
    trial = sweep.trials[0]
    init_ray()
    t_start = time.perf_counter()
    session = TrialSession(sweep.spec.name, trial, TrialSettings.of(sweep.spec), uri)
    session.tracker.background = background
    start_s = time.perf_counter() - t_start
    waited = [0.0]  # seconds the loop spent in the tracker's log (hand-over) and flush

    def timed(call):
        def wrapper(*args, **kwargs):
            t = time.perf_counter()
            try:
                return call(*args, **kwargs)
            finally:
                waited[0] += time.perf_counter() - t

        return wrapper

    session.tracker.log = timed(session.tracker.log)
    session.tracker.flush = timed(session.tracker.flush)
    marks: list[tuple[float, int, float]] = []
    it, save_s = 0, 0.0
    try:
        while not session.done:
            session.step()
            it += 1
            if not session.done and it % checkpoint_every == 0:
                t = time.perf_counter()
                session.save(out / "runs" / f"{doc['name']}-checkpoint_{it:06d}")  # carries the unwritten records
                save_s += time.perf_counter() - t
            marks.append((time.perf_counter(), session.env_steps, waited[0]))
    finally:
        session.close()
    wall = time.perf_counter() - t_start
    if len(marks) < 3:
        raise RuntimeError(
            f"trial {doc['name']}: {len(marks)} iterations ran, the loop's rate needs 3 (--trial-iterations)"
        )
    (t1, s1, w1), (t2, s2, w2) = marks[0], marks[-2]
    return {
        "tracking_share": (w2 - w1) / (t2 - t1),
        "steps_per_s": (s2 - s1) / (t2 - t1),
        "steps_per_s_without_saves": (s2 - s1) / max(t2 - t1 - save_s, 1e-9),
        "wall_s": wall,
        "start_s": start_s,
        "iterations": it,
        "save_s": save_s,
        "loop_s": t2 - t1,
    }


def run_delay(
    uri: str, out: Path, delay_s: float, rounds: int, iterations: int, checkpoint_every: int, sync: bool
) -> dict[str, Any]:
    """Fast vs delayed server, alternating (the machine is shared: a slow spell hits both alike)."""
    modes = [True, False] if sync else [True]
    got: dict[tuple[bool, bool], list[dict]] = {(bg, d): [] for bg in modes for d in (False, True)}
    with DelayProxy(uri, delay_s) as proxy:
        for r in range(rounds):
            for background in modes:
                order = (False, True) if r % 2 == 0 else (True, False)
                for delayed in order:
                    res = run_trial(
                        proxy.uri if delayed else uri,
                        out,
                        iterations,
                        checkpoint_every,
                        background,
                        seed=r,
                        name="delayed" if delayed else "fast",
                    )
                    got[(background, delayed)].append(res)
                    print(
                        f"  round {r + 1}: {'background' if background else 'sync'} writes, "
                        f"{'delayed' if delayed else 'fast'} server: {res['steps_per_s']:.0f} env steps/s over the "
                        f"loop; trial {res['wall_s']:.1f} s (its run start {res['start_s']:.1f} s; checkpoint saves "
                        f"{res['save_s']:.2f} s)",
                        flush=True,
                    )
    return {
        mode: {
            "fast": float(np.median([x["steps_per_s"] for x in got[(mode, False)]])),
            "delayed": float(np.median([x["steps_per_s"] for x in got[(mode, True)]])),
            "fast_wall": float(np.median([x["wall_s"] for x in got[(mode, False)]])),
            "delayed_wall": float(np.median([x["wall_s"] for x in got[(mode, True)]])),
            "fast_save": float(np.median([x["save_s"] for x in got[(mode, False)]])),
            "fast_without_saves": float(np.median([x["steps_per_s_without_saves"] for x in got[(mode, False)]])),
            "delayed_without_saves": float(np.median([x["steps_per_s_without_saves"] for x in got[(mode, True)]])),
            "delayed_save": float(np.median([x["save_s"] for x in got[(mode, True)]])),
            "delayed_loop": float(np.median([x["loop_s"] for x in got[(mode, True)]])),
            "fast_tracking_share": float(np.median([x["tracking_share"] for x in got[(mode, False)]])),
            "delayed_tracking_share": float(np.median([x["tracking_share"] for x in got[(mode, True)]])),
            "rounds": rounds,
            "delay_s": delay_s,
            "iterations": iterations,
            "checkpoint_every": checkpoint_every,
            "load_avg": os.getloadavg()[0],
        }
        for mode in modes
    }


def tracking_bound_ratio(r: dict[str, Any]) -> float:
    """Delayed / fast env steps/s if the two trials differed only in the time their loops spent in the tracker:
    ``(1 - delayed share) / (1 - fast share)``; unlike the measured ratio, other work on the machine cancels out."""
    return (1.0 - r["delayed_tracking_share"]) / (1.0 - r["fast_tracking_share"])


def print_delay(res: dict[bool, dict[str, float]], delay_s: float) -> None:
    print(f"\ndelay: one PPO trial on {DEMO_TASK}, server fast vs every call held {delay_s:g} s (medians)")
    for background, r in res.items():
        name = "background" if background else "sync"
        ratio = r["delayed"] / r["fast"]
        print(
            f"  {name:>10} writes: {r['fast']:.0f} -> {r['delayed']:.0f} env steps/s over the loop = {ratio:.3f} "
            f"(goal >= 0.95); whole trial {r['fast_wall']:.1f} -> {r['delayed_wall']:.1f} s"
        )
        print(
            f"  {'':>10}  checkpoint saves: {r['fast_save']:.2f} -> {r['delayed_save']:.2f} s"
            f", {100 * r['delayed_save'] / r['delayed_loop']:.1f}% of the delayed trial's timed loop; without the saves' "
            f"time: {r['fast_without_saves']:.0f} -> {r['delayed_without_saves']:.0f} env steps/s = "
            f"{r['delayed_without_saves'] / r['fast_without_saves']:.3f}"
        )
        print(
            f"  {'':>10}  time in the tracker (hand-overs) over the loop: {100 * r['fast_tracking_share']:.2f}% "
            f"-> {100 * r['delayed_tracking_share']:.2f}%: the delayed server costs the loop "
            f"{100 * (r['delayed_tracking_share'] - r['fast_tracking_share']):.2f}% of its time, a ratio of "
            f"{tracking_bound_ratio(r):.3f} whatever the machine's load"
        )
        figure(f"tracking.delay.{name}.delayed_save_s", r["delayed_save"], "s")
        figure(f"tracking.delay.{name}.tracking_bound_ratio", tracking_bound_ratio(r), "ratio")
        figure(f"tracking.delay.{name}.steps_per_s_ratio", ratio, "ratio")
        figure(f"tracking.delay.{name}.fast_steps_per_s", r["fast"], "steps/s")
        figure(f"tracking.delay.{name}.delayed_steps_per_s", r["delayed"], "steps/s")


# ------------------------------------------------------------------------------- report: reading at scale

REPORT_SWEEP = "bench-report-metaworld"


def write_metaworld_store(
    path: Path,
    runs: int = 8000,
    iterations: int = 600,
    full_share: float = 1.0,
    labels: int = 8,
    tasks: int = 50,
    steps_per_iteration: int = 16_667,
    seed: int = 0,
) -> dict[str, Any]:
    """A SQLite MLflow store at ``path`` shaped like the paper's Meta-World sweep with full histories: ``runs``
    FINISHED runs (``labels`` x ``tasks`` x seeds), each with the platform's tags, :data:`PARAMS` params, and
    ``iterations`` points of every metric of :data:`ITERATION_METRICS` + :data:`EVAL_METRICS` (43; evaluation after
    every iteration, as ``sweeps/metaworld50.yaml``), step = env steps. ``full_share`` < 1 writes the full histories
    for that share of the runs only (evenly spread), the others the report's ``eval/success_rate`` history alone
    (every run keeps all 43 latest values): the full store is ~290 bytes per metric point on disk (the table and its
    three indexes), about 60 GB at 8,000 x 600 x 43. Rows go straight into MLflow's tables (schema made by MLflow)
    with sqlite3, the metric points in the order of the table's primary key (key, timestamp, step, run), so that its
    index grows at its end instead of splitting pages all over the file. Returns the store's figures (uri, points,
    bytes, seconds)."""
    import sqlite3
    import uuid

    from mlflow.tracking import MlflowClient

    if path.exists():
        path.unlink()
    uri = f"sqlite:///{path}"
    experiment_id = int(MlflowClient(uri).create_experiment(REPORT_SWEEP))
    keys = (*ITERATION_METRICS, *EVAL_METRICS)
    steps = np.arange(1, iterations + 1, dtype=np.int64) * steps_per_iteration
    budget = int(steps[-1])
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    con = sqlite3.connect(path)
    con.execute("PRAGMA journal_mode=OFF")
    con.execute("PRAGMA synchronous=OFF")
    con.execute("PRAGMA cache_size=-1000000")  # 1 GB: the two run-ordered indexes' growing ends stay in memory
    full_every = max(1, round(1 / full_share)) if full_share > 0 else 0
    seeds = max(1, -(-runs // (labels * tasks)))
    now = int(time.time() * 1000)
    made: list[str] = []  # run ids
    success: dict[str, np.ndarray] = {}
    full: set[str] = set()
    for li in range(labels):
        for ti in range(tasks):
            ceiling = float(rng.uniform(0.2, 1.0))
            for s in range(seeds):
                if len(made) >= runs:
                    break
                run_id, label, task = uuid.uuid4().hex, f"algo{li}", f"mp3rl/MetaWorld-task{ti:02d}-v3"
                run_name = f"{label}/{task}/seed{s}"
                con.execute(
                    "INSERT INTO runs (run_uuid, name, source_type, source_name, entry_point_name, user_id, status, "
                    "start_time, end_time, source_version, lifecycle_stage, artifact_uri, experiment_id) VALUES "
                    "(?, ?, 'LOCAL', '', '', 'bench', 'FINISHED', ?, ?, '', 'active', ?, ?)",
                    (run_id, run_name, now, now + 1, f"{path.parent}/artifacts/{run_id}", experiment_id),
                )
                tags = {
                    "mlflow.runName": run_name,
                    schema.SWEEP_TAG: REPORT_SWEEP,
                    schema.ALGORITHM_TAG: label,
                    schema.LABEL_TAG: label,
                    schema.TASK_TAG: task,
                    schema.EXPERIMENT_TAG: "metaworld",
                    schema.SEED_TAG: str(s),
                    schema.TRIAL_ID_TAG: f"{li}_{ti}_{s}",
                    schema.BUDGET_TAG: str(budget),
                    schema.FAILURES_TAG: "0",
                    schema.OVERRIDES_TAG: "{}",
                    schema.VIDEO_TAG: "not available: bench",
                }
                con.executemany(
                    "INSERT INTO tags (key, value, run_uuid) VALUES (?, ?, ?)",
                    [(k, v, run_id) for k, v in tags.items()],
                )
                con.executemany(
                    "INSERT INTO params (key, value, run_uuid) VALUES (?, ?, ?)",
                    [(f"section.key{j:02d}", str(j * 0.5), run_id) for j in range(PARAMS)],
                )
                con.executemany(
                    "INSERT INTO latest_metrics (key, value, timestamp, step, is_nan, run_uuid) VALUES "
                    "(?, ?, ?, ?, 0, ?)",
                    [(key, 0.5, now + budget // 1000, budget, run_id) for key in keys],
                )
                success[run_id] = np.round(ceiling / (1 + np.exp(-8 * (steps / budget - 0.4 - 0.03 * li))) * 10) / 10
                if full_every and len(made) % full_every == 0:
                    full.add(run_id)
                made.append(run_id)
    timestamps, step_list = (now + steps // 1000).tolist(), steps.tolist()
    insert = "INSERT INTO metrics (key, value, timestamp, step, is_nan, run_uuid) VALUES (?, ?, ?, ?, 0, ?)"
    points = 0
    for key in sorted(keys):  # the primary key's order: key, timestamp (= step here), step, run
        ids = sorted(run_id for run_id in made if key == schema.EVAL_SUCCESS_RATE or run_id in full)
        if key == schema.EVAL_SUCCESS_RATE:
            values = np.stack([success[run_id] for run_id in ids], axis=1)
        elif key == schema.ENV_STEPS_METRIC:
            values = np.repeat(steps[:, None].astype(float), len(ids), axis=1)
        else:
            values = rng.normal(size=(iterations, len(ids)))
        for i, row in enumerate(values.tolist()):
            n = len(row)
            con.executemany(insert, zip([key] * n, row, [timestamps[i]] * n, [step_list[i]] * n, ids))
            points += n
    con.commit()
    con.close()
    return {
        "uri": uri,
        "runs": len(made),
        "points": points,
        "bytes": path.stat().st_size,
        "write_s": time.perf_counter() - t0,
        "full_runs": len(full),
    }


def evict_from_page_cache(path: Path) -> int | None:
    """Write ``path`` to disk and drop its pages from the OS page cache, so that the next read comes from disk as
    after a reboot; returns the bytes of it still cached after that (``fincore``), None where that is not known."""
    import shutil
    import subprocess

    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
        if hasattr(os, "posix_fadvise"):
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
    finally:
        os.close(fd)
    if not (hasattr(os, "posix_fadvise") and shutil.which("fincore")):
        return None
    done = subprocess.run(["fincore", "--bytes", "--noheadings", "--output", "RES", str(path)], capture_output=True)
    try:
        return int(done.stdout.split()[0])
    except (IndexError, ValueError):
        return None


def read_bytes() -> int | None:
    """Bytes this process has read from storage so far (None where the OS does not count them)."""
    import psutil

    try:
        return int(psutil.Process().io_counters().read_bytes)
    except (AttributeError, psutil.Error):
        return None


def run_report(out: Path, runs: int, iterations: int, full_share: float, reps: int) -> dict[str, Any]:
    """Write the store, then time ``mp3rl report`` on it (in this process) and
    :func:`~mp3rl.analysis.loading.load_runs` of the report's metric alone, each from a cold page cache
    (:func:`evict_from_page_cache`)."""
    import shutil

    from mp3rl.analysis.loading import load_runs
    from mp3rl.analysis.report_cli import main as report_main

    # a file per share: MLflow keeps the database engine of a store URI it has opened, so a deleted store's file
    # name is never reused in one process
    path = out / f"report-mlflow-share{full_share:g}.db"
    disk_free = shutil.disk_usage(out).free  # before the store: what a full-size one could use
    store = write_metaworld_store(path, runs, iterations, full_share)
    cached = evict_from_page_cache(path)
    read0 = read_bytes()
    args = [REPORT_SWEEP, "--metric", schema.EVAL_SUCCESS_RATE, "--tracking-uri", store["uri"]]
    args += ["--out", str(out / "report")] + (["--reps", str(reps)] if reps else [])
    t = time.perf_counter()
    code = report_main(args)
    report_s = time.perf_counter() - t
    if code != 0:
        raise RuntimeError(f"mp3rl report exited {code}")
    evict_from_page_cache(path)
    t = time.perf_counter()
    data = load_runs(REPORT_SWEEP, schema.EVAL_SUCCESS_RATE, tracking_uri=store["uri"])
    load_s = time.perf_counter() - t
    if len(data.runs) != store["runs"] or len(data.history) != store["runs"] * iterations:
        raise RuntimeError(f"loaded {len(data.runs)} runs and {len(data.history)} points of {store}")
    read1 = read_bytes()
    return {
        **store,
        "iterations": iterations,
        "load_s": load_s,
        "report_s": report_s,
        "cached_after_eviction": cached,
        "read_bytes": None if read0 is None or read1 is None else read1 - read0,
        "disk_free": disk_free,
        "load_avg": os.getloadavg()[0],
        "full_share": full_share,
    }


def print_report(r: dict[str, Any]) -> None:
    left = r["cached_after_eviction"]
    cached = "eviction not checked" if left is None else f"{left / 2**20:.1f} MiB of the store cached after eviction"
    print(
        f"\nreport: {r['runs']:,} runs x {r['iterations']} iterations, {r['full_runs']:,} of them with the full "
        f"histories of {len(ITERATION_METRICS) + len(EVAL_METRICS)} metrics, the others eval/success_rate's: "
        f"{r['points']:,} metric points, {r['bytes'] / 2**30:.1f} GiB, written in {r['write_s']:.0f} s"
    )
    print(
        f"  from a cold page cache ({cached}): mp3rl report {r['report_s']:.1f} s in all (goal <= 300 s); "
        f"loading eval/success_rate alone {r['load_s']:.1f} s"
    )
    name = f"tracking.report.share{r['full_share']:g}"
    figure(f"{name}.points", r["points"], "points")
    figure(f"{name}.load_s", r["load_s"], "s")
    figure(f"{name}.report_s", r["report_s"], "s")
    if r["read_bytes"] is not None:
        figure(f"{name}.read_gib", r["read_bytes"] / 2**30, "GiB")


# ------------------------------------------------------------------------------------------ the generated page

PAGE_MARK = "bench-tracking"  #: the page's sections are between <!-- bench-tracking:PART --> and its end mark
PAGE_HEADER = """# Benchmarks: tracking at cluster scale

Generated by `mp3rl bench tracking --page docs/benchmarks-tracking.md` (each run rewrites the sections of the parts it
ran and keeps the others; the command line of each section is in it). What is measured and how: the docstring of
`platform/bench/tracking.py`. How many trials one server holds and when to add servers: `docs/cluster.md`.

Each section names the machine it ran on, and each row the machine's 1-minute load average at its end. A load
above the machine's core count means the benchmark, the server and PostgreSQL shared the CPUs with other work: the
latencies and rates are then lower bounds of what the same server does on a machine of its own, and the server's CPU
time per call is the figure that carries over (it grows somewhat under contention too).
"""


def provenance() -> str:
    """One line: the machine, its memory, the date and the commit of a section (``mp3rl bench --write``'s)."""
    import psutil

    from mp3rl.platform.bench.page import Where

    where = Where.here()
    memory = psutil.virtual_memory().total / 2**30
    return f"Measured {where.date} on {where.machine}, {memory:.0f} GiB memory, commit {where.commit}."


def load_section(rows: list[dict[str, Any]], args: argparse.Namespace, served_by: str) -> str:
    """The load part as Markdown: one table row per trial count."""
    lines = [
        "## Load: N simulated trials against one server",
        "",
        provenance(),
        "",
        f"`mp3rl bench tracking --skip delay,report --trials {','.join(str(r['trials']) for r in rows)} "
        f"--iteration-s {args.iteration_s:g} --duration-s {args.duration_s:g} --write-interval-s "
        f"{args.write_interval_s:g}`; server: {served_by}. Each trial: the "
        f"run-creation burst, {len(ITERATION_METRICS)} metrics every {args.iteration_s:g} s (+{len(EVAL_METRICS)} "
        f"evaluation metrics every {args.eval_every}), handed to the run's writer, whose calls are at least "
        f"{args.write_interval_s:g} s apart, a checkpoint (the records not yet in the store taken into it) every {args.checkpoint_every} "
        f"iterations, a {args.checkpoint_kb} KiB final upload, FINISHED. Calls: every attempt of the retrying client; "
        "loop waits: the share of the trials' wall time spent in tracker calls (hand-overs).",
        "",
        "| trials | writes | calls | calls/s | p50 s | p99 s | failed calls | failed trials | running at the cut-off "
        "| iterations | loop waits | server CPU ms per call | all written | load avg |",
        "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['trials']} | {'background' if r['background'] else 'sync'} | {r['calls']} | {r['calls_per_s']:.1f} "
            f"| {r['p50_s']:.3f} | {r['p99_s']:.3f} | {r['failed_attempts']} | {r['failed_trials']} | {r['unfinished']} | "
            f"{r['iterations']} | {100 * r['waited_share']:.1f}% | {r['server_ms_per_call']:.1f} | "
            f"{written(r)} | "
            f"{r['load_avg']:.0f} |"
        )
    lines.append("")
    for r in rows:
        lines.append(f"- {r['trials']} trials: {method_line(r)}")
        for line in r["errors"] + r["missing"][:3]:
            lines.append(f"- {r['trials']} trials: `{line}`")
    capacity = [capacity_line(r, args.iteration_s, args.write_interval_s) for r in rows]
    if any(capacity):
        past = [str(r["trials"]) for r in rows if saturated(r, args.write_interval_s)]
        lines += [
            "",
            "### What one server holds",
            "",
            "From each row, the server's and its database's CPU per second of a trial's loop, and the trials that fill "
            f"{100 * SERVER_SHARE:.0f} % of this machine's {os.cpu_count()} cores with it (the rule of "
            "[cluster.md](cluster.md)); for iterations slower than the writer's interval each iteration is one call, "
            "so a trial costs the row's CPU per call once per iteration:",
            "",
            *(line for line in capacity if line),
        ]
        if past:
            lines += [
                "",
                f"Not from the row{'s' if len(past) > 1 else ''} of {', '.join(past)} trials: "
                f"{'their' if len(past) > 1 else 'its'} p99 latency was above the writer's "
                f"{args.write_interval_s:g} s interval (or the trials' loops waited more than "
                f"{100 * SATURATED_WAIT_SHARE:.0f} % of their time on the tracker), so the server was past what it "
                "holds: calls queued and merged, and a trial-second there is cheaper than a trial's.",
            ]
    return "\n".join(lines)


#: A load row whose trials' loops waited longer than this share of their time on the tracker saw a server past its
#: capacity (as does one whose p99 latency exceeds the writer's interval): its cost per trial-second is not used to
#: size one.
SATURATED_WAIT_SHARE = 0.2


def saturated(r: dict[str, Any], write_interval_s: float) -> bool:
    """Whether load row ``r`` saw a server past what it holds: a server that keeps up answers a run's call before
    the run's writer sends the next one, so its p99 latency stays within the writer's interval (at least 1 s)."""
    return r["waited_share"] > SATURATED_WAIT_SHARE or r["p99_s"] > max(write_interval_s, 1.0)


#: The share of a server's cores that its load should stay under, so that its queues stay short (a rule of thumb for
#: a queue of requests; above it, waiting grows steeply).
SERVER_SHARE = 0.7


def capacity_line(r: dict[str, Any], iteration_s: float, write_interval_s: float) -> str:
    """One Markdown bullet: the trials one server of this machine holds, from load row ``r`` ('' where the server's
    CPU is not known, a server of the user's, or where the row saw a server past its capacity)."""
    cpu_s = r["server_cpu_s"] + r["database_cpu_s"]
    if not (cpu_s == cpu_s and r["trial_s"] > 0 and cpu_s > 0) or saturated(r, write_interval_s):
        return ""
    per_trial_s = cpu_s / r["trial_s"]  # CPU seconds per second of one trial's loop
    cores = os.cpu_count() or 1
    slow = [t for t in (5.0, 15.0, 60.0) if t >= max(iteration_s, write_interval_s)]
    at_slow = ", ".join(f"~{SERVER_SHARE * cores * t / (r['server_ms_per_call'] / 1000):,.0f} at {t:g} s" for t in slow)
    return (
        f"- {r['trials']} trials: {1000 * per_trial_s:.1f} ms of CPU per trial-second, so ~"
        f"{SERVER_SHARE * cores / per_trial_s:,.0f} trials at {iteration_s:g} s per iteration"
        + (f"; {r['server_ms_per_call']:.1f} ms per call, so {at_slow} per iteration" if slow else "")
    )


def delay_section(res: dict[bool, dict[str, Any]]) -> str:
    """The delay part as Markdown."""
    any_r = next(iter(res.values()))
    lines = [
        "## Delay: one real trial, fast server vs every call held",
        "",
        provenance(),
        "",
        f"`mp3rl bench tracking --skip load,report --delay-s {any_r['delay_s']:g} --delay-rounds {any_r['rounds']} "
        f"--trial-iterations {any_r['iterations']} --trial-checkpoint-every {any_r['checkpoint_every']}`: PPO on "
        f"{DEMO_TASK} (one rollout actor of 8 envs), env steps/s over iterations 2..n-1 (checkpoints included, each "
        "carrying the records not yet in the store), medians over the rounds; the goal is delayed >= 95 % of fast.",
        "",
        "| writes | fast steps/s | delayed steps/s | delayed / fast | checkpoint saves fast -> delayed | share of the "
        "delayed loop | loop time in the tracker fast -> delayed | delayed / fast from that time alone | load avg |",
        "|---|---:|---:|---:|---|---:|---|---:|---:|",
    ]
    for background, r in res.items():
        lines.append(
            f"| {'background' if background else 'sync'} | {r['fast']:.0f} | {r['delayed']:.0f} | "
            f"{r['delayed'] / r['fast']:.3f} | {r['fast_save']:.2f} -> {r['delayed_save']:.2f} s | "
            f"{100 * r['delayed_save'] / r['delayed_loop']:.1f}% | "
            f"{100 * r['fast_tracking_share']:.2f}% -> {100 * r['delayed_tracking_share']:.2f}% | "
            f"{tracking_bound_ratio(r):.3f} | {r['load_avg']:.0f} |"
        )
    return "\n".join(lines)


def report_section(rows: list[dict[str, Any]], target_runs: int = 8000) -> str:
    """The report part as Markdown: a row per store measured, and what they say about the full-size one."""
    keys = len(ITERATION_METRICS) + len(EVAL_METRICS)
    r = rows[0]
    full_points = target_runs * r["iterations"] * keys
    shares = ",".join(f"{row['full_share']:g}" for row in rows)
    lines = [
        "## Report: `mp3rl report` on a Meta-World-sized store",
        "",
        provenance(),
        "",
        f"`mp3rl bench tracking --skip load,delay --report-runs {r['runs']} --report-iterations {r['iterations']} "
        f"--report-full-share {shares}`: per share, a SQLite store of {r['runs']:,} FINISHED runs x "
        f"{r['iterations']} iterations, that share of them with the full histories of {keys} metrics, the others "
        "`eval/success_rate`'s alone (written, measured, deleted, then the next). Both timings of a store start from "
        "a cold page cache (its pages dropped from memory first): every page read comes from disk, as on the first "
        "read of a store larger than memory.",
        "",
        "| runs | with full histories | metric points | store GiB | mp3rl report s | loading eval/success_rate alone s "
        "| read from disk GiB | cached after eviction MiB | load avg |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        cached, read = row["cached_after_eviction"], row["read_bytes"]
        lines.append(
            f"| {row['runs']:,} | {row['full_runs']:,} | {row['points']:,} | {row['bytes'] / 2**30:.1f} | "
            f"{row['report_s']:.1f} | {row['load_s']:.1f} | {'n/a' if read is None else f'{read / 2**30:.2f}'} | "
            f"{'n/a' if cached is None else f'{cached / 2**20:.1f}'} | {row['load_avg']:.0f} |"
        )
    largest = max(rows, key=lambda row: row["points"])
    if largest["points"] < full_points:
        need = largest["bytes"] / max(largest["points"], 1) * full_points
        free = min(row["disk_free"] for row in rows)
        lines += [
            "",
            f"The full store ({target_runs:,} x {r['iterations']} x {keys} = {full_points:,} points) would take about "
            f"{need / 2**30:.0f} GiB at the largest store's bytes per point, and this machine's disk had "
            f"{free / 2**30:.0f} GiB free"
            + (": too little to build it beside other work. " if need > 0.5 * free else ". ")
            + "What carries over: the report reads one "
            "metric, through the metrics table's primary key (key, timestamp, step, run, value, is_nan), a covering "
            "index in which one key's rows are contiguous, so the other metrics' rows are never read; every measured "
            "store holds every run's complete `eval/success_rate` history, the same rows the full store gives that "
            "query, and the rows above show what the other metrics' volume adds to the time (the read from disk "
            "column: the bytes the process read, both timings together).",
        ]
    return "\n".join(lines)


def update_page(path: Path, sections: dict[str, str]) -> None:
    """Write ``path``: :data:`PAGE_HEADER` and a section per part, ``sections`` where given, else the section the
    page held before (a part not measured yet says so)."""
    import re

    old = path.read_text() if path.is_file() else ""
    parts = ("load", "delay", "report")
    body = []
    for part in parts:
        text = sections.get(part)
        if text is None:
            found = re.search(rf"<!-- {PAGE_MARK}:{part} -->\n(.*?)\n<!-- /{PAGE_MARK}:{part} -->", old, re.S)
            text = found.group(1) if found else f"## {part}\n\n_not measured yet_"
        body.append(f"<!-- {PAGE_MARK}:{part} -->\n{text}\n<!-- /{PAGE_MARK}:{part} -->")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(PAGE_HEADER + "\n" + "\n\n".join(body) + "\n")


# -------------------------------------------------------------------------------------------------------- main


def _list_of(convert, what: str, low: float, high: float):
    """An argparse type: comma-separated ``convert`` values within ``[low, high]`` (``what`` names them in errors)."""

    def parse(text: str) -> list:
        try:
            values = [convert(x) for x in text.split(",") if x.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected comma-separated {what}, got {text!r}") from None
        if not values or any(not low <= v <= high for v in values):
            raise argparse.ArgumentTypeError(f"expected {what} within {low:g}..{high:g}, got {text!r}")
        return values

    return parse


_counts = _list_of(int, "trial counts", 1, 1024)
_shares = _list_of(float, "shares", 0.0, 1.0)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="mp3rl bench tracking", description=__doc__.splitlines()[0])
    p.add_argument("--tracking-uri", default=None, help="a running server on loopback (default: start one)")
    p.add_argument(
        "--workers", type=int, default=None, help="workers of the server it starts (default: mp3rl server's default)"
    )
    p.add_argument("--trials", type=_counts, default=[8, 64, 256], help="simulated trials at once (8,64,256)")
    p.add_argument("--iteration-s", type=float, default=1.0, help="seconds per simulated iteration (1.0)")
    p.add_argument("--iterations", type=int, default=600, help="iterations per simulated trial at most (600)")
    p.add_argument("--duration-s", type=float, default=30.0, help="seconds of iterations per load at most (30)")
    p.add_argument("--grace-s", type=float, default=300.0, help="seconds after --duration-s before a load is cut off")
    p.add_argument("--eval-every", type=int, default=1, help="iterations between evaluation metrics (1)")
    p.add_argument("--checkpoint-every", type=int, default=20, help="iterations between checkpoints (20)")
    p.add_argument("--checkpoint-kb", type=int, default=256, help="size of the final checkpoint's upload (256 KiB)")
    p.add_argument(
        "--write-interval-s",
        type=float,
        default=DEFAULT_MIN_INTERVAL_S,
        help=f"the trials' writers' least seconds between calls ({DEFAULT_MIN_INTERVAL_S:g}, the platform's; 0: none)",
    )
    p.add_argument("--sync", action="store_true", help="also measure synchronous writes (each log waits)")
    p.add_argument("--delay-s", type=float, default=1.0, help="seconds the proxy holds every call (1.0)")
    p.add_argument("--delay-rounds", type=int, default=1, help="rounds of (fast, delayed) trials (1)")
    p.add_argument("--trial-iterations", type=int, default=12, help="iterations of the real trial (12)")
    p.add_argument(
        "--trial-checkpoint-every", type=int, default=5, help="real trial: iterations between checkpoints (5)"
    )
    p.add_argument("--report-runs", type=int, default=8000, help="runs of the synthetic report store (8000)")
    p.add_argument("--report-iterations", type=int, default=600, help="iterations per run in it (600)")
    p.add_argument(
        "--report-full-share",
        type=_shares,
        default=[1.0],
        help="comma-separated shares of the runs with the full histories of all 43 metrics, a store each (1.0; the "
        "other runs: the report's metric only)",
    )
    p.add_argument("--report-reps", type=int, default=0, help="bootstrap reps of the report (0: its default)")
    p.add_argument("--skip", default="", help="comma-separated parts to leave out: load, delay, report")
    p.add_argument("--out", default=None, help="folder for the server's files (default: a temp folder, deleted)")
    p.add_argument(
        "--page",
        default=None,
        help="Markdown page to write the measured parts' sections into (e.g. docs/benchmarks-tracking.md; the "
        "sections of parts left out are kept)",
    )
    args = p.parse_args(argv)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    bad = []
    if skip - PARTS:
        bad.append(f"--skip: unknown parts {sorted(skip - PARTS)}; allowed: {', '.join(sorted(PARTS))}")
    for name in ("iterations", "eval_every", "checkpoint_every", "delay_rounds", "trial_checkpoint_every") + (
        "report_runs",
        "report_iterations",
    ):
        if getattr(args, name) < 1:
            bad.append(f"--{name.replace('_', '-')}: expected >= 1, got {getattr(args, name)}")
    if args.trial_iterations < 3:
        bad.append(f"--trial-iterations: expected >= 3 (the first and last are not timed), got {args.trial_iterations}")
    for name in ("iteration_s", "duration_s", "grace_s", "delay_s", "write_interval_s"):
        if getattr(args, name) < 0:
            bad.append(f"--{name.replace('_', '-')}: expected seconds >= 0, got {getattr(args, name)}")
    if args.workers is not None and args.workers < 1:
        bad.append(f"--workers: expected >= 1, got {args.workers}")
    if args.tracking_uri is not None:
        try:
            check_loopback(args.tracking_uri)
        except ValueError as err:
            bad.append(str(err))
    if bad:
        for line in bad:
            print(f"mp3rl bench tracking: error: {line}", file=sys.stderr)
        return 2
    # each simulated trial is a process of its own on a cluster, with its own connection pool: here they share
    # one process, so its pool must hold a connection per writer thread
    os.environ.setdefault("MLFLOW_HTTP_POOL_MAXSIZE", str(2 * max(args.trials) + 8))
    os.environ.setdefault("MLFLOW_SUPPRESS_PRINTING_URL_TO_STDOUT", "true")
    out = Path(args.out).resolve() if args.out else Path(tempfile.mkdtemp(prefix="mp3rl-bench-tracking-"))
    out.mkdir(parents=True, exist_ok=True)
    print(f"load before: {os.getloadavg()[0]:.2f} (1 min), {os.cpu_count()} CPUs; files in {out}", flush=True)
    sections: dict[str, str] = {}
    try:
        with (
            tracking_server(args.tracking_uri, out, args.workers)
            if PARTS - {"report"} - skip
            else contextlib.nullcontext(("", "", None)) as (uri, served_by, server_cpu)
        ):
            if uri:
                print(f"tracking server: {uri} ({served_by})", flush=True)
            if "load" not in skip:
                if server_cpu is not None:  # a fresh server: its workers' first requests import and connect
                    run_load(uri, 4, 0.2, 10, 2.0, args.grace_s, 1, 5, 4)
                rows = []
                for n in args.trials:
                    for background in (True, False) if args.sync else (True,):
                        row = run_load(
                            uri,
                            n,
                            args.iteration_s,
                            args.iterations,
                            args.duration_s,
                            args.grace_s,
                            args.eval_every,
                            args.checkpoint_every,
                            args.checkpoint_kb,
                            background,
                            server_cpu,
                            args.write_interval_s,
                        )
                        rows.append(row)
                        print(
                            f"  {n} trials ({'background' if background else 'sync'} writes): "
                            f"{row['calls_per_s']:.1f} calls/s, p99 {row['p99_s']:.2f} s, "
                            f"{row['failed_attempts']} failed calls, all written: {row['all_written']}",
                            flush=True,
                        )
                print_load(rows, args.iteration_s)
                sections["load"] = load_section(rows, args, served_by)
            if "delay" not in skip:
                res = run_delay(
                    uri,
                    out,
                    args.delay_s,
                    args.delay_rounds,
                    args.trial_iterations,
                    args.trial_checkpoint_every,
                    args.sync,
                )
                print_delay(res, args.delay_s)
                sections["delay"] = delay_section(res)
        if "report" not in skip:
            reported = []
            for share in args.report_full_share:
                reported.append(run_report(out, args.report_runs, args.report_iterations, share, args.report_reps))
                print_report(reported[-1])
                Path(reported[-1]["uri"].removeprefix("sqlite:///")).unlink()  # one store on disk at a time
            sections["report"] = report_section(reported)
    finally:
        if args.page and sections:
            update_page(Path(args.page), sections)
            print(f"page: {args.page} ({', '.join(sections)})", flush=True)
        if not args.out:
            import shutil

            shutil.rmtree(out, ignore_errors=True)
    return 0
