"""The names of what an mp3rl trial writes to MLflow: the one spelling the platform (writer) and the analysis
(reader) share. No imports: the platform may import this module, the analysis owns it (analysis never imports the
platform).

The contract:

* one MLflow experiment per sweep, named exactly the sweep's ``name``;
* one run per trial, run name ``<label>/<task>/seed<seed>``, with the tags below (values are strings);
* every metric is logged with MLflow ``step`` = environment steps so far (also logged as the metric
  :data:`ENV_STEPS_METRIC`); a step is never logged twice in a run (a resumed trial logs nothing until it passes the
  largest step already there, and :data:`SUPERSEDED_STEPS_TAG` records the range it skipped);
* the resolved algorithm config is flattened into params and logged whole as artifact :data:`CONFIG_ARTIFACT`; the
  final checkpoint is the artifact folder :data:`CHECKPOINT_ARTIFACT_DIR`;
* run status FINISHED (budget reached), FAILED (the last attempt raised; :data:`ERROR_TAG` says why) or RUNNING.
"""

from __future__ import annotations

TAG_PREFIX = "mp3rl."

# ------------------------------------------------------------------------------------ tags set when a run is made
SWEEP_TAG = "mp3rl.sweep"  #: the sweep name (= the experiment name)
ALGORITHM_TAG = "mp3rl.algorithm"  #: canonical algorithm name, e.g. "mp3-bb"
LABEL_TAG = "mp3rl.label"  #: the sweep's label of the algorithm entry (defaults to the algorithm name)
TASK_TAG = "mp3rl.task"  #: the env id, e.g. "mp3rl/Reacher5dSparse-v0"
EXPERIMENT_TAG = "mp3rl.experiment"  #: the appendix-F table the task belongs to, e.g. "reacher5d", "metaworld"
#: what :data:`EXPERIMENT_TAG` was called before (runs made earlier carry this one instead); read-side only
LEGACY_EXPERIMENT_TAG = "mp3rl.task_group"
SEED_TAG = "mp3rl.seed"  #: the trial seed (an integer)
TRIAL_ID_TAG = "mp3rl.trial_id"  #: the trial's id within its sweep (a retry or resume finds its run by it)
BUDGET_TAG = "mp3rl.budget_env_steps"  #: the trial's budget in env steps (an integer)
FAILURES_TAG = "mp3rl.failures"  #: failed attempts so far (an integer; "0" on a new run)
OVERRIDES_TAG = "mp3rl.overrides"  #: the sweep's config overrides of the trial (YAML flow style)
GRID_TAG_PREFIX = "mp3rl.grid."  #: ``mp3rl.grid.<key>`` = the trial's value of grid axis ``key``
REPLAN_TRIGGER_TAG = "mp3rl.replan_trigger"  #: MP tasks: "fixed: k=10", "event: ...", "black-box"

# --------------------------------------------------------------------------------- tags set while / after it runs
ERROR_TAG = "mp3rl.error"  #: ``"<ExceptionType>: <message>"`` of the last failed attempt (removed on a retry)
RESTORED_ITERATION_TAG = "mp3rl.restored_iteration"  #: the iteration of the checkpoint the last restore used
SUPERSEDED_STEPS_TAG = "mp3rl.superseded_steps"  #: ``"S-M"`` (comma-separated): env steps a restore skipped
UNREADABLE_CHECKPOINTS_TAG = "mp3rl.unreadable_checkpoints"  #: checkpoint folders set aside (comma-separated)
VIDEO_TAG = "mp3rl.video"  #: :data:`VIDEO_ARTIFACT`, or "not available: ..." / "failed: ..."
#: how the run continued after its last restore: "exact" (from a checkpoint holding every actor's envs and RNGs:
#: the history is the uninterrupted run's) or "approximate" (a checkpoint without them: fresh env seeds from there
#: on); absent on a run that was never restored
RESUME_TAG = "mp3rl.resume"
RESUME_EXACT, RESUME_APPROXIMATE = "exact", "approximate"

# ---------------------------------------------------------------------------- provenance (set when the run opens)
GIT_COMMIT_TAG = "mlflow.source.git.commit"  #: the source tree's commit ("unknown" without a git tree)
GIT_BRANCH_TAG = "mlflow.source.git.branch"
SOURCE_NAME_TAG = "mlflow.source.name"  #: the mp3rl command that started the run
SOURCE_TYPE_TAG = "mlflow.source.type"  #: "LOCAL"
DIRTY_TAG = "mp3rl.git.dirty"  #: "true" (uncommitted changes: artifact DIFF_ARTIFACT) / "false" / "unknown"
VERSION_TAG = "mp3rl.version"
VERSIONS_PREFIX = "mp3rl.versions."  #: ``<prefix><library>``: python, torch, numpy, mujoco, gymnasium, ...
BLAS_PREFIX = "mp3rl.blas."  #: ``<prefix><library>``: implementation, version, CPU kernel, threads
NUMERICS_PREFIX = "mp3rl.numerics."  #: ``<prefix><VAR>``: environment variables that select numeric kernels
HOST_TAG = "mp3rl.host"
CPU_TAG = "mp3rl.cpu"  #: the CPU's model name
PLATFORM_TAG = "mp3rl.platform"  #: OS and machine
SWEEP_FILE_HASH_TAG = "mp3rl.sweep_file.sha256"  #: of artifact SWEEP_FILE_ARTIFACT
#: compared fields in which a later attempt (a resume) differed from the run's first one (comma-separated tags)
CHANGED_ON_RESUME_TAG = "mp3rl.provenance_changed_on_resume"
#: the tags that decide whether two runs' numbers may be compared bit for bit: code, libraries, kernels (host and
#: CPU model are recorded, not compared: the kernel tags say what of the CPU enters the numbers)
COMPARED_PROVENANCE_PREFIXES = (GIT_COMMIT_TAG, DIRTY_TAG, VERSION_TAG, VERSIONS_PREFIX, BLAS_PREFIX, NUMERICS_PREFIX)


def compared_provenance(tags: dict[str, str]) -> dict[str, str]:
    """The tags of ``tags`` named by :data:`COMPARED_PROVENANCE_PREFIXES`."""
    return {k: v for k, v in tags.items() if k.startswith(COMPARED_PROVENANCE_PREFIXES)}


# ----------------------------------------------------------------------------------------------------- artifacts
CONFIG_ARTIFACT = "config.yaml"  #: the resolved algorithm config
LAYOUT_ARTIFACT = "layout.json"  #: node ids and pids of the trial's processes
CHECKPOINT_ARTIFACT_DIR = "checkpoint"  #: the final checkpoint's files
VIDEO_ARTIFACT_DIR = "evaluation"  #: the evaluation video (and trajectory figure of an MP policy)
VIDEO_ARTIFACT = "evaluation/video.mp4"
DIFF_ARTIFACT = "provenance/git_diff.patch"  #: the uncommitted change of a dirty source tree
SWEEP_FILE_ARTIFACT = "provenance/sweep.yaml"  #: the sweep file as read (mp3rl train: the document of its flags)

# ------------------------------------------------------------------------------------------------------- metrics
ENV_STEPS_METRIC = "env_steps"  #: env steps so far (also every metric's MLflow step)
ITERATION_METRIC = "iteration"  #: iterations (sample + update) so far
TRAIN_RETURN = "train/return"  #: mean undiscounted return of the training episodes that ended this iteration
TRAIN_SUCCESS_RATE = "train/success_rate"  #: their success rate in [0, 1] (tasks with a success rule)
TRAIN_EPISODE_LENGTH = "train/episode_length"  #: their mean length in env steps
TRAIN_KEYS = (TRAIN_RETURN, TRAIN_SUCCESS_RATE, TRAIN_EPISODE_LENGTH)  #: the platform computes these itself
EVAL_PREFIX = "eval/"  #: ``eval/<name>``: mean over the evaluation episodes of the episode metric ``name``
EVAL_RETURN = "eval/return"  #: mean return of the deterministic evaluation episodes
EVAL_SUCCESS_RATE = "eval/success_rate"  #: their success rate in [0, 1] (tasks with a success rule)
EVAL_EPISODE_LENGTH = "eval/episode_length"  #: their mean length in env steps
ACTOR_RESTARTS_METRIC = "rollout/actor_restarts"  #: rollout actors restarted so far in this attempt's state
RESAMPLED_BATCHES_METRIC = "rollout/resampled_batches"  #: batches re-sampled this iteration (a dead actor's)
SAMPLE_TIME_METRIC = "time/sample_s"  #: seconds this iteration spent sampling
UPDATE_TIME_METRIC = "time/update_s"  #: seconds in the learner's update
#: seconds the evaluation of this iteration's policy ran in the slowest rollout actor (0 when it did not evaluate);
#: with ``evaluation.overlap`` it ran during the next iteration's update
EVAL_TIME_METRIC = "time/eval_s"
ITERATION_TIME_METRIC = "time/iteration_s"  #: seconds of the whole iteration
ENV_STEPS_PER_S_METRIC = "time/env_steps_per_s"  #: env steps sampled per second of sampling
PEAK_RSS_PREFIX = "system/peak_rss_mb_"  #: ``<prefix>driver`` / ``learner`` / ``rollout<j>``: peak RSS in MiB


def is_measurement(metric: str) -> bool:
    """Whether ``metric`` measures the run's execution (timings, memory, actor restarts and re-sampled batches)
    rather than its learning: these differ between two runs of the same record, and exactness comparisons
    (a resumed run against the uninterrupted one, ``mp3rl reproduce``) leave them out."""
    return metric.startswith(("time/", "system/")) or metric in (ACTOR_RESTARTS_METRIC, RESAMPLED_BATCHES_METRIC)
