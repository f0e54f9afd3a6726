"""``mp3rl bench end-to-end``: its flags, its table, and one real PPO row (``mp3rl train`` and SB3 as processes)."""

from __future__ import annotations

import re

import pytest

from mp3rl.platform.bench import end_to_end


def test_bad_flags_are_named(capsys):
    pytest.importorskip("stable_baselines3")  # without SB3 the benchmark says n/a before reading its flags
    assert end_to_end.main(["--methods", "ppo,td3"]) == 2
    err = capsys.readouterr().err
    assert "--methods" in err and "td3" in err
    assert end_to_end.main(["--rounds", "0"]) == 2
    assert "--rounds" in capsys.readouterr().err


def test_the_table_gives_the_ratios_of_its_times():
    row = end_to_end.Row("ppo", 160_000, train_s=40.0, iterations_s=30.0, sb3_s=50.0, sb3_learn_s=45.0, ray_s=4.0)
    line = end_to_end.format_table([row]).splitlines()[1].split()
    assert line[0] == "ppo" and line[1] == "160,000"
    # SB3 / train, Ray / train, the time outside the iterations, SB3's learn over the iterations
    assert line[-4:] == ["1.25", "10.0%", "25.0%", "1.50"]


def test_one_ppo_iteration_on_both_sides_prints_its_figures(capsys):
    """One iteration of table 1's PPO (16,000 env steps): ``mp3rl train`` and SB3's ``learn()`` both run to the
    end as processes, and the figures are the table's ratios."""
    pytest.importorskip("stable_baselines3")
    assert end_to_end.main(["--methods", "ppo", "--ppo-env-steps", "16000"]) == 0
    out = capsys.readouterr().out
    figures = dict(re.findall(r"^FIGURE end_to_end\.ppo\.(\w+) (\S+) \w+$", out, re.M))
    assert set(figures) == {"sb3_over_train", "ray_share", "startup_share", "sb3_learn_over_iterations"}, out
    train_s, iterations_s, sb3_s, learn_s, ray_s = (float(x) for x in out.split("\nppo ")[-1].split()[1:6])
    assert 0 < iterations_s < train_s and 0 < ray_s < train_s and 0 < learn_s < sb3_s
    assert float(figures["sb3_over_train"]) == pytest.approx(sb3_s / train_s, rel=0.02)
    assert float(figures["ray_share"]) == pytest.approx(ray_s / train_s, rel=0.05)
