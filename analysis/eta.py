"""How long a running sweep still takes: elapsed time and an estimated time to completion (ETA) from the measured
rates of its finished and running trials, per label.

The model is plain numbers in, plain numbers out, with no clock of its own (the caller passes the time, so tests
use a fake clock). The progress line of ``mp3rl sweep`` feeds :class:`EtaTracker` from Tune's callbacks; ``mp3rl
report`` on a running sweep reads :class:`TrialProgress` records from the sweep's MLflow runs
(:func:`sweep_eta_from_mlflow`; the trials not started yet come from the plan the sweep driver stored on the
experiment, :data:`PLAN_TAG`). Both share :func:`sweep_makespan_s` with ``mp3rl estimate`` (the same
trials-on-slots projection before a sweep starts).

The model: a label's rate is the env steps its trials (finished and running) trained per second they ran (from
their start: process start-up and checkpoints are in it); a trial's remaining time is its remaining env steps at
its label's rate; the remaining trials run ``slots`` at a time (as many as are running now), in sweep order, each
starting when a slot frees (list scheduling). A label with no measured rate yet takes the rate of all trials
measured so far, and is named in :attr:`Eta.assumed_labels`.
"""

from __future__ import annotations

import heapq
import json
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

#: experiment tag the sweep driver sets: JSON ``{"budget_env_steps": B, "labels": {label: trials}}``, the sweep's
#: trials by label, so that a report on a running sweep also counts the trials that have no MLflow run yet
PLAN_TAG = "mp3rl.plan"
#: MLflow's limit on an experiment tag's value (characters); a longer plan is stored without its labels
MAX_TAG_CHARS = 5000


@dataclass(frozen=True)
class TrialProgress:
    """Where one trial stands.

    Attributes:
        label: the trial's label (the rate is per label).
        budget_env_steps: env steps it trains for.
        env_steps: env steps reached so far.
        started_at: clock time (s) it started; ``None``: not started (pending).
        ended_at: clock time (s) it finished; ``None``: still running or pending.
        failed: it failed (no remaining work is counted for it).
        start_env_steps: env steps it had when ``started_at`` was taken (a trial first seen after a restore
            continues from its checkpoint's env steps: only what it trained since counts in its rate).
    """

    label: str
    budget_env_steps: int
    env_steps: int = 0
    started_at: float | None = None
    ended_at: float | None = None
    failed: bool = False
    start_env_steps: int = 0

    @property
    def trained(self) -> int:
        """Env steps trained since ``started_at``."""
        return max(0, self.env_steps - self.start_env_steps)

    def ran_s(self, now: float) -> float:
        """Seconds it has run (to ``ended_at`` if finished, else to ``now``); 0 if not started."""
        if self.started_at is None:
            return 0.0
        return max(0.0, (self.ended_at if self.ended_at is not None else now) - self.started_at)

    @property
    def done(self) -> bool:
        return self.failed or self.ended_at is not None or self.env_steps >= self.budget_env_steps


@dataclass(frozen=True)
class Eta:
    """Elapsed time and estimated remaining wall time of a sweep (seconds).

    ``remaining_s`` is ``None`` while no trial has a measured rate; ``rates`` is env steps/s per label measured
    so far; ``assumed_labels`` are labels with pending work but no rate of their own yet (the overall rate used).
    """

    elapsed_s: float
    remaining_s: float | None
    rates: dict[str, float] = field(default_factory=dict)
    assumed_labels: tuple[str, ...] = ()

    def text(self) -> str:
        """``"elapsed 12m 05s, ETA 1h 02m"`` (+ ``" (rate of other labels for: SAC)"``), for a progress line."""
        if self.remaining_s is None:
            return f"elapsed {format_duration(self.elapsed_s)}, ETA unknown (no trial has a measured rate yet)"
        line = f"elapsed {format_duration(self.elapsed_s)}, ETA {format_duration(self.remaining_s)}"
        named = [label for label in self.assumed_labels if label != "?"]  # "?": a trial of no known label
        if named:
            line += f" (rate of other labels for: {', '.join(named)})"
        return line


def format_duration(seconds: float) -> str:
    """``45s``, ``12m 05s``, ``3h 02m``, ``2d 04h`` (rounded down to the unit shown)."""
    s = max(0, int(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m {s % 60:02d}s"
    if s < 86400:
        return f"{s // 3600}h {s % 3600 // 60:02d}m"
    return f"{s // 86400}d {s % 86400 // 3600:02d}h"


def sweep_makespan_s(durations_s: Iterable[float], slots: int, busy_s: Sequence[float] = ()) -> float:
    """Wall time (s) of trials of the given durations run ``slots`` at a time in the given order, each starting as
    soon as a slot is free (list scheduling, as Tune starts pending trials). ``busy_s``: the remaining seconds of
    trials already occupying slots (at most ``slots`` of them)."""
    if slots < 1:
        raise ValueError(f"slots must be >= 1, got {slots}")
    if len(busy_s) > slots:
        raise ValueError(f"{len(busy_s)} busy slots but only {slots} slots")
    free_at = sorted(float(b) for b in busy_s) + [0.0] * (slots - len(busy_s))
    heapq.heapify(free_at)
    for duration in durations_s:
        heapq.heappush(free_at, heapq.heappop(free_at) + float(duration))
    return max(free_at)


def _ran(trials: Sequence[TrialProgress], now: float) -> list[TrialProgress]:
    """The trials that ran for some time and did not fail (a running one that has reported nothing yet too: its
    start-up is part of what its label's trials cost; a failed one says little of the others' rate)."""
    return [t for t in trials if t.ran_s(now) > 0 and not t.failed]


def label_rates(trials: Sequence[TrialProgress], now: float) -> dict[str, float]:
    """Env steps per second per label: total env steps its trials trained / total seconds they ran (labels whose
    trials trained nothing yet have no rate)."""
    steps: dict[str, float] = {}
    seconds: dict[str, float] = {}
    for t in _ran(trials, now):
        steps[t.label] = steps.get(t.label, 0.0) + t.trained
        seconds[t.label] = seconds.get(t.label, 0.0) + t.ran_s(now)
    return {label: steps[label] / seconds[label] for label in steps if steps[label] > 0}


def estimate_eta(trials: Sequence[TrialProgress], now: float, sweep_started_at: float, slots: int | None = None) -> Eta:
    """The :class:`Eta` of a sweep at clock time ``now`` (same clock as the records).

    ``slots``: trials that run at once; default the number running now (at least 1)."""
    rates = label_rates(trials, now)
    elapsed = max(0.0, now - sweep_started_at)
    if not rates:
        return Eta(elapsed, None)
    ran = _ran(trials, now)
    overall = sum(t.trained for t in ran) / sum(t.ran_s(now) for t in ran)
    running = [t for t in trials if t.started_at is not None and not t.done]
    pending = [t for t in trials if t.started_at is None and not t.done]
    n_slots = max(1, slots if slots is not None else len(running), len(running))
    assumed = sorted({t.label for t in running + pending if t.label not in rates})

    def remaining(t: TrialProgress) -> float:
        rate = rates.get(t.label, overall)
        return max(0, t.budget_env_steps - t.env_steps) / rate

    busy = [remaining(t) for t in running]
    return Eta(elapsed, sweep_makespan_s([remaining(t) for t in pending], n_slots, busy), rates, tuple(assumed))


class EtaTracker:
    """The :class:`TrialProgress` of every trial of a sweep as its events arrive, with an injectable clock.

    ``EtaTracker({trial_id: (label, budget_env_steps)}, clock=time.monotonic)``; call :meth:`started` when a new
    trial starts (its start-up then counts in its label's rate), :meth:`result` on every trial result (a trial
    first seen there, e.g. one restored from a checkpoint, counts from that result on), :meth:`finished` /
    :meth:`failed` at its end, and :meth:`eta` (or :meth:`text`) for the progress line. Trials not in the mapping
    are added on their first event (label ``"?"``, no remaining work known)."""

    def __init__(self, trials: dict[str, tuple[str, int]], clock: Callable[[], float]):
        self.clock = clock
        self.started_at = clock()
        self._label = {tid: label for tid, (label, _) in trials.items()}
        self._budget = {tid: int(budget) for tid, (_, budget) in trials.items()}
        self._steps: dict[str, int] = {}
        self._start: dict[str, tuple[float, int]] = {}  # clock time, env steps then
        self._end: dict[str, float] = {}
        self._failed: set[str] = set()

    def _known(self, trial_id: str) -> None:
        self._label.setdefault(trial_id, "?")
        self._budget.setdefault(trial_id, 0)

    def started(self, trial_id: str, env_steps: int = 0) -> None:
        """The trial started running now at ``env_steps`` (kept if it started before, e.g. a retry)."""
        self._known(trial_id)
        self._start.setdefault(trial_id, (self.clock(), int(env_steps)))

    def result(self, trial_id: str, env_steps: int) -> None:
        """The trial reported ``env_steps`` so far (a trial not started yet counts from here)."""
        self.started(trial_id, env_steps)
        self._steps[trial_id] = int(env_steps)

    def finished(self, trial_id: str) -> None:
        self.started(trial_id, self._steps.get(trial_id, 0))
        self._end.setdefault(trial_id, self.clock())

    def failed(self, trial_id: str) -> None:
        self._known(trial_id)
        self._failed.add(trial_id)

    def progress(self) -> list[TrialProgress]:
        """The records of every trial, in the order the tracker was given them."""
        out = []
        for tid in self._label:
            start = self._start.get(tid)
            out.append(
                TrialProgress(
                    self._label[tid],
                    self._budget[tid],
                    self._steps.get(tid, 0),
                    None if start is None else start[0],
                    self._end.get(tid),
                    tid in self._failed,
                    0 if start is None else start[1],
                )
            )
        return out

    def eta(self, slots: int | None = None) -> Eta:
        return estimate_eta(self.progress(), self.clock(), self.started_at, slots)

    def text(self, slots: int | None = None) -> str:
        return self.eta(slots).text()


# -------------------------------------------------------------------------------------- a sweep in MLflow


def plan_tag(trials: Iterable[tuple[str, int]]) -> str:
    """The value of :data:`PLAN_TAG` for the sweep's trials given as (label, budget env steps): JSON
    ``{"budget_env_steps": B, "trials": n, "labels": {label: trials}}`` (B: the largest budget; ``labels`` left out
    when the value would pass :data:`MAX_TAG_CHARS`)."""
    labels: dict[str, int] = {}
    budget = 0
    for label, b in trials:
        labels[label] = labels.get(label, 0) + 1
        budget = max(budget, int(b))
    plan = {"budget_env_steps": budget, "trials": sum(labels.values()), "labels": labels}
    text = json.dumps(plan, separators=(",", ":"))
    if len(text) > MAX_TAG_CHARS:
        text = json.dumps({k: v for k, v in plan.items() if k != "labels"}, separators=(",", ":"))
    return text


def pending_from_plan(plan_text: str | None, known: Sequence[TrialProgress]) -> list[TrialProgress]:
    """Records of the planned trials that have no MLflow run yet (``known``: those that have one), per label when
    the plan names the labels (else label ``"?"``: the rate of all labels). ``[]`` without a readable plan."""
    try:
        plan = json.loads(plan_text or "")
        budget = int(plan["budget_env_steps"])
    except (ValueError, TypeError, KeyError):
        return []
    out: list[TrialProgress] = []
    labels = plan.get("labels")
    if isinstance(labels, dict):
        for label, n in labels.items():
            have = sum(t.label == label for t in known)
            out += [TrialProgress(str(label), budget) for _ in range(max(0, int(n) - have))]
    else:
        out += [TrialProgress("?", budget) for _ in range(max(0, int(plan.get("trials", 0)) - len(known)))]
    return out


def trials_from_runs(runs: Iterable[dict]) -> list[TrialProgress]:
    """:class:`TrialProgress` records (clock in seconds) of MLflow runs given as dicts with ``label``,
    ``budget_env_steps``, ``reached_env_steps``, ``status`` and ``start_time`` / ``end_time`` in ms since the epoch
    (MLflow's run info). A run that is not FINISHED has no end (a FAILED or KILLED one is done, with no remaining
    work). Pass ``now`` to :func:`estimate_eta` in seconds since the epoch as well."""
    out = []
    for run in runs:
        budget = run.get("budget_env_steps")
        if budget is None or (isinstance(budget, float) and math.isnan(budget)):
            continue  # without a budget there is no remaining work to estimate
        reached = run.get("reached_env_steps")
        reached = 0 if reached is None or (isinstance(reached, float) and math.isnan(reached)) else int(reached)
        start = run.get("start_time")
        end = run.get("end_time") if run.get("status") == "FINISHED" else None
        out.append(
            TrialProgress(
                str(run.get("label")),
                int(budget),
                reached,
                None if start is None else float(start) / 1000.0,
                None if end is None else float(end) / 1000.0,
                run.get("status") in ("FAILED", "KILLED"),
            )
        )
    return out


def sweep_eta_from_mlflow(tracking_uri: str, sweep: str, now: float | None = None) -> Eta | None:
    """The :class:`Eta` of sweep ``sweep`` from its MLflow experiment at ``now`` (seconds since the epoch; default
    the current time), or ``None`` when no run of it is RUNNING (nothing to estimate). The elapsed time counts
    from its first run's start; a driver that died leaves runs RUNNING, so the figure holds while it runs."""
    from mlflow.tracking import MlflowClient

    from mp3rl.analysis import run_schema as schema

    client = MlflowClient(tracking_uri)
    exp = client.get_experiment_by_name(sweep)
    if exp is None:
        return None
    rows, token = [], None
    while True:
        page = client.search_runs([exp.experiment_id], max_results=1000, page_token=token)
        for run in page:
            tags, metrics = run.data.tags, run.data.metrics
            budget = tags.get(schema.BUDGET_TAG)
            rows.append(
                {
                    "label": tags.get(schema.LABEL_TAG) or tags.get(schema.ALGORITHM_TAG),
                    "budget_env_steps": float(budget) if budget is not None else None,
                    "reached_env_steps": metrics.get(schema.ENV_STEPS_METRIC),
                    "status": run.info.status,
                    "start_time": run.info.start_time,
                    "end_time": run.info.end_time,
                }
            )
        token = page.token
        if not token:
            break
    if not any(r["status"] == "RUNNING" for r in rows):
        return None
    known = trials_from_runs(rows)
    trials = known + pending_from_plan(exp.tags.get(PLAN_TAG), known)
    starts = [t.started_at for t in known if t.started_at is not None]
    now = time.time() if now is None else now
    return estimate_eta(trials, now, min(starts) if starts else now)


def running_sweep_lines(tracking_uri: str | None, sweeps: Sequence[str]) -> list[str]:
    """``"<sweep> is running: elapsed ..., ETA ..."`` for each of ``sweeps`` with a RUNNING run (``mp3rl report``;
    the tracking URI as :func:`mp3rl.analysis.loading.resolve_tracking_uri` resolves it)."""
    from mp3rl.analysis.loading import resolve_tracking_uri

    uri = resolve_tracking_uri(tracking_uri)
    lines = []
    for sweep in sweeps:
        e = sweep_eta_from_mlflow(uri, sweep)
        if e is not None:
            lines.append(f"{sweep} is running: {e.text()}")
    return lines
