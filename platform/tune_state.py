"""Tune's experiment-state files of a sweep, checked (and repaired) before ``Tuner.restore``.

Tune writes its state into a staging folder of the Ray session
(``<ray tmp>/session_*/artifacts/<job>/<sweep name>/driver_artifacts``; the searcher state atomically, the experiment
state not) and then *copies* it into the sweep's run folder, not atomically. A driver killed during that copy leaves a truncated file in the run folder; Tune's restore
then fails ("Failed to restore the run state ... EOFError"), starts the experiment over with a config that lacks the
trial, and every trial fails in setup. Ray 2.60 has no option for this.

Each Tune session ``S`` (a driver run) writes a pair: ``experiment_state-S.json`` (the trials, JSON) and, for a grid
search, ``basic-variant-state-S.json`` (the searcher, which trials it has created; a cloudpickle). Tune restores from
the newest name of each. The two must come from the same moment: a searcher state newer than the experiment state
names trials the experiment state lacks, and Tune would never run them. :func:`repair_before_restore` makes sure the
newest pair is readable:

1. when a file of it is damaged, the pair is replaced by the complete pair of Ray's staging folder on this machine
   (same names, both readable), else
2. the whole newest pair is set aside (renamed ``damaged-<name>``, which Tune no longer matches) and the previous
   session's pair is used: trials then continue from their newest checkpoints on disk, and MLflow keeps each
   iteration once (:mod:`mp3rl.platform.trial` skips steps already logged);
3. with no readable pair left it raises :class:`SweepError` naming the files, before any compute.
"""

from __future__ import annotations

import fnmatch
import os
import shutil
import tempfile
from pathlib import Path

from mp3rl.platform.sweep_spec import SweepError

EXPERIMENT_PATTERN = "experiment_state-*.json"
SEARCHER_PATTERN = "basic-variant-state-*.json"
SET_ASIDE_PREFIX = "damaged-"


def readable(path: Path) -> bool:
    """Whether Tune state file ``path`` is complete: the experiment state is a JSON document, the searcher state a
    cloudpickle (despite its ``.json``)."""
    import json

    import ray.cloudpickle as cloudpickle

    try:
        if fnmatch.fnmatch(path.name, EXPERIMENT_PATTERN):
            json.loads(path.read_bytes())  # its embedded pickles are not decoded: that would run their code
        else:
            with open(path, "rb") as f:
                cloudpickle.load(f)
    except Exception:
        return False
    return True


def _session_of(name: str) -> str | None:
    for pattern in (EXPERIMENT_PATTERN, SEARCHER_PATTERN):
        if fnmatch.fnmatch(name, pattern):
            prefix = pattern.split("*")[0]
            return name[len(prefix) : -len(".json")]
    return None


def sessions(run_dir: Path) -> list[tuple[str, list[Path]]]:
    """Tune sessions that left an experiment state in ``run_dir``, newest first (Tune's order: the largest name),
    each with its files (the experiment state first, then the searcher state if any)."""
    by_session: dict[str, list[Path]] = {}
    for path in run_dir.iterdir():
        session = _session_of(path.name)
        if session is not None and path.is_file():
            by_session.setdefault(session, []).append(path)
    found = []
    for session, files in by_session.items():
        if any(fnmatch.fnmatch(p.name, EXPERIMENT_PATTERN) for p in files):
            files.sort(key=lambda p: not fnmatch.fnmatch(p.name, EXPERIMENT_PATTERN))
            found.append((session, files))
    return sorted(found, key=lambda item: item[0], reverse=True)


def ray_staging_roots() -> list[Path]:
    """Where Ray sessions on this machine keep their files: ``$RAY_TMPDIR`` or the system temp folder, ``/ray``."""
    base = Path(os.environ.get("RAY_TMPDIR") or tempfile.gettempdir()) / "ray"
    return [base]


def staging_pair(sweep_name: str, file_names: list[str], roots: list[Path]) -> Path | None:
    """The newest staging folder of sweep ``sweep_name`` under ``roots`` (Ray sessions' ``driver_artifacts``) that
    holds every one of ``file_names``, each readable; or None."""
    folders: list[Path] = []
    for root in roots:
        folders += root.glob(f"session_*/artifacts/*/{sweep_name}/driver_artifacts")
    folders.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    for folder in folders:
        if all((folder / name).is_file() and readable(folder / name) for name in file_names):
            return folder
    return None


def _files_were(paths: list[Path]) -> str:
    """``Tune state file A was`` or ``Tune state files A, B were``: the start of a note on damaged files."""
    names = ", ".join(p.name for p in paths)
    return f"Tune state file {names} was" if len(paths) == 1 else f"Tune state files {names} were"


def repair_before_restore(run_dir: Path, roots: list[Path] | None = None) -> list[str]:
    """Make the newest Tune state of the sweep in ``run_dir`` readable (see the module docstring); returns one line
    per change made, for the user. Raises :class:`SweepError` (field ``NAME``) when no readable state is left."""
    roots = ray_staging_roots() if roots is None else roots
    notes: list[str] = []
    found = sessions(run_dir)
    for session, files in found:
        damaged = [p for p in files if not readable(p)]
        if not damaged:
            return notes
        staged = staging_pair(run_dir.name, [p.name for p in files], roots)
        if staged is not None:
            for path in files:
                tmp = path.with_name(f".repair-{path.name}")
                shutil.copyfile(staged / path.name, tmp)
                os.replace(tmp, path)
            notes.append(
                f"{_files_were(damaged)} cut short (driver killed while copying): the state of session {session} "
                f"restored from Ray's complete copy in {staged}"
            )
            return notes
        for path in files:
            path.rename(path.with_name(SET_ASIDE_PREFIX + path.name))
        names = ", ".join(p.name for p in damaged)
        notes.append(
            f"Tune state of session {session} is unreadable ({names}; driver killed while writing it): "
            f"set aside as {SET_ASIDE_PREFIX}*, continuing from the session before it"
        )
    if found:
        raise SweepError(
            "NAME",
            f"every Tune state file in {run_dir} is unreadable (set aside as {SET_ASIDE_PREFIX}*); the trials' "
            "checkpoints and MLflow runs are intact, but Tune cannot tell which trials it made: run the sweep "
            "under another name (or remove the folder) to start it again",
        )
    return notes
