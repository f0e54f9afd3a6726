"""A SQL store's runs read straight from its tables (analysis/loading.py ``_stored_runs_sql``) are what MLflow's
``search_runs`` gives: the same runs, tags, latest steps and logged metrics, deleted runs left out."""

from __future__ import annotations

import math

from mlflow.entities import Metric
from mlflow.tracking import MlflowClient

from mp3rl.analysis import loading


def test_the_sql_read_of_a_store_equals_search_runs(tmp_path):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(uri)
    experiment = client.create_experiment("sweep")
    client.create_experiment("other")  # runs of another experiment are not read
    for i in range(4):
        run = client.create_run(experiment, tags={"mp3rl.seed": str(i), "mp3rl.grid.k": "5", "user.note": "x"})
        client.log_param(run.info.run_id, "lr", "0.1")
        if i != 2:  # run 2 logs no eval/success_rate, run 3 nothing at all
            steps = range(10, 10 * (i + 2), 10) if i != 3 else []
            client.log_batch(
                run.info.run_id,
                metrics=[Metric(k, float(s), 1000 + s, s) for s in steps for k in ("eval/success_rate", "loss")],
            )
        else:
            client.log_metric(run.info.run_id, "loss", 1.0, step=70)
        if i == 1:
            client.set_terminated(run.info.run_id, "FINISHED")
    deleted = client.create_run(experiment)
    client.delete_run(deleted.info.run_id)
    wanted = ("eval/success_rate", "env_steps")
    by_mlflow = {}
    for run in client.search_runs([experiment]):
        stored = loading._StoredRun.of(run)
        by_mlflow[stored.run_id] = stored
    by_sql = {r.run_id: r for r in loading._stored_runs_sql(uri, experiment, wanted)}
    assert set(by_sql) == set(by_mlflow) and deleted.info.run_id not in by_sql and len(by_sql) == 4
    for run_id, mine in by_sql.items():
        theirs = by_mlflow[run_id]
        assert (mine.run_name, mine.status, mine.start_time) == (theirs.run_name, theirs.status, theirs.start_time)
        assert mine.tags == {k: v for k, v in theirs.tags.items() if k.startswith(("mp3rl.", "mlflow."))}
        assert mine.metric_keys == theirs.metric_keys & set(wanted)
        assert mine.reached == theirs.reached or (math.isnan(mine.reached) and math.isnan(theirs.reached))
    assert sorted(r.reached for r in by_sql.values() if not math.isnan(r.reached)) == [10.0, 20.0, 70.0]
    assert sum(math.isnan(r.reached) for r in by_sql.values()) == 1  # the run that logged nothing
