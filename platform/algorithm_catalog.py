"""The catalog of algorithms a sweep may name: the platform's one door to :mod:`mp3rl.algorithms.registry` and to
algorithm plugins.

The platform never imports an algorithm class directly; it asks this module for names, presets, env kwargs and
instances (:func:`resolve` then :meth:`ResolvedAlgorithm.build` is the whole sequence for one task). Every lookup
goes through one table, :func:`providers`: the registry's ``ALGORITHMS`` (each row has the three methods of
:class:`AlgorithmProvider`; a bad name, key or value is a ``ValueError`` naming it) and the plugins'. Extra
algorithms can be plugged in without touching the registry: set ``MP3RL_ALGORITHM_PLUGINS`` to a comma-separated
list of importable modules, each defining ``ALGORITHMS: dict[str, provider]`` where a provider has the three methods
of :class:`AlgorithmProvider`. The
variable is read in every process (driver, Tune trainables, Ray actors inherit the driver's environment), so a
plugin works everywhere an algorithm is built; a plugin module that does not import fails loudly. The platform's
fault-injection tests use this.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
from typing import Any, Protocol

PLUGIN_ENV_VAR = "MP3RL_ALGORITHM_PLUGINS"


class AlgorithmProvider(Protocol):
    """What a plugin supplies per algorithm name (same meaning as the registry functions)."""

    def resolve_config(self, task_id: str, overrides: dict[str, Any]) -> Any: ...

    def env_kwargs(self, config: Any) -> dict[str, Any]: ...

    def make_algorithm(self, obs_space: Any, action_space: Any, config: Any, seed: int) -> Any: ...


def load_plugins() -> dict[str, AlgorithmProvider]:
    """Import the plugin modules named in ``MP3RL_ALGORITHM_PLUGINS`` (they may also register tasks: call this in a
    fresh process before building envs) and return their algorithms by name."""
    found: dict[str, AlgorithmProvider] = {}
    for name in filter(None, (s.strip() for s in os.environ.get(PLUGIN_ENV_VAR, "").split(","))):
        found.update(importlib.import_module(name).ALGORITHMS)
    return found


def providers() -> dict[str, AlgorithmProvider]:
    """Every algorithm a sweep may name, by name, in order: the rows of the registry's ``ALGORITHMS`` (each one a
    provider), then the plugins' (a plugin of a registry name replaces that row)."""
    from mp3rl.algorithms import registry

    return {**registry.ALGORITHMS, **load_plugins()}


def provider(algorithm: str) -> AlgorithmProvider:
    """The provider of ``algorithm``; ``ValueError`` naming the allowed names if there is none."""
    found = providers()
    if algorithm not in found:
        raise ValueError(f"unknown algorithm {algorithm!r}; allowed: {', '.join(found) or '(none registered)'}")
    return found[algorithm]


def algorithm_names() -> tuple[str, ...]:
    """Every algorithm name a sweep may use: the registry's ``ALGORITHM_NAMES`` then plugin names."""
    return tuple(providers())


def experiment_of(task_id: str) -> str:
    """Which appendix-F table a task belongs to (the registry's answer; ``"test"`` for the test group)."""
    from mp3rl.algorithms import registry

    return registry.experiment_of(task_id)


def resolve_config(algorithm: str, task_id: str, overrides: dict[str, Any]) -> Any:
    """The preset of ``algorithm`` for ``task_id``'s table with ``overrides`` applied (``ValueError`` if bad)."""
    return provider(algorithm).resolve_config(task_id, dict(overrides))


def env_kwargs(algorithm: str, config: Any) -> dict[str, Any]:
    """Keyword arguments for ``mp3rl.envs.make(task_id, **kwargs)`` (MP type, replan_every, MP overrides)."""
    return dict(provider(algorithm).env_kwargs(config))


def make_algorithm(algorithm: str, obs_space: Any, action_space: Any, config: Any, seed: int) -> Any:
    """A fresh :class:`mp3rl.algorithms.base.Algorithm` for the given spaces."""
    return provider(algorithm).make_algorithm(obs_space, action_space, config, seed)


@dataclasses.dataclass(frozen=True)
class ResolvedAlgorithm:
    """An algorithm resolved for one task: what a trial, the renderer and the benchmarks all start from.

    Attributes:
        algorithm: canonical name; task: env id; config: the resolved config (preset + overrides);
        env_kwargs: kwargs of ``mp3rl.envs.make(task, **env_kwargs)`` (the MP variant the algorithm acts on).
    """

    algorithm: str
    task: str
    config: Any
    env_kwargs: dict[str, Any]

    def make_env(self) -> Any:
        """One env of the task as the algorithm sees it (:func:`mp3rl.algorithms.sampling.make_env`)."""
        from mp3rl.algorithms.sampling import make_env

        return make_env(self.task, self.env_kwargs)

    def build(self, seed: int) -> Any:
        """A fresh :class:`mp3rl.algorithms.base.Algorithm` for the task's observation and action spaces (read
        from one env built and closed here)."""
        env = self.make_env()
        try:
            return make_algorithm(self.algorithm, env.observation_space, env.action_space, self.config, seed)
        finally:
            env.close()


def resolve(algorithm: str, task_id: str, overrides: dict[str, Any] | None = None) -> ResolvedAlgorithm:
    """``algorithm``'s config for ``task_id`` with ``overrides`` (:func:`resolve_config`) and its env kwargs
    (:func:`env_kwargs`); ``ValueError`` naming a bad name, key or value."""
    config = resolve_config(algorithm, task_id, dict(overrides or {}))
    return ResolvedAlgorithm(algorithm, task_id, config, env_kwargs(algorithm, config))


def config_to_dict(config: Any) -> dict[str, Any]:
    """A resolved config (dataclass, pydantic model, mapping or object with ``to_dict``) as a plain nested dict."""
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return dataclasses.asdict(config)
    if hasattr(config, "model_dump"):
        return config.model_dump()
    if hasattr(config, "to_dict"):
        return dict(config.to_dict())
    if isinstance(config, dict):
        return {k: config_to_dict(v) if isinstance(v, dict) else v for k, v in config.items()}
    return dict(vars(config))


def flatten(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dict -> ``{"a.b.c": value}`` (lists and scalars are leaves)."""
    flat: dict[str, Any] = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat
