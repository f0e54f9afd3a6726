"""``mp3rl estimate`` against the clock (``full``: timing on a real machine): a 2-iteration calibration projects
a 3-iteration trial within 25% of that trial's measured wall time (summed over two rounds of calibration and
trial), the trial run right after on the same machine
through the same :class:`~mp3rl.platform.trial.TrialSession`, driven as Tune drives it (a checkpoint every
``checkpoint.every`` iterations and at the end). SAC's preset waits ``learning_starts`` = 1000 env steps before its
first update, so its 3-iteration trial (600 env steps) never updates: the calibration (updates from the first
iteration) must take them out again."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import pytest

from mp3rl.platform import estimate as est
from mp3rl.platform.sweep_spec import validate_sweep

pytestmark = pytest.mark.full

SAMPLES = {"ppo": 2048, "sac": 200}  # env steps per iteration of the presets on PointReach


def small_sweep(algorithm: str):
    return validate_sweep(
        {
            "name": f"estimate-check-{algorithm}",
            "tasks": ["mp3rl/PointReach-v0"],
            "algorithms": [{"algorithm": algorithm}],
            "seeds": [0],
            "budget": {"env_steps": 3 * SAMPLES[algorithm]},
            "evaluation": {"every": 1, "episodes": 4, "video": False},
            "resources": {"rollout_actors": 1, "envs_per_actor": 8, "cpus_per_actor": 1, "learner_cpus": 1},
            "checkpoint": {"every": 2, "keep": 2},
        }
    )


def measured_trial_s(sweep) -> tuple[float, int]:
    """Wall time (s) of the sweep's one trial, start-up to close, and its iterations."""
    from mp3rl.platform.tracking import ensure_experiment
    from mp3rl.platform.trial import TrialSession
    from mp3rl.platform.trial_loop import TrialSettings

    spec, trial = sweep.spec, sweep.trials[0]
    folder = Path(tempfile.mkdtemp(prefix="mp3rl-estimate-check-"))
    uri = f"sqlite:///{folder / 'mlflow.db'}"
    ensure_experiment(uri, spec.name)
    t0 = time.perf_counter()
    session = TrialSession(spec.name, trial, TrialSettings.of(spec), uri)
    iterations = 0
    try:
        while not session.done:
            session.step()
            iterations += 1
            if iterations % spec.checkpoint.every == 0 or session.done:
                session.save(folder / f"checkpoint_{iterations}")
    finally:
        session.close()
    return time.perf_counter() - t0, iterations


ROUNDS = 2  # on a machine shared with other work the load drifts: the second round measures first, then calibrates


def calibrated_projection(sweep, algorithm: str) -> tuple[float, object]:
    estimate = est.estimate_sweep(sweep, iterations=2, say=lambda _: None)
    (cal,) = estimate.calibrations
    assert cal.iterations(sweep.spec.budget.env_steps) == 3
    if algorithm == "sac":
        assert cal.learning_starts == 1000 and cal.update_s > 0  # calibrated with its updates
    return estimate.trial_walls_s()[sweep.trials[0].trial_id], cal


@pytest.mark.parametrize("algorithm", ["ppo", "sac"])
def test_projection_of_a_3_iteration_trial_is_within_25_percent(ray_address, algorithm):
    sweep = small_sweep(algorithm)
    projected, measured = [], []
    for i in range(ROUNDS):
        if i % 2:
            wall, iterations = measured_trial_s(sweep)
            projection, cal = calibrated_projection(sweep, algorithm)
        else:
            projection, cal = calibrated_projection(sweep, algorithm)
            wall, iterations = measured_trial_s(sweep)
        assert iterations == 3
        projected.append(projection)
        measured.append(wall)
        print(f"{algorithm}: projected {projection:.1f} s, measured {wall:.1f} s; calibration: {cal}")
    error = (sum(projected) - sum(measured)) / sum(measured)
    print(
        f"{algorithm}: {ROUNDS} rounds, projected {sum(projected):.1f} s, measured {sum(measured):.1f} s ({error:+.0%})"
    )
    assert abs(error) < 0.25, f"projected {projected} s vs measured {measured} s"
