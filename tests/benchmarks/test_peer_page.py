"""The peer-validation page's rows, written from the reports in docs/peer/ alone (no Stable-Baselines3 needed)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mp3rl.platform.bench import peer, peer_page

REPO = Path(__file__).resolve().parents[2]


def test_the_committed_page_holds_the_rows_of_the_committed_reports():
    page = (REPO / "docs" / "peers.md").read_text()
    rows = page.split(peer_page.ROWS_START, 1)[1].split(peer_page.ROWS_END, 1)[0].strip()
    assert rows == peer_page.rows_markdown(REPO / "docs" / "peer"), "rerun: mp3rl bench peer --page docs/peers.md"


def test_a_row_states_each_sides_final_return_over_seeds_and_the_recorded_command(tmp_path):
    report = json.loads((REPO / "docs" / "peer" / "sac_reacher5d_25k_table1.json").read_text())
    report |= {"command": "mp3rl bench peer --algorithm sac --seeds 0 1 2", "date": "DATE", "overrides": {}}
    cells, curves = peer_page.row(report)
    finals = {side: [r["eval_return"][-1] for r in report["runs"][side].values()] for side in ("mp3rl", "sb3")}
    for side in ("mp3rl", "sb3"):
        assert f"{np.mean(finals[side]):,.1f} ± {np.std(finals[side], ddof=1):,.1f}" in cells
    assert "| `mp3rl bench peer --algorithm sac --seeds 0 1 2` | DATE |" in cells
    assert "(rebuilt from the report)" not in cells and "**pass**" in cells
    assert curves.startswith("- SAC, `mp3rl/Reacher5d-v0` (`table1/sac`) (env steps 0, 5,000,")


def test_a_report_without_a_recorded_command_gets_one_rebuilt_with_what_it_set(tmp_path):
    report = json.loads((REPO / "docs" / "peer" / "ppo_reacher5d_288k_no_value_clip_mp3rl_forms.json").read_text())
    cells, _ = peer_page.row(report)
    assert "--set critic_clip=null --forms mp3rl` (rebuilt from the report)" in cells
    assert "| not recorded |" in cells


def test_page_without_markers_is_refused(tmp_path, capsys):
    page = tmp_path / "peers.md"
    page.write_text("# no markers\n")
    assert peer.main(["--page", str(page)]) == 2
    assert "markers" in capsys.readouterr().err
