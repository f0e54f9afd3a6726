"""``mp3rl bench iteration``: a trial's wall time per iteration on the demo sweep, evaluation in sequence vs
overlapped with the next update (the sweep key ``evaluation.overlap``).

Runs ``sweeps/demo.yaml`` (MP3-BB and PPO on sparse Reacher5d, two trials at a time on 2 cores) once with
``evaluation.overlap: false`` and once with ``true`` per round, in temporary folders, the order alternating from round
to round (the machine is shared: a slow spell then hits both settings alike). Videos are off (they come after the
last iteration and are not part of it). Read back from MLflow per algorithm label: the mean of ``time/iteration_s``
over every iteration but each trial's first (its actors warm up), and of ``time/sample_s``, ``time/update_s`` and
``time/eval_s`` over the same iterations; and the sweep's wall time. Printed: a table per setting and the ratios
overlapped / sequential (``FIGURE iteration.<label>.overlap_over_sequential``). ``--concurrent 1`` runs one trial at
a time: the layout where a core is free while the learner updates, which the overlap uses; with the demo's two
trials on two cores every core is already busy.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from mp3rl.platform.bench import figure

KEYS = ("time/iteration_s", "time/sample_s", "time/update_s", "time/eval_s")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mp3rl bench iteration", description=__doc__.splitlines()[0])
    p.add_argument("--budget", type=int, default=None, help="env steps per trial (default: the demo file's)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per algorithm (default: the demo file's)")
    p.add_argument("--rounds", type=int, default=1, help="rounds of (sequential, overlapped) sweeps (1)")
    p.add_argument(
        "--concurrent",
        type=int,
        default=None,
        help="trials at a time (resources.max_concurrent_trials; default: as the CPUs allow, 2 on 2 cores)",
    )
    return p


def run_demo(
    overlap: bool, budget: int | None, seeds: int | None, concurrent: int | None = None
) -> tuple[dict[str, dict[str, list[float]]], float]:
    """The demo sweep with ``evaluation.overlap`` set (and at most ``concurrent`` trials at a time); returns
    ``({label: {key: per-iteration values}}, wall s)``."""
    import ray
    import yaml

    from mp3rl.platform.cli import DEMO_SWEEP
    from mp3rl.platform.sweep_spec import validate_sweep
    from mp3rl.platform.tracking import client, runs_of
    from mp3rl.platform.tune_sweep import run_sweep

    doc = yaml.safe_load(DEMO_SWEEP.read_text())
    doc["evaluation"] = {**doc.get("evaluation", {}), "overlap": overlap, "video": False}
    if budget is not None:
        doc["budget"]["env_steps"] = budget
        doc["estimate"] = {}
    if seeds is not None:
        doc["seeds"] = seeds
        doc["estimate"] = {}
    if concurrent is not None:
        doc["resources"] = {**doc["resources"], "max_concurrent_trials": concurrent}
    with tempfile.TemporaryDirectory(prefix="mp3rl-bench-iteration-") as tmp:
        doc["tracking_uri"] = f"sqlite:///{Path(tmp) / 'mlflow.db'}"
        doc["storage_path"] = str(Path(tmp) / "runs")
        sweep = validate_sweep(doc)
        t0 = time.perf_counter()
        started = not ray.is_initialized()  # a Ray already running here (a test's) is used and left running
        if started:
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
        try:
            summary = run_sweep(sweep)
        finally:
            if started:
                ray.shutdown()
        wall = time.perf_counter() - t0
        if summary["failed"]:
            raise RuntimeError(f"{summary['failed']} trials of the demo sweep failed (overlap={overlap})")
        mlflow = client(doc["tracking_uri"])
        values: dict[str, dict[str, list[float]]] = {}
        for run in runs_of(doc["tracking_uri"], sweep.spec.name):
            label = run.data.tags["mp3rl.label"]
            per_key = values.setdefault(label, {k: [] for k in KEYS})
            for key in KEYS:
                history = sorted(mlflow.get_metric_history(run.info.run_id, key), key=lambda m: m.step)
                per_key[key] += [m.value for m in history[1:]]  # the first iteration warms the actors up
    return values, wall


def main(argv: list[str] | None = None) -> None:
    args = _parser().parse_args(argv)
    if args.rounds < 1:
        raise SystemExit("mp3rl bench iteration: error: --rounds must be >= 1")
    pooled: dict[bool, dict[str, dict[str, list[float]]]] = {False: {}, True: {}}
    walls: dict[bool, list[float]] = {False: [], True: []}
    for r in range(args.rounds):
        for overlap in (False, True) if r % 2 == 0 else (True, False):
            values, wall = run_demo(overlap, args.budget, args.seeds, args.concurrent)
            walls[overlap].append(wall)
            for label, per_key in values.items():
                into = pooled[overlap].setdefault(label, {k: [] for k in KEYS})
                for key, v in per_key.items():
                    into[key] += v
            print(f"round {r + 1}: overlap={overlap}: demo sweep in {wall:.0f} s", flush=True)
    at_once = (
        f"{args.concurrent} trial(s) at a time" if args.concurrent else "as many trials at a time as the CPUs allow"
    )
    print(f"\nmean seconds per iteration (every iteration but each trial's first), demo sweep, {at_once}:")
    print(f"  {'label':8s} {'evaluation':12s} {'iteration':>9s} {'sample':>8s} {'update':>8s} {'eval':>8s}  iterations")
    for label in sorted(pooled[False]):
        for overlap in (False, True):
            setting = pooled[overlap][label]
            means = [float(np.mean(setting[k])) for k in KEYS]
            name = "overlapped" if overlap else "in sequence"
            print(
                f"  {label:8s} {name:12s} {means[0]:9.2f} {means[1]:8.2f} {means[2]:8.2f} {means[3]:8.2f}  "
                f"{len(setting[KEYS[0]])}"
            )
        before = float(np.mean(pooled[False][label][KEYS[0]]))
        after = float(np.mean(pooled[True][label][KEYS[0]]))
        slug = label.replace(" ", "_")
        figure(f"iteration.{slug}.sequential_s", before, "s")
        figure(f"iteration.{slug}.overlapped_s", after, "s")
        figure(f"iteration.{slug}.overlap_over_sequential", after / before, "ratio")
    seq, ovl = float(np.mean(walls[False])), float(np.mean(walls[True]))
    print(f"  demo sweep wall: in sequence {seq:.0f} s, overlapped {ovl:.0f} s (ratio {ovl / seq:.2f})")
    figure("iteration.sweep_wall_overlap_over_sequential", ovl / seq, "ratio")
