"""Typed configuration of every method, with validation that names the bad field and the allowed values.

Field names map one-to-one to the rows of the paper's appendix F tables 1-6 (see :mod:`mp3rl.algorithms.presets`
for the values of every column):

    number samples -> num_samples            GAE lambda -> gae_lambda        discount factor -> gamma
    eps_mu / eps -> eps_mean (CMORE: kl_bound)  eps_Sigma -> eps_cov          epochs -> epochs
    learning rate -> lr                      use critic -> use_critic        epochs critic -> epochs_critic
    learning rate critic (and alpha) -> lr_critic                            number minibatches -> num_minibatches
    batch size -> batch_size                 buffer size -> buffer_size      learning starts -> learning_starts
    polyak_weight -> polyak                  trust region loss weight -> trust_region_loss_weight
    normalized observations / rewards -> normalize_obs / normalize_rewards
    observation / reward clip -> obs_clip / reward_clip                      critic clip -> critic_clip
    importance ratio clip -> ratio_clip      hidden layers (critic) -> hidden_layers (hidden_layers_critic)
    hidden activation -> activation          initial std -> init_std
    MP type -> mp_type    number basis functions -> num_basis    number zero basis -> num_basis_zero_start
    k -> replan_every     weight scale -> weights_scale

Fields the tables do not give keep the reference implementations' value (documented per field). MP fields left at
``None`` keep the task's own MP defaults (the tables' "n.a.").

Every config is a frozen pydantic model that validates on construction: unknown keys are refused, types are strict
(an int where a float is expected is fine, a string or a bool is not; YAML lists become the layer-width tuples) and
the ranges are checked. :func:`build_config` (the registry's way in) turns pydantic's errors into one
:class:`ConfigError` whose ``loc`` is the bad field's path (``("lr",)``, ``("hidden_layers", 1)``).
"""

from __future__ import annotations

import types
import typing
from collections.abc import Callable
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, field_validator

Activation = Literal["tanh", "relu", "elu"]
Covariance = Literal["diag", "full"]
MPType = Literal["prodmp", "promp", "dmp"]


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _positive_widths(value: tuple[int, ...]) -> tuple[int, ...]:
    if not all(v > 0 for v in value):
        raise ValueError("must be a list of positive ints (layer widths)")
    return value


#: Layer widths: a tuple of positive ints (a YAML list is accepted and becomes the tuple).
Widths = Annotated[tuple[int, ...], Field(strict=False), AfterValidator(_positive_widths)]


class ConfigError(ValueError):
    """A bad algorithm config: ``str(err)`` says what and the allowed values, ``loc`` is the config field's path
    (``("lr",)``, ``("hidden_layers", 1)``; ``()`` when no one field is at fault)."""

    def __init__(self, message: str, loc: tuple[str | int, ...] = ()) -> None:
        super().__init__(message)
        self.loc = tuple(loc)


class _Config(BaseModel):
    """Frozen, no unknown keys, strict types (ints are accepted for floats); every method's config derives from it."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)


def _positive(value: Any) -> str | None:
    return None if value is None or value > 0 else "must be > 0"


def _non_negative(value: Any) -> str | None:
    return None if value is None or value >= 0 else "must be >= 0"


def _unit(value: Any) -> str | None:
    return None if 0.0 <= value <= 1.0 else "must be in [0.0, 1.0]"


def _check(rule: Callable[[Any], str | None], *names: str) -> Any:
    """A field validator applying ``rule`` (``None`` or what is wrong) to the fields ``names``."""

    def check(cls: type, value: Any) -> Any:
        problem = rule(value)
        if problem is not None:
            raise ValueError(problem)
        return value

    return field_validator(*names)(classmethod(check))


class BaseConfig(_Config):
    """Fields every method has.

    Attributes:
        num_samples: decisions per iteration (the tables' "number samples"): env steps for step-based methods,
            segments for MP3, episodes for black-box methods.
        preset: where the values came from (``"table1/mp3-bb"``, ``"test/ppo"``, ``"defaults"``); informational.
    """

    num_samples: int = 1000
    preset: str = "defaults"

    check_base = _check(_positive, "num_samples")


class OnPolicyConfig(BaseConfig):
    """Policy-gradient methods on a learned Gaussian policy (PPO, TRPL, MP3 and variants, NDP).

    Attributes (beyond the tables' rows, see module docstring):
        min_std: lower bound of the policy std (TCE_RL black-box configs: 1e-4).
        covariance: ``"diag"`` or ``"full"`` (Cholesky) policy covariance.
        contextual_std: covariance predicted from the observation instead of a state-independent parameter.
        normalize_advantages: standardise the advantages (zero mean, unit std; all reference implementations do).
        advantage_scope: over what they are standardised: ``"batch"`` (mp3rl's default: once, over the whole
            iteration) or ``"minibatch"`` (each minibatch on its own: trust-region-layers' and Stable-Baselines3's
            scope; docs/deviations.md).
        adam_eps: epsilon of both Adam optimisers (torch's default 1e-8; trust-region-layers and SB3's PPO use
            1e-5; docs/deviations.md).
        update_form: how a minibatch step trains the two networks. ``"separate"`` (the default, as the paper's
            tables have it: the critic has its own learning rate and epochs rows): the policy loss and
            the critic loss each get their own backward pass, gradient-norm clip and Adam step. ``"joint"``
            (Stable-Baselines3's PPO): one backward pass of policy loss + ``value_coef`` x critic loss, one clip of
            the gradient norm of both networks together, then both Adam steps (two Adams with equal lr and eps are
            one Adam over both networks); needs a critic, ``lr_critic == lr`` and ``epochs_critic == epochs``.
            With a clip the forms differ: a joint clip scales the policy's step down whenever the critic's gradient
            is large (docs/deviations.md).
        value_coef: weight of the critic loss in the joint loss (SB3's ``vf_coef``, default 0.5); only with
            ``update_form: joint``.
        max_grad_norm: gradient-norm clip of both networks, per minibatch step (PPO's reference value 0.5);
            ``None`` or ``0`` disables it (``0`` is the authors' ``clip_grad_norm: 0`` and is stored as ``None``).
            The TRPL family (TRPL, MP3, MP3-BB) defaults to no clipping, as the authors' trust-region-layers and
            TCE_RL configs (docs/deviations.md, item 4.1).
        bootstrap_truncated: a time-limit truncation bootstraps from V(final observation) (step-based envs, whose
            observation lacks the time); ``False`` treats it as terminal (MP3's observation contains t / T, so
            the time limit is part of the state). Ignored with ``gamma = 1``: there a time limit is always terminal
            (``mp3rl.algorithms.gae.bootstraps_time_limit``; docs/deviations.md row 4.2). Black-box decisions are whole
            episodes and never bootstrap.
    """

    num_samples: int = 16000
    gamma: float = 0.99
    gae_lambda: float = 0.95
    epochs: int = 10
    lr: float = 3e-4
    use_critic: bool = True
    epochs_critic: int = 10
    lr_critic: float = 3e-4
    num_minibatches: int = 32
    normalize_obs: bool = True
    normalize_rewards: bool = False
    obs_clip: float | None = 10.0
    reward_clip: float | None = 10.0
    hidden_layers: Widths = (32, 32)
    hidden_layers_critic: Widths = (32, 32)
    activation: Activation = "tanh"
    init_std: float = 1.0
    min_std: float = 1e-4
    covariance: Covariance = "diag"
    contextual_std: bool = False
    normalize_advantages: bool = True
    advantage_scope: Literal["batch", "minibatch"] = "batch"
    adam_eps: float = 1e-8
    update_form: Literal["separate", "joint"] = "separate"
    value_coef: float = 0.5
    max_grad_norm: float | None = 0.5
    bootstrap_truncated: bool = True

    check_on_policy = _check(
        _positive,
        "epochs",
        "lr",
        "num_minibatches",
        "init_std",
        "epochs_critic",
        "lr_critic",
        "adam_eps",
        "value_coef",
    )
    check_on_policy_unit = _check(_unit, "gamma", "gae_lambda")

    @field_validator("max_grad_norm")
    @classmethod
    def grad_clip_off_as_none(cls, value: float | None) -> float | None:
        """``0`` (the authors' spelling of "off") becomes ``None``: ``clip_grad_norm_(p, 0)`` would zero every
        gradient instead."""
        if value is not None and value < 0:
            raise ValueError("must be > 0, or 0 / null for no clipping")
        return None if value == 0 else value

    @field_validator("update_form")
    @classmethod
    def joint_update_needs_one_schedule(cls, value: str, info: ValidationInfo) -> str:
        """``joint`` trains both networks in the same steps: a critic, one learning rate, one number of epochs."""
        if value == "joint":
            data = info.data  # the fields declared before update_form (absent where they were invalid)
            for name, other in (
                ("use_critic", True),
                ("lr_critic", data.get("lr")),
                ("epochs_critic", data.get("epochs")),
            ):
                if name in data and other is not None and data[name] != other:
                    need = "a critic (use_critic: true)" if name == "use_critic" else f"{name} == {other}"
                    raise ValueError(f"'joint' needs {need}, got {name} = {data[name]}")
        return value

    @field_validator("min_std")
    @classmethod
    def min_std_below_init_std(cls, value: float, info: ValidationInfo) -> float:
        init_std = info.data.get("init_std")  # absent when init_std itself is invalid
        if init_std is not None and not 0 <= value < init_std:
            raise ValueError(f"must be in [0, init_std={init_std})")
        return value


class PPOConfig(OnPolicyConfig):
    """PPO's clipped objective.

    Attributes:
        ratio_clip: importance ratio clip epsilon.
        critic_clip: value clip around the old values (``None``: plain squared error).
        critic_clip_form: the clipped value loss: ``"max"`` is max((V - R)^2, (V_clip - R)^2) (OpenAI baselines'
            and the authors' trust-region-layers form, the default), ``"clipped"`` is (V_clip - R)^2 alone
            (Stable-Baselines3's); V_clip = V_old + clip(V - V_old, -critic_clip, critic_clip).
        entropy_coef: entropy bonus (0 in the references).
    """

    normalize_rewards: bool = True
    ratio_clip: float = 0.2
    critic_clip: float | None = 0.2
    critic_clip_form: Literal["max", "clipped"] = "max"
    entropy_coef: float = 0.0

    check_ppo = _check(_positive, "ratio_clip")


class TRPLConfig(OnPolicyConfig):
    """Trust-region projection layers (appendix C).

    Attributes:
        projection: ``"kl"`` (the paper's), ``"w2"`` or ``"frob"``.
        eps_mean / eps_cov: the bounds on the mean and covariance parts of the divergence.
        trust_region_loss_weight: coefficient of the regression of the network output onto the projection.
        max_grad_norm: ``None`` (no clipping): trust-region-layers' ``configs/pg/mujoco_config.json`` and the
            TCE_RL black-box configs set ``clip_grad_norm: 0``; the tables give no value.
    """

    num_minibatches: int = 64
    max_grad_norm: float | None = None
    epochs: int = 20
    lr: float = 5e-5
    projection: Literal["kl", "w2", "frob"] = "kl"
    eps_mean: float = 0.005
    eps_cov: float = 0.0005
    trust_region_loss_weight: float = 10.0

    check_trpl = _check(_positive, "eps_mean", "eps_cov")


class MPFields(_Config):
    """Movement-primitive settings of the tables (``None``: the task's default).

    Attributes:
        mp_type: ``"prodmp"``, ``"promp"`` or ``"dmp"``.
        num_basis: basis functions per DoF.
        num_basis_zero_start: ProMP zero basis at the start ("number zero basis"; the env's
            ``MPConfig.num_basis_zero_start``, MP_PyTorch's name).
        weights_scale: factor on the weights ("weight scale").
        replan_every: k in env steps for replanning methods; ``None`` is black-box (k = T).
        tracking_error_threshold: event trigger (replanning methods only): also replan as soon as the tracking
            error ||q_d - q|| exceeds this (rad or m, the task's MP coordinates); ``None``: off.
        replan_on_obs_change: event trigger (replanning methods only): also replan as soon as these observation
            entries change, given as the name of an index group the task declares (``"goal"``) or a list of
            observation indices; ``None``: off.
        max_plans: at most this many plans per episode, the last one running to the episode end (replanning
            methods only); ``None``: the task's default.
        The three are the segment wrapper's ``SegmentConfig`` fields of the same names (``mp3rl.envs``).
    """

    mp_type: MPType | None = "prodmp"
    num_basis: int | None = None
    num_basis_zero_start: int | None = None
    weights_scale: float | None = None
    replan_every: int | None = None
    tracking_error_threshold: float | None = None
    replan_on_obs_change: str | list[int] | None = None
    max_plans: int | None = None

    check_mp = _check(_positive, "replan_every", "weights_scale", "tracking_error_threshold", "max_plans")
    # 0 basis = goal basis only (fig. 7's N = 0)
    check_mp_basis = _check(_non_negative, "num_basis", "num_basis_zero_start")

    @field_validator("replan_on_obs_change", mode="before")
    @classmethod
    def observation_group_or_indices(cls, value: Any) -> Any:
        if value is None or (isinstance(value, str) and value):
            return value
        if isinstance(value, (list, tuple)) and value and all(_is_int(i) for i in value):
            return list(value)
        raise ValueError(
            "must be the name of an observation group of the task (e.g. 'goal'), a non-empty list of observation "
            "indices, or null"
        )


class MP3Config(TRPLConfig, MPFields):
    """MP3 (``replan_every`` = k) and MP3-BB (``replan_every=None``): TRPL on MP weights.

    Black-box defaults follow TCE_RL: full state-independent covariance, 1 minibatch, no gradient clipping.

    ``gae_lambda`` = 1.0: eqs. 5 and 7 define MP3's advantage as G_t^k - V(s_t) and the critic target as the
    segment-wise Monte-Carlo return G_t^k (eq. 2), which is GAE with lambda = 1; table 3 gives 1 for MP3 and
    tables 2 and 6 give "n.a." (no lambda-return: eq. 5's estimator). See docs/deviations.md, item 4.7.
    """

    num_samples: int = 64
    covariance: Covariance = "full"
    num_minibatches: int = 1
    epochs: int = 100
    lr: float = 3e-4
    bootstrap_truncated: bool = False
    eps_mean: float = 0.05
    eps_cov: float = 0.0005
    use_critic: bool = False
    normalize_obs: bool = False
    gamma: float = 1.0
    gae_lambda: float = 1.0


class MP3PPOConfig(PPOConfig, MPFields):
    """MP3-PPO and MP3-BB-PPO: PPO's clipped objective on MP weights."""

    num_samples: int = 64
    covariance: Covariance = "full"
    num_minibatches: int = 1
    epochs: int = 100
    use_critic: bool = False
    normalize_obs: bool = False
    normalize_rewards: bool = False
    gamma: float = 1.0
    bootstrap_truncated: bool = False


class NDPConfig(PPOConfig):
    """Neural dynamic policies: PPO whose mean action comes from a DMP the network parameterises every k steps.

    Attributes:
        mp_type: always ``"dmp"``.
        num_basis: DMP basis functions per action dimension.
        weights_scale: factor on the predicted DMP weights (NDP's code hard-codes 100; tables 1-3 tune it).
        replan_every: k, env steps per DMP plan (NDP's run script: ``--T 5``).
        dmp_alpha: DMP spring constant (beta = alpha / 4); NDP's ``DMPNet`` default a_z = 25 (its run script
            passes 5-15 per task).
        dmp_alpha_phase: phase decay rate of the canonical system.
    """

    mp_type: Literal["dmp"] = "dmp"
    num_basis: int = 5
    weights_scale: float = 20.0
    replan_every: int = 5
    dmp_alpha: float = 25.0
    dmp_alpha_phase: float = 1.0


class SACConfig(BaseConfig):
    """Soft actor-critic.

    Attributes:
        updates_per_iteration: gradient steps per iteration (the tables' "epochs").
        lr: actor learning rate; lr_critic: critic and temperature learning rate ("learning rate critic (and
            alpha)").
        polyak: target network averaging weight tau.
        learning_starts: env steps of uniform random actions before the policy acts and learning starts.
        target_entropy: ``None`` means -act_dim.
        init_alpha: initial temperature.
    """

    num_samples: int = 1000
    gamma: float = 0.99
    updates_per_iteration: int = 1000
    lr: float = 3e-4
    lr_critic: float = 3e-4
    batch_size: int = 256
    buffer_size: int = 1_000_000
    learning_starts: int = 10_000
    polyak: float = 5e-3
    hidden_layers: Widths = (128, 128)
    hidden_layers_critic: Widths = (128, 128)
    activation: Activation = "relu"
    init_std: float = 1.0
    init_alpha: float = 1.0
    target_entropy: float | None = None

    check_sac = _check(_positive, "updates_per_iteration", "lr", "lr_critic", "batch_size", "buffer_size", "polyak")
    check_sac_unit = _check(_unit, "gamma", "polyak")


class ESConfig(BaseConfig, MPFields):
    """OpenAI-style evolution strategies on a deterministic policy network (context -> MP weights).

    The search space is the flat vector theta of the network's weights and biases (not the MP parameters): the
    network maps the black-box context to MP parameters of the task's MP (the tables give ES no MP settings:
    "n.a."), and each perturbed theta is scored by one black-box episode.

    Attributes:
        noise_std: sigma of the antithetic Gaussian perturbations theta +- sigma eps, eps ~ N(0, I), in network
            parameter space (dimensionless, like the weights). Default 0.02, Salimans et al. 2017's value for
            network parameters. The tables' "initial std" row (1.0 in every column) is the initial std of the
            Gaussian policies and is *not* used by ES: a sigma of 1.0 on every weight is 50x that value and
            saturates the tanh layers (docs/deviations.md, item 4.6).
        lr: Adam learning rate.
        weight_decay: L2 coefficient on the parameters (Salimans et al. use 0.005).
        fitness_shaping: ``"centered_rank"`` (Salimans et al.) or ``"standardize"``.
    """

    num_samples: int = 200
    mp_type: MPType | None = None
    lr: float = 1e-2
    noise_std: float = 0.02
    weight_decay: float = 0.005
    hidden_layers: Widths = (32, 32)
    activation: Activation = "tanh"
    fitness_shaping: Literal["centered_rank", "standardize"] = "centered_rank"

    check_es = _check(_positive, "lr", "noise_std")

    @field_validator("num_samples")
    @classmethod
    def antithetic_pairs(cls, value: int) -> int:
        if value % 2:
            raise ValueError("must be even (antithetic pairs)")
        return value


class CMOREConfig(BaseConfig, MPFields):
    """Contextual MORE: linear-in-context Gaussian search distribution over MP weights, quadratic surrogate.

    Attributes:
        kl_bound: epsilon of KL(pi_new || pi_old) averaged over contexts (the tables' eps).
        entropy_gamma: the entropy bound H_new >= gamma (H_old - H0) + H0 (MORE's value 0.99).
        min_entropy: H0 of that bound (MORE: -75).
        init_std: initial search std per weight.
        reuse_iterations: surrogates are fit on the samples of this many latest iterations (MORE's sample pool).
        ridge: L2 regularisation of the surrogate regression (on standardised features).
        context_features: ``"linear"`` phi(c) = [c, 1] (the paper's "linear adaption").
    """

    num_samples: int = 120
    mp_type: MPType | None = "promp"
    kl_bound: float = 0.1
    entropy_gamma: float = 0.99
    min_entropy: float = -75.0
    init_std: float = 1.0
    reuse_iterations: int = 3
    ridge: float = 1e-3
    context_features: Literal["linear"] = "linear"

    check_cmore = _check(_positive, "kl_bound", "init_std", "reuse_iterations")
    check_cmore_unit = _check(_unit, "entropy_gamma")


# --------------------------------------------------------------------------------------------------------------
def build_config(cls: type[_Config], values: dict[str, Any], where: str) -> Any:
    """``cls(**values)``; :class:`ConfigError` naming ``where``, the bad field(s) and the allowed keys or values.

    Unknown keys are reported together (with the allowed keys); otherwise every invalid field, joined by ``; ``.
    The error's ``loc`` is the first bad field's path.
    """
    try:
        return cls(**values)
    except ValidationError as err:
        errors = err.errors()
    unknown = [e["loc"][0] for e in errors if e["type"] == "extra_forbidden"]
    if unknown:
        allowed = sorted(set(cls.model_fields) - {"preset"})
        raise ConfigError(f"{where}: unknown config key(s) {sorted(unknown)}; allowed: {allowed}", (unknown[0],))
    messages = [_describe(cls, e) for e in errors]
    raise ConfigError(f"{where}: " + "; ".join(messages), tuple(errors[0]["loc"])) from None


_TYPE_NAMES = {
    "int_type": "must be an int",
    "float_type": "must be a number",
    "bool_type": "must be true or false",
    "string_type": "must be a string",
    "tuple_type": "must be a list",
    "list_type": "must be a list",
}


def _describe(cls: type[_Config], error: Any) -> str:
    """One pydantic error as ``"<Class>.<field> <what is wrong>, got <value>"``."""
    loc = error["loc"]
    where = f"{cls.__name__}.{loc[0]}" + "".join(f"[{i}]" for i in loc[1:] if isinstance(i, int))
    value = error.get("input")
    if error["type"] == "literal_error":
        return f"{where} = {value!r} not allowed; allowed: {_literal_values(cls.model_fields[loc[0]].annotation)}"
    if error["type"] == "value_error":
        return f"{where} {error['ctx']['error']}, got {value!r}"
    return f"{where} {_TYPE_NAMES.get(error['type'], error['msg'])}, got {value!r}"


def _literal_values(tp: Any) -> list[Any]:
    if typing.get_origin(tp) is Literal:
        return list(typing.get_args(tp))
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [v for a in typing.get_args(tp) for v in _literal_values(a)]
    return []
