"""Benchmark of the analysis at the paper's Meta-World scale: ``mp3rl bench analysis [--reps N]``.

Builds an in-memory :class:`~mp3rl.analysis.loading.RunData` (no MLflow: loading cost depends on the tracking
server) of L labels x 50 tasks x 20 seeds with 50 evaluations each, then times every step of the report and the
whole report, and prints the figures. The bootstrap dominates: arch runs one Python call of the statistic per
replication.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import pandas as pd

from mp3rl.analysis.loading import RUN_COLUMNS, TIDY_COLUMNS, RunData
from mp3rl.platform.bench import figure

METRIC = "eval/success_rate"


def synthetic_run_data(
    num_labels: int, num_tasks: int, num_seeds: int, num_evals: int, budget: int = 1_000_000, seed: int = 0
) -> RunData:
    """Success rates rising along a logistic curve per (label, task, seed), complete runs, group "metaworld"."""
    rng = np.random.default_rng(seed)
    runs: list[tuple] = []
    history: list[tuple] = []
    steps = np.linspace(budget / num_evals, budget, num_evals).astype(np.int64)
    for li in range(num_labels):
        label = f"algo{li}"
        for ti in range(num_tasks):
            task = f"mp3rl/MetaWorld-task{ti}-v3"
            difficulty = rng.uniform(0.2, 0.9)
            for s in range(num_seeds):
                run_id = f"{li}-{ti}-{s}"
                ceiling = np.clip(rng.normal(1.0 - difficulty * (0.5 + 0.2 * li), 0.15), 0.0, 1.0)
                values = ceiling / (1 + np.exp(-10 * (steps / budget - 0.4)))
                runs.append(
                    {
                        "sweep": "bench",
                        "run_id": run_id,
                        "run_name": f"{label}/{task}/seed{s}",
                        "status": "FINISHED",
                        "algorithm": label,
                        "label": label,
                        "task": task,
                        "experiment": "metaworld",
                        "seed": s,
                        "budget_env_steps": float(budget),
                        "reached_env_steps": float(budget),
                        "complete": True,
                        "failed": False,
                        "start_time": 0,
                        "commit": "bench",  # one program made every run: no provenance warning
                        "dirty": "false",
                    }
                )
                history.extend(
                    (
                        "bench",
                        run_id,
                        label,
                        label,
                        task,
                        "metaworld",
                        s,
                        "FINISHED",
                        int(step),
                        METRIC,
                        float(np.round(value * 10) / 10),
                    )
                    for step, value in zip(steps, values)
                )
    runs_frame = pd.DataFrame(runs).reindex(columns=list(RUN_COLUMNS))  # the columns a store has and these lack: empty
    runs_frame["seed"] = runs_frame["seed"].astype("Int64")
    return RunData(runs=runs_frame, history=pd.DataFrame(history, columns=list(TIDY_COLUMNS)), metrics=(METRIC,))


def main(argv: list[str] | None = None) -> None:
    from mp3rl.analysis import (
        aggregate_metrics,
        align,
        final_scores,
        performance_profiles,
        probability_of_improvement,
        sample_efficiency,
        score_matrix,
        write_report,
    )

    parser = argparse.ArgumentParser(prog="mp3rl bench analysis", description=__doc__.splitlines()[0])
    parser.add_argument("--labels", type=int, default=3)
    parser.add_argument("--tasks", type=int, default=50)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--evals", type=int, default=50)
    parser.add_argument("--reps", type=int, default=2000)
    args = parser.parse_args(argv)
    data = synthetic_run_data(args.labels, args.tasks, args.seeds, args.evals)
    print(
        f"analysis bench: {args.labels} labels x {args.tasks} tasks x {args.seeds} seeds, {args.evals} evaluations "
        f"per run, {args.reps} bootstrap replications",
        flush=True,
    )

    def timed(name, fn):
        wall, cpu = time.perf_counter(), time.process_time()
        result = fn()
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        print(f"  {name:<46s} {wall:8.2f} s wall {cpu:8.2f} s cpu", flush=True)
        figure(f"analysis.{name.split()[0]}_cpu_s", cpu, "s")
        return result

    aligned = timed("align (50-point grid)", lambda: align(data))
    final = timed("final_scores", lambda: final_scores(data, METRIC))
    matrix = timed("score_matrix", lambda: score_matrix(final))
    table = timed(
        "aggregate_metrics (IQM, mean, median, OG)", lambda: aggregate_metrics(matrix, reps=args.reps, seed=0)
    )
    timed("sample_efficiency (aggregate IQM curve)", lambda: sample_efficiency(aligned, reps=args.reps, seed=0))
    timed("performance_profiles (101 taus)", lambda: performance_profiles(matrix, reps=args.reps, seed=0))
    timed(
        f"probability_of_improvement (1 pair, {args.reps} reps)",
        lambda: probability_of_improvement(matrix, [("algo0", "algo1")], reps=args.reps, seed=0),
    )
    with tempfile.TemporaryDirectory() as out:
        timed(
            f"write_report (all; {args.labels - 1} PoI pairs at 500 reps)",
            lambda: write_report(data, out, METRIC, reps=args.reps, seed=0),
        )
    iqm = table[table["metric"] == "IQM"]
    for row in iqm.itertuples(index=False):
        print(f"  IQM {row.label}: {row.point:.3f} [{row.lower:.3f}, {row.upper:.3f}]")


if __name__ == "__main__":
    main()
