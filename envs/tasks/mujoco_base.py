"""A small shared base for mp3rl's MuJoCo task envs (Reacher5d, Box Pushing, Hopper Jump, Beer Pong, Table Tennis).

What it does, and nothing more:

* loads an MJCF file from ``envs/tasks/assets/`` (:func:`asset_path`),
* steps the physics ``frame_skip`` times per env step, so ``dt = model.opt.timestep * frame_skip`` (seconds),
* seeds every reset through gymnasium's ``self.np_random`` (``reset(seed=...)`` makes the episode reproducible),
* exposes the controlled DoF to the segment wrapper as cheap views (:meth:`MujocoTaskEnv.mp_state`), per the contract
  in :mod:`mp3rl.envs.mp_task`,
* optional ``render_mode="rgb_array"`` through :class:`mujoco.Renderer` (created lazily, never in a training loop).

A subclass sets its spaces and implements :meth:`MujocoTaskEnv.reset_model` (place the initial state and the task
context, return the first observation) and ``step``. Why not gymnasium's ``MujocoEnv``: it re-validates and copies on
every step and builds a renderer stack; the tasks here are stepped millions of times by the segment wrapper.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

ASSET_DIR = Path(__file__).resolve().parent / "assets"


def asset_path(name: str) -> Path:
    """Absolute path of the MJCF file ``name`` in ``envs/tasks/assets/``; ``FileNotFoundError`` naming the known ones."""
    path = ASSET_DIR / name
    if not path.is_file():
        known = sorted(p.name for p in ASSET_DIR.glob("*.xml"))
        raise FileNotFoundError(f"no MJCF asset {name!r} in {ASSET_DIR}; known assets: {known}")
    return path


def contacts_of(data: mujoco.MjData, geom: int) -> Iterator[tuple[int, Any]]:
    """``(other geom id, contact)`` for every contact of ``geom`` in the last physics step (``data.contact``)."""
    for i in range(data.ncon):
        c = data.contact[i]
        g1, g2 = int(c.geom1), int(c.geom2)
        if g1 == geom:
            yield g2, c
        elif g2 == geom:
            yield g1, c


class MujocoTaskEnv(gym.Env):
    """Base of a MuJoCo task env that the segment wrapper can drive (implements :class:`~mp3rl.envs.mp_task.MPTaskEnv`).

    Args:
        asset: MJCF file name in ``envs/tasks/assets/``.
        frame_skip: physics steps per env step.
        mp_qpos_idx: ``slice`` (or index array) of ``data.qpos`` holding the controlled DoF positions.
        mp_qvel_idx: the same for ``data.qvel``; defaults to ``mp_qpos_idx``.
        render_mode: ``None`` or ``"rgb_array"``.
        render_size: (height, width) of rendered frames in pixels.

    Attributes:
        model, data: the ``MjModel`` / ``MjData``.
        dt: seconds per env step (``model.opt.timestep * frame_skip``).
        frame_skip: physics steps per env step.
        mp_num_dof: number of controlled DoF.
        init_qpos, init_qvel: copies of the model's initial ``qpos0`` / zero velocity, ``[nq]`` / ``[nv]``.

    Subclasses must set ``self.context_mask`` (bool ``[obs_dim]``), ``self.observation_space`` and
    ``self.action_space`` (the base sets ``action_space`` from the actuators' ``ctrlrange`` as a default).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        asset: str,
        frame_skip: int,
        mp_qpos_idx: slice | np.ndarray,
        mp_qvel_idx: slice | np.ndarray | None = None,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (480, 480),
    ) -> None:
        if int(frame_skip) < 1:
            raise ValueError(f"frame_skip must be an integer >= 1, got {frame_skip!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.model = mujoco.MjModel.from_xml_path(str(asset_path(asset)))
        self.data = mujoco.MjData(self.model)
        self.frame_skip = int(frame_skip)
        self.dt = float(self.model.opt.timestep) * self.frame_skip
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.dt))}
        self.render_mode = render_mode
        self._render_size = render_size
        self._renderer: mujoco.Renderer | None = None

        self.init_qpos = self.data.qpos.copy()
        self.init_qvel = self.data.qvel.copy()

        # Views into MjData (basic slicing keeps them views); MjData buffers are never reallocated, so these stay
        # valid across mj_resetData. Index arrays would copy, hence only slices give the cheap path.
        self._mp_qpos_idx = mp_qpos_idx
        self._mp_qvel_idx = mp_qpos_idx if mp_qvel_idx is None else mp_qvel_idx
        self._mp_pos_view = self.data.qpos[self._mp_qpos_idx]
        self._mp_vel_view = self.data.qvel[self._mp_qvel_idx]
        self.mp_num_dof = int(self._mp_pos_view.shape[0])
        slices = isinstance(self._mp_qpos_idx, slice) and isinstance(self._mp_qvel_idx, slice)
        # the MP task contract's live views (mp3rl.envs.mp_task): the segment engine may read them without a copy
        self.mp_state_views = (self._mp_pos_view, self._mp_vel_view) if slices else None

        low, high = self.model.actuator_ctrlrange.T.astype(np.float32)
        self.action_space = gym.spaces.Box(low=low, high=high, dtype=np.float32)

    # -- MP task contract --------------------------------------------------------------------------------------------
    def mp_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity of the controlled DoF, each ``[mp_num_dof]``.

        Views of ``MjData`` (no copy) when the indices are slices: copy them if you keep them across steps.
        """
        views = self.mp_state_views  # called twice per env step by the segment wrapper: keep it to one lookup
        if views is not None:
            return views
        return self.data.qpos[self._mp_qpos_idx], self.data.qvel[self._mp_qvel_idx]

    # -- simulation helpers ------------------------------------------------------------------------------------------
    def do_simulation(self, ctrl: np.ndarray, n_frames: int | None = None) -> None:
        """Write ``ctrl`` (``[nu]``) to ``data.ctrl`` and advance ``n_frames`` (default ``frame_skip``) physics steps.

        Afterwards the kinematics (``xpos``, ``xquat``, ``site_xpos``, ...) are recomputed from the new ``qpos``:
        ``mj_step`` leaves them at the state before its last integration, which would make every reward and
        observation built from body positions one physics step stale.
        """
        self.data.ctrl[:] = ctrl
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip if n_frames is None else int(n_frames))
        mujoco.mj_kinematics(self.model, self.data)

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Set ``qpos`` ``[nq]`` / ``qvel`` ``[nv]`` and recompute derived quantities (``mj_forward``)."""
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)

    # -- gymnasium API -----------------------------------------------------------------------------------------------
    def reset_model(self) -> np.ndarray:
        """Place the initial state and context using ``self.np_random``; return the first observation."""
        raise NotImplementedError

    def reset_info(self) -> dict[str, Any]:
        """``info`` returned by :meth:`reset` (override to add entries)."""
        return {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        obs = self.reset_model()
        return obs, self.reset_info()

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, height=self._render_size[0], width=self._render_size[1])
        self._renderer.update_scene(self.data)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
