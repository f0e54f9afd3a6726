"""``mp3rl bench end-to-end``: ``mp3rl train`` against Stable-Baselines3's ``learn()``, whole programs, same config.

Per method (PPO and SAC on the dense 5D reacher at table 1's preset, the peer validation's config mapping:
:func:`mp3rl.platform.bench.peer.sb3_arguments`), in the same run and interleaved round by round:

* **mp3rl train**: ``mp3rl train --algorithm A --task T --env-steps N --seed 0`` as its own process, from spawn to
  exit: Python and torch imports, Ray's start and stop, the learner and rollout actor processes, MLflow (a fresh
  SQLite store), the checkpoints, and one evaluation of 10 episodes after the last iteration
  (``--eval-every`` = the number of iterations); without the evaluation video (``--no-video``: SB3 renders none);
* **SB3 learn**: a process that builds SB3's model with :func:`sb3_arguments` (``make_vec_env`` of the same env,
  ``VecNormalize`` for PPO) and calls ``learn(N)``, evaluated by the production rollout worker before and after
  (:func:`mp3rl.platform.bench.peer.run_sb3`, 10 episodes each), from spawn to exit (imports included), and its
  ``learn`` alone (model construction, training and the two evaluations: what it prints);
* **Ray start/stop**: a process that only imports Ray, starts it as ``mp3rl train`` does
  (:func:`mp3rl.platform.ray_cluster.init_ray`) and shuts it down: the part of ``mp3rl train``'s start-up that is
  Ray's own, besides what the actors' processes add (each imports torch);
* **iterations**: the sum of ``time/iteration_s`` that the ``mp3rl train`` run logged to MLflow, i.e. the time in
  sampling, updates and evaluation; the rest of its wall time is start-up and tear-down.

Both sides use the machine's CPUs as they would on their own: ``mp3rl train`` its default layout (one rollout actor
with 8 envs and a learner, one CPU each), SB3 one process with 8 envs (a ``DummyVecEnv``) and one torch thread.
Wall times (``time.perf_counter`` around the subprocess), medians over ``--rounds``.

Printed: the table, then ``FIGURE end_to_end.<method>.sb3_over_train`` (the goal: >= 2), ``.ray_share`` (Ray's
start/stop over ``mp3rl train``'s wall time), ``.startup_share`` (the wall time outside the logged iterations) and
``.sb3_learn_over_iterations`` (SB3's ``learn`` alone over ``mp3rl train``'s iterations: the ratio both programs
approach as the budget grows and their start-ups weigh less).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from mp3rl.platform.bench import figure

#: (method, task, default env steps): table 1's methods that SB3 has; PPO 10 iterations of 16,000 steps, SAC its
#: 10,000 random steps then 10 iterations of 1,000 steps and 1,000 updates
CASES: tuple[tuple[str, str, int], ...] = (
    ("ppo", "mp3rl/Reacher5d-v0", 160_000),
    ("sac", "mp3rl/Reacher5d-v0", 20_000),
)
#: the envs of both sides (``mp3rl train``'s default ``--envs-per-actor``)
NUM_ENVS = 8


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mp3rl bench end-to-end", description=__doc__.splitlines()[0])
    p.add_argument("--rounds", type=int, default=1, help="rounds of (mp3rl train, SB3 learn, Ray) per method (1)")
    p.add_argument("--methods", default="ppo,sac", help="comma-separated subset of ppo,sac (ppo,sac)")
    p.add_argument("--ppo-env-steps", type=int, default=CASES[0][2], help=f"PPO's budget ({CASES[0][2]:,})")
    p.add_argument("--sac-env-steps", type=int, default=CASES[1][2], help=f"SAC's budget ({CASES[1][2]:,})")
    p.add_argument("--sb3-side", nargs=3, metavar=("METHOD", "TASK", "ENV_STEPS"), help=argparse.SUPPRESS)
    p.add_argument("--ray-side", action="store_true", help=argparse.SUPPRESS)
    return p


@dataclass
class Row:
    """One method's medians (s): ``mp3rl train``'s wall time and its logged iterations, SB3's wall time and its
    ``learn`` alone, Ray's start/stop alone."""

    method: str
    env_steps: int
    train_s: float
    iterations_s: float
    sb3_s: float
    sb3_learn_s: float
    ray_s: float


def _timed(cmd: list[str], cwd: Path) -> tuple[float, str]:
    """Wall seconds of ``cmd`` run to completion in ``cwd``, and its standard output; ``RuntimeError`` with its
    output's tail if it fails."""
    start = time.perf_counter()
    done = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        tail = (done.stdout + done.stderr)[-2000:]
        raise RuntimeError(f"{' '.join(cmd[:6])} ... exited {done.returncode}:\n{tail}")
    return wall, done.stdout


def run_train(method: str, task: str, env_steps: int, num_samples: int, folder: Path) -> tuple[float, float]:
    """``mp3rl train`` in its own process on a fresh store under ``folder``: (wall s, sum of its logged
    ``time/iteration_s``)."""
    from mlflow import MlflowClient

    from mp3rl.analysis import run_schema as schema

    folder.mkdir(parents=True, exist_ok=True)
    uri = f"sqlite:///{(folder / 'mlflow.db').resolve()}"
    iterations = max(1, -(-env_steps // num_samples))
    cmd = [sys.executable, "-m", "mp3rl.platform.cli", "train", "--algorithm", method, "--task", task]
    cmd += ["--env-steps", str(env_steps), "--seed", "0", "--eval-every", str(iterations)]
    cmd += ["--checkpoint-every", "5", "--no-video", "--tracking-uri", uri, "--storage-path", str(folder / "runs")]
    wall, _ = _timed(cmd, folder)
    client = MlflowClient(uri)
    (run,) = client.search_runs([e.experiment_id for e in client.search_experiments()])
    history = client.get_metric_history(run.info.run_id, schema.ITERATION_TIME_METRIC)
    return wall, float(sum(m.value for m in history))


def _sb3_side(method: str, task: str, env_steps: int) -> None:
    """The SB3 process: SB3's ``learn(env_steps)`` on the task's preset (seed 0, one torch thread)."""
    import torch

    from mp3rl.algorithms.registry import resolve_config
    from mp3rl.platform.bench.peer import run_sb3

    torch.set_num_threads(1)
    config = resolve_config(method, task)
    run = run_sb3(method, task, config, env_steps, 0, NUM_ENVS, eval_every=10**9)
    print(json.dumps({"env_steps": run.total_env_steps, "wall_s": run.wall_s}))


def _ray_side() -> None:
    """The Ray process: start Ray as ``mp3rl train`` does, and stop it."""
    import ray

    from mp3rl.platform.ray_cluster import init_ray

    init_ray()
    ray.shutdown()


def measure(method: str, task: str, env_steps: int, rounds: int) -> Row:
    """``rounds`` rounds of (mp3rl train, SB3 learn, Ray start/stop) in turn; the medians."""
    from mp3rl.algorithms.registry import resolve_config

    config = resolve_config(method, task)
    here = [sys.executable, "-m", "mp3rl.platform.bench.end_to_end"]
    train, iterations, sb3, sb3_learn, ray_s = [], [], [], [], []
    with tempfile.TemporaryDirectory(prefix="mp3rl-bench-e2e-") as tmp:
        for r in range(rounds):
            wall, iters = run_train(method, task, env_steps, int(config.num_samples), Path(tmp) / f"{method}-{r}")
            train.append(wall)
            iterations.append(iters)
            wall, out = _timed([*here, "--sb3-side", method, task, str(env_steps)], Path(tmp))
            sb3.append(wall)
            sb3_learn.append(float(json.loads(out.strip().splitlines()[-1])["wall_s"]))
            ray_s.append(_timed([*here, "--ray-side"], Path(tmp))[0])
    med = statistics.median
    return Row(method, env_steps, med(train), med(iterations), med(sb3), med(sb3_learn), med(ray_s))


def format_table(rows: list[Row]) -> str:
    """The table: wall seconds of each program and the ratios."""
    head = f"{'method':<6} {'env steps':>10} {'train s':>8} {'iter s':>8} {'SB3 s':>8} {'learn s':>8} {'Ray s':>6} "
    head += f"{'SB3/train':>9} {'Ray share':>9} {'start-up':>8} {'learn/iter':>10}"
    lines = [head]
    for r in rows:
        lines.append(
            f"{r.method:<6} {r.env_steps:>10,} {r.train_s:8.1f} {r.iterations_s:8.1f} {r.sb3_s:8.1f} "
            f"{r.sb3_learn_s:8.1f} {r.ray_s:6.1f} {r.sb3_s / r.train_s:9.2f} {r.ray_s / r.train_s:9.1%} "
            f"{1 - r.iterations_s / r.train_s:8.1%} {r.sb3_learn_s / r.iterations_s:10.2f}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``mp3rl bench end-to-end [--rounds R] [--methods ppo,sac] [--ppo-env-steps N] [--sac-env-steps N]``."""
    args = _parser().parse_args(argv)
    if args.sb3_side:
        method, task, steps = args.sb3_side
        _sb3_side(method, task, int(steps))
        return 0
    if args.ray_side:
        _ray_side()
        return 0
    try:
        import stable_baselines3
    except ImportError:
        print("mp3rl bench end-to-end: n/a, stable-baselines3 is not installed (pip install -e '.[peer]')")
        return 0
    methods = [m for m in args.methods.split(",") if m]
    unknown = sorted(set(methods) - {c[0] for c in CASES})
    if unknown or not methods:
        print(f"mp3rl bench end-to-end: --methods: unknown {unknown}; choose from ppo,sac", file=sys.stderr)
        return 2
    if args.rounds < 1:
        print(f"mp3rl bench end-to-end: --rounds: must be >= 1, got {args.rounds}", file=sys.stderr)
        return 2
    budgets = {"ppo": args.ppo_env_steps, "sac": args.sac_env_steps}
    print(f"stable-baselines3 {stable_baselines3.__version__}; wall seconds, median of {args.rounds} round(s)")
    rows = []
    for method, task, _ in CASES:
        if method in methods:
            print(f"{method} on {task}, {budgets[method]:,} env steps ...", flush=True)
            rows.append(measure(method, task, budgets[method], args.rounds))
    print(format_table(rows))
    for r in rows:
        figure(f"end_to_end.{r.method}.sb3_over_train", r.sb3_s / r.train_s, "ratio")
        figure(f"end_to_end.{r.method}.ray_share", r.ray_s / r.train_s, "fraction")
        figure(f"end_to_end.{r.method}.startup_share", 1 - r.iterations_s / r.train_s, "fraction")
        figure(f"end_to_end.{r.method}.sb3_learn_over_iterations", r.sb3_learn_s / r.iterations_s, "ratio")
    print("targets: mp3rl train >= 2x faster than SB3 learn() end to end (SB3/train >= 2)")
    for r in rows:
        print(f"  {r.method}: {r.sb3_s / r.train_s:.2f}x: {'met' if r.sb3_s / r.train_s >= 2 else 'not met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
