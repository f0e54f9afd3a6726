"""``mp3rl report``: one HTML page with the paper's figures (PNG and SVG) and tables (CSV) for one or more sweeps.

The command line: flags checked before anything is loaded or written, the runs loaded, the page written
(:func:`mp3rl.analysis.report.write_report`), warnings when one comparison mixes commits, dirty trees or library
versions, and the elapsed time and ETA of a sweep still running.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mp3rl.analysis.alignment import DEFAULT_GRID_POINTS
from mp3rl.analysis.eta import running_sweep_lines
from mp3rl.analysis.loading import AnalysisInputError, load_runs, logged_metric_names
from mp3rl.analysis.metrics import (
    DEFAULT_CONFIDENCE,
    DEFAULT_REPS,
)
from mp3rl.analysis.provenance import mixing_warnings
from mp3rl.analysis.report import write_report, write_tables
from mp3rl.analysis.report_tables import DEFAULT_METRIC, DEFAULT_POI_REPS, file_slug


def _parse_pair(text: str) -> tuple[str, str]:
    x, sep, y = text.partition(":")
    if not sep or not x or not y:
        raise argparse.ArgumentTypeError(f"--compare: expected X:Y (two labels), got {text!r}")
    return x, y


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mp3rl report", description=__doc__.splitlines()[0])
    parser.add_argument("sweeps", nargs="+", metavar="SWEEP", help="sweep names (= MLflow experiment names)")
    parser.add_argument("--metric", default=DEFAULT_METRIC, help=f"metric to report (default {DEFAULT_METRIC})")
    parser.add_argument("--out", default=None, help="output folder (default reports/<sweeps joined by +>)")
    parser.add_argument(
        "--tracking-uri",
        default=None,
        help="MLflow tracking URI (default $MLFLOW_TRACKING_URI, else sqlite:///mlflow.db)",
    )
    parser.add_argument("--reps", type=int, default=DEFAULT_REPS, help=f"bootstrap replications ({DEFAULT_REPS})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap (0)")
    parser.add_argument("--confidence", type=float, default=DEFAULT_CONFIDENCE, help="CI size (0.95)")
    parser.add_argument(
        "--grid-points",
        type=int,
        default=DEFAULT_GRID_POINTS,
        help=f"env-step grid points of the learning curves ({DEFAULT_GRID_POINTS})",
    )
    parser.add_argument(
        "--compare",
        type=_parse_pair,
        action="append",
        default=None,
        metavar="X:Y",
        help="label pair for the probability of improvement (repeatable; default: best label by "
        "final IQM against every other, per experiment)",
    )
    parser.add_argument(
        "--y-scale",
        choices=["auto", "linear", "symlog"],
        default="auto",
        help="y axis of the learning curves: auto (symlog when the labels' values differ by 30x or more), "
        "linear or symlog",
    )
    parser.add_argument(
        "--at-steps",
        type=int,
        default=None,
        metavar="N",
        help="take every run's final score as of N env steps (default: per experiment, the smallest budget of "
        "its finished runs, so that labels whose iterations overshoot the budget by different amounts are "
        "compared at the same env steps)",
    )
    parser.add_argument(
        "--tables-only",
        action="store_true",
        help="write the tables (CSV) alone, without the figures and the page: the same numbers, for a check",
    )
    parser.add_argument(
        "--poi-reps",
        type=int,
        default=DEFAULT_POI_REPS,
        help=f"bootstrap replications of the probability of improvement ({DEFAULT_POI_REPS}; each "
        "costs one Mann-Whitney test per task)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """``mp3rl report SWEEP [SWEEP...] --metric M --out DIR [--tracking-uri URI] [--reps N] [--seed S]``.

    argv: the arguments after ``report``. Returns 0 on success, 2 on bad input (unknown sweep, metric or label,
    bad flag), in which case nothing is written.
    """
    import matplotlib

    matplotlib.use("Agg")
    parser = _parser()
    try:
        args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exit_:
        return int(exit_.code or 0)

    def fail(message: str) -> int:
        print(f"mp3rl report: error: {message}", file=sys.stderr)
        return 2

    if args.reps < 1:
        return fail(f"--reps: must be >= 1, got {args.reps}")
    if not 0.0 < args.confidence < 1.0:
        return fail(f"--confidence: must lie in (0, 1), got {args.confidence}")
    if args.poi_reps < 1:
        return fail(f"--poi-reps: must be >= 1, got {args.poi_reps}")
    if args.grid_points < 1:
        return fail(f"--grid-points: must be >= 1, got {args.grid_points}")
    if args.at_steps is not None and args.at_steps < 1:
        return fail(f"--at-steps: must be >= 1, got {args.at_steps}")
    try:
        data = load_runs(args.sweeps, [args.metric], tracking_uri=args.tracking_uri)
        if data.history.empty:
            logged = logged_metric_names(args.tracking_uri, args.sweeps)
            if logged and args.metric not in logged:
                return fail(f"--metric: no run of {args.sweeps} logged {args.metric!r}; logged metrics: {logged}")
    except AnalysisInputError as error:
        return fail(str(error))
    if args.compare:
        labels = sorted(data.runs["label"].dropna().unique())
        unknown = sorted({label for pair in args.compare for label in pair if label not in labels})
        if unknown:
            return fail(f"--compare: unknown labels {unknown}; labels in the sweeps: {labels}")
    out = Path(args.out) if args.out else Path("reports") / "+".join(file_slug(s) for s in args.sweeps)
    options = {
        "reps": args.reps,
        "seed": args.seed,
        "confidence": args.confidence,
        "grid_points": args.grid_points,
        "compare": args.compare,
        "poi_reps": args.poi_reps,
        "at_steps": args.at_steps,
    }
    if args.tables_only:
        write_tables(data, out, args.metric, **options)
        print(f"mp3rl report: wrote the tables to {out}{' (partial sweep)' if data.partial else ''}")
        return 0
    index = write_report(
        data, out, args.metric, videos=True, tracking_uri=args.tracking_uri, y_scale=args.y_scale, **options
    )
    print(f"mp3rl report: wrote {index}{' (partial sweep)' if data.partial else ''}")
    for line in mixing_warnings(data.runs):
        print(f"mp3rl report: warning: {line}", file=sys.stderr)
    for line in running_sweep_lines(args.tracking_uri, args.sweeps):  # elapsed and ETA of a sweep still running
        print(f"mp3rl report: {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
