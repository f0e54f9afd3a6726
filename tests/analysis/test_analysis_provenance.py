"""The report's provenance table and its warnings when one comparison mixes commits, dirty trees or libraries."""

from __future__ import annotations

import numpy as np
import pandas as pd

from mp3rl.analysis.provenance import mixing_warnings, parse, provenance_table

A = "a" * 40
B = "b" * 40


def _prov(commit: str, dirty: str = "false", torch: str = "2.13.0+cpu", kernel: str = "Haswell") -> str:
    tags = {
        "mlflow.source.git.commit": commit,
        "mp3rl.git.dirty": dirty,
        "mp3rl.versions.torch": torch,
        "mp3rl.versions.numpy": "2.4.6",
        "mp3rl.versions.mujoco": "3.3.0",
        "mp3rl.blas.libscipy_openblas": f"openblas 0.3.31 kernel={kernel} threads=1",
    }
    return "; ".join(f"{k}={v}" for k, v in sorted(tags.items()))


def _runs(rows):
    return pd.DataFrame(
        [
            {
                "experiment": exp,
                "label": label,
                "run_name": f"{label}/t/seed{i}",
                "provenance": prov,
                "resume": resume,
                "excluded": np.nan,
            }
            for i, (exp, label, prov, resume) in enumerate(rows)
        ]
    )


def test_one_provenance_gives_one_row_and_no_warning():
    runs = _runs([("reacher5d", "ppo", _prov(A), None), ("reacher5d", "mp3-bb", _prov(A), "exact")])
    table = provenance_table(runs)
    assert len(table) == 1 and table.iloc[0]["runs"] == 2 and table.iloc[0]["commit"] == A[:12]
    assert table.iloc[0]["labels"] == "mp3-bb, ppo" and table.iloc[0]["versions.torch"] == "2.13.0+cpu"
    assert mixing_warnings(runs) == []
    assert parse(_prov(A))["mp3rl.blas.libscipy_openblas"] == "openblas 0.3.31 kernel=Haswell threads=1"


def test_mixed_commits_dirty_trees_kernels_and_approximate_resumes_are_named():
    runs = _runs(
        [
            ("reacher5d", "ppo", _prov(A), None),
            ("reacher5d", "mp3-bb", _prov(B, dirty="true", kernel="SkylakeX"), None),
            ("box_pushing", "mp3", _prov(A), "approximate"),
        ]
    )
    table = provenance_table(runs)
    assert len(table) == 2 and "blas.libscipy_openblas" in table.columns  # the kernel differs between the rows
    warnings = mixing_warnings(runs)
    assert warnings[0].startswith("experiment reacher5d: its 2 runs mix commits aaaaaaaaaaaa, bbbbbbbbbbbb")
    assert "1 run(s) from a source tree with uncommitted changes" in warnings[0]
    assert "different blas.libscipy_openblas" in warnings[0]
    assert not any(w.startswith("experiment box_pushing") for w in warnings)  # one commit there
    assert warnings[-1].startswith("1 run(s) continued after an approximate resume") and "mp3/t/seed2" in warnings[-1]


def test_runs_without_provenance_form_their_own_group():
    runs = _runs([("reacher5d", "ppo", None, None), ("reacher5d", "sac", _prov(A), None)])
    assert sorted(provenance_table(runs)["commit"]) == ["(not recorded)", A[:12]]
    assert mixing_warnings(runs)[0].startswith("experiment reacher5d: its 2 runs mix commits (not recorded)")
