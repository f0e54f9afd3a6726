"""``mp3rl bench peer --page docs/peers.md``: the rows of the peer-validation page, written from the reports alone.

Every ``mp3rl bench peer ... --out FILE.json`` report in the folder (default ``docs/peer/``) becomes one table row
(method, task, config column and forms, the config fields the run set beyond them, the command, date, seeds, each
side's final return as mean +- std over seeds, the criterion) and one line of mean evaluation curves. The rows go
between the page's ``<!-- peers: rows -->`` and ``<!-- /peers: rows -->`` markers; the text around them stays.
A report written before reports recorded their command and date gets a command rebuilt from its fields (marked so)
and "not recorded" for the date.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

ROWS_START, ROWS_END = "<!-- peers: rows -->", "<!-- /peers: rows -->"
DEFAULT_FOLDER = Path(__file__).resolve().parents[2] / "docs" / "peer"


def _table_task(preset: str, task: str) -> str | None:
    """The ``--config-from`` task of a report whose config column (``preset``, e.g. ``"test/ppo"``) is not the
    task's own: a task of that column's table; ``None`` where the column is the task's own (or table 1's for a task
    outside the paper, the peer tool's default)."""
    from mp3rl.algorithms.presets import TABLES
    from mp3rl.algorithms.registry import experiment_of
    from mp3rl.envs.registry import CATALOG

    table = preset.split("/")[0]
    try:
        own = TABLES[experiment_of(task)]
    except ValueError:
        own = "table1"
    if table == own:
        return None
    # the first of the built-in catalog (in its order), not of whatever else is registered in this process
    return next((entry.env_id for entry in CATALOG if TABLES.get(entry.experiment) == table), None)


def _forms(report: dict[str, Any]) -> str | None:
    """PPO's forms of the run: recorded, or mp3rl's for a report written before ``--forms`` existed (it ran mp3rl's
    defaults); ``None`` for SAC."""
    if report["algorithm"] != "ppo":
        return None
    return report.get("forms") or "mp3rl"


def _set_fields(report: dict[str, Any], config_from: str | None) -> tuple[dict[str, Any], list[str]]:
    """The config fields of the report's run that differ from its column with its forms (what ``--set`` gave),
    and the column's fields the report lacks (config fields added since it was written)."""
    from mp3rl.platform.bench.peer import peer_config

    base = peer_config(report["algorithm"], report["task"], None, config_from, _forms(report) or "sb3").model_dump()
    ran = report["config"]
    sets = {
        key: ran[key]
        for key in sorted(ran)
        if key in base and json.dumps(ran[key], default=str) != json.dumps(base[key], default=str)
    }
    return sets, sorted(set(base) - set(ran))


def _command(report: dict[str, Any], config_from: str | None, sets: dict[str, Any]) -> str:
    if report.get("command"):
        return f"`{report['command']}`"
    flags = [
        f"--algorithm {report['algorithm']}",
        f"--task {report['task']}",
        f"--env-steps {report['env_steps']}",
        "--seeds " + " ".join(str(s) for s in report["seeds"]),
        f"--eval-every {report['eval_every']}",
    ]
    if config_from:
        flags.append(f"--config-from {config_from}")
    flags += [f"--set {k}={json.dumps(v)}" for k, v in sets.items()]
    if _forms(report):
        flags.append(f"--forms {_forms(report)}")
    return "`mp3rl bench peer " + " ".join(flags) + "` (rebuilt from the report)"


def _finals(report: dict[str, Any], side: str) -> np.ndarray:
    return np.array([run["eval_return"][-1] for run in report["runs"][side].values()], dtype=float)


def _mean_std(values: np.ndarray) -> str:
    if len(values) < 2:
        return f"{values.mean():,.1f}"
    return f"{values.mean():,.1f} ± {values.std(ddof=1):,.1f}"


def _criterion(report: dict[str, Any]) -> str:
    verdict = report.get("verdict")
    if verdict is None:
        return "n.a. (1 seed)"
    curves = "neither curve degrades" if verdict["curve_ok"] else "mp3rl's curve degrades where SB3's does not"
    state = "**pass**" if verdict["passed"] else "**fail**"
    return f"{state} (threshold {verdict['threshold']:,.1f}; {curves})"


def row(report: dict[str, Any]) -> tuple[str, str]:
    """(the table row, the curves line) of one report."""
    config_from = report.get("config_from") or _table_task(report["config"]["preset"], report["task"])
    sets, missing = _set_fields(report, config_from)
    if "overrides" in report:
        sets = report["overrides"]
    forms = {"sb3": ", SB3's forms", "mp3rl": ", mp3rl's forms"}.get(_forms(report) or "", "")
    what = f"{report['algorithm'].upper()}, `{report['task']}` (`{report['config']['preset']}`{forms})"
    parts = [", ".join(f"{k}={json.dumps(v)}" for k, v in sets.items())] if sets else []
    if missing:
        parts.append("not in the report (fields added to the config since): " + ", ".join(missing))
    extra = "; ".join(parts) or "-"
    seeds = " ".join(str(s) for s in report["seeds"])
    cells = [
        what,
        extra,
        _command(report, config_from, sets),
        report.get("date", "not recorded"),
        seeds,
        _mean_std(_finals(report, "mp3rl")),
        _mean_std(_finals(report, "sb3")),
        _criterion(report),
    ]
    curves = report["curves"]
    steps = ", ".join(f"{int(s):,}" for s in curves["mp3rl"]["env_steps"])
    line = (
        f"- {what}{', ' + ', '.join(f'{k}={json.dumps(v)}' for k, v in sets.items()) if sets else ''} "
        f"(env steps {steps}): mp3rl "
        + " ".join(f"{v:,.0f}" for v in curves["mp3rl"]["mean_eval_return"])
        + "; SB3 "
        + " ".join(f"{v:,.0f}" for v in curves["sb3"]["mean_eval_return"])
    )
    return "| " + " | ".join(cells) + " |", line


def rows_markdown(folder: Path = DEFAULT_FOLDER) -> str:
    """The page's generated part: the table of every report in ``folder`` (by file name) and the curves."""
    reports = [(p.name, json.loads(p.read_text())) for p in sorted(folder.glob("*.json"))]
    header = [
        "| algorithm, task (config, forms) | config set beyond it | command | date | seeds | mp3rl final | "
        "SB3 final | criterion |",
        "|---|---|---|---|---|---|---|---|",
    ]
    table, curves = [], []
    for name, report in reports:
        cells, line = row(report)
        table.append(cells)
        curves.append(f"{line} (`{name}`)")
    return "\n".join(
        [*header, *table, "", "Mean evaluation curves (return at the env steps named; each report's raw JSON):", ""]
        + curves
    )


def write_page(page: Path, folder: Path = DEFAULT_FOLDER) -> None:
    """Replace the generated part of ``page`` (between :data:`ROWS_START` and :data:`ROWS_END`)."""
    text = page.read_text(encoding="utf-8")
    if ROWS_START not in text or ROWS_END not in text:
        raise ValueError(f"--page: {page} has no {ROWS_START} ... {ROWS_END} markers to write the rows between")
    before, rest = text.split(ROWS_START, 1)
    after = rest.split(ROWS_END, 1)[1]
    page.write_text(f"{before}{ROWS_START}\n{rows_markdown(folder)}\n{ROWS_END}{after}", encoding="utf-8")
