"""``mp3rl render``: videos of a trained policy's deterministic evaluation episodes, and for MP policies a figure of
the desired vs. the tracked joint trajectory with the replanning times marked.

The episodes are the platform's own evaluation episodes: the same :class:`mp3rl.algorithms.sampling.RolloutWorker`
``evaluate`` call (deterministic policy, episode e reset with the evaluation seed of e), with frames taken after the
reset and after every env step (MP policies: inside each segment too, by recording the task env's own steps).

Rendering is MuJoCo's offscreen :class:`mujoco.Renderer` on the CPU. The GL backend is chosen by ``MUJOCO_GL``
before MuJoCo is imported; ``mp3rl render`` sets ``MUJOCO_GL=egl`` unless it is set (Debian packages ``libegl1``
and ``libegl-mesa0``: Mesa's software EGL, which renders on the CPU without a display). Without a working backend it stops with
one line naming what to install (:class:`RenderError`). Videos: MP4 (H.264 through imageio-ffmpeg's bundled ffmpeg)
or GIF (Pillow), chosen by the file suffix; frames are taken every ``stride`` env steps so that the video plays in
real time at <= 30 frames per second.

The platform calls :func:`render_checkpoint` in a subprocess at the end of a trial (``python -m
mp3rl.platform.render``), so that the trial's process, whose MuJoCo may already be imported without a GL backend,
never loads one.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

MAX_FPS = 30.0
DEFAULT_SIZE = (320, 240)  # width, height in pixels (multiples of 16: H.264 macroblocks)
VIDEO_SUFFIXES = (".mp4", ".gif")


class RenderError(RuntimeError):
    """Rendering is impossible here (no GL backend, a task without MuJoCo scene); the message is one line."""


@dataclass
class EpisodeRecording:
    """One rendered evaluation episode.

    Attributes:
        episode: evaluation episode index e. frames: ``[H, W, 3]`` uint8 images. fps: frames per second of the video
        (real time). ret / length / success: as the evaluation reports them (length in env steps).
        segments: for MP policies, per segment ``{"start": env step, "desired_pos": [L, dof], "actual_pos": [L, dof]}``.
        dt: seconds per env step.
    """

    episode: int
    frames: list = field(default_factory=list)
    fps: float = 30.0
    ret: float = 0.0
    length: int = 0
    success: float | None = None
    segments: list = field(default_factory=list)
    dt: float = 0.0


def renderable(task_id: str) -> str | None:
    """``None`` if the task's env can be rendered offscreen, else why not (cheap: reads the entry point's class)."""
    from mp3rl.envs import task_spec

    try:
        entry = task_spec(task_id).entry_point
    except KeyError as err:
        return str(err)
    if isinstance(entry, str):
        from gymnasium.envs.registration import load_env_creator

        entry = load_env_creator(entry)
    modes = (getattr(entry, "metadata", None) or {}).get("render_modes") or []
    if "rgb_array" not in modes:
        return f"{getattr(entry, '__name__', entry)} renders no rgb_array frames"
    return None


def _mujoco_scene(task: Any) -> tuple[Any, Any]:
    """(model, data) of a task env: mp3rl's MuJoCo tasks hold them, the Meta-World adapter's raw env too."""
    for holder in (task, getattr(task, "raw", None)):
        if holder is not None and hasattr(holder, "model") and hasattr(holder, "data"):
            return holder.model, holder.data
    raise RenderError(f"{type(task).__name__} has no MuJoCo scene (model / data) to render")


@dataclass(frozen=True)
class VideoCamera:
    """The camera a task's videos are filmed with.

    Attributes:
        name: a camera of the task's MuJoCo model, or ``None`` for MuJoCo's free camera.
        lookat: the free camera's target point (world frame, m); ``None`` keeps MuJoCo's default view of the model
            (centred on the model's extent, ``<visual><global>`` angles). distance: from the target (m).
        azimuth, elevation: the free camera's viewing direction (degrees; elevation < 0 looks down).
    """

    name: str | None = None
    lookat: tuple[float, float, float] | None = None
    distance: float = 1.0
    azimuth: float = 90.0
    elevation: float = -45.0


#: Per task env class, the camera that shows what the task is about; any other class gets MuJoCo's default view
#: (:class:`VideoCamera` ``()``, centred on the model's extent), which frames the box pushing and table tennis scenes
#: whole. Reacher5d: from above, the whole 0.5 m reach circle around the base in view. Beer pong: over the robot's
#: shoulder towards the table, so that the arm, the ball's flight and the cup (y -1.3 .. -4.3 m) are all in view (the
#: default view frames the 3 x 3 m table and leaves the arm a few pixels). Meta-World: a free camera over the
#: front-left corner of the table, aimed at the hand's workspace (Meta-World's hand range is x -0.2 .. 0.2,
#: y 0.55 .. 0.75, z 0.05 .. 0.3 m), close enough to see the objects; Meta-World's own ``corner`` cameras point their
#: image "up" at the floor, a convention of renderers that read frames bottom row first (mujoco-py), so through
#: MuJoCo's and gymnasium's renderers they film the table's underside. Hopper jump: the model's ``track`` camera,
#: which follows the hopper sideways.
VIDEO_CAMERAS: dict[str, VideoCamera] = {
    "Reacher5dEnv": VideoCamera(lookat=(0.0, 0.0, 0.0), distance=1.5, azimuth=90.0, elevation=-70.0),
    "BeerPongEnv": VideoCamera(lookat=(0.0, -1.4, 1.0), distance=3.8, azimuth=-30.0, elevation=-25.0),
    "MetaWorldTask": VideoCamera(lookat=(0.0, 0.7, 0.2), distance=1.5, azimuth=145.0, elevation=-28.0),
    "HopperJumpEnv": VideoCamera(name="track"),
}


def video_camera(task: Any) -> VideoCamera:
    """The :class:`VideoCamera` of a task env (``env.unwrapped``), by its class (:data:`VIDEO_CAMERAS`)."""
    return VIDEO_CAMERAS.get(type(task).__name__, VideoCamera())


def point_camera(renderer: Any, model: Any, data: Any, camera: VideoCamera) -> bool:
    """Update ``renderer``'s scene from ``data`` as seen by ``camera``; returns whether the rendered image must be
    turned by 180 degrees to stand upright (a named camera whose image y axis points down in the world, as Meta-World's
    ``corner`` cameras do). A free camera is upright by construction (MuJoCo keeps its up vector at world +z)."""
    import mujoco

    if camera.name is not None:
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera.name)
        if cam_id < 0:
            raise RenderError(f"the task's model has no camera {camera.name!r}")
        renderer.update_scene(data, camera=cam_id)
        # cam_xmat: the camera frame's axes as the columns of a row-major 3x3; [7] is the world z of the image y axis
        return bool(data.cam_xmat[cam_id][7] < 0.0)
    if camera.lookat is None:
        renderer.update_scene(data)
        return False
    free = mujoco.MjvCamera()
    free.type = mujoco.mjtCamera.mjCAMERA_FREE
    free.lookat[:] = camera.lookat
    free.distance, free.azimuth, free.elevation = camera.distance, camera.azimuth, camera.elevation
    renderer.update_scene(data, camera=free)
    return False


def upright(pixels: np.ndarray, turn: bool) -> np.ndarray:
    """``pixels`` ``[H, W, C]`` turned by 180 degrees if ``turn`` (rows and columns reversed: a rotation, not the
    mirror image a vertical flip alone would give), as a contiguous copy either way."""
    return np.ascontiguousarray(pixels[::-1, ::-1] if turn else pixels)


def render_frame(renderer: Any, model: Any, data: Any, camera: VideoCamera) -> np.ndarray:
    """One upright ``[H, W, 3]`` uint8 frame of ``data`` through ``camera``."""
    turn = point_camera(renderer, model, data, camera)
    return upright(renderer.render(), turn)


def _renderer(model: Any, width: int, height: int):
    """A :class:`mujoco.Renderer`, or :class:`RenderError` (one line) when no GL context can be made."""
    import gc

    message = None
    hook = sys.unraisablehook
    sys.unraisablehook = lambda *_: None  # a half-made Renderer / GL context complains in __del__ when collected
    try:
        try:
            import mujoco

            return mujoco.Renderer(model, height=height, width=width)
        except Exception as err:  # no GL context: a missing library, an unknown MUJOCO_GL, no display
            first = str(err).strip().splitlines()[0] if str(err).strip() else ""
            message = f"{type(err).__name__}: {first}"
        gc.collect()
    finally:
        sys.unraisablehook = hook
    backend = os.environ.get("MUJOCO_GL", "(unset: glfw, needs a display)")
    raise RenderError(
        f"no OpenGL backend for offscreen rendering (MUJOCO_GL={backend}: {message}); on headless "
        "Linux: apt-get install -y libegl1 libegl-mesa0, MUJOCO_GL=egl"
    )


def check_gl() -> None:
    """Raise :class:`RenderError` (one line) unless MuJoCo can render offscreen here (a 16x16 frame of an empty
    scene)."""
    try:
        import mujoco

        model = mujoco.MjModel.from_xml_string("<mujoco><worldbody/></mujoco>")
    except Exception as err:
        raise RenderError(
            f"MuJoCo cannot start (MUJOCO_GL={os.environ.get('MUJOCO_GL')}): {type(err).__name__}: "
            f"{str(err).strip().splitlines()[0] if str(err).strip() else ''}"
        ) from None
    renderer = _renderer(model, 16, 16)
    try:
        renderer.update_scene(mujoco.MjData(model))
        renderer.render()
    finally:
        renderer.close()


class _Recorder:
    """Takes a frame every ``stride`` env steps of one env (and after its reset); records MP segment trajectories."""

    def __init__(self, env: Any, width: int, height: int, max_fps: float):
        self.env, self.task = env, env.unwrapped
        self.model, self.data = _mujoco_scene(self.task)
        self.camera = video_camera(self.task)
        self.dt = float(getattr(self.task, "dt", 0.0) or getattr(getattr(self.task, "raw", None), "dt", 0.0) or 0.02)
        self.stride = max(1, math.ceil((1.0 / self.dt) / max_fps))
        self.fps = 1.0 / (self.dt * self.stride)
        self.renderer = _renderer(self.model, width, height)
        self.frames: list[np.ndarray] = []
        self.segments: list[dict[str, Any]] = []
        self._steps = 0
        task_step, env_step, env_reset = self.task.step, env.step, env.reset

        def task_step_recorded(action):  # every env step, also those a segment wrapper runs inside one MP step
            out = task_step(action)
            self._steps += 1
            if self._steps % self.stride == 0:
                self._frame()
            return out

        def env_step_recorded(action):
            out = env_step(action)
            info = out[4]
            if "desired_pos" in info:
                self.segments.append(
                    {
                        "start": int(info["segment_start"]),
                        "desired_pos": np.asarray(info["desired_pos"]),
                        "actual_pos": np.asarray(info["actual_pos"]),
                    }
                )
            return out

        def env_reset_recorded(**kwargs):
            out = env_reset(**kwargs)
            self.frames, self.segments, self._steps = [], [], 0
            self._frame()
            return out

        # instance attributes shadow the methods: the segment wrapper looks up its task env's `step` per segment;
        # its fast path (no task `step` inside a segment) is turned off, so every env step comes through here (the
        # episode is the same bit for bit either way)
        self.task.step = task_step_recorded
        if hasattr(env, "use_fast_path"):
            env.use_fast_path = False
        if env is not self.task:
            env.step = env_step_recorded
        env.reset = env_reset_recorded

    def _frame(self) -> None:
        self.frames.append(render_frame(self.renderer, self.model, self.data, self.camera))

    def close(self) -> None:
        self.renderer.close()  # explicitly: left to interpreter shutdown, EGL's __del__ prints an error


def load_checkpoint_state(path: str | Path) -> dict[str, Any]:
    """The trial state of a checkpoint folder (``trial_state.pt``) or of the file itself.

    Raises :class:`FileNotFoundError` without a state file, :class:`~mp3rl.platform.checkpoints.CheckpointError` for
    one that is not a readable trial checkpoint, :class:`ValueError` for a finished trial's marker (no policy)."""
    from mp3rl.platform.checkpoints import STATE_FILE, read_checkpoint

    path = Path(path)
    file = path / STATE_FILE if path.is_dir() else path
    if not file.is_file():
        raise FileNotFoundError(f"{path}: no {STATE_FILE} (a checkpoint folder or its {STATE_FILE})")
    state = read_checkpoint(file)
    if state.get("already_finished"):
        raise ValueError(f"{file}: not a checkpoint with an algorithm state (a marker of a finished trial)")
    return state


def record_episodes(
    state: dict[str, Any], episodes: int = 1, size: tuple[int, int] = DEFAULT_SIZE, max_fps: float = MAX_FPS
) -> list[EpisodeRecording]:
    """Run evaluation episodes ``0 .. episodes-1`` of the checkpoint's policy, deterministic, and record them."""
    from mp3rl.algorithms import sampling
    from mp3rl.platform import algorithm_catalog

    trial = state["trial"]
    task, seed = trial["task"], int(trial["seed"])
    resolved = algorithm_catalog.resolve(trial["algorithm"], task, trial["overrides"])
    env_kwargs = dict(resolved.env_kwargs)
    if env_kwargs.get("mp") is not None:  # the segment wrapper returns each segment's desired / actual trajectory
        env_kwargs["segment"] = {**(env_kwargs.get("segment") or {}), "return_trajectories": True}
    algo = resolved.build(seed)
    algo.load_state_dict(state["loop"]["algorithm"])
    recorders: list[_Recorder] = []

    class RecordingWorker(sampling.RolloutWorker):
        def _make(self):
            env = super()._make()
            if getattr(self, "_recording", False) and len(recorders) < episodes:  # evaluation envs only
                recorders.append(_Recorder(env, size[0], size[1], max_fps))
            return env

    worker = RecordingWorker(task, env_kwargs, algo.sample_kind, 1, 0, seed, algo.make_policy(), num_threads=None)
    worker._recording = True
    worker.lockstep = False  # every env's own env.step, which the recorder intercepts (same episodes)
    try:
        results = worker.evaluate(algo.policy_weights(), 0, list(range(episodes)), deterministic=True)
        out = []
        for rec, res in zip(recorders, results):
            out.append(
                EpisodeRecording(
                    episode=res["episode"],
                    frames=rec.frames,
                    fps=rec.fps,
                    ret=res["return"],
                    length=res["length"],
                    success=res["success"],
                    segments=rec.segments,
                    dt=rec.dt,
                )
            )
        return out
    finally:
        for rec in recorders:
            rec.close()
        worker.close()


def write_video(frames: list[np.ndarray], fps: float, out: str | Path) -> Path:
    """Write ``frames`` to ``out`` (MP4: H.264 via imageio-ffmpeg; GIF: Pillow, looping)."""
    import imageio.v2 as imageio

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"--out: {out.name!r} must end in {' or '.join(VIDEO_SUFFIXES)}")
    if not frames:
        raise ValueError("no frames to write")
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        imageio.mimsave(out, frames, duration=1000.0 / fps, loop=0)
    else:
        with imageio.get_writer(
            out, fps=fps, codec="libx264", quality=7, macro_block_size=16, ffmpeg_log_level="error"
        ) as writer:
            for frame in frames:
                writer.append_data(frame)
    return out


def plot_trajectory(recording: EpisodeRecording, out: str | Path, title: str = "") -> Path:
    """Desired (dashed) vs. tracked (solid) position of every controlled DoF over time (s), one panel per DoF, with
    a vertical line at every (re)planning time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    segs = recording.segments
    if not segs:
        raise ValueError("the episode has no MP segments (a step-based policy)")
    dof = segs[0]["desired_pos"].shape[1]
    cols = min(dof, 4)
    rows = math.ceil(dof / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.3 * rows), squeeze=False, sharex=True)
    for d in range(rows * cols):
        ax = axes[d // cols][d % cols]
        if d >= dof:
            ax.axis("off")
            continue
        for i, seg in enumerate(segs):
            n = seg["desired_pos"].shape[0]
            t = (seg["start"] + 1 + np.arange(n)) * recording.dt  # desired / measured after env steps start+1 ..
            ax.plot(t, seg["desired_pos"][:, d], "--", color="C0", lw=1.2, label="desired" if i == 0 else None)
            ax.plot(t, seg["actual_pos"][:, d], "-", color="C1", lw=1.0, label="tracked" if i == 0 else None)
            ax.axvline(seg["start"] * recording.dt, color="0.5", lw=0.8, ls=":", label="replanning" if i == 0 else None)
        ax.set_title(f"DoF {d}", fontsize=9)
        if d // cols == rows - 1:
            ax.set_xlabel("time (s)")
    axes[0][0].legend(fontsize=7, loc="best")
    fig.suptitle(title or f"episode {recording.episode}: {len(segs)} plan(s)", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


def render_checkpoint(
    checkpoint: str | Path,
    out: str | Path,
    episodes: int = 1,
    size: tuple[int, int] = DEFAULT_SIZE,
    trajectory_out: str | Path | None = None,
) -> dict:
    """Render ``episodes`` evaluation episodes of a checkpoint into one video ``out`` (episodes one after the other);
    for an MP policy also the trajectory figure of episode 0 (``trajectory_out``, default ``<out>-trajectory.png``).

    Returns ``{"video": path, "trajectory": path or None, "episodes": [{"episode", "return", "length", "success",
    "frames"}]}``.
    """
    state = load_checkpoint_state(checkpoint)
    check_gl()
    recordings = record_episodes(state, episodes, size)
    frames = [f for rec in recordings for f in rec.frames]
    video = write_video(frames, recordings[0].fps, out)
    figure = None
    if recordings[0].segments:
        trial = state["trial"]
        figure = plot_trajectory(
            recordings[0],
            trajectory_out or Path(out).with_name(Path(out).stem + "-trajectory.png"),
            f"{trial['label']} on {trial['task']}, seed {trial['seed']}: evaluation episode 0, "
            f"{len(recordings[0].segments)} plan(s)",
        )
    return {
        "video": str(video),
        "trajectory": None if figure is None else str(figure),
        "episodes": [
            {"episode": r.episode, "return": r.ret, "length": r.length, "success": r.success, "frames": len(r.frames)}
            for r in recordings
        ],
    }


def checkpoint_of_run(run_id: str, tracking_uri: str | None, into: str | Path) -> Path:
    """Download the final checkpoint artifacts (``checkpoint/``) of MLflow run ``run_id`` into ``into``."""
    import re

    from mp3rl.analysis.run_schema import CHECKPOINT_ARTIFACT_DIR
    from mp3rl.platform.tracking import absolute_tracking_uri, client

    if not re.fullmatch(r"[0-9a-f]{32}", run_id):
        raise FileNotFoundError(f"{run_id!r} is neither a checkpoint path nor an MLflow run id (32 hex digits)")
    c = client(absolute_tracking_uri(tracking_uri))
    try:
        c.get_run(run_id)
    except Exception as error:
        raise FileNotFoundError(
            f"{run_id!r} is neither a checkpoint path nor a run of {tracking_uri or 'the store'}"
        ) from error
    return Path(c.download_artifacts(run_id, CHECKPOINT_ARTIFACT_DIR, str(into)))


def main(argv: list[str] | None = None) -> int:
    """``mp3rl render RUN_ID_OR_CHECKPOINT [--episodes N] [--out FILE]`` (also ``python -m mp3rl.platform.render``)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    parser = argparse.ArgumentParser(
        prog="mp3rl render",
        description="Render deterministic evaluation episodes of a "
        "trained policy (MuJoCo offscreen, MUJOCO_GL=egl by default) to MP4 or GIF; for "
        "MP policies also the desired vs. tracked trajectory figure.",
    )
    parser.add_argument(
        "source", help="checkpoint folder (holding trial_state.pt) or MLflow run id (its final checkpoint)"
    )
    parser.add_argument("--episodes", type=int, default=1, help="evaluation episodes 0..N-1 (default 1)")
    parser.add_argument("--out", default=None, help="video file, .mp4 or .gif (default video-<name>.mp4)")
    parser.add_argument(
        "--trajectory-out", default=None, help="trajectory figure of an MP policy (default <out>-trajectory.png)"
    )
    parser.add_argument("--size", default=f"{DEFAULT_SIZE[0]}x{DEFAULT_SIZE[1]}", help="WIDTHxHEIGHT (default 320x240)")
    parser.add_argument("--tracking-uri", default=None, help="MLflow store of a run id")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be >= 1")
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        parser.error(f"--size: expected WIDTHxHEIGHT, got {args.size!r}")
    out = args.out or f"video-{Path(args.source).name}.mp4"
    if Path(out).suffix.lower() not in VIDEO_SUFFIXES:
        parser.error(f"--out: {out!r} must end in .mp4 or .gif")
    import tempfile

    from mp3rl.platform.checkpoints import CheckpointError

    try:
        with tempfile.TemporaryDirectory(prefix="mp3rl-render-") as tmp:
            source = Path(args.source)
            checkpoint = source if source.exists() else checkpoint_of_run(args.source, args.tracking_uri, tmp)
            result = render_checkpoint(checkpoint, out, args.episodes, (width, height), args.trajectory_out)
    except (RenderError, CheckpointError, FileNotFoundError, ValueError) as err:
        print(f"mp3rl render: error: {err}", file=sys.stderr)
        return 1
    for ep in result["episodes"]:
        print(
            f"episode {ep['episode']}: return {ep['return']:.3f}, {ep['length']} env steps, success "
            f"{ep['success']}, {ep['frames']} frames"
        )
    print(f"video: {result['video']}")
    if result["trajectory"]:
        print(f"trajectory: {result['trajectory']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
