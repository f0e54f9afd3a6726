"""A demo-sized MLflow store written through the platform's own tracking code (:class:`RunTracker`), for the
dashboard tests. Two sweeps:

* ``dashboard-demo``: 2 labels x 3 seeds on one task with a success rule: ``eval/success_rate`` and ``eval/return``;
* ``dashboard-two-tasks``: the same labels x 2 seeds on that task and on one without a success rule (its runs log
  ``eval/return`` only), so a test can see the grouping by task and a metric that only some runs have.

Every run logs ``env_steps`` and ``iteration`` at 5 evaluation steps (step = env steps). Run as a script
(``python dashboard_store.py TRACKING_URI``) it writes the store and prints, as JSON, per sweep the experiment id
and the run names.
"""

from __future__ import annotations

import json
import sys

SWEEP = "dashboard-demo"
TWO_TASKS_SWEEP = "dashboard-two-tasks"
TASK = "mp3rl/PointReach-v0"
TASK_WITHOUT_SUCCESS = "mp3rl/Reacher5dSparse-v0"
LABELS = ("MP3-BB", "PPO")
SEEDS = (0, 1, 2)
BUDGET = 5000
EVAL_STEPS = (1000, 2000, 3000, 4000, 5000)


def success(label: str, seed: int, step: int) -> float:
    """The synthetic learning curve: MP3-BB reaches 0.9 - 0.1 seed, PPO 0.5 - 0.1 seed, linearly in env steps."""
    final = (0.9 if label == LABELS[0] else 0.5) - 0.1 * seed
    return round(final * step / BUDGET, 6)


def _write_sweep(uri: str, sweep: str, trials: list[tuple[str, str, int]]) -> dict:
    """One sweep of ``(label, task, seed)`` trials; a task other than :data:`TASK` logs no success rate."""
    from mp3rl.platform.sweep_spec import TrialSpec
    from mp3rl.platform.tracking import RunTracker, ensure_experiment

    names = []
    for i, (label, task, seed) in enumerate(trials):
        trial = TrialSpec(
            trial_id=f"t{i:04d}",
            label=label,
            algorithm=label.lower(),
            task=task,
            seed=seed,
            overrides={},
            grid={},
            budget_env_steps=BUDGET,
        )
        tracker = RunTracker(uri, sweep, trial, config={"lr": 3e-4}, extra_tags={"mp3rl.experiment": "test"})
        tracker.start()
        rows = []
        for step in EVAL_STEPS:
            metrics = {
                "env_steps": step,
                "iteration": step // 1000,
                "eval/return": -10.0 + 10 * success(label, seed, step),
            }
            if task == TASK:
                metrics["eval/success_rate"] = success(label, seed, step)
            rows.append((step, metrics))
        tracker.log(rows)
        tracker.finish()
        names.append(trial.run_name)
    return {"experiment_id": ensure_experiment(uri, sweep), "run_names": names}


def write_store(uri: str) -> dict:
    """Both sweeps into the store at ``uri``; ``{sweep: {"experiment_id", "run_names"}}``."""
    return {
        SWEEP: _write_sweep(uri, SWEEP, [(lb, TASK, s) for lb in LABELS for s in SEEDS]),
        TWO_TASKS_SWEEP: _write_sweep(
            uri, TWO_TASKS_SWEEP, [(lb, t, s) for t in (TASK, TASK_WITHOUT_SUCCESS) for lb in LABELS for s in SEEDS[:2]]
        ),
    }


if __name__ == "__main__":
    print(json.dumps(write_store(sys.argv[1])))
