"""Every (algorithm, registered id) resolves to the recorded config: the presets may be rewritten, never changed.

``resolved_configs.json`` holds, for each of the ten algorithms on every id of the task registry (step-based and
MP variants), the resolved config with its env kwargs, or the error ``resolve_config`` raises. A change that
means to alter a resolved config (a paper value, a config default) rewrites the record on purpose::

    .venv/bin/python tests/algorithms/test_resolved_configs.py --write

and says so in its commit message (the numbers of new runs change with it).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import pytest

from mp3rl.algorithms import presets, registry

RECORD = Path(__file__).with_name("resolved_configs.json")


def _defined_by_mp3rl(env_id: str) -> bool:
    """Whether gymnasium's entry point of ``env_id`` is in the mp3rl package."""
    import gymnasium as gym

    entry = gym.spec(env_id).entry_point
    module = entry.split(":")[0] if isinstance(entry, str) else getattr(entry, "__module__", "")
    return module.startswith("mp3rl.")


def resolve_everything() -> dict[str, dict[str, Any]]:
    """``{"<algorithm>|<id>": {"config": ..., "env_kwargs": ...} or {"error": "<Type>: <message>"}}``."""
    from mp3rl.envs import registry as tasks

    tasks.list_tasks()  # every task module, so that every id of the catalog is registered
    out: dict[str, dict[str, Any]] = {}
    for task in tasks.env_ids():
        if not _defined_by_mp3rl(task):
            continue  # an id a plugin registered (the platform tests' env, when they ran first in this process)
        for algorithm in registry.ALGORITHM_NAMES:
            try:
                config = registry.resolve_config(algorithm, task, {})
                out[f"{algorithm}|{task}"] = {
                    "config": config.model_dump(mode="json"),
                    "env_kwargs": json.loads(json.dumps(registry.env_kwargs(algorithm, config))),
                }
            except ValueError as err:
                out[f"{algorithm}|{task}"] = {"error": f"{type(err).__name__}: {err}"}
    return out


def _digest(outcome: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(outcome, sort_keys=True).encode()).hexdigest()[:16]


def to_record(resolved: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The record's form: each distinct outcome once (by digest), and per algorithm the ids of each outcome."""
    outcomes = {_digest(v): v for v in resolved.values()}
    pairs: dict[str, dict[str, list[str]]] = {}
    for key, value in resolved.items():
        algorithm, task = key.split("|", 1)
        pairs.setdefault(algorithm, {}).setdefault(_digest(value), []).append(task)
    return {"outcomes": outcomes, "pairs": pairs}


def from_record(record: dict[str, Any]) -> dict[str, dict[str, Any]]:
    return {
        f"{algorithm}|{task}": record["outcomes"][digest]
        for algorithm, by_digest in record["pairs"].items()
        for digest, ids in by_digest.items()
        for task in ids
    }


def _differences(a: dict[str, Any], b: dict[str, Any]) -> str:
    if "config" in a and "config" in b:
        keys = sorted(set(a["config"]) | set(b["config"]))
        fields = [f"{k}: {a['config'].get(k, '-')!r} -> {b['config'].get(k, '-')!r}" for k in keys]
        fields = [f for k, f in zip(keys, fields) if a["config"].get(k, "-") != b["config"].get(k, "-")]
        if a["env_kwargs"] != b["env_kwargs"]:
            fields.append(f"env_kwargs: {a['env_kwargs']} -> {b['env_kwargs']}")
        return "; ".join(fields)
    return f"{a} -> {b}"


def test_every_algorithm_on_every_registered_id_resolves_as_recorded():
    recorded = from_record(json.loads(RECORD.read_text()))
    now = resolve_everything()
    assert sorted(now) == sorted(recorded), "the (algorithm, id) pairs changed: a task or an algorithm was added"
    changed = [f"{k}: {_differences(recorded[k], now[k])}" for k in sorted(now) if now[k] != recorded[k]]
    assert not changed, f"{len(changed)} resolved configs changed, e.g.\n" + "\n".join(changed[:10])


@pytest.mark.parametrize("experiment", presets.EXPERIMENTS)
def test_presets_hold_only_what_differs_from_the_config_defaults(experiment):
    """A preset value equal to its config class's default is a second home of that default."""
    for algorithm, values in presets.PRESETS[experiment].items():
        fields = registry.CONFIG_CLASSES[algorithm].model_fields
        unknown = sorted(set(values) - set(fields))
        assert not unknown, f"{experiment}/{algorithm}: keys its config lacks: {unknown}"
        same = sorted(k for k, v in values.items() if fields[k].default == v)
        assert not same, f"{experiment}/{algorithm}: values equal to {registry.CONFIG_CLASSES[algorithm].__name__}'s"


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    RECORD.write_text(json.dumps(to_record(resolve_everything()), sort_keys=True, indent=1) + "\n")
    print(f"wrote {RECORD}")
