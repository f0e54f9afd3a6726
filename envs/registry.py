"""Task registry, gymnasium registration on import, and the one way to build any env, step-based or as an MP task.

Importing :mod:`mp3rl.envs` registers every id with gymnasium under entry-point strings, from the catalog below
(no task module, MuJoCo or Meta-World is imported until an env is made), so that after ``import mp3rl.envs``::

    gymnasium.make("mp3rl/BoxPushingDense-v0")                 # step-based, T = 100 env steps
    gymnasium.make("mp3rl/BoxPushingDense-ProMP-v0")           # black-box ProMP (k = T), the paper's settings
    gymnasium.make("mp3rl/BoxPushingDense-ProDMPReplan-v0")    # ProDMP replanning every k = 25 steps (MP3)
    gymnasium.make_vec("mp3rl/Reacher5d-ProDMP-v0", num_envs=4)

**Id scheme.** For every step-based id ``mp3rl/<Task>-v<N>`` (Meta-World: ``mp3rl/MetaWorld-<name>-v3``) the MP
variants insert a suffix before the version:

* ``mp3rl/<Task>-ProDMP-v<N>``, ``mp3rl/<Task>-ProMP-v<N>``, ``mp3rl/<Task>-DMP-v<N>``: black-box (one plan per
  episode, k = T) with that MP type and the task's "black_box" MP settings (the paper's; which type a paper table
  uses is in the algorithm presets: ProMP for the black-box baselines, ProDMP for MP3).
* ``mp3rl/<Task>-ProDMPReplan-v<N>``: ProDMP replanning (MP3) with the task's "replan" settings and its default
  planning horizon k (e.g. Meta-World ``mp3rl/MetaWorld-reach-ProDMPReplan-v3``, k = 100); registered only for
  tasks that declare a default k (Beer Pong has none: the paper does not replan it).

One step of an MP variant is one segment (see :mod:`mp3rl.envs.segment_wrapper`); its spec has no
``max_episode_steps`` (the wrapper ends the episode at T env steps itself). Keyword arguments of ``gymnasium.make``
override the registered settings: ``replan_every=k``, ``mp_config={...}`` (MPConfig fields), ``controller={...}``,
``segment={...}``, ``env_kwargs={...}`` (the task env's constructor) and ``render_mode="rgb_array"``; for a step-based
id they are the task env's constructor arguments. :func:`env_ids` lists every id (``mp3rl envs`` prints them).

The :data:`CATALOG` below is the one home of the task ids with their constructor kwargs, horizon T, default
planning horizon k, group (the task family: ``paper``, ``metaworld``, ``test``) and experiment (the appendix-F table
of their hyperparameters). A task module reads its T from it (:func:`catalog_horizon`) and calls
:func:`register_catalog_tasks` at import with what only it knows, its MP defaults; the registry adds the catalog's k
to their "replan" setting. :func:`make` and :func:`task_spec` import the one task module they need, and
:func:`task_experiment` answers from the catalog without importing any. Tasks outside the catalog (plugins, tests)
call :func:`register_task` with a full :class:`TaskSpec`. Per-task MP defaults are nested dicts with the keys of
:mod:`mp3rl.envs.mp_config`::

    mp_defaults = {
        "black_box": {"mp": {...MPConfig fields...}, "controller": {...}, "segment": {...}},
        "replan":    {"mp": {...}, "controller": {...}, "segment": {...}},  # + replan_every: k (catalog tasks)
    }

``make(env_id, mp="prodmp")`` uses the "black_box" setting (k = T); ``make(env_id, mp="prodmp",
replan_every=k)`` uses "replan" (falling back to "black_box" values) with k overridden.
"""

from __future__ import annotations

import importlib
import re
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import gymnasium as gym

# Modules whose import registers tasks (each registers its CATALOG entries with :func:`register_catalog_tasks`).
# A name that does not import is an error (no module is optional).
TASK_MODULES: tuple[str, ...] = (
    "mp3rl.envs.tasks.point_reach",
    "mp3rl.envs.tasks.reacher5d",
    "mp3rl.envs.tasks.box_pushing",
    "mp3rl.envs.tasks.hopper_jump",
    "mp3rl.envs.tasks.beer_pong",
    "mp3rl.envs.tasks.table_tennis",
    "mp3rl.envs.metaworld_tasks",
)

#: Black-box MP variants: id suffix -> MP type (``mp3rl.envs.primitives.MP_TYPES``; a test asserts the equality).
BLACK_BOX_VARIANTS: dict[str, str] = {"ProDMP": "prodmp", "ProMP": "promp", "DMP": "dmp"}
#: Replanning variants (the task's default k): id suffix -> MP type. MP3 replans with the ProDMP (section 3.3).
REPLAN_VARIANTS: dict[str, str] = {"ProDMPReplan": "prodmp"}
MP_ENTRY_POINT = "mp3rl.envs.registry:make_mp_env"


class CatalogEntry(NamedTuple):
    """What gymnasium registration needs of a task, without importing its module.

    Attributes:
        env_id: step-based id. entry_point: ``"module:Class"``. max_episode_steps: T in env steps.
        kwargs: constructor kwargs. group, experiment: as :attr:`TaskSpec.group` and :attr:`TaskSpec.experiment`.
        replan_every: the task's default planning horizon k in env steps (registered as its
        ``mp_defaults["replan"]["segment"]["replan_every"]``), ``None`` if it has none (then its module gives no
        "replan" setting).
    """

    env_id: str
    entry_point: str
    max_episode_steps: int
    kwargs: dict[str, Any]
    group: str
    experiment: str | None
    replan_every: int | None


#: Meta-World 3.1.1's 50 task names in its own order (``metaworld.MT1.ENV_NAMES``; a test asserts the equality).
#: Written out so that registration imports neither Meta-World (0.6 s) nor the task module;
#: ``mp3rl.envs.metaworld_tasks`` uses this tuple.
METAWORLD_TASK_NAMES: tuple[str, ...] = (
    "assembly-v3",
    "basketball-v3",
    "bin-picking-v3",
    "box-close-v3",
    "button-press-topdown-v3",
    "button-press-topdown-wall-v3",
    "button-press-v3",
    "button-press-wall-v3",
    "coffee-button-v3",
    "coffee-pull-v3",
    "coffee-push-v3",
    "dial-turn-v3",
    "disassemble-v3",
    "door-close-v3",
    "door-lock-v3",
    "door-open-v3",
    "door-unlock-v3",
    "hand-insert-v3",
    "drawer-close-v3",
    "drawer-open-v3",
    "faucet-open-v3",
    "faucet-close-v3",
    "hammer-v3",
    "handle-press-side-v3",
    "handle-press-v3",
    "handle-pull-side-v3",
    "handle-pull-v3",
    "lever-pull-v3",
    "pick-place-wall-v3",
    "pick-out-of-hole-v3",
    "pick-place-v3",
    "plate-slide-v3",
    "plate-slide-side-v3",
    "plate-slide-back-v3",
    "plate-slide-back-side-v3",
    "peg-insert-side-v3",
    "peg-unplug-side-v3",
    "soccer-v3",
    "stick-push-v3",
    "stick-pull-v3",
    "push-v3",
    "push-wall-v3",
    "push-back-v3",
    "reach-v3",
    "reach-wall-v3",
    "shelf-place-v3",
    "sweep-into-v3",
    "sweep-v3",
    "window-open-v3",
    "window-close-v3",
)


def _entries(
    entry_point: str, T: int, group: str, experiment: str, k: int | None, ids_kwargs
) -> tuple[CatalogEntry, ...]:
    return tuple(CatalogEntry(i, entry_point, T, kw, group, experiment, k) for i, kw in ids_kwargs)


#: Every task of TASK_MODULES (tests/envs/test_registration.py checks that each module registers exactly these).
CATALOG: tuple[CatalogEntry, ...] = (
    *_entries(
        "mp3rl.envs.tasks.point_reach:PointReachEnv",
        50,
        "test",
        "test",
        10,
        (
            ("mp3rl/PointReach-v0", {}),
            ("mp3rl/PointReachSparse-v0", {"sparse": True}),
            ("mp3rl/PointReachGoalSwitch-v0", {"goal_switch": True}),
        ),
    ),
    *_entries(
        "mp3rl.envs.tasks.reacher5d:Reacher5dEnv",
        200,
        "paper",
        "reacher5d",
        25,
        (("mp3rl/Reacher5d-v0", {"sparse": False}), ("mp3rl/Reacher5dSparse-v0", {"sparse": True})),
    ),
    *_entries(
        "mp3rl.envs.tasks.box_pushing:BoxPushingEnv",
        100,
        "paper",
        "box_pushing",
        25,
        (
            ("mp3rl/BoxPushingDense-v0", {"reward": "dense"}),
            ("mp3rl/BoxPushingTemporalSparse-v0", {"reward": "temporal_sparse"}),
            ("mp3rl/BoxPushingGoalSwitch-v0", {"reward": "dense", "goal_switching": True}),
            ("mp3rl/BoxPushingGoalSwitchSparse-v0", {"reward": "temporal_sparse", "goal_switching": True}),
        ),
    ),
    *_entries(
        "mp3rl.envs.tasks.hopper_jump:HopperJumpEnv",
        250,
        "paper",
        "hopper_jump",
        50,
        (("mp3rl/HopperJump-v0", {"reward": "non_markovian"}), ("mp3rl/HopperJumpStepReward-v0", {"reward": "step"})),
    ),
    *_entries("mp3rl.envs.tasks.beer_pong:BeerPongEnv", 300, "paper", "beer_pong", None, (("mp3rl/BeerPong-v0", {}),)),
    *_entries(
        "mp3rl.envs.tasks.table_tennis:TableTennisEnv",
        350,
        "paper",
        "table_tennis",
        50,
        (
            ("mp3rl/TableTennis-v0", {}),
            ("mp3rl/TableTennisGoalSwitch-v0", {"goal_switching": True}),
            ("mp3rl/TableTennisWind-v0", {"wind": True}),
        ),
    ),
    *_entries(
        "mp3rl.envs.metaworld_tasks:MetaWorldTask",
        500,
        "metaworld",
        "metaworld",
        100,
        tuple(("mp3rl/MetaWorld-" + n, {"task_name": n}) for n in METAWORLD_TASK_NAMES),
    ),
)
_CATALOG: dict[str, CatalogEntry] = {e.env_id: e for e in CATALOG}


@dataclass(frozen=True)
class TaskSpec:
    """A registered task.

    Attributes:
        env_id: gymnasium id, ``mp3rl/<Task>-v0`` or ``mp3rl/MetaWorld-<name>``.
        entry_point: ``"module:Class"`` or a callable creating the step-based env.
        max_episode_steps: horizon T in env steps.
        kwargs: keyword arguments for the entry point.
        mp_defaults: the paper's MP settings for this task (see module docstring).
        group: the task's family, a named set of tasks (what :func:`list_tasks`, :func:`env_ids` and a sweep's
            ``tasks:`` select by): ``"paper"`` for the paper's own tasks, ``"metaworld"`` for the 50 Meta-World
            tasks, ``"test"`` for the small CI tasks.
        experiment: the paper's appendix-F table the task's hyperparameters come from (the keys of
            ``mp3rl.algorithms.presets.PRESETS``): ``"reacher5d"`` (table 1), ``"box_pushing"`` (2), ``"metaworld"``
            (3), ``"hopper_jump"`` (4), ``"beer_pong"`` (5), ``"table_tennis"`` (6) or ``"test"`` (the CI presets);
            the MP variant ids share their task's. Not given (``None``), a task of the ``"test"`` or
            ``"metaworld"`` group gets its group's table (each of those groups is one table); any other task then
            has none (``mp3rl.algorithms.registry.experiment_of`` refuses it).
    """

    env_id: str
    entry_point: Any
    max_episode_steps: int
    kwargs: dict[str, Any] = field(default_factory=dict)
    mp_defaults: dict[str, dict[str, Any]] = field(default_factory=dict)
    group: str = "paper"
    experiment: str | None = None

    def __post_init__(self) -> None:
        if self.experiment is None and self.group in ("test", "metaworld"):
            object.__setattr__(self, "experiment", self.group)


class VariantInfo(NamedTuple):
    """An MP variant id: its step-based ``task`` id, MP type, and k (``None``: black-box, k = T)."""

    task: str
    mp: str
    replan_every: int | None


_TASKS: dict[str, TaskSpec] = {}
_VARIANTS: dict[str, VariantInfo] = {}
_GROUPS: dict[str, str] = {}  # step-based id -> group, for every registered id (catalog or register_task)
_EXPERIMENTS: dict[str, str | None] = {}  # every registered id, step-based and MP variant -> experiment
_loaded = False
_ID_RE = re.compile(r"^(?P<base>.+?)(?P<version>-v\d+)?$")


def variant_id(env_id: str, suffix: str) -> str:
    """``("mp3rl/Reacher5d-v0", "ProDMP")`` -> ``"mp3rl/Reacher5d-ProDMP-v0"`` (the suffix goes before ``-vN``)."""
    m = _ID_RE.match(env_id)
    assert m is not None
    return f"{m['base']}-{suffix}{m['version'] or ''}"


def variants_of(env_id: str, replan_every: int | None, has_mp: bool = True) -> dict[str, VariantInfo]:
    """The MP variant ids of the step-based ``env_id`` (see the module docstring), id -> :class:`VariantInfo`."""
    if not has_mp:
        return {}
    out = {variant_id(env_id, s): VariantInfo(env_id, t, None) for s, t in BLACK_BOX_VARIANTS.items()}
    if replan_every is not None:
        out.update(
            {variant_id(env_id, s): VariantInfo(env_id, t, int(replan_every)) for s, t in REPLAN_VARIANTS.items()}
        )
    return out


def _gym_specs(
    env_id: str,
    entry_point: Any,
    max_episode_steps: int,
    kwargs: dict[str, Any],
    group: str,
    experiment: str | None,
    variants: dict[str, VariantInfo],
) -> list:
    """The gymnasium specs of ``env_id`` and its MP ``variants`` (recorded in ``_GROUPS``, ``_EXPERIMENTS`` and
    ``_VARIANTS``)."""
    from gymnasium.envs.registration import EnvSpec

    _GROUPS[env_id] = group
    _EXPERIMENTS.update(dict.fromkeys([env_id, *variants], experiment))
    _VARIANTS.update(variants)
    out = [EnvSpec(id=env_id, entry_point=entry_point, max_episode_steps=max_episode_steps, kwargs=dict(kwargs))]
    out += [
        EnvSpec(id=vid, entry_point=MP_ENTRY_POINT, max_episode_steps=None, kwargs=info._asdict())
        for vid, info in variants.items()
    ]
    return out


def _gym_register(specs: list) -> None:
    """Put ``specs`` into ``gymnasium.registry`` (ids already there are left as they are).

    ``gymnasium.register`` scans the whole registry for every id (its version check), which made registering the
    ~320 ids cost 0.13 s here; the same check is done once for all of them (every id here is versioned, so it can
    only clash with an unversioned id of the same name).
    """
    new = [s for s in specs if s.id not in gym.registry]
    if not new:
        return
    unversioned = {(s.namespace, s.name) for s in gym.registry.values() if s.version is None}
    for s in new:
        if s.version is None or (s.namespace, s.name) in unversioned:
            raise gym.error.RegistrationError(
                f"{s.id}: mp3rl registers versioned ids only, and none whose name an unversioned id already has"
            )
        gym.registry[s.id] = s


def _default_k(spec: TaskSpec) -> int | None:
    k = ((spec.mp_defaults or {}).get("replan") or {}).get("segment", {}).get("replan_every")
    return None if k is None else int(k)


def register_task(spec: TaskSpec) -> None:
    """Register ``spec`` (a task outside the :data:`CATALOG`) with mp3rl and with gymnasium, its MP variants too
    (idempotent for a registered id). ``ValueError`` for a catalog id: its module registers it
    (:func:`register_catalog_tasks`), from the catalog."""
    if spec.env_id in _TASKS:
        return
    if spec.env_id in _CATALOG:
        raise ValueError(
            f"{spec.env_id} is a task of mp3rl.envs.registry.CATALOG: its module registers it with "
            "register_catalog_tasks (T and k come from the catalog)"
        )
    _register(spec)


def _register(spec: TaskSpec) -> None:
    _TASKS[spec.env_id] = spec
    _gym_register(
        _gym_specs(
            spec.env_id,
            spec.entry_point,
            spec.max_episode_steps,
            spec.kwargs,
            spec.group,
            spec.experiment,
            variants_of(spec.env_id, _default_k(spec), has_mp=bool(spec.mp_defaults)),
        )
    )


def _catalog_entries(entry_point: str) -> list[CatalogEntry]:
    entries = [e for e in CATALOG if e.entry_point == entry_point]
    if not entries:
        raise ValueError(f"mp3rl.envs.registry.CATALOG has no task of entry point {entry_point!r}: add its ids there")
    return entries


def catalog_horizon(entry_point: str) -> int:
    """The horizon T in env steps of the :data:`CATALOG` tasks of ``entry_point`` (``"module:Class"``): what a
    task module takes as its episode length. ``ValueError`` if the catalog has no task of it."""
    return _catalog_entries(entry_point)[0].max_episode_steps


def register_catalog_tasks(entry_point: str, mp_defaults: dict[str, dict[str, Any]]) -> None:
    """Register every :data:`CATALOG` entry of ``entry_point`` (what a task module calls at import).

    The ids, constructor kwargs, T, group, experiment and default k come from the catalog; the module gives what
    only it knows, its MP defaults, whose "replan" setting gets the catalog's k as ``segment.replan_every``.
    ``ValueError`` if the catalog has no entry of ``entry_point``, if the module's "replan" setting names a k of its
    own, or if it has a "replan" setting exactly when the catalog gives no k.
    """
    entries = _catalog_entries(entry_point)
    k = entries[0].replan_every
    replan = mp_defaults.get("replan")
    if (replan is None) != (k is None):
        raise ValueError(
            f"{entry_point}: CATALOG gives replan_every {k!r} but the module's mp_defaults "
            + ("have no 'replan' setting" if replan is None else "have a 'replan' setting")
        )
    if replan is not None:
        if "replan_every" in replan.get("segment", {}):
            raise ValueError(
                f"{entry_point}: mp_defaults['replan']['segment'] sets replan_every; the default k is the "
                "CATALOG's replan_every"
            )
        segment = {"replan_every": k, **replan.get("segment", {})}
        mp_defaults = {**mp_defaults, "replan": {**replan, "segment": segment}}
    for e in entries:
        if e.env_id in _TASKS:  # registered already (a module imported twice)
            continue
        _register(
            TaskSpec(
                env_id=e.env_id,
                entry_point=entry_point,
                max_episode_steps=e.max_episode_steps,
                kwargs=dict(e.kwargs),
                mp_defaults=mp_defaults,
                group=e.group,
                experiment=e.experiment,
            )
        )


def _register_catalog() -> None:
    _gym_register(
        [
            s
            for e in CATALOG
            for s in _gym_specs(
                e.env_id,
                e.entry_point,
                e.max_episode_steps,
                e.kwargs,
                e.group,
                e.experiment,
                variants_of(e.env_id, e.replan_every),
            )
        ]
    )


def _load_all() -> None:
    global _loaded
    if _loaded:
        return
    for name in TASK_MODULES:
        importlib.import_module(name)
    _loaded = True


def list_tasks(group: str | None = None) -> list[str]:
    """Registered step-based env ids, sorted; optionally only those of ``group`` (imports every task module)."""
    _load_all()
    return sorted(k for k, s in _TASKS.items() if group is None or s.group == group)


def env_ids(group: str | None = None, kind: str = "all") -> list[str]:
    """Every id registered with gymnasium by mp3rl, sorted, without importing a task module.

    Args:
        group: only tasks of this group (``"paper"``, ``"metaworld"``, ``"test"``).
        kind: ``"all"``, ``"step"`` (step-based ids) or ``"mp"`` (MP variant ids).
    """
    if kind not in ("all", "step", "mp"):
        raise ValueError(f"kind must be 'all', 'step' or 'mp', got {kind!r}")
    out = []
    if kind in ("all", "step"):
        out += [i for i, g in _GROUPS.items() if group is None or g == group]
    if kind in ("all", "mp"):
        out += [i for i, v in _VARIANTS.items() if group is None or _GROUPS.get(v.task) == group]
    return sorted(out)


def task_experiment(env_id: str) -> str | None:
    """The :attr:`TaskSpec.experiment` of a registered id, step-based or MP variant (``None``: the task has none).

    Catalog ids are answered without importing their task module; ``KeyError`` naming the known ids if unknown.
    """
    if env_id not in _EXPERIMENTS:
        task_spec(env_id)  # imports every task module (registering tasks outside the catalog), or raises KeyError
    return _EXPERIMENTS[env_id]


def variant_info(env_id: str) -> VariantInfo | None:
    """The :class:`VariantInfo` of an MP variant id, ``None`` for any other id."""
    return _VARIANTS.get(env_id)


def task_spec(env_id: str) -> TaskSpec:
    """The :class:`TaskSpec` of the step-based ``env_id``; ``KeyError`` naming the known ids if unknown."""
    if env_id not in _TASKS and env_id in _CATALOG:
        importlib.import_module(_CATALOG[env_id].entry_point.split(":")[0])
    if env_id not in _TASKS:
        _load_all()
    if env_id not in _TASKS:
        hint = ""
        if env_id in _VARIANTS:
            hint = f" ({env_id!r} is an MP variant of {_VARIANTS[env_id].task!r}: use gymnasium.make)"
        raise KeyError(f"unknown env id {env_id!r}{hint}; known ids: {', '.join(sorted(_TASKS))}")
    return _TASKS[env_id]


def default_replan_every(env_id: str) -> int | None:
    """The default planning horizon k of the step-based ``env_id`` (its "replan" MP setting), ``None`` if it has
    none; catalog ids are answered without importing their module. ``KeyError`` as :func:`task_spec`."""
    if env_id in _CATALOG:
        return _CATALOG[env_id].replan_every
    return _default_k(task_spec(env_id))


def make_mp_env(
    task: str,
    mp: str | dict[str, Any],
    replan_every: int | None = None,
    render_mode: str | None = None,
    **overrides: Any,
) -> gym.Env:
    """Entry point of the MP variant ids: :func:`make` ``(task, mp=mp, replan_every=replan_every, **overrides)``.

    ``render_mode`` (as ``gymnasium.make`` passes it) goes to the task env's constructor (``env_kwargs``).
    """
    if render_mode is not None:
        env_kwargs = dict(overrides.pop("env_kwargs", None) or {})
        env_kwargs["render_mode"] = render_mode
        overrides["env_kwargs"] = env_kwargs
    from mp3rl.envs.segment_wrapper import build_mp_env

    return build_mp_env(task_spec(task), mp=mp, replan_every=replan_every, **overrides)


def make(env_id: str, mp: str | None = None, replan_every: int | None = None, **overrides: Any) -> gym.Env:
    """Build a task env.

    Args:
        env_id: a registered id (see :func:`env_ids`): step-based, or an MP variant id (then ``mp`` must be
            ``None``; ``replan_every`` and ``overrides`` override its registered settings).
        mp: ``None`` for the step-based env; ``"prodmp"``, ``"promp"`` or ``"dmp"`` for the MP variant (overrides
            the task default's ``mp_type``), or a dict of MPConfig overrides (MP type from it or the task default).
        replan_every: planning horizon k in env steps for the MP variant; ``None`` is black-box (k = T).
        **overrides: for the MP variant, ``mp_config={...}`` (MPConfig fields; ``mp`` itself names the type),
            ``controller={...}``, ``segment={...}`` dicts merged over the task's defaults, and ``env_kwargs={...}``
            for the task env's constructor (see :func:`mp3rl.envs.segment_wrapper.build_mp_env`); for the
            step-based env, keyword arguments of the env's constructor.

    Unlike ``gymnasium.make`` this returns the env without gymnasium's checker / order-enforcing wrappers.
    """
    variant = _VARIANTS.get(env_id)
    if variant is not None and env_id not in _TASKS:
        if mp is not None:
            raise ValueError(f"{env_id} is an MP variant (mp={variant.mp!r}); pass mp=None or use {variant.task!r}")
        k = variant.replan_every if replan_every is None else replan_every
        return make_mp_env(variant.task, variant.mp, k, **overrides)
    spec = task_spec(env_id)
    if mp is None:
        if replan_every is not None:
            raise ValueError("replan_every needs an MP variant: pass mp='prodmp', 'promp' or 'dmp'")
        return gym.make(env_id, **overrides)
    from mp3rl.envs.segment_wrapper import build_mp_env

    return build_mp_env(spec, mp=mp, replan_every=replan_every, **overrides)


_register_catalog()
