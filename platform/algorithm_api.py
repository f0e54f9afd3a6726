"""Former name of :mod:`mp3rl.platform.algorithm_catalog`, kept only while callers outside the platform's files
(``platform/sweep_spec.py``, ``platform/bench/rollout.py``, their tests) still import it: delete with the last one."""

from mp3rl.platform.algorithm_catalog import (  # noqa: F401
    PLUGIN_ENV_VAR,
    AlgorithmProvider,
    algorithm_names,
    config_to_dict,
    env_kwargs,
    experiment_of,
    flatten,
    make_algorithm,
    resolve_config,
)
