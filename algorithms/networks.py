"""Networks shared by every method: MLPs, the Gaussian policy (diagonal or full Cholesky covariance, contextual or
state-independent) and its distribution helpers, value and Q critics.

Scale convention (the same as :mod:`mp3rl.algorithms.projections`): for a diagonal covariance ``scale`` is the
standard deviation ``[..., d]``; for a full covariance it is the lower-triangular Cholesky factor ``[..., d, d]``
(Sigma = L L^T).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
import torch
from torch import nn

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}
COVARIANCE_TYPES = ("diag", "full")


def mlp(in_dim: int, hidden: Sequence[int], out_dim: int, activation: str, out_gain: float = 1.0) -> nn.Sequential:
    """``in_dim -> hidden... -> out_dim`` with ``activation`` between layers (none after the last).

    Hidden layers use orthogonal init with gain sqrt(2) and zero bias (PPO's standard); the output layer uses
    ``out_gain`` (small values make the initial output nearly independent of the input).
    """
    if activation not in ACTIVATIONS:
        raise ValueError(f"activation {activation!r} unknown; allowed: {sorted(ACTIVATIONS)}")
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden:
        linear = nn.Linear(last, width)
        nn.init.orthogonal_(linear.weight, math.sqrt(2.0))
        nn.init.zeros_(linear.bias)
        layers += [linear, ACTIVATIONS[activation]()]
        last = width
    out = nn.Linear(last, out_dim)
    nn.init.orthogonal_(out.weight, out_gain)
    nn.init.zeros_(out.bias)
    layers.append(out)
    return nn.Sequential(*layers)


def inverse_softplus(x: float) -> float:
    """y with softplus(y) = x (x > 0)."""
    return x + math.log(-math.expm1(-x))


class GaussianPolicyNet(nn.Module):
    """pi(a | s) = N(mu(s), Sigma(s)) with an MLP mean ``mean_net`` (output gain 0.01: initial mean near 0).

    Args:
        obs_dim, act_dim: input / output sizes.
        hidden: hidden layer widths of the mean network (and of the std network when contextual).
        activation: ``"tanh"``, ``"relu"`` or ``"elu"``.
        covariance: ``"diag"`` (independent stds) or ``"full"`` (Cholesky factor with learned off-diagonals).
        contextual_std: the covariance is predicted from the observation by a separate MLP ``std_net`` (own hidden
            layers of the same widths, no layers shared with ``mean_net``; its output layer starts at zero weights
            so the initial std is ``init_std`` at every state) instead of a state-independent parameter.
        init_std: initial standard deviation of every action dimension (at every state).
        min_std: lower bound of every std / Cholesky diagonal entry, std = min_std + softplus(raw).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int],
        activation: str = "tanh",
        covariance: Literal["diag", "full"] = "diag",
        contextual_std: bool = False,
        init_std: float = 1.0,
        min_std: float = 1e-4,
    ) -> None:
        super().__init__()
        if covariance not in COVARIANCE_TYPES:
            raise ValueError(f"covariance {covariance!r} unknown; allowed: {list(COVARIANCE_TYPES)}")
        if not init_std > min_std >= 0.0:
            raise ValueError(f"need init_std > min_std >= 0, got init_std={init_std}, min_std={min_std}")
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.full = covariance == "full"
        self.contextual_std = contextual_std
        self.min_std = min_std
        self.mean_net = mlp(obs_dim, hidden, act_dim, activation, out_gain=0.01)
        num_tril = act_dim * (act_dim - 1) // 2 if self.full else 0
        self._tril_index = torch.tril_indices(act_dim, act_dim, offset=-1)
        raw_std0 = inverse_softplus(init_std - min_std)
        if contextual_std:
            self.std_net = mlp(obs_dim, hidden, act_dim + num_tril, activation, out_gain=0.01)
            with torch.no_grad():  # zero output weights: the initial std is init_std at every state
                self.std_net[-1].weight.zero_()
                self.std_net[-1].bias[:act_dim] = raw_std0
        else:
            self.raw_std = nn.Parameter(torch.full((act_dim,), raw_std0))
            self.raw_tril = nn.Parameter(torch.zeros(num_tril))

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``obs [B, obs_dim]`` (normalised) -> ``mean [B, d]`` and ``scale`` (``[B, d]`` std or ``[B, d, d]``)."""
        mean = self.mean_net(obs)
        batch = obs.shape[:-1]
        if self.contextual_std:
            raw = self.std_net(obs)
            raw_std, raw_tril = raw[..., : self.act_dim], raw[..., self.act_dim :]
        else:
            raw_std = self.raw_std.expand(*batch, self.act_dim)
            raw_tril = self.raw_tril.expand(*batch, self.raw_tril.shape[0])
        std = self.min_std + nn.functional.softplus(raw_std)
        if not self.full:
            return mean, std
        lower = std.new_zeros(*batch, self.act_dim, self.act_dim)
        lower[..., self._tril_index[0], self._tril_index[1]] = raw_tril
        return mean, lower + torch.diag_embed(std)

    @torch.no_grad()
    def set_shared_scale(self, scale: torch.Tensor) -> None:
        """Install a state-independent scale (std ``[d]`` or Cholesky factor ``[d, d]``) in the shared parameters,
        so that ``forward`` returns exactly it (up to the min_std floor)."""
        if self.contextual_std:
            raise ValueError("set_shared_scale needs a state-independent covariance (contextual_std=False)")
        diag = torch.diagonal(scale) if self.full else scale
        excess = (diag - self.min_std).clamp_min(1e-12)
        self.raw_std.copy_(excess + torch.log(-torch.expm1(-excess)))  # inverse softplus
        if self.full:
            self.raw_tril.copy_(scale[self._tril_index[0], self._tril_index[1]])


def covariance_of(scale: torch.Tensor, full: bool) -> torch.Tensor:
    """Sigma ``[..., d, d]`` from a std ``[..., d]`` or a Cholesky factor ``[..., d, d]``."""
    return scale @ scale.transpose(-1, -2) if full else torch.diag_embed(scale**2)


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, scale: torch.Tensor, full: bool) -> torch.Tensor:
    """log N(x | mean, Sigma) ``[...]`` for ``x, mean [..., d]``."""
    d = mean.shape[-1]
    diff = x - mean
    if full:
        z = torch.linalg.solve_triangular(scale, diff.unsqueeze(-1), upper=False).squeeze(-1)
        log_det_half = torch.log(torch.diagonal(scale, dim1=-2, dim2=-1)).sum(-1)
    else:
        z = diff / scale
        log_det_half = torch.log(scale).sum(-1)
    return -0.5 * (z**2).sum(-1) - log_det_half - 0.5 * d * math.log(2.0 * math.pi)


def gaussian_entropy(scale: torch.Tensor, full: bool) -> torch.Tensor:
    """Differential entropy ``[...]`` in nats."""
    diag = torch.diagonal(scale, dim1=-2, dim2=-1) if full else scale
    d = diag.shape[-1]
    return torch.log(diag).sum(-1) + 0.5 * d * (1.0 + math.log(2.0 * math.pi))


def gaussian_sample(mean: torch.Tensor, scale: torch.Tensor, full: bool, noise: torch.Tensor) -> torch.Tensor:
    """mean + L eps for standard-normal ``noise [..., d]``."""
    if full:
        return mean + (scale @ noise.unsqueeze(-1)).squeeze(-1)
    return mean + scale * noise


class ValueNet(nn.Module):
    """V(s): MLP ``[B, obs_dim] -> [B]``."""

    def __init__(self, obs_dim: int, hidden: Sequence[int], activation: str = "tanh") -> None:
        super().__init__()
        self.net = mlp(obs_dim, hidden, 1, activation, out_gain=1.0)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs).squeeze(-1)


class QNet(nn.Module):
    """Q(s, a): MLP on the concatenation ``[B, obs_dim + act_dim] -> [B]``."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int], activation: str = "relu") -> None:
        super().__init__()
        self.net = mlp(obs_dim + act_dim, hidden, 1, activation, out_gain=1.0)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=-1)).squeeze(-1)


# ------------------------------------------------------------------------------------ numpy actor-side inference
#
# The rollout workers evaluate the tiny policy MLPs once per env step on a batch of M observations; torch's per-call
# overhead (module dispatch, tensor wrapping) costs more than the arithmetic there. The actors therefore copy the
# weights once per ``load_weights`` into float64 numpy arrays and evaluate the same function as the torch modules:
# same layers, same activations, softplus with torch's threshold, the same Gaussian formulas. float64 makes the
# result the exact value of the float32 weights' function up to float64 rounding (torch's float32 forward agrees to
# float32 rounding, ~1e-7 relative).

_SOFTPLUS_THRESHOLD = 20.0  # torch.nn.functional.softplus(x) = x above it (beta = 1)
_LOG_2PI = math.log(2.0 * math.pi)


def np_softplus(x):
    """torch's softplus (beta 1, threshold 20) on a float64 array: log(1 + e^x), and x itself where x > 20."""
    return np.where(x > _SOFTPLUS_THRESHOLD, x, np.log1p(np.exp(np.minimum(x, _SOFTPLUS_THRESHOLD))))


def _np_tanh(h):
    return np.tanh(h, out=h)


def _np_relu(h):
    return np.maximum(h, 0.0, out=h)


class _NpELU:
    """ELU with torch's ``alpha`` (a class, not a closure: the actors are pickled to the rollout workers)."""

    def __init__(self, alpha: float) -> None:
        self.alpha = alpha

    def __call__(self, h):
        return np.where(h > 0.0, h, self.alpha * np.expm1(np.minimum(h, 0.0)))


def _np_activation(module: nn.Module):
    if isinstance(module, nn.Tanh):
        return _np_tanh
    if isinstance(module, nn.ReLU):
        return _np_relu
    if isinstance(module, nn.ELU):
        return _NpELU(float(module.alpha))
    raise ValueError(f"no numpy form of activation {type(module).__name__}; known: Tanh, ReLU, ELU")


class NumpyMLP:
    """Float64 numpy copy of an :func:`mlp` (``nn.Sequential`` of ``Linear`` and activation modules).

    ``__call__(x [B, in_dim]) -> [B, out_dim]`` float64; the copy does not follow later changes of the module.
    """

    def __init__(self, seq: nn.Sequential) -> None:
        self.layers: list = []  # (W^T [in, out], b [out], activation or None)
        for module in seq:
            if isinstance(module, nn.Linear):
                w = module.weight.detach().to(torch.float64).numpy().T.copy()
                b = module.bias.detach().to(torch.float64).numpy().copy()
                self.layers.append([w, b, None])
            elif self.layers and self.layers[-1][2] is None:
                self.layers[-1][2] = _np_activation(module)
            else:
                raise ValueError(f"unexpected module {type(module).__name__} in an mlp")

    def __call__(self, x):
        h = x
        for w, b, act in self.layers:
            h = h @ w
            h += b
            if act is not None:
                h = act(h)
        return h


class NumpyGaussianPolicy:
    """Float64 numpy snapshot of a :class:`GaussianPolicyNet`: ``forward``, ``log_prob``, ``sample`` in numpy.

    The same functions as ``GaussianPolicyNet.forward``, :func:`gaussian_log_prob` and :func:`gaussian_sample`. A
    state-independent covariance is evaluated once at construction (std ``[d]`` or Cholesky factor ``[d, d]`` and
    its inverse); ``scale`` is then returned unbatched and broadcasts against ``[B, d]``.
    """

    def __init__(self, net: GaussianPolicyNet) -> None:
        self.full, self.act_dim, self.min_std = net.full, net.act_dim, net.min_std
        self.contextual_std = net.contextual_std
        self.mean_net = NumpyMLP(net.mean_net)
        d = self.act_dim
        self._tril = tuple(i.numpy() for i in net._tril_index)
        if self.contextual_std:
            self.std_net = NumpyMLP(net.std_net)
            self.shared_scale = None
        else:
            raw_std = net.raw_std.detach().to(torch.float64).numpy()
            std = self.min_std + np_softplus(raw_std)
            if self.full:
                lower = np.zeros((d, d))
                lower[self._tril] = net.raw_tril.detach().to(torch.float64).numpy()
                self.shared_scale = lower + np.diag(std)
                # row j of the identity solved is column j of L^-1, so this is L^-T: z = (x - mu) L^-T per call
                self._shared_inv_t = self._solve_lower(self.shared_scale, np.eye(d))
                self._shared_log_det_half = float(np.log(std).sum())
            else:
                self.shared_scale = std
                self._shared_log_det_half = float(np.log(std).sum())

    def forward(self, obs):
        """``obs [B, obs_dim]`` (normalised) -> ``mean [B, d]``, ``scale`` (std or Cholesky; ``[d]``/``[d, d]`` when
        state-independent, else ``[B, d]``/``[B, d, d]``), float64."""
        mean = self.mean_net(obs)
        if self.shared_scale is not None:
            return mean, self.shared_scale
        raw = self.std_net(obs)
        d = self.act_dim
        std = self.min_std + np_softplus(raw[:, :d])
        if not self.full:
            return mean, std
        lower = np.zeros((obs.shape[0], d, d))
        lower[:, self._tril[0], self._tril[1]] = raw[:, d:]
        idx = np.arange(d)
        lower[:, idx, idx] = std
        return mean, lower

    @staticmethod
    def _solve_lower(lower, rhs):
        """Forward substitution: z ``[..., d]`` with ``L z = rhs`` for lower-triangular ``L [..., d, d]`` and
        ``rhs [..., d]`` (broadcast over the batch dimensions)."""
        z = np.zeros(np.broadcast_shapes(rhs.shape, lower.shape[:-1]))
        for i in range(lower.shape[-1]):
            z[..., i] = (rhs[..., i] - (lower[..., i, :i] * z[..., :i]).sum(-1)) / lower[..., i, i]
        return z

    def log_prob(self, x, mean, scale):
        """log N(x | mean, Sigma) ``[B]`` for ``x, mean [B, d]`` and ``scale`` from :meth:`forward`."""
        diff = x - mean
        if self.shared_scale is not None:
            log_det_half = self._shared_log_det_half
            z = diff @ self._shared_inv_t if self.full else diff / scale
        elif self.full:
            z = self._solve_lower(scale, diff)
            log_det_half = np.log(np.diagonal(scale, axis1=-2, axis2=-1)).sum(-1)
        else:
            z = diff / scale
            log_det_half = np.log(scale).sum(-1)
        return -0.5 * (z * z).sum(-1) - log_det_half - 0.5 * self.act_dim * _LOG_2PI

    def sample(self, mean, scale, noise):
        """mean + L eps for standard-normal ``noise [B, d]``."""
        if not self.full:
            return mean + scale * noise
        if scale.ndim == 2:
            return mean + noise @ scale.T
        return mean + (scale @ noise[..., None])[..., 0]
