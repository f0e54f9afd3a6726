"""The headline check of exact resume (``mp3rl bench chaos``, a ``full`` test): a 12-trial sweep of PPO, SAC, MP3
and MP3-BB run once calmly and once with rollout actors and learners SIGKILLed at random moments, its driver
SIGKILLed and the sweep finished by ``mp3rl resume``, gives run by run the same MLflow metric histories."""

from __future__ import annotations

import pytest

from mp3rl.platform.bench import chaos


@pytest.mark.full
def test_a_sweep_under_chaos_logs_the_calm_sweeps_histories(ray_address, workdir, capsys):
    code = chaos.main(["--ray-address", ray_address, "--seeds", "3", "--kills", "6", "--keep", str(workdir)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "runs identical 12/12" in out
    assert "1 driver (then mp3rl resume)" in out
