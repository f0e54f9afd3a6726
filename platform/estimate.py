"""``mp3rl estimate FILE``: what a sweep will cost, measured on this machine.

Each distinct variant of the sweep, (task family, label, resources), runs a short calibration trial through the
platform's own trial loop, :class:`~mp3rl.platform.trial.TrialSession` as a Tune trial and ``mp3rl train`` drive
it: its processes start, it runs ``--iterations`` iterations (sampling, the updates, the evaluation), writes one
checkpoint and finishes (final checkpoint artifacts, the evaluation video if the sweep renders one), in a temporary
MLflow store and folder. Off-policy methods (a config with ``learning_starts``) are calibrated with
``learning_starts: 0`` so that every calibration iteration includes its updates; the projection then takes the
updates out of the iterations that a real trial spends before ``learning_starts``. The calibration evaluates after
every iteration; a sweep that evaluates every n-th iteration is projected with the evaluation taken out of the
other iterations. With ``resources.reuse_processes`` each calibration after the first resets the previous one's
processes, as most trials of such a sweep start. Trials that share a machine's cores can run slower than one trial
alone (a trial's learner, rollout actors and overlapped evaluation keep more than one core busy at times): each
variant is therefore calibrated with as many trials at once as the sweep runs at a time on this machine, and its
figures are their means.

The projection of one trial of budget B (:meth:`Calibration.trial_wall_s`)::

    start-up + first iteration + (iterations(B) - 1) x steady iteration + last evaluation
             + checkpoints x checkpoint + finish

(steady iteration: the mean of the calibration's iterations after the first, each the wall time of one
``TrialSession.step``; checkpoints: every ``checkpoint.every`` iterations and at the end, as Tune writes them).
CPU-hours are reserved CPU-hours: the trial's wall time x its CPUs (``resources``: driver + learner + rollout
actors), what a cluster bills. The sweep's wall time on ``--cpus N`` runs floor(N / CPUs per trial) trials at a time
(``max_concurrent_trials`` if lower) in sweep order (:func:`~mp3rl.analysis.eta.sweep_makespan_s`), plus the
sweep's own start and end once (Ray started and stopped, the cold start of its first processes). The figures are
this machine's, under its load at the time (the page states the load average): a trial that reserves more CPUs
than the machine has is calibrated oversubscribed (the output says so) and its wall time is then an upper bound; a
task family is represented by its first task; Tune's own per-trial bookkeeping is not in the figure.

``--page FILE`` writes (or updates) this sweep's section of a Markdown page with the machine, the date and the
load; ``--update`` writes the measured CPU-hours into the file's ``estimate.cpu_hours`` and its header's cost lines
(``# Cost (measured by `mp3rl estimate` ...``), which ``mp3rl validate`` reads to say where its figure comes from;
``--save`` / ``--load`` keep the measurements to project them again (another ``--cpus``) without measuring.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform as host
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mp3rl.analysis import run_schema as schema
from mp3rl.analysis.eta import format_duration, sweep_makespan_s
from mp3rl.platform.sweep_spec import SweepError, TrialSpec, ValidatedSweep

if TYPE_CHECKING:
    from mp3rl.platform.trial_loop import TrialProcesses

DEFAULT_ITERATIONS = 3
#: the sweep header's cost lines, written by ``mp3rl estimate --update`` (where and when: docs/estimates.md)
COST_LINE = "# Cost:"
PER_TRIAL_LINE = "# Cost per trial:"
#: the same lines as earlier versions wrote them (replaced by --update)
_OLD_COST_LINES = (
    "# Cost (measured by `mp3rl estimate`; machine and date in docs/estimates.md):",
    "# Cost per trial (measured by `mp3rl estimate`):",
)
PAGE_TITLE = "# Sweep cost estimates, measured"


# --------------------------------------------------------------------------------------------------- variants


@dataclass(frozen=True)
class Variant:
    """One distinct (task family, label, resources) of a sweep: its trials cost alike.

    Attributes:
        family: the task family (the appendix-F experiment of the tasks, e.g. ``"metaworld"``).
        label: the algorithm entry's label (with its grid values).
        trial: the representative trial (the family's first task, the first seed).
        budgets: the env-step budget of each of the variant's trials, in sweep order.
        trial_ids: their trial ids, in sweep order.
    """

    family: str
    label: str
    trial: TrialSpec
    trial_ids: tuple[str, ...]
    budgets: tuple[int, ...]

    @property
    def name(self) -> str:
        return f"{self.family} {self.label}"


def variants_of(sweep: ValidatedSweep) -> list[Variant]:
    """The sweep's variants in order of first appearance (the resources are the sweep's, one for all)."""
    from mp3rl.platform import algorithm_catalog

    groups: dict[tuple[str, str], list[TrialSpec]] = {}
    for trial in sweep.trials:
        groups.setdefault((algorithm_catalog.experiment_of(trial.task), trial.label), []).append(trial)
    return [
        Variant(family, label, trials[0], tuple(t.trial_id for t in trials), tuple(t.budget_env_steps for t in trials))
        for (family, label), trials in groups.items()
    ]


# ------------------------------------------------------------------------------------------------ calibration


@dataclass(frozen=True)
class Calibration:
    """What one calibration trial measured (seconds, env steps), and its projection to a full trial.

    Attributes:
        variant: the variant calibrated.
        setup_s: opening the trial (processes started, MLflow run made).
        step_s: wall time of each ``TrialSession.step`` (one iteration, MLflow logging included).
        env_steps_per_iteration: env steps one iteration samples.
        update_s: the learner's mean update time per iteration (``time/update_s``, after the first).
        eval_s: mean evaluation time (``time/eval_s`` of the evaluated iterations).
        last_eval_s: the evaluation after the last iteration (a real trial's last iteration is evaluated at once).
        checkpoint_s: writing one checkpoint.
        finish_s: finishing the trial (final checkpoint as artifacts, the video if rendered, run FINISHED).
        eval_every: the sweep's ``evaluation.every``; overlap: its ``evaluation.overlap``.
        learning_starts: the preset's ``learning_starts`` (off-policy) or ``None``.
        cpus_per_trial: CPUs the trial reserves; machine_cpus: CPUs of the machine it was calibrated on.
        reused_processes: its processes were a previous calibration's, reset (``resources.reuse_processes``:
            most trials of a sweep start so), so ``setup_s`` is a reset, not a fresh start.
        concurrent: calibration trials that ran at once (as many as the sweep runs at a time on the machine, so
            that they contend for its cores as the sweep's trials do); each figure is their mean.
    """

    variant: Variant
    setup_s: float
    step_s: tuple[float, ...]
    env_steps_per_iteration: float
    update_s: float
    eval_s: float
    last_eval_s: float
    checkpoint_s: float
    finish_s: float
    eval_every: int
    overlap: bool
    learning_starts: int | None
    cpus_per_trial: float
    machine_cpus: float
    reused_processes: bool = False
    concurrent: int = 1

    @property
    def steady_step_s(self) -> float:
        """Mean iteration after the first (the first warms up); the first alone if there is no other."""
        rest = self.step_s[1:] or self.step_s
        return float(np.mean(rest))

    @property
    def step_without_eval_s(self) -> float:
        """An iteration that does not evaluate: with overlap the evaluation ran beside the update, so only what it
        added beyond the update comes off; without overlap all of it."""
        hidden = max(self.update_s, self.eval_s) - self.update_s if self.overlap else self.eval_s
        return max(self.steady_step_s - hidden, 1e-3)

    @property
    def env_steps_per_s(self) -> float:
        """Env steps per second of a steady iteration (sampling, updates, evaluation)."""
        return self.env_steps_per_iteration / self.steady_step_s

    @property
    def oversubscribed(self) -> bool:
        return self.cpus_per_trial > self.machine_cpus + 1e-9

    def iterations(self, budget: int) -> int:
        return max(1, math.ceil(budget / self.env_steps_per_iteration))

    def trial_wall_s(self, budget: int, checkpoint_every: int, setup_s: float | None = None) -> float:
        """Projected wall time (s) of one trial of ``budget`` env steps checkpointing every ``checkpoint_every``
        iterations and at its end (as Tune does), starting up in ``setup_s`` (default: as calibrated)."""
        n = self.iterations(budget)
        evaluations = n // self.eval_every + (1 if n % self.eval_every else 0)  # the last one is always evaluated
        with_eval_steps = max(0, evaluations - 1)  # besides the last iteration's, evaluated at its end
        later = n - 1
        plain = max(0, later - with_eval_steps)
        iterations_s = (
            self.step_s[0] + min(with_eval_steps, later) * self.steady_step_s + plain * self.step_without_eval_s
        )
        if self.learning_starts:
            # iteration i updates once i x (steps per iteration) >= learning_starts: the ones before skip the update
            before = min(n, max(0, math.ceil(self.learning_starts / self.env_steps_per_iteration) - 1))
            iterations_s -= before * self.update_s
        checkpoints = n // checkpoint_every + (1 if n % checkpoint_every else 0)
        setup = self.setup_s if setup_s is None else setup_s
        return setup + iterations_s + self.last_eval_s + checkpoints * self.checkpoint_s + self.finish_s


def _calibration_trial(variant: Variant) -> tuple[TrialSpec, int | None]:
    """The variant's trial as calibrated, and the preset's ``learning_starts`` (None: not off-policy)."""
    from mp3rl.platform import algorithm_catalog

    trial = variant.trial
    config = algorithm_catalog.resolve(trial.algorithm, trial.task, trial.overrides).config
    starts = getattr(config, "learning_starts", None)
    if starts is None:
        return trial, None
    return replace(trial, overrides={**trial.overrides, "learning_starts": 0}), int(starts)


def _metric_mean(uri: str, run_id: str, key: str, skip_first: bool) -> float:
    """Mean of a run's metric over its steps (the first left out if ``skip_first``; evaluation times: only the
    iterations that evaluated); 0 if it logged none."""
    from mp3rl.platform.tracking import client

    values = [m.value for m in sorted(client(uri).get_metric_history(run_id, key), key=lambda m: m.step)]
    if skip_first and len(values) > 1:
        values = values[1:]
    values = [v for v in values if v > 0] if key == schema.EVAL_TIME_METRIC else values
    return float(np.mean(values)) if values else 0.0


class MlflowSessions:
    """Opens the calibration's :class:`~mp3rl.platform.trial.TrialSession` on a temporary MLflow store in
    ``folder`` (its experiment made here, before anything is timed: a sweep makes it once) and reads back the
    means of its metrics. :func:`calibrate` takes another factory of this shape in tests (a fake trial)."""

    def __init__(self, folder: Path, name: str):
        from mp3rl.platform.tracking import ensure_experiment

        self.name, self.uri = name, f"sqlite:///{folder / 'mlflow.db'}"
        ensure_experiment(self.uri, name)

    def open(self, trial: TrialSpec, settings: Any, processes: TrialProcesses | None) -> Any:
        from mp3rl.platform.trial import TrialSession

        return TrialSession(self.name, trial, settings, self.uri, None, processes)

    def metric_mean(self, session: Any, key: str, skip_first: bool) -> float:
        return _metric_mean(self.uri, session.tracker.run_id, key, skip_first)


def calibrate(
    variant: Variant,
    sweep: ValidatedSweep,
    iterations: int = DEFAULT_ITERATIONS,
    say: Callable[[str], None] = print,
    machine_cpus: float | None = None,
    processes: TrialProcesses | None = None,
    sessions: Callable[[Path, str], Any] = MlflowSessions,
    clock: Callable[[], float] = time.perf_counter,
) -> tuple[Calibration, TrialProcesses | None]:
    """Run the variant's calibration trial (see the module docstring) in a temporary folder; Ray must be running
    (:func:`start_ray`). ``processes``: a previous calibration's learner and rollout actors, reset for this one as
    a sweep with ``resources.reuse_processes`` resets them for its next trial. Returns the calibration and its
    processes (handed on when the sweep reuses processes, else ``None``: closed with the trial).
    ``sessions`` / ``clock``: what opens the trial and what times it (:class:`MlflowSessions`, the wall clock)."""
    from mp3rl.platform.trial_loop import TrialSettings

    spec = sweep.spec
    trial, learning_starts = _calibration_trial(variant)
    settings = TrialSettings.of(spec)
    # every calibration iteration evaluates (trial_wall_s takes the evaluation out of the others)
    settings = replace(settings, evaluation=spec.evaluation.model_copy(update={"every": 1}))
    tmp = Path(tempfile.mkdtemp(prefix="mp3rl-estimate-"))
    reused = processes is not None
    try:
        factory = sessions(tmp, f"estimate-{spec.name}"[:100])
        t0 = clock()
        session = factory.open(trial, settings, processes)
        setup_s = clock() - t0
        try:
            steps, sampled = [], []
            for i in range(iterations):
                t = clock()
                session.step()
                steps.append(clock() - t)
                sampled.append(session.env_steps)
                say(
                    f"[estimate {spec.name}] {variant.name}: iteration {i + 1}/{iterations}, "
                    f"{steps[-1]:.1f} s, env steps {session.env_steps:,}"
                )
                if session.done:
                    break
            t = clock()
            if session.loop.held is not None:  # the last iteration's evaluation (a real trial's ends with it)
                session.pending.extend(session.loop.flush())
            last_eval_s = clock() - t
            t = clock()
            session.save(tmp / "checkpoint")
            checkpoint_s = clock() - t
            t = clock()
            if not session.done:
                session.finalize()  # a trial that reached its budget finalised in its last step
            finish_s = clock() - t
            processes = session.detach() if spec.resources.reuse_processes else None
        finally:
            session.close()
        update_s = factory.metric_mean(session, schema.UPDATE_TIME_METRIC, skip_first=True)
        eval_s = factory.metric_mean(session, schema.EVAL_TIME_METRIC, skip_first=False)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    calibration = Calibration(
        variant=variant,
        setup_s=setup_s,
        step_s=tuple(steps),
        env_steps_per_iteration=sampled[-1] / len(sampled),
        update_s=update_s,
        eval_s=eval_s,
        last_eval_s=last_eval_s,
        checkpoint_s=checkpoint_s,
        finish_s=finish_s,
        eval_every=spec.evaluation.every,
        overlap=spec.evaluation.overlap,
        learning_starts=learning_starts,
        cpus_per_trial=spec.resources.cpus_per_trial,
        machine_cpus=float(machine_cpus if machine_cpus is not None else machine_cpu_count()),
        reused_processes=reused,
    )
    return calibration, processes


def trials_at_a_time(sweep: ValidatedSweep, cpus: float) -> int:
    """Trials of ``sweep`` that run at a time on ``cpus`` CPUs: floor(CPUs / CPUs per trial), or
    ``max_concurrent_trials`` if lower (0 if one trial does not fit)."""
    n = int(math.floor(cpus / sweep.spec.resources.cpus_per_trial + 1e-9))
    cap = sweep.spec.resources.max_concurrent_trials
    return min(n, cap) if cap is not None else n


def concurrent_calibrations(sweep: ValidatedSweep, machine_cpus: float) -> int:
    """Calibration trials to run at once: as many as the sweep runs at a time on ``machine_cpus`` CPUs
    (:func:`trials_at_a_time`), no more than its trials, at least one (a trial that reserves more CPUs than the
    machine has runs alone, oversubscribed)."""
    return max(1, min(trials_at_a_time(sweep, machine_cpus), len(sweep.trials)))


def mean_calibration(calibrations: list[Calibration]) -> Calibration:
    """One calibration of several that ran at once: each figure their mean (iteration by iteration for the step
    times, over the iterations all of them ran)."""
    if len(calibrations) == 1:
        return calibrations[0]
    n = min(len(c.step_s) for c in calibrations)

    means = {name: float(np.mean([getattr(c, name) for c in calibrations])) for name in _MEASURED}
    steps = tuple(float(np.mean([c.step_s[i] for c in calibrations])) for i in range(n))
    return replace(calibrations[0], **means, step_s=steps, concurrent=len(calibrations))


#: the figures of a :class:`Calibration` that :func:`mean_calibration` averages (besides the step times)
_MEASURED = (
    "setup_s",
    "env_steps_per_iteration",
    "update_s",
    "eval_s",
    "last_eval_s",
    "checkpoint_s",
    "finish_s",
)


def calibrate_together(
    variant: Variant,
    sweep: ValidatedSweep,
    processes: list[TrialProcesses | None],
    iterations: int = DEFAULT_ITERATIONS,
    say: Callable[[str], None] = print,
    machine_cpus: float | None = None,
    sessions: Callable[[Path, str], Any] = MlflowSessions,
) -> tuple[Calibration, list[TrialProcesses | None]]:
    """Run ``len(processes)`` calibration trials of the variant at once (each in a thread of its own, driving its
    own trial as a Tune trial's driver does; ``processes[i]``: what the i-th reuses, see :func:`calibrate`), so
    that they share the machine's cores as that many trials of the sweep do. Returns their
    :func:`mean_calibration` and each one's processes (what a failed one started is killed)."""
    if len(processes) == 1:
        calibration, handed_on = calibrate(variant, sweep, iterations, say, machine_cpus, processes[0], sessions)
        return calibration, [handed_on]

    def run(i: int) -> tuple[Calibration, TrialProcesses | None]:
        def said(line: str) -> None:
            say(line.replace(f"{variant.name}:", f"{variant.name} [{i + 1}/{len(processes)}]:", 1))

        return calibrate(variant, sweep, iterations, said, machine_cpus, processes[i], sessions)

    with ThreadPoolExecutor(max_workers=len(processes), thread_name_prefix="mp3rl-estimate") as pool:
        futures = [pool.submit(run, i) for i in range(len(processes))]
    done, failed = [], []
    for future in futures:
        err = future.exception()
        if err is None:
            done.append(future.result())
        else:
            failed.append(err)
    if failed:
        for _, handed_on in done:
            if handed_on is not None:
                handed_on.kill()
        raise failed[0]
    return mean_calibration([c for c, _ in done]), [p for _, p in done]


# ------------------------------------------------------------------------------------------------- the sweep


@dataclass(frozen=True)
class SweepEstimate:
    """The calibrations of every variant of a sweep and what they project for the whole sweep."""

    sweep: ValidatedSweep
    calibrations: tuple[Calibration, ...]
    measured_at: str = ""  # ISO date-time (UTC) of the calibration
    machine: str = ""
    load_average: tuple[float, float] = (float("nan"), float("nan"))  # 1-min load before / after
    #: the sweep's own start and end, once per sweep (s): Ray started and stopped, and what the first processes
    #: of a fresh Ray take beyond a trial's start-up (imports from a cold cache); 0 where Ray was running already
    startup_s: float = 0.0

    @property
    def cpus_per_trial(self) -> float:
        return self.sweep.spec.resources.cpus_per_trial

    def _setup_s(self) -> tuple[dict[str, float], float]:
        """(start-up of a trial of each variant by variant name, the extra start-up of a trial in fresh processes).

        Without ``resources.reuse_processes`` every trial starts fresh processes: each variant's own (fresh)
        start-up, no extra. With it, a trial starts in the processes of the trial before it in its slot (reset),
        so a variant's trials take its reset, and the first trial of each slot also the fresh start-up's extra
        (the first calibration starts fresh; a variant calibrated fresh takes the mean reset of the others)."""
        fresh = [c.setup_s for c in self.calibrations if not c.reused_processes]
        reset = [c.setup_s for c in self.calibrations if c.reused_processes]
        if not self.sweep.spec.resources.reuse_processes or not reset:
            return {c.variant.name: c.setup_s for c in self.calibrations}, 0.0
        mean_reset = float(np.mean(reset))
        setups = {c.variant.name: c.setup_s if c.reused_processes else mean_reset for c in self.calibrations}
        return setups, max(0.0, float(np.mean(fresh)) - mean_reset) if fresh else 0.0

    def trial_walls_s(self) -> dict[str, float]:
        """Projected wall time (s) of every trial, by trial id (start-up: see :meth:`_setup_s`; the first trials
        of the slots get the fresh start-up's extra in :meth:`wall_s` and :meth:`cpu_hours`)."""
        every = self.sweep.spec.checkpoint.every
        setups, _ = self._setup_s()
        out = {}
        for cal in self.calibrations:
            for tid, budget in zip(cal.variant.trial_ids, cal.variant.budgets):
                out[tid] = cal.trial_wall_s(budget, every, setups[cal.variant.name])
        return out

    @property
    def loaded(self) -> bool:
        """The machine had other work: its 1-minute load average before the calibration above its CPUs. (The load
        after counts the calibration's own processes, several at once, so it says nothing about other work.)"""
        cpus = max((c.machine_cpus for c in self.calibrations), default=0.0)
        before = self.load_average[0]
        return before == before and before > cpus  # nan: unknown

    @property
    def iterations(self) -> int:
        """Calibration iterations per variant (fewer where a trial reached its budget first)."""
        return max((len(c.step_s) for c in self.calibrations), default=0)

    def variant_walls_s(self, calibration: Calibration) -> list[float]:
        """Projected wall time (s) of each trial of the calibration's variant, in sweep order."""
        walls = self.trial_walls_s()
        return [walls[tid] for tid in calibration.variant.trial_ids]

    def _fresh_starts(self, cpus: float) -> int:
        return min(self.slots(cpus), len(self.sweep.trials))

    def cpu_hours(self, cpus: float) -> float:
        """Reserved CPU-hours of the whole sweep run on ``cpus`` CPUs."""
        extra = self._fresh_starts(cpus) * self._setup_s()[1]
        return (sum(self.trial_walls_s().values()) + extra) * self.cpus_per_trial / 3600.0

    def slots(self, cpus: float) -> int:
        """Trials at a time on ``cpus`` CPUs (:func:`trials_at_a_time`)."""
        return trials_at_a_time(self.sweep, cpus)

    def wall_s(self, cpus: float) -> float:
        """The sweep's wall time (s) on ``cpus`` CPUs, trials in sweep order as slots free up."""
        walls = self.trial_walls_s()
        durations = [walls[t.trial_id] for t in self.sweep.trials]
        extra = self._setup_s()[1]
        for i in range(self._fresh_starts(cpus)):
            durations[i] += extra
        return self.startup_s + sweep_makespan_s(durations, self.slots(cpus))


def default_cpus(sweep: ValidatedSweep) -> float:
    """``--cpus`` left out: this machine's CPUs, or one trial's where the machine has fewer."""
    return max(float(machine_cpu_count()), sweep.spec.resources.cpus_per_trial)


def check_cpus(sweep: ValidatedSweep, cpus: float) -> None:
    """:class:`SweepError` on ``--cpus`` when not even one trial fits (before anything runs)."""
    need = sweep.spec.resources.cpus_per_trial
    if cpus < need - 1e-9:
        raise SweepError("--cpus", f"{cpus:g} CPUs hold no trial of this sweep: one trial needs {need:g} CPUs")


def _hours(seconds: float) -> str:
    return format_duration(seconds)


def _cpu_hours(x: float) -> str:
    """Three significant digits below 100, whole hours with thousands separators above."""
    return f"{x:,.0f}" if x >= 100 else f"{x:.3g}"


def report_lines(estimate: SweepEstimate, cpus: float) -> list[str]:
    """The printed result: one row per variant, then the sweep's totals."""
    spec = estimate.sweep.spec
    rows = [
        f"{'variant':40s} {'trials':>6s} {'env steps/s':>11s} {'s/iter':>7s} {'one trial':>10s} "
        f"{'CPU-h/trial':>11s} {'CPU-h':>10s}"
    ]
    for cal in estimate.calibrations:
        v = cal.variant
        walls = estimate.variant_walls_s(cal)
        cpu_h = sum(walls) * cal.cpus_per_trial / 3600.0
        rows.append(
            f"{v.name[:40]:40s} {len(v.budgets):6d} {cal.env_steps_per_s:11,.0f} {cal.steady_step_s:7.2f} "
            f"{_hours(walls[0]):>10s} {_cpu_hours(walls[0] * cal.cpus_per_trial / 3600):>11s} "
            f"{_cpu_hours(cpu_h):>10s}"
        )
    total_s = estimate.wall_s(cpus)
    r = spec.resources
    rows.append(
        f"total: {len(estimate.sweep.trials)} trials, {_cpu_hours(estimate.cpu_hours(cpus))} CPU-hours "
        f"({estimate.cpus_per_trial:g} CPUs per trial: {r.rollout_actors} rollout actors x {r.cpus_per_actor:g} "
        f"+ learner {r.learner_cpus:g} + driver {r.driver_cpus:g})"
    )
    startup = f" (incl. {_hours(estimate.startup_s)} of the sweep's start and end)" if estimate.startup_s else ""
    rows.append(f"on {cpus:g} CPUs: {estimate.slots(cpus)} trials at a time, {_hours(total_s)} wall{startup}")
    rows.append(f"calibrated with {_at_once(estimate)}, as the sweep runs them on this machine")
    if any(c.oversubscribed for c in estimate.calibrations):
        rows.append(
            f"note: one trial reserves {estimate.cpus_per_trial:g} CPUs but this machine has "
            f"{estimate.calibrations[0].machine_cpus:g}: calibrated oversubscribed, so these wall times are upper "
            f"bounds for a machine with the trial's CPUs"
        )
    return rows


# ------------------------------------------------------------------------------------------ machine and Ray


def machine_cpu_count() -> int:
    """CPUs this process may use (affinity, as Ray counts them without a cgroup limit)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def machine_description() -> str:
    """``"<CPU model>, N CPUs, <OS> <machine>"`` of this machine."""
    model = host.processor() or host.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {machine_cpu_count()} CPUs, {host.system()} {host.machine()}"


def _load_average() -> float:
    try:
        return float(os.getloadavg()[0])
    except OSError:  # pragma: no cover
        return float("nan")


def start_ray(cpus_per_trial: float) -> tuple[bool, float]:
    """Start a local Ray with enough CPUs for one trial (this machine's, or the trial's if it needs more: then the
    calibration runs oversubscribed), or connect to ``RAY_ADDRESS``; a Ray already running is used. Returns
    (whether it was started here, the CPUs of this machine)."""
    import ray

    cpus = float(machine_cpu_count())
    if ray.is_initialized():
        return False, cpus
    address = os.environ.get("RAY_ADDRESS")
    ray.init(
        address=address or "local",
        num_cpus=None if address else max(int(cpus), math.ceil(cpus_per_trial)),
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=True,
        logging_level="WARNING",
    )
    return True, cpus


def warm_up(variant: Variant, sweep: ValidatedSweep, sessions: Callable[[Path, str], Any] = MlflowSessions) -> None:
    """Open the variant's trial once and close it, before the calibrations: the first processes a fresh Ray
    starts import everything from a cold disk cache, several times a later trial's start-up, a cost a sweep pays
    once, not per trial (:func:`estimate_sweep` counts what it takes beyond a fresh start into the sweep's
    ``startup_s``)."""
    from mp3rl.platform.trial_loop import TrialSettings

    tmp = Path(tempfile.mkdtemp(prefix="mp3rl-estimate-"))
    try:
        session = sessions(tmp, f"estimate-{sweep.spec.name}"[:100]).open(
            _calibration_trial(variant)[0], TrialSettings.of(sweep.spec), None
        )
        session.close()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def estimate_sweep(
    sweep: ValidatedSweep, iterations: int = DEFAULT_ITERATIONS, say: Callable[[str], None] = print
) -> SweepEstimate:
    """Calibrate every variant of ``sweep``, one after the other, each with as many calibration trials at once as
    the sweep runs at a time on this machine (:func:`concurrent_calibrations`: trials that share the cores can run
    slower than one alone); Ray is started here if not running, and stopped again. With
    ``resources.reuse_processes`` each calibration after the first resets the previous one's processes."""
    import ray

    load_before = _load_average()
    t0 = time.perf_counter()
    started, cpus = start_ray(sweep.spec.resources.cpus_per_trial)
    ray_start_s = time.perf_counter() - t0
    copies = concurrent_calibrations(sweep, cpus)
    processes: list[TrialProcesses | None] = [None] * copies
    calibrations: list[Calibration] = []
    try:
        variants = variants_of(sweep)
        say(f"[estimate {sweep.spec.name}] starting the first variant's processes once (warm-up: the cold start)")
        t0 = time.perf_counter()
        warm_up(variants[0], sweep)
        warm_up_s = time.perf_counter() - t0
        for i, variant in enumerate(variants):
            say(
                f"[estimate {sweep.spec.name}] variant {i + 1}/{len(variants)}: {variant.name} on "
                f"{variant.trial.task}, {copies} calibration trial{'s' if copies > 1 else ''} at once"
            )
            calibration, processes = calibrate_together(variant, sweep, processes, iterations, say, cpus)
            calibrations.append(calibration)
    finally:
        for handed_on in processes:
            if handed_on is not None:
                handed_on.kill()
        t0 = time.perf_counter()
        if started:
            ray.shutdown()
        ray_stop_s = time.perf_counter() - t0
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    # the warm-up opened and closed one trial from cold: what it took beyond the first calibration's fresh start
    # is the cold start, paid once by a sweep in a fresh Ray
    cold_s = (
        max(0.0, warm_up_s - calibrations[0].setup_s) if calibrations and not calibrations[0].reused_processes else 0.0
    )
    startup_s = ray_start_s + cold_s + ray_stop_s if started else 0.0
    load = (load_before, _load_average())
    return SweepEstimate(sweep, tuple(calibrations), when, machine_description(), load, startup_s)


def save_estimate(estimate: SweepEstimate, path: Path) -> None:
    """The measurements as JSON (``--save``): ``--load`` projects them again (another ``--cpus``, the page, the
    file's figures) without measuring."""
    data = {
        "sweep": estimate.sweep.spec.name,
        "measured_at": estimate.measured_at,
        "machine": estimate.machine,
        "load_average": list(estimate.load_average),
        "startup_s": estimate.startup_s,
        "calibrations": [
            {"variant": c.variant.name, **{k: v for k, v in asdict(c).items() if k != "variant"}}
            for c in estimate.calibrations
        ],
    }
    path.write_text(json.dumps(data, indent=1) + "\n")


def load_estimate(sweep: ValidatedSweep, path: Path) -> SweepEstimate:
    """The :class:`SweepEstimate` of measurements saved by :func:`save_estimate` for this sweep (its variants
    matched by name; :class:`SweepError` on ``--load`` if one has no measurement or the file is another sweep's)."""
    try:
        data: dict[str, Any] = json.loads(path.read_text())
        saved = {c["variant"]: c for c in data["calibrations"]}
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise SweepError("--load", f"{path} is not a saved estimate: {err}") from None
    calibrations = []
    for variant in variants_of(sweep):
        if variant.name not in saved:
            raise SweepError("--load", f"{path} has no measurement of variant {variant.name!r}")
        fields = {k: v for k, v in saved[variant.name].items() if k != "variant"}
        fields["step_s"] = tuple(fields["step_s"])
        calibrations.append(Calibration(variant=variant, **fields))
    load = tuple(data.get("load_average", (float("nan"), float("nan"))))
    return SweepEstimate(
        sweep,
        tuple(calibrations),
        data.get("measured_at", ""),
        data.get("machine", ""),
        load,
        float(data.get("startup_s", 0.0)),
    )


# ---------------------------------------------------------------------------------------- files and the page


def _one_decimal(x: float) -> float:
    return float(f"{x:.3g}") if x < 10 else round(x, 1)


def cost_lines(estimate: SweepEstimate, cpus: float) -> list[str]:
    """The sweep file's two header cost lines."""
    per = ", ".join(f"{c.variant.name} {_hours(estimate.variant_walls_s(c)[0])}" for c in estimate.calibrations)
    total = (
        f"{COST_LINE} {_one_decimal(estimate.cpu_hours(cpus)):,} CPU-hours at {estimate.cpus_per_trial:g} CPUs per trial; "
        f"{_hours(estimate.wall_s(cpus))} wall on {cpus:g} CPUs"
    )
    if estimate.loaded or any(c.oversubscribed for c in estimate.calibrations):
        total += " (an upper bound, see docs/estimates.md)"
    return [total, f"{PER_TRIAL_LINE} {per}"]


_CPU_HOURS = re.compile(r"(cpu_hours:\s*)([0-9][0-9_.eE+]*)")
#: a one-line ``estimate: {total_env_steps: N}`` without ``cpu_hours`` (a file not measured yet)
_ESTIMATE_FLOW = re.compile(r"^(estimate:\s*\{total_env_steps:\s*[0-9_]+)\s*\}\s*$", re.MULTILINE)


#: the guessed figure a header's ``# Total:`` line carried before it was measured (taken out by --update)
_GUESS = re.compile(
    r"; estimated (?:[0-9][0-9,.]* CPU-hours(?: at ~[0-9,]+ env steps/s per CPU incl\. updates)?|"
    r"~[0-9]+ min wall on [0-9]+ cores)(?=[.,]|$)"
)
#: a header line that starts a new entry (``# Layout: ...``), not the continuation of the one before
_HEADER_KEY = re.compile(r"^# [A-Z][A-Za-z0-9 ()/-]{0,40}:")


def update_sweep_file(path: Path, estimate: SweepEstimate, cpus: float) -> None:
    """Write the measured CPU-hours into ``estimate.cpu_hours`` (added to a one-line ``estimate: {total_env_steps:
    N}`` that has none) and the two cost lines into the header (replacing
    earlier ones; else after the header's ``# Total:`` entry and its continuation lines, else at the end of the
    header); the guessed figure of the ``# Total:`` line (``estimated N CPU-hours at ~R env steps/s ...``) is
    taken out. Nothing else changes."""
    text = path.read_text()
    found = _CPU_HOURS.findall(text)
    figure = f"{_one_decimal(estimate.cpu_hours(cpus))}"
    if not found and len(_ESTIMATE_FLOW.findall(text)) == 1:  # a file never measured: the figure joins its estimate
        text = _ESTIMATE_FLOW.sub(lambda m: f"{m.group(1)}, cpu_hours: {figure}}}", text)
        found = [figure]
    if len(found) != 1:
        raise SweepError("estimate.cpu_hours", f"{path} must state it exactly once to be updated (found {len(found)})")
    text = _CPU_HOURS.sub(lambda m: m.group(1) + figure, text)
    lines = [ln for ln in text.splitlines() if not ln.startswith((COST_LINE, PER_TRIAL_LINE, *_OLD_COST_LINES))]
    header_end = next((i for i, ln in enumerate(lines) if not ln.startswith("#")), len(lines))
    totals = [i for i in range(header_end) if lines[i].startswith("# Total:")]
    if totals:
        lines[totals[-1]] = _GUESS.sub("", lines[totals[-1]])
    at = totals[-1] + 1 if totals else header_end
    while totals and at < header_end and not _HEADER_KEY.match(lines[at]):  # the Total entry's continuation
        at += 1
    lines[at:at] = cost_lines(estimate, cpus)
    path.write_text("\n".join(lines) + "\n")


#: the generated page (``--page``): each sweep's section names the machine and the date of its figures
DEFAULT_PAGE = Path(__file__).resolve().parent.parent / "docs" / "estimates.md"


def measured_when(name: str, page: Path = DEFAULT_PAGE) -> str | None:
    """``"2026-12-25 10:00 UTC on <machine> (...)"``: when and where sweep ``name``'s section of the page was
    measured, ``None`` if the page has no section of it (e.g. an installed package without the docs)."""
    try:
        text = page.read_text()
    except OSError:
        return None
    start = f"<!-- estimate: {name} -->"
    if start not in text:
        return None
    section = text.split(start, 1)[1].split(f"<!-- /estimate: {name} -->", 1)[0]
    line = next((ln for ln in section.splitlines() if ln.startswith("Measured ")), None)
    return None if line is None else line[len("Measured ") :].split(";", 1)[0].rstrip(".")


def stated_source(path: str | Path, cpu_hours: float | None, name: str, page: Path = DEFAULT_PAGE) -> str:
    """Where a sweep file's ``estimate.cpu_hours`` comes from, for ``mp3rl validate``: measured by ``mp3rl
    estimate`` (the header's cost line written with it states the same figure; when and where from the page's
    section of sweep ``name``) or stated by the file."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError:
        lines = []
    cost = next((ln for ln in lines if ln.startswith(COST_LINE)), None)
    if cost is None:
        return "stated by the file, not measured (`mp3rl estimate FILE` measures it)"
    figure = re.match(r"\s*([0-9][0-9,.]*) CPU-hours", cost[len(COST_LINE) :])
    if figure is None or cpu_hours is None or float(figure.group(1).replace(",", "")) != float(cpu_hours):
        return "stated by the file; its header's measured cost line states another figure (rerun `mp3rl estimate`)"
    when = measured_when(name, page)
    where = f"{when} (docs/estimates.md)" if when else "machine and date in docs/estimates.md"
    return f"measured by `mp3rl estimate` {where}; `mp3rl estimate FILE` measures it on this machine"


def _at_once(estimate: SweepEstimate) -> str:
    """``"2 calibration trials at a time"``: how many of each variant ran at once (the most of any variant)."""
    n = max((c.concurrent for c in estimate.calibrations), default=1)
    return f"{n} calibration trial{'s' if n > 1 else ''} at a time"


def page_section(estimate: SweepEstimate, cpus: float, command: str) -> str:
    """This sweep's section of the estimates page (Markdown), between markers that :func:`update_page` finds."""
    spec = estimate.sweep.spec
    name = spec.name
    lines = [
        f"<!-- estimate: {name} -->",
        f"## {name}",
        "",
        f"Measured {estimate.measured_at} on {estimate.machine} (1-min load average {estimate.load_average[0]:.1f} "
        f"before, {estimate.load_average[1]:.1f} after); {estimate.iterations} calibration iterations per variant, "
        f"{_at_once(estimate)}: `{command}`.",
        "",
        "| variant | task calibrated | trials | env steps / s | s / iteration | one trial | CPU-hours |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for cal in estimate.calibrations:
        v = cal.variant
        walls = estimate.variant_walls_s(cal)
        lines.append(
            f"| {v.name} | `{v.trial.task}` | {len(v.budgets)} | {cal.env_steps_per_s:,.0f} | "
            f"{cal.steady_step_s:.2f} | {_hours(walls[0])} | {_cpu_hours(sum(walls) * cal.cpus_per_trial / 3600)} |"
        )
    lines += [""] + [f"{row}  " for row in report_lines(estimate, cpus)[len(estimate.calibrations) + 1 :]]
    lines += [f"<!-- /estimate: {name} -->", ""]
    return "\n".join(lines)


def update_page(path: Path, section: str, name: str) -> None:
    """Replace sweep ``name``'s section of the page at ``path`` (or append it; the page is made if missing), and
    its intro with the one this version states."""
    intro = (
        f"{PAGE_TITLE}\n\n"
        "Generated by `mp3rl estimate FILE --page docs/estimates.md --update` (`platform/estimate.py` states the\n"
        "model): per variant of a sweep (task family, label, resources) short calibration trials through the\n"
        "platform's trial loop (start-up, sampling, updates, evaluation, a checkpoint, the finish), as many at\n"
        "once as the sweep runs trials at a time on the machine, projected to the sweep's budgets. CPU-hours are\n"
        "reserved CPU-hours (wall time x the CPUs a trial reserves); the wall time on N CPUs runs\n"
        "floor(N / CPUs per trial) trials at a time, plus the sweep's own start and end (Ray, the cold start of\n"
        "its first processes).\n\n"
        "The figures are those of the machine and the moment each section names, with its 1-minute load average:\n"
        "on a machine shared with other work they are upper bounds, and a trial reserving more CPUs than the\n"
        "machine has was calibrated oversubscribed (upper bounds again). Rerun `mp3rl estimate FILE --cpus N` on\n"
        "the machines that will run the sweep before renting them.\n\n"
    )
    text = path.read_text() if path.is_file() else intro
    if "<!-- estimate: " in text:  # the intro as this version of the command states the model
        text = intro + text[text.index("<!-- estimate: ") :]
    start, end = f"<!-- estimate: {name} -->", f"<!-- /estimate: {name} -->"
    if start in text and end in text:
        before, rest = text.split(start, 1)
        after = rest.split(end, 1)[1].lstrip("\n")
        text = before + section + after
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


# ------------------------------------------------------------------------------------------------------- CLI


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="mp3rl estimate",
        description="Measure what a sweep costs: a short calibration trial per variant (task family, label, "
        "resources) through the platform's trial loop, projected to the sweep's budgets.",
    )
    p.add_argument("file", help="sweep YAML file (a path, or the name of a shipped one)")
    p.add_argument(
        "--iterations",
        type=int,
        default=DEFAULT_ITERATIONS,
        help=f"calibration iterations per variant (>= 2; default {DEFAULT_ITERATIONS})",
    )
    p.add_argument(
        "--cpus",
        type=float,
        default=None,
        help="cluster size for the sweep's wall time (default: this machine's CPUs, or one trial's if more)",
    )
    p.add_argument(
        "--page", default=None, help="write this sweep's section into this Markdown page (e.g. docs/estimates.md)"
    )
    p.add_argument(
        "--update",
        action="store_true",
        help="write the measured CPU-hours into the file's estimate.cpu_hours and its header's cost lines",
    )
    p.add_argument("--save", default=None, help="also write the measurements to this JSON file")
    p.add_argument(
        "--load",
        default=None,
        help="measure nothing: project the measurements saved by --save (e.g. for another --cpus)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    """``mp3rl estimate FILE [--iterations N] [--cpus N] [--page FILE] [--update]``; 2 on bad input (before any
    compute), 1 if a calibration trial fails."""
    from mp3rl.platform.cli import sweep_file
    from mp3rl.platform.sweep_spec import load_sweep_file

    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)

    def fail(message: str) -> int:
        print(f"mp3rl estimate: error: {message}", file=sys.stderr)
        return 2

    if args.iterations < 2:
        return fail(f"--iterations: at least 2 (the first iteration warms up), got {args.iterations}")
    path = sweep_file(args.file)
    try:
        sweep = load_sweep_file(path)
        # default: this machine, or one trial's CPUs where the machine has fewer (one trial at a time)
        cpus = float(args.cpus) if args.cpus is not None else default_cpus(sweep)
        check_cpus(sweep, cpus)
        loaded = load_estimate(sweep, Path(args.load)) if args.load else None
    except SweepError as err:
        return fail(f"{args.file}: {err}")
    if (
        args.update
        and sweep.spec.estimate.cpu_hours is None
        and len(_ESTIMATE_FLOW.findall(Path(path).read_text())) != 1
    ):
        return fail(f"--update: {path} has no estimate.cpu_hours to update (nor a one-line estimate to add it to)")
    if loaded is not None:
        estimate = loaded
    else:
        try:
            estimate = estimate_sweep(sweep, args.iterations)
        except Exception as err:
            print(f"mp3rl estimate: a calibration trial failed: {type(err).__name__}: {err}", file=sys.stderr)
            return 1
    if args.save:
        save_estimate(estimate, Path(args.save))
    print(f"[estimate {sweep.spec.name}] measured {estimate.measured_at} on {estimate.machine}")
    for row in report_lines(estimate, cpus):
        print(row)
    # the measuring command (not --load / --save / --page / --update, which only write its figures)
    command = f"mp3rl estimate {args.file} --iterations {estimate.iterations} --cpus {cpus:g}"
    if args.page:
        update_page(Path(args.page), page_section(estimate, cpus, command), sweep.spec.name)
        print(f"[estimate {sweep.spec.name}] wrote its section of {args.page}")
    if args.update:
        update_sweep_file(Path(path), estimate, cpus)
        print(f"[estimate {sweep.spec.name}] updated estimate.cpu_hours and the cost lines of {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
