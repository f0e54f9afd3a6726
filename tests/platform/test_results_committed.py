"""The committed results page against its raw records: every recorded section's numbers recomputed from the
record alone (``mp3rl results --check``). Apart from ``test_results_record.py``, so that the two files' reports
run on different test workers."""

from __future__ import annotations

import pytest

from mp3rl.platform import results


def _recorded_sections() -> list[str]:
    from mp3rl.platform.results_record import has_record

    names = [results.sweep_name(results.SMALL_SWEEPS / e.sweep_file) for e in results.EXPERIMENTS]
    return [n for n in names if has_record(results.REPO / "docs" / "results" / n)]


RECORDED = _recorded_sections()


def test_the_committed_page_has_recorded_sections():
    """The page's sections run since sections keep their raw runs (the rest is named by --check)."""
    assert len(RECORDED) >= 2, RECORDED


@pytest.mark.parametrize("name", RECORDED)
def test_every_number_of_a_recorded_section_is_recomputed_from_its_record(name, capsys):
    """``mp3rl results --check --only NAME`` on the committed page: the section's tables and the page itself
    recomputed from the committed record alone equal the committed ones."""
    assert results.main(["--check", "--only", name]) == 0, capsys.readouterr().err
