"""Exact continuation of a rollout worker from its state (what a replaced rollout actor and a resumed trial do).

Differential: a worker that samples on without interruption against a freshly built worker that loads the first
one's state (through pickle, as through Ray and a checkpoint) after the same first batches; every array of every
later batch and every episode statistic must be equal, not close. Episodes cross the batch boundaries (a batch of
a few decisions ends mid-episode). A fresh worker that does not load the state must differ: the check can fail.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from mp3rl.algorithms.sampling import RolloutWorker
from mp3rl.envs.snapshot import SnapshotError
from mp3rl.platform import algorithm_catalog

NUM_ENVS = 2

# (algorithm, task, decisions per batch): every method, step-based / replanning / black-box, each task family
CASES = [
    ("ppo", "mp3rl/Reacher5dSparse-v0", 30),
    ("trpl", "mp3rl/Reacher5d-v0", 30),
    ("sac", "mp3rl/PointReach-v0", 20),
    ("ndp", "mp3rl/Reacher5d-v0", 3),
    ("es", "mp3rl/Reacher5d-v0", 1),
    ("cmore", "mp3rl/Reacher5d-v0", 1),
    ("mp3-bb", "mp3rl/Reacher5dSparse-v0", 1),
    ("mp3", "mp3rl/BoxPushingDense-v0", 3),
    ("mp3-ppo", "mp3rl/BoxPushingDense-v0", 3),
    ("mp3-bb-ppo", "mp3rl/BoxPushingTemporalSparse-v0", 1),
    ("mp3", "mp3rl/BoxPushingGoalSwitch-v0", 3),
    ("mp3", "mp3rl/PointReachGoalSwitch-v0", 3),
    ("mp3-bb", "mp3rl/HopperJump-v0", 1),
    ("ppo", "mp3rl/HopperJumpStepReward-v0", 30),
    ("mp3-bb", "mp3rl/BeerPong-v0", 1),
    ("mp3-bb", "mp3rl/TableTennisWind-v0", 1),
    ("mp3", "mp3rl/TableTennisGoalSwitch-v0", 2),
    ("mp3-bb", "mp3rl/MetaWorld-drawer-close-v3", 1),
    ("mp3", "mp3rl/MetaWorld-reach-v3", 2),
    ("ppo", "mp3rl/MetaWorld-reach-v3", 40),
    ("sac", "mp3rl/MetaWorld-button-press-v3", 40),
]


def _arrays(batch) -> list[np.ndarray]:
    out = [batch.obs, batch.actions, batch.rewards, batch.next_obs, batch.terminated, batch.truncated, batch.lengths]
    out += [batch.policy_info[k] for k in sorted(batch.policy_info)]
    return out + [batch.infos["success"]]


def _same(a, b) -> bool:
    (batch_a, stats_a), (batch_b, stats_b) = a, b
    arrays = all(np.array_equal(x, y, equal_nan=True) for x, y in zip(_arrays(batch_a), _arrays(batch_b)))
    return arrays and stats_a == stats_b


@pytest.mark.parametrize(("algorithm", "task", "decisions"), CASES, ids=[f"{a}-{t[6:]}" for a, t, _ in CASES])
def test_a_worker_built_afresh_continues_exactly_from_the_state(algorithm, task, decisions):
    resolved = algorithm_catalog.resolve(algorithm, task, {})
    algo = resolved.build(0)
    weights = algo.policy_weights()

    def worker() -> RolloutWorker:
        return RolloutWorker(task, resolved.env_kwargs, algo.sample_kind, NUM_ENVS, 1, 11, algo.make_policy(), None)

    def sample(w: RolloutWorker, version: int):
        return w.sample(weights, version, decisions, 2 * NUM_ENVS)

    calm = worker()
    first = [sample(calm, v) for v in range(2)]
    calm.evaluate(weights, 1, [0, 1])  # its eval envs and policy are used once more below
    reference = [sample(calm, v) for v in (2, 3)]
    evaluation = calm.evaluate(weights, 3, [0, 1])

    interrupted = worker()
    assert all(_same(a, sample(interrupted, v)) for v, a in enumerate(first))
    state = pickle.loads(pickle.dumps(interrupted.state()))

    replacement = worker()
    replacement.load_state(state)
    assert [_same(a, sample(replacement, v)) for v, a in zip((2, 3), reference)] == [True, True]
    assert replacement.evaluate(weights, 3, [0, 1]) == evaluation  # a function of the weights, not of the process

    control = worker()  # the check can fail: without the state the same calls give other batches
    control_batches = [sample(control, v) for v in (2, 3)]
    assert not all(_same(a, b) for a, b in zip(reference, control_batches))


def test_a_state_of_another_env_count_is_refused():
    resolved = algorithm_catalog.resolve("ppo", "mp3rl/PointReach-v0", {})
    algo = resolved.build(0)
    make = lambda n: RolloutWorker(  # noqa: E731
        "mp3rl/PointReach-v0", resolved.env_kwargs, algo.sample_kind, n, 0, 1, algo.make_policy(), None
    )
    with pytest.raises(SnapshotError, match="3 envs, this worker has 2"):
        make(2).load_state(make(3).state())
