"""The algorithms' public door for the platform (contract in the lead's cross-team contracts).

    ALGORITHM_NAMES                                  the ten canonical names
    experiment_of(task_id) -> str                    which appendix-F table a task belongs to
    resolve_config(algorithm, task_id, overrides)    the table's preset + overrides, validated
    env_kwargs(algorithm, config) -> dict            kwargs of mp3rl.envs.make(task_id, **kwargs)
    make_algorithm(algorithm, obs_space, action_space, config, seed) -> Algorithm

Nothing here touches Ray or builds envs (``experiment_of`` only reads the task registry's group when the id is
registered). A (task table, algorithm) pair the paper does not give (e.g. MP3 on the reacher, table 1) falls back to
the algorithm's config defaults; the resolved config's ``preset`` field says which one was used.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from mp3rl.algorithms.base import Algorithm
from mp3rl.algorithms.config import (
    CMOREConfig,
    ESConfig,
    MP3Config,
    MP3PPOConfig,
    NDPConfig,
    PPOConfig,
    SACConfig,
    TRPLConfig,
    build_config,
)
from mp3rl.algorithms.presets import EXPERIMENTS, PRESETS

ALGORITHM_NAMES = ("mp3", "mp3-bb", "mp3-ppo", "mp3-bb-ppo", "ppo", "trpl", "sac", "ndp", "es", "cmore")

CONFIG_CLASSES: dict[str, type] = {
    "mp3": MP3Config,
    "mp3-bb": MP3Config,
    "mp3-ppo": MP3PPOConfig,
    "mp3-bb-ppo": MP3PPOConfig,
    "ppo": PPOConfig,
    "trpl": TRPLConfig,
    "sac": SACConfig,
    "ndp": NDPConfig,
    "es": ESConfig,
    "cmore": CMOREConfig,
}

# Algorithms acting through a movement primitive on the MP env; ``REPLANNING`` ones replan every k steps.
MP_ALGORITHMS = ("mp3", "mp3-bb", "mp3-ppo", "mp3-bb-ppo", "es", "cmore")
REPLANNING = ("mp3", "mp3-ppo")
# Config keys that become the segment wrapper's settings (``segment={...}`` of mp3rl.envs.make): the event triggers
# and the plan limit. Only ``REPLANNING`` methods may set them.
REPLANNING_KEYS = ("tracking_error_threshold", "replan_on_obs_change", "max_plans")

# Task-id stems of the paper's experiments (appendix F table of each).
_EXPERIMENT_STEMS = (
    ("mp3rl/Reacher5d", "reacher5d"),
    ("mp3rl/BoxPushing", "box_pushing"),
    ("mp3rl/HopperJump", "hopper_jump"),
    ("mp3rl/BeerPong", "beer_pong"),
    ("mp3rl/TableTennis", "table_tennis"),
    ("mp3rl/MetaWorld-", "metaworld"),
    ("mp3rl/PointReach", "test"),
)


_TABLE_NAMES = {
    "reacher5d": "table1",
    "box_pushing": "table2",
    "metaworld": "table3",
    "hopper_jump": "table4",
    "beer_pong": "table5",
    "table_tennis": "table6",
    "test": "test",
}


def _check_algorithm(algorithm: str) -> None:
    if algorithm not in ALGORITHM_NAMES:
        raise ValueError(f"unknown algorithm {algorithm!r}; allowed: {', '.join(ALGORITHM_NAMES)}")


def experiment_of(task_id: str) -> str:
    """``"reacher5d" | "box_pushing" | "hopper_jump" | "beer_pong" | "table_tennis" | "metaworld" | "test"``."""
    for stem, experiment in _EXPERIMENT_STEMS:
        if task_id.startswith(stem):
            return experiment
    try:
        from mp3rl.envs.registry import task_spec

        group = task_spec(task_id).group
    except KeyError:
        group = None
    if group in ("test", "metaworld"):
        return group
    stems = ", ".join(stem + "*" for stem, _ in _EXPERIMENT_STEMS)
    raise ValueError(
        f"task {task_id!r} belongs to no experiment of appendix F; known task ids: {stems}, or a "
        f"registered task of group 'test'"
    )


def preset(algorithm: str, experiment: str) -> dict[str, Any]:
    """The table's values for one column (empty if the paper gives none for this pair)."""
    _check_algorithm(algorithm)
    if experiment not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {experiment!r}; allowed: {', '.join(EXPERIMENTS)}")
    return dict(PRESETS[experiment].get(algorithm, {}))


def resolve_config(algorithm: str, task_id: str, overrides: dict[str, Any] | None = None) -> Any:
    """Preset of ``algorithm`` for ``task_id``'s table, then ``overrides``; validated.

    ``ValueError`` naming the bad key (and the allowed keys) or the bad value (and the allowed values).
    """
    _check_algorithm(algorithm)
    experiment = experiment_of(task_id)
    values = preset(algorithm, experiment)
    values["preset"] = f"{_TABLE_NAMES[experiment]}/{algorithm}" if values else "defaults"
    overrides = dict(overrides or {})
    cls = CONFIG_CLASSES[algorithm]
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"{algorithm}: unknown config key(s) {unknown}; allowed: {sorted(known - {'preset'})}")
    values.update(overrides)
    if algorithm in REPLANNING and values.get("replan_every") is None:
        values["replan_every"] = _task_replan_every(task_id)  # no table value: the task's own k
    config = build_config(cls, values, f"{algorithm} on {task_id}")
    if algorithm in ("mp3-bb", "mp3-bb-ppo") and config.replan_every is not None:
        raise ValueError(
            f"{algorithm}: replan_every must be null (black-box, k = T), got {config.replan_every}; "
            f"use {algorithm.replace('-bb', '')} to replan"
        )
    if algorithm in REPLANNING and config.replan_every is None:
        black_box = algorithm.replace("mp3", "mp3-bb")
        raise ValueError(f"{algorithm}: replan_every (k) must be a positive int; use {black_box} for black-box")
    if algorithm not in REPLANNING:
        for key in REPLANNING_KEYS:
            if getattr(config, key, None) is not None:
                raise ValueError(
                    f"{algorithm}: {key} is a replanning setting, for {' and '.join(REPLANNING)} only: "
                    f"{algorithm} makes one decision per episode, so an event trigger would cut its "
                    f"episodes after the first segment; set {key} to null or use a replanning method"
                )
    return config


def _task_replan_every(task_id: str) -> int | None:
    """The replanning horizon k of the task's "replan" MP defaults, if the task is registered and has one."""
    try:
        from mp3rl.envs.registry import task_spec

        spec = task_spec(task_id)
    except KeyError:
        return None
    return (spec.mp_defaults or {}).get("replan", {}).get("segment", {}).get("replan_every")


def env_kwargs(algorithm: str, config: Any) -> dict[str, Any]:
    """Keyword arguments of ``mp3rl.envs.make(task_id, **kwargs)`` for this algorithm and config.

    Step-based methods (PPO, TRPL, SAC, NDP: NDP's DMP lives in its policy) get ``{}``, the plain env. MP methods
    get ``mp`` as a dict of MPConfig overrides (only what the tables give: ``mp_type``, ``num_basis``,
    ``num_basis_zero_start`` from "number zero basis", ``weights_scale``; the rest stays the task's default) and
    ``replan_every`` (k, ``None`` for black-box). Methods with a discount factor (MP3, MP3-BB, MP3-PPO,
    MP3-BB-PPO) also get ``segment={"gamma": config.gamma}``: the within-segment discount of eq. 1 (and of eq. 3
    for k = T) is the method's gamma; ES and CMORE have none (the tables' "n.a.") and keep the wrapper's plain sum.
    Replanning methods with an event trigger or a plan limit set (``REPLANNING_KEYS``) get those SegmentConfig
    fields in ``segment`` too (merged over the task's defaults by ``mp3rl.envs.make``).
    """
    _check_algorithm(algorithm)
    if algorithm not in MP_ALGORITHMS:
        return {}
    mp: dict[str, Any] = {}
    if config.mp_type is not None:
        mp["mp_type"] = config.mp_type
    if config.num_basis is not None:
        mp["num_basis"] = config.num_basis
    if config.num_zero_basis is not None:
        mp["num_basis_zero_start"] = config.num_zero_basis
    if config.weights_scale is not None:
        mp["weights_scale"] = config.weights_scale
    kwargs: dict[str, Any] = {"mp": mp, "replan_every": config.replan_every}
    if hasattr(config, "gamma"):
        kwargs["segment"] = {"gamma": config.gamma}
    for key in REPLANNING_KEYS:
        value = getattr(config, key, None)
        if value is not None:
            kwargs.setdefault("segment", {})[key] = list(value) if isinstance(value, tuple) else value
    return kwargs


def algorithm_class(algorithm: str) -> type[Algorithm]:
    _check_algorithm(algorithm)
    if algorithm == "ppo":
        from mp3rl.algorithms.ppo import PPO as cls
    elif algorithm == "trpl":
        from mp3rl.algorithms.trpl import TRPL as cls
    elif algorithm == "sac":
        from mp3rl.algorithms.sac import SAC as cls
    elif algorithm == "mp3":
        from mp3rl.algorithms.mp3 import MP3 as cls
    elif algorithm == "mp3-bb":
        from mp3rl.algorithms.mp3 import MP3BB as cls
    elif algorithm == "mp3-ppo":
        from mp3rl.algorithms.mp3_ppo import MP3PPO as cls
    elif algorithm == "mp3-bb-ppo":
        from mp3rl.algorithms.mp3_ppo import MP3BBPPO as cls
    elif algorithm == "ndp":
        from mp3rl.algorithms.ndp import NDP as cls
    elif algorithm == "es":
        from mp3rl.algorithms.es import ES as cls
    else:
        from mp3rl.algorithms.cmore import CMORE as cls
    return cls


def make_algorithm(algorithm: str, obs_space: Any, action_space: Any, config: Any, seed: int) -> Algorithm:
    """A fresh algorithm instance; ``config`` must be the resolved config of ``algorithm``."""
    cls = algorithm_class(algorithm)
    expected = CONFIG_CLASSES[algorithm]
    if not isinstance(config, expected):
        raise ValueError(f"{algorithm} needs a {expected.__name__} (from resolve_config), got {type(config).__name__}")
    return cls(obs_space, action_space, config, seed)
