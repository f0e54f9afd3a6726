"""Peer validation: mp3rl's PPO / SAC against Stable-Baselines3's, same hyperparameters, budget, seeds, evaluation.

Run::

    mp3rl bench peer --algorithm ppo --task mp3rl/Reacher5d-v0 --env-steps 160000 --seeds 0 1 2 \
        --out peer_ppo_reacher5d.json

Both sides get the config that :func:`mp3rl.algorithms.registry.resolve_config` gives the task (its appendix-F
column); a task outside the paper's experiments (gymnasium's ``Pendulum-v1``) gets table 1's column (the 5D
Reacher's), see :func:`peer_config`. The config is translated to SB3's constructor arguments by the tables
:data:`PPO_MAPPING` / :data:`SAC_MAPPING` (one row per SB3 argument, with the config field it comes from and how);
:data:`PPO_REQUIRED` / :data:`SAC_REQUIRED` list what SB3 cannot express, and :func:`sb3_arguments` refuses a config
that needs it (``ValueError`` naming the field). Where SB3 hard-codes a choice that mp3rl offers as a config field
(PPO's value-clipping form, advantage-standardisation scope, Adam eps, joint or separate update:
:data:`SB3_PPO_FORMS`), both sides run with
SB3's choice by default (``--forms sb3``: the same algorithm on both sides, so a gap is an implementation defect);
``--forms mp3rl`` keeps mp3rl's defaults (the authors' forms) instead. :func:`run_differences` lists what then
still differs: :data:`KNOWN_DIFFERENCES` (no argument controls them) and the forms SB3 cannot express.

Same budget: ``--env-steps`` env steps on both sides (both run whole iterations of ``num_samples`` env steps, so a
budget that is a multiple of ``num_samples`` is met exactly). Same seeds: seed s is mp3rl's trial seed and SB3's
``seed``. Same evaluation: both sides are evaluated by the production rollout worker
(:meth:`mp3rl.algorithms.sampling.RolloutWorker.evaluate`, trial seed s, episodes 0..9, deterministic, actions
clipped to the Box), before training, every ``--eval-every`` iterations and after the last; SB3's model is wrapped
as an mp3rl policy (:class:`SB3Actor`) with a frozen copy of its ``VecNormalize`` observation statistics, so both
sides see the same 10 evaluation contexts.

Wall time is the whole training call of each side, evaluations included (the same schedule and the same evaluation
code on both sides); env steps/s is the budget over that time. Both sides run in this process with one torch thread.

The criterion (:func:`criterion`): mp3rl's mean final return >= SB3's mean - 1 pooled std of the final
returns, and mp3rl's mean learning curve does not degrade where SB3's does not (a curve degrades when its final
value is more than one pooled std below its best value).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from mp3rl.algorithms.config import PPOConfig, SACConfig

PEER_ALGORITHMS = ("ppo", "sac")
SB3_VERSION = "2.9.2"
# The task whose appendix-F column is used for tasks outside the paper's experiments (Pendulum-v1): table 1.
FALLBACK_TABLE_TASK = "mp3rl/Reacher5d-v0"


# ------------------------------------------------------------------------------------------------------ mapping


@dataclass(frozen=True)
class MappingRow:
    """One SB3 argument and where its value comes from.

    Attributes:
        sb3: the argument, dotted by where it goes: ``PPO.n_steps`` (the algorithm's constructor),
            ``policy_kwargs.net_arch.pi``, ``VecNormalize.clip_obs`` (the training env's normaliser).
        field: the mp3rl config field(s) it is computed from.
        rule: how, in words.
        value: ``(config, num_envs) -> value``.
    """

    sb3: str
    field: str
    rule: str
    value: Callable[[Any, int], Any]


def _per_env(config: Any, num_envs: int) -> int:
    if config.num_samples % num_envs:
        raise ValueError(
            f"num_samples ({config.num_samples}) must be a multiple of num_envs ({num_envs}): SB3 "
            f"collects the same number of steps in every env"
        )
    return config.num_samples // num_envs


def _minibatch(config: PPOConfig, num_envs: int) -> int:
    if config.num_samples % config.num_minibatches:
        raise ValueError(
            f"num_samples ({config.num_samples}) must be a multiple of num_minibatches "
            f"({config.num_minibatches}): SB3 takes a minibatch size"
        )
    return config.num_samples // config.num_minibatches


def _activation(config: Any, num_envs: int):
    from torch import nn

    return {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}[config.activation]


def _same(sb3: str, field: str, rule: str = "same") -> MappingRow:
    """A row whose SB3 value is the config field's own value."""
    return MappingRow(sb3, field, rule, lambda c, n: getattr(c, field))


def _none_as_inf(sb3: str, field: str) -> MappingRow:
    """A row whose SB3 value is the field's, with ``None`` (off) as SB3's ``inf``."""
    return MappingRow(
        sb3, field, "same (None: inf)", lambda c, n: math.inf if getattr(c, field) is None else getattr(c, field)
    )


def _widths(sb3: str, field: str) -> MappingRow:
    return MappingRow(sb3, field, "same widths", lambda c, n: list(getattr(c, field)))


PPO_MAPPING: tuple[MappingRow, ...] = (
    MappingRow("PPO.n_steps", "num_samples", "num_samples / num_envs (SB3 counts steps per env)", _per_env),
    MappingRow(
        "PPO.batch_size", "num_samples, num_minibatches", "num_samples / num_minibatches (minibatch size)", _minibatch
    ),
    _same("PPO.n_epochs", "epochs", "same (epochs_critic must equal it)"),
    _same("PPO.learning_rate", "lr", "same (lr_critic must equal it)"),
    _same("PPO.gamma", "gamma"),
    _same("PPO.gae_lambda", "gae_lambda"),
    _same("PPO.clip_range", "ratio_clip"),
    _same("PPO.clip_range_vf", "critic_clip", "same (None: no value clipping)"),
    _same("PPO.ent_coef", "entropy_coef"),
    _same("PPO.vf_coef", "value_coef", "same (weight of the value loss in the joint loss)"),
    MappingRow(
        "PPO.max_grad_norm",
        "max_grad_norm",
        "same (None: SB3's 'no clipping' = inf)",
        lambda c, n: math.inf if c.max_grad_norm is None else c.max_grad_norm,
    ),
    _same("PPO.normalize_advantage", "normalize_advantages"),
    _same("policy_kwargs.optimizer_kwargs.eps", "adam_eps", "same (Adam eps; SB3's PPO default 1e-5)"),
    _widths("policy_kwargs.net_arch.pi", "hidden_layers"),
    _widths("policy_kwargs.net_arch.vf", "hidden_layers_critic"),
    MappingRow(
        "policy_kwargs.activation_fn", "activation", "tanh -> nn.Tanh, relu -> nn.ReLU, elu -> nn.ELU", _activation
    ),
    MappingRow(
        "policy_kwargs.log_std_init",
        "init_std",
        "log(init_std) (SB3: std = exp(log_std))",
        lambda c, n: math.log(c.init_std),
    ),
    MappingRow(
        "policy_kwargs.ortho_init",
        "-",
        "True: orthogonal init, gains sqrt(2) / 0.01 / 1 as mp3rl's mlp",
        lambda c, n: True,
    ),
    _same("VecNormalize.norm_obs", "normalize_obs"),
    _none_as_inf("VecNormalize.clip_obs", "obs_clip"),
    _same("VecNormalize.norm_reward", "normalize_rewards"),
    _none_as_inf("VecNormalize.clip_reward", "reward_clip"),
    _same("VecNormalize.gamma", "gamma", "same (discount of the running return)"),
)

SAC_MAPPING: tuple[MappingRow, ...] = (
    MappingRow(
        "SAC.train_freq",
        "num_samples",
        "(num_samples / num_envs, 'step'): one update phase per iteration",
        lambda c, n: (_per_env(c, n), "step"),
    ),
    _same("SAC.gradient_steps", "updates_per_iteration"),
    _same("SAC.learning_rate", "lr", "same (lr_critic, SB3's critic and temperature rate, must equal it)"),
    _same("SAC.batch_size", "batch_size"),
    _same("SAC.buffer_size", "buffer_size"),
    _same("SAC.learning_starts", "learning_starts", "same (uniform random actions before it)"),
    _same("SAC.tau", "polyak", "same (target averaging weight per gradient step)"),
    _same("SAC.gamma", "gamma"),
    MappingRow(
        "SAC.ent_coef",
        "init_alpha",
        "'auto_<init_alpha>': learned temperature from init_alpha",
        lambda c, n: f"auto_{c.init_alpha}",
    ),
    MappingRow(
        "SAC.target_entropy",
        "target_entropy",
        "None -> 'auto' (= -act_dim, as mp3rl's None)",
        lambda c, n: "auto" if c.target_entropy is None else c.target_entropy,
    ),
    _widths("policy_kwargs.net_arch.pi", "hidden_layers"),
    _widths("policy_kwargs.net_arch.qf", "hidden_layers_critic"),
    MappingRow(
        "policy_kwargs.activation_fn", "activation", "relu -> nn.ReLU, tanh -> nn.Tanh, elu -> nn.ELU", _activation
    ),
    MappingRow("policy_kwargs.n_critics", "-", "2 (mp3rl's twin Q)", lambda c, n: 2),
)

# (field, condition, why): configs SB3 cannot express; sb3_arguments refuses them.
PPO_REQUIRED: tuple[tuple[str, Callable[[Any], bool], str], ...] = (
    ("lr_critic", lambda c: c.lr_critic == c.lr, "SB3's PPO trains actor and critic with one Adam: lr_critic == lr"),
    (
        "epochs_critic",
        lambda c: c.epochs_critic == c.epochs,
        "SB3's PPO trains actor and critic in the same epochs: epochs_critic == epochs",
    ),
    ("use_critic", lambda c: c.use_critic, "SB3's PPO always has a critic"),
    ("covariance", lambda c: c.covariance == "diag", "SB3's PPO has a diagonal Gaussian"),
    ("contextual_std", lambda c: not c.contextual_std, "SB3's PPO has a state-independent std"),
    ("bootstrap_truncated", lambda c: c.bootstrap_truncated, "SB3 bootstraps time-limit truncations"),
)
SAC_REQUIRED: tuple[tuple[str, Callable[[Any], bool], str], ...] = (
    ("lr_critic", lambda c: c.lr_critic == c.lr, "SB3's SAC has one learning rate for actor, critic and alpha"),
    (
        "init_std",
        lambda c: c.init_std == 1.0,
        "SB3's SAC has no initial-std setting; its log-std head starts near 0 (std ~ 1)",
    ),
)

# SB3's fixed implementation choices that mp3rl offers as config fields (field, SB3's value, what differs). The
# peer command applies them to the shared config by default (``--forms sb3``), so both sides run the same
# algorithm; ``--forms mp3rl`` keeps mp3rl's defaults (the authors' forms), and every field then unlike SB3's choice
# that no SB3 argument can express is listed with the run's differences (:func:`run_differences`). ``adam_eps`` is
# expressible (``policy_kwargs.optimizer_kwargs.eps``); it is here so that ``--forms sb3`` gives SB3 its stock 1e-5.
SB3_PPO_FORMS: tuple[tuple[str, Any, str], ...] = (
    (
        "critic_clip_form",
        "clipped",
        "PPO value clipping: SB3's loss is (V_clipped - R)^2; mp3rl's is max((V - R)^2, (V_clipped - R)^2) "
        "(critic_clip_form 'max', OpenAI baselines' and trust-region-layers' form).",
    ),
    (
        "advantage_scope",
        "minibatch",
        "PPO advantages: SB3 standardises them per minibatch, mp3rl over the whole batch (advantage_scope 'batch').",
    ),
    ("adam_eps", 1e-5, "PPO Adam eps: SB3's policy default 1e-5, mp3rl's default torch's 1e-8 (mapped, same here)."),
    (
        "update_form",
        "joint",
        "PPO update: SB3 minimises policy + vf_coef x value loss in one backward pass and clips the gradient norm of "
        "both networks together; mp3rl's update_form 'separate' steps each network on its own loss and clips each "
        "gradient norm separately (the authors' form).",
    ),
)
FORMS = ("sb3", "mp3rl")
_MAPPED_FORMS = {"adam_eps"}

# Differences no argument controls (reported with the results; none is a hyperparameter of the tables).
KNOWN_DIFFERENCES: tuple[str, ...] = (
    "PPO std parametrisation: SB3 std = exp(log_std); mp3rl std = min_std + softplus(raw), min_std = 1e-4.",
    "PPO observation statistics: SB3's VecNormalize updates them at every env step; mp3rl after each update.",
    "SAC networks: SB3 uses PyTorch's default init and log-std clamped to [-20, 2]; mp3rl orthogonal init "
    "(output gain 0.01), std = 1e-3 + softplus(raw) with softplus(raw) = 1 at init.",
    "SAC learning start: SB3 first trains when more than learning_starts steps were collected (one iteration "
    "after mp3rl, which trains once learning_starts are in the buffer).",
    "Training env seeds: SB3 seeds env i with seed + i; mp3rl with SeedSequence([seed, 0, i, 0]). Evaluation "
    "contexts are identical.",
)


@dataclass
class SB3Setup:
    """SB3's constructor arguments for one config.

    Attributes:
        algorithm: ``"ppo"`` or ``"sac"``.
        kwargs: keyword arguments of ``stable_baselines3.PPO`` / ``SAC`` (``policy_kwargs`` included).
        vec_normalize: keyword arguments of ``VecNormalize`` (PPO), ``None`` for SAC (the tables normalise nothing).
        num_envs: training envs (``make_vec_env(..., n_envs=num_envs)``).
    """

    algorithm: str
    kwargs: dict[str, Any]
    vec_normalize: dict[str, Any] | None
    num_envs: int


def sb3_arguments(algorithm: str, config: Any, num_envs: int) -> SB3Setup:
    """SB3's arguments from mp3rl's ``config`` by :data:`PPO_MAPPING` / :data:`SAC_MAPPING`.

    Raises:
        ValueError: an unknown algorithm, a config of the wrong class, or a config SB3 cannot express (names the
            field, see :data:`PPO_REQUIRED` / :data:`SAC_REQUIRED`).
    """
    if algorithm not in PEER_ALGORITHMS:
        raise ValueError(f"algorithm {algorithm!r}: peer validation covers {', '.join(PEER_ALGORITHMS)}")
    cls = PPOConfig if algorithm == "ppo" else SACConfig
    if not isinstance(config, cls):
        raise ValueError(f"{algorithm} needs a {cls.__name__}, got {type(config).__name__}")
    if int(num_envs) < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    required, mapping = (PPO_REQUIRED, PPO_MAPPING) if algorithm == "ppo" else (SAC_REQUIRED, SAC_MAPPING)
    for name, ok, why in required:
        if not ok(config):
            raise ValueError(f"{algorithm}: config field {name} cannot be expressed in SB3 ({why})")
    kwargs: dict[str, Any] = {"policy_kwargs": {}}
    vec_normalize: dict[str, Any] | None = {} if algorithm == "ppo" else None
    for row in mapping:
        value = row.value(config, int(num_envs))
        head, _, rest = row.sb3.partition(".")
        if head == "VecNormalize":
            vec_normalize[rest] = value
        elif head == "policy_kwargs":
            if rest.startswith(("net_arch.", "optimizer_kwargs.")):
                group, key = rest.split(".", 1)
                kwargs["policy_kwargs"].setdefault(group, {})[key] = value
            else:
                kwargs["policy_kwargs"][rest] = value
        else:
            kwargs[rest] = value
    return SB3Setup(algorithm, kwargs, vec_normalize, int(num_envs))


def mapping_table(algorithm: str) -> str:
    """The mapping as a text table (SB3 argument | mp3rl field | rule), then what SB3 cannot express."""
    mapping, required = (PPO_MAPPING, PPO_REQUIRED) if algorithm == "ppo" else (SAC_MAPPING, SAC_REQUIRED)
    lines = [f"{'SB3 argument':32s} {'mp3rl config field':30s} rule"]
    lines += [f"{r.sb3:32s} {r.field:30s} {r.rule}" for r in mapping]
    lines += ["required: " + why for _, _, why in required]
    return "\n".join(lines)


def peer_config(
    algorithm: str,
    task: str,
    overrides: dict[str, Any] | None = None,
    config_from: str | None = None,
    forms: str = "sb3",
) -> Any:
    """The config both sides use: the preset, then (PPO, ``forms="sb3"``) SB3's forms :data:`SB3_PPO_FORMS`, then
    ``overrides``.

    ``config_from`` names the task whose preset column is used (``resolve_config(algorithm, config_from)``; e.g.
    ``"mp3rl/PointReach-v0"`` for the CI-sized ``test`` column); by default the task's own appendix-F column, or
    table 1's (:data:`FALLBACK_TABLE_TASK`) for a task outside the paper's experiments (e.g. ``Pendulum-v1``).
    """
    from mp3rl.algorithms.registry import experiment_of, resolve_config

    if config_from is not None:
        table_task = config_from
    else:
        try:
            experiment_of(task)
            table_task = task
        except ValueError:
            table_task = FALLBACK_TABLE_TASK
    if forms not in FORMS:
        raise ValueError(f"forms {forms!r}: one of {', '.join(FORMS)}")
    merged = dict(overrides or {})
    if algorithm == "ppo" and forms == "sb3":
        merged = {**{name: value for name, value, _ in SB3_PPO_FORMS}, **merged}
    return resolve_config(algorithm, table_task, merged)


def run_differences(algorithm: str, config: Any) -> list[str]:
    """The implementation differences of a run of ``config``: :data:`KNOWN_DIFFERENCES` of ``algorithm``, then each
    of :data:`SB3_PPO_FORMS` that SB3 cannot express and ``config`` sets unlike SB3 (value clipping only counts when
    ``critic_clip`` is set)."""
    prefix = algorithm.upper() + " "
    found = [d for d in KNOWN_DIFFERENCES if d.startswith(prefix) or not d.startswith(("PPO ", "SAC "))]
    if algorithm == "ppo":
        for name, value, what in SB3_PPO_FORMS:
            if name in _MAPPED_FORMS or getattr(config, name) == value:
                continue
            if name == "critic_clip_form" and config.critic_clip is None:
                continue
            found.append(what)
    return found


# ------------------------------------------------------------------------------------------------------- runs


class SB3Actor:
    """An SB3 policy behind mp3rl's :class:`~mp3rl.algorithms.base.Policy` protocol, for evaluation only: the
    production rollout worker then evaluates SB3's model exactly as it evaluates mp3rl's.

    ``act`` normalises observations with the frozen ``VecNormalize`` statistics of ``load_weights`` (SB3's formula,
    ``clip((obs - mean) / sqrt(var + eps), -clip_obs, clip_obs)``) and returns ``policy.predict(obs, deterministic)``
    (the Gaussian mean, or tanh-squashed mean rescaled to the Box for SAC). Stochastic acting is refused: SB3 draws
    its noise from torch's global generator, which this class does not own.
    """

    def __init__(self, policy: Any) -> None:
        self.policy = copy.deepcopy(policy).to("cpu")
        self.policy.set_training_mode(False)
        self.obs_rms: Any = None
        self.clip_obs, self.epsilon = math.inf, 1e-8

    def seed(self, seed: int) -> None:
        """Nothing to seed: deterministic acting draws no noise."""

    def act(self, obs, *, deterministic=False, episode_start=None, sample_index=None):
        if not deterministic:
            raise ValueError("SB3Actor evaluates deterministically only (deterministic=True)")
        obs = np.asarray(obs, dtype=np.float64)
        if self.obs_rms is not None:
            obs = np.clip(
                (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon), -self.clip_obs, self.clip_obs
            )
        actions, _ = self.policy.predict(obs.astype(np.float32), deterministic=True)
        return np.asarray(actions, dtype=np.float64), {}

    def load_weights(self, weights: dict[str, Any]) -> None:
        """``weights``: ``{"policy": state_dict, "obs_rms": RunningMeanStd | None, "clip_obs", "epsilon"}``."""
        self.policy.load_state_dict(weights["policy"])
        self.obs_rms = weights["obs_rms"]
        self.clip_obs, self.epsilon = weights["clip_obs"], weights["epsilon"]


@dataclass
class SideRun:
    """One side's run of one seed.

    Attributes:
        env_steps: env steps before each evaluation (index 0: before training).
        eval_return: mean return of the 10 deterministic evaluation episodes at each of them.
        wall_s: seconds of the whole training call (evaluations included).
        total_env_steps: env steps the run consumed.
    """

    env_steps: list[int] = field(default_factory=list)
    eval_return: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    total_env_steps: int = 0

    @property
    def final_return(self) -> float:
        return self.eval_return[-1]

    @property
    def steps_per_s(self) -> float:
        return self.total_env_steps / self.wall_s if self.wall_s > 0 else float("nan")


def run_mp3rl(
    algorithm: str,
    task: str,
    config: Any,
    env_steps: int,
    seed: int,
    num_envs: int,
    eval_every: int,
    eval_episodes: int = 10,
) -> SideRun:
    """mp3rl's ``algorithm`` trained by :func:`mp3rl.algorithms.loop.train` (the production rollout worker)."""
    from mp3rl.algorithms.loop import train
    from mp3rl.algorithms.registry import env_kwargs, make_algorithm
    from mp3rl.algorithms.sampling import make_env

    probe = make_env(task, env_kwargs(algorithm, config))
    algo = make_algorithm(algorithm, probe.observation_space, probe.action_space, config, seed)
    probe.close()
    log = train(
        algo,
        task,
        env_kwargs=env_kwargs(algorithm, config),
        env_steps=env_steps,
        num_envs=num_envs,
        seed=seed,
        eval_every=eval_every,
        eval_episodes=eval_episodes,
    )
    total = int(log.metrics[-1]["env_steps"]) if log.metrics else 0
    return SideRun(list(log.env_steps), list(log.eval_return), log.wall_s, total)


def run_sb3(
    algorithm: str,
    task: str,
    config: Any,
    env_steps: int,
    seed: int,
    num_envs: int,
    eval_every: int,
    eval_episodes: int = 10,
) -> SideRun:
    """SB3's ``algorithm`` with :func:`sb3_arguments` of ``config``; evaluated by the production rollout worker
    (trial seed ``seed``, episodes ``0 .. eval_episodes-1``) before training, every ``eval_every`` iterations of
    ``num_samples`` env steps, and after the last."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from mp3rl.algorithms.loop import summarize_episodes
    from mp3rl.algorithms.sampling import RolloutWorker, make_env

    if sb3.__version__ != SB3_VERSION:
        raise RuntimeError(
            f"peer validation is pinned to stable-baselines3 {SB3_VERSION}, found {sb3.__version__} "
            f"(pip install -e '.[peer]')"
        )
    setup = sb3_arguments(algorithm, config, num_envs)
    start = time.perf_counter()
    venv = make_vec_env(lambda: make_env(task, {}), n_envs=num_envs, seed=seed)
    if setup.vec_normalize is not None:
        venv = VecNormalize(venv, **setup.vec_normalize)
    cls = sb3.PPO if algorithm == "ppo" else sb3.SAC
    model = cls("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **setup.kwargs)
    worker = RolloutWorker(task, {}, "steps", 1, 0, seed, SB3Actor(model.policy), num_threads=None)
    run = SideRun()
    iteration_steps = config.num_samples

    def evaluate(version: int, steps: int) -> None:
        if eval_episodes == 0:
            return
        norm = venv if isinstance(venv, VecNormalize) else None
        weights = {
            "policy": copy.deepcopy(model.policy.state_dict()),
            "obs_rms": copy.deepcopy(norm.obs_rms) if norm is not None and norm.norm_obs else None,
            "clip_obs": norm.clip_obs if norm is not None else math.inf,
            "epsilon": norm.epsilon if norm is not None else 1e-8,
        }
        episodes = worker.evaluate(weights, version, list(range(eval_episodes)), True)
        run.env_steps.append(int(steps))
        run.eval_return.append(summarize_episodes(episodes)[0])

    class _Eval(BaseCallback):
        """Evaluates at the start of each rollout (after the previous update) on the eval schedule."""

        def _on_rollout_start(self) -> None:
            iteration = self.num_timesteps // iteration_steps
            if self.num_timesteps == 0 or (iteration % eval_every == 0 and self.num_timesteps not in run.env_steps):
                evaluate(iteration, self.num_timesteps)

        def _on_step(self) -> bool:
            return True

    try:
        model.learn(total_timesteps=env_steps, callback=_Eval())
        if not run.env_steps or run.env_steps[-1] != model.num_timesteps:
            evaluate(model.num_timesteps // iteration_steps, model.num_timesteps)
    finally:
        worker.close()
        venv.close()
    run.wall_s = time.perf_counter() - start
    run.total_env_steps = int(model.num_timesteps)
    return run


# -------------------------------------------------------------------------------------------------- criterion


def pooled_std(a: list[float], b: list[float]) -> float:
    """sqrt(((n_a - 1) s_a^2 + (n_b - 1) s_b^2) / (n_a + n_b - 2)), sample variances; ``nan`` with < 2 seeds
    per side."""
    if len(a) < 2 or len(b) < 2:
        return float("nan")
    va, vb = np.var(a, ddof=1), np.var(b, ddof=1)
    return float(math.sqrt(((len(a) - 1) * va + (len(b) - 1) * vb) / (len(a) + len(b) - 2)))


def mean_curve(runs: list[SideRun]) -> tuple[list[int], list[float]]:
    """The seeds' mean eval return at each evaluation point (the runs share the schedule)."""
    points = runs[0].env_steps
    for r in runs:
        if r.env_steps != points:
            raise ValueError(f"evaluation points differ between seeds: {points} vs {r.env_steps}")
    return list(points), [float(np.mean([r.eval_return[i] for r in runs])) for i in range(len(points))]


@dataclass
class Verdict:
    """The peer criterion on one (algorithm, task).

    Attributes:
        mp3rl_mean, sb3_mean: mean final return over seeds; mp3rl_std, sb3_std: their sample std.
        pooled: pooled std of the final returns; threshold: ``sb3_mean - pooled``.
        final_ok: ``mp3rl_mean >= threshold``.
        mp3rl_drop, sb3_drop: best minus final value of each side's mean curve (>= 0).
        mp3rl_degrades, sb3_degrades: drop > pooled.
        curve_ok: not (mp3rl degrades and SB3 does not).
        passed: final_ok and curve_ok.
    """

    mp3rl_mean: float
    mp3rl_std: float
    sb3_mean: float
    sb3_std: float
    pooled: float
    threshold: float
    final_ok: bool
    mp3rl_drop: float
    sb3_drop: float
    mp3rl_degrades: bool
    sb3_degrades: bool
    curve_ok: bool
    passed: bool


def criterion(mp3rl_runs: list[SideRun], sb3_runs: list[SideRun]) -> Verdict:
    """The peer criterion (module docstring); needs >= 2 seeds per side (the pooled std)."""
    a = [r.final_return for r in mp3rl_runs]
    b = [r.final_return for r in sb3_runs]
    pooled = pooled_std(a, b)
    if not math.isfinite(pooled):
        raise ValueError(f"the criterion needs >= 2 seeds per side, got {len(a)} (mp3rl) and {len(b)} (SB3)")
    threshold = float(np.mean(b)) - pooled
    _, curve_a = mean_curve(mp3rl_runs)
    _, curve_b = mean_curve(sb3_runs)
    drop_a, drop_b = max(curve_a) - curve_a[-1], max(curve_b) - curve_b[-1]
    degrades_a, degrades_b = drop_a > pooled, drop_b > pooled
    final_ok = float(np.mean(a)) >= threshold
    curve_ok = not (degrades_a and not degrades_b)
    return Verdict(
        float(np.mean(a)),
        float(np.std(a, ddof=1)),
        float(np.mean(b)),
        float(np.std(b, ddof=1)),
        pooled,
        threshold,
        final_ok,
        float(drop_a),
        float(drop_b),
        degrades_a,
        degrades_b,
        curve_ok,
        final_ok and curve_ok,
    )


# ----------------------------------------------------------------------------------------------------- driver


def compare(
    algorithm: str,
    task: str,
    env_steps: int,
    seeds: list[int],
    num_envs: int = 8,
    eval_every: int = 1,
    overrides: dict[str, Any] | None = None,
    config_from: str | None = None,
    log: Callable[[str], None] | None = None,
    forms: str = "sb3",
) -> dict[str, Any]:
    """Both sides on every seed (config of :func:`peer_config`); returns the report (what ``--out`` writes)."""
    import torch

    torch.set_num_threads(1)
    config = peer_config(algorithm, task, overrides, config_from, forms)
    setup = sb3_arguments(algorithm, config, num_envs)
    runs: dict[str, list[SideRun]] = {"mp3rl": [], "sb3": []}
    for seed in seeds:
        for side, fn in (("mp3rl", run_mp3rl), ("sb3", run_sb3)):
            run = fn(algorithm, task, config, env_steps, seed, num_envs, eval_every)
            runs[side].append(run)
            if log is not None:
                log(
                    f"{side:5s} seed {seed}: final {run.final_return:10.2f}  ({run.total_env_steps} steps, "
                    f"{run.wall_s:.0f} s, {run.steps_per_s:.0f} steps/s)  curve "
                    + " ".join(f"{x:.0f}" for x in run.eval_return)
                )
    report: dict[str, Any] = {
        "algorithm": algorithm,
        "task": task,
        "env_steps": env_steps,
        "seeds": list(seeds),
        "num_envs": num_envs,
        "eval_every": eval_every,
        "eval_episodes": 10,
        "sb3_version": SB3_VERSION,
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in config.model_dump().items()},
        "sb3_arguments": json.loads(
            json.dumps(
                {"kwargs": setup.kwargs, "vec_normalize": setup.vec_normalize},
                default=lambda o: getattr(o, "__name__", repr(o)),
            )
        ),
        "forms": forms if algorithm == "ppo" else None,
        "known_differences": run_differences(algorithm, config),
        "runs": {
            side: {
                str(s): {
                    "env_steps": r.env_steps,
                    "eval_return": r.eval_return,
                    "wall_s": r.wall_s,
                    "total_env_steps": r.total_env_steps,
                    "steps_per_s": r.steps_per_s,
                }
                for s, r in zip(seeds, rs)
            }
            for side, rs in runs.items()
        },
    }
    for side, rs in runs.items():
        points, curve = mean_curve(rs)
        report.setdefault("curves", {})[side] = {"env_steps": points, "mean_eval_return": curve}
    report["verdict"] = asdict(criterion(runs["mp3rl"], runs["sb3"])) if len(seeds) >= 2 else None
    return report


def format_table(report: dict[str, Any]) -> str:
    """The one table: final return mean +- std, wall time and env steps/s per side, then the verdict."""
    lines = [
        f"{report['algorithm'].upper()} on {report['task']}, {report['env_steps']} env steps, seeds "
        f"{report['seeds']}, config {report['config']['preset']}"
        + (f", {report['forms']} forms" if report.get("forms") else "")
        + ", 10 deterministic eval episodes",
        f"{'side':8s} {'final return (mean +- std)':>28s} {'wall s (mean)':>14s} {'env steps/s':>12s}",
    ]
    for side, label in (("mp3rl", "mp3rl"), ("sb3", "SB3 " + SB3_VERSION)):
        rs = report["runs"][side].values()
        finals = [r["eval_return"][-1] for r in rs]
        std = float(np.std(finals, ddof=1)) if len(finals) > 1 else float("nan")
        wall = float(np.mean([r["wall_s"] for r in rs]))
        rate = float(np.mean([r["steps_per_s"] for r in rs]))
        lines.append(f"{label:8s} {np.mean(finals):>17.2f} +- {std:<8.2f} {wall:>14.1f} {rate:>12.0f}")
    v = report["verdict"]
    if v is None:
        lines.append("criterion: needs >= 2 seeds")
    else:
        lines.append(
            f"criterion: mp3rl mean {v['mp3rl_mean']:.2f} >= SB3 mean - pooled std = {v['threshold']:.2f}: "
            f"{'yes' if v['final_ok'] else 'NO'}; curve drop from best: mp3rl {v['mp3rl_drop']:.2f}, SB3 "
            f"{v['sb3_drop']:.2f} (degrades if > pooled std {v['pooled']:.2f}): "
            f"{'ok' if v['curve_ok'] else 'mp3rl degrades where SB3 does not'} -> "
            f"{'PASS' if v['passed'] else 'FAIL'}"
        )
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mp3rl bench peer", description=__doc__.split("\n\n")[0])
    p.add_argument("--algorithm", choices=PEER_ALGORITHMS, help="required unless --page")
    p.add_argument("--task", help="mp3rl task id or gymnasium id (e.g. Pendulum-v1); required unless --page")
    p.add_argument("--env-steps", type=int, help="budget of each run (env steps)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--num-envs", type=int, default=8, help="training envs of each side (the platform's default 8)")
    p.add_argument("--eval-every", type=int, default=1, help="iterations between evaluations (both sides)")
    p.add_argument(
        "--config-from",
        metavar="TASK",
        help="use this task's preset column (default: the task's own appendix-F column, table 1 for "
        "tasks outside the paper; mp3rl/PointReach-v0 gives the CI-sized 'test' column)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="config override for both sides, e.g. --set gamma=0.9 (value parsed as JSON)",
    )
    p.add_argument(
        "--forms",
        choices=FORMS,
        default="sb3",
        help="PPO: 'sb3' (default) runs both sides with SB3's value-clipping form, per-minibatch advantage "
        "standardisation and Adam eps 1e-5, i.e. the same algorithm; 'mp3rl' keeps mp3rl's defaults (the "
        "authors' forms) and lists what SB3 then does differently",
    )
    p.add_argument("--out", help="write the report (runs, curves, verdict) as JSON")
    p.add_argument(
        "--page",
        metavar="PAGE",
        help="train nothing: rewrite the rows of PAGE (docs/peers.md) from every report in --reports",
    )
    p.add_argument("--reports", metavar="FOLDER", help="the reports for --page (default docs/peer/)")
    p.add_argument("--show-mapping", action="store_true", help="print the mapping table and exit")
    return p


def _overrides(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        out[key] = tuple(value) if isinstance(value, list) else value
    return out


def _record_of_the_run(argv: list[str], args: argparse.Namespace) -> dict[str, Any]:
    """What the report keeps of how it was made, for the page (:mod:`.peer_page`): the command, the date (UTC),
    the machine, ``--config-from`` and the ``--set`` overrides."""
    import datetime
    import shlex

    from mp3rl.platform.estimate import machine_description

    return {
        "command": "mp3rl bench peer " + shlex.join(a for a in argv if a not in ("--out", args.out)),
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d"),
        "machine": machine_description(),
        "config_from": args.config_from,
        "overrides": {k: list(v) if isinstance(v, tuple) else v for k, v in _overrides(args.set).items()},
    }


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)
    if args.page:
        from pathlib import Path

        from mp3rl.platform.bench.peer_page import DEFAULT_FOLDER, write_page

        try:
            write_page(Path(args.page), Path(args.reports) if args.reports else DEFAULT_FOLDER)
        except (OSError, ValueError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        print(f"mp3rl bench peer: wrote the rows of {args.page}")
        return 0
    for flag, value in (("--algorithm", args.algorithm), ("--task", args.task)):
        if value is None:
            raise SystemExit(f"{flag}: required (unless --page)")
    if args.show_mapping:
        print(mapping_table(args.algorithm))
        return 0
    if args.env_steps is None or args.env_steps <= 0:
        raise SystemExit("--env-steps: a positive number of env steps is required")
    try:
        report = compare(
            args.algorithm,
            args.task,
            args.env_steps,
            args.seeds,
            args.num_envs,
            args.eval_every,
            _overrides(args.set),
            args.config_from,
            log=lambda s: print(s, flush=True),
            forms=args.forms,
        )
    except (ValueError, KeyError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(format_table(report))
    report.update(_record_of_the_run(argv, args))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
