"""Measurements behind ``test_platform_video_orientation``, run in a child process with ``MUJOCO_GL=egl`` (MuJoCo
picks its GL backend when it is first imported): ``python video_orientation_probe.py KIND ARG...`` prints one JSON
object, ``{ARG: measurements}``.

``markers TASK...``: the first frame of each TASK through the camera and orientation that ``mp3rl render`` uses, with the
scene's own geoms replaced by three emissive spheres on a black background: green 1 m in front of the camera, red
0.15 m above it (world +z made perpendicular to the view) and blue 0.15 m to the camera's right (horizontal,
perpendicular to the view). Prints each
sphere's pixel centroid ``[row, col]``. Upright and not mirrored means red above green and blue right of green.

``metaworld CAMERA...``: Meta-World's drawer-close through :meth:`MetaWorldTask.render` with the named camera, against
an upright-by-construction reference: MuJoCo's free camera (its up vector is world +z) at the same position looking
the same way with the same field of view. Prints the mean absolute pixel difference of the render, of its vertical
flip, and of Meta-World's unturned frame to that reference.
"""

from __future__ import annotations

import json
import math
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

SIZE = (320, 240)  # width, height


def _sphere(scene, pos, rgba) -> None:
    import mujoco

    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(
        geom, mujoco.mjtGeom.mjGEOM_SPHERE, np.array([0.02, 0, 0]), np.asarray(pos, float), np.eye(3).ravel(), rgba
    )
    geom.emission = 1.0
    scene.ngeom += 1


def _centroid(frame: np.ndarray, channel: int) -> list[float] | None:
    """Centroid [row, col] of the pixels where ``channel`` outshines both others by 100 (None if there are none)."""
    f = frame.astype(int)
    others = [c for c in range(3) if c != channel]
    mask = (f[..., channel] - np.maximum(f[..., others[0]], f[..., others[1]])) > 100
    if not mask.any():
        return None
    rows, cols = np.nonzero(mask)
    return [float(rows.mean()), float(cols.mean())]


def markers(task_camera: str) -> dict:
    """``TASK`` (the camera ``mp3rl render`` films it with) or ``TASK@CAMERA`` (a named camera of its model).
    Besides the upright frame's centroids (``green``, ``red``, ``blue``) gives ``red_unturned``: the red centroid
    before :func:`upright`, the frame as MuJoCo's renderer returns it."""
    import gymnasium as gym
    import mujoco

    import mp3rl.envs  # noqa: F401  (registers the tasks)
    from mp3rl.platform.render import VideoCamera, _mujoco_scene, _renderer, point_camera, upright, video_camera

    task_id, _, camera_name = task_camera.partition("@")
    env = gym.make(task_id)
    env.reset(seed=0)
    task = env.unwrapped
    model, data = _mujoco_scene(task)
    camera = VideoCamera(name=camera_name) if camera_name else video_camera(task)
    renderer = _renderer(model, *SIZE)
    try:
        turn = point_camera(renderer, model, data, camera)
        scene = renderer.scene
        eye = np.array(scene.camera[0].pos, dtype=float)
        forward = np.array(scene.camera[0].forward, dtype=float)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)  # world +z less its component along the view: "up" in the image plane
        centre = eye + forward
        scene.ngeom = 0  # the scene's own geoms out: only the markers, on black
        scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        _sphere(scene, centre, np.array([0, 1, 0, 1], np.float32))
        _sphere(scene, centre + 0.15 * up, np.array([1, 0, 0, 1], np.float32))
        _sphere(scene, centre + 0.15 * right, np.array([0, 0, 1, 1], np.float32))
        raw = renderer.render().copy()
        frame = upright(raw, turn)
    finally:
        renderer.close()
        env.close()
    return {
        "camera": camera.name or ("free" if camera.lookat else "default"),
        "turned": turn,
        "forward_z": float(forward[2]),
        "green": _centroid(frame, 1),
        "red": _centroid(frame, 0),
        "blue": _centroid(frame, 2),
        "red_unturned": _centroid(raw, 0),
    }


def metaworld(camera_name: str) -> dict:
    """Meta-World's drawer-close through :meth:`MetaWorldTask.render` with ``camera_name`` against the upright
    reference (see the module docstring)."""
    import mujoco

    from mp3rl.envs.metaworld_tasks import MetaWorldTask

    env = MetaWorldTask(
        "drawer-close-v3", render_mode="rgb_array", camera_name=camera_name, width=SIZE[0], height=SIZE[1]
    )
    env.reset(seed=0)
    try:
        ours = env.render().astype(int)
        raw_frame = env.raw.render().astype(int)  # Meta-World's own frame, unturned
        model, data = env.raw.model, env.raw.data
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        axes = data.cam_xmat[cam_id].reshape(3, 3)  # columns: the camera's x, y, z axes in the world
        look = -axes[:, 2]  # a MuJoCo camera looks along its -z axis
        free = mujoco.MjvCamera()
        free.type = mujoco.mjtCamera.mjCAMERA_FREE
        free.distance = 1.0
        free.lookat[:] = data.cam_xpos[cam_id] + look * free.distance
        free.azimuth = math.degrees(math.atan2(look[1], look[0]))
        free.elevation = math.degrees(math.asin(look[2]))
        model.vis.global_.fovy = model.cam_fovy[cam_id]  # the free camera's field of view is the model's global one
        renderer = mujoco.Renderer(model, height=SIZE[1], width=SIZE[0])
        try:
            renderer.update_scene(data, camera=free)
            reference = renderer.render().astype(int)
        finally:
            renderer.close()
    finally:
        env.close()
    return {
        "x_axis_z": float(axes[2, 0]),  # 0: the camera's image x axis is horizontal, so no roll besides the turn
        "render_vs_reference": float(np.abs(ours - reference).mean()),
        "vertical_flip_vs_reference": float(np.abs(raw_frame[::-1] - reference).mean()),
        "unturned_vs_reference": float(np.abs(raw_frame - reference).mean()),
    }


if __name__ == "__main__":
    kind, args = sys.argv[1], sys.argv[2:]
    probe = {"markers": markers, "metaworld": metaworld}[kind]
    print(json.dumps({arg: probe(arg) for arg in args}))
