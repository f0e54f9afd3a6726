"""mp3rl.envs: tasks, Meta-World adapter, movement primitives, tracking controllers and the segment wrapper.

Importing this package registers every id with gymnasium (step-based ids and their MP variants, see
:mod:`mp3rl.envs.registry` for the id scheme), so ``gymnasium.make("mp3rl/Reacher5dSparse-ProDMP-v0")`` works
after ``import mp3rl.envs``; no task module is imported until an env is made.

:func:`make` is the same with MP settings as arguments: ``make("mp3rl/Reacher5dSparse-v0")`` is the step-based env,
``make("mp3rl/Reacher5dSparse-v0", mp="prodmp")`` its black-box MP variant (k = T) and
``make(..., mp="prodmp", replan_every=25)`` the replanning variant, with the paper's per-task MP settings.

Every task has a group, its family (``paper``, ``metaworld``, ``test``: what :func:`list_tasks`, :func:`env_ids` and
a sweep's ``tasks:`` select by), and an experiment, the appendix-F table of its hyperparameters
(:func:`task_experiment`; ``TaskSpec.experiment``).
"""

from mp3rl.envs.registry import (
    TaskSpec,
    env_ids,
    list_tasks,
    make,
    register_task,
    task_experiment,
    task_spec,
    variant_info,
)

__all__ = ["TaskSpec", "env_ids", "list_tasks", "make", "register_task", "task_experiment", "task_spec", "variant_info"]
