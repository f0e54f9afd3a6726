"""A demo-sized MLflow store written through the platform's own tracking code (:class:`RunTracker`), for the
dashboard tests: 2 labels x 3 seeds on one task, ``eval/success_rate`` and ``eval/return`` at 5 evaluation steps.

Run as a script (``python dashboard_store.py TRACKING_URI``) it writes the store and prints the experiment id and
the run names as JSON.
"""

from __future__ import annotations

import json
import sys

SWEEP = "dashboard-demo"
TASK = "mp3rl/PointReach-v0"
LABELS = ("MP3-BB", "PPO")
SEEDS = (0, 1, 2)
BUDGET = 5000
EVAL_STEPS = (1000, 2000, 3000, 4000, 5000)


def success(label: str, seed: int, step: int) -> float:
    """The synthetic learning curve: MP3-BB reaches 0.9 - 0.1 seed, PPO 0.5 - 0.1 seed, linearly in env steps."""
    final = (0.9 if label == LABELS[0] else 0.5) - 0.1 * seed
    return round(final * step / BUDGET, 6)


def write_store(uri: str) -> dict:
    from mp3rl.platform.sweep_spec import TrialSpec
    from mp3rl.platform.tracking import RunTracker, ensure_experiment

    names = []
    for i, (label, seed) in enumerate((lb, s) for lb in LABELS for s in SEEDS):
        trial = TrialSpec(
            trial_id=f"t{i:04d}",
            label=label,
            algorithm=label.lower(),
            task=TASK,
            seed=seed,
            overrides={},
            grid={},
            budget_env_steps=BUDGET,
        )
        tracker = RunTracker(uri, SWEEP, trial, config={"lr": 3e-4}, extra_tags={"mp3rl.experiment": "test"})
        tracker.start()
        tracker.log(
            [
                (
                    step,
                    {
                        "env_steps": step,
                        "iteration": step // 1000,
                        "eval/success_rate": success(label, seed, step),
                        "eval/return": -10.0 + 10 * success(label, seed, step),
                    },
                )
                for step in EVAL_STEPS
            ]
        )
        tracker.finish()
        names.append(trial.run_name)
    return {"experiment_id": ensure_experiment(uri, SWEEP), "run_names": names}


if __name__ == "__main__":
    print(json.dumps(write_store(sys.argv[1])))
