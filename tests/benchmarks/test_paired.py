"""``mp3rl bench paired`` (figure parsing, the base worktree and the namespace folders, on a tiny git repository
with a fake benchmark) and ``mp3rl bench``'s exit status."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from mp3rl.platform import cli
from mp3rl.platform.bench import figure, paired


def test_figure_lines_are_parsed_and_legacy_regexes_only_without_them(capsys):
    figure("a.b_ms", 1.5, "ms")
    figure("a.b_ms", 2.5, "ms")  # printed twice: the last value counts
    figure("rate", 12345.678, "steps/s")
    out = capsys.readouterr().out
    assert "FIGURE a.b_ms 1.5 ms" in out
    legacy = [("x", "steps/s", r"rate:\s+" + paired._NUM)]
    assert paired.parse_figures("noise\n" + out + "rate: 9\n", legacy) == {
        "a.b_ms": (2.5, "ms"),
        "rate": (12345.7, "steps/s"),
    }
    assert paired.parse_figures("bare env loop: 1,234.5\nrate:   12,345\n", legacy) == {"x": (12345.0, "steps/s")}
    assert paired.parse_figures("nothing here", legacy) == {}
    with pytest.raises(ValueError, match="name 'has space'"):
        figure("has space", 1.0, "ms")


def _git(root: Path, *args: str) -> str:
    cmd = ["git", "-c", "user.name=t", "-c", "user.email=t@t", *args]
    return subprocess.run(cmd, cwd=root, check=True, capture_output=True, text=True).stdout


FAKE_BENCH = """
import mp3rl.envs
from mp3rl.platform.bench import figure

def main(argv):
    figure("fake.value", mp3rl.envs.VALUE, "count")
    figure("fake.argc", len(argv), "n")
    return int(argv[0]) if argv and argv[0].isdigit() else 0
"""


@pytest.fixture
def repo(tmp_path):
    """A git repository whose committed envs/ says VALUE = 1 (and has an old benchmark module) and whose working
    tree says VALUE = 2 (old module deleted, the fake benchmark in platform/bench/ not committed)."""
    root = tmp_path / "repo"
    for folder in ("envs", "algorithms", "analysis", "sweeps", "platform/bench"):
        (root / folder).mkdir(parents=True)
    (root / "envs" / "__init__.py").write_text("VALUE = 1\n")
    (root / "envs" / "old_bench.py").write_text(
        "import mp3rl.envs\ndef main(argv):\n    print('value:', mp3rl.envs.VALUE)\n"
    )
    (root / "algorithms" / "__init__.py").write_text("")
    (root / "sweeps" / "x.yaml").write_text("a: 1\n")
    _git(root, "init", "-q")
    _git(root, "add", ".")
    _git(root, "commit", "-q", "-m", "base")
    (root / "envs" / "__init__.py").write_text("VALUE = 2\n")
    (root / "envs" / "old_bench.py").unlink()
    bench = root / "platform" / "bench"
    (bench / "__init__.py").write_text(Path(paired.__file__).with_name("__init__.py").read_text())
    (bench / "fake.py").write_text(textwrap.dedent(FAKE_BENCH))
    return root


def test_paired_runs_the_current_bench_on_the_base_code_and_on_the_working_tree(repo):
    lines = []
    base, current = paired.run_paired(
        repo, "HEAD", "mp3rl.platform.bench.fake", ["x", "y"], repeats=2, log=lines.append
    )
    assert base.figures == {"fake.value": [1.0, 1.0], "fake.argc": [2.0, 2.0]}
    assert current.figures == {"fake.value": [2.0, 2.0], "fake.argc": [2.0, 2.0]}
    assert [ln.split(":")[0].strip() for ln in lines[1:]] == [
        f"run {i} {s}" for i in (1, 2) for s in (base.label, "current")
    ]
    rows = {r["name"]: r for r in paired.comparison(base, current)}
    assert rows["fake.value"]["ratio"] == 2.0 and not rows["fake.value"]["within"]
    assert rows["fake.argc"]["ratio"] == 1.0 and rows["fake.argc"]["within"]
    assert "above the base spread" in paired.format_table(list(rows.values()))
    # the temporary worktree is gone again
    assert len(_git(repo, "worktree", "list").splitlines()) == 1
    lines.clear()
    paired.run_paired(repo, "HEAD", "mp3rl.platform.bench.fake", [], repeats=2, log=lines.append, order="abba")
    assert [ln.split(":")[0].strip() for ln in lines[1:]] == [
        f"run 1 {base.label}",
        "run 1 current",
        "run 2 current",
        f"run 2 {base.label}",
    ]


def test_paired_base_module_runs_from_the_base_tree_alone_and_failures_name_the_side(repo):
    legacy = [("fake.value", "count", r"value: " + paired._NUM)]
    base, current = paired.run_paired(
        repo, "HEAD", "mp3rl.platform.bench.fake", [], repeats=1, base_module="mp3rl.envs.old_bench", legacy=legacy
    )
    assert base.figures == {"fake.value": [1.0]} and current.figures["fake.value"] == [2.0]
    with pytest.raises(RuntimeError, match="base .* exited 3"):
        paired.run_paired(repo, "HEAD", "mp3rl.platform.bench.fake", ["3"], repeats=1, log=lambda _: None)
    # a current benchmark that imports what the base revision lacks: the message says what to do
    (repo / "envs" / "new_module.py").write_text("")
    (repo / "platform" / "bench" / "needs_new.py").write_text("import mp3rl.envs.new_module\n" + FAKE_BENCH)
    with pytest.raises(RuntimeError, match="(?s)No module named 'mp3rl.envs.new_module'.*--base-module old"):
        paired.run_paired(repo, "HEAD", "mp3rl.platform.bench.needs_new", [], repeats=1, log=lambda _: None)
    assert len(_git(repo, "worktree", "list").splitlines()) == 1


def test_paired_cli_rejects_bad_input_with_status_2(capsys):
    for argv, message in (
        (["--", "no-such-bench"], "one of primitives"),
        (["--", "paired"], "one of primitives"),
        (["--base", "no-such-rev-x", "--", "primitives"], "is not a revision"),
        (["--repeats", "0", "--", "primitives"], "--repeats must be >= 1"),
    ):
        with pytest.raises(SystemExit) as exc:
            cli.main(["bench", "paired", *(["--base", "HEAD"] if "--base" not in argv else []), *argv])
        assert exc.value.code == 2 and message in capsys.readouterr().err


@pytest.fixture
def fake_benchmarks(tmp_path, monkeypatch):
    (tmp_path / "c1_fake_ok.py").write_text("def main(argv):\n    print('ok', argv)\n")
    (tmp_path / "c1_fake_fails.py").write_text("def main(argv):\n    return 3\n")
    (tmp_path / "c1_fake_exits.py").write_text("import sys\ndef main(argv):\n    sys.exit(2)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    names = {"ok": "c1_fake_ok", "fails": "c1_fake_fails", "exits": "c1_fake_exits", "paired": "c1_fake_fails"}
    monkeypatch.setattr(cli, "BENCHMARKS", names)
    yield
    for name in names.values():
        sys.modules.pop(name, None)


def test_bench_returns_the_benchmarks_exit_status_and_all_runs_the_rest(fake_benchmarks, capsys):
    assert cli.main(["bench", "ok", "--help", "a"]) == 0
    assert "ok ['--help', 'a']" in capsys.readouterr().out
    assert cli.main(["bench", "fails"]) == 3
    assert cli.main(["bench", "all"]) == 1
    captured = capsys.readouterr()
    assert "== mp3rl bench exits ==" in captured.out and "== mp3rl bench paired ==" not in captured.out
    assert "failed: fails (exit 3), exits (exit 2)" in captured.err
