"""Which code, libraries and numeric kernels made the runs of a report, and where one comparison mixes them.

Reads the run table of :func:`mp3rl.analysis.loading.load_runs` (columns ``commit``, ``dirty``, ``resume`` and
``provenance``: the compared provenance tags of :data:`~mp3rl.analysis.run_schema.COMPARED_PROVENANCE_PREFIXES` as
one ``"tag=value; ..."`` string). Runs with equal provenance strings ran the same commit, libraries and kernels: their
numbers may be compared bit for bit; an experiment whose runs differ in it compares results of different programs,
which the report says.
"""

from __future__ import annotations

import pandas as pd

from mp3rl.analysis import run_schema as schema

#: library versions always shown in the provenance table (others only where the runs differ in them)
SHOWN_LIBRARIES = ("torch", "numpy", "mujoco")


def parse(provenance: str | None) -> dict[str, str]:
    """The tags of a run table's ``provenance`` string."""
    if not isinstance(provenance, str) or not provenance:
        return {}
    return dict(item.partition("=")[::2] for item in provenance.split("; "))


def _short(commit: str | None) -> str:
    """A commit's first 12 hex digits; ``"(not recorded)"`` for a run made before runs recorded it."""
    return commit[:12] if commit else "(not recorded)"


def _usable(runs: pd.DataFrame) -> pd.DataFrame:
    return runs[runs["excluded"].isna()] if "excluded" in runs else runs


def provenance_table(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per distinct provenance among the usable runs: ``commit`` (12 hex digits), ``dirty``, the shown
    library versions and every compared tag in which the groups differ, ``runs``, ``labels``. Runs made before runs
    recorded provenance form the group ``commit = "(not recorded)"``."""
    usable = _usable(runs)
    if usable.empty or "provenance" not in usable:
        return pd.DataFrame(columns=["commit", "dirty", "runs", "labels"])
    groups = []
    for key, rows in usable.groupby(usable["provenance"].fillna(""), sort=True):
        tags = parse(key)
        groups.append((tags, rows))
    every = sorted({k for tags, _ in groups for k in tags})
    varying = [k for k in every if len({tags.get(k) for tags, _ in groups}) > 1]
    shown = [f"{schema.VERSIONS_PREFIX}{lib}" for lib in SHOWN_LIBRARIES]
    extra = [k for k in varying if k not in shown and k not in (schema.GIT_COMMIT_TAG, schema.DIRTY_TAG)]
    table = []
    for tags, rows in groups:
        commit = tags.get(schema.GIT_COMMIT_TAG)
        row: dict[str, str | int] = {"commit": _short(commit), "dirty": tags.get(schema.DIRTY_TAG, "-")}
        for key in shown + extra:
            name = key[len(schema.TAG_PREFIX) :] if key.startswith(schema.TAG_PREFIX) else key
            row[name] = tags.get(key, "-")
        row["runs"] = len(rows)
        row["labels"] = ", ".join(sorted(rows["label"].dropna().astype(str).unique()))
        table.append(row)
    return pd.DataFrame(table)


def mixing_warnings(runs: pd.DataFrame) -> list[str]:
    """One line per experiment whose usable runs mix commits, dirty trees or library / kernel versions, and one
    for runs that continued after an approximate resume (fresh env seeds after a restore)."""
    usable = _usable(runs)
    lines: list[str] = []
    if usable.empty or "provenance" not in usable:
        return lines
    for experiment, rows in usable.groupby("experiment", sort=True):
        parsed = [parse(p) for p in rows["provenance"]]
        commits = sorted({_short(p.get(schema.GIT_COMMIT_TAG)) for p in parsed})
        problems = []
        if len(commits) > 1:
            problems.append(f"commits {', '.join(commits)}")
        dirty = sum(p.get(schema.DIRTY_TAG) == "true" for p in parsed)
        if dirty:
            problems.append(f"{dirty} run(s) from a source tree with uncommitted changes")
        recorded = [p for p in parsed if p]  # a run made before provenance was recorded differs in its commit only
        keys = sorted({k for p in recorded for k in p} - {schema.GIT_COMMIT_TAG, schema.DIRTY_TAG})
        differing = [k for k in keys if len({p.get(k) for p in recorded}) > 1]
        if differing:
            problems.append("different " + ", ".join(k.removeprefix(schema.TAG_PREFIX) for k in differing))
        if problems:
            lines.append(f"experiment {experiment}: its {len(rows)} runs mix " + "; ".join(problems))
    if "resume" in usable:
        approximate = usable[usable["resume"] == schema.RESUME_APPROXIMATE]
        if len(approximate):
            names = ", ".join(sorted(approximate["run_name"].astype(str))[:5])
            lines.append(
                f"{len(approximate)} run(s) continued after an approximate resume (a checkpoint without the rollout "
                f"actors' state: fresh env seeds from there on), e.g. {names}"
            )
    return lines
