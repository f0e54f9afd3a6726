"""``mp3rl results`` (``make results``): run the laptop-scale sweeps of ``sweeps/small/`` and write ``docs/results.md``.

For every experiment of :data:`EXPERIMENTS` (a sweep file, the metric it is judged on, the paper's claim and the
ordering the paper reports), in order:

1. If ``docs/results/<sweep>/summary.json`` says the sweep completed, nothing is run (finished sweeps are not rerun;
   the committed record is the result). Otherwise ``mp3rl sweep FILE`` runs in the work folder (default
   ``.results/``: its ``mlflow.db`` and ``runs/`` are not committed); a sweep that ran there before continues from
   its Tune state and checkpoints, so an interrupted ``make results`` resumes where it stopped.
2. ``mp3rl report`` writes the full report to ``<work folder>/reports/<sweep>/``; its learning-curve figure, the
   ``final_metrics.csv`` (IQM with 95% stratified-bootstrap CIs), ``final_per_task.csv`` and ``curves.csv`` are
   copied to ``docs/results/<sweep>/``, beside the raw record of every run (:mod:`.results_record`:
   ``runs.parquet``, ``history.parquet``) and a ``summary.json`` (wall time, machine, the runs' commits, whether
   any was resumed, completion; optional ``wall_note`` and ``notes``, written by hand, go on the page with it).
3. ``docs/results.md`` is written from every summary present: per experiment its provenance, the figure, the IQM
   table, the paper's claim and one verdict per claimed pair (:func:`verdict`), and the command that reruns it.

An experiment may name ``also_metrics`` (box pushing: the return, since the success rate of every method is 0 at
laptop scale): step 2 also reports each of them into ``docs/results/<sweep>/<metric slug>/`` (figure and
``final_metrics.csv``); the page shows them below the main metric, with the same verdicts.

``--only NAME`` restricts the run to some experiments. ``--no-run`` runs nothing: it recomputes step 2 of every
section that has a raw record from the record alone (no MLflow store needed) and rewrites the page. ``--check``
recomputes them the same way in a scratch folder (the tables alone: ``mp3rl report --tables-only``, no figures)
and fails on any table line or page line that differs from the committed one, or on a section without a record.
``--recheck`` reruns, for every section made on another commit than this tree's, its first run from the record
(``mp3rl reproduce``) and puts the outcome on the page: identical, or the first env step and metric that differ.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mp3rl.analysis import run_schema as schema

REPO = Path(__file__).resolve().parent.parent
SMALL_SWEEPS = REPO / "sweeps" / "small"


@dataclass(frozen=True)
class Experiment:
    """One entry of the results page.

    sweep_file: file name under ``sweeps/small/``; its ``name`` is the MLflow experiment and the docs folder.
    title: heading of the section.
    metric: the metric the ordering is judged on (the final value of each run; higher is better).
    claim: the paper's statement for the same comparison (figure and words).
    claims: ``(better, worse)`` label pairs the paper reports; empty where it claims no ordering (the page then
        compares the best label with the runner-up).
    extra_sweeps: sweep files whose runs enter the same report (e.g. SAC at its own, smaller budget).
    also_metrics: further metrics reported (figure, IQM table, verdicts) below the main one.
    main_alone: also report the main sweep file's runs alone (figure, IQM table, verdicts): where an extra sweep
        has a smaller budget, the comparison of all labels is at that budget, and this one at the main file's.
    lower_is_better: the metrics (of ``metric`` and ``also_metrics``) that are costs: the claims' first label is
        then the one with the lower value.
    ablation: the runs form a k x N grid (Figure 7: ``grid: {replan_every, num_basis}``) and no main table: the
        section shows the report's heat map and grid table (median and standard deviation over seeds per cell)
        and :func:`ablation_verdict` instead of IQM tables.
    """

    sweep_file: str
    title: str
    metric: str
    claim: str
    claims: tuple[tuple[str, str], ...]
    extra_sweeps: tuple[str, ...] = ()
    also_metrics: tuple[str, ...] = ()
    main_alone: bool = False
    lower_is_better: tuple[str, ...] = ()
    ablation: bool = False


#: the folder of a section's report of its main sweep alone (:attr:`Experiment.main_alone`)
ALONE = "main-file-alone"


def metric_slug(metric: str) -> str:
    """Folder name of a further metric's outputs: ``eval/return`` -> ``eval_return``."""
    return metric.replace("/", "_")


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment(
        "reacher5d_dense.yaml",
        "5D reacher, dense reward (Figure 3a)",
        schema.EVAL_RETURN,
        "Figure 3a: on the dense reacher the step-based methods (PPO, TRPL, SAC) reach returns comparable to "
        'MP3-BB ("SRL algorithms demonstrate competitive performance in dense rewards"); no ordering claimed.',
        (),
        extra_sweeps=("reacher5d_dense_sac.yaml",),
        main_alone=True,
    ),
    Experiment(
        "reacher5d_sparse.yaml",
        "5D reacher, sparse reward (Figure 3b)",
        schema.EVAL_RETURN,
        "Figure 3b: with the sparse reward MP3-BB outperforms every step-based method (PPO, TRPL, SAC), "
        "whose performance degrades substantially.",
        (("MP3-BB", "PPO"), ("MP3-BB", "TRPL"), ("MP3-BB", "SAC")),
        extra_sweeps=("reacher5d_sparse_sac.yaml",),
        main_alone=True,
    ),
    Experiment(
        "point_reach_goal_switch.yaml",
        "Goal switching, point mass (the replanning claim)",
        schema.EVAL_RETURN,  # return = -sum_t ||p_t - g_t||; success (< 0.05 m at the end) stays ~0 at this budget
        "Section 5 / Figure 4: when the goal changes during the episode, replanning (MP3) succeeds where "
        "the black-box policy (MP3-BB), committed to its first plan, cannot.",
        (("MP3", "MP3-BB"),),
    ),
    Experiment(
        "box_pushing_dense.yaml",
        "Box pushing, dense reward (Figure 3c)",
        schema.EVAL_SUCCESS_RATE,
        "Figure 3c: MP3 and MP3-BB reach high success on dense box pushing, replanning with the better asymptote "
        "(section 5); step-based PPO stays far below.",
        (("MP3", "MP3-BB"), ("MP3-BB", "PPO")),
        also_metrics=(schema.EVAL_RETURN,),  # success stays 0 far below the paper's 5e7 env steps
    ),
    Experiment(
        "box_pushing_temporal_sparse.yaml",
        "Box pushing, temporal-sparse reward (Figure 3d)",
        schema.EVAL_SUCCESS_RATE,
        'Figure 3d and section 5: SRL methods "all encounter substantial performance degradation in sparse reward '
        'settings", while MP3 and MP3-BB maintain good performance; replanning yields the better asymptote.',
        (("MP3", "PPO"), ("MP3-BB", "PPO"), ("MP3", "MP3-BB")),
        also_metrics=(schema.EVAL_RETURN,),  # success is expected to stay 0 this far below the paper's budget
    ),
    Experiment(
        "box_pushing_mp3_ppo.yaml",
        "Trust regions against PPO's clip in replanning, dense box pushing (Figure 8c)",
        schema.EVAL_SUCCESS_RATE,
        'Figure 8c, Q3: "In both dense and sparse reward settings of box pushing, MP3 outperforms MP3-PPO in terms '
        'of sample efficiency and success rate."',
        (("MP3", "MP3-PPO"),),
        also_metrics=(schema.EVAL_RETURN,),
    ),
    Experiment(
        "box_pushing_promp_replanning.yaml",
        "Replanning with ProDMP against ProMP, dense box pushing (Figure 8a/b)",
        "eval/episode_energy",  # the episode's control cost: the sum over steps of the squared torques
        'Figure 8a/b, Q2: "the policy with dynamic-based MPs yields a policy with a higher success rate and lower '
        "control cost. This is largely due to the fact that non-dynamic MPs can result in abrupt transitions "
        'between different planning segments" (MP3 with ProDMPs against MP3 with ProMPs, box pushing).',
        (("MP3 ProDMP", "MP3 ProMP"),),
        also_metrics=(schema.EVAL_SUCCESS_RATE, schema.EVAL_RETURN),
        lower_is_better=("eval/episode_energy",),
    ),
    Experiment(
        "ablation_planning_horizon.yaml",
        "Planning horizon against the number of basis functions, dense box pushing (Figure 7, a slice)",
        schema.EVAL_RETURN,  # success stays 0 this far below the paper's budget (the page shows it beside)
        'Figure 7, Q1: "planning with a longer horizon requires a greater number of bases to achieve optimal '
        'performance" (MP3 on box pushing, k x N; k = 100 = T is the MP3-BB setting).',
        (),
        also_metrics=(schema.EVAL_SUCCESS_RATE,),
        ablation=True,
    ),
    Experiment(
        "metaworld5.yaml",
        "Five Meta-World tasks (Figure 5's direction)",
        schema.EVAL_SUCCESS_RATE,
        "Figure 5a: over the 50 Meta-World tasks PPO and TRPL have the best sample complexity; MP3-BB is "
        "competitive and ends slightly above PPO in IQM success (asymptotic performance, section 5).",
        (("MP3-BB", "PPO"),),
    ),
    Experiment(
        "event_trigger_goal_switch.yaml",
        "Beyond the paper: event-triggered replanning",
        schema.EVAL_RETURN,  # the same point-mass task: success (< 0.05 m) is too strict for this budget
        "The paper replans on a fixed clock (every k steps) and names this as a limitation; it makes no "
        "claim about event triggers. Question asked here: at equal env steps, does replanning when the "
        "observed goal changes match or beat a fixed k?",
        (),
    ),
)


def verdict(better: dict, worse: dict, lower_is_better: bool = False) -> str:
    """One sentence for the claim "``better`` is better than ``worse``" from the two labels' final IQM rows
    (``point``, ``lower``, ``upper`` of the 95% CI): it holds when the CIs are disjoint in the claimed order, does
    not hold when they are disjoint the other way, and cannot be told apart when they overlap. Better is higher
    (``A > B``), or lower with ``lower_is_better`` (``A < B``: a cost)."""
    a, b = better["label"], worse["label"]
    claim = f"{a} {'<' if lower_is_better else '>'} {b}"
    sign = -1.0 if lower_is_better else 1.0
    lo_a, hi_a = sorted((sign * better["lower"], sign * better["upper"]))
    lo_b, hi_b = sorted((sign * worse["lower"], sign * worse["upper"]))
    if lo_a > hi_b:
        return f"{claim}: the ordering holds (95% CIs disjoint)."
    if lo_b > hi_a:
        return f"{claim}: does not hold at this budget ({b} is better, 95% CIs disjoint)."
    return f"{claim}: cannot be told apart at this budget (95% CIs overlap)."


_CLI = (sys.executable, "-m", "mp3rl.platform.cli")


def _store_uri(workdir: Path) -> str:
    return f"sqlite:///{(workdir / 'mlflow.db').resolve()}"


def _report(
    names: list[str], metric: str, report_dir: Path, workdir: Path, what: str, tables_only: bool = False
) -> None:
    """``mp3rl report NAMES --metric METRIC --out REPORT_DIR`` on the store of ``workdir`` (with ``--tables-only``
    for a check), run in this process: a report reads only the store it is given; ``SystemExit`` naming ``what``
    if it fails."""
    from mp3rl.analysis.report_cli import main as report_main

    args = [*names, "--metric", metric, "--out", str(report_dir), "--tracking-uri", _store_uri(workdir)]
    args += ["--tables-only"] if tables_only else []
    print("$ mp3rl report " + " ".join(args), flush=True)
    code = report_main(args)
    if code != 0:
        raise SystemExit(f"mp3rl results: {what} of {names[0]} failed (exit {code})")


def _run(cmd: Sequence[str], cwd: Path) -> int:
    print("$ " + " ".join(cmd), flush=True)
    return subprocess.call(list(cmd), cwd=cwd)


def sweep_name(sweep_file: Path) -> str:
    """The ``name`` of a sweep file (its MLflow experiment and its docs folder)."""
    import yaml

    return str(yaml.safe_load(sweep_file.read_text(encoding="utf-8"))["name"])


def _summary_path(docs: Path, name: str) -> Path:
    return docs / "results" / name / "summary.json"


def _names(exp: Experiment) -> list[str]:
    return [sweep_name(SMALL_SWEEPS / f) for f in (exp.sweep_file, *exp.extra_sweeps)]


#: The report's figures a section shows: the learning curves, and for several tasks the aggregate curve and the
#: performance profile (Figure 5b).
FIGURES = ("learning_curves_", "aggregate_", "profile_", "ablation")

#: The tables of a section that the page is computed from (copied from the report; ``--check`` compares them).
TABLES = ("final_metrics.csv", "curves.csv", "final_per_task.csv")
#: and those of an ablation section (:attr:`Experiment.ablation`), also for each of its further metrics
ABLATION_TABLES = ("ablation.csv",)


def write_outputs(exp: Experiment, workdir: Path, out: Path, tables_only: bool = False) -> dict:
    """Step 2 for one experiment from the store of ``workdir``: the reports, their figures and tables copied to
    ``out``. Returns ``{"figures": [...], "complete": bool, "also": {...}}`` for the summary. ``tables_only``:
    the tables alone (a check of the numbers), ``out``'s figures kept as they are."""
    names = _names(exp)
    report_dir = workdir / "reports" / names[0]
    _report(names, exp.metric, report_dir, workdir, "the report", tables_only)
    out.mkdir(parents=True, exist_ok=True)
    for png in sorted(report_dir.glob("*.png")):  # learning curves; with several tasks, aggregate and profile
        if png.name.startswith(FIGURES):
            shutil.copy2(png, out / png.name)
    for table in TABLES + (ABLATION_TABLES if exp.ablation else ()):
        shutil.copy2(report_dir / table, out / table)
    written = {
        "figures": sorted(
            (p.name for p in out.glob("*.png") if p.name.startswith(FIGURES)),
            key=lambda n: (next(i for i, f in enumerate(FIGURES) if n.startswith(f)), n),
        ),
        "complete": tables_only or "(partial)" not in (report_dir / "index.html").read_text(),
    }
    if exp.also_metrics:
        written["also"] = _also_reports(exp.also_metrics, names, workdir, out, exp.ablation, tables_only)
    if exp.main_alone and exp.extra_sweeps:
        alone_dir = workdir / "reports" / f"{names[0]}-{ALONE}"
        _report(names[:1], exp.metric, alone_dir, workdir, "the main file's report", tables_only)
        folder = out / ALONE
        folder.mkdir(parents=True, exist_ok=True)
        for png in sorted(alone_dir.glob("learning_curves_*.png")):
            shutil.copy2(png, folder / png.name)
        shutil.copy2(alone_dir / "final_metrics.csv", folder / "final_metrics.csv")
        written["alone"] = {"figures": sorted(p.name for p in folder.glob("learning_curves_*.png"))}
    return written


def run_experiment(exp: Experiment, workdir: Path, docs: Path) -> dict:
    """Steps 1-2 of the module docstring for one experiment; returns its summary (also written as JSON)."""
    from mp3rl.platform.results_record import export_record, section_provenance

    files = [SMALL_SWEEPS / exp.sweep_file, *(SMALL_SWEEPS / f for f in exp.extra_sweeps)]
    names = _names(exp)
    summary_file = _summary_path(docs, names[0])
    if summary_file.is_file():
        done = json.loads(summary_file.read_text())
        if done.get("complete"):
            print(f"[results] {names[0]}: completed before ({summary_file}); not rerun", flush=True)
            return done
    workdir.mkdir(parents=True, exist_ok=True)
    started = time.time()
    codes = [_run([*_CLI, "sweep", str(f)], workdir) for f in files]
    wall_s = time.time() - started
    out = docs / "results" / names[0]
    written = write_outputs(exp, workdir, out)
    counts = export_record(_store_uri(workdir), names, out)
    previous = json.loads(summary_file.read_text()) if summary_file.is_file() else {}
    summary = {
        "sweeps": names,
        "files": [str(f.relative_to(REPO)) for f in files],
        "metric": exp.metric,
        "complete": all(c == 0 for c in codes) and written["complete"],
        "wall_s": previous.get("wall_s", 0.0) + wall_s,
        "machine": _machine(),
        "record": counts,
        "provenance": section_provenance(out),
        **{k: v for k, v in written.items() if k != "complete"},
    }
    summary_file.write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def _machine() -> str:
    from mp3rl.platform.estimate import machine_description

    return machine_description()


def rebuild_from_record(exp: Experiment, docs: Path, scratch: Path, tables_only: bool = False) -> None:
    """Step 2 again from the section's committed record alone (no MLflow store of the sweeps): the record restored
    into a fresh store under ``scratch``, the reports computed from it, tables and figures written to the section's
    folder of ``docs``; the summary's figure lists follow. ``tables_only``: the tables alone (the numbers that
    ``--check`` compares), the folder's figures kept."""
    from mp3rl.platform.results_record import restore_record

    name = _names(exp)[0]
    out = docs / "results" / name
    scratch.mkdir(parents=True, exist_ok=True)
    restore_record(out, _store_uri(scratch))
    written = write_outputs(exp, scratch, out, tables_only)
    summary_file = _summary_path(docs, name)
    summary = json.loads(summary_file.read_text())
    summary.update({k: v for k, v in written.items() if k != "complete"})
    summary_file.write_text(json.dumps(summary, indent=1) + "\n")


def check_page(docs: Path, only: Sequence[str] | None = None) -> list[str]:
    """Recompute every section that has been run (or those of ``only``) from its record alone, in a copy of
    ``docs``, and compare its tables and the page with the committed ones. Returns the problems, one line each
    (a table or page line that differs, a section without a record); empty when every number is reproduced."""
    import tempfile

    from mp3rl.platform.results_record import has_record

    problems = []
    with tempfile.TemporaryDirectory(prefix="mp3rl-results-check-") as tmp:
        copy = Path(tmp) / "docs"
        shutil.copytree(docs / "results", copy / "results")
        for exp in EXPERIMENTS:
            name = _names(exp)[0]
            if only is not None and name not in only:
                continue
            folder = docs / "results" / name
            if not _summary_path(docs, name).is_file():
                continue  # not run yet: the page says so
            if not has_record(folder):
                problems.append(f"{name}: no raw record ({folder}/runs.parquet): its numbers cannot be checked")
                continue
            rebuild_from_record(exp, copy, Path(tmp) / "stores" / name, tables_only=True)
            for table in sorted(p.relative_to(folder) for p in folder.rglob("*.csv")):
                problems += _differences(f"{name}/{table}", folder / table, copy / "results" / name / table)
        problems += _differences("results.md", docs / "results.md", write_page(copy))
    return problems


def recheck_section(
    exp: Experiment, docs: Path, scratch: Path, reproduce: Any = None, until: int | None = None
) -> dict | None:
    """Re-check a section whose runs recorded another commit than this source tree's: its record restored into a scratch store, ``mp3rl reproduce`` on its first finished run (in record
    order), the outcome written into the summary as ``recheck`` (``commit``, ``run``, ``result``: the first line
    ``mp3rl reproduce`` prints). Returns it; ``None`` for a section on this commit or without a record."""
    from mp3rl.platform import provenance
    from mp3rl.platform.reproduce import describe
    from mp3rl.platform.reproduce import reproduce as rerun
    from mp3rl.platform.results_record import has_record, read_record, restore_record

    name = _names(exp)[0]
    folder = docs / "results" / name
    summary_file = _summary_path(docs, name)
    if not has_record(folder) or not summary_file.is_file():
        return None
    summary = json.loads(summary_file.read_text())
    commit, _, dirty, _ = provenance.git_state()
    if summary.get("provenance", {}).get("commits") == [commit]:
        return None
    runs, _ = read_record(folder)
    finished = runs[runs["status"] == "FINISHED"]
    if not len(finished):
        return None
    first = finished.iloc[0]
    scratch.mkdir(parents=True, exist_ok=True)
    uri = _store_uri(scratch)
    restored = restore_record(folder, uri)
    result = (reproduce or rerun)(
        restored[first["run_id"]], uri, until=until, log=lambda line: print(f"[recheck] {line}")
    )
    summary["recheck"] = {
        "commit": commit + ("+dirty" if dirty == "true" else ""),
        "run": str(first["run_name"]),
        "result": describe(result)[0],
        **({"until": int(until)} if until is not None else {}),
    }
    summary_file.write_text(json.dumps(summary, indent=1) + "\n")
    return summary["recheck"]


def _differences(what: str, committed: Path, recomputed: Path) -> list[str]:
    """The first differing line of two text files, or nothing when they are equal."""
    old = committed.read_text(encoding="utf-8").splitlines()
    new = recomputed.read_text(encoding="utf-8").splitlines() if recomputed.is_file() else []
    if old == new:
        return []
    for i, (a, b) in enumerate(zip(old, new)):
        if a != b:
            return [f"{what}: line {i + 1} differs: committed {a[:200]!r}, recomputed {b[:200]!r}"]
    return [f"{what}: {len(old)} lines committed, {len(new)} recomputed"]


def _also_reports(
    metrics: Sequence[str],
    names: list[str],
    workdir: Path,
    out: Path,
    ablation: bool = False,
    tables_only: bool = False,
) -> dict[str, dict]:
    """``mp3rl report --metric M`` for each further metric; figure and ``final_metrics.csv`` (for an ablation
    section the heat map and ``ablation.csv``) copied to ``out/<slug>/``. Returns ``{metric: {"figures": [...]}}``
    for the summary."""
    also: dict[str, dict] = {}
    figures = ("learning_curves_", "ablation") if ablation else ("learning_curves_",)
    for metric in metrics:
        slug = metric_slug(metric)
        report_dir = workdir / "reports" / f"{names[0]}-{slug}"
        _report(names, metric, report_dir, workdir, f"the {metric} report", tables_only)
        folder = out / slug
        folder.mkdir(parents=True, exist_ok=True)
        for png in sorted(report_dir.glob("*.png")):
            if png.name.startswith(figures):
                shutil.copy2(png, folder / png.name)
        for table in ("final_metrics.csv", *(ABLATION_TABLES if ablation else ())):
            shutil.copy2(report_dir / table, folder / table)
        also[metric] = {"figures": sorted(p.name for p in folder.glob("*.png") if p.name.startswith(figures))}
    return also


def _ablation_lines(path: Path, metric: str) -> list[str]:
    """An ablation section's page lines for ``metric`` from its ``ablation.csv``: the grid table, then the
    verdicts."""
    import pandas as pd

    table = pd.read_csv(path)
    return _ablation_table(table) + [""] + _ablation_verdicts(table, metric)


def _ablation_table(table: Any) -> list[str]:
    """The grid table of an ablation section (the report's ``ablation.csv`` as a frame): one row per (k, N)
    cell."""
    several = table[["task", "algorithm"]].drop_duplicates().shape[0] > 1  # then each row names its grid
    lines = ["| k (replan_every) | N (num_basis) | median | std | runs |", "|---:|---:|---:|---:|---:|"]
    if several:
        lines = ["| task | algorithm |" + lines[0][1:], "|---|---" + lines[1]]
    for row in table.to_dict("records"):
        cells = f"| {row['task']} | {row['algorithm']} " if several else ""
        lines.append(
            f"{cells}| {int(row['replan_every'])} | {int(row['num_basis'])} | {row['median']:.3f} | "
            f"{row['std']:.3f} | {int(row['n_runs'])} |"
        )
    return lines


def _ablation_verdicts(table: Any, metric: str) -> list[str]:
    """One :func:`ablation_verdict` bullet per (task, algorithm) grid of ``ablation.csv`` (named where several)."""
    groups = list(table.groupby(["task", "algorithm"], sort=False))
    if len(groups) == 1:
        return [f"- {ablation_verdict(table, metric)}"]
    return [f"- {task}, {algorithm}: {ablation_verdict(grid, metric)}" for (task, algorithm), grid in groups]


def ablation_verdict(table: Any, metric: str) -> str:
    """Figure 7's first claim on a k x N grid (``ablation.csv``: columns replan_every, num_basis, median, std):
    the gain of the most basis functions over the fewest (median over seeds) at the longest planning horizon
    against that at the shortest. It is in the paper's direction when the gain at the longest horizon is the
    larger; with a few seeds and no CI it is a direction, not a confident ordering, and the sentence says so."""
    import pandas as pd

    cells = pd.DataFrame(table).set_index(["replan_every", "num_basis"])["median"]
    ks = sorted({int(k) for k, _ in cells.index})
    ns = sorted({int(n) for _, n in cells.index})
    if len(ks) < 2 or len(ns) < 2:
        return f"On `{metric}`: the grid has fewer than two values of k or N: no comparison."
    lo_k, hi_k, lo_n, hi_n = ks[0], ks[-1], ns[0], ns[-1]
    gain_hi, gain_lo = cells[(hi_k, hi_n)] - cells[(hi_k, lo_n)], cells[(lo_k, hi_n)] - cells[(lo_k, lo_n)]
    if gain_hi == gain_lo:
        direction = "the same change at both horizons, no direction"
    else:
        direction = "in the paper's direction" if gain_hi > gain_lo else "not in the paper's direction"
    return (
        f"On `{metric}`: going from N = {lo_n} to N = {hi_n} changes the median by {gain_hi:+.3f} at k = {hi_k} "
        f"and by {gain_lo:+.3f} at k = {lo_k}: {direction} (longer horizons gaining more from more basis "
        "functions); medians over few seeds, no confidence interval."
    )


def _iqm_table(rows: list[dict]) -> list[str]:
    lines = ["| label | IQM | 95% CI | runs |", "|---|---:|---|---:|"]
    for row in rows:
        lines.append(
            f"| {row['label']} | {row['point']:.3f} | [{row['lower']:.3f}, {row['upper']:.3f}] | {int(row['n_runs'])} |"
        )
    return lines


def _verdicts(exp: Experiment, iqm: list[dict], metric: str) -> list[str]:
    """One bullet per claimed pair with rows in ``iqm`` (of ``metric``); without claims, the best label against the
    runner-up."""
    lower = metric in exp.lower_is_better
    by_label = {row["label"]: row for row in iqm}
    pairs = [(a, b) for a, b in exp.claims if a in by_label and b in by_label]
    lines = [f"- {verdict(by_label[a], by_label[b], lower)}" for a, b in pairs]
    if not pairs and len(iqm) >= 2:
        ranked = sorted(iqm, key=lambda r: r["point"] if lower else -r["point"])
        lines += [f"- {verdict(ranked[0], ranked[1], lower)} (no claimed ordering: best against runner-up)"]
    return lines


def _at_steps_line(final_metrics, whose: str) -> str:
    """``"Final scores as of N env steps (whose)."`` from a ``final_metrics.csv``; empty where the table does not
    say (written before reports named it) or no run was complete."""
    if "at_env_steps" not in final_metrics or not len(final_metrics):
        return ""
    at = int(final_metrics["at_env_steps"].iloc[0])
    return f"Final scores as of {at:,} env steps ({whose}):\n" if at >= 0 else ""


def _provenance_line(summary: dict) -> str:
    """Which program made a section's runs (its record's provenance), or that the section has no record."""
    prov = summary.get("provenance")
    if not prov:
        return (
            "Provenance: not recorded (this section was run before sections kept their raw runs; its runs' commit "
            "is unknown and its numbers cannot be recomputed: `mp3rl results --check` names it)."
        )
    commits = ", ".join(c[:12] for c in prov["commits"])
    tree = "an uncommitted tree (some run's source was dirty)" if prov["dirty"] else "a clean tree"
    resumed = prov.get("resumed") or {}
    how = (
        "no trial was resumed"
        if not resumed
        else "resumed trials: " + ", ".join(f"{n} {kind}" for kind, n in sorted(resumed.items()))
    )
    return (
        f"Provenance: commit {commits} ({tree}), {prov['runs']} runs from {prov['first_start']} to "
        f"{prov['last_end']}; {how}. Raw record: `runs.parquet`, `history.parquet` beside the tables "
        "(`mp3rl results --check` recomputes every number from them)."
    )


def _commits_note(docs: Path, names: Sequence[str]) -> list[str]:
    """The page's top note where its sections come from different commits (or from runs that recorded none)."""
    commits: dict[str, list[str]] = {}
    for name in names:
        path = _summary_path(docs, name)
        if not path.is_file():
            continue
        prov = json.loads(path.read_text()).get("provenance")
        for commit in prov["commits"] if prov else ["(not recorded)"]:
            commits.setdefault(commit if commit == "(not recorded)" else commit[:12], []).append(name)
    if len(commits) <= 1:
        return []
    listed = "; ".join(f"{commit}: {', '.join(sections)}" for commit, sections in sorted(commits.items()))
    return [f"**The sections come from different code.** Commits per section: {listed}.", ""]


def write_page(docs: Path) -> Path:
    """Step 3: ``docs/results.md`` from the summaries and tables under ``docs/results/``."""
    import pandas as pd

    lines = [
        "# Results at laptop scale",
        "",
        "What mp3rl measured on the laptop-scale sweeps of `sweeps/small/` (each sized for about an hour on 2 "
        "cores, 3 seeds), beside what the paper claims for the same comparison. Budgets are far below the "
        "paper's: an ordering that 'cannot be told apart' here says nothing against the paper, and one that "
        "does not hold is reported as measured. A run's final score is its latest evaluation (10 "
        "deterministic episodes on fixed contexts) at or before one env-step count for every label of the "
        "section (each table names it); IQM over runs with 95% stratified-bootstrap CIs (rliable).",
        "",
        "Regenerate everything with `make results` (resumable: finished sweeps are not rerun). "
        "`.venv/bin/mp3rl results --no-run` recomputes every section that has a raw record from the record alone "
        "and rewrites this page; `--check` fails on any number that differs from the record's.",
        "",
    ]
    names = [sweep_name(SMALL_SWEEPS / e.sweep_file) for e in EXPERIMENTS]
    have = sum(_summary_path(docs, n).is_file() for n in names)
    lines += [f"**Status: {have} of {len(EXPERIMENTS)} experiments have results.**", ""]
    lines += _commits_note(docs, names)
    for exp in EXPERIMENTS:
        name = sweep_name(SMALL_SWEEPS / exp.sweep_file)
        lines += [
            f"## {exp.title}",
            "",
            f"Sweep `sweeps/small/{exp.sweep_file}`"
            + "".join(f" + `sweeps/small/{f}`" for f in exp.extra_sweeps)
            + f"; metric `{exp.metric}`.",
            "",
            f"**Paper:** {exp.claim}",
            "",
        ]
        rerun = f"`.venv/bin/mp3rl results --only {name}`"
        summary_file = _summary_path(docs, name)
        if not summary_file.is_file():
            lines += [f"**Not run yet.** {rerun} runs it.", ""]
            continue
        summary = json.loads(summary_file.read_text())
        final = pd.read_csv(summary_file.parent / "final_metrics.csv")
        iqm = final[final["metric"] == "IQM"].to_dict("records")
        state = "complete" if summary["complete"] else "PARTIAL (not every run reached its budget)"
        machine = summary.get("machine", "this machine")
        wall = f"{summary['wall_s'] / 60:.0f} min wall on {machine}"
        if summary.get("wall_note"):  # e.g. a sweep resumed across sessions whose first part was not timed
            wall += f" ({summary['wall_note']})"
        lines += [f"Measured: {state}, {wall}. Rerun: {rerun}.", ""]
        lines += [_provenance_line(summary), ""]
        if "recheck" in summary:
            check = summary["recheck"]
            upto = f", up to {check['until']:,} env steps" if "until" in check else ""
            lines += [
                f"Re-checked at commit {check['commit'][:12]}: `mp3rl reproduce` on run `{check['run']}` (restored "
                f"from the record{upto}): {check['result']}",
                "",
            ]
        for fig in summary["figures"]:
            lines += [f"![{exp.title}](results/{name}/{fig})", ""]
        if exp.ablation:
            lines += _ablation_lines(summary_file.parent / "ablation.csv", exp.metric)
        else:
            lines += [line for line in [_at_steps_line(final, "every label")] if line]
            lines += _iqm_table(iqm) + [""] + _verdicts(exp, iqm, exp.metric)
        if "alone" in summary:
            rows = pd.read_csv(summary_file.parent / ALONE / "final_metrics.csv")
            alone_iqm = rows[rows["metric"] == "IQM"].to_dict("records")
            main_file = f"`sweeps/small/{exp.sweep_file}`"
            lines += ["", f"Also the labels of {main_file} alone, at its own budget:", ""]
            for fig in summary["alone"]["figures"]:
                lines += [f"![{exp.title}, main file alone](results/{name}/{ALONE}/{fig})", ""]
            lines += [line for line in [_at_steps_line(rows, "its labels")] if line]
            lines += _iqm_table(alone_iqm) + [""] + _verdicts(exp, alone_iqm, exp.metric)
        for metric, also in summary.get("also", {}).items():
            folder = summary_file.parent / metric_slug(metric)
            rows = pd.read_csv(folder / "final_metrics.csv")
            also_iqm = rows[rows["metric"] == "IQM"].to_dict("records")
            lines += ["", f"Also `{metric}` (same runs, final value; `mp3rl report --metric {metric}`):", ""]
            for fig in also["figures"]:
                lines += [f"![{exp.title}, {metric}](results/{name}/{metric_slug(metric)}/{fig})", ""]
            if exp.ablation:
                lines += _ablation_lines(folder / "ablation.csv", metric)
                continue
            lines += _iqm_table(also_iqm) + [""]
            lines += [line.replace("- ", f"- On `{metric}`: ", 1) for line in _verdicts(exp, also_iqm, metric)]
        lines += [f"- {note}" for note in summary.get("notes", [])]  # what the numbers alone do not say
        lines += [""]
    page = docs / "results.md"
    page.write_text("\n".join(lines), encoding="utf-8")
    return page


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mp3rl results", description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="+", default=None, metavar="NAME", help="sweep names to run (default all)")
    parser.add_argument(
        "--no-run",
        action="store_true",
        help="run nothing: recompute the sections that have a raw record from it alone, then rewrite docs/results.md",
    )
    parser.add_argument(
        "--check",
        action="store_true",
        help="run nothing, write nothing: recompute every section from its raw record and fail (exit 1) on any "
        "number that differs from the committed page, or a section without a record",
    )
    parser.add_argument(
        "--recheck",
        action="store_true",
        help="for every recorded section made on another commit than this tree's: rerun its first run from the "
        "record with `mp3rl reproduce` and write the outcome (identical, or the first difference) onto the page",
    )
    parser.add_argument(
        "--recheck-until",
        type=int,
        default=None,
        metavar="ENV_STEPS",
        help="with --recheck: rerun each run only to the first iteration that reaches this env step and compare up "
        "to it (default: the whole run)",
    )
    parser.add_argument(
        "--workdir",
        default=str(REPO / ".results"),
        help="where the MLflow store, Tune state and full reports go (default .results/)",
    )
    parser.add_argument("--docs", default=str(REPO / "docs"), help="docs folder (default docs/)")
    args = parser.parse_args(argv)
    docs, workdir = Path(args.docs), Path(args.workdir)
    known = {sweep_name(SMALL_SWEEPS / e.sweep_file): e for e in EXPERIMENTS}
    unknown = sorted(set(args.only or ()) - set(known))
    if unknown:
        print(f"mp3rl results: error: --only: unknown {unknown}; known: {sorted(known)}", file=sys.stderr)
        return 2
    if args.recheck_until is not None and (not args.recheck or args.recheck_until < 1):
        print("mp3rl results: error: --recheck-until: a positive env step, with --recheck", file=sys.stderr)
        return 2
    if args.check and args.no_run:
        print("mp3rl results: error: --check: give --check or --no-run, not both", file=sys.stderr)
        return 2
    chosen = [exp for name, exp in known.items() if args.only is None or name in args.only]
    if args.recheck:
        import tempfile

        with tempfile.TemporaryDirectory(prefix="mp3rl-recheck-") as tmp:
            for exp in chosen:
                outcome = recheck_section(exp, docs, Path(tmp) / _names(exp)[0], until=args.recheck_until)
                print(f"mp3rl results: recheck {_names(exp)[0]}: {outcome['result'] if outcome else 'not needed'}")
        print(f"mp3rl results: wrote {write_page(docs)}")
        return 0
    if args.check:
        problems = check_page(docs, args.only)
        for line in problems:
            print(f"mp3rl results: check: {line}", file=sys.stderr)
        print(f"mp3rl results: check: {'FAILED' if problems else 'every number reproduced from the raw records'}")
        return 1 if problems else 0
    if args.no_run:
        import tempfile

        from mp3rl.platform.results_record import has_record

        with tempfile.TemporaryDirectory(prefix="mp3rl-results-") as tmp:
            for exp in chosen:
                name = _names(exp)[0]
                if has_record(docs / "results" / name) and _summary_path(docs, name).is_file():
                    rebuild_from_record(exp, docs, Path(tmp) / name)
    else:
        for exp in chosen:
            run_experiment(exp, workdir, docs)
    print(f"mp3rl results: wrote {write_page(docs)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
