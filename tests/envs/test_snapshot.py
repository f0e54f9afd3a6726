"""envs.snapshot on its own: what is captured and restored, and that a snapshot is plain data."""

from __future__ import annotations

import random

import numpy as np
import pytest
import torch

from mp3rl.envs.snapshot import SnapshotError, capture, restore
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
