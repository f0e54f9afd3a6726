"""mp3rl.analysis: MLflow runs -> tidy frames -> rliable metrics (IQM, stratified bootstrap CIs, performance
profiles, probability of improvement) -> figures and HTML reports.

Notebook use, the same functions the report uses::

    from mp3rl import analysis as A
    data = A.load_runs(["metaworld-mp3bb", "metaworld-ppo"], "eval/success_rate", tracking_uri="sqlite:///mlflow.db")
    final = A.final_scores(data, "eval/success_rate")              # one row per run
    mw = A.score_matrix(final[final.experiment == "metaworld"])     # {label: [runs, 50 tasks]}
    A.aggregate_metrics(mw, reps=2000, seed=0)                      # IQM, mean, median, optimality gap + CIs
    A.performance_profiles(mw)                                       # fraction of runs > tau, with CIs
    A.probability_of_improvement(mw, [("mp3-bb", "ppo")])
    aligned = A.align(data)                                          # tidy frame on a common env-step grid
    A.sample_efficiency(aligned[aligned.experiment == "metaworld"])  # IQM vs env steps, with CI bands
    A.write_report(data, "reports/mw")                               # the HTML page
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

# The names below are imported on first use (PEP 562), so that importing one light submodule, e.g. the platform's
# ``from mp3rl.analysis import run_schema``, does not load pandas, SciPy and matplotlib into every trial process.
_SUBMODULE_OF = {
    "align": "alignment",
    "env_step_grid": "alignment",
    "final_scores": "alignment",
    "AnalysisInputError": "loading",
    "RunData": "loading",
    "load_runs": "loading",
    "resolve_tracking_uri": "loading",
    "aggregate_metrics": "metrics",
    "iqm_per_step": "metrics",
    "performance_profiles": "metrics",
    "probability_of_improvement": "metrics",
    "sample_efficiency": "metrics",
    "seeded_global_numpy": "metrics",
    "ReportTables": "report_tables",
    "compute_tables": "report_tables",
    "write_report": "report",
    "ScoreMatrix": "scores",
    "ablation_table": "scores",
    "score_matrix": "scores",
}

if TYPE_CHECKING:
    from mp3rl.analysis.alignment import align, env_step_grid, final_scores
    from mp3rl.analysis.loading import AnalysisInputError, RunData, load_runs, resolve_tracking_uri
    from mp3rl.analysis.metrics import (
        aggregate_metrics,
        iqm_per_step,
        performance_profiles,
        probability_of_improvement,
        sample_efficiency,
        seeded_global_numpy,
    )
    from mp3rl.analysis.report import write_report
    from mp3rl.analysis.report_tables import ReportTables, compute_tables
    from mp3rl.analysis.scores import ScoreMatrix, ablation_table, score_matrix


def __getattr__(name: str) -> Any:
    if name not in _SUBMODULE_OF:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_SUBMODULE_OF[name]}"), name)
    globals()[name] = value
    return value


__all__ = [
    "AnalysisInputError",
    "ReportTables",
    "RunData",
    "ScoreMatrix",
    "ablation_table",
    "aggregate_metrics",
    "align",
    "compute_tables",
    "env_step_grid",
    "final_scores",
    "iqm_per_step",
    "load_runs",
    "performance_profiles",
    "probability_of_improvement",
    "resolve_tracking_uri",
    "sample_efficiency",
    "score_matrix",
    "seeded_global_numpy",
    "write_report",
]
