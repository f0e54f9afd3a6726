"""Shared by the MuJoCo task tests: gymnasium's full ``check_env`` including rendering, in a child process."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

_CHILD = """\
import mujoco, gymnasium as gym, mp3rl.envs as E
from gymnasium.utils.env_checker import check_env
try:
    mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8)
except Exception:
    raise SystemExit(77)
E.list_tasks()
for env_id in {ids!r}:
    env = gym.make(env_id, render_mode='rgb_array')
    check_env(env.unwrapped)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.std() > 0, env_id
"""


def check_env_with_rendering(ids: list[str]) -> None:
    """Run the render check of ``check_env`` on ``ids`` with MuJoCo's EGL backend; skip where the host has none
    (a child process, because MUJOCO_GL must be set before mujoco is imported)."""
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD.format(ids=list(ids))],
        env={**os.environ, "MUJOCO_GL": "egl"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    if proc.returncode == 77:
        pytest.skip("no EGL OpenGL context on this host")
    assert proc.returncode == 0, proc.stderr[-2000:]
