"""envs.snapshot on its own: what is captured and restored, and that a snapshot is plain data."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from mp3rl.envs.snapshot import SnapshotError, capture, pack, restore, unpack
from mp3rl.platform import checkpoints


class Inner:
    def __init__(self):
        self.rng = np.random.default_rng(1)
        self.counts = {"a": 0}
        self.seen = {1, 2}
        self.buffer = np.zeros(4)
        self.view = self.buffer[1:3]  # a view: must keep aliasing after a restore


class Outer:
    snapshot_skip = frozenset({"scratch"})

    def __init__(self):
        self.inner = Inner()
        self.again = self.inner  # the same object twice: captured once
        self.py_rng = random.Random(3)
        self.torch_rng = torch.Generator().manual_seed(4)
        self.history = [1.0, (2, "x")]
        self.scratch = np.ones(3)


def _advance(o: Outer) -> list:
    o.inner.counts["a"] += 1
    o.inner.seen.add(len(o.inner.seen) + 1)
    o.inner.view += 1.0
    return [o.inner.rng.standard_normal(), o.py_rng.random(), torch.rand(1, generator=o.torch_rng).item()]


def test_a_restored_object_continues_exactly_and_views_keep_aliasing(tmp_path):
    original = Outer()
    _advance(original)
    snap = capture(original)
    # a snapshot is plain data: it goes through a checkpoint read with torch.load(weights_only=True)
    checkpoints.write_state(tmp_path, {"loop": {"s": snap}, "run_id": "r", "trial": {}, "last_metrics": {}})
    snap = checkpoints.read_checkpoint(tmp_path)["loop"]["s"]
    expected = [_advance(original) for _ in range(3)]

    copy = Outer()
    restore(copy, snap)
    assert copy.again is copy.inner
    assert [_advance(copy) for _ in range(3)] == expected
    assert copy.inner.counts == original.inner.counts and copy.inner.seen == original.inner.seen
    assert np.shares_memory(copy.inner.view, copy.inner.buffer)
    np.testing.assert_array_equal(copy.inner.buffer, original.inner.buffer)
    assert copy.history == [1.0, (2, "x")]


def test_skipped_attributes_are_left_alone_and_a_mismatch_is_refused():
    original = Outer()
    original.scratch[:] = 7.0
    copy = Outer()
    restore(copy, capture(original))
    np.testing.assert_array_equal(copy.scratch, np.ones(3))  # snapshot_skip: not captured, not restored
    broken = Outer()
    broken.inner = None
    with pytest.raises(SnapshotError, match=r"\.inner"):
        restore(broken, capture(original))


def _leaves(node, path=""):
    """(path, leaf) pairs of a plain-data tree, in order."""
    if isinstance(node, dict):
        return [x for k, v in node.items() for x in _leaves(v, f"{path}.{k}")]
    if isinstance(node, (list, tuple)):
        return [(f"{path}:{type(node).__name__}", len(node))] + [
            x for i, v in enumerate(node) for x in _leaves(v, f"{path}[{i}]")
        ]
    return [(path, node)]


def test_packing_gives_every_array_back_bit_for_bit_through_a_checkpoint(tmp_path):
    import gymnasium as gym

    import mp3rl.envs  # noqa: F401  (registers the tasks)

    env = gym.make("mp3rl/BoxPushingDense-v0")
    env.reset(seed=3)
    env.step(env.action_space.sample())
    odd = {
        "empty": np.zeros((0, 3)),
        "scalar": np.array(2.5),
        "strided": np.arange(20.0).reshape(4, 5)[:, ::2],  # not contiguous
        "fortran": np.asfortranarray(np.arange(6, dtype=np.int32).reshape(2, 3)),
        "flags": np.array([True, False, True]),
        "complex": np.array([1 + 2j], np.complex64),
        "big_endian": np.arange(3, dtype=">f8"),
        "tensor": torch.arange(4.0),
        "nan": np.array([np.nan, -0.0, np.inf]),
    }
    tree = {"env": capture(env), "odd": odd, "kept": (1, "x", None, 2 + 1j, {3, 4}), "scalar": np.float32(0.1)}
    packed = pack(tree)
    assert isinstance(packed["tree"], bytes)  # the slots and builtin values left are pickled into one bytes object
    checkpoints.write_state(tmp_path, {"loop": {"s": packed}, "run_id": "r", "trial": {}, "last_metrics": {}})
    back = unpack(checkpoints.read_checkpoint(tmp_path)["loop"]["s"])  # torch.load(weights_only=True) on the way
    before, after = _leaves(tree), _leaves(back)
    assert [p for p, _ in before] == [p for p, _ in after]
    n_arrays = 0
    for (path, a), (_, b) in zip(before, after):
        if isinstance(a, np.ndarray):
            n_arrays += 1
            assert isinstance(b, np.ndarray) and b.dtype == a.dtype and b.shape == a.shape, path
            assert b.tobytes() == a.tobytes(), path  # bytes, not values: -0.0 and NaN payloads included
            assert b.flags.writeable, path
        elif isinstance(a, torch.Tensor):
            assert torch.equal(a, b), path
        elif isinstance(a, np.generic):
            assert type(b) is type(a) and b.tobytes() == a.tobytes(), path
        else:
            assert type(a) is type(b) and (a == b or a != a), path
    assert n_arrays > 100  # the env's MjData / MjModel fields went through the buffer
    env.close()


def test_unpacked_arrays_are_independent_copies():
    tree = {"a": np.zeros(3), "b": np.ones(2)}
    back = unpack(pack(tree))
    back["a"][0] = 5.0
    assert back["b"].tolist() == [1.0, 1.0] and tree["a"][0] == 0.0
    with pytest.raises(SnapshotError, match="not a packed snapshot"):
        unpack(tree)


def test_a_packed_tree_that_names_a_global_is_refused_without_running_it(tmp_path):
    import os
    import pickle

    marker = tmp_path / "ran"

    class RunsCode:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    packed = pack({"a": np.zeros(2)})
    packed["tree"] = pickle.dumps({"a": RunsCode()})
    with pytest.raises(SnapshotError, match=r"names (posix|os)\.system.*refused"):
        unpack(packed)
    assert not marker.exists()
    # a tree holding an object that is not plain data is kept as it is (and goes through torch.save's checks)
    kept = pack({"a": np.zeros(2), "b": Inner()})
    assert isinstance(kept["tree"], dict)
