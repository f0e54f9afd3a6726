"""``mp3rl sweep``'s progress line shows the elapsed time and the ETA from Tune's trial events (a fake clock and
fake Tune trials: no Ray cluster)."""

from __future__ import annotations

from types import SimpleNamespace

from mp3rl.platform import tune_callbacks


class FakeClock:
    def __init__(self):
        self.t = 500.0

    def __call__(self) -> float:
        return self.t


def fake_trial(tid: str, status: str = "RUNNING", checkpoint=None):
    return SimpleNamespace(
        trial_id="tune-" + tid,
        status=status,
        checkpoint=checkpoint,
        config={"trial": {"trial_id": tid, "label": "A", "task": "task", "seed": 0}},
    )


def test_progress_line_shows_elapsed_and_eta(capsys):
    clock = FakeClock()
    progress = tune_callbacks.Progress("s", 3, {f"t{i}": ("A", 1000) for i in range(3)})
    progress.eta.clock = clock
    progress.eta.started_at = clock.t
    t0, t1 = fake_trial("t0"), fake_trial("t1")
    progress.on_trial_start(0, [t0, t1], t0)
    progress.on_trial_start(0, [t0, t1], t1)
    clock.t += 30
    progress.on_trial_result(1, [t0, t1], t0, {"env_steps": 500})  # 500 env steps in 30 s
    line = capsys.readouterr().out.strip()
    assert line.startswith("[s] trials done 0/3, running 2, failed 0 | env steps 500 | elapsed 30s, ETA ")
    # rate: 500 env steps / 60 trial-seconds (t1 ran 30 s without a result); t0 and t1 left, then t2 on 2 slots
    rate = 500 / 60
    assert f"ETA {tune_sweep_eta((1000 - 500) / rate + 1000 / rate)}" in line
    t0.status = "TERMINATED"
    clock.t += 30
    progress.on_trial_result(2, [t0, t1], t0, {"env_steps": 1000})
    progress.on_trial_complete(2, [t0, t1], t0)
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert "trials done 1/3" in line and "elapsed 1m 00s" in line


def test_restored_trial_counts_from_its_first_result(capsys):
    clock = FakeClock()
    progress = tune_callbacks.Progress("s", 1, {"t0": ("A", 10_000)})
    progress.eta.clock = clock
    trial = fake_trial("t0", checkpoint=object())  # restored from a checkpoint
    progress.on_trial_start(0, [trial], trial)
    clock.t += 100
    progress.on_trial_result(1, [trial], trial, {"env_steps": 8000})
    clock.t += 10
    progress.on_trial_result(2, [trial], trial, {"env_steps": 9000})
    assert progress.eta.eta().rates == {"A": 100.0}  # 1000 env steps in 10 s, not 9000 in 110 s


def tune_sweep_eta(seconds: float) -> str:
    from mp3rl.analysis.eta import format_duration

    return format_duration(seconds)
