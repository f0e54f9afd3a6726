"""The platform's one door to the algorithms: the contract of ``mp3rl.algorithms.registry`` plus plugins.

The platform never imports an algorithm class directly; it asks this module for names, presets, env kwargs and
instances. By default everything comes from ``mp3rl.algorithms.registry`` (the contract in
``prompts/contracts_extra.md``). Extra algorithms can be plugged in without touching the registry: set
``MP3RL_ALGORITHM_PLUGINS`` to a comma-separated list of importable modules, each defining
``ALGORITHMS: dict[str, provider]`` where a provider has the three methods of :class:`AlgorithmProvider`. The
variable is read in every process (driver, Tune trainables, Ray actors inherit the driver's environment), so a
plugin works everywhere an algorithm is built. The platform's fault-injection tests use this.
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


def _registry():
    """``mp3rl.algorithms.registry`` or ``None`` while it is not written yet."""
    try:
        return importlib.import_module("mp3rl.algorithms.registry")
    except ModuleNotFoundError as err:
        if err.name != "mp3rl.algorithms.registry":
            raise
        return None


def _plugins() -> dict[str, AlgorithmProvider]:
    found: dict[str, AlgorithmProvider] = {}
    for name in filter(None, (s.strip() for s in os.environ.get(PLUGIN_ENV_VAR, "").split(","))):
        found.update(importlib.import_module(name).ALGORITHMS)
    return found


def algorithm_names() -> tuple[str, ...]:
    """Every algorithm name a sweep may use: the registry's ``ALGORITHM_NAMES`` then plugin names."""
    reg = _registry()
    names = tuple(reg.ALGORITHM_NAMES) if reg is not None else ()
    return names + tuple(n for n in _plugins() if n not in names)


def experiment_of(task_id: str) -> str:
    """Which appendix-F table a task belongs to (the registry's answer; ``"test"`` for the test group)."""
    reg = _registry()
    if reg is not None:
        return reg.experiment_of(task_id)
    from mp3rl.envs import task_spec

    return task_spec(task_id).group


def _check_name(algorithm: str) -> None:
    names = algorithm_names()
    if algorithm not in names:
        raise ValueError(f"unknown algorithm {algorithm!r}; allowed: {', '.join(names) or '(none registered)'}")


def resolve_config(algorithm: str, task_id: str, overrides: dict[str, Any]) -> Any:
    """The preset of ``algorithm`` for ``task_id``'s table with ``overrides`` applied (``ValueError`` if bad)."""
    _check_name(algorithm)
    plugins = _plugins()
    if algorithm in plugins:
        return plugins[algorithm].resolve_config(task_id, dict(overrides))
    return _registry().resolve_config(algorithm, task_id, dict(overrides))


def env_kwargs(algorithm: str, config: Any) -> dict[str, Any]:
    """Keyword arguments for ``mp3rl.envs.make(task_id, **kwargs)`` (MP type, replan_every, MP overrides)."""
    plugins = _plugins()
    if algorithm in plugins:
        return dict(plugins[algorithm].env_kwargs(config))
    return dict(_registry().env_kwargs(algorithm, config))


def make_algorithm(algorithm: str, obs_space: Any, action_space: Any, config: Any, seed: int) -> Any:
    """A fresh :class:`mp3rl.algorithms.base.Algorithm` for the given spaces."""
    plugins = _plugins()
    if algorithm in plugins:
        return plugins[algorithm].make_algorithm(obs_space, action_space, config, seed)
    return _registry().make_algorithm(algorithm, obs_space, action_space, config, seed)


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
