"""Helpers of the analysis tests: a synthetic MLflow store (SQLite in a temp dir) written with the mlflow client
exactly as the platform contract (mp3rl.analysis.run_schema) says runs look, with known values. (A module of its own, not conftest.py: several test folders have a conftest.py.)

Every run logs ``eval/success_rate`` = ``final * step / budget`` at its evaluation steps, so the value of any run at
any step is known in closed form; ``train/return`` is logged too (a second metric the report must ignore).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

METRIC = "eval/success_rate"
TEST_TASKS = ("mp3rl/PointReach-v0", "mp3rl/PointReachSparse-v0")
MW_TASKS = ("mp3rl/MetaWorld-door-open-v3", "mp3rl/MetaWorld-push-v3", "mp3rl/MetaWorld-reach-v3")
BOX_TASK = "mp3rl/BoxPushingDense-v0"

# Final success of (label, task) per seed 0..3 in sweep "demo" (experiment "test"), budget 1000.
DEMO_FINAL = {
    ("mp3-bb", TEST_TASKS[0]): [0.9, 0.8, 1.0, 0.7],
    ("mp3-bb", TEST_TASKS[1]): [0.6, 0.5, 0.9, 0.4],
    ("ppo", TEST_TASKS[0]): [0.5, 0.6, 0.4, 0.3],
    ("ppo", TEST_TASKS[1]): [0.2, 0.1, 0.3, 0.05],
}
DEMO_BUDGET = 1000
DEMO_EVAL_EVERY = {"mp3-bb": 100, "ppo": 125}
# Deviations from "FINISHED at the budget" in sweep "demo": (label, task, seed) -> (status, last step logged).
DEMO_RUNNING = ("mp3-bb", TEST_TASKS[1], 3)  # still running, latest eval at step 500
DEMO_UNDER_BUDGET = ("ppo", TEST_TASKS[1], 3)  # FINISHED but last eval at 875 < 1000
DEMO_FAILED = ("ppo", TEST_TASKS[0], 4)  # FAILED at step 375, with mp3rl.error
DEMO_FAILED_ERROR = "RuntimeError: rollout actor 2 died (synthetic)"
DEMO_LAST_STEP = {DEMO_RUNNING: 500, DEMO_UNDER_BUDGET: 875, DEMO_FAILED: 375}

# Sweep "mw" (experiment "metaworld"): 3 tasks x seeds 0..2, budget 2000, eval every 500.
MW_BUDGET = 2000
MW_FINAL = {
    ("mp3-bb", MW_TASKS[0]): [0.9, 1.0, 0.8],
    ("mp3-bb", MW_TASKS[1]): [0.7, 0.6, 1.0],
    ("mp3-bb", MW_TASKS[2]): [1.0, 1.0, 0.9],
    ("ppo", MW_TASKS[0]): [0.8, 0.3, 0.5],
    ("ppo", MW_TASKS[1]): [0.7, 0.9, 0.2],
    ("ppo", MW_TASKS[2]): [1.0, 0.6, 0.4],
}

# Sweep "abl" (experiment "box_pushing"): the k x N grid, seeds 0..2, budget 1000, eval at 500 and 1000.
ABL_K = (1, 25)
ABL_N = (0, 3)
ABL_BUDGET = 1000
DEMO2_FINAL = 0.77

# Sweep "unequal" (experiment "unequal"): one budget of 8,000 env steps, methods whose iterations have other sizes
# (each run evaluates once per iteration): a trial stops at the first iteration that reaches the budget, so the runs
# end at 8,000 (MP3-BB), 9,000 (3,000 per iteration, evaluated at 3k/6k/9k), 12,800 (MP3, k = 100) and 16,000 (PPO).
UNEQUAL_BUDGET = 8000
UNEQUAL_ITERATION = {"MP3-BB": 8000, "MP3 small": 3000, "MP3 k=100": 12800, "PPO": 16000}
UNEQUAL_FINAL = {"MP3-BB": 0.8, "MP3 small": 0.6, "MP3 k=100": 0.9, "PPO": 0.4}  # value = final * step / budget
UNEQUAL_TASKS = MW_TASKS[:2]


def abl_final(k: int, n: int, seed: int) -> float:
    return round(0.1 + 0.3 * ABL_K.index(k) + 0.2 * ABL_N.index(n) + 0.07 * seed**2, 6)


@dataclass
class SyntheticStore:
    uri: str
    run_names: dict = field(default_factory=dict)  # (sweep, label, task, seed) -> run name
    duplicate_run_id: str = ""
    untagged_run_id: str = ""


def _tags(sweep, algorithm, label, task, experiment, seed, budget, extra=None, legacy=False):
    """The tags the platform writes; ``legacy``: the experiment under its name before the rename, as runs made
    before it carry it."""
    tags = {
        "mp3rl.sweep": sweep,
        "mp3rl.algorithm": algorithm,
        "mp3rl.label": label,
        "mp3rl.task": task,
        "mp3rl.task_group" if legacy else "mp3rl.experiment": experiment,
        "mp3rl.seed": str(seed),
        "mp3rl.trial_id": f"{label}_{task}_{seed}",
        "mp3rl.budget_env_steps": str(budget),
    }
    tags.update(extra or {})
    return tags


def _log(client, run_id, final, budget, steps, timestamp=1_000_000):
    from mlflow.entities import Metric

    metrics = []
    for i, step in enumerate(steps):
        metrics.append(Metric(METRIC, final * step / budget, timestamp + i, int(step)))
        metrics.append(Metric("train/return", -100.0 + step / budget, timestamp + i, int(step)))
    client.log_batch(run_id, metrics=metrics)


def build_store(tmp_dir, uri: str | None = None) -> SyntheticStore:
    """The store in ``tmp_dir`` (SQLite), or at ``uri`` (e.g. an MLflow server on PostgreSQL)."""
    from mlflow.entities import Metric
    from mlflow.tracking import MlflowClient

    uri = uri or f"sqlite:///{tmp_dir}/mlflow.db"
    client = MlflowClient(tracking_uri=uri)
    store = SyntheticStore(uri=uri)

    def new_run(sweep, experiment_id, algorithm, label, task, experiment, seed, budget, extra=None, legacy=False):
        name = f"{label}/{task}/seed{seed}"
        tags = _tags(sweep, algorithm, label, task, experiment, seed, budget, extra, legacy)
        run = client.create_run(experiment_id, run_name=name, tags=tags)
        store.run_names[(sweep, label, task, seed)] = name
        return run.info.run_id

    demo = client.create_experiment("demo")
    for (label, task), finals in DEMO_FINAL.items():
        for seed, final in enumerate(finals):
            run_id = new_run("demo", demo, label, label, task, "test", seed, DEMO_BUDGET)
            last = DEMO_LAST_STEP.get((label, task, seed), DEMO_BUDGET)
            every = DEMO_EVAL_EVERY[label]
            _log(client, run_id, final, DEMO_BUDGET, range(every, last + 1, every))
            if (label, task, seed) != DEMO_RUNNING:
                client.set_terminated(run_id, "FINISHED")
    label, task, seed = DEMO_FAILED
    run_id = new_run("demo", demo, label, label, task, "test", seed, DEMO_BUDGET, {"mp3rl.error": DEMO_FAILED_ERROR})
    _log(client, run_id, 0.5, DEMO_BUDGET, range(125, DEMO_LAST_STEP[DEMO_FAILED] + 1, 125))
    client.set_terminated(run_id, "FAILED")
    # An earlier crashed attempt of mp3-bb/PointReach/seed0 (re-run since): a duplicate that must be excluded.
    dup = client.create_run(
        demo,
        run_name="mp3-bb/mp3rl/PointReach-v0/seed0",
        tags=_tags("demo", "mp3-bb", "mp3-bb", TEST_TASKS[0], "test", 0, DEMO_BUDGET),
    )
    _log(client, dup.info.run_id, 0.05, DEMO_BUDGET, [100, 200])
    client.set_terminated(dup.info.run_id, "FAILED")
    store.duplicate_run_id = dup.info.run_id
    # A run somebody logged by hand into the sweep's experiment: no mp3rl tags.
    untagged = client.create_run(demo, run_name="notebook-scratch")
    client.log_batch(untagged.info.run_id, metrics=[Metric(METRIC, 0.99, 1_000_000, 10)])
    client.set_terminated(untagged.info.run_id, "FINISHED")
    store.untagged_run_id = untagged.info.run_id

    mw = client.create_experiment("mw")
    for (label, task), finals in MW_FINAL.items():
        for seed, final in enumerate(finals):
            run_id = new_run("mw", mw, label, label, task, "metaworld", seed, MW_BUDGET)
            steps = range(500, MW_BUDGET + 1, 500)
            if (label, task, seed) == ("mp3-bb", MW_TASKS[2], 0):
                # The final step logged twice (a resumed trial): the later timestamp holds the true value.
                client.log_batch(run_id, metrics=[Metric(METRIC, 0.0, 999_000, MW_BUDGET)])
            _log(client, run_id, final, MW_BUDGET, steps)
            client.set_terminated(run_id, "FINISHED")

    abl = client.create_experiment("abl")
    for k in ABL_K:
        for n in ABL_N:
            for seed in range(3):
                label = f"mp3 k={k} N={n}"
                run_id = new_run(
                    "abl",
                    abl,
                    "mp3",
                    label,
                    BOX_TASK,
                    "box_pushing",
                    seed,
                    ABL_BUDGET,
                    {"mp3rl.grid.replan_every": str(k), "mp3rl.grid.num_basis": str(n)},
                )
                _log(client, run_id, abl_final(k, n, seed), ABL_BUDGET, [500, 1000])
                client.set_terminated(run_id, "FINISHED")

    unequal = client.create_experiment("unequal")
    for label, every in UNEQUAL_ITERATION.items():
        for task in UNEQUAL_TASKS:
            for seed in range(2):
                run_id = new_run("unequal", unequal, "mp3", label, task, "unequal", seed, UNEQUAL_BUDGET)
                steps = range(every, every * -(-UNEQUAL_BUDGET // every) + 1, every)
                _log(client, run_id, UNEQUAL_FINAL[label], UNEQUAL_BUDGET, steps)
                client.set_terminated(run_id, "FINISHED")

    # Sweep "demo2": a re-run of ppo on a task "demo" also has (its label must not merge with demo's ppo), made before
    # the experiment tag's rename (it carries the legacy mp3rl.task_group).
    demo2 = client.create_experiment("demo2")
    run_id = new_run("demo2", demo2, "ppo", "ppo", TEST_TASKS[0], "test", 0, DEMO_BUDGET, legacy=True)
    _log(client, run_id, DEMO2_FINAL, DEMO_BUDGET, range(125, DEMO_BUDGET + 1, 125))
    client.set_terminated(run_id, "FINISHED")
    # Sweep "fresh": just started, one RUNNING run that has logged nothing yet.
    fresh = client.create_experiment("fresh")
    new_run("fresh", fresh, "mp3-bb", "mp3-bb", TEST_TASKS[0], "test", 0, DEMO_BUDGET)
    return store


def demo_expected_final(label: str, task: str) -> np.ndarray:
    """Final score per seed of a demo (label, task) cell as the analysis must see it: unfinished runs count with
    their latest value, the failed run not at all."""
    values = []
    for seed, final in enumerate(DEMO_FINAL[(label, task)]):
        last = DEMO_LAST_STEP.get((label, task, seed), DEMO_BUDGET)
        every = DEMO_EVAL_EVERY[label]
        last_eval = (last // every) * every
        values.append(final * last_eval / DEMO_BUDGET)
    return np.array(values)
