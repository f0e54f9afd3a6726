"""Checkpoint folders on disk (no Ray): newest, rotation, set-aside; the algorithm catalog's resolve/build and its
plugin loading."""

from __future__ import annotations

import pytest
import torch
from platform_helpers import same_state

from mp3rl.platform import algorithm_catalog, checkpoints


def _state(iteration: int, trial_id: str = "t0000") -> dict:
    return {"loop": {"iteration": iteration}, "run_id": "r", "trial": {"trial_id": trial_id}, "last_metrics": {}}


def test_newest_checkpoint_skips_incomplete_and_set_aside_folders(tmp_path):
    for it in (2, 4, 6):
        checkpoints.write_state(tmp_path / checkpoints.folder_name(it), _state(it))
    (tmp_path / "checkpoint_000008").mkdir()  # a folder Tune made but never filled
    assert [p.name for p in checkpoints.checkpoint_folders(tmp_path)] == [
        "checkpoint_000002",
        "checkpoint_000004",
        "checkpoint_000006",
    ]
    assert checkpoints.newest_checkpoint(tmp_path).name == "checkpoint_000006"
    assert checkpoints.set_aside(tmp_path / "checkpoint_000006")
    assert (tmp_path / "checkpoint_000006" / "trial_state.pt.unreadable").is_file()
    assert checkpoints.newest_checkpoint(tmp_path).name == "checkpoint_000004"
    assert not checkpoints.set_aside(tmp_path / "checkpoint_000006")  # nothing left to set aside
    assert not checkpoints.set_aside(tmp_path)  # not a checkpoint folder
    assert checkpoints.newest_checkpoint(tmp_path / "nowhere") is None


def test_write_state_is_read_back_and_keep_newest_rotates(tmp_path):
    kept = []
    for it in range(1, 6):
        folder = tmp_path / checkpoints.folder_name(it)
        checkpoints.write_state(folder, _state(it))
        kept.append(folder)
        checkpoints.keep_newest(kept, 2)
    assert [p.name for p in kept] == ["checkpoint_000004", "checkpoint_000005"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint_000004", "checkpoint_000005"]
    assert not list(tmp_path.glob("*/*.tmp"))  # the atomic write left no temporary file
    state = checkpoints.read_checkpoint(kept[-1], "t0000")
    assert state["loop"]["iteration"] == 5
    assert checkpoints.read_checkpoint(kept[-1] / checkpoints.STATE_FILE) == state  # the file itself works too
    with pytest.raises(checkpoints.CheckpointError, match="belongs to trial t0000, not t0001"):
        checkpoints.read_checkpoint(kept[-1], "t0001")


def test_resolved_build_matches_the_registry_sequence():
    """resolve + build = resolve_config, env_kwargs, mp3rl.envs.make, make_algorithm with the env's spaces."""
    import mp3rl.envs as E
    from mp3rl.algorithms import registry

    task, overrides = "mp3rl/PointReach-v0", {"num_samples": 16}
    resolved = algorithm_catalog.resolve("mp3", task, overrides)
    config = registry.resolve_config("mp3", task, dict(overrides))
    assert resolved.config == config and resolved.env_kwargs == registry.env_kwargs("mp3", config)
    assert resolved.env_kwargs["mp"] is not None  # the MP variant the algorithm acts on
    env = E.make(task, **resolved.env_kwargs)
    expected = registry.make_algorithm("mp3", env.observation_space, env.action_space, config, 7)
    env.close()
    got = resolved.build(7).state_dict()
    want = expected.state_dict()
    flat_got = algorithm_catalog.flatten({"s": got})
    flat_want = algorithm_catalog.flatten({"s": want})
    assert flat_got.keys() == flat_want.keys()
    for key, value in flat_want.items():
        if isinstance(value, torch.Tensor):
            assert torch.equal(flat_got[key], value), key
    with pytest.raises(ValueError, match="unknown algorithm 'nope'"):
        algorithm_catalog.resolve("nope", task)


def test_a_plugin_module_that_does_not_import_fails_loudly(monkeypatch):
    monkeypatch.setenv(algorithm_catalog.PLUGIN_ENV_VAR, "plugin_algorithms,no_such_plugin_module")
    with pytest.raises(ModuleNotFoundError, match="no_such_plugin_module"):
        algorithm_catalog.algorithm_names()
    with pytest.raises(ModuleNotFoundError, match="no_such_plugin_module"):
        algorithm_catalog.load_plugins()


def test_the_catalog_looks_every_algorithm_up_in_one_table():
    """The registry's rows and the plugins' providers, one table: names, configs, env kwargs and builds."""
    from mp3rl.algorithms import registry

    table = algorithm_catalog.providers()
    plugins = algorithm_catalog.load_plugins()  # conftest names plugin_algorithms
    assert list(table) == list(registry.ALGORITHM_NAMES) + [n for n in plugins if n not in registry.ALGORITHMS]
    assert algorithm_catalog.algorithm_names() == tuple(table)
    assert table["mp3"] is registry.ALGORITHMS["mp3"] and plugins
    assert all(table[name] is provider for name, provider in plugins.items())
    config = algorithm_catalog.resolve_config("mp3-bb", "mp3rl/PointReach-v0", {})
    assert config == registry.resolve_config("mp3-bb", "mp3rl/PointReach-v0", {})
    assert algorithm_catalog.env_kwargs("mp3-bb", config) == registry.env_kwargs("mp3-bb", config)
    with pytest.raises(ValueError, match="unknown algorithm 'nope'; allowed: mp3, mp3-bb, .*, cmore, "):
        algorithm_catalog.env_kwargs("nope", config)


def test_train_rerun_sets_an_unreadable_newest_checkpoint_aside_and_continues_from_the_one_before(tmp_path, capsys):
    """``mp3rl train`` run again (platform/train.py): the newest checkpoint cut in half is set aside with a message
    naming it, and the trial continues from the previous one (as a Tune retry does), not from nothing."""
    from types import SimpleNamespace

    from mp3rl.platform.train import _continue_from_checkpoint

    for it in (2, 4):
        checkpoints.write_state(tmp_path / checkpoints.folder_name(it), _state(it))
    newest = tmp_path / checkpoints.folder_name(4) / checkpoints.STATE_FILE
    newest.write_bytes(newest.read_bytes()[: newest.stat().st_size // 2])

    loaded = []
    session = SimpleNamespace(
        already_finished=False,
        trial=SimpleNamespace(trial_id="t0000", run_name="run"),
        tracker=SimpleNamespace(run_id="r"),
        load=loaded.append,
        env_steps=40,
    )
    kept = _continue_from_checkpoint(session, tmp_path, "sweep")
    assert loaded == [tmp_path / "checkpoint_000002"]
    assert kept == [tmp_path / "checkpoint_000002"]
    assert (tmp_path / "checkpoint_000004" / "trial_state.pt.unreadable").is_file()
    err = capsys.readouterr().err
    assert "checkpoint_000004/trial_state.pt is unreadable, truncated or not a checkpoint" in err
    assert "set aside, trying the checkpoint before it" in err


def test_every_algorithms_state_reads_back_and_a_pickle_naming_code_is_refused(tmp_path):
    """Checkpoints are read with torch.load(weights_only=True) plus numpy's types: the state of each of the ten
    methods (built on PointReach) comes back equal; a file whose pickle would call os.system on loading is refused
    with a CheckpointError naming the function, and the function never runs."""
    import os

    import numpy as np

    from mp3rl.algorithms import registry

    for name in registry.ALGORITHMS:
        algorithm = algorithm_catalog.resolve(name, "mp3rl/PointReach-v0").build(0)
        state = algorithm.state_dict()
        assert same_state(algorithm.checkpoint_state_dict(), state), name  # views, where it has them, of the same
        folder = tmp_path / name
        checkpoints.write_state(folder, {**_state(1), "loop": {"algorithm": state}})
        back = checkpoints.read_checkpoint(folder)["loop"]["algorithm"]
        assert same_state(back, state), name
    # numpy scalars and an empty array (a replay buffer before its first sample) are allowed too
    extra = {"scalar": np.float64(1.5), "count": np.int64(3), "empty": np.zeros((0, 4), np.float32)}
    checkpoints.write_state(tmp_path / "extra", {**_state(1), "loop": extra})
    back = checkpoints.read_checkpoint(tmp_path / "extra")["loop"]
    assert same_state(back, extra) and type(back["scalar"]) is np.float64 and back["empty"].shape == (0, 4)

    marker = tmp_path / "ran"

    class RunsCode:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    torch.save({**_state(1), "loop": RunsCode()}, tmp_path / checkpoints.STATE_FILE)
    with pytest.raises(checkpoints.CheckpointError, match=r"names (posix|os)\.system.*refused without loading it"):
        checkpoints.read_checkpoint(tmp_path)
    assert not marker.exists()


def test_large_arrays_come_back_as_the_same_numpy_arrays(tmp_path):
    """Large numpy arrays are written as tensor storages (fast) and read back as numpy arrays of the same dtype,
    shape and bytes, writable; tensors stay tensors, small arrays and odd dtypes go through as they are."""
    import numpy as np

    rng = np.random.default_rng(0)
    read_only = rng.standard_normal(50_000)
    read_only.flags.writeable = False  # as Ray hands arrays over
    loop = {
        "buffer": {"obs": rng.standard_normal((40_000, 7), dtype=np.float32), "done": np.zeros(70_000, bool)},
        "strided": np.arange(200_000.0).reshape(400, 500)[:, ::3],
        "uint64": np.arange(30_000, dtype=np.uint64),
        "read_only": read_only,
        "long_double": np.ones(10_000, np.longdouble),
        "small": np.ones(3),
        "tensor": torch.arange(100_000.0),
        "nested": [(np.full(20_000, np.nan), "x")],
    }
    checkpoints.write_state(tmp_path, {**_state(1), "loop": loop})
    back = checkpoints.read_checkpoint(tmp_path)["loop"]
    assert same_state(back, loop)
    assert back["buffer"]["obs"].tobytes() == loop["buffer"]["obs"].tobytes()
    assert back["buffer"]["obs"].flags.writeable and back["read_only"].flags.writeable
    assert isinstance(back["tensor"], torch.Tensor)


def test_a_learner_state_file_is_read_in_its_place_and_its_absence_refused(tmp_path):
    import numpy as np

    learner = {"buffer": np.arange(100_000.0), "step": 7}
    checkpoints.write_file(tmp_path / checkpoints.LEARNER_STATE_FILE, learner)
    referring = {**_state(1), "loop": {"algorithm": checkpoints.file_reference(checkpoints.LEARNER_STATE_FILE)}}
    checkpoints.write_state(tmp_path, referring)
    assert same_state(checkpoints.read_checkpoint(tmp_path)["loop"]["algorithm"], learner)
    (tmp_path / checkpoints.LEARNER_STATE_FILE).unlink()
    with pytest.raises(checkpoints.CheckpointError, match="refers to learner_state.pt, which is not beside it"):
        checkpoints.read_checkpoint(tmp_path)
    checkpoints.write_state(tmp_path, {**_state(1), "loop": {"algorithm": checkpoints.file_reference("../x.pt")}})
    with pytest.raises(checkpoints.CheckpointError, match="not a file beside it"):
        checkpoints.read_checkpoint(tmp_path)
