"""``mp3rl bench paired``: one benchmark, run alternately on a base revision and on the current tree, figure by figure.

Usage (from a source checkout; the current tree is this checkout's working tree, uncommitted changes included)::

    mp3rl bench paired --base a049e26 -- rollout --step-only --step-rounds 3
    mp3rl bench paired --base HEAD~3 --repeats 5 -- primitives --batches 1 64 --no-wrapper
    mp3rl bench paired --base a049e26 --order abba --repeats 4 -- primitives --batches 1 --seconds 0.05 --rounds 1
    mp3rl bench paired --base a049e26 --base-module old -- rollout --step-only --step-rounds 3

What it does:

1. ``git worktree add --detach`` of ``--base`` into a temporary folder (removed at the end);
2. two namespace folders like the Makefile's build/typecheck: ``mp3rl/envs -> <tree>/envs`` (and ``algorithms``,
   ``platform``, ``analysis``, ``sweeps``), one for the base worktree and one for the current tree, and a third that
   holds only ``mp3rl/platform/bench -> <current tree>/platform/bench``;
3. runs the benchmark ``--repeats`` times on each side, alternating (base, current, base, current, ...; ``--order
   abba``: base, current, current, base, ...), each run a fresh ``python`` with ``PYTHONPATH`` = the bench folder,
   then that side's namespace folder, and the editable install's import hooks removed (so ``mp3rl.*`` resolves to
   that side only). By default both sides run the
   *current* benchmark module (a benchmark is tooling: the new module measuring the old library code is the
   cleanest pairing). Where the current module does not import at the base revision, ``--base-module old`` runs
   the benchmark's module as it was before the move to platform/bench/ (``OLD_MODULES``), or ``--base-module
   mp3rl.x.y`` any module, from the base tree alone;
4. reads each run's figures: the lines ``FIGURE <name> <value> <unit>`` every benchmark prints for its headline
   figures; for output without them (an old module) the benchmark's regexes in ``LEGACY_FIGURES``;
5. prints per figure: the median of the base runs, the median of the current runs, their ratio current / base,
   and whether the current median lies within the spread (min..max) of the base runs.

On a shared, loaded machine one figure varies by 20-30 % from run to run: use ``--order abba`` and more
``--repeats``, and trust the ratios a benchmark takes within one process (``rollout.step.worker_over_bare``,
``envs.*_over_replayed_step``) more than absolute rates.

Exit status: 0 when every run succeeded, 1 when one failed (its output's tail is printed), 2 for bad input.

Caveat: processes a benchmark starts itself (Ray workers, multiprocessing's spawn) re-run the editable install's
import hook; they still see their side's modules first on ``PYTHONPATH``, and only a module missing on that side
would come from the installed tree.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

FOLDERS = ("envs", "algorithms", "platform", "analysis", "sweeps")
FIGURE_LINE = re.compile(r"^FIGURE\s+(\S+)\s+(\S+)\s+(\S+)\s*$")

# Where each benchmark lived before the move to platform/bench/ (revisions up to a049e26).
OLD_MODULES = {
    "primitives": "mp3rl.envs.primitives.bench",
    "projections": "mp3rl.algorithms.projections.bench",
    "envs": "mp3rl.envs.tasks.bench",
    "metaworld": "mp3rl.envs.bench_metaworld",
    "rollout": "mp3rl.platform.bench_rollout",
    "analysis": "mp3rl.analysis.bench",
    "sweep-overhead": "mp3rl.platform.bench_sweep",
}

_NUM = r"([-+]?[0-9][0-9,]*\.?[0-9]*(?:[eE][-+]?[0-9]+)?)"
# For output without FIGURE lines: (figure name, unit, regex with one group: the value), per benchmark. The names are
# those the current modules print, so old and new runs pair up.
LEGACY_FIGURES: dict[str, list[tuple[str, str, str]]] = {
    "rollout": [
        ("rollout.step.bare_steps_per_s", "steps/s", r"bare env loop \(random in-bound actions\):\s+" + _NUM),
        ("rollout.step.worker_steps_per_s", "steps/s", r"RolloutWorker\.sample \(policy included\)\s+:\s+" + _NUM),
        ("rollout.step.worker_over_bare", "ratio", r"RolloutWorker\.sample .*ratio " + _NUM),
    ],
    "primitives": [
        (f"primitives.k{k}.wrapper_us_per_step", "us", rf"segment wrapper overhead .*k={k}: " + _NUM)
        for k in (1, 5, 25, 100)
    ],
}


@dataclass
class Side:
    """One side of the pairing: its tree, the module it runs and its PYTHONPATH."""

    label: str
    tree: Path
    module: str
    pythonpath: list[Path]
    figures: dict[str, list[float]] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)


def parse_figures(output: str, legacy: list[tuple[str, str, str]] | None = None) -> dict[str, tuple[float, str]]:
    """``{name: (value, unit)}`` of the ``FIGURE <name> <value> <unit>`` lines of ``output``; when there are none,
    of the ``legacy`` regexes ((name, unit, pattern with the value as group 1), first match each). A name printed
    twice keeps the last value."""
    found: dict[str, tuple[float, str]] = {}
    for line in output.splitlines():
        match = FIGURE_LINE.match(line.strip())
        if match:
            found[match.group(1)] = (float(match.group(2)), match.group(3))
    if found or not legacy:
        return found
    for name, unit, pattern in legacy:
        hit = re.search(pattern, output, flags=re.MULTILINE)
        if hit:
            found[name] = (float(hit.group(1).replace(",", "")), unit)
    return found


def namespace_folder(tree: Path, where: Path) -> Path:
    """``where/mp3rl/<folder> -> tree/<folder>`` for each of ``FOLDERS`` that ``tree`` has; returns ``where``."""
    (where / "mp3rl").mkdir(parents=True, exist_ok=True)
    for name in FOLDERS:
        if (tree / name).is_dir():
            (where / "mp3rl" / name).symlink_to((tree / name).resolve(), target_is_directory=True)
    return where


def bench_folder(tree: Path, where: Path) -> Path:
    """``where/mp3rl/platform/bench -> tree/platform/bench`` (the benchmark modules alone); returns ``where``."""
    (where / "mp3rl" / "platform").mkdir(parents=True, exist_ok=True)
    (where / "mp3rl" / "platform" / "bench").symlink_to((tree / "platform" / "bench").resolve())
    return where


# Runs one benchmark module's main(argv) with the editable install's import hooks removed, so that mp3rl.* comes
# from PYTHONPATH alone; exits with main's status.
LAUNCHER = r"""
import importlib, sys
sys.meta_path[:] = [f for f in sys.meta_path if "__editable__" not in getattr(f, "__module__", "")]
sys.path_hooks[:] = [h for h in sys.path_hooks if "__editable__" not in getattr(h, "__module__", "")]
sys.path[:] = [p for p in sys.path if "__editable__" not in p]
sys.path_importer_cache.clear()
module, argv = sys.argv[1], sys.argv[2:]
sys.argv = [module, *argv]
code = importlib.import_module(module).main(argv)
sys.exit(int(code or 0))
"""


def run_once(side: Side, argv: list[str], python: str, cwd: Path, timeout: float | None) -> tuple[int, str]:
    """(exit status, stdout + stderr) of one run of ``side``'s module with ``argv``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(str(p) for p in side.pythonpath)
    proc = subprocess.run(
        [python, "-c", LAUNCHER, side.module, *argv],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    return proc.returncode, proc.stdout + proc.stderr


def git(root: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=root, check=True, capture_output=True, text=True).stdout.strip()


def run_paired(
    root: Path,
    base: str,
    module: str,
    argv: list[str],
    repeats: int = 3,
    base_module: str | None = None,
    legacy: list[tuple[str, str, str]] | None = None,
    python: str = sys.executable,
    timeout: float | None = None,
    log=print,
    order: str = "abab",
) -> tuple[Side, Side]:
    """Run ``module`` (a module of ``root/platform/bench``) ``repeats`` times on the base revision ``base`` and on
    the working tree ``root``, alternating; returns the (base, current) sides with their figures per run.

    ``base_module``: the module the base side runs from the base tree alone (default: ``module`` of the current
    tree on the base library code). ``order``: ``"abab"`` (base first in every pair) or ``"abba"`` (the side that
    starts alternates, so a drift of the machine's load favours neither). Raises ``RuntimeError`` (with the
    output's tail) when a run fails.
    """
    if order not in ("abab", "abba"):
        raise ValueError(f"order must be 'abab' or 'abba', got {order!r}")
    root = root.resolve()
    sha = git(root, "rev-parse", "--verify", f"{base}^{{commit}}")
    tmp = Path(tempfile.mkdtemp(prefix="mp3rl-paired-"))
    worktree = tmp / "base"
    try:
        git(root, "worktree", "add", "--detach", str(worktree), sha)
        benches = bench_folder(root, tmp / "bench")
        ns_base = namespace_folder(worktree, tmp / "ns-base")
        base_path = [ns_base] if base_module else [benches, ns_base]
        base_side = Side(f"base {sha[:8]}", worktree, base_module or module, base_path)
        current = Side("current", root, module, [benches, namespace_folder(root, tmp / "ns-current")])
        cwd = tmp / "cwd"
        cwd.mkdir()
        log(f"paired: {module} {' '.join(argv)}; base {sha[:12]} ({base_side.module}) vs the working tree, {repeats}x")
        for i in range(repeats):
            pair = (current, base_side) if order == "abba" and i % 2 else (base_side, current)
            for side in pair:
                code, output = run_once(side, argv, python, cwd, timeout)
                if code != 0:
                    tail = "\n".join(output.splitlines()[-30:])
                    if side is base_side and not base_module and "No module named 'mp3rl." in output:
                        tail += "\n(the current benchmark imports a module the base revision lacks: --base-module old)"
                    raise RuntimeError(f"{side.label} run {i + 1} of {side.module} exited {code}:\n{tail}")
                figures = parse_figures(output, legacy)
                if not figures:
                    tail = "\n".join(output.splitlines()[-30:])
                    raise RuntimeError(f"{side.label} run {i + 1}: no FIGURE lines in the output:\n{tail}")
                for name, (value, unit) in figures.items():
                    side.figures.setdefault(name, []).append(value)
                    side.units[name] = unit
                log(f"  run {i + 1} {side.label}: {len(figures)} figures")
        return base_side, current
    finally:
        subprocess.run(["git", "worktree", "remove", "--force", str(worktree)], cwd=root, capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
        subprocess.run(["git", "worktree", "prune"], cwd=root, capture_output=True)


def comparison(base: Side, current: Side) -> list[dict]:
    """Per figure both sides have: name, unit, base / current medians, ratio current / base, the base runs'
    min and max, and ``within`` (the current median lies in the base runs' min..max)."""
    rows = []
    for name in base.figures:
        if name not in current.figures:
            continue
        b, c = base.figures[name], current.figures[name]
        mb, mc = statistics.median(b), statistics.median(c)
        rows.append(
            {
                "name": name,
                "unit": current.units[name],
                "base": mb,
                "current": mc,
                "ratio": mc / mb if mb else float("nan"),
                "base_min": min(b),
                "base_max": max(b),
                "within": min(b) <= mc <= max(b),
            }
        )
    return rows


def format_table(rows: list[dict]) -> str:
    width = max([len(r["name"]) for r in rows] + [6])
    lines = [
        f"{'figure':{width}s} {'unit':>8s} {'base':>12s} {'current':>12s} {'cur/base':>8s}  {'base min..max':>25s}  "
        "current median"
    ]
    for r in rows:
        spread = f"{r['base_min']:.4g}..{r['base_max']:.4g}"
        where = "within" if r["within"] else ("above" if r["current"] > r["base_max"] else "below")
        lines.append(
            f"{r['name']:{width}s} {r['unit']:>8s} {r['base']:12.5g} {r['current']:12.5g} {r['ratio']:8.3f}  "
            f"{spread:>25s}  {where} the base spread"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from mp3rl.platform.cli import BENCHMARKS

    parser = argparse.ArgumentParser(
        prog="mp3rl bench paired",
        description=__doc__.split("\n\n")[0],
        epilog="Everything after -- is the benchmark's name and its arguments.",
    )
    parser.add_argument("--base", required=True, help="base revision (anything git rev-parse takes)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per side, alternating (default 3)")
    parser.add_argument(
        "--base-module",
        default=None,
        help="module the base side runs from the base tree alone: 'old' (the path before platform/bench/) or a "
        "dotted name (default: the current benchmark module on the base library code)",
    )
    parser.add_argument("--timeout", type=float, default=None, help="seconds per run (default: none)")
    parser.add_argument(
        "--order",
        choices=("abab", "abba"),
        default="abab",
        help="abab: base first in every pair (default); abba: the first side alternates (against load drift)",
    )
    parser.add_argument("bench", nargs=argparse.REMAINDER, help="-- NAME [ARGS...]")
    args = parser.parse_args(argv)
    rest = args.bench[1:] if args.bench[:1] == ["--"] else args.bench
    names = [n for n in BENCHMARKS if n != "paired"]
    if not rest or rest[0] not in names:
        parser.error(f"after --: a benchmark name, one of {', '.join(names)}; got {rest[:1] or 'nothing'}")
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    name, bench_argv = rest[0], rest[1:]
    base_module = OLD_MODULES[name] if args.base_module == "old" else args.base_module
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        parser.error(f"{root} is not a git checkout: mp3rl bench paired needs the source tree")
    try:
        git(root, "rev-parse", "--verify", f"{args.base}^{{commit}}")
    except subprocess.CalledProcessError:
        parser.error(f"--base: {args.base!r} is not a revision of {root}")
    try:
        base, current = run_paired(
            root,
            args.base,
            BENCHMARKS[name],
            bench_argv,
            args.repeats,
            base_module,
            LEGACY_FIGURES.get(name),
            timeout=args.timeout,
            order=args.order,
        )
    except RuntimeError as err:
        print(f"mp3rl bench paired: {err}", file=sys.stderr)
        return 1
    rows = comparison(base, current)
    print(format_table(rows))
    missing = sorted(set(base.figures) ^ set(current.figures))
    if missing:
        print("figures of one side only: " + ", ".join(missing))
    return 0


if __name__ == "__main__":
    sys.exit(main())
