"""Hyperparameters of every column of the paper's appendix F tables 1-6, plus CI-sized presets for the test tasks.

A column's values are its config class's defaults (:mod:`mp3rl.algorithms.config`: the tables' most common value
of each row, documented per field) updated by ``PRESETS[experiment][algorithm]``, which holds only the rows where
that column differs from them, with the config field names (the mapping of table rows to fields is in the config's
module docstring). ``mp3rl.algorithms.registry.resolve_config`` puts the two together; a test holds every entry here
to differing from its default, and every resolved column to its record. Rows marked "n.a." are left out (the config
default or the task's MP default applies), except where "n.a." clearly means "off" (e.g. "observation clip n.a."
with normalised observations means no clipping, ``obs_clip=None``).

Columns named differently in the paper: tables 5 and 6 call MP3-BB-PPO / MP3-BB "BBRL-PPO" / "BBRL-TRPL".
Black-box columns whose "k" equals the horizon (table 2: k = 100 = T) are black-box (``replan_every=None``, the
default of the MP configs).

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


def _hidden(width: list[int], critic: list[int] | None = None) -> dict[str, Any]:
    return {"hidden_layers": tuple(width), "hidden_layers_critic": tuple(critic if critic is not None else width)}


# Rows shared by several columns, where they differ from the config defaults.
_TRPL = dict(obs_clip=None)  # step-based TRPL: normalised observations, "observation clip n.a."
_PROMP = dict(num_basis=5, num_basis_zero_start=1)  # the black-box columns' ProMP: 5 basis, 1 zero basis
_BB_PROMP = dict(_PROMP, mp_type="promp")  # MP3-BB(-PPO), whose configs default to the ProDMP
_MP3 = dict(epochs=20, use_critic=True)  # replanning MP3 of tables 2 and 6 (MP3Config's defaults are MP3-BB's)
_BB_CRITIC = dict(use_critic=True, epochs_critic=100)  # the black-box columns of tables 2 and 6 with a critic

# The test table's shared rows: the step-based policy-gradient columns and the replanning MP3 columns (TRPL and PPO
# objective).
_TEST_STEP = dict(num_samples=2048, gamma=0.9, lr=1e-3, lr_critic=1e-3, **_hidden([64, 64]))
_TEST_REPLAN = dict(
    num_samples=160, epochs=20, use_critic=True, lr_critic=1e-3, init_std=0.3, replan_every=10, **_hidden([64, 64])
)

PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    # Table 1: 5D Reacher.
    "reacher5d": {
        "ppo": {},
        "ndp": {},
        "trpl": dict(_TRPL),
        "sac": {},
        "cmore": dict(_PROMP),
        "es": {},
        "mp3-bb-ppo": dict(_BB_PROMP),
        "mp3-bb": dict(_BB_PROMP),
    },
    # Table 2: box pushing (dense and temporally sparse).
    "box_pushing": {
        "ppo": dict(gamma=1.0, lr=1e-4, lr_critic=1e-4, num_minibatches=40, **_hidden([256, 256])),
        "ndp": dict(lr=1e-4, lr_critic=1e-4, weights_scale=10.0, **_hidden([256, 256])),
        "trpl": dict(_TRPL, gamma=1.0, eps_cov=0.00005, lr_critic=2e-4, num_minibatches=40, **_hidden([256, 256])),
        "sac": dict(lr=1e-4, lr_critic=1e-4, **_hidden([256, 256])),
        "es": dict(num_samples=250, hidden_layers=(256, 256)),
        "mp3": dict(
            _MP3,
            activation="relu",
            num_samples=160,
            num_basis=4,
            num_basis_zero_start=0,
            replan_every=25,
            hidden_layers=(128, 128),
        ),
        "mp3-bb-ppo": dict(
            _BB_PROMP,
            **_BB_CRITIC,
            num_samples=160,
            lr=1e-4,
            lr_critic=1e-4,
            hidden_layers=(128, 128),
        ),
        "mp3-bb": dict(
            _BB_PROMP, num_samples=40, epochs=20, use_critic=True, activation="relu", hidden_layers=(128, 128)
        ),
    },
    # Table 3: Meta-World (the same hyperparameters for all 50 tasks).
    "metaworld": {
        "ppo": _hidden([128, 128]),
        "ndp": dict(weights_scale=100.0, **_hidden([128, 128])),
        "trpl": dict(_TRPL, **_hidden([128, 128])),
        "sac": _hidden([256, 256]),
        "es": dict(hidden_layers=(128, 128)),
        "mp3": dict(
            epochs=10,
            use_critic=True,
            num_minibatches=32,
            normalize_obs=True,
            obs_clip=None,
            eps_mean=0.075,
            lr=5e-5,
            num_basis=3,
            replan_every=100,
            weights_scale=10.0,
            **_hidden([256, 256]),
        ),
        "mp3-bb-ppo": dict(_BB_PROMP, num_samples=16, weights_scale=10.0),
        "mp3-bb": dict(_BB_PROMP, num_samples=16, eps_mean=0.005, activation="relu", weights_scale=10.0),
    },
    # Table 4: hopper jump.
    "hopper_jump": {
        "ppo": dict(num_samples=16384, **_hidden([128, 128])),
        "trpl": dict(_TRPL, num_samples=16384, eps_cov=0.00005, **_hidden([128, 128])),
        "sac": dict(lr=1e-4, lr_critic=1e-4),
        "cmore": dict(_PROMP, num_samples=60),
        "es": dict(hidden_layers=(128, 128)),
        "mp3-bb-ppo": dict(_BB_PROMP, lr=1e-4),
        "mp3-bb": dict(_BB_PROMP, eps_mean=0.005, lr=5e-5, trust_region_loss_weight=25.0),
    },
    # Table 5: beer pong (BBRL-PPO = mp3-bb-ppo, BBRL-TRPL = mp3-bb).
    "beer_pong": {
        "ppo": dict(num_samples=16384, **_hidden([128, 128])),
        "cmore": dict(num_samples=60, num_basis=2, num_basis_zero_start=2),
        "mp3-bb-ppo": dict(_BB_PROMP, num_samples=160, lr=1e-4, num_basis=2, num_basis_zero_start=2),
        "mp3-bb": dict(
            _BB_PROMP,
            num_samples=160,
            eps_mean=0.005,
            lr=5e-5,
            trust_region_loss_weight=25.0,
            num_basis=2,
            num_basis_zero_start=2,
        ),
    },
    # Table 6: table tennis (BBRL-PPO = mp3-bb-ppo, BBRL-TRPL = mp3-bb).
    "table_tennis": {
        "ppo": dict(lr=1e-4, lr_critic=1e-4, num_minibatches=40, **_hidden([256, 256])),
        "trpl": dict(
            _TRPL, eps_mean=0.0005, eps_cov=0.00005, lr_critic=1e-4, num_minibatches=40, **_hidden([256, 256])
        ),
        "mp3": dict(
            _MP3,
            activation="relu",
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
            _BB_PROMP,
            **_BB_CRITIC,
            num_samples=200,
            lr=1e-4,
            lr_critic=1e-4,
            num_basis=3,
            **_hidden([256]),
        ),
        "mp3-bb": dict(
            _BB_PROMP,
            **_BB_CRITIC,
            num_samples=200,
            eps_mean=0.0005,
            eps_cov=0.00005,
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
    # exploration mostly measures saturation (MP3-BB and CMORE then drift away from the goal).
    "test": {
        "ppo": dict(_TEST_STEP),
        "trpl": dict(_TEST_STEP, epochs=10, num_minibatches=32, eps_mean=0.03, eps_cov=0.001),
        "sac": dict(
            num_samples=200,
            updates_per_iteration=200,
            learning_starts=1000,
            lr=1e-3,
            lr_critic=1e-3,
            **_hidden([64, 64]),
        ),
        "ndp": dict(_TEST_STEP, num_basis=3, weights_scale=1.0),
        "es": dict(num_samples=64, lr=3e-2, noise_std=0.1, mp_type="prodmp"),
        "cmore": dict(num_samples=60, init_std=0.3, mp_type="prodmp"),
        "mp3": dict(_TEST_REPLAN, gae_lambda=0.95),
        "mp3-ppo": dict(_TEST_REPLAN),
        "mp3-bb": dict(init_std=0.3),
        "mp3-bb-ppo": dict(init_std=0.3),
    },
}
