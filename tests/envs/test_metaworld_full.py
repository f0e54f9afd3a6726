"""Exhaustive Meta-World checks on all 50 tasks (``full``: ``make test-full``; about 7 min of CPU time on one core).

The same checks as ``python tests/envs/metaworld_checks.py --all`` (which prints a per-task table).
"""

from __future__ import annotations

import metaworld_checks as checks  # tests/envs/metaworld_checks.py (pytest puts tests/envs on sys.path)
import numpy as np
import pytest

from mp3rl.envs.metaworld_tasks import METAWORLD_TASK_NAMES, env_id_of

pytestmark = pytest.mark.full


@pytest.mark.parametrize("name", METAWORLD_TASK_NAMES)
def test_expert_episode_success_equals_raw_metaworld(name):
    rows = [r for seed in (0, 1) for r in checks.compare_expert(name, seed, episodes=3)]
    assert [r.adapter_success for r in rows] == [r.raw_success for r in rows]
    assert all(r.identical for r in rows)


@pytest.mark.parametrize("name", METAWORLD_TASK_NAMES)
def test_task_set_equals_metaworld_mt1(name):
    assert checks.task_set_matches_mt1(name, 0) and checks.task_set_matches_mt1(name, 1)


def test_all_tasks_deterministic_in_process_and_across_processes():
    runs = [
        {"env_id": env_id_of(n), "seed": 3, "episodes": 1, "kwargs": mode}
        for n in METAWORLD_TASK_NAMES
        for mode in ({}, {"task_instances": None})
    ]
    np.random.seed(0)
    first = [checks.trace_digest(*checks.episode_trace(r["env_id"], r["seed"], 1, **r["kwargs"])) for r in runs]
    np.random.seed(1)
    second = [checks.trace_digest(*checks.episode_trace(r["env_id"], r["seed"], 1, **r["kwargs"])) for r in runs]
    assert first == second
    assert checks.trace_digests_in_subprocess(runs) == first
