"""One code path for numpy and torch arrays.

The primitives are written once against the small set of operations below. The env side calls them with numpy
arrays (no torch per-op overhead at batch 1); the training side may call them with torch tensors, and then every
operation stays a torch operation, so gradients flow (the NDP baseline backpropagates through a DMP / ProDMP).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

Array = Any  # np.ndarray | torch.Tensor
try:  # the clip ufunc itself (np.clip's Python wrapper costs more than clipping a few entries)
    from numpy._core.umath import clip as _clip_ufunc  # type: ignore[attr-defined]  # numpy's stubs omit this ufunc
except ImportError:  # pragma: no cover - numpy < 2
    from numpy.core.umath import clip as _clip_ufunc  # type: ignore[no-redef]  # same ufunc, numpy < 2 location


def is_torch(*arrays: Any) -> bool:
    """True if any of ``arrays`` is a torch tensor (then the whole computation runs in torch)."""
    return any(isinstance(a, torch.Tensor) for a in arrays)


def namespace(*arrays: Any):
    """``torch`` if any of ``arrays`` is a tensor, else ``numpy``."""
    return torch if is_torch(*arrays) else np


def as_array(x: Any, like_torch: bool, dtype: Any) -> Array:
    """``x`` as a numpy array or torch tensor of ``dtype`` (a numpy dtype; mapped for torch)."""
    if like_torch:
        tdtype = torch_dtype(dtype)
        if isinstance(x, torch.Tensor):
            return x if x.dtype == tdtype else x.to(tdtype)
        x = np.asarray(x)
        if not x.flags.writeable:  # torch cannot share read-only memory (the cached basis tables): copy
            return torch.tensor(x, dtype=tdtype)
        return torch.as_tensor(x, dtype=tdtype)
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=dtype)


def torch_dtype(dtype: Any) -> torch.dtype:
    """The torch dtype of a numpy dtype (float32 / float64)."""
    if isinstance(dtype, torch.dtype):
        return dtype
    return {np.dtype(np.float32): torch.float32, np.dtype(np.float64): torch.float64}[np.dtype(dtype)]


def numpy_dtype(dtype: Any) -> np.dtype:
    """The numpy dtype of a numpy or torch float dtype."""
    if isinstance(dtype, torch.dtype):
        table: dict[torch.dtype, np.dtype] = {torch.float32: np.dtype(np.float32), torch.float64: np.dtype(np.float64)}
        return table[dtype]
    d = np.dtype(dtype)
    if d not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise ValueError(f"dtype must be float32 or float64, got {d}")
    return d


def clip_min(x: Array, low: float) -> Array:
    """Elementwise max(x, low)."""
    return x.clamp(min=low) if isinstance(x, torch.Tensor) else np.maximum(x, low)


def clip(x: Array, low: float, high: float) -> Array:
    """Elementwise min(max(x, low), high)."""
    return x.clamp(low, high) if isinstance(x, torch.Tensor) else np.clip(x, low, high)


def floor_index(x: Array, high: int) -> Array:
    """floor(x) as integer indices clipped to [0, high]."""
    if isinstance(x, torch.Tensor):
        return x.detach().floor().long().clamp(0, high)
    return _clip_ufunc(np.floor(x).astype(np.intp), 0, high)


def table(values: np.ndarray, like_torch: bool, dtype: Any, cache: dict) -> Array:
    """``values`` (a pre-computed numpy table) in the requested backend and dtype, converted once and cached."""
    key = (id(values), like_torch, np.dtype(numpy_dtype(dtype)).str)
    out = cache.get(key)
    if out is None:
        out = as_array(values, like_torch, numpy_dtype(dtype))
        cache[key] = out
    return out
