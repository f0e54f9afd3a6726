"""The ETA of a running sweep: elapsed time and time to completion from the measured rates per label, on a fake
clock (the progress line's tracker) and on a synthetic MLflow store (``mp3rl report``)."""

from __future__ import annotations

import json

import pytest

from mp3rl.analysis import eta
from mp3rl.analysis.eta import EtaTracker, TrialProgress, estimate_eta, format_duration, sweep_makespan_s


class FakeClock:
    def __init__(self, t: float = 1000.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_format_duration():
    assert [format_duration(s) for s in (0, 45.9, 60, 725, 3600 * 3 + 125, 86400 * 2 + 3600 * 4 + 59)] == [
        "0s",
        "45s",
        "1m 00s",
        "12m 05s",
        "3h 02m",
        "2d 04h",
    ]


def test_makespan_is_list_scheduling_in_order():
    assert sweep_makespan_s([10, 10, 10, 10], 2) == 20
    assert sweep_makespan_s([30, 10, 10, 10], 2) == 30  # the three short ones share the other slot
    assert sweep_makespan_s([5], 3, busy_s=[20, 1]) == 20  # the new trial takes the slot freed at 0
    assert sweep_makespan_s([], 2, busy_s=[7]) == 7
    with pytest.raises(ValueError, match="slots"):
        sweep_makespan_s([1], 0)


def test_tracker_eta_from_the_rates_of_finished_and_running_trials():
    clock = FakeClock()
    trials = {f"t{i}": ("A" if i < 4 else "B", 1000) for i in range(6)}
    tracker = EtaTracker(trials, clock)
    assert "ETA unknown" in tracker.text()
    tracker.started("t0")
    tracker.started("t1")
    clock.t += 10
    tracker.result("t0", 500)  # A: 50 env steps/s
    tracker.result("t1", 500)
    e = tracker.eta()
    assert e.elapsed_s == 10 and e.rates == {"A": 50.0}
    # t0, t1: 10 s left each on 2 slots; then t2, t3 (A, 20 s each) and t4, t5 (B: no rate yet, the overall 50/s)
    assert e.remaining_s == pytest.approx(10 + 20 + 20)
    assert e.assumed_labels == ("B",)
    assert tracker.text() == "elapsed 10s, ETA 50s (rate of other labels for: B)"
    clock.t += 10
    tracker.result("t0", 1000)
    tracker.finished("t0")
    tracker.result("t1", 1000)
    tracker.finished("t1")
    tracker.started("t4")
    clock.t += 5
    tracker.result("t4", 1000)  # B: 200 env steps/s
    tracker.finished("t4")
    e = tracker.eta(slots=2)
    assert e.rates == {"A": 50.0, "B": 200.0} and e.assumed_labels == ()
    assert e.remaining_s == pytest.approx(25)  # t2, t3 at once (20 s each), then t5 (5 s), in sweep order
    assert e.elapsed_s == 25


def test_tracker_counts_a_restored_trial_from_its_first_result():
    clock = FakeClock()
    tracker = EtaTracker({"t0": ("A", 10_000)}, clock)
    tracker.result("t0", 6000)  # first seen after a restore from a checkpoint at ~6000 env steps
    clock.t += 10
    tracker.result("t0", 7000)
    e = tracker.eta()
    assert e.rates == {"A": 100.0}  # 1000 env steps in 10 s, not 7000
    assert e.remaining_s == pytest.approx(30)


def test_failed_trials_leave_no_work_and_unknown_trials_are_tolerated():
    clock = FakeClock()
    tracker = EtaTracker({"t0": ("A", 1000), "t1": ("A", 1000)}, clock)
    tracker.started("t0")
    tracker.started("t1")
    clock.t += 4
    tracker.result("t0", 400)
    tracker.failed("t1")
    tracker.result("t9", 10)  # a trial the tracker was not given: no remaining work known
    assert tracker.eta().remaining_s == pytest.approx(6)


def test_estimate_eta_on_records():
    trials = [
        TrialProgress("A", 100, 100, 0.0, 10.0),
        TrialProgress("A", 100, 50, 10.0),
        TrialProgress("A", 100),
        TrialProgress("A", 100, 0, None, None, failed=True),
    ]
    e = estimate_eta(trials, now=15.0, sweep_started_at=0.0)
    assert e.rates == {"A": 10.0} and e.elapsed_s == 15.0
    assert e.remaining_s == pytest.approx(5 + 10)  # one slot (one running): the rest of t1, then t2


# ----------------------------------------------------------------------------------------- a sweep in MLflow


def test_plan_tag_and_pending_trials():
    plan = eta.plan_tag([("A", 100), ("A", 100), ("B", 200)])
    assert json.loads(plan) == {"budget_env_steps": 200, "trials": 3, "labels": {"A": 2, "B": 1}}
    known = [TrialProgress("A", 100, 10, 0.0)]
    pending = eta.pending_from_plan(plan, known)
    assert sorted(t.label for t in pending) == ["A", "B"]
    long = eta.plan_tag((f"label-{i:05d}", 1) for i in range(2000))
    assert len(long) <= eta.MAX_TAG_CHARS and "labels" not in json.loads(long)
    assert [t.label for t in eta.pending_from_plan(long, known)] == ["?"] * 1999
    assert eta.pending_from_plan(None, known) == [] and eta.pending_from_plan("not json", known) == []


def test_sweep_eta_from_a_synthetic_mlflow_store(tmp_path):
    from mlflow.tracking import MlflowClient

    from mp3rl.analysis import run_schema as schema

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    client = MlflowClient(uri)
    exp = client.create_experiment("running-sweep")
    assert eta.sweep_eta_from_mlflow(uri, "no-such-sweep") is None
    client.set_experiment_tag(exp, eta.PLAN_TAG, eta.plan_tag([("A", 1000)] * 3 + [("B", 1000)]))

    def run(label, start_s, steps, status, end_s=None):
        r = client.create_run(
            exp, start_time=int(start_s * 1000), tags={schema.LABEL_TAG: label, schema.BUDGET_TAG: "1000"}
        )
        client.log_metric(r.info.run_id, schema.ENV_STEPS_METRIC, steps, step=steps)
        if status != "RUNNING":
            client.set_terminated(r.info.run_id, status, end_time=int(end_s * 1000))

    run("A", 100.0, 1000, "FINISHED", end_s=110.0)  # A: 100 env steps/s
    run("A", 110.0, 500, "RUNNING")
    assert eta.sweep_eta_from_mlflow(uri, "running-sweep", now=115.0) is not None
    e = eta.sweep_eta_from_mlflow(uri, "running-sweep", now=115.0)
    assert e.elapsed_s == pytest.approx(15.0) and e.rates == {"A": pytest.approx(1500 / 15)}
    # one slot: the running A (500 left at 100 per s), then the pending A and B (no run yet; B at A's rate)
    assert e.remaining_s == pytest.approx(5 + 10 + 10)
    assert e.assumed_labels == ("B",)
    client.set_terminated(client.search_runs([exp], "attributes.status = 'RUNNING'")[0].info.run_id, "FINISHED")
    assert eta.sweep_eta_from_mlflow(uri, "running-sweep", now=115.0) is None  # nothing running: no ETA
