"""The benchmarks of platform/bench/ run on tiny budgets, print their tables and FIGURE lines, and check their
inputs (their figures themselves are measurements, not test outcomes)."""

from __future__ import annotations

import pytest

from mp3rl.platform.bench import paired


def _figures(out: str) -> dict[str, tuple[float, str]]:
    return paired.parse_figures(out)


def test_primitives_benchmark_runs_and_reports_matching_outputs(capsys):
    from mp3rl.platform.bench import primitives as bench

    rows = bench.run(batches=(1, 4), min_seconds=0.0)
    assert [r["batch"] for r in rows] == [1, 4] and "plan_s" in rows[0]
    for r in rows:
        assert r["diff_same_grid"] < 1e-9 * r["range"]  # MP_PyTorch's scheme on its grid: same numbers
        assert r["diff_default_pos"] < 1e-4 * r["range"]  # our exact basis: its trapezoid error only
    bench.main(["--batches", "1", "--seconds", "0", "--no-wrapper"])
    overhead = bench.wrapper_overhead(ks=(10,), episodes=2, rounds=1)
    assert 0 < overhead[10] < 1e4
    out = capsys.readouterr().out
    assert "mp_pytorch" in out
    figures = _figures(out)
    assert set(figures) == {f"primitives.b1.{n}_ms" for n in ("numpy", "torch", "numpy_shared", "plan", "mp_pytorch")}
    assert all(value > 0 and unit == "ms" for value, unit in figures.values())


def test_env_benchmark_prints_all_three_variants(capsys):
    from mp3rl.platform.bench import envs as bench

    results = bench.measure(["mp3rl/Reacher5d-v0"], "prodmp", seconds=0.05, rounds=1, log=lambda _: None, batch=3)
    res = results["mp3rl/Reacher5d-v0"]
    assert res["replan_every"] == 25
    for kind in ("step", "black_box", "replan"):
        assert res[kind]["steps_per_s"] > 0, kind
    # black-box: one segment per episode; replanning: 8 segments of 25 steps per 200-step episode
    assert res["black_box"]["segments_per_s"] == pytest.approx(res["black_box"]["episodes_per_s"])
    assert res["replan"]["segments_per_s"] == pytest.approx(8 * res["replan"]["episodes_per_s"])
    bench.report(results, "prodmp")
    out = capsys.readouterr().out
    assert "mp3rl/Reacher5d-v0" in out and "fancy_gym" in out and "26.8" in out
    figures = _figures(out)
    for kind in ("step", "black_box", "replan"):
        value, unit = figures[f"envs.mp3rl/Reacher5d-v0.{kind}_steps_per_s"]
        assert value == pytest.approx(res[kind]["steps_per_s"], rel=1e-5) and unit == "steps/s"
    assert "envs.mp3rl/Reacher5d-v0.replan_over_replayed_step" in figures
    assert res["batch"] == 3
    # three envs stepped together: 3 segments per batch step, of 200 (black-box) or 25 env steps
    assert res["black_box_batch"]["segments_per_s"] == pytest.approx(res["black_box_batch"]["episodes_per_s"])
    assert res["replan_batch"]["segments_per_s"] == pytest.approx(8 * res["replan_batch"]["episodes_per_s"])
    assert "M envs stepped together" in out
    for kind in ("black_box", "replan", "black_box_batch", "replan_batch"):
        # the physics floor of the same trajectories bounds the MP variant
        floor = res[kind]["physics_floor_steps_per_s"]
        assert floor > res[kind]["steps_per_s"], kind
        assert figures[f"envs.mp3rl/Reacher5d-v0.{kind}_over_physics_floor"][0] == pytest.approx(
            res[kind]["steps_per_s"] / floor, rel=1e-5
        )
    # the floor goal is checked against the same ratios, for one env and for the M envs
    targets = out[out.index("targets (MP rollouts >= 0.80 of the physics floor") :]
    for label, kinds in (("one env", ("black_box", "replan")), ("M envs (M=3)", ("black_box_batch", "replan_batch"))):
        line = next(t for t in targets.splitlines() if t.strip().startswith(f"mp3rl/Reacher5d-v0, {label}:"))
        for kind in kinds:
            value = res[kind]["steps_per_s"] / res[kind]["physics_floor_steps_per_s"]
            assert f"{value:.2f} ({'met' if value >= 0.8 else 'NOT met'})" in line, (kind, line)
    with pytest.raises(SystemExit):
        bench.main(["--tasks", "NoSuchTask"])


def test_projections_benchmark_runs_and_prints_rows(capsys):
    from mp3rl.platform.bench import projections as bench

    bench.main(["--batches", "1,4", "--dims", "3", "--repeats", "1", "--rounds", "2", "--scipy-states", "2"])
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines() if line.startswith(("full ", "diag "))]
    assert len(rows) == 4 and all("x" in row for row in rows)
    # full rows carry the eigvalsh floor ratios (forward, forward+backward, chain, Newton evaluation)
    assert all(row.count("x") >= 6 for row in rows if row.startswith("full "))
    assert "single covariance forward+backward d=3" in out
    figures = _figures(out)
    assert set(figures) == {
        f"projections.{kind}.b{n}.d3.{what}_ms"
        for kind in ("full", "diag")
        for n in (1, 4)
        for what in (("fwd", "fwd_bwd", "eig") if kind == "full" else ("fwd", "fwd_bwd"))
    }
    with pytest.raises(ValueError, match="--kinds"):
        bench.main(["--kinds", "dense"])


def test_analysis_benchmark_runs_on_the_loaders_run_table_and_prints_its_figures(capsys):
    """A small synthetic store through every step of the report (its run table has the loader's columns, so a
    column added to the loader cannot leave the benchmark behind); the IQMs follow the labels' ceilings."""
    import re

    from mp3rl.platform.bench import analysis as bench

    bench.main(["--labels", "2", "--tasks", "3", "--seeds", "3", "--evals", "5", "--reps", "50"])
    out = capsys.readouterr().out
    assert {"analysis.write_report_cpu_s", "analysis.probability_of_improvement_cpu_s"} <= set(_figures(out))
    iqm = {label: float(v) for label, v in re.findall(r"IQM (algo\d): ([-\d.]+) \[", out)}
    assert set(iqm) == {"algo0", "algo1"} and iqm["algo0"] > iqm["algo1"]


@pytest.mark.full  # two demo sweeps (Ray started and stopped by the benchmark): about two minutes
def test_iteration_benchmark_runs_both_settings_and_prints_ratios(capsys):
    from mp3rl.platform.bench import iteration as bench

    bench.main(["--budget", "20000", "--seeds", "1"])
    out = capsys.readouterr().out
    for label in ("MP3-BB", "PPO"):
        assert f"FIGURE iteration.{label}.overlap_over_sequential " in out
        assert out.count(f"  {label:8s} ") == 2  # a row in sequence and one overlapped
    assert "FIGURE iteration.sweep_wall_overlap_over_sequential " in out
