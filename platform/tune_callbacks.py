"""The sweep driver's Tune callbacks: the progress line with its ETA, and handing freed memory back to the OS."""

from __future__ import annotations

import sys
import time

from ray.tune import Callback

from mp3rl.analysis import run_schema as schema
from mp3rl.analysis.eta import EtaTracker

TRIM_EVERY_TRIALS = 20


class Progress(Callback):
    """Prints trials done / running / failed, env steps, the latest success, the elapsed time and the ETA (from
    the measured rates of the finished and running trials per label), at most every 2 s.

    Args:
        sweep_name: the sweep's name (the line's prefix); total: its number of trials; plan: every trial's (label,
            budget env steps) by trial id, for the ETA (:mod:`mp3rl.analysis.eta`).
    """

    def __init__(self, sweep_name: str, total: int, plan: dict[str, tuple[str, int]] | None = None):
        self.sweep_name, self.total = sweep_name, total
        self.latest: dict[str, dict] = {}
        self.last_print = 0.0
        self.eta = EtaTracker(dict(plan or {}), time.monotonic)

    def _line(self, trials, note: str = "") -> None:
        done = sum(t.status == "TERMINATED" for t in trials)
        running = sum(t.status == "RUNNING" for t in trials)
        failed = sum(t.status == "ERROR" for t in trials)
        steps = sum(int(r.get(schema.ENV_STEPS_METRIC, 0)) for r in self.latest.values())
        succ = [r[schema.EVAL_SUCCESS_RATE] for r in self.latest.values() if schema.EVAL_SUCCESS_RATE in r]
        success = f" | latest eval success {succ[-1]:.2f}" if succ else ""
        print(
            f"[{self.sweep_name}] trials done {done}/{self.total}, running {running}, failed {failed} | "
            f"env steps {steps:,}{success} | {self.eta.text()}{note}",
            file=sys.stdout,
            flush=True,
        )  # looked up per call: the callback is pickled
        self.last_print = time.time()

    def on_trial_start(self, iteration, trials, trial, **info):
        if trial.checkpoint is None:  # a restored trial counts from its first result (its env steps then)
            self.eta.started(trial.config["trial"]["trial_id"])

    def on_trial_result(self, iteration, trials, trial, result, **info):
        name = trial.config["trial"]
        self.latest[trial.trial_id] = result
        self.eta.result(name["trial_id"], int(result.get(schema.ENV_STEPS_METRIC, 0)))
        if time.time() - self.last_print > 2.0:
            self._line(
                trials,
                f" | {name['label']}/{name['task']}/seed{name['seed']} at {int(result.get(schema.ENV_STEPS_METRIC, 0)):,}",
            )

    def on_trial_complete(self, iteration, trials, trial, **info):
        self.eta.finished(trial.config["trial"]["trial_id"])
        self._line(trials)

    def on_trial_error(self, iteration, trials, trial, **info):
        self.eta.failed(trial.config["trial"]["trial_id"])
        self._line(trials, f" | trial {trial.config['trial']['trial_id']} failed")


class MemoryTrim(Callback):
    """Hands the driver's freed heap back to the OS every ``TRIM_EVERY_TRIALS`` finished trials (glibc
    ``malloc_trim(0)``; nothing elsewhere). Tune's per-trial bookkeeping frees most of what it allocates, but
    glibc keeps the freed memory, and the driver's RSS would grow with every trial of a long sweep (``mp3rl
    bench sweep-overhead`` measures it; figures in docs/benchmarks.md, "Sweep overhead")."""

    def __init__(self):
        self.finished = 0

    def on_trial_complete(self, iteration, trials, trial, **info):
        self.finished += 1
        if self.finished % TRIM_EVERY_TRIALS == 0:
            release_freed_memory()


def release_freed_memory() -> bool:
    """``malloc_trim(0)``: return the freed memory glibc still holds to the OS; False where there is no glibc."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.malloc_trim(0)  # returns 1 if it released memory, 0 if there was none to release
    except (OSError, AttributeError):
        return False
    return True
