"""Entropy control of the TRPL paper: a lower bound on the projected policy's entropy, lowered over training.

The schedule gives the bound beta(step): linear, beta = H0 + (H_target - H0) step / total_steps, or exponential,
beta = (H0 - H_target) temperature^(10 step / total_steps) + H_target (the authors' two schedules). H0 is the
entropy of the first old policy the projection sees unless given. The inequality projection scales the scale of
every state whose entropy is below beta by alpha = exp((beta - H) / d), which raises its entropy to exactly beta
(entropy changes by d log alpha).
"""

from __future__ import annotations

import math

import torch

from .gaussian import entropy

ENTROPY_SCHEDULE_KINDS = ("linear", "exp")


class EntropySchedule:
    """Entropy lower bound over training steps.

    Args:
        kind: "linear" or "exp".
        target: final entropy bound H_target, nats.
        total_steps: steps (the unit the caller passes to ``__call__``, e.g. env steps or iterations) over which
            the bound goes from the initial entropy to the target.
        temperature: decay base of the "exp" schedule, in (0, 1).
        initial: initial entropy H0; ``None`` takes the mean entropy of the first old policy projected.
    """

    def __init__(
        self, kind: str, target: float, total_steps: int, temperature: float = 0.5, initial: float | None = None
    ):
        if kind not in ENTROPY_SCHEDULE_KINDS:
            raise ValueError(f"entropy_schedule kind must be one of {ENTROPY_SCHEDULE_KINDS}, got {kind!r}")
        if int(total_steps) <= 0:
            raise ValueError(f"entropy_schedule total_steps must be > 0, got {total_steps}")
        if kind == "exp" and not 0.0 < temperature < 1.0:
            raise ValueError(f"entropy_schedule temperature must be in (0, 1), got {temperature}")
        if not math.isfinite(float(target)):
            raise ValueError(f"entropy_schedule target must be finite, got {target}")
        self.kind = kind
        self.target = float(target)
        self.total_steps = int(total_steps)
        self.temperature = float(temperature)
        self.initial = None if initial is None else float(initial)

    def set_initial(self, value: float) -> None:
        """Fix H0 once (later calls are ignored)."""
        if self.initial is None:
            self.initial = float(value)

    def __call__(self, step: int) -> float:
        """Entropy bound beta at ``step`` (clipped to the end of the schedule)."""
        if self.initial is None:
            raise RuntimeError("EntropySchedule: initial entropy unknown; pass initial= or call set_initial()")
        progress = min(max(float(step), 0.0), self.total_steps) / self.total_steps
        if self.kind == "linear":
            return self.initial + (self.target - self.initial) * progress
        return (self.initial - self.target) * self.temperature ** (10.0 * progress) + self.target


def project_entropy(scale: torch.Tensor, beta: float | torch.Tensor, diag: bool) -> torch.Tensor:
    """Entropy inequality projection: scale states with entropy < ``beta`` up to entropy ``beta``; others unchanged.

    Args: ``scale`` Cholesky ``[..., d, d]`` or std ``[..., d]``; ``beta`` scalar or ``[...]``, nats.
    Returns: scale of the same shape; differentiable.
    """
    d = scale.shape[-1]
    ent = entropy(scale, diag)
    beta = torch.as_tensor(beta, dtype=scale.dtype, device=scale.device)
    active = ent < beta
    alpha = torch.exp(torch.where(active, beta - ent, torch.zeros_like(ent)) / d)
    alpha = alpha.unsqueeze(-1) if diag else alpha[..., None, None]
    mask = active.unsqueeze(-1) if diag else active[..., None, None]
    return torch.where(mask, scale * alpha, scale)
