"""The learners' Adam: ``torch.optim.Adam`` on its multi-tensor (``foreach``) path, kept there across checkpoints.

torch runs Adam on a CPU per parameter tensor by default (about seven tensor operations per tensor and step); the
``foreach`` path runs each of those operations once over all tensors of the optimiser. Both paths apply the same
element-wise operations in the same order (lerp, mul, addcmul, sqrt, div, add, addcdiv with the same scalars), so
the weights and the optimiser state are bit-identical (tests/algorithms/test_optim.py checks it on every network
shape the presets use). The fused CPU kernel (``fused=True``) is faster still but rounds differently, so it is not
used: every result would change.

A state dict stores the flag in its parameter groups, and ``load_state_dict`` takes the groups from the state
dict; :func:`load_adam_state` therefore sets the multi-tensor path again after loading a state written with the
per-tensor one (an older checkpoint), which changes no number.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch


def adam(
    params: Iterable[torch.nn.Parameter] | Iterable[torch.Tensor], lr: float, eps: float = 1e-8
) -> torch.optim.Adam:
    """``torch.optim.Adam(params, lr=lr, eps=eps)`` (betas 0.9, 0.999) on the multi-tensor path."""
    return torch.optim.Adam(params, lr=lr, eps=eps, foreach=True)


def load_adam_state(optimizer: torch.optim.Adam, state: dict[str, Any]) -> None:
    """``optimizer.load_state_dict(state)``, then the multi-tensor path on every parameter group."""
    optimizer.load_state_dict(state)
    for group in optimizer.param_groups:
        group["foreach"] = True


def zero_grad(params: Iterable[torch.Tensor]) -> None:
    """``optimizer.zero_grad()`` (``set_to_none=True``) for these parameters, without the optimiser's profiler
    context, which costs more than the loop itself for a small network."""
    for p in params:
        p.grad = None
