"""Hyperparameters of every column of the paper's appendix F tables 1-6, plus CI-sized presets for the test tasks.

``PRESETS[experiment][algorithm]`` holds the values the table gives for that column, with the config field names of
:mod:`mp3rl.algorithms.config` (the mapping of table rows to fields is in its module docstring). Rows marked "n.a."
are left out (the config default or the task's MP default applies), except where "n.a." clearly means "off"
(e.g. "observation clip n.a." with normalised observations means no clipping, ``obs_clip=None``).

Columns named differently in the paper: tables 5 and 6 call MP3-BB-PPO / MP3-BB "BBRL-PPO" / "BBRL-TRPL".
Black-box columns whose "k" equals the horizon (table 2: k = 100 = T) are black-box (``replan_every=None``).

Rows deliberately not mapped (docs/deviations.md): ES's "initial std" (1.0) is not its parameter noise
(``ESConfig.noise_std`` keeps Salimans et al.'s 0.02, item 4.6); MP3's "GAE lambda n.a." (tables 2, 6) is the
config's 1.0, eq. 5's Monte-Carlo advantage (item 4.7); no table has a gradient-clip row: PPO-style columns keep
0.5, the TRPL family none (item 4.1).

Where the tables do not give the MP type (tables 1, 4, 5), the columns with a "number zero basis" use ProMP, the
only MP type with zero basis functions here (and the one tables 2, 3 and 6 name for those columns).
"""

from __future__ import annotations

from typing import Any

#: The experiments (``mp3rl.envs.TaskSpec.experiment``) and the table each one's presets come from (``preset`` field
#: of a resolved config: ``"table2/mp3"``).
TABLES = {
    "reacher5d": "table1",
    "box_pushing": "table2",
    "metaworld": "table3",
    "hopper_jump": "table4",
    "beer_pong": "table5",
    "table_tennis": "table6",
    "test": "test",
}
EXPERIMENTS = tuple(TABLES)

# Rows shared by the PPO-style step-based columns (normalised observations and rewards, both clipped at 10).
_PPO_NORM = dict(
    normalize_obs=True,
    normalize_rewards=True,
    obs_clip=10.0,
    reward_clip=10.0,
    critic_clip=0.2,
    ratio_clip=0.2,
    init_std=1.0,
    activation="tanh",
    gae_lambda=0.95,
)
_TRPL_NORM = dict(
    normalize_obs=True,
    normalize_rewards=False,
    obs_clip=None,
    init_std=1.0,
    activation="tanh",
    gae_lambda=0.95,
    trust_region_loss_weight=10.0,
)
_BB = dict(normalize_obs=False, normalize_rewards=False, num_minibatches=1, init_std=1.0, replan_every=None)


def _hidden(width: list[int], critic: list[int] | None = None) -> dict[str, Any]:
    return {"hidden_layers": tuple(width), "hidden_layers_critic": tuple(critic if critic is not None else width)}


# Each column's rows as most tables give them; every table below states its own values over these (a column of a
# table is its base here updated by the table's entries: ``dict(_PPO, gamma=1.0)``).
_PPO = dict(
    _PPO_NORM,
    num_samples=16000,
    gamma=0.99,
    epochs=10,
    lr=3e-4,
    use_critic=True,
    epochs_critic=10,
    lr_critic=3e-4,
    num_minibatches=32,
)
_NDP = dict(_PPO, num_basis=5)  # NDP is PPO on a DMP policy: its column repeats PPO's rows
_TRPL = dict(
    _TRPL_NORM,
    num_samples=16000,
    gamma=0.99,
    eps_mean=0.005,
    eps_cov=0.0005,
    epochs=20,
    lr=5e-5,
    use_critic=True,
    epochs_critic=10,
    lr_critic=3e-4,
    num_minibatches=64,
)
_SAC = dict(
    num_samples=1000,
    gamma=0.99,
    updates_per_iteration=1000,
    lr=3e-4,
    lr_critic=3e-4,
    batch_size=256,
    buffer_size=1_000_000,
    learning_starts=10_000,
    polyak=5e-3,
    activation="relu",
    init_std=1.0,
)
_CMORE = dict(kl_bound=0.1, init_std=1.0, mp_type="promp", num_basis=5, num_basis_zero_start=1)
_ES = dict(num_samples=200, lr=1e-2, activation="tanh")
_MP3_BB_PPO = dict(
    _BB,
    num_samples=64,
    epochs=100,
    lr=3e-4,
    use_critic=False,
    critic_clip=0.2,
    ratio_clip=0.2,
    activation="tanh",
    mp_type="promp",
    num_basis=5,
    num_basis_zero_start=1,
)
_MP3_BB = dict(
    _BB,
    num_samples=64,
    eps_mean=0.05,
    eps_cov=0.0005,
    epochs=100,
    lr=3e-4,
    use_critic=False,
    trust_region_loss_weight=10.0,
    activation="tanh",
    mp_type="promp",
    num_basis=5,
    num_basis_zero_start=1,
)
_MP3 = dict(  # tables 2, 3 and 6
    gamma=1.0,
    eps_cov=0.0005,
    epochs=20,
    use_critic=True,
    epochs_critic=10,
    num_minibatches=1,
    trust_region_loss_weight=10.0,
    normalize_obs=False,
    normalize_rewards=False,
    activation="relu",
    init_std=1.0,
    mp_type="prodmp",
)

# The test table's shared rows: the step-based policy-gradient columns, the replanning MP3 columns (TRPL and PPO
# objective) and the black-box ones.
_TEST_STEP = dict(
    num_samples=2048, gamma=0.9, epochs=10, lr=1e-3, lr_critic=1e-3, num_minibatches=32, **_hidden([64, 64])
)
_TEST_REPLAN = dict(
    num_samples=160,
    gamma=1.0,
    epochs=20,
    lr=3e-4,
    use_critic=True,
    epochs_critic=10,
    lr_critic=1e-3,
    num_minibatches=1,
    activation="tanh",
    init_std=0.3,
    mp_type="prodmp",
    replan_every=10,
    **_hidden([64, 64]),
)
_TEST_BB = dict(
    _BB, num_samples=64, epochs=100, lr=3e-4, use_critic=False, init_std=0.3, mp_type="prodmp", **_hidden([32, 32])
)

PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    # Table 1: 5D Reacher.
    "reacher5d": {
        "ppo": dict(_PPO, **_hidden([32, 32])),
        "ndp": dict(_NDP, weights_scale=20.0, **_hidden([32, 32])),
        "trpl": dict(_TRPL, **_hidden([32, 32])),
        "sac": dict(_SAC, **_hidden([128, 128])),
        "cmore": dict(_CMORE, num_samples=120),
        "es": dict(_ES, hidden_layers=(32, 32)),
        "mp3-bb-ppo": dict(_MP3_BB_PPO, **_hidden([32, 32])),
        "mp3-bb": dict(_MP3_BB, **_hidden([32, 32])),
    },
    # Table 2: box pushing (dense and temporally sparse).
    "box_pushing": {
        "ppo": dict(_PPO, gamma=1.0, lr=1e-4, lr_critic=1e-4, num_minibatches=40, **_hidden([256, 256])),
        "ndp": dict(_NDP, lr=1e-4, lr_critic=1e-4, replan_every=5, weights_scale=10.0, **_hidden([256, 256])),
        "trpl": dict(_TRPL, gamma=1.0, eps_cov=0.00005, lr_critic=2e-4, num_minibatches=40, **_hidden([256, 256])),
        "sac": dict(_SAC, lr=1e-4, lr_critic=1e-4, **_hidden([256, 256])),
        "es": dict(_ES, num_samples=250, hidden_layers=(256, 256)),
        "mp3": dict(
            _MP3,
            num_samples=160,
            eps_mean=0.05,
            lr=3e-4,
            lr_critic=3e-4,
            num_basis=4,
            num_basis_zero_start=0,
            replan_every=25,
            **_hidden([128, 128], [32, 32]),
        ),
        "mp3-bb-ppo": dict(
            _MP3_BB_PPO,
            num_samples=160,
            lr=1e-4,
            use_critic=True,
            epochs_critic=100,
            lr_critic=1e-4,
            **_hidden([128, 128], [32, 32]),
        ),
        "mp3-bb": dict(
            _MP3_BB,
            num_samples=40,
            epochs=20,
            use_critic=True,
            epochs_critic=10,
            lr_critic=3e-4,
            activation="relu",
            **_hidden([128, 128], [32, 32]),
        ),
    },
    # Table 3: Meta-World (the same hyperparameters for all 50 tasks).
    "metaworld": {
        "ppo": dict(_PPO, **_hidden([128, 128])),
        "ndp": dict(_NDP, weights_scale=100.0, **_hidden([128, 128])),
        "trpl": dict(_TRPL, **_hidden([128, 128])),
        "sac": dict(_SAC, **_hidden([256, 256])),
        "es": dict(_ES, hidden_layers=(128, 128)),
        "mp3": dict(
            _MP3,
            num_samples=64,
            gae_lambda=1.0,
            eps_mean=0.075,
            epochs=10,
            lr=5e-5,
            lr_critic=3e-4,
            num_minibatches=32,
            normalize_obs=True,
            obs_clip=None,
            activation="tanh",
            num_basis=3,
            replan_every=100,
            weights_scale=10.0,
            **_hidden([256, 256]),
        ),
        "mp3-bb-ppo": dict(_MP3_BB_PPO, num_samples=16, weights_scale=10.0, **_hidden([32, 32])),
        "mp3-bb": dict(
            _MP3_BB, num_samples=16, eps_mean=0.005, activation="relu", weights_scale=10.0, **_hidden([32, 32])
        ),
    },
    # Table 4: hopper jump.
    "hopper_jump": {
        "ppo": dict(_PPO, num_samples=16384, **_hidden([128, 128])),
        "trpl": dict(_TRPL, num_samples=16384, eps_cov=0.00005, **_hidden([128, 128])),
        "sac": dict(_SAC, lr=1e-4, lr_critic=1e-4, **_hidden([128, 128])),
        "cmore": dict(_CMORE, num_samples=60),
        "es": dict(_ES, hidden_layers=(128, 128)),
        "mp3-bb-ppo": dict(_MP3_BB_PPO, lr=1e-4, **_hidden([32, 32])),
        "mp3-bb": dict(_MP3_BB, eps_mean=0.005, lr=5e-5, trust_region_loss_weight=25.0, **_hidden([32, 32])),
    },
    # Table 5: beer pong (BBRL-PPO = mp3-bb-ppo, BBRL-TRPL = mp3-bb).
    "beer_pong": {
        "ppo": dict(_PPO, num_samples=16384, **_hidden([128, 128])),
        "cmore": dict(_CMORE, num_samples=60, num_basis=2, num_basis_zero_start=2),
        "mp3-bb-ppo": dict(
            _MP3_BB_PPO, num_samples=160, lr=1e-4, num_basis=2, num_basis_zero_start=2, **_hidden([32, 32])
        ),
        "mp3-bb": dict(
            _MP3_BB,
            num_samples=160,
            eps_mean=0.005,
            lr=5e-5,
            trust_region_loss_weight=25.0,
            num_basis=2,
            num_basis_zero_start=2,
            **_hidden([32, 32]),
        ),
    },
    # Table 6: table tennis (BBRL-PPO = mp3-bb-ppo, BBRL-TRPL = mp3-bb).
    "table_tennis": {
        "ppo": dict(_PPO, lr=1e-4, lr_critic=1e-4, num_minibatches=40, **_hidden([256, 256])),
        "trpl": dict(
            _TRPL, eps_mean=0.0005, eps_cov=0.00005, lr_critic=1e-4, num_minibatches=40, **_hidden([256, 256])
        ),
        "mp3": dict(
            _MP3,
            num_samples=360,
            eps_mean=0.005,
            lr=2e-4,
            lr_critic=2e-4,
            num_basis=3,
            num_basis_zero_start=0,
            replan_every=50,
            **_hidden([256]),
        ),
        "mp3-bb-ppo": dict(
            _MP3_BB_PPO,
            num_samples=200,
            lr=1e-4,
            use_critic=True,
            epochs_critic=100,
            lr_critic=1e-4,
            num_basis=3,
            **_hidden([256]),
        ),
        "mp3-bb": dict(
            _MP3_BB,
            num_samples=200,
            eps_mean=0.0005,
            eps_cov=0.00005,
            use_critic=True,
            epochs_critic=100,
            lr_critic=3e-4,
            trust_region_loss_weight=25.0,
            activation="relu",
            num_basis=3,
            **_hidden([256]),
        ),
    },
    # Not in the paper: CI-sized settings for the pure-numpy PointReach test tasks (group "test"), used by the
    # learning tests and the platform's smoke runs. MP settings stay the task's defaults (ProDMP). The MP methods
    # explore with init_std 0.3 instead of the tables' 1.0: PointReach's weights are scaled so that a unit weight
    # moves the point by about a unit in a +-1 m workspace, and its PD controller saturates at 10 N, so std 1.0
    # exploration mostly measures saturation (measured: MP3-BB and CMORE then drift away from the goal).
    "test": {
        "ppo": dict(_TEST_STEP, normalize_rewards=True),
        "trpl": dict(_TEST_STEP, eps_mean=0.03, eps_cov=0.001),
        "sac": dict(
            num_samples=200,
            updates_per_iteration=200,
            learning_starts=1000,
            lr=1e-3,
            lr_critic=1e-3,
            **_hidden([64, 64]),
        ),
        "ndp": dict(_TEST_STEP, num_basis=3, replan_every=5, weights_scale=1.0),
        "es": dict(num_samples=64, lr=3e-2, noise_std=0.1, hidden_layers=(32, 32), mp_type="prodmp"),
        "cmore": dict(num_samples=60, kl_bound=0.1, init_std=0.3, mp_type="prodmp"),
        "mp3": dict(_TEST_REPLAN, gae_lambda=0.95, eps_mean=0.05, eps_cov=0.0005),
        "mp3-ppo": dict(_TEST_REPLAN),
        "mp3-bb": dict(_TEST_BB, eps_mean=0.05, eps_cov=0.0005),
        "mp3-bb-ppo": dict(_TEST_BB),
    },
}
