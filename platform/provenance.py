"""Provenance of a run: which code, libraries, numerics and machine made it, as MLflow tags and artifacts.

Every trial's MLflow run carries (MLflow's own tag names where MLflow has one):

* ``mlflow.source.git.commit``, ``mlflow.source.git.branch``, ``mlflow.source.name`` (the command that started the
  sweep), ``mlflow.source.type`` (``LOCAL``); ``mp3rl.git.dirty`` ("true" / "false" / "unknown") and, on a dirty
  tree, the uncommitted change as artifact :data:`DIFF_ARTIFACT` (``git diff HEAD`` plus the untracked files' names);
* ``mp3rl.version`` and ``mp3rl.versions.<library>`` for Python and every library a number depends on;
* ``mp3rl.blas.<library>``: each BLAS / OpenMP library loaded in the process (threadpoolctl: implementation,
  version, the CPU kernel it selected, threads), and ``mp3rl.numerics.<VAR>`` for the environment variables that
  choose kernels (``OPENBLAS_CORETYPE``, ``MKL_CBWR``, ``ATEN_CPU_CAPABILITY``, ...), with torch's CPU capability;
* ``mp3rl.host``, ``mp3rl.cpu`` (model name), ``mp3rl.platform`` (OS and machine);
* ``mp3rl.sweep_file.sha256`` and the sweep file itself as artifact :data:`SWEEP_FILE_ARTIFACT`.

The git fields describe the source tree the ``mp3rl`` package was imported from (an editable install's checkout); an
installed wheel has no git tree and says ``unknown``. The fields are collected in the process that opens the run
(the trial's driver); the rollout actors and the learner import the same installation on a laptop, and on a cluster
the nodes are expected to run one image (``mp3rl report`` warns when runs differ).
"""

from __future__ import annotations

import hashlib
import os
import platform
import socket
import subprocess
import sys
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from mp3rl.analysis import run_schema as schema

GIT_COMMIT_TAG, GIT_BRANCH_TAG = schema.GIT_COMMIT_TAG, schema.GIT_BRANCH_TAG
SOURCE_NAME_TAG, SOURCE_TYPE_TAG = schema.SOURCE_NAME_TAG, schema.SOURCE_TYPE_TAG
DIRTY_TAG, VERSION_TAG, VERSIONS_PREFIX = schema.DIRTY_TAG, schema.VERSION_TAG, schema.VERSIONS_PREFIX
BLAS_PREFIX, NUMERICS_PREFIX = schema.BLAS_PREFIX, schema.NUMERICS_PREFIX
HOST_TAG, CPU_TAG, PLATFORM_TAG = schema.HOST_TAG, schema.CPU_TAG, schema.PLATFORM_TAG
SWEEP_FILE_HASH_TAG, CHANGED_ON_RESUME_TAG = schema.SWEEP_FILE_HASH_TAG, schema.CHANGED_ON_RESUME_TAG
DIFF_ARTIFACT, SWEEP_FILE_ARTIFACT = schema.DIFF_ARTIFACT, schema.SWEEP_FILE_ARTIFACT

#: the distributions whose versions are recorded (``mp3rl.versions.<name>``)
LIBRARIES = ("torch", "numpy", "scipy", "mujoco", "gymnasium", "metaworld", "ray", "mlflow", "threadpoolctl")
#: environment variables that select numeric kernels or their reproducibility modes
NUMERICS_VARIABLES = (
    "OPENBLAS_CORETYPE",
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_CBWR",
    "MKL_NUM_THREADS",
    "MKL_ENABLE_INSTRUCTIONS",
    "ATEN_CPU_CAPABILITY",
)


def source_root() -> Path:
    """The folder the ``mp3rl`` package's modules are imported from (the checkout of an editable install)."""
    import mp3rl.platform

    return Path(mp3rl.platform.__path__[0]).resolve().parent


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(source_root()), *args], capture_output=True, text=True, timeout=30, check=False
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout if out.returncode == 0 else None


def git_state() -> tuple[str, str, str, str | None]:
    """``(commit, branch, dirty, diff)`` of the source tree: dirty is "true" / "false" / "unknown" (no git tree),
    diff the uncommitted change (``git diff HEAD`` and the untracked files' names) or ``None`` when clean."""
    commit = _git("rev-parse", "HEAD")
    if commit is None:
        return "unknown", "unknown", "unknown", None
    branch = (_git("rev-parse", "--abbrev-ref", "HEAD") or "unknown").strip()
    diff = _git("diff", "HEAD", "--no-color", "--", ".") or ""
    untracked = _git("ls-files", "--others", "--exclude-standard", "--", ".") or ""
    if untracked.strip():
        diff += "\n# untracked files (not in the diff above):\n" + "".join(f"#   {n}\n" for n in untracked.splitlines())
    dirty = bool(diff.strip())
    return commit.strip(), branch, "true" if dirty else "false", diff if dirty else None


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, :func:`platform.processor` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def blas_tags() -> dict[str, str]:
    """``mp3rl.blas.<prefix>`` per BLAS / OpenMP library loaded in this process (numpy and torch loaded first, so
    that their libraries are among them): ``"<implementation> <version> kernel=<architecture> threads=<n>"``."""
    import numpy  # noqa: F401  (loads numpy's BLAS)
    import torch
    from threadpoolctl import threadpool_info

    tags = {}
    for lib in threadpool_info():
        name = lib.get("prefix") or lib.get("internal_api") or "unknown"
        value = f"{lib.get('internal_api')} {lib.get('version') or ''} kernel={lib.get('architecture') or '-'}"
        tags[f"{BLAS_PREFIX}{name}"] = f"{' '.join(value.split())} threads={lib.get('num_threads')}"
    # torch links its BLAS (MKL on x86-64) statically: threadpoolctl cannot see it; torch says which it uses
    config = torch.__config__.show()
    blas = next((p.split("=", 1)[1] for p in config.replace(",", " ").split() if p.startswith("BLAS_INFO=")), "?")
    tags[f"{BLAS_PREFIX}torch"] = f"{blas} (static) cpu_capability={torch.backends.cpu.get_cpu_capability()}"
    return tags


def cpu_isa() -> str:
    """The widest x86-64 vector extension this CPU reports (``avx512f``, ``avx2``, ``avx``, ``sse4_2``; ``unknown``
    off Linux / x86-64): what MKL and torch's kernels dispatch on when no variable forces a level."""
    try:
        flags = next(
            (
                line.split(":", 1)[1].split()
                for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("flags")
            ),
            [],
        )
    except OSError:
        return "unknown"
    return next((isa for isa in ("avx512f", "avx2", "avx", "sse4_2") if isa in flags), "unknown")


def numerics_tags() -> dict[str, str]:
    """``mp3rl.numerics.<VAR>`` = the variable's value in this process (``unset`` where it is not set), and
    ``mp3rl.numerics.cpu_isa`` (:func:`cpu_isa`)."""
    tags = {f"{NUMERICS_PREFIX}{v}": os.environ.get(v, "unset") for v in NUMERICS_VARIABLES}
    tags[f"{NUMERICS_PREFIX}cpu_isa"] = cpu_isa()
    return tags


_command_line: list[str] | None = None


def set_command_line(argv: list[str]) -> None:
    """Record the ``mp3rl`` command this process runs (its arguments without the program name), for
    ``mlflow.source.name``; :func:`mp3rl.platform.cli.main` calls it."""
    global _command_line
    _command_line = list(argv)


def command_line() -> str:
    """``mp3rl <arguments>`` of the command this process runs (:func:`set_command_line`, else ``sys.argv``)."""
    import shlex

    argv = _command_line if _command_line is not None else sys.argv[1:]
    return " ".join(["mp3rl", *(shlex.quote(a) for a in argv)])


@lru_cache(maxsize=1)
def _process_fields() -> tuple[tuple[tuple[str, str], ...], str | None]:
    commit, branch, dirty, diff = git_state()
    tags = {
        GIT_COMMIT_TAG: commit,
        GIT_BRANCH_TAG: branch,
        SOURCE_TYPE_TAG: "LOCAL",
        DIRTY_TAG: dirty,
        VERSION_TAG: _version("mp3rl"),
        f"{VERSIONS_PREFIX}python": platform.python_version(),
        **{f"{VERSIONS_PREFIX}{lib}": _version(lib) for lib in LIBRARIES},
        **blas_tags(),
        **numerics_tags(),
        HOST_TAG: socket.gethostname(),
        CPU_TAG: cpu_model(),
        PLATFORM_TAG: platform.platform(),
    }
    return tuple(sorted(tags.items())), diff


def run_provenance(source_name: str | None = None, sweep_file: str | None = None) -> tuple[dict[str, str], dict]:
    """``(tags, artifacts)`` for a run made in this process: the tags above, and ``{artifact path: text}`` (the
    diff of a dirty tree, the sweep file). ``source_name``: the command that started it (``mlflow.source.name``;
    default: :func:`command_line`); ``sweep_file``: the sweep file's text."""
    fields, diff = _process_fields()
    tags = dict(fields)
    tags[SOURCE_NAME_TAG] = (source_name or command_line())[:500]
    artifacts = {}
    if diff is not None:
        artifacts[DIFF_ARTIFACT] = diff
    if sweep_file is not None:
        tags[SWEEP_FILE_HASH_TAG] = hashlib.sha256(sweep_file.encode()).hexdigest()
        artifacts[SWEEP_FILE_ARTIFACT] = sweep_file
    return tags, artifacts


def differences(recorded: dict[str, str], current: dict[str, str]) -> list[tuple[str, str, str]]:
    """``[(tag, recorded value, current value)]`` for the compared tags (:data:`~mp3rl.analysis.run_schema.COMPARED_PROVENANCE_PREFIXES`) that differ (``"-"`` where absent)."""
    a, b = schema.compared_provenance(recorded), schema.compared_provenance(current)
    return [(k, a.get(k, "-"), b.get(k, "-")) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
