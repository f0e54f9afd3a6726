"""The sweep file: typed schema, validation and expansion into trials.

A sweep file is YAML (``yaml.safe_load``; duplicate keys are rejected). Everything is checked before anything
starts: pydantic checks keys and types (unknown keys and wrong types are errors), then :func:`validate_sweep`
checks what needs the registries: task ids and groups, algorithm names, every preset with its overrides and grid
values (through ``resolve_config``), the planning horizon k against the episode length, and the stated totals.
Any problem raises :class:`SweepError` whose message names the field (dotted path, list indices in brackets) and
the allowed values. Validation imports the env and algorithm registries only: no Ray, no MLflow, no file written.

Example (see ``sweeps/demo.yaml``)::

    name: demo
    tasks: [mp3rl/Reacher5dSparse-v0]          # env ids or task groups (paper, metaworld = metaworld50, test)
    algorithms:
      - algorithm: mp3-bb                       # a preset name of appendix F
        overrides: {num_samples: 32}            # keys of that preset
      - {algorithm: ppo, label: PPO}
    seeds: 3                                    # a count (0..n-1) or a list
    budget: {env_steps: 40000}                  # per trial
    evaluation: {every: 1, episodes: 10, deterministic: true}
    resources: {rollout_actors: 1, envs_per_actor: 8, cpus_per_actor: 1.0, learner_cpus: 1.0}

Event-triggered replanning is an axis like ``replan_every``: the replanning methods (mp3, mp3-ppo) take the preset
keys ``replan_on_obs_change`` (an observation group the task declares, e.g. ``goal``, or a list of observation
indices), ``tracking_error_threshold`` (rad or m) and ``max_plans``, in ``overrides`` or ``grid``
(``grid: {replan_on_obs_change: [null, goal]}`` gives the labels ``mp3 replan_on_obs_change=None`` / ``=goal``);
black-box methods refuse them. Validation builds the task's MP env once per trigger setting (the group name and
the indices are the task's); each run is tagged ``mp3rl.replan_trigger`` (:func:`replan_trigger`), e.g.
``"fixed: k=10"`` or ``"event: replan_on_obs_change=goal, k=50"``. See ``sweeps/small/event_trigger_goal_switch.yaml``.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, StrictBool, StrictFloat, StrictInt, ValidationError

from mp3rl.platform import algorithm_catalog


class SweepError(ValueError):
    """A sweep file or flag is invalid. ``field`` is the dotted path of the offending entry."""

    def __init__(self, field_path: str, message: str):
        self.field = field_path
        super().__init__(f"{field_path}: {message}")


# --------------------------------------------------------------------------------------------------- the schema

Number = StrictFloat | StrictInt


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class AlgorithmEntry(_Strict):
    """One algorithm of the sweep: a preset plus overrides, optionally a grid of override values (variants).

    Attributes:
        algorithm: canonical preset name (``algorithm_catalog.algorithm_names()``).
        label: display name of the variant (MLflow tag ``mp3rl.label``); default the algorithm name.
        overrides: preset keys -> values, applied to every variant.
        grid: preset keys -> list of values; the Cartesian product makes one variant per combination (Figure 7's
            k x N ablation: ``grid: {replan_every: [1, 2, 5], num_basis: [0, 1, 2]}``).
    """

    algorithm: str
    label: str | None = Field(default=None, min_length=1)
    overrides: dict[str, Any] = Field(default_factory=dict)
    grid: dict[str, list[Any]] = Field(default_factory=dict)


class Budget(_Strict):
    """Per-trial budget. ``env_steps``: environment steps of training (evaluation steps are not counted)."""

    env_steps: StrictInt = Field(gt=0)


class Evaluation(_Strict):
    """Evaluation schedule (paper section 4: ten evaluation runs after each iteration, deterministic policy).

    Attributes:
        every: evaluate after every ``every``-th iteration (and after the last one).
        episodes: episodes per evaluation.
        deterministic: act with the mean (ES: unperturbed) policy.
        video: at the end of the trial, render evaluation episode 0 into the MLflow artifact
            ``evaluation/video.mp4`` (MP policies also ``evaluation/trajectory.png``); see ``mp3rl render``.
        overlap: evaluate iteration i's policy on the rollout actors while the learner runs update i+1 (queued
            behind sample i+1, which uses the same weights), so an iteration costs sample + max(update, evaluation)
            instead of their sum. Iteration i's record (training and evaluation metrics, at its env step) then
            reaches MLflow one iteration later; the last iteration is always evaluated before the trial ends.
            ``false``: evaluate before the next iteration starts.
    """

    every: StrictInt = Field(default=1, ge=1)
    episodes: StrictInt = Field(default=10, ge=1)
    deterministic: StrictBool = True
    video: StrictBool = True
    overlap: StrictBool = True


class Resources(_Strict):
    """Layout of one trial (the Tune placement group: [driver], learner, rollout actors).

    Attributes:
        rollout_actors: N rollout actors per trial.
        envs_per_actor: M environments per rollout actor.
        cpus_per_actor: CPUs each rollout actor reserves (``torch.set_num_threads`` follows it).
        learner_cpus: CPUs of the learner actor.
        driver_cpus: CPUs of the trial driver (the Tune trainable); 0: it only waits on the actors.
        placement_strategy: Ray placement group strategy for the trial's bundles.
        max_concurrent_trials: at most this many trials at once; ``None``: as many as the CPUs allow.
        reuse_processes: a finished trial's processes (Tune's trainable, the learner, the rollout actors) serve
            the next trial, reset in place, instead of new processes being started (seconds each: every one
            imports torch); results are the same either way. ``false``: every trial in fresh processes.
    """

    rollout_actors: StrictInt = Field(default=1, ge=1)
    envs_per_actor: StrictInt = Field(default=8, ge=1)
    cpus_per_actor: Number = Field(default=1.0, gt=0)
    learner_cpus: Number = Field(default=1.0, gt=0)
    driver_cpus: Number = Field(default=0.0, ge=0)
    placement_strategy: Literal["PACK", "SPREAD", "STRICT_PACK", "STRICT_SPREAD"] = "PACK"
    max_concurrent_trials: StrictInt | None = Field(default=None, ge=1)
    reuse_processes: StrictBool = True

    @property
    def cpus_per_trial(self) -> float:
        return float(self.driver_cpus + self.learner_cpus + self.rollout_actors * self.cpus_per_actor)


class Checkpointing(_Strict):
    """``every``: checkpoint after every ``every``-th iteration (and at the end); ``keep``: newest kept."""

    every: StrictInt = Field(default=5, ge=1)
    keep: StrictInt = Field(default=2, ge=1)


class Failure(_Strict):
    """``max_failures``: retries of a failing trial from its last checkpoint (Tune ``FailureConfig``);
    ``max_actor_restarts``: restarts of a dead rollout actor per trial before the trial fails."""

    max_failures: StrictInt = Field(default=2, ge=0)
    max_actor_restarts: StrictInt = Field(default=3, ge=0)


class Estimate(_Strict):
    """Stated cost of the sweep (checked: ``total_env_steps`` must equal trials x budget)."""

    total_env_steps: StrictInt | None = Field(default=None, ge=0)
    cpu_hours: Number | None = Field(default=None, ge=0)


class SweepSpec(_Strict):
    """A whole sweep file. ``name`` names the MLflow experiment and the Tune run folder."""

    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=100)
    description: str = ""
    tasks: list[str] = Field(min_length=1)
    algorithms: list[AlgorithmEntry] = Field(min_length=1)
    seeds: StrictInt | list[StrictInt] = 20
    budget: Budget
    evaluation: Evaluation = Field(default_factory=Evaluation)
    resources: Resources = Field(default_factory=Resources)
    checkpoint: Checkpointing = Field(default_factory=Checkpointing)
    failure: Failure = Field(default_factory=Failure)
    tracking_uri: str | None = None
    storage_path: str = "runs"
    estimate: Estimate = Field(default_factory=Estimate)


# ------------------------------------------------------------------------------------------------ task groups


def _metaworld() -> list[str]:
    from mp3rl.envs.metaworld_tasks import METAWORLD_50

    return list(METAWORLD_50)  # Meta-World's own task order (list_tasks sorts)


def _registry_group(group: str):
    def ids() -> list[str]:
        from mp3rl.envs import list_tasks

        return list_tasks(group)

    return ids


#: What a sweep's ``tasks:`` may name besides env ids: the task groups of the env registry (``TaskSpec.group``, the
#: task family) and ``metaworld50``, the older name of ``metaworld``.
TASK_GROUPS = {
    "metaworld50": _metaworld,
    "metaworld": _metaworld,
    "paper": _registry_group("paper"),
    "test": _registry_group("test"),
}


# ----------------------------------------------------------------------------------------------------- trials


@dataclass(frozen=True)
class TrialSpec:
    """One trial of a sweep (one MLflow run).

    Attributes:
        trial_id: stable id inside the sweep (``t0000`` ...), MLflow tag ``mp3rl.trial_id``.
        label: variant display name; algorithm: canonical preset name; task: env id; seed: trial seed.
        overrides: preset overrides incl. this variant's grid values.
        grid: the grid values of this variant (tags ``mp3rl.grid.<key>``).
        budget_env_steps: training env steps of the trial.
    """

    trial_id: str
    label: str
    algorithm: str
    task: str
    seed: int
    overrides: dict[str, Any]
    grid: dict[str, Any]
    budget_env_steps: int

    @property
    def run_name(self) -> str:
        return f"{self.label}/{self.task}/seed{self.seed}"


@dataclass(frozen=True)
class ValidatedSweep:
    """A sweep file that passed every check, with its trials expanded (tasks x variants x seeds)."""

    spec: SweepSpec
    trials: tuple[TrialSpec, ...]
    episode_lengths: dict[str, int] = field(default_factory=dict)
    #: the sweep file's text as read (every run keeps it as provenance); ``None`` for a document built in code
    source_text: str | None = None

    @property
    def total_env_steps(self) -> int:
        return sum(t.budget_env_steps for t in self.trials)


def _allowed_keys(loc: tuple) -> list[str] | None:
    """Field names of the model at ``loc`` (for 'unknown key' messages)."""
    model: Any = SweepSpec
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        if not (isinstance(model, type) and issubclass(model, BaseModel)) or part not in model.model_fields:
            return None
        annotation = model.model_fields[part].annotation
        args = getattr(annotation, "__args__", ())
        model = next((a for a in (annotation, *args) if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if model is None:
            return None
    if isinstance(model, type) and issubclass(model, BaseModel):
        return list(model.model_fields)
    return None


def _path(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif "[" in str(part):
            continue  # pydantic's union-branch tags such as 'list[int]' are not part of the user's path
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


def _first_error(err: ValidationError) -> SweepError:
    """The first pydantic error as a :class:`SweepError` with the allowed keys/values spelled out."""
    errors = err.errors()
    # a misspelt key also shows up as a missing required one: name the misspelling first
    e = next((x for x in errors if x["type"] == "extra_forbidden"), errors[0])
    loc = tuple(p for p in e["loc"] if not (isinstance(p, str) and ("[" in p or p in ("int", "str", "float", "bool"))))
    where = _path(loc)
    if e["type"] == "extra_forbidden":
        allowed = _allowed_keys(loc)
        return SweepError(where, f"unknown key; allowed keys here: {', '.join(allowed or [])}")
    if e["type"] == "missing":
        return SweepError(where, "required field is missing")
    return SweepError(where, f"{e['msg']} (got {e.get('input')!r})")


class _NoDuplicatesLoader(yaml.SafeLoader):
    """``SafeLoader`` that rejects a mapping key given twice (safe_load keeps the last one silently)."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen: set = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise SweepError(str(key), f"key given twice (line {key_node.start_mark.line + 1})")
        seen.add(key)
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_NoDuplicatesLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def load_sweep_file(path: str | Path) -> ValidatedSweep:
    """Read, parse and validate a sweep file (:class:`SweepError` on any problem)."""
    path = Path(path)
    if not path.is_file():
        raise SweepError("(file)", f"{path} does not exist or is not a file")
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise SweepError("(file)", f"cannot read {path}: {err.strerror or err}") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise SweepError(
            "(file)", f"not UTF-8 text (byte 0x{raw[err.start]:02x} at offset {err.start}): a sweep file is YAML text"
        ) from None
    return replace(validate_sweep(parse_sweep_text(text)), source_text=text)


def parse_sweep_text(text: str) -> Any:
    """YAML text -> document (duplicate keys rejected); a syntax error is one :class:`SweepError` line naming the
    line and column (1-based) where the parser stopped."""
    try:
        return yaml.load(text, Loader=_NoDuplicatesLoader)
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        what = " ".join(str(err.problem or err.context or "syntax error").split())
        if err.context and err.problem and err.context_mark is not None and err.context_mark is not mark:
            what += (
                f" ({' '.join(err.context.split())} at line {err.context_mark.line + 1}, column "
                f"{err.context_mark.column + 1})"
            )
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        raise SweepError("(file)", f"not valid YAML{where}: {what}") from None
    except yaml.reader.ReaderError as err:  # a control character: a character position, no mark
        line = text.count("\n", 0, err.position) + 1
        column = err.position - (text.rfind("\n", 0, err.position) + 1) + 1
        char = err.character if isinstance(err.character, int) else ord(err.character[:1] or "\0")
        raise SweepError(
            "(file)",
            f"not valid YAML at line {line}, column {column}: character #x{char:04x} is not allowed in YAML text",
        ) from None
    except yaml.YAMLError as err:
        raise SweepError("(file)", f"not valid YAML: {' '.join(str(err).split())}") from None


def validate_sweep(data: Any) -> ValidatedSweep:
    """Check a parsed sweep document completely and expand it into trials."""
    if not isinstance(data, dict):
        raise SweepError("(top level)", f"a sweep file is a mapping with keys {', '.join(SweepSpec.model_fields)}")
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as err:
        raise _first_error(err) from None
    from mp3rl.envs import task_spec

    algorithm_catalog.load_plugins()  # first: plugin modules may register tasks
    tasks = _resolve_tasks(spec.tasks)
    lengths = {t: task_spec(t).max_episode_steps for t in tasks}
    seeds = _resolve_seeds(spec.seeds)
    variants = _resolve_variants(spec, tasks, lengths)

    trials: list[TrialSpec] = []
    for task in tasks:
        for label, algorithm, overrides, grid in variants:
            for seed in seeds:
                trials.append(
                    TrialSpec(
                        f"t{len(trials):04d}", label, algorithm, task, seed, overrides, grid, spec.budget.env_steps
                    )
                )
    sweep = ValidatedSweep(spec, tuple(trials), lengths)
    stated = spec.estimate.total_env_steps
    if stated is not None and stated != sweep.total_env_steps:
        raise SweepError(
            "estimate.total_env_steps",
            f"states {stated} but the sweep has {len(trials)} trials x "
            f"{spec.budget.env_steps} env steps = {sweep.total_env_steps}",
        )
    return sweep


def _resolve_tasks(entries: list[str]) -> list[str]:
    from mp3rl.envs import list_tasks

    known = list_tasks()
    tasks: list[str] = []
    for i, entry in enumerate(entries):
        if entry in TASK_GROUPS:
            ids = TASK_GROUPS[entry]()
        elif entry in known:
            ids = [entry]
        else:
            metaworld = [t for t in known if t.startswith("mp3rl/MetaWorld-")]
            others = [t for t in known if t not in metaworld]
            mw = f"; and {len(metaworld)} Meta-World ids such as {metaworld[0]} (see `mp3rl envs`)" if metaworld else ""
            raise SweepError(
                f"tasks[{i}]",
                f"unknown env id or group {entry!r}; groups: {', '.join(TASK_GROUPS)}; "
                f"env ids: {', '.join(others)}{mw}",
            )
        tasks.extend(t for t in ids if t not in tasks)
    return tasks


def _resolve_seeds(seeds: int | list[int]) -> list[int]:
    if isinstance(seeds, int):
        if seeds < 1:
            raise SweepError("seeds", f"a seed count must be >= 1 (got {seeds}); or give a list of seeds")
        return list(range(seeds))
    if not seeds:
        raise SweepError("seeds", "the seed list is empty")
    for i, s in enumerate(seeds):
        if s < 0:
            raise SweepError(f"seeds[{i}]", f"seeds are integers >= 0 (got {s})")
    if len(set(seeds)) != len(seeds):
        raise SweepError("seeds", f"seeds repeat: {seeds}")
    return list(seeds)


def _resolve_variants(spec: SweepSpec, tasks: list[str], lengths: dict[str, int]):
    names = algorithm_catalog.algorithm_names()
    variants = []
    for i, entry in enumerate(spec.algorithms):
        where = f"algorithms[{i}]"
        if entry.algorithm not in names:
            raise SweepError(
                f"{where}.algorithm",
                f"unknown algorithm {entry.algorithm!r}; allowed: {', '.join(names) or '(no algorithm registered)'}",
            )
        for key, values in entry.grid.items():
            if not values:
                raise SweepError(f"{where}.grid.{key}", "a grid axis needs at least one value")
            if key in entry.overrides:
                raise SweepError(f"{where}.grid.{key}", "is also in overrides; give it in one place")
        base = entry.label or entry.algorithm
        keys = list(entry.grid)
        for combo in itertools.product(*(entry.grid[k] for k in keys)):
            grid = dict(zip(keys, combo))
            overrides = {**entry.overrides, **grid}
            label = base if not grid else base + " " + ",".join(f"{k}={v}" for k, v in grid.items())
            for task in tasks:
                _check_preset(where, entry.algorithm, task, overrides, grid, lengths[task])
            variants.append((label, entry.algorithm, overrides, grid))
    labels = [v[0] for v in variants]
    for label in labels:
        if labels.count(label) > 1:
            raise SweepError("algorithms", f"two entries have the label {label!r}; give each a distinct label")
    return variants


def _check_preset(where: str, algorithm: str, task: str, overrides: dict, grid: dict, episode_length: int) -> None:
    try:
        config = algorithm_catalog.resolve_config(algorithm, task, overrides)
        kwargs = algorithm_catalog.env_kwargs(algorithm, config)
    except (ValueError, TypeError, KeyError) as err:
        raise SweepError(_override_path(where, _error_loc(err), overrides, grid), f"for task {task}: {err}") from None
    k = kwargs.get("replan_every")
    if k is not None and not (isinstance(k, int) and 1 <= k <= episode_length):
        key = next((name for name in ("replan_every", "k") if name in overrides), "replan_every")
        part = "grid" if key in grid else "overrides"
        raise SweepError(
            f"{where}.{part}.{key}",
            f"planning horizon k={k!r} is impossible for task {task}: allowed 1..{episode_length} (its episode length)",
        )
    if any(key in (kwargs.get("segment") or {}) for key in TRIGGER_KEYS):
        # what only the task knows (its observation groups and size): build its MP env once and drop it
        message = _mp_env_error(task, yaml.safe_dump(kwargs, sort_keys=True))
        if message is not None:
            loc = _failing_segment_key(task, kwargs, overrides)
            raise SweepError(_override_path(where, loc, overrides, grid), f"for task {task}: {message}")


# Segment settings that are event triggers: an MP env with one of them set is built once during validation.
TRIGGER_KEYS = ("tracking_error_threshold", "replan_on_obs_change")


@functools.lru_cache(maxsize=256)
def _mp_env_error(task: str, kwargs_yaml: str) -> str | None:
    """``None`` if ``mp3rl.envs.make(task, **kwargs)`` builds, else its error message (kwargs as YAML: hashable)."""
    from mp3rl.envs import make

    try:
        make(task, **yaml.safe_load(kwargs_yaml)).close()
    except (ValueError, TypeError, KeyError) as err:
        return str(err)
    return None


def replan_trigger(task: str, env_kwargs: dict[str, Any]) -> str | None:
    """When an MP trial replans, for the MLflow tag ``mp3rl.replan_trigger``; ``None`` for a step-based trial.

    ``"black-box"`` (one plan per episode), ``"fixed: k=10"`` (every k env steps), or ``"event: <trigger>=<value>,
    ..., k=50"`` (also when a trigger fires, else every k), each with ``max_plans=n`` when plans are limited. The
    task's own segment defaults count (e.g. a task that limits its plans), overridden by ``env_kwargs["segment"]``.
    """
    if "mp" not in env_kwargs:
        return None
    from mp3rl.envs import task_spec

    k = env_kwargs.get("replan_every")
    defaults = task_spec(task).mp_defaults or {}
    segment = dict(defaults.get("black_box", {}).get("segment", {}))
    if k is not None:
        segment.update(defaults.get("replan", {}).get("segment", {}))
    segment.update(env_kwargs.get("segment") or {})
    triggers = [f"{key}={segment[key]}" for key in TRIGGER_KEYS if segment.get(key) is not None]
    details = triggers + ([f"k={k}"] if k is not None else [])
    if k is not None and segment.get("max_plans") is not None:
        details.append(f"max_plans={segment['max_plans']}")
    kind = "event" if triggers else "fixed" if k is not None else "black-box"
    return f"{kind}: {', '.join(details)}" if details else kind


def _error_loc(err: Exception) -> tuple[str | int, ...]:
    """The config field path a ``resolve_config`` / ``env_kwargs`` error is about, ``()`` if none.

    The algorithms' contract: a bad config key or value is a ``ValueError`` with ``loc``, the field's path
    (``mp3rl.algorithms.config.ConfigError``, e.g. ``("lr",)`` or ``("hidden_layers", 1)``); a plugin may raise
    that, any ``ValueError`` with a ``loc``, or pydantic's ``ValidationError`` (its first error's ``loc``).
    """
    if isinstance(err, ValidationError):
        errors = err.errors()
        return tuple(errors[0]["loc"]) if errors else ()
    return tuple(getattr(err, "loc", None) or ())


def _override_path(where: str, loc: tuple[str | int, ...], overrides: dict, grid: dict) -> str:
    """The sweep path of config field ``loc`` of algorithm entry ``where``: ``algorithms[0].overrides.lr``,
    ``algorithms[0].grid.hidden_layers[1]``; the entry's ``overrides`` when ``loc`` names no key given there."""
    if not loc or loc[0] not in overrides:
        return f"{where}.overrides"
    part = "grid" if loc[0] in grid else "overrides"
    return f"{where}.{part}.{loc[0]}" + "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc[1:])


def _failing_segment_key(task: str, kwargs: dict[str, Any], overrides: dict) -> tuple[str, ...]:
    """Which overridden segment setting makes ``mp3rl.envs.make(task, **kwargs)`` fail: each one alone (the others
    taken out) is built once (only after the full setting failed); ``()`` if none fails alone."""
    segment = kwargs.get("segment") or {}
    given = [key for key in segment if key in overrides and key != "gamma"]
    for key in given:
        alone = {k: v for k, v in segment.items() if k == key or k not in given}
        if _mp_env_error(task, yaml.safe_dump({**kwargs, "segment": alone}, sort_keys=True)) is not None:
            return (key,)
    return ()
