"""The algorithms' public door for the platform: one table of the ten methods, and the functions the platform calls.

    ALGORITHMS: dict[str, AlgorithmSpec]             the table; every list below is derived from it
    ALGORITHM_NAMES                                  the ten canonical names, in the table's order
    experiment_of(task_id) -> str                    which appendix-F table a task belongs to (its TaskSpec's)
    preset(algorithm, experiment) -> dict | None     one column of that table (what differs from the defaults)
    resolve_config(algorithm, task_id, overrides)    the table's preset + overrides, validated
    env_kwargs(algorithm, config) -> dict            kwargs of mp3rl.envs.make(task_id, **kwargs)
    make_algorithm(algorithm, obs_space, action_space, config, seed) -> Algorithm

These are the contract with ``mp3rl.platform.algorithm_catalog`` (the platform's one door to the algorithms, which
looks methods up in ``ALGORITHMS``, each row a provider of ``resolve_config``, ``env_kwargs`` and
``make_algorithm``, beside the plugins' providers): the names and signatures above stay; a bad name, key or value is a ``ValueError`` naming it and the allowed ones
(:class:`mp3rl.algorithms.config.ConfigError` with the config field's path for a config field).

Nothing here touches Ray or builds envs (``experiment_of`` reads the task registry's catalog; only tasks outside the
catalog import their module). A (task table, algorithm) pair the paper does not give (e.g. MP3 on the reacher, table
1) falls back to the algorithm's config defaults; the resolved config's ``preset`` field says which one was used.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from mp3rl.algorithms.base import Algorithm, SampleKind
from mp3rl.algorithms.config import (
    BaseConfig,
    CMOREConfig,
    ConfigError,
    ESConfig,
    MP3Config,
    MP3PPOConfig,
    NDPConfig,
    PPOConfig,
    SACConfig,
    TRPLConfig,
    build_config,
)
from mp3rl.algorithms.presets import EXPERIMENTS, PRESETS, TABLES

# Config keys that become the segment wrapper's settings (``segment={...}`` of mp3rl.envs.make): the event triggers
# and the plan limit. Only replanning methods may set them.
REPLANNING_KEYS = ("tracking_error_threshold", "replan_on_obs_change", "max_plans")
# Config keys that become MPConfig overrides (``mp={...}`` of mp3rl.envs.make), under the same names: the tables'
# "MP type", "number basis functions", "number zero basis" and "weight scale" rows.
MP_KEYS = ("mp_type", "num_basis", "num_basis_zero_start", "weights_scale")


@dataclass(frozen=True)
class AlgorithmSpec:
    """One method: what the registry needs to resolve, place and build it.

    Attributes:
        name: the canonical name (sweep files, MLflow tag ``mp3rl.algorithm``, ``Algorithm.name``).
        algorithm: ``"module:Class"`` of the :class:`~mp3rl.algorithms.base.Algorithm` (imported when built).
        config: its config class (:mod:`mp3rl.algorithms.config`).
        sample_kind: what one decision is: an env step (step-based env, ``env_kwargs`` gives ``{}``; NDP's DMP
            lives in its policy), an MP segment (replanning every k steps on the MP env) or a whole episode
            (black-box, one plan per episode on the MP env). The class's ``sample_kind`` (a test asserts it).
        sibling: the replanning / black-box twin (``mp3`` <-> ``mp3-bb``), named by the errors: a replanning
            method requires ``replan_every``, every black-box one (ES and CMORE, which have no twin, too) refuses it.
    """

    name: str
    algorithm: str
    config: type[BaseConfig]
    sample_kind: SampleKind
    sibling: str | None = None

    @property
    def mp(self) -> bool:
        """Acts through a movement primitive on the task's MP env."""
        return self.sample_kind is not SampleKind.STEPS

    @property
    def replanning(self) -> bool:
        """Replans every k env steps (and may take the event triggers of ``REPLANNING_KEYS``)."""
        return self.sample_kind is SampleKind.SEGMENTS

    def algorithm_class(self) -> type[Algorithm]:
        module, cls = self.algorithm.split(":")
        return getattr(importlib.import_module(module), cls)

    # The three methods of ``mp3rl.platform.algorithm_catalog.AlgorithmProvider``: the platform looks a method up
    # in one table of providers, this registry's rows and the plugins' alike.
    def resolve_config(self, task_id: str, overrides: dict[str, Any]) -> Any:
        """:func:`resolve_config` of this method."""
        return resolve_config(self.name, task_id, overrides)

    def env_kwargs(self, config: Any) -> dict[str, Any]:
        """:func:`env_kwargs` of this method."""
        return env_kwargs(self.name, config)

    def make_algorithm(self, obs_space: Any, action_space: Any, config: Any, seed: int) -> Algorithm:
        """:func:`make_algorithm` of this method."""
        return make_algorithm(self.name, obs_space, action_space, config, seed)


_ALG = "mp3rl.algorithms."
_SEGMENTS, _EPISODES, _STEPS = SampleKind.SEGMENTS, SampleKind.EPISODES, SampleKind.STEPS
ALGORITHMS: dict[str, AlgorithmSpec] = {
    s.name: s
    for s in (
        AlgorithmSpec("mp3", _ALG + "mp3:MP3", MP3Config, _SEGMENTS, sibling="mp3-bb"),
        AlgorithmSpec("mp3-bb", _ALG + "mp3:MP3BB", MP3Config, _EPISODES, sibling="mp3"),
        AlgorithmSpec("mp3-ppo", _ALG + "mp3_ppo:MP3PPO", MP3PPOConfig, _SEGMENTS, sibling="mp3-bb-ppo"),
        AlgorithmSpec("mp3-bb-ppo", _ALG + "mp3_ppo:MP3BBPPO", MP3PPOConfig, _EPISODES, sibling="mp3-ppo"),
        AlgorithmSpec("ppo", _ALG + "ppo:PPO", PPOConfig, _STEPS),
        AlgorithmSpec("trpl", _ALG + "trpl:TRPL", TRPLConfig, _STEPS),
        AlgorithmSpec("sac", _ALG + "sac:SAC", SACConfig, _STEPS),
        AlgorithmSpec("ndp", _ALG + "ndp:NDP", NDPConfig, _STEPS),
        AlgorithmSpec("es", _ALG + "es:ES", ESConfig, _EPISODES),
        AlgorithmSpec("cmore", _ALG + "cmore:CMORE", CMOREConfig, _EPISODES),
    )
}

ALGORITHM_NAMES: tuple[str, ...] = tuple(ALGORITHMS)
CONFIG_CLASSES: dict[str, type[BaseConfig]] = {name: s.config for name, s in ALGORITHMS.items()}
# Algorithms acting through a movement primitive on the MP env; ``REPLANNING`` ones replan every k steps.
MP_ALGORITHMS: tuple[str, ...] = tuple(name for name, s in ALGORITHMS.items() if s.mp)
REPLANNING: tuple[str, ...] = tuple(name for name, s in ALGORITHMS.items() if s.replanning)


def algorithm_spec(algorithm: str) -> AlgorithmSpec:
    """The table row of ``algorithm``; ``ValueError`` naming the allowed names if unknown."""
    spec = ALGORITHMS.get(algorithm)
    if spec is None:
        raise ValueError(f"unknown algorithm {algorithm!r}; allowed: {', '.join(ALGORITHM_NAMES)}")
    return spec


def experiment_of(task_id: str) -> str:
    """The appendix-F table of a task id (step-based or MP variant): its :attr:`mp3rl.envs.TaskSpec.experiment`.

    One of :data:`mp3rl.algorithms.presets.EXPERIMENTS` (``"reacher5d"``, ``"box_pushing"``, ``"metaworld"``,
    ``"hopper_jump"``, ``"beer_pong"``, ``"table_tennis"``, ``"test"``); ``ValueError`` for an unknown id or a task
    that names no table.
    """
    from mp3rl.envs.registry import task_experiment

    try:
        experiment = task_experiment(task_id)
    except KeyError:
        raise ValueError(
            f"task {task_id!r} belongs to no experiment of appendix F: it is not a registered task (see `mp3rl envs`)"
        ) from None
    if experiment is None:
        raise ValueError(
            f"task {task_id!r} belongs to no experiment of appendix F: its TaskSpec.experiment is None; "
            f"allowed: {', '.join(EXPERIMENTS)}"
        )
    return experiment


def preset(algorithm: str, experiment: str) -> dict[str, Any] | None:
    """Where one column of the table differs from the config defaults; ``None`` if the paper has no such column."""
    algorithm_spec(algorithm)
    if experiment not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {experiment!r}; allowed: {', '.join(EXPERIMENTS)}")
    column = PRESETS[experiment].get(algorithm)
    return None if column is None else dict(column)


def resolve_config(algorithm: str, task_id: str, overrides: dict[str, Any] | None = None) -> Any:
    """Preset of ``algorithm`` for ``task_id``'s table, then ``overrides``; validated.

    :class:`~mp3rl.algorithms.config.ConfigError` (a ``ValueError``) naming the bad key (and the allowed keys) or
    the bad value (and the allowed values); its ``loc`` is the config field's path. ``ValueError`` for an unknown
    algorithm or task.
    """
    spec = algorithm_spec(algorithm)
    experiment = experiment_of(task_id)
    column = preset(algorithm, experiment)
    values = dict(column or {})
    values["preset"] = "defaults" if column is None else f"{TABLES[experiment]}/{algorithm}"
    values.update(overrides or {})
    if spec.replanning and values.get("replan_every") is None:
        values["replan_every"] = _task_replan_every(task_id)  # no table value: the task's own k
    config = build_config(spec.config, values, f"{algorithm} on {task_id}")
    if spec.sample_kind is SampleKind.EPISODES and config.replan_every is not None:
        # one decision per episode: a k < T would hand the method segments it treats as whole episodes
        instead = f"use {spec.sibling} to replan" if spec.sibling else f"{algorithm} has no replanning variant"
        raise ConfigError(
            f"{algorithm}: replan_every must be null (black-box, k = T), got {config.replan_every}; {instead}",
            ("replan_every",),
        )
    if spec.replanning and config.replan_every is None:
        raise ConfigError(
            f"{algorithm}: replan_every (k) must be a positive int; use {spec.sibling} for black-box", ("replan_every",)
        )
    if not spec.replanning:
        for key in REPLANNING_KEYS:
            if getattr(config, key, None) is not None:
                raise ConfigError(
                    f"{algorithm}: {key} is a replanning setting, for {' and '.join(REPLANNING)} only: "
                    f"{algorithm} makes one decision per episode, so an event trigger would cut its "
                    f"episodes after the first segment; set {key} to null or use a replanning method",
                    (key,),
                )
    return config


def _task_replan_every(task_id: str) -> int | None:
    """The replanning horizon k of the task's "replan" MP defaults, if the task is registered and has one."""
    from mp3rl.envs.registry import default_replan_every

    try:
        return default_replan_every(task_id)
    except KeyError:
        return None


def env_kwargs(algorithm: str, config: Any) -> dict[str, Any]:
    """Keyword arguments of ``mp3rl.envs.make(task_id, **kwargs)`` for this algorithm and config.

    Step-based methods (PPO, TRPL, SAC, NDP: NDP's DMP lives in its policy) get ``{}``, the plain env. MP methods
    get ``mp`` as a dict of MPConfig overrides (only what the tables give, :data:`MP_KEYS`; the rest stays the
    task's default) and
    ``replan_every`` (k, ``None`` for black-box). Methods with a discount factor (MP3, MP3-BB, MP3-PPO,
    MP3-BB-PPO) also get ``segment={"gamma": config.gamma}``: the within-segment discount of eq. 1 (and of eq. 3
    for k = T) is the method's gamma; ES and CMORE have none (the tables' "n.a.") and keep the wrapper's plain sum.
    Replanning methods with an event trigger or a plan limit set (``REPLANNING_KEYS``) get those SegmentConfig
    fields in ``segment`` too (merged over the task's defaults by ``mp3rl.envs.make``).
    """
    if not algorithm_spec(algorithm).mp:
        return {}
    mp = {key: getattr(config, key) for key in MP_KEYS if getattr(config, key) is not None}
    kwargs: dict[str, Any] = {"mp": mp, "replan_every": config.replan_every}
    if hasattr(config, "gamma"):
        kwargs["segment"] = {"gamma": config.gamma}
    for key in REPLANNING_KEYS:
        value = getattr(config, key, None)
        if value is not None:
            kwargs.setdefault("segment", {})[key] = list(value) if isinstance(value, tuple) else value
    return kwargs


def algorithm_class(algorithm: str) -> type[Algorithm]:
    """The :class:`~mp3rl.algorithms.base.Algorithm` subclass of ``algorithm`` (imports its module)."""
    return algorithm_spec(algorithm).algorithm_class()


def make_algorithm(algorithm: str, obs_space: Any, action_space: Any, config: Any, seed: int) -> Algorithm:
    """A fresh algorithm instance; ``config`` must be the resolved config of ``algorithm``."""
    spec = algorithm_spec(algorithm)
    if not isinstance(config, spec.config):
        raise ValueError(
            f"{algorithm} needs a {spec.config.__name__} (from resolve_config), got {type(config).__name__}"
        )
    return spec.algorithm_class()(obs_space, action_space, config, seed)
