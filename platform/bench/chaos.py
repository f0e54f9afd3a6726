"""``mp3rl bench chaos``: one sweep run calmly and once under chaos gives, run by run, the same MLflow histories.

The sweep (``--seeds`` seeds of PPO, SAC, MP3 and MP3-BB on PointReach: 12 trials by default, six iterations each,
checkpointed every iteration) runs twice through ``mp3rl sweep`` on one Ray instance, each time into its own
tracking store:

* calmly;
* under chaos: rollout actors and learners of the sweep's trials are SIGKILLed at random moments (``--kills`` in
  all, spread over the calm run's duration, each while its target runs a method of an iteration; a rollout actor
  is replaced inside its trial, a learner's death fails the trial and Tune retries it from its newest checkpoint,
  or from its start before the first), and the sweep's driver is SIGKILLed once (at ``--driver-kill-at`` of the
  calm run's duration) and the sweep finished with ``mp3rl resume``.

Then every run of the chaos store is compared with the calm run of the same trial id: every metric at every step,
leaving out the measurements of the run itself (:func:`mp3rl.analysis.run_schema.is_measurement`). Prints trials,
kills survived, runs identical; exit status 0 only if every run finished and is identical.

Only the processes of this benchmark's Ray instance are killed: rollout actors and learners are found among the
children of the raylet serving this benchmark's GCS address.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from mp3rl.platform.bench import figure

TASK = "mp3rl/PointReach-v0"  # 50-step episodes; MP3's preset replans every k = 10 steps
#: (algorithm, overrides): 540 env steps per iteration (MP3-BB: 12 episodes, 600), batches ending mid-episode
#: (270 decisions per env for PPO and SAC, 27 segments of 5 per episode for MP3)
ENTRIES = [
    ("ppo", {"num_samples": 540, "num_minibatches": 2, "epochs": 2}),
    ("sac", {"num_samples": 540, "learning_starts": 540, "updates_per_iteration": 10}),
    ("mp3", {"num_samples": 54, "epochs": 2, "epochs_critic": 2}),
    ("mp3-bb", {"num_samples": 12, "epochs": 5, "epochs_critic": 5}),
]
ENV_STEPS = 6 * 540  # six iterations each


def sweep_document(name: str, root: Path, seeds: int) -> dict[str, Any]:
    """The benchmark's sweep: every entry of :data:`ENTRIES` x ``seeds`` seeds on :data:`TASK`, checkpoints
    every iteration, retries enough for every kill."""
    return {
        "name": name,
        "tasks": [TASK],
        "algorithms": [{"algorithm": a, "overrides": o} for a, o in ENTRIES],
        "seeds": seeds,
        "budget": {"env_steps": ENV_STEPS},
        "evaluation": {"every": 1, "episodes": 2},
        "resources": {"rollout_actors": 1, "envs_per_actor": 2, "cpus_per_actor": 0.5, "learner_cpus": 0.5},
        "checkpoint": {"every": 1, "keep": 2},
        "failure": {"max_failures": 20, "max_actor_restarts": 50},
        "tracking_uri": f"sqlite:///{root / 'mlflow.db'}",
        "storage_path": str(root / "runs"),
    }


def _mp3rl() -> list[str]:
    return [sys.executable, "-m", "mp3rl.platform.cli"]


def _start(args: list[str], cwd: Path, ray_address: str, log) -> subprocess.Popen:
    return subprocess.Popen(
        [*_mp3rl(), *args],
        cwd=cwd,
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**os.environ, "RAY_ADDRESS": ray_address},
        start_new_session=True,
    )


#: The actor methods of an iteration: a process killed while it runs one of them dies mid-trial (not while it
#: starts, resets for the next trial or waits to be reused, which a trial never sees).
ITERATION_METHODS = ("sample", "timed_evaluate", "update")
WAIT_FOR_KIND_S = 20.0


def trial_processes(gcs_address: str) -> list[tuple[int, str, bool]]:
    """``[(pid, "RolloutWorker" | "Learner", mid_iteration)]`` of the live trial processes of the Ray instance at
    ``gcs_address`` (children of its raylet whose process title names the actor class). ``mid_iteration``: the
    actor runs one of :data:`ITERATION_METHODS` (Ray titles it ``ray::<Class>.<method>`` meanwhile)."""
    import psutil

    found = []
    for proc in psutil.process_iter(["name", "cmdline"]):
        cmdline = " ".join(proc.info.get("cmdline") or [])
        if "raylet" in (proc.info.get("name") or "") and gcs_address in cmdline:
            for child in proc.children(recursive=True):
                try:
                    title = " ".join(child.cmdline())
                except (psutil.NoSuchProcess, psutil.AccessDenied):
                    continue
                for kind in ("RolloutWorker", "Learner"):
                    if title.startswith(f"ray::{kind}"):
                        method = title.split()[0].partition(".")[2]
                        found.append((child.pid, kind, method in ITERATION_METHODS))
    return found


class Chaos:
    """Kills ``kills`` trial processes at random moments within ``span_s`` seconds (a seeded generator), rollout
    actors and learners in turn, each while it runs a method of an iteration (sampling, evaluating, updating): a
    process killed while it starts, resets or waits to be reused between trials would be replaced before the next
    trial without any trial seeing it."""

    def __init__(self, gcs_address: str, kills: int, span_s: float, seed: int):
        self.gcs, self.rng = gcs_address, random.Random(seed)
        self.moments = sorted(self.rng.uniform(0.1, 1.0) * span_s for _ in range(kills))
        self.killed: list[str] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        start = time.monotonic()
        for moment in self.moments:
            while time.monotonic() - start < moment:
                if self.stop.wait(0.05):
                    return
            wanted = ("RolloutWorker", "Learner")[len(self.killed) % 2]  # both kinds, in turn
            # the next target mid-iteration of that kind (an update is short: it is waited for up to
            # WAIT_FOR_KIND_S), then of either kind
            since = time.monotonic()
            while not self.stop.is_set():
                busy = [t for t in trial_processes(self.gcs) if t[2]]
                of_kind = sorted(t for t in busy if t[1] == wanted)
                if not of_kind and time.monotonic() - since > WAIT_FOR_KIND_S:
                    of_kind = sorted(busy)
                if of_kind:
                    pid, kind, _ = self.rng.choice(of_kind)
                    try:
                        os.kill(pid, signal.SIGKILL)
                        self.killed.append(kind)
                        break
                    except ProcessLookupError:
                        continue
                self.stop.wait(0.05)


def run_sweep(
    root: Path,
    doc: dict[str, Any],
    gcs: str,
    chaos: Chaos | None,
    driver_kill_s: float | None,
    deadline_s: float | None = None,
) -> dict:
    """Run the sweep into ``root`` (calm, or with ``chaos`` and one driver kill after ``driver_kill_s``);
    returns ``{"wall_s", "driver_killed", "timed_out"}``. A run still going after ``deadline_s`` (a hang) has its
    driver's process group killed and counts as timed out."""
    root.mkdir(parents=True, exist_ok=True)
    path = root / f"{doc['name']}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    log = open(root / "driver.log", "w")
    start = time.monotonic()
    if chaos is not None:
        chaos.thread.start()
    driver = _start(["sweep", str(path)], root, gcs, log)
    killed = timed_out = False

    def wait(process: subprocess.Popen) -> None:
        nonlocal timed_out
        left = None if deadline_s is None else max(0.0, deadline_s - (time.monotonic() - start))
        try:
            process.wait(timeout=left)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            timed_out = True

    try:
        if driver_kill_s is not None:
            try:
                driver.wait(timeout=driver_kill_s)
            except subprocess.TimeoutExpired:
                os.kill(driver.pid, signal.SIGKILL)
                killed = True
        wait(driver)
        if killed and not timed_out:
            time.sleep(2.0)  # the dead job's actors are torn down by Ray
            wait(_start(["resume", doc["name"], "--storage-path", doc["storage_path"]], root, gcs, log))
    finally:
        if chaos is not None:
            chaos.stop.set()
            chaos.thread.join()
        log.close()
    return {"wall_s": time.monotonic() - start, "driver_killed": killed, "timed_out": timed_out}


def compare_stores(calm_uri: str, chaos_uri: str, sweep: str) -> list[dict[str, Any]]:
    """Per calm run: ``{"run", "trial_id", "steps", "finished", "identical", "first_difference"}`` against the
    chaos store's run of the same trial."""
    from mp3rl.analysis import run_schema as schema
    from mp3rl.platform.reproduce import first_difference, histories
    from mp3rl.platform.tracking import client

    a, b = client(calm_uri), client(chaos_uri)

    def runs(c):
        exp = c.get_experiment_by_name(sweep)
        return {r.data.tags[schema.TRIAL_ID_TAG]: r for r in c.search_runs([exp.experiment_id], max_results=10000)}

    calm, chaotic = runs(a), runs(b)
    rows = []
    for trial_id, run in sorted(calm.items()):
        other = chaotic.get(trial_id)
        expected = histories(a, run.info.run_id)
        got = histories(b, other.info.run_id) if other is not None else {}
        diff = first_difference(expected, got)
        rows.append(
            {
                "run": run.info.run_name,
                "trial_id": trial_id,
                "steps": len(expected.get(schema.ENV_STEPS_METRIC, {})),
                "finished": other is not None and other.info.status == "FINISHED",
                "resume": (other.data.tags.get(schema.RESUME_TAG, "-") if other is not None else "-"),
                # what the chaos made this trial go through: actor replacements inside the trial
                "restarts": int(other.data.metrics.get(schema.ACTOR_RESTARTS_METRIC, 0)) if other is not None else 0,
                "identical": diff is None,
                "first_difference": diff,
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mp3rl bench chaos", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=3, help="seeds per entry (4 entries; default 3: 12 trials)")
    parser.add_argument("--kills", type=int, default=6, help="rollout actors and learners to SIGKILL (default 6)")
    parser.add_argument("--driver-kill-at", type=float, default=0.7, help="fraction of the calm run's duration (0.7)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the chaos (which process, when)")
    parser.add_argument("--cpus", type=int, default=2, help="CPUs of the Ray instance the benchmark starts")
    parser.add_argument("--ray-address", default=None, help="use this Ray instance instead of starting one")
    parser.add_argument("--keep", default=None, help="keep both stores in this folder (default: a temporary one)")
    parser.add_argument(
        "--deadline-factor",
        type=float,
        default=20.0,
        help="the chaos run counts as hung after this many times the calm run's duration (at least 300 s; default 20)",
    )
    args = parser.parse_args(argv)
    for flag in ("seeds", "cpus"):
        if getattr(args, flag) < 1:
            parser.error(f"--{flag} must be >= 1")
    if args.deadline_factor <= 1.0:
        parser.error("--deadline-factor must be > 1")
    if args.kills < 0 or not 0.0 < args.driver_kill_at < 1.0:
        parser.error("--kills must be >= 0 and --driver-kill-at in (0, 1)")
    import ray

    if args.ray_address:
        gcs = args.ray_address
    else:
        ray.init(address="local", num_cpus=args.cpus, include_dashboard=False, logging_level="WARNING")
        gcs = ray.get_runtime_context().gcs_address
    base = Path(args.keep or tempfile.mkdtemp(prefix="mp3rl-chaos-")).resolve()
    try:
        calm_doc = sweep_document("chaos", base / "calm", args.seeds)
        chaos_doc = sweep_document("chaos", base / "chaos", args.seeds)
        print(f"{len(ENTRIES) * args.seeds} trials, calm run ...", flush=True)
        calm = run_sweep(base / "calm", calm_doc, gcs, None, None)
        chaos = Chaos(gcs, args.kills, calm["wall_s"], args.seed)
        print(f"calm: {calm['wall_s']:.0f} s; chaos run ({args.kills} kills + the driver) ...", flush=True)
        deadline = max(300.0, args.deadline_factor * calm["wall_s"])
        run = run_sweep(base / "chaos", chaos_doc, gcs, chaos, args.driver_kill_at * calm["wall_s"], deadline)
        if run["timed_out"]:
            print(f"the chaos run did not finish within {deadline:.0f} s (a hang): its driver was killed", flush=True)
        rows = compare_stores(calm_doc["tracking_uri"], chaos_doc["tracking_uri"], "chaos")
    finally:
        if not args.ray_address:
            ray.shutdown()
    print(f"\n{'run':<48} {'steps':>5} {'finished':>8} {'resume':>9} {'restarts':>8} {'identical':>9}")
    for r in rows:
        print(
            f"{r['run']:<48} {r['steps']:>5} {r['finished']!s:>8} {r['resume']:>9} {r['restarts']:>8} "
            f"{r['identical']!s:>9}"
        )
        if r["first_difference"]:
            step, key, a, b = r["first_difference"]
            print(f"    first difference at env step {step}: {key} calm {a!r} chaos {b!r}")
    identical = sum(r["identical"] and r["finished"] for r in rows)
    kinds = {k: chaos.killed.count(k) for k in ("RolloutWorker", "Learner")}
    print(
        f"\ntrials {len(rows)}, kills survived: {kinds['RolloutWorker']} rollout actors, {kinds['Learner']} learners, "
        f"{int(run['driver_killed'])} driver (then mp3rl resume); of the runs, "
        f"{sum(r['resume'] != '-' for r in rows)} continued from a checkpoint and "
        f"{sum(r['restarts'] > 0 for r in rows)} replaced a rollout actor mid-trial; runs identical "
        f"{identical}/{len(rows)}; "
        f"calm {calm['wall_s']:.0f} s, chaos {run['wall_s']:.0f} s; stores in {base}"
    )
    figure("chaos_runs_identical", identical, "runs")
    figure("chaos_trials", len(rows), "runs")
    figure("chaos_kills", len(chaos.killed) + int(run["driver_killed"]), "processes")
    return 0 if identical == len(rows) and rows and not run["timed_out"] else 1


if __name__ == "__main__":
    sys.exit(main())
