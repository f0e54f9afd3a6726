"""Meta-World 3.1.1: all 50 tasks as mp3rl envs, step-based and as MP tasks (paper section 4.2, appendix F table 3).

Every Meta-World task ``<name>`` (e.g. ``pick-place-v3``) is registered as ``mp3rl/MetaWorld-<name>`` in the group
``"metaworld"`` with the experiment ``"metaworld"`` (table 3); :data:`METAWORLD_50` lists the 50 ids in Meta-World's
order (sweep files name them all as ``metaworld`` or ``metaworld50``).

The env, :class:`MetaWorldTask`, wraps Meta-World's own task class (``metaworld.env_dict.ALL_V3_ENVIRONMENTS``) and
keeps its physics, observation and reward untouched. What it adds:

* **Episode**: always T = 500 env steps (``max_path_length``; dt = 0.0025 s x frame skip 5 = 0.0125 s, so 6.25 s).
  Nothing terminates early, not even success, so step-based and MP methods are compared on the same episode.
* **Success** (Meta-World's convention): an episode is successful if the task's success rule holds at *any* step.
  ``info["success"]`` is sticky: False until the first successful step, True from then on, so its value at the last
  step is the episode's success. ``info["step_success"]`` is Meta-World's per-step flag.
  ``info["episode_metrics"]`` at the last step: ``final_step_success`` (1.0 if the rule holds at the last step) and
  ``success_step_fraction`` (fraction of the T steps on which it holds).
* **Observation**: Meta-World's 39 entries, float64, goal visible (the MT1 setting): ``[0:3]`` hand position (m),
  ``[3]`` gripper opening (0 closed .. 1 open), ``[4:18]`` object 1 and 2 positions and quaternions
  (``[4:7]`` pos 1, ``[7:11]`` quat 1, ``[11:14]`` pos 2, ``[14:18]`` quat 2; zero where a task has fewer objects),
  ``[18:36]`` the same 18 entries one step earlier, ``[36:39]`` goal position (m).
* **Task instances** (the MT1 distribution): Meta-World's MT1 benchmark for a task and seed ``s`` is a set of 50
  task instances (object/goal placements, ``rand_vec``) drawn from the task's ``_random_reset_space`` with Meta-World's
  rejection rules; every reset picks one of them uniformly. :class:`MetaWorldTask` builds exactly that set (bit for
  bit the same as ``metaworld.MT1(name, seed=s)``, checked in the tests) and picks the instance of each reset with
  the env's own generator, exactly as ``gymnasium.make("Meta-World/MT1", env_name=name, seed=s)`` does: with the
  same seed the two give identical episodes. ``task_instances=None`` instead draws a fresh instance at every reset
  from the same distribution (what the authors' fancy_gym does).
* **Seeding**: ``reset(seed=s)`` alone determines every following episode. Meta-World draws task instances from
  numpy's *global* RNG (its issues #350, #461, #468); here they come from a ``numpy.random.RandomState(s)`` owned by
  the env and instance selection from gymnasium's ``self.np_random``, so the global RNG is neither read nor changed.
  A first ``reset()`` without a seed draws one from the OS, as gymnasium does.

MP task (:class:`mp3rl.envs.mp_task.MPTaskEnv`): ``mp_num_dof = 4``, the hand's commanded position (x, y, z) and the
gripper command. Positions are in Meta-World's *action units*, 1 unit = ``action_scale`` = 0.01 m = the hand
displacement of one full-scale action, which is how the authors' code defines the MP's space and what makes table 3's
"weight scale 10" mean the same here. The hand's commanded position is Meta-World's mocap target, which the hand
follows through a weld constraint (at rest they coincide); the controller type ``"metaworld"`` turns a desired
position into the action ``(x_d - x, gripper_d)``, i.e. it moves the target by the desired delta and sends the desired
gripper command (-1 open .. +1 closed). ``mp_state`` velocities are the finite differences over the last step
(units/s). The black-box context (``context_mask``) is the initial hand position ``[0:3]``, the object positions
``[4:7]`` and ``[11:14]`` and the goal ``[36:39]``.
"""

from __future__ import annotations

import threading
from typing import Any

import gymnasium as gym
import numpy as np

from mp3rl.envs.registry import METAWORLD_TASK_NAMES, catalog_horizon, register_catalog_tasks

ENV_ID_PREFIX = "mp3rl/MetaWorld-"

#: The 50 registered env ids, in Meta-World's order (the sweep group ``metaworld50``).
METAWORLD_50: tuple[str, ...] = tuple(ENV_ID_PREFIX + name for name in METAWORLD_TASK_NAMES)

EPISODE_STEPS = catalog_horizon("mp3rl.envs.metaworld_tasks:MetaWorldTask")  # Meta-World's max_path_length
MT1_NUM_INSTANCES = 50  # Meta-World's _N_GOALS: task instances per MT1 benchmark
OBS_DIM = 39
MP_NUM_DOF = 4
INITIAL_GRIPPER_COMMAND = -1.0  # Meta-World's reset holds the gripper open with command -1 (_reset_hand)

# Observation layout (see module docstring).
HAND_POS = slice(0, 3)
OBJECT1_POS = slice(4, 7)
OBJECT2_POS = slice(11, 14)
GOAL_POS = slice(36, 39)


def env_id_of(task_name: str) -> str:
    """``"pick-place-v3"`` -> ``"mp3rl/MetaWorld-pick-place-v3"``; ``ValueError`` naming the known tasks if unknown."""
    if task_name not in METAWORLD_TASK_NAMES:
        raise ValueError(f"unknown Meta-World task {task_name!r}; known tasks: {', '.join(METAWORLD_TASK_NAMES)}")
    return ENV_ID_PREFIX + task_name


def _context_mask() -> np.ndarray:
    mask = np.zeros(OBS_DIM, dtype=bool)
    for part in (HAND_POS, OBJECT1_POS, OBJECT2_POS, GOAL_POS):
        mask[part] = True
    return mask


# -- task instances (the MT1 distribution) -----------------------------------------------------------------------------

_TASK_SET_CACHE: dict[tuple[str, int], np.ndarray] = {}
_SCRATCH_ENVS: dict[str, Any] = {}
_TASK_SET_LOCK = threading.Lock()


def _raw_env_class(task_name: str) -> type:
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    if task_name not in ALL_V3_ENVIRONMENTS:
        raise ValueError(f"unknown Meta-World task {task_name!r}; known tasks: {', '.join(ALL_V3_ENVIRONMENTS)}")
    return ALL_V3_ENVIRONMENTS[task_name]


def _scratch_env(task_name: str) -> Any:
    """A raw env of ``task_name`` set up to draw task instances, one per process and task (only its RNG is used)."""
    env = _SCRATCH_ENVS.get(task_name)
    if env is None:
        env = _raw_env_class(task_name)()
        env._partially_observable = False
        env._set_task_called = True
        env._freeze_rand_vec = False  # draw a new rand_vec on every reset_model ...
        env.seeded_rand_vec = True  # ... from env.np_random instead of numpy's global RNG
        # The hand-reset simulation (50 x 5 physics steps per call) draws no random numbers and no rejection rule
        # looks at its result, so it is skipped here (it dominates the scratch reset), and the instances stay
        # identical to metaworld.MT1's (asserted on all 50 tasks by the tests). Only this scratch instance is patched.
        env._reset_hand = lambda steps=50, _env=env: setattr(_env, "init_tcp", _env.tcp_center)
        _SCRATCH_ENVS[task_name] = env
    return env


def mt1_task_instances(task_name: str, seed: int) -> np.ndarray:
    """The ``rand_vec`` of the 50 task instances of ``metaworld.MT1(task_name, seed=seed)``, ``[50, d]``.

    Reproduces Meta-World's ``_make_tasks`` draw by draw: the global ``np.random.seed(seed)`` of Meta-World is a
    ``RandomState(seed)`` here, used through the env's seeded-rand-vec path, so numpy's global RNG is untouched.
    Each of Meta-World's ``reset()`` calls runs ``reset_model`` twice (once itself, once through gymnasium's
    ``MujocoEnv.reset``), and the instance is the last draw. Cached per (task, seed); the returned array is read-only.
    """
    key = (task_name, int(seed))
    with _TASK_SET_LOCK:
        cached = _TASK_SET_CACHE.get(key)
        if cached is not None:
            return cached
        env = _scratch_env(task_name)
        env.np_random = np.random.RandomState(int(seed))
        vecs = []
        for _ in range(MT1_NUM_INSTANCES):
            env.reset_model()
            env.reset_model()
            vecs.append(np.array(env._last_rand_vec, dtype=np.float64))
        out = np.stack(vecs)
        out.flags.writeable = False
        _TASK_SET_CACHE[key] = out
        return out


# -- the env -----------------------------------------------------------------------------------------------------------


class MetaWorldTask(gym.Env):
    """One Meta-World task as a gymnasium env with 500-step episodes, sticky success and deterministic seeding.

    Args:
        task_name: a Meta-World task name, one of :data:`METAWORLD_TASK_NAMES` (e.g. ``"reach-v3"``).
        task_instances: ``50`` (default): each reset picks one of the 50 instances of ``metaworld.MT1(task_name,
            seed)`` with ``seed`` the last ``reset`` seed; ``None``: a fresh instance per reset from the same
            distribution.
        render_mode, camera_name, camera_id, width, height: passed to Meta-World (``"rgb_array"`` renders frames;
            :meth:`render` turns those of cameras mounted upside down, such as ``"corner"``, the right way up).

    Attributes:
        dt: seconds per env step (0.0125).
        mp_num_dof: 4 (hand x, y, z in action units; gripper command).
        context_mask: bool ``[39]``, True at the hand, object and goal positions.
        action_scale: metres of hand motion per action unit (0.01).
        task_index: index into the current task set of the running episode (``-1`` with ``task_instances=None``).
        raw: the wrapped Meta-World env (``SawyerXYZEnv`` subclass).

    ``reset(options={"task_index": i})`` starts instance ``i`` of the current set instead of a random one.
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 80}

    def __init__(
        self,
        task_name: str,
        task_instances: int | None = MT1_NUM_INSTANCES,
        render_mode: str | None = None,
        camera_name: str | None = None,
        camera_id: int | None = None,
        width: int = 480,
        height: int = 480,
    ) -> None:
        if task_instances not in (None, MT1_NUM_INSTANCES):
            raise ValueError(
                f"task_instances must be {MT1_NUM_INSTANCES} (the MT1 task set) or None (a fresh instance per "
                f"reset), got {task_instances!r}"
            )
        raw_cls = _raw_env_class(task_name)
        self.task_name = task_name
        self.task_instances = task_instances
        self.render_mode = render_mode
        self.raw = raw_cls(
            render_mode=render_mode, camera_name=camera_name, camera_id=camera_id, width=width, height=height
        )
        # The MT1 setting (goal visible). Meta-World caches its observation space on first use; the constructor
        # computed the goal-hidden one, so drop it before asking again.
        self.raw._partially_observable = False
        self.raw.__dict__.pop("sawyer_observation_space", None)
        space = self.raw.sawyer_observation_space
        self.observation_space = gym.spaces.Box(space.low, space.high, dtype=np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.raw.observation_space = self.observation_space

        self.dt = float(self.raw.dt)
        self.max_episode_steps = int(self.raw.max_path_length)
        if self.max_episode_steps != EPISODE_STEPS:
            raise RuntimeError(f"Meta-World's horizon changed: {self.max_episode_steps} != {EPISODE_STEPS}")
        self.action_scale = float(self.raw.action_scale)
        self.mp_num_dof = MP_NUM_DOF
        self.context_mask = _context_mask()

        self._task_set: np.ndarray | None = None
        self._task_seed: int | None = None
        self.task_index = -1
        self._steps = 0
        self._success = False
        self._success_steps = 0
        # MP state: the commanded hand position is a view of MjData (the mocap target, metres).
        self._mocap = self.raw.data.mocap_pos[0]
        self._prev_mocap = np.zeros(3)
        self._gripper = INITIAL_GRIPPER_COMMAND
        self._prev_gripper = INITIAL_GRIPPER_COMMAND
        self._mp_pos = np.zeros(MP_NUM_DOF)
        self._mp_vel = np.zeros(MP_NUM_DOF)

    # -- gymnasium API -------------------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode on a task instance; returns ``(obs [39], info)``.

        ``info``: ``task_index`` (into the current set, -1 for fresh instances) and ``task_rand_vec`` (the instance).
        """
        super().reset(seed=seed)
        options = dict(options or {})
        task_index = options.pop("task_index", None)
        if options:
            raise ValueError(f"unknown reset option(s) {sorted(options)}; allowed: ['task_index']")
        raw = self.raw
        raw._set_task_called = True
        if self.task_instances is None:
            if task_index is not None:
                raise ValueError("reset option task_index needs task_instances=50 (a fixed task set)")
            if seed is not None or self._task_seed is None:
                self._task_seed = int(self.np_random.integers(2**32)) if seed is None else int(seed)
                raw.np_random = np.random.RandomState(self._task_seed)
            raw._freeze_rand_vec = False
            raw.seeded_rand_vec = True
            self.task_index = -1
        else:
            if seed is not None or self._task_set is None:
                self._task_seed = int(self.np_random.integers(2**32)) if seed is None else int(seed)
                self._task_set = mt1_task_instances(self.task_name, self._task_seed)
            if task_index is None:
                # The same call on the same generator as Meta-World's RandomTaskSelectWrapper.
                task_index = int(self.np_random.choice(len(self._task_set)))
            elif not 0 <= int(task_index) < len(self._task_set):
                raise ValueError(f"task_index must be in [0, {len(self._task_set)}), got {task_index!r}")
            self.task_index = int(task_index)
            raw._freeze_rand_vec = True
            raw._last_rand_vec = self._task_set[self.task_index].copy()
        obs, _ = raw.reset()
        self._steps = 0
        self._success = False
        self._success_steps = 0
        self._prev_mocap[:] = self._mocap
        self._gripper = self._prev_gripper = INITIAL_GRIPPER_COMMAND
        return obs, {"task_index": self.task_index, "task_rand_vec": np.array(raw._last_rand_vec, dtype=np.float64)}

    def step(self, action: np.ndarray):
        """One Meta-World step with ``action`` ``[4]`` (hand delta in action units, gripper command), unchanged.

        Returns ``(obs [39], reward, terminated=False, truncated, info)``; ``truncated`` is True at step 500.
        """
        if self._steps >= self.max_episode_steps:
            raise RuntimeError(f"episode is over ({self.max_episode_steps} steps): call reset()")
        self._prev_mocap[:] = self._mocap
        self._prev_gripper = self._gripper
        obs, reward, _, _, info = self.raw.step(action)
        # Meta-World clips the hand delta itself; the gripper actuators clip ctrl to [-1, 1].
        self._gripper = min(max(float(action[-1]), -1.0), 1.0)
        self._steps += 1
        step_success = bool(info["success"])
        self._success = self._success or step_success
        self._success_steps += step_success
        info["step_success"] = step_success
        info["success"] = self._success
        truncated = self._steps >= self.max_episode_steps
        if truncated:
            info["episode_metrics"] = {
                "final_step_success": float(step_success),
                "success_step_fraction": self._success_steps / self.max_episode_steps,
            }
        return obs, float(reward), False, truncated, info

    def render(self):
        """Meta-World's frame for ``render_mode``, upright: ``rgb_array`` ``[H, W, 3]`` uint8, ``depth_array``
        ``[H, W]``.

        Meta-World's ``corner`` cameras point their image y axis down at the floor (a convention of renderers that read
        frames bottom row first, mujoco-py), so through gymnasium's renderer they show the table's underside; such a
        frame is turned by 180 degrees here (a rotation: a vertical flip alone would give the mirror image)."""
        frame = self.raw.render()
        if self.render_mode in ("rgb_array", "depth_array") and frame is not None and self._camera_upside_down():
            frame = np.ascontiguousarray(frame[::-1, ::-1])
        return frame

    def _camera_upside_down(self) -> bool:
        """Whether the rendering camera's image y axis points down in the world (free camera: never)."""
        cam_id = getattr(getattr(self.raw, "mujoco_renderer", None), "camera_id", None)
        if cam_id is None or cam_id < 0:
            return False
        # cam_xmat: the camera frame's axes as the columns of a row-major 3x3; [7] is the world z of the image y axis
        return bool(self.raw.data.cam_xmat[cam_id][7] < 0.0)

    def close(self) -> None:
        self.raw.close()

    # -- MP task contract ----------------------------------------------------------------------------------------------
    def mp_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Commanded hand position (action units) + gripper command, and their last-step rates (units/s), ``[4]`` each.

        Buffers owned by the env, overwritten by the next call: copy them to keep them.
        """
        inv_scale = 1.0 / self.action_scale
        pos, vel = self._mp_pos, self._mp_vel
        np.multiply(self._mocap, inv_scale, out=pos[:3])
        pos[3] = self._gripper
        np.subtract(self._mocap, self._prev_mocap, out=vel[:3])
        vel[:3] *= inv_scale / self.dt
        vel[3] = (self._gripper - self._prev_gripper) / self.dt
        return pos, vel


# -- registration ------------------------------------------------------------------------------------------------------

# Appendix F table 3 (the paper) over the authors' Meta-World settings in fancy_gym where the table is silent.
#  * black-box (MP3-BB): ProMP, 5 basis + 1 zero basis at the start (the trajectory starts at the current position
#    and the weights are offsets from it), weight scale 10; linear phase (fancy_gym's Meta-World ProMP).
#  * replanning (MP3): ProDMP, 3 basis, k = 100, weight scale 10; from the code: exponential phase, alpha 10,
#    auto_scale_basis, disable_goal (the code's 5 basis is overruled by the table's 3).
#  * both: tau = the episode duration (MPConfig's tau=None: 500 x 0.0125 s = 6.25 s); controller "metaworld" with
#    gain 1 (positions are in action units, see the module docstring). The ProDMP-only entries are also in the
#    black-box setting (the ProMP ignores them) so that make(..., mp="prodmp") gets the code's ProDMP; it keeps the
#    black-box setting's linear phase unless mp_config={"phase": "exp"} is passed as well.
_CONTROLLER = {"type": "metaworld", "gain": 1.0}
_PRODMP_CODE = {"alpha": 10.0, "auto_scale_basis": True, "disable_goal": True}
_MP_DEFAULTS: dict[str, dict[str, Any]] = {
    "black_box": {
        "mp": {
            "mp_type": "promp",
            "phase": "linear",
            "num_basis": 5,
            "num_basis_zero_start": 1,
            "weights_scale": 10.0,
            **_PRODMP_CODE,
        },
        "controller": dict(_CONTROLLER),
        "segment": {},
    },
    "replan": {
        "mp": {
            "mp_type": "prodmp",
            "phase": "exp",
            "num_basis": 3,
            "num_basis_zero_start": 0,
            "weights_scale": 10.0,
            **_PRODMP_CODE,
        },
        "controller": dict(_CONTROLLER),
        "segment": {},
    },
}

register_catalog_tasks("mp3rl.envs.metaworld_tasks:MetaWorldTask", _MP_DEFAULTS)  # T and k: the CATALOG's
