"""Videos the right way up: the first frame of every task family, through the camera ``mp3rl render`` films it with,
has world up at the top of the image and the camera's right on the right (not mirrored); Meta-World's ``corner``
cameras, which point their image y axis at the floor, are turned upright both by ``mp3rl render`` and by
:meth:`MetaWorldTask.render`, which then matches an upright-by-construction reference frame of the same view.

The frames are taken in a child process (``video_orientation_probe.py``) with ``MUJOCO_GL=egl``: MuJoCo picks its GL
backend when it is first imported, and this process may have imported it without one.
"""

from __future__ import annotations

import ctypes.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
needs_egl = pytest.mark.skipif(
    ctypes.util.find_library("EGL") is None, reason="no EGL library (apt-get install -y libegl1 libegl-mesa0)"
)

#: One step-based task per task env class with a MuJoCo scene (the MP variants film the same task env).
FAMILIES = {
    "Reacher5dEnv": "mp3rl/Reacher5d-v0",
    "BoxPushingEnv": "mp3rl/BoxPushingDense-v0",
    "HopperJumpEnv": "mp3rl/HopperJump-v0",
    "BeerPongEnv": "mp3rl/BeerPong-v0",
    "TableTennisEnv": "mp3rl/TableTennis-v0",
    "MetaWorldTask": "mp3rl/MetaWorld-drawer-close-v3",
}
MARKER_OFFSET_PX = 20  # the 0.15 m marker offsets are 30-45 px at 1 m from the camera in a 320x240 frame


def _probe(kind: str, *args: str) -> dict:
    proc = subprocess.run(
        [sys.executable, str(HERE / "video_orientation_probe.py"), kind, *args],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "MUJOCO_GL": "egl"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_every_task_class_with_a_mujoco_scene_is_probed():
    """A new task family must be added to :data:`FAMILIES` (and so to the orientation test) to be filmed."""
    from gymnasium.envs.registration import load_env_creator

    from mp3rl.envs import list_tasks, task_spec
    from mp3rl.platform.render import renderable

    classes = set()
    for task_id in list_tasks():
        entry = task_spec(task_id).entry_point
        entry = load_env_creator(entry) if isinstance(entry, str) else entry
        if renderable(task_id) is None and entry.__name__ != "PointReachEnv":  # PointReach: no MuJoCo scene
            classes.add(entry.__name__)
    assert classes == set(FAMILIES)


def _assert_upright(name: str, got: dict) -> None:
    green, red, blue = got["green"], got["red"], got["blue"]
    assert None not in (green, red, blue), f"{name}: a marker is out of view: {got}"
    assert red[0] < green[0] - MARKER_OFFSET_PX, f"{name}: world up is not up in the frame: {got}"
    assert abs(red[1] - green[1]) < 5, f"{name}: the frame is rolled: {got}"
    assert blue[1] > green[1] + MARKER_OFFSET_PX, f"{name}: the frame is mirrored left-right: {got}"
    assert abs(blue[0] - green[0]) < 5, f"{name}: the frame is rolled: {got}"


@needs_egl
def test_first_frame_of_every_task_family_is_upright():
    corner = FAMILIES["MetaWorldTask"] + "@corner"
    got = _probe("markers", *FAMILIES.values(), corner)
    for task in FAMILIES.values():
        _assert_upright(task, got[task])
        assert not got[task]["turned"]  # the chosen cameras are upright as MuJoCo renders them
    assert got[FAMILIES["HopperJumpEnv"]]["camera"] == "track"
    assert got[FAMILIES["MetaWorldTask"]]["camera"] == "free"
    # Meta-World's own corner camera: upside down as rendered (the bug: red below green), upright once turned
    _assert_upright(corner, got[corner])
    assert got[corner]["turned"]
    assert got[corner]["red_unturned"][0] > got[corner]["green"][0] + MARKER_OFFSET_PX


@needs_egl
def test_metaworld_render_is_upright_against_a_reference_view():
    """:meth:`MetaWorldTask.render` vs MuJoCo's free camera (up = world +z) at the same pose and field of view: mean
    absolute difference in 0..255 units per channel."""
    got = _probe("metaworld", "corner", "corner3", "behindGripper")
    # corner: upside down and unrolled, so turned it is the reference view (same pixels up to rounding)
    assert got["corner"]["render_vs_reference"] < 1.0
    assert got["corner"]["unturned_vs_reference"] > 20.0 and got["corner"]["vertical_flip_vs_reference"] > 20.0
    # corner3: upside down and rolled by ~5 degrees, so the turned frame is only the closest of the three
    c3 = got["corner3"]
    assert c3["render_vs_reference"] < 0.5 * min(c3["unturned_vs_reference"], c3["vertical_flip_vs_reference"])
    # behindGripper: upright already, left as Meta-World renders it
    assert got["behindGripper"]["render_vs_reference"] < 1.0
    assert got["behindGripper"]["unturned_vs_reference"] < 1.0
