"""Paper / authors'-code fidelity choices (the rows of docs/deviations.md), each pinned by behaviour:
4.1 no gradient clipping for the TRPL family, 4.6 ES's own parameter noise, 4.7 MP3's lambda = 1 (eq. 5),
4.12 the contextual-std network of networks.py."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from experiment_tasks import TASK_OF

from mp3rl.algorithms.base import Transitions
from mp3rl.algorithms.config import ESConfig, MP3Config, OnPolicyConfig, PPOConfig, TRPLConfig, build_config
from mp3rl.algorithms.es import ES, perturbations
from mp3rl.algorithms.gae import segment_gae
from mp3rl.algorithms.mp3 import MP3BB
from mp3rl.algorithms.networks import GaussianPolicyNet
from mp3rl.algorithms.presets import PRESETS
from mp3rl.algorithms.registry import resolve_config
from mp3rl.algorithms.trpl import TRPL

PAPER_TABLES = [e for e in TASK_OF if e != "test"]


def columns(algorithms):
    """(experiment, algorithm) pairs of the paper's tables that have a column for one of ``algorithms``."""
    return [(e, a) for e in PAPER_TABLES for a in algorithms if a in PRESETS[e]]


# ---- 4.1 gradient clipping -----------------------------------------------------------------------------------
@pytest.mark.parametrize("experiment,algorithm", columns(("trpl", "mp3", "mp3-bb")))
def test_trpl_family_presets_do_not_clip_gradients(experiment, algorithm):
    # trust-region-layers' mujoco_config.json and TCE_RL's black-box configs: clip_grad_norm 0
    assert resolve_config(algorithm, TASK_OF[experiment], {}).max_grad_norm is None


@pytest.mark.parametrize("experiment,algorithm", columns(("ppo", "mp3-bb-ppo", "mp3-ppo", "ndp")))
def test_ppo_family_presets_keep_the_05_clip(experiment, algorithm):
    assert resolve_config(algorithm, TASK_OF[experiment], {}).max_grad_norm == 0.5


def test_grad_clip_stays_settable_and_zero_means_off():
    task = TASK_OF["box_pushing"]
    assert resolve_config("mp3", task, {"max_grad_norm": 0.5}).max_grad_norm == 0.5
    assert resolve_config("ppo", task, {"max_grad_norm": 0}).max_grad_norm is None  # the authors' "0 = off"
    assert resolve_config("ppo", task, {"max_grad_norm": None}).max_grad_norm is None
    assert TRPLConfig(max_grad_norm=0.0).max_grad_norm is None
    with pytest.raises(ValueError, match="max_grad_norm"):
        resolve_config("trpl", task, {"max_grad_norm": -1.0})
    assert OnPolicyConfig().max_grad_norm == PPOConfig().max_grad_norm == 0.5
    assert TRPLConfig().max_grad_norm is MP3Config().max_grad_norm is None


def synthetic_batch(algo_cls, obs_dim, act_dim, rng):
    """A batch whose rewards are large (x1000), so the per-minibatch gradient norms are far above 0.5: 64 env steps
    for a step-based method, 64 episodes for MP3-BB."""
    if algo_cls is MP3BB:  # one decision per episode
        t, n = 1, 64
        lengths = np.full((t, n), 50)
    else:
        t, n = 16, 4
        lengths = np.ones((t, n), np.int64)
    obs = rng.normal(size=(t, n, obs_dim))
    actions = rng.normal(size=(t, n, act_dim))
    truncated = np.zeros((t, n), bool)
    truncated[-1] = True
    return Transitions(
        obs=obs,
        actions=actions,
        rewards=1000.0 * rng.normal(size=(t, n)),
        next_obs=rng.normal(size=(t, n, obs_dim)),
        terminated=np.zeros((t, n), bool),
        truncated=truncated,
        lengths=lengths,
    )


def record_clip_norms(monkeypatch) -> list[float]:
    """Spy on ``torch.nn.utils.clip_grad_norm_``: the list it returns gets each call's total norm (before clipping)."""
    norms: list[float] = []
    real_clip = torch.nn.utils.clip_grad_norm_

    def spy(parameters, max_norm, *args, **kw):
        total = real_clip(parameters, max_norm, *args, **kw)
        norms.append(float(total))
        return total

    monkeypatch.setattr(torch.nn.utils, "clip_grad_norm_", spy)
    return norms


@pytest.mark.parametrize("algo_cls,config_cls", [(TRPL, TRPLConfig), (MP3BB, MP3Config)])
def test_update_without_clipping_equals_the_unclipped_update(algo_cls, config_cls, monkeypatch):
    """Default (no clip) is bit-identical to a clip that can never bind, while the gradient norms it saw exceed
    0.5; a 0.5 clip changes the result. So the default really passes gradients of norm > 0.5 unclipped."""
    obs_dim, act_dim = 3, 2
    space_o = gym.spaces.Box(-np.inf, np.inf, (obs_dim,))
    space_a = gym.spaces.Box(-np.inf, np.inf, (act_dim,))
    kwargs = dict(
        num_samples=64,
        num_minibatches=2,
        epochs=2,
        epochs_critic=2,
        hidden_layers=(8,),
        hidden_layers_critic=(8,),
        use_critic=True,
        normalize_advantages=False,
    )

    norms = record_clip_norms(monkeypatch)

    def run(max_grad_norm):
        config = build_config(config_cls, dict(kwargs, max_grad_norm=max_grad_norm), "test")
        algo = algo_cls(space_o, space_a, config, seed=0)
        algo.update(synthetic_batch(algo_cls, obs_dim, act_dim, np.random.default_rng(0)))
        return torch.cat([p.detach().reshape(-1) for p in [*algo.policy.parameters(), *algo.critic.parameters()]])

    default = run(config_cls().max_grad_norm)
    assert norms == []  # no clipping call at all with the default
    never_binding = run(1e12)
    assert max(norms) > 0.5  # gradients the default passed unclipped were larger than PPO's clip
    torch.testing.assert_close(default, never_binding, rtol=0, atol=0)
    clipped = run(0.5)
    assert not torch.equal(default, clipped)


# ---- PPO update form: separate (authors') or joint (Stable-Baselines3's) ----------------------------------------
def test_joint_update_is_one_adam_over_both_networks_on_the_joint_loss(monkeypatch):
    """update_form 'joint' (SB3's PPO): per minibatch, policy loss + value_coef x critic loss, one backward, one clip
    of both networks' gradient norm together, one Adam over both. Checked against that computation written out with
    torch's own Adam on the minibatch the update used; the separate form gives other weights."""
    from copy import deepcopy

    from mp3rl.algorithms.ppo import PPO

    space_o, space_a = gym.spaces.Box(-np.inf, np.inf, (3,)), gym.spaces.Box(-np.inf, np.inf, (2,))
    common = dict(
        num_samples=64,
        num_minibatches=1,
        epochs=1,
        epochs_critic=1,
        hidden_layers=(8,),
        hidden_layers_critic=(8,),
        lr=1e-3,
        lr_critic=1e-3,
        adam_eps=1e-5,
        normalize_rewards=False,
    )
    joint = PPO(space_o, space_a, PPOConfig(**common, update_form="joint", value_coef=0.5), seed=0)
    before = deepcopy(joint)
    seen = []
    policy_loss = joint.policy_loss
    monkeypatch.setattr(joint, "policy_loss", lambda mb: seen.append(mb) or policy_loss(mb))
    real_clip = torch.nn.utils.clip_grad_norm_
    clips = record_clip_norms(monkeypatch)
    joint.update(synthetic_batch(PPO, 3, 2, np.random.default_rng(0)))
    assert len(seen) == 1 and len(clips) == 1 and clips[0] > 0.5  # one step, one binding joint clip
    params = [*before.policy.parameters(), *before.critic.parameters()]
    adam = torch.optim.Adam(params, lr=1e-3, eps=1e-5)
    loss = before.policy_loss(seen[0])[0] + 0.5 * before.critic_loss(seen[0])
    adam.zero_grad()
    loss.backward()
    real_clip(params, 0.5)
    adam.step()
    for got, want in zip([*joint.policy.parameters(), *joint.critic.parameters()], params):
        torch.testing.assert_close(got, want, rtol=1e-6, atol=1e-7)
    separate = PPO(space_o, space_a, PPOConfig(**common), seed=0)
    separate.update(synthetic_batch(PPO, 3, 2, np.random.default_rng(0)))
    assert not torch.equal(next(separate.policy.parameters()), next(joint.policy.parameters()))


def test_joint_update_needs_one_schedule_and_names_the_field():
    assert PPOConfig().update_form == "separate"  # the authors' form stays the default
    with pytest.raises(ValueError, match="update_form[\\s\\S]*lr_critic == 0.001"):
        PPOConfig(update_form="joint", lr=1e-3, lr_critic=3e-4)
    with pytest.raises(ValueError, match="update_form[\\s\\S]*epochs_critic == 10"):
        PPOConfig(update_form="joint", epochs_critic=3)
    with pytest.raises(ValueError, match="update_form[\\s\\S]*a critic"):
        PPOConfig(update_form="joint", use_critic=False)
    with pytest.raises(ValueError, match="value_coef"):
        PPOConfig(value_coef=0.0)


# ---- 4.6 ES noise --------------------------------------------------------------------------------------------
def test_es_noise_default_is_salimans_002_and_not_the_tables_initial_std():
    assert ESConfig().noise_std == 0.02
    for experiment, _ in columns(("es",)):
        assert "noise_std" not in PRESETS[experiment]["es"]
        assert resolve_config("es", TASK_OF[experiment], {}).noise_std == 0.02
    assert resolve_config("es", TASK_OF["box_pushing"], {"noise_std": 0.1}).noise_std == 0.1  # settable
    # ES has no "initial std": the tables' row cannot reach its perturbation
    with pytest.raises(ValueError, match="init_std"):
        resolve_config("es", TASK_OF["hopper_jump"], {"init_std": 1.0})


def test_es_perturbs_network_parameters_by_noise_std():
    """Linear network (no hidden layer): output = W c + b, theta = [W (row-major), b]. The perturbed output
    minus the centre is sigma (eps_W c + eps_b) with eps regenerated independently from the iteration seed."""
    obs_dim, act_dim, population = 2, 3, 4
    config = build_config(ESConfig, dict(num_samples=2 * population, hidden_layers=()), "test")
    es = ES(gym.spaces.Box(-1, 1, (obs_dim,)), gym.spaces.Box(-np.inf, np.inf, (act_dim,)), config, seed=0)
    policy = es.make_policy()
    weights = es.policy_weights()
    policy.load_weights(weights)
    c = np.array([[0.3, -0.7]])
    obs = np.repeat(c, 2 * population, 0)
    out, _ = policy.act(obs, sample_index=np.arange(2 * population))
    centre, _ = policy.act(c, deterministic=True)
    eps = perturbations(weights["noise_seed"], population, es.theta.numel()).numpy()
    for j in range(population):
        e_w, e_b = eps[j, : obs_dim * act_dim].reshape(act_dim, obs_dim), eps[j, obs_dim * act_dim :]
        expected = 0.02 * (e_w @ c[0] + e_b)
        np.testing.assert_allclose(out[2 * j] - centre[0], expected, rtol=1e-4, atol=1e-7)
        np.testing.assert_allclose(out[2 * j + 1] - centre[0], -expected, rtol=1e-4, atol=1e-7)


# ---- 4.7 MP3's GAE lambda ------------------------------------------------------------------------------------
@pytest.mark.parametrize("experiment", ["box_pushing", "metaworld", "table_tennis"])
def test_mp3_uses_lambda_1(experiment):
    assert resolve_config("mp3", TASK_OF[experiment], {}).gae_lambda == 1.0
    assert MP3Config().gae_lambda == 1.0


def test_mp3_lambda_gives_eq5_advantage_g_minus_v():
    """With MP3's lambda and gamma = 1 over segments of unequal length, A_t = G_t^k - V(s_t) (eq. 5) with G the sum
    of the remaining segment rewards of the episode (eq. 2) and the critic target G (eq. 7)."""
    rng = np.random.default_rng(3)
    lengths = np.array([[25], [25], [30], [20]])  # one episode of 4 segments, T = 100
    rewards, values = rng.normal(size=(4, 1)), rng.normal(size=(4, 1))
    next_values = np.r_[values[1:], rng.normal(size=(1, 1))]
    terminated = np.array([[False], [False], [False], [True]])  # MP3: the time limit is terminal (t / T observed)
    config = MP3Config()
    adv, ret = segment_gae(
        rewards, values, next_values, terminated, np.zeros_like(terminated), lengths, config.gamma, config.gae_lambda
    )
    g = np.cumsum(rewards[::-1, 0])[::-1]
    np.testing.assert_allclose(ret[:, 0], g, rtol=1e-12)
    np.testing.assert_allclose(adv[:, 0], g - values[:, 0], rtol=1e-12)


# ---- 4.12 networks.py docstring ------------------------------------------------------------------------------
def test_contextual_std_is_a_separate_network_sharing_no_layers():
    net = GaussianPolicyNet(3, 2, (16, 16), "tanh", "diag", contextual_std=True, init_std=0.7)
    mean_ids = {id(p) for p in net.mean_net.parameters()}
    assert mean_ids.isdisjoint(id(p) for p in net.std_net.parameters())
    std_only = torch.autograd.grad(net(torch.randn(4, 3))[1].sum(), list(net.mean_net.parameters()), allow_unused=True)
    assert all(g is None for g in std_only)  # the std does not depend on the mean network's layers
    torch.testing.assert_close(net(torch.randn(5, 3))[1], torch.full((5, 2), 0.7))


@pytest.mark.parametrize("algorithm", ["ppo", "ndp"])  # the columns with a critic clip (TRPL: n.a.)
def test_value_clipping_is_the_authors_max_form_at_the_tables_02(algorithm):
    """Table 1's critic clip 0.2 in trust-region-layers' (OpenAI's) form: the loss is the larger of the unclipped and
    the clipped squared errors, so a critic that moved past the clip away from its target is pulled back, which
    SB3's clipped-only form (V_clip - R)^2 would not do (the peer run's value-clipping finding, docs/deviations.md)."""
    from mp3rl.platform import algorithm_catalog

    algo = algorithm_catalog.resolve(algorithm, "mp3rl/Reacher5d-v0").build(0)
    assert algo.config.critic_clip == 0.2
    obs = torch.randn(64, algo.obs_dim, generator=torch.Generator().manual_seed(1))
    values = algo.critic(obs).detach()
    old = values + torch.linspace(-1.0, 1.0, 64)  # the critic moved by -1 .. 1 since the samples were taken
    returns = old + torch.linspace(1.0, -1.0, 64)[torch.randperm(64, generator=torch.Generator().manual_seed(0))]
    clipped = old + (values - old).clamp(-0.2, 0.2)
    authors = torch.maximum((values - returns) ** 2, (clipped - returns) ** 2).mean()
    sb3 = ((clipped - returns) ** 2).mean()
    loss = algo.critic_loss({"obs": obs, "returns": returns, "old_values": old})
    assert float(loss) == pytest.approx(float(authors), rel=1e-6)
    assert float(authors) > float(sb3) * 1.05  # the two forms differ on this batch


def test_clipped_value_loss_form_is_stable_baselines3s():
    """``critic_clip_form: clipped`` is SB3's value loss, ``F.mse_loss(R, V_old + clamp(V - V_old, -c, c))``
    (stable_baselines3/ppo/ppo.py ``train``), which the peer command uses to compare like with like."""
    from torch.nn import functional as F

    from mp3rl.platform import algorithm_catalog

    algo = algorithm_catalog.resolve("ppo", "mp3rl/Reacher5d-v0", {"critic_clip_form": "clipped"}).build(0)
    obs = torch.randn(64, algo.obs_dim, generator=torch.Generator().manual_seed(1))
    values = algo.critic(obs).detach()
    old = values + torch.linspace(-1.0, 1.0, 64)
    returns = old + torch.linspace(1.0, -1.0, 64)[torch.randperm(64, generator=torch.Generator().manual_seed(0))]
    sb3 = F.mse_loss(returns, old + torch.clamp(values - old, -0.2, 0.2))
    loss = algo.critic_loss({"obs": obs, "returns": returns, "old_values": old})
    assert float(loss) == pytest.approx(float(sb3), rel=1e-6)
    with pytest.raises(ValueError, match="critic_clip_form"):
        build_config(PPOConfig, {"critic_clip_form": "min"}, "ppo")


def _recorded_minibatch_advantages(config, monkeypatch):
    """The advantages every policy step of one PPO update received, in order."""
    from mp3rl.algorithms.ppo import PPO

    space_o = gym.spaces.Box(-np.inf, np.inf, (3,))
    space_a = gym.spaces.Box(-np.inf, np.inf, (2,))
    algo = PPO(space_o, space_a, config, seed=0)
    seen = []
    real_loss = algo.policy_loss

    def recording_loss(mb):
        seen.append(mb["advantages"].clone())
        return real_loss(mb)

    monkeypatch.setattr(algo, "policy_loss", recording_loss)
    batch = synthetic_batch(TRPL, 3, 2, np.random.default_rng(0))
    batch.policy_info = {}
    algo.update(batch)
    return seen


@pytest.mark.parametrize("scope", ["batch", "minibatch"])
def test_advantage_scope_standardises_the_batch_or_each_minibatch(scope, monkeypatch):
    """``advantage_scope: minibatch`` (trust-region-layers' ``surrogate_loss`` and SB3's scope) gives every
    minibatch zero mean and unit (Bessel) std; ``batch`` (mp3rl's default) standardises once, so a minibatch is off
    zero while the union of one epoch's minibatches is standardised."""
    config = build_config(
        PPOConfig,
        dict(
            num_samples=64,
            num_minibatches=4,
            epochs=1,
            epochs_critic=1,
            hidden_layers=(8,),
            hidden_layers_critic=(8,),
            advantage_scope=scope,
        ),
        "ppo",
    )
    seen = _recorded_minibatch_advantages(config, monkeypatch)
    assert len(seen) == 4 and all(mb.numel() == 16 for mb in seen)
    means = torch.stack([mb.mean() for mb in seen])
    stds = torch.stack([mb.std() for mb in seen])
    if scope == "minibatch":
        assert torch.allclose(means, torch.zeros(4), atol=1e-6)
        assert torch.allclose(stds, torch.ones(4), atol=1e-5)
    else:
        union = torch.cat(seen)
        assert float(union.mean()) == pytest.approx(0.0, abs=1e-6)
        assert float(union.std()) == pytest.approx(1.0, abs=1e-5)
        assert float(means.abs().max()) > 0.05  # some minibatch is not centred on its own


def test_adam_eps_reaches_both_optimisers():
    from mp3rl.algorithms.ppo import PPO

    space = gym.spaces.Box(-np.inf, np.inf, (3,))
    default = PPO(space, space, build_config(PPOConfig, {}, "ppo"), seed=0)
    authors = PPO(space, space, build_config(PPOConfig, {"adam_eps": 1e-5}, "ppo"), seed=0)
    for algo, eps in ((default, 1e-8), (authors, 1e-5)):
        for optimiser in (algo.policy_optimizer, algo.critic_optimizer):
            assert optimiser.param_groups[0]["eps"] == eps
    with pytest.raises(ValueError, match="adam_eps"):
        build_config(PPOConfig, {"adam_eps": 0.0}, "ppo")
