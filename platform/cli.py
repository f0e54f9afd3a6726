"""The ``mp3rl`` command line: validate / estimate / sweep / train / resume / envs / ui / report / bench / demo.

Exit status: 0 success, 1 a run ended with failed trials or an error while running, 2 bad input (a sweep file, a
flag, an unknown name): checked before Ray or MLflow start, nothing written.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

# `mp3rl bench NAME`: the modules of platform/bench/ (each has main(argv) -> exit status or None)
BENCHMARKS = {
    "primitives": "mp3rl.platform.bench.primitives",
    "projections": "mp3rl.platform.bench.projections",
    "envs": "mp3rl.platform.bench.envs",
    "metaworld": "mp3rl.platform.bench.metaworld",
    "rollout": "mp3rl.platform.bench.rollout",
    "analysis": "mp3rl.platform.bench.analysis",
    "sweep-overhead": "mp3rl.platform.bench.sweep_overhead",
    "iteration": "mp3rl.platform.bench.iteration",
    "tracking": "mp3rl.platform.bench.tracking",
    "learner": "mp3rl.platform.bench.learner",
    "end-to-end": "mp3rl.platform.bench.end_to_end",
    "chaos": "mp3rl.platform.bench.chaos",
    "checkpoint": "mp3rl.platform.bench.checkpoint",
    "kernels": "mp3rl.platform.bench.kernels",
    "paired": "mp3rl.platform.bench.paired",  # a tool: one benchmark on a base revision and this tree; not in `all`
    "peer": "mp3rl.platform.bench.peer",  # mp3rl's PPO / SAC against Stable-Baselines3 (the `peer` extra); not in `all`
}


def shipped_sweep(name: str) -> Path:
    """Path of a shipped sweep file (``"demo.yaml"``, ``"small/metaworld5.yaml"``): package data ``mp3rl.sweeps``
    (the repository's ``sweeps/`` folder, mapped by setup.py), read through ``importlib.resources``."""
    import importlib.util
    from importlib.resources import as_file, files

    try:
        resource = files("mp3rl.sweeps")
        for part in name.split("/"):  # one part per joinpath: Python 3.11's MultiplexedPath takes one
            resource = resource.joinpath(part)
        with as_file(resource) as path:  # plain files: the path itself
            return Path(path)
    except (ModuleNotFoundError, NotADirectoryError):
        # an editable install: its namespace path holds a placeholder entry that importlib.resources refuses
        spec = importlib.util.find_spec("mp3rl.sweeps")
        dirs = [Path(p) for p in ((spec.submodule_search_locations or []) if spec else []) if Path(p).is_dir()]
        return (dirs[0] if dirs else Path(__file__).resolve().parent.parent / "sweeps") / name


def sweep_file(arg: str) -> str:
    """A sweep-file argument: the path if it exists, else the shipped sweep of that name (``demo.yaml``,
    ``sweeps/demo.yaml``), else the argument unchanged (the loader then reports it missing)."""
    if Path(arg).exists():
        return arg
    name = arg[len("sweeps/") :] if arg.startswith("sweeps/") else arg
    shipped = shipped_sweep(name)
    return str(shipped) if shipped.is_file() else arg


DEMO_SWEEP = shipped_sweep("demo.yaml")


class UsageError(Exception):
    """Bad input on the command line (exit 2)."""


def _fail_input(message: str) -> int:
    print(f"mp3rl: error: {message}", file=sys.stderr)
    return 2


# ---------------------------------------------------------------------------------------------------- commands


def cmd_validate(args: argparse.Namespace) -> int:
    from mp3rl.platform.sweep_spec import load_sweep_file

    args.file = sweep_file(args.file)
    sweep = load_sweep_file(args.file)
    spec = sweep.spec
    variants = sorted({t.label for t in sweep.trials})
    print(f"{args.file}: valid sweep {spec.name!r}")
    print(
        f"  tasks {len(sweep.episode_lengths)}, variants {len(variants)}, seeds {len({t.seed for t in sweep.trials})}"
        f" -> {len(sweep.trials)} trials x {spec.budget.env_steps:,} env steps = {sweep.total_env_steps:,} env steps"
    )
    print(
        f"  per trial: {spec.resources.rollout_actors} rollout actors x {spec.resources.envs_per_actor} envs, "
        f"{spec.resources.cpus_per_trial:g} CPUs"
    )
    if spec.estimate.cpu_hours is not None:
        from mp3rl.platform.estimate import stated_source

        source = stated_source(args.file, spec.estimate.cpu_hours, spec.name)
        print(f"  stated estimate: {spec.estimate.cpu_hours:g} CPU-hours, {source}")
    _warn_unequal_budgets(sweep)
    return 0


def _warn_unequal_budgets(sweep: Any) -> None:
    """A warning on stderr per set of tasks whose methods' iterations end the budget at unequal env steps."""
    from mp3rl.platform.budget_reach import unequal_budget_warnings

    for line in unequal_budget_warnings(sweep):
        print(f"mp3rl: warning: {line}", file=sys.stderr)


def cmd_sweep(args: argparse.Namespace) -> int:
    from mp3rl.platform.sweep_spec import load_sweep_file
    from mp3rl.platform.tune_sweep import exit_code, run_sweep, summary_line

    args.file = sweep_file(args.file)
    sweep = load_sweep_file(args.file)
    _warn_unequal_budgets(sweep)
    summary = run_sweep(sweep)
    print(summary_line(sweep.spec.name, summary, len(sweep.trials)))
    return exit_code(summary)


def cmd_resume(args: argparse.Namespace) -> int:
    from mp3rl.platform.tune_sweep import exit_code, resume_sweep, summary_line

    summary = resume_sweep(args.name, args.storage_path)
    print(summary_line(args.name, summary))
    return exit_code(summary)


def _parse_set(items: Sequence[str]) -> dict[str, Any]:
    overrides: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--set expects key=value, got {item!r}")
        overrides[key.strip()] = yaml.safe_load(value)
    return overrides


def default_train_name(algorithm: str, task: str, seed: int, overrides: dict[str, Any]) -> str:
    """``train-<algorithm>-<task>-seed<seed>[-set<hash>]``: a different task or ``--set`` gets its own experiment
    (and checkpoint folder), so a rerun continues only the very same training. ``<hash>``: the first 8 hex digits
    of the SHA-1 of the overrides as sorted JSON."""
    import hashlib
    import json
    import re

    suffix = f"-seed{seed}"
    if overrides:
        suffix += "-set" + hashlib.sha1(json.dumps(overrides, sort_keys=True, default=str).encode()).hexdigest()[:8]
    name = f"train-{algorithm}-{re.sub(r'[^A-Za-z0-9_.-]', '_', task)}"
    return name[: 100 - len(suffix)] + suffix  # sweep names are at most 100 characters


def train_sweep_document(args: argparse.Namespace) -> dict[str, Any]:
    """The one-trial sweep that ``mp3rl train`` flags describe."""
    resources = {
        "rollout_actors": args.rollout_actors,
        "envs_per_actor": args.envs_per_actor,
        "cpus_per_actor": args.cpus_per_actor,
        "learner_cpus": args.learner_cpus,
    }
    overrides = _parse_set(args.set)
    return {
        "name": args.name or default_train_name(args.algorithm, args.task, args.seed, overrides),
        "tasks": [args.task],
        "algorithms": [{"algorithm": args.algorithm, "overrides": overrides}],
        "seeds": [args.seed],
        "budget": {"env_steps": args.env_steps},
        # evaluation.video only when turned off, so that a default command's sweep document stays what it was
        "evaluation": {"every": args.eval_every, "episodes": args.eval_episodes}
        | ({"video": False} if args.no_video else {}),
        "resources": resources,
        "checkpoint": {"every": args.checkpoint_every},
        "tracking_uri": args.tracking_uri,
        "storage_path": args.storage_path,
    }


_FLAG_OF_FIELD = {
    "tasks[0]": "--task",
    "algorithms[0].algorithm": "--algorithm",
    "seeds": "--seed",
    "seeds[0]": "--seed",
    "budget.env_steps": "--env-steps",
    "name": "--name",
    "algorithms[0].overrides": "--set",
    "evaluation.every": "--eval-every",
    "evaluation.episodes": "--eval-episodes",
    "checkpoint.every": "--checkpoint-every",
}


def cmd_train(args: argparse.Namespace) -> int:
    from mp3rl.platform import provenance
    from mp3rl.platform.sweep_spec import SweepError, validate_sweep
    from mp3rl.platform.train import train_one_trial

    try:
        document = train_sweep_document(args)
        sweep = validate_sweep(document)
    except SweepError as err:
        flag = _FLAG_OF_FIELD.get(err.field)
        if flag is None and err.field.startswith("algorithms[0].overrides."):
            flag = f"--set {err.field.split('.', 2)[2]}=..."
        if flag is None and err.field.startswith("resources."):
            flag = "--" + err.field.split(".", 1)[1].replace("_", "-")
        raise UsageError(f"{flag or err.field}: {str(err).split(': ', 1)[1]}") from None
    # the sweep document the flags make stands for the sweep file in the run's provenance
    text = f"# made by: {provenance.command_line()}\n" + yaml.safe_dump(document, sort_keys=False)
    return train_one_trial(dataclasses.replace(sweep, source_text=text))


def cmd_reproduce(args: argparse.Namespace) -> int:
    from mp3rl.platform.reproduce import ReproduceError, describe, reproduce
    from mp3rl.platform.tracking import absolute_tracking_uri

    try:
        result = reproduce(args.run_id, absolute_tracking_uri(args.tracking_uri), args.until)
    except ReproduceError as err:
        raise UsageError(str(err)) from None
    for line in describe(result):
        print(line)
    return 0 if result.identical else 1


def cmd_envs(args: argparse.Namespace) -> int:
    from mp3rl.envs import list_tasks, task_spec, variant_info
    from mp3rl.envs.registry import env_ids
    from mp3rl.platform.algorithm_catalog import load_plugins

    load_plugins()  # plugin modules may register tasks
    list_tasks()

    def task_first(env_id: str) -> tuple[str, bool, str]:  # each task's step-based id, then its MP variants
        info = variant_info(env_id)
        return (info.task if info else env_id, info is not None, env_id)

    for env_id in sorted(env_ids(args.group, kind=args.kind), key=task_first):
        info = variant_info(env_id)
        if info is None:
            spec = task_spec(env_id)
            print(f"{env_id:55s} group={spec.group:10s} step-based, T={spec.max_episode_steps}")
        else:
            spec = task_spec(info.task)
            k = f"replanning every k={info.replan_every}" if info.replan_every else "black-box (k=T)"
            print(f"{env_id:55s} group={spec.group:10s} {info.mp} {k}, T={spec.max_episode_steps}")
    return 0


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only: ``localhost``, 127.0.0.0/8 or ::1."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def cmd_ui(args: argparse.Namespace) -> int:
    from mp3rl.platform.ui import DashboardInputError, serve_ui

    # the MLflow UI has no authentication: it is served on this machine only (ssh -L to see it from elsewhere)
    if not is_loopback(args.host):
        raise UsageError(
            f"--host: {args.host!r} is not a loopback address; allowed: localhost, 127.0.0.0/8, ::1 "
            "(use ssh -L to reach the UI from another machine)"
        )
    try:
        return serve_ui(args.tracking_uri, args.host, args.port, sweep=args.sweep, open_browser=args.open)
    except DashboardInputError as e:
        raise UsageError(str(e)) from None


def cmd_server(args: argparse.Namespace) -> int:
    from mp3rl.platform.tracking_server import ServerAuth, ServerError, serve

    # off loopback, authentication is on unless refused explicitly; on loopback it is opt-in (--auth)
    if args.auth and args.insecure_no_auth:
        raise UsageError("--auth and --insecure-no-auth exclude each other")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: expected at least 1 worker, got {args.workers}")
    auth = None
    if args.auth or not (is_loopback(args.host) or args.insecure_no_auth):
        try:
            auth = ServerAuth.for_server(args.auth_dir, args.admin_password_file)
        except ServerError as err:
            raise UsageError(str(err)) from None
    elif not is_loopback(args.host):
        print(
            f"mp3rl server: warning: --insecure-no-auth: anyone who reaches {args.host}:{args.port} can read, "
            "change and delete every run",
            file=sys.stderr,
            flush=True,
        )
    return serve(
        args.backend_store_uri,
        args.postgres_dir,
        args.artifacts_destination,
        args.host,
        args.port,
        args.postgres_port,
        auth=auth,
        workers=args.workers,
    )


def cmd_render(rest: list[str]) -> int:
    from mp3rl.platform.render import main as render_main

    return render_main(rest)


def cmd_report(args: argparse.Namespace, rest: list[str]) -> int:
    import os

    from mp3rl.platform.tracking_server import credentials_problem

    # an authenticated tracking server without (right) credentials: one line before any query
    uri_flag = argparse.ArgumentParser(add_help=False)
    uri_flag.add_argument("--tracking-uri", default=None)
    uri = uri_flag.parse_known_args(rest)[0].tracking_uri or os.environ.get("MLFLOW_TRACKING_URI")
    problem = credentials_problem(uri) if uri else None
    if problem is not None:
        return _fail_input(f"tracking_uri: {problem}")
    report = importlib.import_module("mp3rl.analysis.report_cli")
    return int(report.main(rest) or 0)


def cmd_bench(args: argparse.Namespace, rest: list[str]) -> int:
    """Run one benchmark (its own exit status) or ``all`` of them but the tools ``paired`` and ``peer`` (1 if any
    failed, after the rest ran); ``--write PAGE`` also records their output in PAGE (platform/bench/page.py). The
    arguments after the name go to the benchmark (``mp3rl bench NAME --help``: the benchmark's help)."""
    from mp3rl.platform.bench import page

    return page.run(args.name, list(getattr(args, "args", [])) + list(rest), BENCHMARKS)


def cmd_demo(args: argparse.Namespace) -> int:
    from mp3rl.platform.sweep_spec import load_sweep_file
    from mp3rl.platform.tune_sweep import exit_code, run_sweep, summary_line

    sweep = load_sweep_file(sweep_file(args.file))
    summary = run_sweep(sweep)
    print(summary_line(sweep.spec.name, summary, len(sweep.trials)))
    report = importlib.import_module("mp3rl.analysis.report_cli")
    report_args = [sweep.spec.name, "--metric", args.metric]
    if sweep.spec.tracking_uri:
        report_args += ["--tracking-uri", sweep.spec.tracking_uri]
    code = int(report.main(report_args) or 0)
    return code or exit_code(summary)


# ------------------------------------------------------------------------------------------------------ parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mp3rl", description="MP3 experiment platform: sweeps on Ray Tune, MLflow tracking, rliable reports."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "validate",
        help="check a sweep file (nothing runs, nothing is written)",
        description="Check a sweep file completely; print its trials and total env steps.",
    )
    p.add_argument(
        "file",
        help="sweep YAML file (a path, or the name of a shipped one: demo.yaml, "
        "box_pushing_dense.yaml, small/metaworld5.yaml, ...)",
    )

    p = sub.add_parser(
        "sweep",
        help="run a sweep file under Ray Tune",
        description="Run every trial of a sweep (Ray Tune; RAY_ADDRESS selects a cluster); MLflow "
        "experiment = sweep name.",
    )
    p.add_argument(
        "file",
        help="sweep YAML file (a path, or the name of a shipped one: demo.yaml, "
        "box_pushing_dense.yaml, small/metaworld5.yaml, ...)",
    )

    p = sub.add_parser(
        "train",
        help="run one trial without a sweep file",
        description="One trial in this process (no Tune): e.g. mp3rl train --algorithm mp3-bb "
        "--task mp3rl/Reacher5dSparse-v0 --seed 0 --env-steps 200000",
    )
    p.add_argument("--algorithm", required=True, help="preset name (see algorithms/registry.py)")
    p.add_argument("--task", required=True, help="env id (see mp3rl envs)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--env-steps", type=int, required=True, help="training budget in env steps")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a preset key (value parsed as YAML); repeatable",
    )
    p.add_argument(
        "--name",
        default=None,
        help="MLflow experiment name (default train-<algorithm>-<task>-seed<seed>"
        "[-set<hash of --set>]); the same command run again continues its unfinished run from its "
        "newest checkpoint",
    )
    p.add_argument("--rollout-actors", type=int, default=1)
    p.add_argument("--envs-per-actor", type=int, default=8)
    p.add_argument("--cpus-per-actor", type=float, default=1.0)
    p.add_argument("--learner-cpus", type=float, default=1.0)
    p.add_argument("--eval-every", type=int, default=1, help="evaluate every N iterations")
    p.add_argument("--eval-episodes", type=int, default=10)
    p.add_argument(
        "--no-video",
        action="store_true",
        help="no evaluation video at the end of the trial (the sweep key evaluation.video: false)",
    )
    p.add_argument("--checkpoint-every", type=int, default=5, help="checkpoint every N iterations")
    p.add_argument("--tracking-uri", default=None)
    p.add_argument("--storage-path", default="runs", help="checkpoint folder root (default runs/)")

    p = sub.add_parser(
        "resume",
        help="finish a sweep whose driver died",
        description="Tuner.restore the sweep NAME: unfinished trials continue from their last "
        "checkpoints, finished ones are not rerun.",
    )
    p.add_argument("name", help="sweep name (its folder under --storage-path)")
    p.add_argument("--storage-path", default="runs")

    p = sub.add_parser(
        "reproduce",
        help="rerun one run from its MLflow record and compare",
        description="Rebuild run RUN_ID's trial from its record (sweep file artifact, trial id), rerun it into a "
        "scratch store and print 'identical' or the first metric and env step that differ, with the resolved-config "
        "keys and provenance fields that differ between the record and this machine. Exit status 0 identical, "
        "1 differs.",
    )
    p.add_argument("run_id", metavar="RUN_ID")
    p.add_argument("--until", type=int, default=None, metavar="STEP", help="compare up to this env step only")
    p.add_argument("--tracking-uri", default=None, help="the store holding RUN_ID (default as mp3rl report)")

    p = sub.add_parser(
        "envs",
        help="list env ids",
        description="List the registered env ids: step-based and MP "
        "variants (<Task>-ProDMP/-ProMP/-DMP-vN black-box, <Task>-ProDMPReplan-vN the task's default "
        "k), each usable with gymnasium.make after `import mp3rl.envs`.",
    )
    p.add_argument("--group", default=None, help="only this group (paper, metaworld, test)")
    p.add_argument(
        "--kind", default="all", choices=["all", "step", "mp"], help="step-based ids, MP variant ids, or all (default)"
    )

    p = sub.add_parser(
        "ui",
        help="MLflow UI on 127.0.0.1, with a link per sweep to its learning curves and runs table",
        description="Start the MLflow UI on 127.0.0.1 in its own process group; Ctrl-C stops it. Prints per sweep "
        "the link to its chart view (eval curves over env_steps, one line per label) and to its runs table (label, "
        "task, seed, env_steps, eval metrics), written as the experiment's view mlflow.sharedViewState.mp3rl.",
    )
    p.add_argument("sweep", nargs="?", default=None, metavar="SWEEP", help="only this sweep (default: every sweep)")
    p.add_argument("--open", action="store_true", help="open the (first) sweep's chart link in the browser")
    p.add_argument("--port", type=int, default=5000)
    p.add_argument(
        "--host", default="127.0.0.1", help="loopback bind address: localhost, 127.x.x.x or ::1 (default 127.0.0.1)"
    )
    p.add_argument("--tracking-uri", default=None)

    p = sub.add_parser(
        "server",
        help="MLflow tracking server on PostgreSQL (for sweeps on a cluster)",
        description="Start an MLflow tracking server (--workers worker processes, own process group) on a PostgreSQL "
        "database, serving artifacts to every node; Ctrl-C stops it (and the database it started). "
        "Sweeps use it with tracking_uri: http://HOST:PORT.",
    )
    p.add_argument(
        "--backend-store-uri",
        default=None,
        help="database URI, e.g. postgresql+psycopg2://user@dbhost/mlflow (default: a PostgreSQL cluster "
        "of its own in --postgres-dir on 127.0.0.1)",
    )
    p.add_argument(
        "--postgres-dir",
        default="mlflow-postgres",
        help="folder of the PostgreSQL cluster started when no --backend-store-uri is given (kept: the "
        "runs survive a restart; default mlflow-postgres/)",
    )
    p.add_argument("--postgres-port", type=int, default=None, help="its port on 127.0.0.1 (default: a free one)")
    p.add_argument(
        "--artifacts-destination",
        default="mlflow-artifacts",
        help="folder where the server stores artifacts; clients up- and download through the server "
        "(default mlflow-artifacts/)",
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="bind address (default 127.0.0.1; give this machine's address or 0.0.0.0 for a cluster: "
        "authentication is then on)",
    )
    p.add_argument("--port", type=int, default=5000)
    p.add_argument(
        "--admin-password-file",
        default=None,
        help="file whose first line is the admin password, for the first start with authentication (else "
        "$MLFLOW_AUTH_ADMIN_PASSWORD; admin name $MLFLOW_AUTH_ADMIN_USERNAME, default admin)",
    )
    p.add_argument(
        "--auth-dir",
        default="mlflow-auth",
        help="folder of MLflow's user store and auth settings (kept: users survive a restart; default mlflow-auth/)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="server worker processes, each with a database pool of 40 + 10 connections (default: one per CPU core, "
        "fewer where memory is short, at most 8; printed at start)",
    )
    p.add_argument("--auth", action="store_true", help="authentication on a loopback address too")
    p.add_argument(
        "--insecure-no-auth",
        action="store_true",
        help="serve a non-loopback address without authentication (anyone reaching it can change every run)",
    )

    sub.add_parser(
        "render",
        help="video of a trained policy (mp3rl render --help)",
        add_help=False,
        description="mp3rl render RUN_ID_OR_CHECKPOINT [--episodes N] [--out FILE]: deterministic "
        "evaluation episodes to MP4 / GIF; see `mp3rl render --help`.",
    )
    sub.add_parser(
        "estimate",
        help="measure what a sweep costs: a short calibration trial per variant (mp3rl estimate --help)",
        add_help=False,
        description="mp3rl estimate FILE [--cpus N] [--iterations N]: see `mp3rl estimate --help`.",
    )
    sub.add_parser(
        "results",
        help="run sweeps/small/ and write docs/results.md (mp3rl results --help; from a source checkout)",
        add_help=False,
        description="See `mp3rl results --help`.",
    )
    sub.add_parser(
        "report",
        help="rliable report of sweeps (mp3rl report --help)",
        add_help=False,
        description="See `mp3rl report --help`.",
    )

    p = sub.add_parser(
        "bench",
        help="run a benchmark",
        description="Benchmarks: " + ", ".join(BENCHMARKS) + ", all. Extra arguments go to the benchmark; "
        "--write PAGE also records the output as the benchmark's section of a Markdown page (docs/benchmarks.md).",
    )
    p.add_argument("name", choices=[*BENCHMARKS, "all"])
    p.add_argument("args", nargs=argparse.REMAINDER, help="arguments of the benchmark (NAME --help lists them)")

    p = sub.add_parser(
        "demo",
        help="the demo: sweeps/demo.yaml, then its report",
        description="Run sweeps/demo.yaml (MP3-BB vs PPO on sparse Reacher5d) and write its report.",
    )
    p.add_argument("--file", default=str(DEMO_SWEEP), help="sweep file (default sweeps/demo.yaml)")
    p.add_argument(
        "--metric",
        default="eval/return",
        help="metric of the report (default eval/return: the 5D reacher has no success rule)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    from mp3rl.platform import provenance

    provenance.set_command_line(argv)
    if argv and argv[0] == "report":
        return cmd_report(argparse.Namespace(), argv[1:])
    if argv and argv[0] == "render":
        return cmd_render(argv[1:])
    if argv and argv[0] == "estimate":
        return int(importlib.import_module("mp3rl.platform.estimate").main(argv[1:]) or 0)
    if argv and argv[0] == "results":
        return int(importlib.import_module("mp3rl.platform.results").main(argv[1:]) or 0)
    parser = build_parser()
    if argv and argv[0] == "bench":
        args, rest = parser.parse_known_args(argv)
    else:
        try:
            args, rest = parser.parse_args(argv), []
        except SystemExit as exc:
            return int(exc.code or 0)
    from mp3rl.platform.sweep_spec import SweepError

    commands = {
        "validate": cmd_validate,
        "sweep": cmd_sweep,
        "train": cmd_train,
        "resume": cmd_resume,
        "reproduce": cmd_reproduce,
        "envs": cmd_envs,
        "ui": cmd_ui,
        "demo": cmd_demo,
        "server": cmd_server,
    }
    try:
        if args.command == "bench":
            return cmd_bench(args, rest)
        return commands[args.command](args)
    except SweepError as err:
        where = getattr(args, "file", None) or getattr(args, "name", None)
        return _fail_input(f"{where}: {err}" if where else str(err))
    except UsageError as err:
        return _fail_input(str(err))


if __name__ == "__main__":
    sys.exit(main())
