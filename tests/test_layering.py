"""The import layering rule: ``envs/`` and ``algorithms/`` import neither Ray nor MLflow; none of ``envs/``,
``algorithms/``, ``analysis/`` imports ``mp3rl.platform``.

Two checks: a clean interpreter imports every module of a package and reports which of them first pulled in a
forbidden module (catches indirect imports through third-party code), and a static scan of every import statement
in the folders (catches imports inside functions that the first check never runs).
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {
    "envs": ("ray", "mlflow", "mp3rl.platform"),
    "algorithms": ("ray", "mlflow", "mp3rl.platform"),
    "analysis": ("mp3rl.platform",),
}

IMPORT_ALL = r"""
import importlib, json, pkgutil, sys
package, forbidden = sys.argv[1], json.loads(sys.argv[2])

def bad():
    return sorted(m for m in sys.modules if any(m == f or m.startswith(f + ".") for f in forbidden))

pkg = importlib.import_module(package)
names = [package] + sorted(m.name for m in pkgutil.walk_packages(pkg.__path__, package + "."))
culprits, imported = {}, []
for name in names:
    before = set(bad())
    importlib.import_module(name)
    imported.append(name)
    for m in set(bad()) - before:
        culprits.setdefault(m.split(".")[0] if not m.startswith("mp3rl.") else "mp3rl.platform", name)
print("RESULT" + json.dumps({"imported": imported, "forbidden_loaded": bad(), "culprits": culprits}))
"""


@pytest.mark.parametrize("folder", sorted(FORBIDDEN))
def test_importing_every_module_pulls_in_no_forbidden_package(folder):
    proc = subprocess.run(
        [sys.executable, "-c", IMPORT_ALL, f"mp3rl.{folder}", json.dumps(FORBIDDEN[folder])],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads([ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT")][-1][len("RESULT") :])
    expected = {
        f"mp3rl.{folder}." + ".".join(p.relative_to(ROOT / folder).with_suffix("").parts)
        for p in (ROOT / folder).rglob("*.py")
        if p.name != "__init__.py" and "__pycache__" not in p.parts
    }
    assert expected <= set(result["imported"]), f"modules not imported: {sorted(expected - set(result['imported']))}"
    assert result["forbidden_loaded"] == [], f"first imported by: {result['culprits']}"


def _imports(path: Path, root: Path = ROOT) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import statement in ``path`` (relative imports resolved; the folders
    below ``root`` are the packages ``mp3rl.<folder>``)."""
    rel = path.relative_to(root).with_suffix("").parts
    package = ["mp3rl", *rel[:-1]]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            module = ".".join(base + ([node.module] if node.module else []))
            out.append((node.lineno, module))
            out += [(node.lineno, f"{module}.{alias.name}") for alias in node.names if module == "mp3rl"]
    return out


@pytest.mark.parametrize("folder", sorted(FORBIDDEN))
def test_no_import_statement_names_a_forbidden_package(folder):
    violations = []
    for path in sorted((ROOT / folder).rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        for line, module in _imports(path):
            if any(module == f or module.startswith(f + ".") for f in FORBIDDEN[folder]):
                violations.append(f"{path.relative_to(ROOT)}:{line}: {module}")
    assert violations == []


def test_the_static_check_sees_function_level_relative_and_from_imports(tmp_path):
    probe = tmp_path / "analysis" / "sub" / "probe.py"
    probe.parent.mkdir(parents=True)
    probe.write_text(
        "def f():\n    import ray.tune\n    from .. import loading\n"
        "from mp3rl import platform\nfrom mp3rl.platform.cli import main\n"
    )
    found = _imports(probe, root=tmp_path)
    assert found == [
        (4, "mp3rl"),
        (4, "mp3rl.platform"),
        (5, "mp3rl.platform.cli"),
        (2, "ray.tune"),
        (3, "mp3rl.analysis"),
    ]
