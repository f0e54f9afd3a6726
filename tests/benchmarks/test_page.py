"""``mp3rl bench NAME|all --write PAGE`` (platform/bench/page.py) on fake benchmarks: the page's header and sections
name machine, date and commit, hold the FIGURE lines and the output, and a later write replaces only its sections."""

from __future__ import annotations

import sys

import pytest

from mp3rl.platform import cli
from mp3rl.platform.bench import page

OK = '''"""Fake benchmark A: prints two figures.

More text that is not the description."""
from mp3rl.platform.bench import figure
RUNS = []
def main(argv):
    RUNS.append(list(argv))
    print("table row", len(RUNS))
    figure("a.speed", 2.5 * len(RUNS), "x")
    figure("a.time_ms", 10, "ms")
'''
FAILS = '''"""Fake benchmark B: fails."""
def main(argv):
    print("half done")
    raise RuntimeError("boom")
'''


@pytest.fixture
def fakes(tmp_path, monkeypatch):
    (tmp_path / "c2_fake_a.py").write_text(OK)
    (tmp_path / "c2_fake_b.py").write_text(FAILS)
    monkeypatch.syspath_prepend(str(tmp_path))
    names = {"a": "c2_fake_a", "b": "c2_fake_b", "paired": "c2_fake_b", "peer": "c2_fake_b"}
    monkeypatch.setattr(cli, "BENCHMARKS", names)
    fixed = page.Where("Test CPU, 2 CPUs, Linux x86_64", "2030-01-02 03:04 UTC", "abcdef123456")
    monkeypatch.setattr(page.Where, "here", staticmethod(lambda: fixed))
    yield tmp_path
    for module in set(names.values()):
        sys.modules.pop(module, None)


def _section(text: str, name: str) -> str:
    return text.split(f"<!-- bench: {name} -->", 1)[1].split(f"<!-- /bench: {name} -->", 1)[0]


def test_all_write_records_every_benchmark_but_the_tools_with_provenance(fakes, capsys):
    path = fakes / "docs" / "benchmarks.md"
    assert cli.main(["bench", "all", "--rounds", "1", "--write", str(path)]) == 1  # b failed
    captured = capsys.readouterr()
    assert "table row 1" in captured.out  # still printed while captured
    assert "failed: b (exit 1)" in captured.err and "RuntimeError: boom" in captured.err
    text = path.read_text()
    header = text.split("<!-- bench: header -->", 1)[1].split("<!-- /bench: header -->", 1)[0]
    assert "a, b on Test CPU, 2 CPUs, Linux x86_64, 2030-01-02 03:04 UTC, commit `abcdef123456`" in header
    a = _section(text, "a")
    assert "Fake benchmark A: prints two figures." in a and "More text" not in a
    assert "`mp3rl bench a --rounds 1` on Test CPU" in a and "exit 0" in a
    assert "| `a.speed` | 2.5 | x |" in a and "| `a.time_ms` | 10 | ms |" in a
    assert "table row 1" in a and "--write" not in a
    b = _section(text, "b")
    assert "**exit 1: failed**" in b and "half done" in b and "RuntimeError: boom" in b
    assert "<!-- bench: paired -->" not in text and "<!-- bench: peer -->" not in text


def test_one_benchmark_rewrites_only_its_section_and_keeps_the_notes(fakes):
    path = fakes / "benchmarks.md"
    assert cli.main(["bench", "all", f"--write={path}"]) == 1
    notes = "\n## Notes\n\nHand-written text that a write keeps.\n"
    path.write_text(path.read_text() + notes)
    old_b = _section(path.read_text(), "b")
    assert cli.main(["bench", "a", "--write", str(path)]) == 0
    text = path.read_text()
    assert text.count("<!-- bench: a -->") == 1 and "| `a.speed` | 5 | x |" in _section(text, "a")  # second run
    assert _section(text, "b") == old_b
    assert text.endswith(notes) and "Latest write: a on" in text
    assert text.index("<!-- bench: a -->") < text.index("<!-- bench: b -->")  # replaced where it stood


def test_without_write_nothing_is_captured_and_bad_write_arguments_exit_2(fakes, capsys):
    assert cli.main(["bench", "a", "x"]) == 0
    assert sys.modules["c2_fake_a"].RUNS == [["x"]] and not list(fakes.glob("*.md"))
    assert cli.main(["bench", "a", "--write"]) == 2
    assert "--write: needs the page's path" in capsys.readouterr().err
    assert cli.main(["bench", "peer", "--write", str(fakes / "p.md")]) == 2
    assert "a tool's output" in capsys.readouterr().err and not (fakes / "p.md").exists()


def test_split_write_leaves_the_arguments_after_a_double_dash_alone():
    assert page.split_write(["--base", "HEAD", "--", "envs", "--write", "x.md"]) == (
        ["--base", "HEAD", "--", "envs", "--write", "x.md"],
        None,
    )
    rest, path = page.split_write(["--rounds", "2", "--write", "p.md", "--tasks", "A"])
    assert rest == ["--rounds", "2", "--tasks", "A"] and str(path) == "p.md"
