"""mp3rl.platform.bench: the benchmarks of ``mp3rl bench NAME`` (platform/cli.py's ``BENCHMARKS`` map), one module
per subject.

    primitives      ProDMP trajectory generation beside MP_PyTorch; the segment wrapper's overhead per env step
    projections     the KL trust-region projection beside its linear-algebra floor and a per-state scipy solve
    envs            env steps/s of every paper task, step-based and MP variants (one env, and M in lockstep), each
                    MP figure also over the physics floor of the same trajectories
    metaworld       raw Meta-World vs the mp3rl adapter vs its MP variants
    rollout         rollout actors' throughput, step-based sampling vs the bare env loop, the demo sweep's memory
    analysis        the rliable report's steps at the paper's Meta-World scale
    sweep_overhead  the platform's cost per trial, the driver's memory over a long sweep, the report on 8,000 runs
    iteration       the demo's time per iteration, evaluation in sequence vs overlapped with the next update
    learner         each method's update per iteration at its preset beside a plain torch loop, the FLOP floor, SB3
    end_to_end      ``mp3rl train`` against SB3's ``learn()`` as whole programs (PPO, SAC), and Ray's part of it

Tools (not run by ``all``): ``paired`` (``mp3rl bench paired``: one benchmark, base revision vs this tree) and
``peer`` (``mp3rl bench peer``: mp3rl's PPO / SAC against Stable-Baselines3's). ``page`` runs them for the CLI and,
with ``--write PAGE``, records each benchmark's output as its section of docs/benchmarks.md. Helpers: :func:`figure`,
``projection_reference`` (the scipy solve: the projections benchmark's baseline and the tests' reference).
Benchmarks may import anything (Ray, MLflow, every mp3rl package); nothing outside platform/bench/ imports them.
"""

from __future__ import annotations

import contextlib
import re

_NAME = re.compile(r"^[A-Za-z0-9_.:+/=-]+$")


def figure(name: str, value: float, unit: str) -> None:
    """Print one headline figure as a line ``FIGURE <name> <value> <unit>`` (what ``mp3rl bench paired`` reads;
    every benchmark prints one such line per headline figure besides its table). ``name`` and ``unit``: no spaces."""
    for what, text in (("name", name), ("unit", unit)):
        if not _NAME.match(text):
            raise ValueError(f"figure {what} {text!r}: letters, digits and _.:+/=- only (no spaces)")
    print(f"FIGURE {name} {float(value):.6g} {unit}", flush=True)


def one_blas_thread() -> contextlib.AbstractContextManager:
    """A context limiting numpy's BLAS to one thread (threadpoolctl, which ships with scipy's stack; without it a
    null context: numpy keeps its default thread count)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - optional
        return contextlib.nullcontext()
    return threadpool_limits(limits=1)
