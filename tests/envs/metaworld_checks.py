"""Checks of the Meta-World adapter against raw Meta-World 3.1.1 (the full versions of tests/envs/test_metaworld*.py,
which import this module; it lives with the tests, not in the package: a source checkout's tool).

Run all three on every task (about 7 minutes of CPU time on one core), from the repository root::

    .venv/bin/python tests/envs/metaworld_checks.py --all
    .venv/bin/python tests/envs/metaworld_checks.py --experts --tasks reach-v3 pick-place-v3 --seeds 0 1 --episodes 3

* ``--experts``: Meta-World's scripted expert of each task (``metaworld.policies.ENV_POLICY_MAP``) drives, with the
  same seed, ``gymnasium.make("Meta-World/MT1", env_name=..., seed=s)`` and ``mp3rl/MetaWorld-<name>`` for a few
  episodes; the episode success (success at any step) must agree, and the printed table also says whether the two
  trajectories were bit-identical (observations and rewards on every step).
* ``--task-sets``: :func:`mp3rl.envs.metaworld_tasks.mt1_task_instances` equals ``metaworld.MT1(name, seed)``'s task
  set, and numpy's global RNG state is the same before and after it.
* ``--determinism``: the same seed gives bit-identical observations and rewards over full episodes, twice in this
  process (with numpy's global RNG reseeded differently in between) and in a fresh process.

Exit status 0 if everything agrees, 1 otherwise.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import pickle
import subprocess
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mp3rl.envs.metaworld_tasks import EPISODE_STEPS, METAWORLD_TASK_NAMES, env_id_of, mt1_task_instances


@dataclass
class ExpertComparison:
    """One episode of a task's expert through raw Meta-World and through the adapter, same seed."""

    task_name: str
    seed: int
    episode: int
    raw_success: bool
    adapter_success: bool
    identical: bool  # observations and rewards bit-identical on all 500 steps

    @property
    def agrees(self) -> bool:
        return self.raw_success == self.adapter_success


def compare_expert(task_name: str, seed: int, episodes: int) -> list[ExpertComparison]:
    """Run the expert of ``task_name`` for ``episodes`` consecutive 500-step episodes on both envs after one seeding."""
    import gymnasium as gym
    import metaworld  # noqa: F401  (registers Meta-World/MT1)
    from metaworld.policies import ENV_POLICY_MAP

    import mp3rl.envs

    out = []
    with warnings.catch_warnings():
        # The experts warn whenever their P-gains exceed the action bounds (Meta-World clips), on most steps;
        # gymnasium's env checker warns about Meta-World's constant goal coordinates on some tasks.
        warnings.simplefilter("ignore")
        raw = gym.make("Meta-World/MT1", env_name=task_name, seed=seed, terminate_on_success=False)
        ours = mp3rl.envs.make(env_id_of(task_name))
        policy = ENV_POLICY_MAP[task_name]()
        for episode in range(episodes):
            # Raw Meta-World is seeded at construction (its reset ignores seeds); ours by the first reset.
            obs_raw, _ = raw.reset()
            obs_ours, _ = ours.reset(seed=seed if episode == 0 else None)
            identical = bool(np.array_equal(obs_raw, obs_ours))
            raw_success = adapter_success = False
            for _ in range(EPISODE_STEPS):
                obs_raw, r_raw, _, trunc_raw, info_raw = raw.step(policy.get_action(obs_raw))
                obs_ours, r_ours, term, trunc, info_ours = ours.step(policy.get_action(obs_ours))
                identical = identical and r_raw == r_ours and bool(np.array_equal(obs_raw, obs_ours))
                raw_success = raw_success or bool(info_raw["success"])
                adapter_success = bool(info_ours["success"])
                if term:
                    raise AssertionError(f"{task_name}: adapter terminated early")
            if not (trunc and trunc_raw):
                raise AssertionError(f"{task_name}: an episode did not end after {EPISODE_STEPS} steps")
            out.append(ExpertComparison(task_name, seed, episode, raw_success, adapter_success, identical))
    raw.close()
    ours.close()
    return out


def task_set_matches_mt1(task_name: str, seed: int) -> bool:
    """Our MT1 task set for (task, seed) equals ``metaworld.MT1``'s, and leaves numpy's global RNG as it was."""
    import metaworld

    before = np.random.get_state()
    ours = mt1_task_instances(task_name, seed)
    after = np.random.get_state()
    unchanged = all(np.array_equal(a, b) for a, b in zip(before[1:], after[1:])) and before[0] == after[0]
    theirs = np.stack([pickle.loads(t.data)["rand_vec"] for t in metaworld.MT1(task_name, seed=seed).train_tasks])
    return unchanged and ours.shape == theirs.shape and bool(np.array_equal(ours, theirs))


def episode_trace(env_id: str, seed: int, episodes: int = 1, action_seed: int = 1234, **make_kwargs):
    """Observations ``[episodes, 501, 39]`` and rewards ``[episodes, 500]`` of ``episodes`` episodes after one
    ``reset(seed=seed)``, driven by uniform random actions from ``default_rng(action_seed)``.

    ``make_kwargs`` go to the env constructor (e.g. ``task_instances=None``).
    """
    import mp3rl.envs

    env = mp3rl.envs.make(env_id, **make_kwargs)
    actions = np.random.default_rng(action_seed).uniform(-1.0, 1.0, size=(episodes, EPISODE_STEPS, 4))
    observations = np.empty((episodes, EPISODE_STEPS + 1, 39))
    rewards = np.empty((episodes, EPISODE_STEPS))
    for e in range(episodes):
        observations[e, 0], _ = env.reset(seed=seed if e == 0 else None)
        for t in range(EPISODE_STEPS):
            observations[e, t + 1], rewards[e, t], _, _, _ = env.step(actions[e, t].astype(np.float32))
    env.close()
    return observations, rewards


def trace_digest(observations: np.ndarray, rewards: np.ndarray) -> str:
    """SHA-256 of the raw bytes of a trace (bit-exact fingerprint)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(observations, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(rewards, dtype=np.float64).tobytes())
    return h.hexdigest()


def trace_digests_in_subprocess(runs: list[dict]) -> list[str]:
    """:func:`trace_digest` of :func:`episode_trace` for each run, computed by one fresh Python process.

    ``runs``: dicts with ``env_id``, ``seed``, ``episodes`` and optionally ``kwargs`` (constructor kwargs).
    """
    code = (
        "import json, sys\n"
        f"sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})\n"
        "from metaworld_checks import episode_trace, trace_digest\n"
        "for a in json.loads(sys.argv[1]):\n"
        "    print(trace_digest(*episode_trace(a['env_id'], a['seed'], a['episodes'], **a.get('kwargs', {}))))\n"
    )
    done = subprocess.run([sys.executable, "-c", code, json.dumps(runs)], check=True, capture_output=True, text=True)
    return done.stdout.strip().splitlines()[-len(runs) :]


def determinism_holds(env_id: str, seed: int, episodes: int = 1, **make_kwargs) -> tuple[bool, bool]:
    """(same trace twice in this process under different global RNG states, same trace in a fresh process)."""
    np.random.seed(1)
    first = trace_digest(*episode_trace(env_id, seed, episodes, **make_kwargs))
    np.random.seed(2)
    np.random.uniform(size=17)
    second = trace_digest(*episode_trace(env_id, seed, episodes, **make_kwargs))
    (other,) = trace_digests_in_subprocess(
        [{"env_id": env_id, "seed": seed, "episodes": episodes, "kwargs": make_kwargs}]
    )
    return first == second, first == other


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python tests/envs/metaworld_checks.py", description=__doc__.split("\n")[0])
    parser.add_argument("--experts", action="store_true", help="expert episode success: adapter vs raw Meta-World")
    parser.add_argument("--task-sets", action="store_true", help="MT1 task sets: ours vs metaworld.MT1")
    parser.add_argument("--determinism", action="store_true", help="same seed -> identical episodes")
    parser.add_argument("--all", action="store_true", help="all three checks")
    parser.add_argument(
        "--tasks",
        nargs="+",
        default=list(METAWORLD_TASK_NAMES),
        metavar="NAME",
        help="Meta-World task names (default: all 50)",
    )
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1], help="seeds (default: 0 1)")
    parser.add_argument("--episodes", type=int, default=3, help="expert episodes per task and seed (default: 3)")
    args = parser.parse_args(argv)
    for name in args.tasks:
        env_id_of(name)  # ValueError naming the known tasks
    if args.all:
        args.experts = args.task_sets = args.determinism = True
    if not (args.experts or args.task_sets or args.determinism):
        parser.error("choose at least one of --experts, --task-sets, --determinism, --all")
    ok = True
    if args.task_sets:
        bad = [(n, s) for n in args.tasks for s in args.seeds if not task_set_matches_mt1(n, s)]
        print(
            f"task sets: {len(args.tasks) * len(args.seeds) - len(bad)}/{len(args.tasks) * len(args.seeds)} "
            f"(task, seed) pairs equal to metaworld.MT1, global RNG untouched" + (f"; MISMATCH {bad}" if bad else "")
        )
        ok = ok and not bad
    if args.determinism:
        runs = [
            {"env_id": env_id_of(n), "seed": args.seeds[0], "episodes": 2, "kwargs": mode}
            for n in args.tasks
            for mode in ({}, {"task_instances": None})
        ]
        np.random.seed(1)
        first = [trace_digest(*episode_trace(r["env_id"], r["seed"], r["episodes"], **r["kwargs"])) for r in runs]
        np.random.seed(2)
        second = [trace_digest(*episode_trace(r["env_id"], r["seed"], r["episodes"], **r["kwargs"])) for r in runs]
        other = trace_digests_in_subprocess(runs)
        bad = [(r["env_id"], r["kwargs"]) for r, a, b, c in zip(runs, first, second, other) if not a == b == c]
        print(
            f"determinism: {len(runs) - len(bad)}/{len(runs)} (task, task-set mode) pairs bit-identical over 2 "
            f"full episodes, twice in-process and in a second process" + (f"; FAILED {bad}" if bad else "")
        )
        ok = ok and not bad
    if args.experts:
        print(
            f"{'task':30s} {'episodes':>8s} {'raw succ':>8s} {'ours succ':>9s} {'agree':>6s} {'identical':>9s} "
            f"{'s':>6s}"
        )
        totals = [0, 0, 0, 0, 0]
        for n in args.tasks:
            t0 = time.perf_counter()
            rows = [r for s in args.seeds for r in compare_expert(n, s, args.episodes)]
            vals = [
                len(rows),
                sum(r.raw_success for r in rows),
                sum(r.adapter_success for r in rows),
                sum(r.agrees for r in rows),
                sum(r.identical for r in rows),
            ]
            totals = [a + b for a, b in zip(totals, vals)]
            print(
                f"{n:30s} {vals[0]:8d} {vals[1]:8d} {vals[2]:9d} {vals[3]:6d} {vals[4]:9d} "
                f"{time.perf_counter() - t0:6.1f}",
                flush=True,
            )
        print(f"{'total':30s} {totals[0]:8d} {totals[1]:8d} {totals[2]:9d} {totals[3]:6d} {totals[4]:9d}")
        ok = ok and totals[3] == totals[0]
    print("OK" if ok else "FAILED")
    if not ok:
        sys.exit(1)


if __name__ == "__main__":
    main()
