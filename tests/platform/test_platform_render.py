"""``mp3rl render``: videos of a policy's deterministic evaluation episodes, step-based and MP,
the MP trajectory figure, the one-line error without a GL backend, and (``full``) the trial's video artifact and
the report embedding it.

Rendering needs an offscreen GL backend: EGL (Debian ``libegl1`` + ``libegl-mesa0``, installed by ``.ci/run``).
"""

from __future__ import annotations

import ctypes.util
import json
import math
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from platform_helpers import train_args

TASK = "mp3rl/BoxPushingDense-v0"  # T = 100 env steps of 0.01 s: a short episode
needs_egl = pytest.mark.skipif(
    ctypes.util.find_library("EGL") is None, reason="no EGL library (apt-get install -y libegl1 libegl-mesa0)"
)


def write_checkpoint(directory: Path, algorithm: str, task: str, seed: int = 0) -> Path:
    """A checkpoint in :meth:`TrialSession.save`'s format holding a freshly initialised (untrained) policy."""

    from mp3rl.platform import algorithm_catalog, checkpoints
    from mp3rl.platform.sweep_spec import TrialSpec

    trial = TrialSpec("t0000", algorithm.upper(), algorithm, task, seed, {}, {}, 1000)
    algo = algorithm_catalog.resolve(algorithm, task).build(seed)
    checkpoints.write_state(
        directory,
        {
            "loop": {"algorithm": algo.state_dict(), "iteration": 0, "env_steps": 0, "actor_restarts": 0},
            "run_id": None,
            "trial": asdict(trial),
            "metric_step": -1,
            "last_metrics": {},
        },
    )
    return directory


def reference_evaluation(checkpoint: Path) -> dict:
    """Evaluation episode 0 exactly as the platform's rollout actors run it (no rendering)."""
    from mp3rl.algorithms import sampling
    from mp3rl.platform import algorithm_catalog
    from mp3rl.platform.render import load_checkpoint_state

    state = load_checkpoint_state(checkpoint)
    trial = state["trial"]
    resolved = algorithm_catalog.resolve(trial["algorithm"], trial["task"], trial["overrides"])
    algo = resolved.build(trial["seed"])
    algo.load_state_dict(state["loop"]["algorithm"])
    worker = sampling.RolloutWorker(
        trial["task"], resolved.env_kwargs, algo.sample_kind, 1, 0, trial["seed"], algo.make_policy(), num_threads=None
    )
    try:
        return worker.evaluate(algo.policy_weights(), 0, [0], deterministic=True)[0]
    finally:
        worker.close()


def _render(*args: str, gl: str = "egl", cwd: Path | None = None) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).parent / "mp3rl"
    return subprocess.run(
        [str(exe), "render", *args],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "MUJOCO_GL": gl},
        cwd=cwd or Path(args[0]).parent,
    )


def _episode_line(stdout: str) -> dict:
    line = [ln for ln in stdout.splitlines() if ln.startswith("episode 0:")][0]
    ret = float(line.split("return ")[1].split(",")[0])
    length = int(line.split(", ")[1].split(" env steps")[0])
    frames = int(line.split(", ")[-1].split(" frames")[0])
    return {"return": ret, "length": length, "frames": frames}


def _stride(task: str) -> int:
    import mp3rl.envs as E

    env = E.make(task)
    dt = env.unwrapped.dt
    env.close()
    return math.ceil((1.0 / dt) / 30.0)


def _render_untrained(tmp_path: Path, algorithm: str, suffix: str) -> tuple[subprocess.CompletedProcess, dict, Path]:
    """Render evaluation episode 0 of an untrained ``algorithm`` policy on :data:`TASK` at 160x128 into
    ``<algorithm><suffix>``; checks it succeeded with the episode the platform's own evaluation runs (length 100,
    same return). Returns the process, its episode line and the video path."""
    ckpt = write_checkpoint(tmp_path / algorithm, algorithm, TASK)
    out = tmp_path / f"{algorithm}{suffix}"
    proc = _render(str(ckpt), "--out", str(out), "--size", "160x128")
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = _episode_line(proc.stdout)
    ref = reference_evaluation(ckpt)
    assert got["length"] == ref["length"] == 100 and got["return"] == pytest.approx(ref["return"], abs=5e-4)
    return proc, got, out


@pytest.mark.full  # the default run renders the MP policy below; this one adds the step-based path and GIF
@needs_egl
def test_render_step_based_policy_to_gif(tmp_path):
    import imageio.v2 as imageio

    proc, got, out = _render_untrained(tmp_path, "ppo", ".gif")
    frames = imageio.mimread(out)
    assert len(frames) == got["frames"] == 1 + 100 // _stride(TASK)  # the reset frame + every stride-th step
    assert frames[0].shape[:2] == (128, 160)
    assert np.ptp(np.asarray(frames[0], dtype=float)) > 0  # not a blank image
    assert "trajectory:" not in proc.stdout  # a step-based policy has no MP trajectory


@needs_egl
def test_render_mp_policy_to_mp4_with_trajectory_figure(tmp_path):
    import imageio.v2 as imageio

    proc, got, out = _render_untrained(tmp_path, "mp3", ".mp4")
    reader = imageio.get_reader(out)
    assert reader.count_frames() == got["frames"] == 1 + 100 // _stride(TASK)  # MP: frames inside the segments
    reader.close()
    figure = tmp_path / "mp3-trajectory.png"
    assert f"trajectory: {figure}" in proc.stdout and figure.stat().st_size > 10_000


def test_render_without_a_gl_backend_fails_in_one_line(tmp_path):
    if ctypes.util.find_library("OSMesa") is not None:
        pytest.skip("OSMesa is installed here: MUJOCO_GL=osmesa would work")
    ckpt = write_checkpoint(tmp_path / "ppo", "ppo", TASK)
    proc = _render(str(ckpt), "--out", str(tmp_path / "x.mp4"), gl="osmesa")
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        "mp3rl render: error: no OpenGL backend for offscreen rendering (MUJOCO_GL=osmesa"
    )
    assert "apt-get install -y libegl1 libegl-mesa0" in lines[0]
    assert not (tmp_path / "x.mp4").exists()


def test_render_rejects_bad_input(tmp_path):
    proc = _render(str(tmp_path / "nowhere"), "--out", str(tmp_path / "x.mp4"))
    assert proc.returncode == 1 and "neither a checkpoint path nor an MLflow run id" in proc.stderr
    proc = _render(str(tmp_path), "--out", str(tmp_path / "x.avi"))
    assert proc.returncode == 2 and "must end in .mp4 or .gif" in proc.stderr


@pytest.mark.full  # Ray, a training iteration on box pushing, rendering, and a report
@needs_egl
def test_trial_logs_its_video_and_the_report_embeds_it(ray_address, workdir):
    from mlflow.tracking import MlflowClient

    from mp3rl.analysis import report_cli
    from mp3rl.platform import cli

    assert cli.main(train_args(1, {}, algorithm="mp3", task=TASK, name="video", eval_episodes=2)) == 0
    client = MlflowClient(tracking_uri=f"sqlite:///{workdir / 'mlflow.db'}")
    exp = client.get_experiment_by_name("video")
    run = client.search_runs([exp.experiment_id])[0]
    assert run.data.tags["mp3rl.video"] == "evaluation/video.mp4"
    logged = {a.path for a in client.list_artifacts(run.info.run_id, "evaluation")}
    assert logged == {"evaluation/video.mp4", "evaluation/trajectory.png"}
    assert (
        report_cli.main(
            ["video", "--metric", "eval/return", "--out", str(workdir / "rep"), "--reps", "20", "--poi-reps", "20"]
        )
        == 0
    )
    page = (workdir / "rep" / "index.html").read_text()
    assert '<video src="videos/' in page and "trajectory.png" in page
    src = page.split('<video src="')[1].split('"')[0]
    assert (workdir / "rep" / src).stat().st_size > 1000
    print(json.dumps({"video": str(workdir / "rep" / src)}))
