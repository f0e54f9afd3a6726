"""Peer validation against Stable-Baselines3 (mp3rl.platform.bench.peer, ``mp3rl bench peer``).

Default run: the mapping table turns the paper's table-1 columns into SB3 arguments with table 1's numbers (written
out here from the paper, appendix F table 1, not read from the presets), refuses what SB3 cannot express, and the
criterion's arithmetic; the SB3 evaluation adapter (needs the ``peer`` extra, skipped without it in the default
run) acts as SB3's own ``predict`` on ``VecNormalize``-normalised observations.

``full``: peer runs on Pendulum-v1 (docs/peers.md's PPO and SAC rows, 3 seeds each, SB3's forms) must meet
the peer criterion (:func:`~mp3rl.platform.bench.peer.criterion`), and SB3 must have learned in them (so the comparison means something). It imports SB3
unconditionally: in ``make test-full`` (which installs the ``peer`` extra) it runs, never skips.
"""

import math

import numpy as np
import pytest
from torch import nn

from mp3rl.algorithms.registry import resolve_config
from mp3rl.platform.bench import peer

# Paper, appendix F, table 1 (5D Reacher), with the platform's 8 envs.
NUM_ENVS = 8


def test_ppo_mapping_has_table1_numbers():
    setup = peer.sb3_arguments("ppo", resolve_config("ppo", "mp3rl/Reacher5d-v0"), NUM_ENVS)
    kw = setup.kwargs
    assert kw["n_steps"] * NUM_ENVS == 16000 and kw["n_steps"] == 2000  # number samples 16000
    assert kw["batch_size"] == 16000 // 32  # 32 minibatches
    assert kw["n_epochs"] == 10
    assert kw["learning_rate"] == 3e-4
    assert kw["gamma"] == 0.99 and kw["gae_lambda"] == 0.95
    assert kw["clip_range"] == 0.2 and kw["clip_range_vf"] == 0.2  # importance ratio clip, critic clip
    assert kw["ent_coef"] == 0.0 and kw["max_grad_norm"] == 0.5 and kw["normalize_advantage"] is True
    pk = kw["policy_kwargs"]
    assert pk["net_arch"] == {"pi": [32, 32], "vf": [32, 32]}
    assert pk["activation_fn"] is nn.Tanh
    assert pk["log_std_init"] == 0.0  # initial std 1.0
    assert pk["ortho_init"] is True
    assert pk["optimizer_kwargs"] == {"eps": 1e-8}  # mp3rl's default Adam eps, passed through
    assert setup.vec_normalize == {
        "norm_obs": True,
        "clip_obs": 10.0,
        "norm_reward": True,
        "clip_reward": 10.0,
        "gamma": 0.99,
    }
    assert set(kw) == {row.sb3.split(".")[1] for row in peer.PPO_MAPPING if row.sb3.startswith("PPO.")} | {
        "policy_kwargs"
    }


def test_sac_mapping_has_table1_numbers():
    setup = peer.sb3_arguments("sac", resolve_config("sac", "mp3rl/Reacher5d-v0"), NUM_ENVS)
    kw = setup.kwargs
    assert kw["train_freq"] == (1000 // NUM_ENVS, "step")  # number samples 1000 per iteration
    assert kw["gradient_steps"] == 1000  # epochs 1000
    assert kw["learning_rate"] == 3e-4  # learning rate = learning rate critic (and alpha)
    assert kw["batch_size"] == 256 and kw["buffer_size"] == 1_000_000 and kw["learning_starts"] == 10_000
    assert kw["tau"] == 5e-3 and kw["gamma"] == 0.99
    assert kw["ent_coef"] == "auto_1.0" and kw["target_entropy"] == "auto"
    pk = kw["policy_kwargs"]
    assert pk["net_arch"] == {"pi": [128, 128], "qf": [128, 128]}
    assert pk["activation_fn"] is nn.ReLU
    assert pk["n_critics"] == 2
    assert setup.vec_normalize is None  # table 1: SAC normalises neither observations nor rewards


def test_mapping_rows_name_real_config_fields():
    for algorithm, rows in (("ppo", peer.PPO_MAPPING), ("sac", peer.SAC_MAPPING)):
        config = resolve_config(algorithm, "mp3rl/Reacher5d-v0")
        for row in rows:
            for name in (f.strip() for f in row.field.split(",")):
                assert name == "-" or hasattr(config, name), (algorithm, row.sb3, name)
        assert peer.mapping_table(algorithm).count("\n") == len(rows) + len(
            peer.PPO_REQUIRED if algorithm == "ppo" else peer.SAC_REQUIRED
        )


def test_mapping_refuses_what_sb3_cannot_express():
    with pytest.raises(ValueError, match="lr_critic"):
        peer.sb3_arguments("ppo", resolve_config("ppo", "mp3rl/Reacher5d-v0", {"lr_critic": 1e-3}), NUM_ENVS)
    with pytest.raises(ValueError, match="epochs_critic"):
        peer.sb3_arguments("ppo", resolve_config("ppo", "mp3rl/Reacher5d-v0", {"epochs_critic": 5}), NUM_ENVS)
    with pytest.raises(ValueError, match="contextual_std"):
        peer.sb3_arguments("ppo", resolve_config("ppo", "mp3rl/Reacher5d-v0", {"contextual_std": True}), NUM_ENVS)
    with pytest.raises(ValueError, match="lr_critic"):
        peer.sb3_arguments("sac", resolve_config("sac", "mp3rl/Reacher5d-v0", {"lr_critic": 1e-3}), NUM_ENVS)
    with pytest.raises(ValueError, match="num_envs"):
        peer.sb3_arguments("ppo", resolve_config("ppo", "mp3rl/Reacher5d-v0"), 7)  # 16000 is not 7 * n
    with pytest.raises(ValueError, match="num_minibatches"):
        peer.sb3_arguments("ppo", resolve_config("ppo", "mp3rl/Reacher5d-v0", {"num_minibatches": 7}), NUM_ENVS)
    with pytest.raises(ValueError, match="PPOConfig"):
        peer.sb3_arguments("ppo", resolve_config("sac", "mp3rl/Reacher5d-v0"), NUM_ENVS)
    with pytest.raises(ValueError, match="peer validation covers"):
        peer.sb3_arguments("trpl", resolve_config("trpl", "mp3rl/Reacher5d-v0"), NUM_ENVS)


def test_peer_config_uses_table1_outside_the_paper_and_the_named_column():
    assert peer.peer_config("ppo", "Pendulum-v1").preset == "table1/ppo"
    assert peer.peer_config("sac", "mp3rl/Reacher5dSparse-v0").preset == "table1/sac"
    assert peer.peer_config("ppo", "Pendulum-v1", config_from="mp3rl/PointReach-v0").preset == "test/ppo"
    assert peer.peer_config("ppo", "Pendulum-v1", {"gamma": 0.9}).gamma == 0.9


def test_peer_runs_both_sides_with_sb3s_forms_unless_told_otherwise():
    """``--forms sb3`` (default): SB3's value-clipping form, per-minibatch advantage standardisation and Adam eps 1e-5
    on both sides (SB3 with the value it uses when no optimizer_kwargs are given), and no form difference left to
    list; ``--forms mp3rl``: mp3rl's defaults, and the two forms SB3 cannot express are listed."""
    sb3 = pytest.importorskip("stable_baselines3")  # the peer extra; test-full installs it

    sb3_form = peer.peer_config("ppo", "mp3rl/Reacher5d-v0")
    assert (sb3_form.critic_clip_form, sb3_form.advantage_scope, sb3_form.adam_eps) == ("clipped", "minibatch", 1e-5)
    assert peer.sb3_arguments("ppo", sb3_form, NUM_ENVS).kwargs["policy_kwargs"]["optimizer_kwargs"] == {"eps": 1e-5}
    stock = sb3.PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=32, device="cpu")
    assert stock.policy.optimizer.param_groups[0]["eps"] == 1e-5  # SB3's own Adam eps, which --forms sb3 gives
    differences = peer.run_differences("ppo", sb3_form)
    assert not any("value clipping" in d or "advantages" in d for d in differences)
    assert all(not d.startswith("SAC ") for d in differences)

    own = peer.peer_config("ppo", "mp3rl/Reacher5d-v0", forms="mp3rl")
    assert (own.critic_clip_form, own.advantage_scope, own.adam_eps) == ("max", "batch", 1e-8)
    differences = peer.run_differences("ppo", own)
    assert sum("value clipping" in d for d in differences) == 1 and sum("advantages" in d for d in differences) == 1
    no_clip = peer.peer_config("ppo", "mp3rl/Reacher5d-v0", {"critic_clip": None}, forms="mp3rl")
    assert not any("value clipping" in d for d in peer.run_differences("ppo", no_clip))
    # a user override still wins over the forms; SAC is untouched by them
    assert peer.peer_config("ppo", "mp3rl/Reacher5d-v0", {"adam_eps": 1e-6}).adam_eps == 1e-6
    assert peer.peer_config("sac", "mp3rl/Reacher5d-v0").preset == "table1/sac"
    with pytest.raises(ValueError, match="forms"):
        peer.peer_config("ppo", "mp3rl/Reacher5d-v0", forms="authors")


def _run(finals, curve_tail=None):
    return [
        peer.SideRun([0, 10, 20], [-100.0, -50.0, f] if curve_tail is None else [-100.0, curve_tail, f], 1.0, 20)
        for f in finals
    ]


def test_criterion_pooled_std_and_curve_degradation():
    a, b = [-10.0, -14.0, -12.0], [-8.0, -10.0, -15.0]
    expected = math.sqrt((2 * np.var(a, ddof=1) + 2 * np.var(b, ddof=1)) / 4)
    assert peer.pooled_std(a, b) == pytest.approx(expected)
    v = peer.criterion(_run(a), _run(b))
    assert v.pooled == pytest.approx(expected) and v.threshold == pytest.approx(np.mean(b) - expected)
    assert v.final_ok and v.curve_ok and v.passed
    # mp3rl clearly worse at the end: fails the final-return part
    v = peer.criterion(_run([-40.0, -44.0, -42.0]), _run(b))
    assert not v.final_ok and not v.passed
    # mp3rl's mean curve peaks at -5 then falls to -12 (drop 7 > pooled std), SB3's does not: fails the curve part
    v = peer.criterion(_run(a, curve_tail=-5.0), _run(b))
    assert v.final_ok and v.mp3rl_degrades and not v.sb3_degrades and not v.curve_ok and not v.passed
    # both degrade the same way: the curve part passes
    assert peer.criterion(_run(a, curve_tail=-5.0), _run(b, curve_tail=-5.0)).curve_ok
    with pytest.raises(ValueError, match="2 seeds"):
        peer.criterion(_run([-1.0]), _run([-2.0]))


def test_sb3_actor_matches_sb3_predict_on_normalised_observations():
    sb3 = pytest.importorskip("stable_baselines3")  # the peer extra; test-full installs it
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    venv = VecNormalize(make_vec_env("Pendulum-v1", n_envs=2, seed=0), clip_obs=0.5)
    model = sb3.PPO("MlpPolicy", venv, n_steps=64, batch_size=32, seed=0, device="cpu")
    venv.reset()
    for _ in range(20):  # move the running statistics away from (0, 1)
        venv.step(np.stack([venv.action_space.sample() for _ in range(2)]))
    actor = peer.SB3Actor(model.policy)
    actor.load_weights(
        {
            "policy": model.policy.state_dict(),
            "obs_rms": venv.obs_rms,
            "clip_obs": venv.clip_obs,
            "epsilon": venv.epsilon,
        }
    )
    obs = np.random.default_rng(0).normal(size=(5, 3)) * 3
    expected, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    actions, info = actor.act(obs, deterministic=True)
    assert np.allclose(actions, expected, atol=1e-6) and info == {}
    assert np.abs(venv.normalize_obs(obs)).max() == pytest.approx(0.5)  # the clip took effect in the reference
    with pytest.raises(ValueError, match="deterministic"):
        actor.act(obs, deterministic=False)
    venv.close()


@pytest.mark.full
@pytest.mark.timeout(3600)
@pytest.mark.parametrize(
    "algorithm, config_from, env_steps, seeds, eval_every",
    [
        # docs/peers.md's PPO Pendulum-v1 row exactly (the CI column: table 1's needs far more steps on Pendulum);
        # about 10 CPU-minutes.
        ("ppo", "mp3rl/PointReach-v0", 61_440, [0, 1, 2], 5),
        # docs/peers.md's SAC Pendulum-v1 row exactly: table 1's column (10k random steps, then 10 iterations of 1000
        # updates), three seeds (with seeds 0 1 alone mp3rl's seed 1, whose last two evaluations lose ~1.5 of 10
        # swing-ups, fails it); about 12 CPU-minutes.
        ("sac", None, 20_000, [0, 1, 2], 2),
    ],
)
def test_reduced_peer_run_meets_the_criterion(algorithm, config_from, env_steps, seeds, eval_every):
    import stable_baselines3  # noqa: F401  (no importorskip: test-full installs the peer extra; a skip would hide it)

    report = peer.compare(algorithm, "Pendulum-v1", env_steps, seeds, eval_every=eval_every, config_from=config_from)
    print(peer.format_table(report))
    sb3_curve = report["curves"]["sb3"]["mean_eval_return"]
    assert sb3_curve[0] < -900 and sb3_curve[-1] > sb3_curve[0] + 600  # SB3 learned: the comparison means something
    verdict = report["verdict"]
    assert verdict["final_ok"], verdict
    assert verdict["curve_ok"], verdict
    for side in ("mp3rl", "sb3"):
        for run in report["runs"][side].values():
            assert run["total_env_steps"] == env_steps  # same budget (whole iterations)
            assert run["env_steps"] == report["runs"]["sb3"][str(seeds[0])]["env_steps"]  # same evaluation points
