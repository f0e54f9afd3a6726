"""Trial checkpoints on disk: the format, reading it back safely, finding the newest, keeping the newest few.

A checkpoint is a folder ``checkpoint_<iteration:06d>`` (Tune names its own the same way) holding
:data:`STATE_FILE`: a ``torch.save`` pickle of the trial state :meth:`mp3rl.platform.trial.TrialSession.save` writes
(``{"loop", "run_id", "trial", "metric_step", "last_metrics", "unwritten_metrics"}``, or ``{"already_finished": True, "run_id"}`` for a
trial whose MLflow run had finished), and, when the learner ran on the trial driver's node, the learner's state in
:data:`LEARNER_STATE_FILE` beside it (written first; the state file refers to it). A trial's checkpoints sit side by
side in its trial folder (Tune's trial folder, or ``<storage_path>/<sweep>/<trial_id>`` for ``mp3rl train``). A state
file that failed to load is set aside as ``<STATE_FILE><UNREADABLE_SUFFIX>``, so that the folder no longer counts as
a checkpoint.
"""

from __future__ import annotations

import os
import re
import shutil
import warnings
from pathlib import Path
from typing import Any

STATE_FILE = "trial_state.pt"
#: The learner's state, written by the learner itself when it runs on the trial driver's node (a full replay buffer
#: then never crosses Ray's object store); the state file refers to it.
LEARNER_STATE_FILE = "learner_state.pt"
_FILE_REFERENCE = "__checkpoint_file__"  # {_FILE_REFERENCE: name}: the value is the file `name` beside the state file
UNREADABLE_SUFFIX = ".unreadable"  # a checkpoint's state file that failed to load is set aside under this name
FOLDER_PREFIX = "checkpoint_"


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used: no state file, truncated, not an mp3rl trial checkpoint, or another
    trial's."""


def folder_name(iteration: int) -> str:
    """``checkpoint_<iteration:06d>``, the folder of the checkpoint taken after ``iteration`` iterations."""
    return f"{FOLDER_PREFIX}{iteration:06d}"


#: numpy arrays at least this large (bytes) are written as tensors (see :func:`_large_arrays_as_tensors`).
_TENSOR_MIN_BYTES = 64 * 2**10
_NUMPY_TAG = "__numpy_array__"  # the key of a large numpy array written as a tensor: {_NUMPY_TAG: tensor}


def write_state(directory: str | Path, state: dict[str, Any]) -> None:
    """Write ``state`` as ``directory/STATE_FILE`` (created if needed) atomically: a reader sees the old file or
    the whole new one, never a partial write. Files the state refers to (:func:`file_reference`) must be written
    before it."""
    write_file(Path(directory) / STATE_FILE, state)


def write_file(path: str | Path, value: Any) -> None:
    """Write plain data ``value`` (dicts, lists, numbers, strings, numpy arrays, tensors) to ``path`` (its folder
    created if needed) atomically, in the format :func:`read_checkpoint` reads."""
    import torch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(_large_arrays_as_tensors(value), tmp)
    os.replace(tmp, path)


def file_reference(name: str) -> dict[str, str]:
    """What a state holds in place of a value written to the file ``name`` beside its state file (read back by
    :func:`read_checkpoint`)."""
    return {_FILE_REFERENCE: name}


def _large_arrays_as_tensors(state: Any) -> Any:
    """``state`` with each large numpy array replaced by ``{_NUMPY_TAG: torch.from_numpy(array)}`` (no copy).

    Why: ``torch.save`` pickles a numpy array through numpy's reduce, which copies its bytes into the pickle
    stream at about 0.1 GB/s, while a tensor's storage is written as a raw record at disk speed; a full replay
    buffer (10^6 transitions, 0.3 GB) takes seconds the one way and a tenth of a second the other. The packed
    snapshots' trees (:func:`mp3rl.envs.snapshot.pack`) hold no large array and are not walked.
    """
    import numpy as np
    import torch

    from mp3rl.envs.snapshot import DESCEND, is_packed, map_tree

    def replace(node: Any) -> Any:
        if is_packed(node):
            return {k: (map_tree(v, replace) if k != "tree" else v) for k, v in node.items()}
        if not isinstance(node, np.ndarray):
            return DESCEND
        if node.nbytes < _TENSOR_MIN_BYTES or not node.dtype.isnative or node.dtype.kind not in "biufc":
            return node
        try:
            with warnings.catch_warnings():
                # a read-only array (one Ray handed over) makes a read-only tensor; it is only written to the file
                warnings.filterwarnings("ignore", message="The given NumPy array is not writable")
                return {_NUMPY_TAG: torch.from_numpy(np.ascontiguousarray(node))}
        except TypeError:  # a dtype torch lacks (long double): pickled as it is
            return node

    return map_tree(state, replace)


def _tensors_back_to_arrays(state: Any) -> Any:
    """The inverse of :func:`_large_arrays_as_tensors` on a loaded state."""
    from mp3rl.envs.snapshot import DESCEND, is_packed, map_tree

    def replace(node: Any) -> Any:
        if isinstance(node, dict) and len(node) == 1 and _NUMPY_TAG in node:
            return node[_NUMPY_TAG].numpy()
        if is_packed(node):
            return {k: (map_tree(v, replace) if k != "tree" else v) for k, v in node.items()}
        return DESCEND

    return map_tree(state, replace)


def _numpy_globals() -> list[Any]:
    """The classes and functions a trial state's pickle names besides torch's own: numpy arrays, dtypes and
    scalars (normaliser statistics, replay buffers, ES populations). Everything else is refused by the loader."""
    import numpy as np
    from numpy._core import multiarray

    dtype_classes = [getattr(np.dtypes, name) for name in dir(np.dtypes) if name.endswith("DType")]
    # bytes: the raw data of an empty array (a replay buffer before its first sample) is pickled as bytes()
    return [np.ndarray, np.dtype, multiarray._reconstruct, multiarray.scalar, bytes, *dtype_classes]


def read_checkpoint(directory: str | Path, trial_id: str | None = None) -> dict[str, Any]:
    """The trial state saved in checkpoint folder ``directory`` (or its state file itself), checked before anything
    uses it.

    The file is read with ``torch.load(weights_only=True)`` (torch's default since 2.6), which builds only tensors,
    containers, numbers, strings and the numpy types of :func:`_numpy_globals`: a file naming any other class or
    function (a pickle that would run code on loading) is refused without running it.

    Raises :class:`CheckpointError` naming the file and what is wrong with it. ``trial_id``: also refuse the
    checkpoint of another trial. The learner's state, where it is a file of its own (:data:`LEARNER_STATE_FILE`),
    is read the same way and put back in its place: the state returned is the same either way.
    """
    path = Path(directory)
    if not path.is_file():
        path = path / STATE_FILE
    if not path.is_file():
        raise CheckpointError(f"{path}: no such file (not an mp3rl trial checkpoint)")
    state = _load(path)
    if not isinstance(state, dict):
        raise CheckpointError(f"{path} holds a {type(state).__name__}, not an mp3rl trial checkpoint")
    loop = state.get("loop")
    if isinstance(loop, dict) and isinstance(loop.get("algorithm"), dict) and _FILE_REFERENCE in loop["algorithm"]:
        name = str(loop["algorithm"][_FILE_REFERENCE])
        if Path(name).name != name:
            raise CheckpointError(f"{path} refers to {name!r}, not a file beside it")
        if not (path.parent / name).is_file():
            raise CheckpointError(f"{path} refers to {name}, which is not beside it (an incomplete checkpoint)")
        loop["algorithm"] = _load(path.parent / name)
    if not state.get("already_finished"):
        missing = sorted({"loop", "run_id", "trial", "last_metrics"} - set(state))
        if missing:
            raise CheckpointError(f"{path} is not an mp3rl trial checkpoint: keys {missing} missing")
        owner = (state.get("trial") or {}).get("trial_id")
        if trial_id is not None and owner != trial_id:
            raise CheckpointError(f"{path} belongs to trial {owner}, not {trial_id}")
    return state


def _load(path: Path) -> Any:
    """One file of a checkpoint, read with ``torch.load(weights_only=True)`` and numpy's types (see
    :func:`read_checkpoint`)."""
    import torch

    try:
        with torch.serialization.safe_globals(_numpy_globals()):
            value = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as err:  # truncated zip, random bytes, a pickle of something else, ...
        unsupported = re.search(r"(?:Unsupported global: GLOBAL|unsupported GLOBAL) ([\w.]+)", str(err))
        if unsupported:
            raise CheckpointError(
                f"{path} is not an mp3rl trial checkpoint: its pickle names {unsupported.group(1)}, which a trial "
                "state never holds; refused without loading it"
            ) from None
        raise CheckpointError(
            f"{path} is unreadable, truncated or not a checkpoint "
            f"({type(err).__name__}: {' '.join(str(err).split())[:300]})"
        ) from None
    return _tensors_back_to_arrays(value)


def checkpoint_folders(trial_dir: str | Path) -> list[Path]:
    """The trial's complete checkpoint folders (``checkpoint_*`` holding the state file), oldest first."""
    return sorted(p for p in Path(trial_dir).glob(FOLDER_PREFIX + "*") if (p / STATE_FILE).is_file())


def newest_checkpoint(trial_dir: str | Path) -> Path | None:
    """The newest complete checkpoint folder of a trial, ``None`` if it has none."""
    found = checkpoint_folders(trial_dir)
    return found[-1] if found else None


def keep_newest(kept: list[Path], keep: int) -> None:
    """Delete the oldest folders of ``kept`` (oldest first; shortened in place) until ``keep`` remain."""
    while len(kept) > keep:
        shutil.rmtree(kept.pop(0), ignore_errors=True)


def set_aside(folder: Path) -> bool:
    """Rename the state file of checkpoint ``folder`` to ``<STATE_FILE><UNREADABLE_SUFFIX>`` (it no longer counts as
    a checkpoint). Only a ``checkpoint_*`` folder holding the state file is touched; returns whether it was."""
    state_file = folder / STATE_FILE
    if not (folder.name.startswith(FOLDER_PREFIX) and state_file.is_file()):
        return False
    state_file.replace(state_file.with_name(STATE_FILE + UNREADABLE_SUFFIX))
    return True


def tune_restore_argument(folder: Path) -> Any:
    """What :meth:`ray.tune.Trainable.restore` takes to continue from checkpoint ``folder`` with Tune's iteration
    count continuing from the checkpoint's iteration.

    Ray 2.60 has no public way to say that: ``Trainable.restore`` (a DeveloperAPI) takes a path or a
    ``tune.Checkpoint`` (then Tune's iteration restarts at 0, which shifts ``checkpoint.every`` and the checkpoint
    folder names) or its private ``_TrainingResult`` carrying ``training_iteration``. The private class is used
    here and nowhere else.
    """
    from ray import tune
    from ray.train._internal.checkpoint_manager import _TrainingResult

    try:
        iteration = int(read_checkpoint(folder).get("loop", {}).get("iteration", 0))
    except CheckpointError:
        iteration = 0  # the trainable's load_checkpoint reports it
    return _TrainingResult(
        checkpoint=tune.Checkpoint.from_directory(str(folder)), metrics={"training_iteration": iteration}
    )
