"""Throughput of every paper task: step-based env steps/s, and episodes/s and segments/s of its MP variants.

Run: ``mp3rl bench envs`` or ``python -m mp3rl.platform.bench.envs [--tasks Reacher5d,BoxPushingDense] [--mp prodmp]
[--seconds 1] [--rounds 2]``. One torch / BLAS thread. Every task of ``mp3rl.envs.list_tasks("paper")`` is
measured, so tasks registered later appear automatically; ``--tasks`` picks some of them by substring, and a
substring that matches no paper task picks registered tasks of the other groups (``--tasks MetaWorld-reach-v3``).

What is timed (whole episodes, resets included, inputs drawn before the clock starts; the clock is this process's
CPU time, which equals wall time on an idle core and is not inflated by other processes on a shared machine):

* step-based: ``gymnasium.make(id)`` (the wrapper stack step-based algorithms get) with uniform random actions;
* black-box: ``mp3rl.envs.make(id, mp=...)``, one MP parameter vector per episode (k = T), one env's ``env.step``;
* replanning: ``mp3rl.envs.make(id, mp=..., replan_every=k)`` with the task's default k (its ``mp_defaults``
  "replan" setting, 25 where none is given), one parameter vector per segment;
* with ``--batch M`` (default 8), both MP variants again with M envs stepped together as a rollout actor steps them
  (``step_segments``; their seeded resets timed apart, see :func:`_run_mp_batch`).

MP parameters are N(0, 0.1^2) draws clipped to the parameter bounds: small enough that the arms stay in their
workspace, so the physics is representative of a policy early in training. The "ratio" columns divide an MP
variant's env steps/s by the step-based env's steps/s on the *same* trajectories (the actions its controller
produced, replayed through ``gymnasium.make(id)``): random actions put a robot into different contact states than
tracked trajectories, and physics cost depends on the state, so only a replay isolates the MP machinery's cost.
MP episodes and their replays alternate episode by episode. The "floor" columns divide the MP variant's env
steps/s by the physics floor on the same trajectories: each env step's recorded ``ctrl`` written and
``mj_step(nstep=frame_skip)`` called, nothing else (MuJoCo's step rate / frame skip), for the tasks whose steps
all go through ``do_simulation`` (table tennis steps MuJoCo itself: no floor). Each variant is measured ``rounds``
times, interleaved with the others; the best round is reported. Reference figures of the authors' fancy_gym 0.3.0
(mujoco 2.3.3, one thread) are printed where known, with our multiple. Last, the performance goal (>= 0.80 of the
floor on Reacher5d and box pushing, black-box and replanning: the MP machinery may cost at most a quarter of the
physics) is checked for one env and for the M envs of a rollout actor.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mp3rl.platform.bench import figure

# The authors' fancy_gym 0.3.0 on mujoco 2.3.3, one thread: (step-based steps/s, black-box episodes/s,
# replanning segments/s) for the tasks where they were measured.
FANCY_GYM = {
    "mp3rl/Reacher5d-v0": {"step": 17.6e3, "black_box_eps": 26.8},
    "mp3rl/BoxPushingDense-v0": {"black_box_eps": 13.2, "replan_segs": 47.0},
}
DEFAULT_REPLAN_EVERY = 25


def _clock() -> float:
    """CPU seconds of this process: on a shared machine, wall time also counts other processes' turns; on an idle
    core the two agree (everything here runs in one thread)."""
    return time.process_time()


def _run_step_based(env_id: str, seconds: float, seed: int) -> dict[str, float]:
    """Step-based env through ``gymnasium.make`` with uniform random actions."""
    import gymnasium as gym

    env = gym.make(env_id)
    horizon = env.spec.max_episode_steps
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    actions = rng.uniform(low, high, size=(horizon,) + low.shape).astype(env.action_space.dtype)
    steps = episodes = 0
    start = _clock()
    while _clock() - start < seconds:
        env.reset(seed=seed + episodes)
        for i in range(horizon):
            _, _, terminated, truncated, _ = env.step(actions[i])
            steps += 1
            if terminated or truncated:
                break
        episodes += 1
    elapsed = _clock() - start
    env.close()
    return {"steps_per_s": steps / elapsed, "episodes_per_s": episodes / elapsed}


def _mp_params(env, seed: int) -> np.ndarray:
    """256 MP parameter vectors ``[256, num_params]``: N(0, 0.1^2) draws clipped to the env's parameter bounds."""
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    return np.clip(rng.normal(0.0, 0.1, size=(256,) + low.shape), low, high)


SEGMENTS_PER_EPISODE_MAX = 64  # parameter rows reserved per episode, so each episode can be re-run on its own


def _mp_episode(env, params: np.ndarray, seed: int, index: int) -> tuple[int, int]:
    """Episode ``index`` of an MP env (seed ``seed + index``, its own parameter rows); (env steps, segments)."""
    env.reset(seed=seed + index)
    steps = segments = 0
    done = False
    while not done:
        row = (index * SEGMENTS_PER_EPISODE_MAX + segments) % len(params)
        _, _, terminated, truncated, info = env.step(params[row])
        steps += info["segment_length"]
        segments += 1
        done = terminated or truncated
    return steps, segments


def _run_mp(
    env_id: str, mp: str, replan_every: int | None, seconds: float, seed: int, distinct_episodes: int = 10
) -> dict[str, float]:
    """MP variant steps/s, episodes/s, segments/s, and the step-based env's steps/s on the same trajectories.

    The same-trajectory figure replays the actions the MP variant's controller produced (recorded in an untimed
    pass) on ``gymnasium.make(id)`` with the same seeds: the physics is then identical, so the ratio of the two
    isolates the cost of the segment wrapper (planning, controller, bookkeeping). MP episodes and their replays
    alternate, one episode each, so drifts of a shared machine hit both alike.
    """
    import gymnasium as gym

    import mp3rl.envs as E

    env = E.make(env_id, mp=mp, replan_every=replan_every)
    params = _mp_params(env, seed)

    recorded, simulated, floor_model = _record_episodes(env, params, seed, list(range(distinct_episodes)))
    task = env.unwrapped

    replay = gym.make(env_id)
    mp_time = replay_time = floor_time = 0.0
    steps = segments = episodes = replay_steps = floor_steps = 0
    while mp_time < seconds:
        i = episodes % distinct_episodes
        start = _clock()
        n, g = _mp_episode(env, params, seed, i)
        mp_time += _clock() - start
        steps, segments, episodes = steps + n, segments + g, episodes + 1
        start = _clock()
        replay.reset(seed=seed + i)
        for action in recorded[i]:
            replay.step(action)
        replay_time += _clock() - start
        replay_steps += len(recorded[i])
        if floor_model:
            floor_time += _physics_floor(task, simulated[i], seed + i)
            floor_steps += len(simulated[i])
    env.close()
    replay.close()
    out = {
        "steps_per_s": steps / mp_time,
        "episodes_per_s": episodes / mp_time,
        "segments_per_s": segments / mp_time,
        "same_trajectory_step_based_steps_per_s": replay_steps / replay_time,
    }
    if floor_model:
        out["physics_floor_steps_per_s"] = floor_steps / floor_time
    return out


def _batch_reset(batch: list, seed: int, index: int) -> None:
    """Reset env j of ``batch`` for :func:`_batch_episode` ``index`` (seed ``seed + index * M + j``)."""
    m = len(batch)
    for j, env in enumerate(batch):
        env.reset(seed=seed + index * m + j)


def _batch_episode(batch: list, params: np.ndarray, index: int) -> tuple[int, int]:
    """Batch episode ``index`` after :func:`_batch_reset`: env j runs :func:`_mp_episode`'s episode ``index * M + j``
    (its parameter rows), all M through :func:`~mp3rl.envs.segment_batch.step_segments`, the rollout actor's step.
    Returns (env steps, segments) summed over the M envs."""
    from mp3rl.envs.segment_batch import step_segments

    m = len(batch)
    steps = segments = 0
    done = False
    while not done:
        rows = [((index * m + j) * SEGMENTS_PER_EPISODE_MAX + segments // m) % len(params) for j in range(m)]
        results = step_segments(batch, params[rows])
        steps += sum(r[4]["segment_length"] for r in results)
        segments += m
        done = all(r[2] or r[3] for r in results)
    return steps, segments


def _run_mp_batch(
    env_id: str, mp: str, replan_every: int | None, seconds: float, seed: int, num_envs: int, distinct: int = 3
) -> dict[str, float]:
    """Steps/s of ``num_envs`` envs stepped together (a rollout actor's M envs, :func:`_batch_episode`), beside the
    physics floor of the same M trajectories (recorded one env at a time: the lockstep path gives the same
    episodes bit for bit, tests/envs/test_segment_batch.py). Batch episodes and floors alternate.

    The seeded resets are timed apart (``seeded_reset_us`` per env): they exist for the replay (gymnasium builds a
    new generator from every seed, ~50-150 us), while a rollout actor seeds each env once and then resets it
    unseeded; the floor's resets are untimed too."""
    import mp3rl.envs as E

    batch = [E.make(env_id, mp=mp, replan_every=replan_every) for _ in range(num_envs)]
    params = _mp_params(batch[0], seed)
    simulated, floor_model = [], True
    for j, env in enumerate(batch):
        _, sims, ok = _record_episodes(env, params, seed, [i * num_envs + j for i in range(distinct)])
        simulated.append(sims)
        floor_model = floor_model and ok
    mp_time = floor_time = reset_time = 0.0
    steps = segments = episodes = floor_steps = 0
    while mp_time < seconds:
        i = episodes % distinct
        start = _clock()
        _batch_reset(batch, seed, i)
        reset_time += _clock() - start
        start = _clock()
        n, g = _batch_episode(batch, params, i)
        mp_time += _clock() - start
        steps, segments, episodes = steps + n, segments + g, episodes + num_envs
        if floor_model:
            for j, env in enumerate(batch):
                floor_time += _physics_floor(env.unwrapped, simulated[j][i], seed + i * num_envs + j)
                floor_steps += len(simulated[j][i])
    for env in batch:
        env.close()
    out = {
        "steps_per_s": steps / mp_time,
        "episodes_per_s": episodes / mp_time,
        "segments_per_s": segments / mp_time,
        "seeded_reset_us": 1e6 * reset_time / episodes,
    }
    if floor_model:
        out["physics_floor_steps_per_s"] = floor_steps / floor_time
    return out


def _record_episodes(env, params: np.ndarray, seed: int, indices: list[int]):
    """Untimed recording pass over the episodes ``indices`` of :func:`_mp_episode` on the generic path (the task's
    ``step`` at every env step): the task env's step, shadowed on the instance, logs each executed action; its
    do_simulation (MuJoCo tasks), likewise, logs the ctrl written and the physics steps taken. Returns (actions per
    episode, (ctrl, nstep) per episode, whether every env step went through do_simulation: the physics floor needs
    that; table tennis steps MuJoCo itself)."""
    task = env.unwrapped
    recorded: list[list[np.ndarray]] = []
    simulated: list[list[tuple[np.ndarray, int]]] = []
    original_step = task.step
    original_simulation = getattr(task, "do_simulation", None)

    def recording_step(action):
        recorded[-1].append(np.array(action, dtype=np.float64))
        return original_step(action)

    def recording_simulation(ctrl, n_frames=None):
        simulated[-1].append((np.array(ctrl, dtype=np.float64), int(task.frame_skip if n_frames is None else n_frames)))
        return original_simulation(ctrl, n_frames)

    task.step = recording_step
    if original_simulation is not None:
        task.do_simulation = recording_simulation
    # the generic path calls the (shadowed) step every env step; the segment engine's hooks inline the physics
    fast_path, env.use_fast_path = env.use_fast_path, False
    for i in indices:
        recorded.append([])
        simulated.append([])
        _mp_episode(env, params, seed, i)
    env.use_fast_path = fast_path
    del task.step  # back to the class's methods
    if original_simulation is not None:
        del task.do_simulation
    floor_model = original_simulation is not None and all(len(r) == len(m) for r, m in zip(recorded, simulated))
    return recorded, simulated, floor_model


def _physics_floor(task, simulated: list[tuple[np.ndarray, int]], seed: int) -> float:
    """CPU seconds of the episode's physics alone: after ``task.reset(seed)`` (untimed; the same initial state),
    each env step's recorded ctrl written to ``data.ctrl`` and its ``mj_step(nstep=frame_skip)``, one call per env
    step and nothing else: the issue's floor, MuJoCo's step rate / frame skip, on the same trajectory."""
    import mujoco

    task.reset(seed=seed)
    model, data, step = task.model, task.data, mujoco.mj_step
    ctrl = data.ctrl
    start = _clock()
    for c, n in simulated:
        ctrl[:] = c
        step(model, data, nstep=n)
    return _clock() - start


def _replan_k(env_id: str) -> int:
    import mp3rl.envs as E

    seg = (E.task_spec(env_id).mp_defaults or {}).get("replan", {}).get("segment", {})
    return int(seg.get("replan_every") or DEFAULT_REPLAN_EVERY)


def _best(runs: list[dict[str, float]]) -> dict[str, float]:
    return max(runs, key=lambda r: r["steps_per_s"])


def _floor_ratio(r: dict[str, float]) -> float | None:
    """A variant's env steps/s over the physics floor of the same trajectories (None where either is missing)."""
    floor_rate = r.get("physics_floor_steps_per_s")
    return r["steps_per_s"] / floor_rate if floor_rate and "steps_per_s" in r else None


def _fmt(x: float | None, spec: str = ".0f") -> str:
    return "-" if x is None else format(x, spec)


def measure(
    task_ids: list[str],
    mp: str,
    seconds: float,
    rounds: int,
    seed: int = 0,
    log: Callable[[str], None] = print,
    batch: int = 0,
) -> dict[str, dict[str, Any]]:
    """Figures per task: ``{"step": {...}, "black_box": {...}, "replan": {...}, "replan_every": k}``, and with
    ``batch`` = M > 1 ``"black_box_batch"`` / ``"replan_batch"``: M envs stepped together (:func:`_run_mp_batch`).

    A variant that raises is reported as ``{"error": message}`` and the others still run.
    """
    variants: list[tuple[str, str, Callable[[], dict[str, float]]]] = []
    results: dict[str, dict[str, Any]] = {}
    for env_id in task_ids:
        k = _replan_k(env_id)
        results[env_id] = {"replan_every": k}
        variants += [
            (env_id, "step", lambda e=env_id: _run_step_based(e, seconds, seed)),
            (env_id, "black_box", lambda e=env_id: _run_mp(e, mp, None, seconds, seed)),
            (env_id, "replan", lambda e=env_id, k=k: _run_mp(e, mp, k, seconds, seed)),
        ]
        if batch > 1:
            results[env_id]["batch"] = batch
            variants += [
                (env_id, "black_box_batch", lambda e=env_id: _run_mp_batch(e, mp, None, seconds, seed, batch)),
                (env_id, "replan_batch", lambda e=env_id, k=k: _run_mp_batch(e, mp, k, seconds, seed, batch)),
            ]
    runs: dict[tuple[str, str], list[dict[str, float]]] = {}
    failed: dict[tuple[str, str], str] = {}
    for r in range(rounds):
        for env_id, kind, fn in variants:
            if (env_id, kind) in failed:
                continue
            try:
                runs.setdefault((env_id, kind), []).append(fn())
            except Exception as err:  # a task under construction must not hide the figures of the others
                failed[(env_id, kind)] = f"{type(err).__name__}: {err}"
        log(f"round {r + 1}/{rounds} done")
    for (env_id, kind), msg in failed.items():
        results[env_id][kind] = {"error": msg}
    for (env_id, kind), rs in runs.items():
        if (env_id, kind) not in failed:
            results[env_id][kind] = _best(rs)
    return results


def report(results: dict[str, dict[str, Any]], mp: str, log: Callable[[str], None] = print) -> None:
    """Print the table of :func:`measure`'s figures."""
    header = (
        f"{'task':36s} {'step steps/s':>12s} | {mp + ' BB eps/s':>15s} {'steps/s':>8s} {'ratio':>6s} {'floor':>6s} | "
        f"{'k':>3s} {'replan seg/s':>12s} {'eps/s':>7s} {'steps/s':>8s} {'ratio':>6s} {'floor':>6s}"
    )
    log(header)
    log("-" * len(header))
    errors = []
    for env_id, res in results.items():
        step, bb, rp = res.get("step", {}), res.get("black_box", {}), res.get("replan", {})
        for kind, r in (("step", step), ("black_box", bb), ("replan", rp)):
            if "error" in r:
                errors.append(f"{env_id} [{kind}]: {r['error']}")
        base = step.get("steps_per_s")

        def ratio(r: dict[str, float], of: str = "same_trajectory_step_based_steps_per_s") -> float | None:
            ref = r.get(of)
            return r["steps_per_s"] / ref if ref and "steps_per_s" in r else None

        log(
            f"{env_id:36s} {_fmt(base):>12s} | {_fmt(bb.get('episodes_per_s'), '.1f'):>15s} "
            f"{_fmt(bb.get('steps_per_s')):>8s} {_fmt(ratio(bb), '.2f'):>6s} {_fmt(_floor_ratio(bb), '.2f'):>6s} | "
            f"{res['replan_every']:>3d} "
            f"{_fmt(rp.get('segments_per_s'), '.1f'):>12s} {_fmt(rp.get('episodes_per_s'), '.1f'):>7s} "
            f"{_fmt(rp.get('steps_per_s')):>8s} {_fmt(ratio(rp), '.2f'):>6s} {_fmt(_floor_ratio(rp), '.2f'):>6s}"
        )
        for kind, r in (("step", step), ("black_box", bb), ("replan", rp)):
            if "steps_per_s" in r:
                figure(f"envs.{env_id}.{kind}_steps_per_s", r["steps_per_s"], "steps/s")
            if (replayed := ratio(r)) is not None:
                figure(f"envs.{env_id}.{kind}_over_replayed_step", replayed, "ratio")
            if (of_floor := _floor_ratio(r)) is not None:
                figure(f"envs.{env_id}.{kind}_over_physics_floor", of_floor, "ratio")
    batched = [(e, r) for e, r in results.items() if r.get("batch")]
    if batched:
        log("")
        log(f"M envs stepped together (mp3rl.envs.segment_batch.step_segments, the rollout actor's step), {mp}:")
        head = (
            f"{'task':36s} {'M':>3s} | {'BB steps/s':>10s} {'floor':>6s} | {'replan steps/s':>14s} {'floor':>6s} | "
            f"{'seeded reset us':>15s}"
        )
        log(head)
        log("-" * len(head))
        for env_id, res in batched:
            row = f"{env_id:36s} {res['batch']:>3d} |"
            for kind, width in (("black_box_batch", 10), ("replan_batch", 14)):
                r = res.get(kind, {})
                if "error" in r:
                    errors.append(f"{env_id} [{kind}]: {r['error']}")
                of_floor = _floor_ratio(r)
                row += f" {_fmt(r.get('steps_per_s')):>{width}s} {_fmt(of_floor, '.2f'):>6s} |"
                if "steps_per_s" in r:
                    figure(f"envs.{env_id}.{kind}_steps_per_s", r["steps_per_s"], "steps/s")
                if of_floor is not None:
                    figure(f"envs.{env_id}.{kind}_over_physics_floor", of_floor, "ratio")
            reset_us = res.get("black_box_batch", {}).get("seeded_reset_us")
            log(f"{row} {_fmt(reset_us, '.0f'):>15s}")
    refs = [(e, FANCY_GYM[e]) for e in results if e in FANCY_GYM]
    if refs:
        log("")
        log(f"fancy_gym 0.3.0 (mujoco 2.3.3, one thread) and our multiple ({mp} for the MP variants):")
        for env_id, ref in refs:
            res = results[env_id]
            parts = []
            pairs = (
                ("step", "steps_per_s", "step", "step-based steps/s"),
                ("black_box_eps", "episodes_per_s", "black_box", "black-box episodes/s"),
                ("replan_segs", "segments_per_s", "replan", "replanning segments/s"),
            )
            for key, field, kind, label in pairs:
                if key in ref:
                    ours = res.get(kind, {}).get(field)
                    mult = f"{ours / ref[key]:.2f}x" if ours else "-"
                    parts.append(f"{label} {ref[key]:g} (ours {_fmt(ours, '.1f')}, {mult})")
            log(f"  {env_id}: " + "; ".join(parts))
    _report_targets(results, log)
    for line in errors:
        log(f"ERROR {line}")


GOAL_TASKS = ("mp3rl/Reacher5d-v0", "mp3rl/BoxPushingDense-v0")  # the tasks of the floor goal
GOAL_FLOOR_RATIO = 0.80


def _report_targets(results: dict[str, dict[str, Any]], log: Callable[[str], None]) -> None:
    """The floor goal: MP rollouts >= 0.80 of the physics floor on Reacher5d and box pushing (black-box and
    replanning), for one env (``env.step``) and for M envs in lockstep (a rollout actor's step), where measured."""
    lines = []
    for kinds, label in ((("black_box", "replan"), "one env"), (("black_box_batch", "replan_batch"), "M envs")):
        for env_id in GOAL_TASKS:
            res = results.get(env_id, {})
            parts = []
            for kind in kinds:
                value = _floor_ratio(res.get(kind, {}))
                if value is not None:
                    verdict = "met" if value >= GOAL_FLOOR_RATIO else "NOT met"
                    name = "black-box" if kind.startswith("black_box") else f"replanning k={res['replan_every']}"
                    parts.append(f"{name} {value:.2f} ({verdict})")
            if parts:
                m = f" (M={res['batch']})" if label == "M envs" else ""
                lines.append(f"{env_id}, {label}{m}: " + ", ".join(parts))
    if lines:
        log("")
        log(f"targets (MP rollouts >= {GOAL_FLOOR_RATIO:.2f} of the physics floor):")
        for line in lines:
            log("  " + line)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="mp3rl bench envs", description=__doc__.split("\n")[0])
    parser.add_argument("--tasks", default="", help="comma-separated substrings of env ids (default: all paper tasks)")
    parser.add_argument("--mp", default="prodmp", choices=("prodmp", "promp", "dmp"), help="MP type of the variants")
    parser.add_argument("--seconds", type=float, default=1.0, help="CPU seconds per measurement")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved repetitions; the best is reported")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--batch", type=int, default=8, help="M envs stepped together as a rollout actor does (0 or 1: skip)"
    )
    args = parser.parse_args(argv)
    if args.seconds <= 0 or args.rounds < 1:
        parser.error("--seconds must be > 0 and --rounds >= 1")
    if args.batch < 0:
        parser.error("--batch must be >= 0")

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # torch is a dependency, but the env benchmark does not need it
        pass
    import mp3rl.envs as E

    tasks = E.list_tasks("paper")
    if args.tasks:
        wanted = [w.strip() for w in args.tasks.split(",") if w.strip()]
        every = E.list_tasks()
        # a substring picks the paper tasks it matches, or where it matches none, the other tasks it matches
        picked = {t for w in wanted for t in ([p for p in tasks if w in p] or [e for e in every if w in e])}
        if not picked:
            parser.error(f"--tasks {args.tasks!r} matches none of {every}")
        tasks = sorted(picked)
    print(f"mp3rl env benchmark: {len(tasks)} tasks, {args.mp}, {args.seconds:g} s x {args.rounds} rounds each")
    results = measure(tasks, args.mp, args.seconds, args.rounds, args.seed, batch=args.batch)
    report(results, args.mp)


if __name__ == "__main__":
    main()
