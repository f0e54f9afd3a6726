"""Presets of tables 1-6, config validation, env kwargs and construction of every algorithm."""

import gymnasium as gym
import numpy as np
import pytest
from experiment_tasks import TASK_OF

from mp3rl.algorithms.base import Algorithm, SampleKind
from mp3rl.algorithms.config import ConfigError, MP3Config, PPOConfig
from mp3rl.algorithms.presets import PRESETS
from mp3rl.algorithms.registry import (
    ALGORITHM_NAMES,
    ALGORITHMS,
    MP_ALGORITHMS,
    REPLANNING,
    algorithm_class,
    env_kwargs,
    experiment_of,
    make_algorithm,
    resolve_config,
)


def test_experiment_of_maps_task_ids_to_tables():
    for experiment, task in TASK_OF.items():
        assert experiment_of(task) == experiment
    assert experiment_of("mp3rl/BoxPushingTemporalSparse-v0") == "box_pushing"
    assert experiment_of("mp3rl/PointReachGoalSwitch-v0") == "test"
    with pytest.raises(ValueError, match="no experiment"):
        experiment_of("CartPole-v1")
    # MP variant ids share their task's table
    assert experiment_of("mp3rl/BoxPushingTemporalSparse-ProMP-v0") == "box_pushing"
    assert experiment_of("mp3rl/MetaWorld-reach-ProDMPReplan-v3") == "metaworld"
    with pytest.raises(ValueError, match="no experiment"):
        experiment_of("mp3rl/Reacher5dFoo-v0")  # an unregistered id is not guessed from its prefix


def test_the_algorithm_table_and_the_lists_derived_from_it():
    assert ALGORITHM_NAMES == ("mp3", "mp3-bb", "mp3-ppo", "mp3-bb-ppo", "ppo", "trpl", "sac", "ndp", "es", "cmore")
    assert MP_ALGORITHMS == ("mp3", "mp3-bb", "mp3-ppo", "mp3-bb-ppo", "es", "cmore")
    assert REPLANNING == ("mp3", "mp3-ppo")
    for name, spec in ALGORITHMS.items():
        cls = algorithm_class(name)
        assert (cls.name, cls.sample_kind) == (name, spec.sample_kind)
        assert spec.sibling is None or ALGORITHMS[spec.sibling].sibling == name
    assert (ALGORITHMS["mp3-bb"].config, ALGORITHMS["mp3-bb-ppo"].config) == (MP3Config, ALGORITHMS["mp3-ppo"].config)


@pytest.mark.parametrize(
    "overrides,loc,message",
    [
        ({"lr": "fast"}, ("lr",), r"PPOConfig.lr must be a number, got 'fast'"),
        ({"lr": -1.0}, ("lr",), r"PPOConfig.lr must be > 0, got -1.0"),
        ({"hidden_layers": [8, "a"]}, ("hidden_layers", 1), r"PPOConfig.hidden_layers\[1\] must be an int, got 'a'"),
        ({"min_std": 2.0}, ("min_std",), r"min_std must be in \[0, init_std=1.0\), got 2.0"),
        ({"learning_rate": 1e-3}, ("learning_rate",), r"unknown config key\(s\) \['learning_rate'\]; allowed: \["),
    ],
)
def test_config_errors_carry_the_field_path(overrides, loc, message):
    with pytest.raises(ConfigError, match=message) as err:
        resolve_config("ppo", "mp3rl/PointReach-v0", overrides)
    assert err.value.loc == loc and isinstance(err.value, ValueError)


def test_configs_are_frozen_and_accept_ints_for_floats_but_not_strings():
    config = resolve_config("ppo", "mp3rl/PointReach-v0", {"lr": 1, "hidden_layers": [16]})
    assert config.lr == 1.0 and config.hidden_layers == (16,)
    with pytest.raises(Exception, match="frozen"):
        config.lr = 0.1
    with pytest.raises(ValueError, match=r"use_critic\n  Input should be a valid boolean"):
        PPOConfig(use_critic=1)  # direct construction validates too (pydantic's own message)


@pytest.mark.parametrize("experiment", sorted(PRESETS))
def test_every_table_column_resolves_to_a_valid_config(experiment):
    for algorithm, values in PRESETS[experiment].items():
        if algorithm in ("mp3", "mp3-ppo") and "replan_every" not in values:
            continue
        config = resolve_config(algorithm, TASK_OF[experiment], {})
        for key, value in values.items():
            assert getattr(config, key) == value, (experiment, algorithm, key)
        assert config.preset.endswith("/" + algorithm)


def test_table_values_spot_checks():
    # A few cells read off appendix F, one per table.
    c = resolve_config("mp3-bb", TASK_OF["reacher5d"], {})
    assert (c.num_samples, c.eps_mean, c.eps_cov, c.epochs, c.use_critic) == (64, 0.05, 0.0005, 100, False)
    c = resolve_config("mp3", TASK_OF["box_pushing"], {})
    assert (c.replan_every, c.num_basis, c.num_samples, c.hidden_layers_critic) == (25, 4, 160, (32, 32))
    c = resolve_config("ndp", TASK_OF["metaworld"], {})
    assert c.weights_scale == 100.0
    c = resolve_config("mp3-bb", TASK_OF["hopper_jump"], {})
    assert (c.trust_region_loss_weight, c.lr) == (25.0, 5e-5)
    c = resolve_config("cmore", TASK_OF["beer_pong"], {})
    assert (c.num_samples, c.num_basis, c.num_basis_zero_start, c.init_std) == (60, 2, 2, 1.0)
    assert resolve_config("cmore", TASK_OF["hopper_jump"], {}).init_std == 1.0  # table 4's "initial std" row
    c = resolve_config("mp3", TASK_OF["table_tennis"], {})
    assert (c.replan_every, c.hidden_layers, c.num_samples) == (50, (256,), 360)
    c = resolve_config("trpl", TASK_OF["table_tennis"], {})
    assert (c.eps_mean, c.eps_cov, c.num_minibatches) == (0.0005, 0.00005, 40)


def test_missing_column_falls_back_to_defaults_and_says_so():
    c = resolve_config("sac", TASK_OF["beer_pong"], {})
    assert c.preset == "defaults"


def test_overrides_apply_and_bad_input_names_field_and_allowed_values():
    c = resolve_config("mp3-bb", "mp3rl/PointReach-v0", {"num_samples": 32, "hidden_layers": [8, 8]})
    assert c.num_samples == 32 and c.hidden_layers == (8, 8)
    with pytest.raises(ValueError, match=r"unknown config key\(s\) \['num_sample'\].*allowed: .*num_samples"):
        resolve_config("mp3-bb", "mp3rl/PointReach-v0", {"num_sample": 32})
    with pytest.raises(ValueError, match=r"covariance = 'spherical' not allowed; allowed: \['diag', 'full'\]"):
        resolve_config("ppo", "mp3rl/PointReach-v0", {"covariance": "spherical"})
    with pytest.raises(ValueError, match="num_samples must be > 0"):
        resolve_config("trpl", "mp3rl/PointReach-v0", {"num_samples": 0})
    with pytest.raises(ValueError, match="gamma must be in"):
        resolve_config("ppo", "mp3rl/PointReach-v0", {"gamma": 1.5})
    with pytest.raises(ValueError, match="must be an int"):
        resolve_config("ppo", "mp3rl/PointReach-v0", {"epochs": 2.5})
    with pytest.raises(ValueError, match="must be even"):
        resolve_config("es", "mp3rl/PointReach-v0", {"num_samples": 7})
    with pytest.raises(ValueError, match="replan_every must be null.*use mp3 to replan"):
        resolve_config("mp3-bb", "mp3rl/PointReach-v0", {"replan_every": 10})
    for black_box in ("es", "cmore"):  # episodic methods without a replanning twin: segments would pass as episodes
        with pytest.raises(ValueError, match=f"replan_every must be null.*{black_box} has no replanning variant"):
            resolve_config(black_box, "mp3rl/PointReach-v0", {"replan_every": 10})
    with pytest.raises(ValueError, match="unknown algorithm 'mp4'.*allowed: mp3, mp3-bb"):
        resolve_config("mp4", "mp3rl/PointReach-v0", {})


def test_env_kwargs_carry_the_tables_mp_settings():
    c = resolve_config("mp3", TASK_OF["box_pushing"], {})
    assert env_kwargs("mp3", c) == {
        "mp": {"mp_type": "prodmp", "num_basis": 4, "num_basis_zero_start": 0},
        "replan_every": 25,
        "segment": {"gamma": 1.0},
    }
    c = resolve_config("mp3-bb", TASK_OF["metaworld"], {})
    assert env_kwargs("mp3-bb", c) == {
        "mp": {"mp_type": "promp", "num_basis": 5, "num_basis_zero_start": 1, "weights_scale": 10.0},
        "replan_every": None,
        "segment": {"gamma": 1.0},
    }
    for step_based in ("ppo", "trpl", "sac", "ndp"):
        assert env_kwargs(step_based, resolve_config(step_based, TASK_OF["reacher5d"], {})) == {}
    # the test task's replanning default k when a preset gives none
    assert resolve_config("mp3", "mp3rl/PointReach-v0", {"replan_every": None}).replan_every == 10


@pytest.mark.parametrize("algorithm", ALGORITHM_NAMES)
def test_make_algorithm_on_the_test_task(algorithm):
    from mp3rl.envs import make

    config = resolve_config(algorithm, "mp3rl/PointReach-v0", {})
    env = make("mp3rl/PointReach-v0", **env_kwargs(algorithm, config))
    algo = make_algorithm(algorithm, env.observation_space, env.action_space, config, seed=0)
    assert isinstance(algo, Algorithm) and algo.name == algorithm
    assert algo.samples_per_iteration == config.num_samples
    expected = {
        "mp3": SampleKind.SEGMENTS,
        "mp3-ppo": SampleKind.SEGMENTS,
        "mp3-bb": SampleKind.EPISODES,
        "mp3-bb-ppo": SampleKind.EPISODES,
        "es": SampleKind.EPISODES,
        "cmore": SampleKind.EPISODES,
    }
    assert algo.sample_kind == expected.get(algorithm, SampleKind.STEPS)
    policy = algo.make_policy()
    policy.load_weights(algo.policy_weights())
    obs = np.stack([env.reset(seed=i)[0] for i in range(3)])
    actions, info = policy.act(obs, deterministic=True, episode_start=np.ones(3, bool), sample_index=np.arange(3))
    assert actions.shape == (3,) + env.action_space.shape and np.all(np.isfinite(actions))
    with pytest.raises(ValueError, match="needs a"):
        make_algorithm(algorithm, env.observation_space, env.action_space, object(), seed=0)
    with pytest.raises(ValueError, match="Box"):
        make_algorithm(algorithm, gym.spaces.Discrete(3), env.action_space, config, seed=0)
