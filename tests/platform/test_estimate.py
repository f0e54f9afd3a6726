"""``mp3rl estimate``: the projection of a trial from a short calibration, the sweep's totals, the sweep file's
figures and where ``mp3rl validate`` says they come from. Fast and deterministic: the calibration runs a fake
trial on a fake clock (the real trial's projection against its measured wall time is the ``full`` test in
test_estimate_full.py)."""

from __future__ import annotations

import math
import threading
from dataclasses import replace
from pathlib import Path

import pytest

from mp3rl.platform import estimate as est
from mp3rl.platform.sweep_spec import SweepError, validate_sweep


def sweep_doc(**changes):
    doc = {
        "name": "est-test",
        "tasks": ["mp3rl/Reacher5dSparse-v0"],
        "algorithms": [{"algorithm": "mp3-bb", "label": "MP3-BB"}, {"algorithm": "ppo", "label": "PPO"}],
        "seeds": 3,
        "budget": {"env_steps": 100000},
        "evaluation": {"every": 1, "episodes": 2},
        "resources": {"rollout_actors": 1, "envs_per_actor": 8, "cpus_per_actor": 0.5, "learner_cpus": 0.5},
        "checkpoint": {"every": 2, "keep": 2},
        "estimate": {"total_env_steps": 600000, "cpu_hours": 0.1},
    }
    doc.update(changes)
    return doc


# ------------------------------------------------------------------------------------------- a fake trial


class FakeClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


class FakeCosts:
    """Seconds of each part of a trial: setup S, sample a, update u, evaluation e (overlapped with the next
    update, as ``evaluation.overlap``), checkpoint C, finish F; ``spi`` env steps per iteration."""

    S, a, u, e, C, F, spi = 7.0, 2.0, 3.0, 1.5, 0.5, 4.0, 1000


class FakeSession:
    """What :func:`estimate.calibrate` and a trial driver use of a TrialSession, advancing a fake clock."""

    def __init__(self, clock: FakeClock, budget: int, costs=FakeCosts):
        self.clock, self.budget, self.c = clock, budget, costs
        clock.t += costs.S
        self.iteration, self.env_steps, self.finished = 0, 0, False
        self.pending: list = []
        self.loop = self
        self.held = None

    @property
    def done(self) -> bool:
        return self.env_steps >= self.budget

    def step(self):
        c = self.c
        self.iteration += 1
        self.env_steps += c.spi
        overlapped = c.e if self.held is not None else 0.0  # the previous iteration's evaluation
        self.clock.t += c.a + max(c.u, overlapped)
        self.held = None if self.done else (self.env_steps, {})
        if self.done:
            self.clock.t += c.e  # the last iteration is evaluated at once
            self.finalize()
        return {}

    def flush(self):
        self.clock.t += self.c.e
        self.held = None
        return []

    def save(self, directory):
        self.clock.t += self.c.C

    def finalize(self):
        self.clock.t += self.c.F
        self.finished = True

    def detach(self):
        return None

    def close(self):
        pass


class FakeSessions:
    clock = FakeClock()

    def __init__(self, folder: Path, name: str):
        pass

    def open(self, trial, settings, processes):
        return FakeSession(self.clock, trial.budget_env_steps)

    def metric_mean(self, session, key, skip_first):
        return {"time/update_s": FakeCosts.u, "time/eval_s": FakeCosts.e}[key]


def fake_trial_wall(budget: int, checkpoint_every: int) -> float:
    """A trial as Tune drives it (steps until done, a checkpoint every n-th iteration and at the end)."""
    clock = FakeClock()
    session = FakeSession(clock, budget)
    while not session.done:
        session.step()
        if session.iteration % checkpoint_every == 0 or session.done:
            session.save(None)
    return clock.t


@pytest.fixture
def sweep():
    return validate_sweep(sweep_doc())


def calibrated(sweep, iterations=2):
    FakeSessions.clock = FakeClock()
    cals = []
    for variant in est.variants_of(sweep):
        cal, _ = est.calibrate(
            variant,
            sweep,
            iterations,
            say=lambda _: None,
            machine_cpus=2,
            sessions=FakeSessions,
            clock=FakeSessions.clock,
        )
        cals.append(cal)
    return cals


# ------------------------------------------------------------------------------------------------ variants


def test_variants_group_trials_by_task_family_and_label(sweep):
    variants = est.variants_of(sweep)
    assert [v.name for v in variants] == ["reacher5d MP3-BB", "reacher5d PPO"]
    assert [len(v.trial_ids) for v in variants] == [3, 3]
    assert variants[0].trial.seed == 0 and variants[1].trial.label == "PPO"
    assert sorted(t for v in variants for t in v.trial_ids) == [t.trial_id for t in sweep.trials]


def test_off_policy_calibration_updates_from_the_first_iteration():
    sweep = validate_sweep(sweep_doc(algorithms=[{"algorithm": "sac", "label": "SAC"}], estimate={}))
    trial, starts = est._calibration_trial(est.variants_of(sweep)[0])
    assert starts is not None and starts > 0  # the preset waits before its first update
    assert trial.overrides["learning_starts"] == 0
    on_policy, none = est._calibration_trial(est.variants_of(validate_sweep(sweep_doc()))[0])
    assert none is None and "learning_starts" not in on_policy.overrides


# ------------------------------------------------------------------------------------------------ projection


@pytest.mark.parametrize("iterations", [3, 7, 50])
def test_projection_of_a_fake_trial_equals_its_wall_time(sweep, iterations):
    cal = calibrated(sweep, iterations=2)[0]
    budget = iterations * FakeCosts.spi
    assert cal.env_steps_per_iteration == FakeCosts.spi
    assert cal.steady_step_s == pytest.approx(FakeCosts.a + max(FakeCosts.u, FakeCosts.e))
    assert cal.trial_wall_s(budget, 2) == pytest.approx(fake_trial_wall(budget, 2))


def test_projection_takes_evaluation_out_of_iterations_that_do_not_evaluate(sweep):
    e_heavy = replace(calibrated(sweep)[0], eval_s=5.0, update_s=3.0, step_s=(5.0, 7.0))
    every_5 = replace(e_heavy, eval_every=5)
    # 10 iterations, evaluated at 5 and 10: iterations 2..10 carry one overlapped evaluation (of iteration 5)
    plain = 7.0 - (5.0 - 3.0)  # the evaluation adds max(u, e) - u to an overlapped iteration
    expected_iterations = 5.0 + 1 * 7.0 + 8 * plain
    fixed = e_heavy.setup_s + e_heavy.last_eval_s + 5 * e_heavy.checkpoint_s + e_heavy.finish_s
    assert every_5.trial_wall_s(10 * 1000, 2) == pytest.approx(expected_iterations + fixed)
    no_overlap = replace(every_5, overlap=False)
    assert no_overlap.step_without_eval_s == pytest.approx(7.0 - 5.0)


def test_off_policy_projection_drops_updates_before_learning_starts(sweep):
    cal = replace(calibrated(sweep)[0], learning_starts=5500)
    # iterations 1..5 sample 1000..5000 env steps < 5500: no update; from iteration 6 on they update
    assert cal.trial_wall_s(10_000, 2) == pytest.approx(
        replace(cal, learning_starts=None).trial_wall_s(10_000, 2) - 5 * FakeCosts.u
    )


def test_sweep_totals_cpu_hours_and_wall_on_a_cluster(sweep):
    estimate = est.SweepEstimate(sweep, tuple(calibrated(sweep)))
    walls = estimate.trial_walls_s()
    assert len(walls) == 6
    one = fake_trial_wall(100_000, 2)
    assert all(w == pytest.approx(one) for w in walls.values())
    assert estimate.cpus_per_trial == 1.0 and estimate.slots(2) == 2 and estimate.slots(7.5) == 7
    assert estimate.cpu_hours(2) == pytest.approx(6 * one / 3600)
    assert estimate.wall_s(2) == pytest.approx(3 * one)  # 6 equal trials, 2 at a time
    assert estimate.wall_s(100) == pytest.approx(one)
    capped = est.SweepEstimate(
        validate_sweep(sweep_doc(resources={**sweep_doc()["resources"], "max_concurrent_trials": 1})),
        estimate.calibrations,
    )
    assert capped.slots(100) == 1 and capped.wall_s(100) == pytest.approx(6 * one)
    with pytest.raises(SweepError, match="--cpus"):
        est.check_cpus(sweep, 0.5)


def test_reused_processes_start_fresh_once_per_slot(sweep):
    fresh, reset = calibrated(sweep)
    fresh = replace(fresh, setup_s=20.0)
    reset = replace(reset, setup_s=1.0, reused_processes=True)
    estimate = est.SweepEstimate(sweep, (fresh, reset))
    walls = estimate.trial_walls_s()
    base = fresh.trial_wall_s(100_000, 2, 0.0)
    assert all(w == pytest.approx(base + 1.0) for w in walls.values())  # each trial: a reset
    assert estimate.wall_s(2) == pytest.approx(3 * (base + 1.0) + 19.0)  # + the fresh start of both slots
    assert estimate.cpu_hours(2) == pytest.approx((6 * (base + 1.0) + 2 * 19.0) / 3600)
    no_reuse = validate_sweep(sweep_doc(resources={**sweep_doc()["resources"], "reuse_processes": False}))
    assert est.SweepEstimate(no_reuse, (fresh, replace(reset, reused_processes=False))).wall_s(100) == pytest.approx(
        base + 20.0
    )


def test_report_lines_state_rates_trial_time_total_and_cpus(sweep):
    estimate = est.SweepEstimate(sweep, tuple(calibrated(sweep)))
    lines = est.report_lines(estimate, 4)
    assert "env steps/s" in lines[0]
    assert lines[1].startswith("reacher5d MP3-BB") and f"{1000 / 5.0:,.0f}" in lines[1]
    assert "total: 6 trials" in lines[3] and "1 CPUs per trial" in lines[3]
    assert lines[4].startswith("on 4 CPUs: 4 trials at a time")
    over = est.SweepEstimate(sweep, tuple(replace(c, cpus_per_trial=8.0) for c in estimate.calibrations))
    assert "oversubscribed" in est.report_lines(over, 8)[-1]


def test_saved_measurements_project_the_same(sweep, tmp_path):
    estimate = _stamped(sweep)
    est.save_estimate(estimate, tmp_path / "m.json")
    loaded = est.load_estimate(sweep, tmp_path / "m.json")
    assert loaded.calibrations == estimate.calibrations and loaded.machine == "test machine"
    assert loaded.wall_s(3) == estimate.wall_s(3)
    other = validate_sweep(sweep_doc(algorithms=[{"algorithm": "trpl", "label": "TRPL"}], estimate={}))
    with pytest.raises(SweepError, match="no measurement of variant 'reacher5d TRPL'"):
        est.load_estimate(other, tmp_path / "m.json")


# ------------------------------------------------------------------------------------- the file and the page


WHEN = "MEASURED-AT"  # the measurement time the stamped estimates carry (any text)
HEADER = """# A sweep
# Total: 6 trials x 100,000 = 600,000 env steps; estimated 0.1 CPU-hours.
# Layout: one rollout actor.
name: est-test
estimate: {total_env_steps: 600000, cpu_hours: 0.1}
"""


def _stamped(sweep):
    """An estimate of ``sweep`` with the machine, time and load a measurement records (fixed test values)."""
    return est.SweepEstimate(sweep, tuple(calibrated(sweep)), WHEN, "test machine", (1.0, 2.0))


def test_update_adds_the_figure_to_a_file_never_measured(sweep, tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(HEADER.replace(", cpu_hours: 0.1}", "}"))
    estimate = _stamped(sweep)
    est.update_sweep_file(path, estimate, 2)
    figure = est._one_decimal(estimate.cpu_hours(2))
    assert f"estimate: {{total_env_steps: 600000, cpu_hours: {figure}}}" in path.read_text()
    assert sum(ln.startswith(est.COST_LINE) for ln in path.read_text().splitlines()) == 1


def test_update_writes_figures_and_validate_names_their_source(sweep, tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(HEADER)
    assert "stated by the file, not measured" in est.stated_source(path, 0.1, "est-test", tmp_path / "page.md")
    estimate = _stamped(sweep)
    est.update_sweep_file(path, estimate, 2)
    lines = path.read_text().splitlines()
    assert (
        lines[1].startswith("# Total:")
        and lines[2].startswith(est.COST_LINE)
        and lines[3].startswith(est.PER_TRIAL_LINE)
    )
    assert lines[4] == "# Layout: one rollout actor."
    figure = est._one_decimal(estimate.cpu_hours(2))
    assert f"cpu_hours: {figure}" in path.read_text()
    est.update_sweep_file(path, estimate, 2)  # again: the cost lines are replaced, not repeated
    assert sum(ln.startswith(est.COST_LINE) for ln in path.read_text().splitlines()) == 1
    page = tmp_path / "page.md"
    est.update_page(page, est.page_section(estimate, 2, "mp3rl estimate s.yaml"), "est-test")
    source = est.stated_source(path, figure, "est-test", page)
    assert source.startswith(f"measured by `mp3rl estimate` {WHEN} on test machine")
    assert "another figure" in est.stated_source(path, figure + 1, "est-test", page)
    text = page.read_text()
    page.write_text(text.replace("short calibration trials", "an older intro's words"))
    est.update_page(page, est.page_section(estimate, 4, "mp3rl estimate s.yaml"), "est-test")
    assert "an older intro's words" not in page.read_text()  # the intro states this version's model
    assert page.read_text().count("## est-test") == 1 and page.read_text() != text
    assert "| reacher5d PPO | `mp3rl/Reacher5dSparse-v0` | 3 |" in page.read_text()


def test_update_refuses_a_file_without_one_cpu_hours(sweep, tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(HEADER.replace("cpu_hours: 0.1", "cpu_hours: 0.1, other_cpu_hours: 2"))
    estimate = est.SweepEstimate(sweep, tuple(calibrated(sweep)))
    with pytest.raises(SweepError, match="exactly once"):
        est.update_sweep_file(path, estimate, 2)


def test_cli_bad_input_is_refused_before_any_compute(capsys, tmp_path):
    assert est.main(["demo.yaml", "--iterations", "1"]) == 2
    assert "--iterations" in capsys.readouterr().err
    assert est.main(["sweeps/metaworld50.yaml", "--cpus", "4"]) == 2
    assert "--cpus: 4 CPUs hold no trial of this sweep: one trial needs 5 CPUs" in capsys.readouterr().err
    assert est.main(["demo.yaml", "--load", str(tmp_path / "missing.json")]) == 2
    assert "--load" in capsys.readouterr().err
    assert not math.isnan(est.default_cpus(validate_sweep(sweep_doc())))


def test_cost_line_says_upper_bound_when_measured_under_load(sweep):
    cals = tuple(calibrated(sweep))  # machine_cpus 2
    quiet = est.SweepEstimate(sweep, cals, "d", "m", (1.5, 3.9))  # after: the calibrations' own load
    busy = est.SweepEstimate(sweep, cals, "d", "m", (2.5, 3.0))
    assert "upper bound" not in est.cost_lines(quiet, 2)[0]
    assert "upper bound" in est.cost_lines(busy, 2)[0] and busy.loaded and not quiet.loaded


# ------------------------------------------------------------------------------------ calibrations at once


def test_as_many_calibrations_at_once_as_the_sweep_runs_trials_on_the_machine(sweep):
    assert est.concurrent_calibrations(sweep, 2) == 2  # 1-CPU trials on 2 CPUs
    assert est.concurrent_calibrations(sweep, 64) == 6  # no more than the sweep's trials
    capped = validate_sweep(sweep_doc(resources={**sweep_doc()["resources"], "max_concurrent_trials": 1}))
    assert est.concurrent_calibrations(capped, 2) == 1
    five = validate_sweep(sweep_doc(resources={**sweep_doc()["resources"], "learner_cpus": 4.5}))
    assert est.concurrent_calibrations(five, 2) == 1  # one trial, oversubscribed


def test_calibrations_at_once_give_their_mean(sweep):
    one = calibrated(sweep)[0]
    other = replace(one, setup_s=one.setup_s + 2, step_s=(9.0, 5.0, 7.0), update_s=5.0, finish_s=one.finish_s + 4)
    mean = est.mean_calibration([replace(one, step_s=(7.0, 3.0)), other])
    assert mean.concurrent == 2 and mean.step_s == (8.0, 4.0)  # the iterations both ran
    assert mean.setup_s == pytest.approx(one.setup_s + 1) and mean.update_s == pytest.approx((FakeCosts.u + 5) / 2)
    assert mean.finish_s == pytest.approx(one.finish_s + 2) and mean.variant == one.variant
    assert est.mean_calibration([one]) is one


class TogetherSessions(FakeSessions):
    """Fake trials that only open once all of them are opening: calibrations run one after the other would
    never pass the barrier."""

    barrier: threading.Barrier
    fail_copy: int | None = None
    opened: list = []

    def open(self, trial, settings, processes):
        index = self.barrier.wait(timeout=10)
        TogetherSessions.opened.append(processes)
        if self.fail_copy is not None and index == self.fail_copy:
            raise RuntimeError("copy failed")
        session = FakeSession(FakeClock(), trial.budget_env_steps)
        session.detach = lambda: Handed()
        return session


class Handed:
    killed = 0

    def kill(self):
        Handed.killed += 1


def test_calibrations_run_at_once_and_hand_on_their_processes(sweep):
    variant = est.variants_of(sweep)[0]
    TogetherSessions.barrier, TogetherSessions.fail_copy, TogetherSessions.opened = threading.Barrier(2), None, []
    lines: list[str] = []
    cal, handed = est.calibrate_together(
        variant, sweep, ["p0", "p1"], 2, say=lines.append, machine_cpus=2, sessions=TogetherSessions
    )
    assert cal.concurrent == 2 and len(cal.step_s) == 2 and cal.reused_processes
    assert sorted(TogetherSessions.opened) == ["p0", "p1"]  # each reuses its own slot's processes
    assert len(handed) == 2 and all(isinstance(h, Handed) for h in handed)
    assert any("[1/2]" in ln for ln in lines) and any("[2/2]" in ln for ln in lines)


def test_a_failed_calibration_fails_all_and_kills_what_the_others_started(sweep):
    variant = est.variants_of(sweep)[0]
    TogetherSessions.barrier, TogetherSessions.fail_copy, Handed.killed = threading.Barrier(2), 0, 0
    with pytest.raises(RuntimeError, match="copy failed"):
        est.calibrate_together(
            variant, sweep, [None, None], 2, say=lambda _: None, machine_cpus=2, sessions=TogetherSessions
        )
    assert Handed.killed == 1


def test_the_sweeps_start_and_end_count_once_in_its_wall_time_and_are_kept(sweep, tmp_path):
    estimate = _stamped(sweep)
    started = replace(estimate, startup_s=25.0)
    assert started.wall_s(2) == pytest.approx(estimate.wall_s(2) + 25.0)
    assert started.wall_s(100) == pytest.approx(estimate.wall_s(100) + 25.0)
    assert started.cpu_hours(2) == estimate.cpu_hours(2)  # no trial reserves CPUs for it
    assert "(incl. 25s of the sweep's start and end)" in est.report_lines(started, 2)[-2]
    est.save_estimate(started, tmp_path / "m.json")
    assert est.load_estimate(sweep, tmp_path / "m.json").startup_s == 25.0
