"""Phase generators x(s) of the scaled time s = (t - delay) / tau (paper appendix B; MP_PyTorch's design).

Scaled time s is 0 at the start time t0 = delay and 1 at t0 + tau. Before t0 it is clipped to 0 (the primitive
holds its initial state). The phase generators are functions of s only, so they work unchanged for a learned,
per-sample tau and delay; :func:`scaled_time` does the mapping from seconds.
"""

from __future__ import annotations

from mp3rl.envs.primitives._backend import Array, clip, clip_min, namespace


def scaled_time(times: Array, tau: Array, delay: Array) -> Array:
    """s = max((t - delay) / tau, 0).

    Args:
        times: [..., T] in s.
        tau: [...] or scalar, duration in s.
        delay: [...] or scalar, start time in s.
    Returns:
        [..., T] scaled time (dimensionless).
    """
    tau = tau[..., None] if getattr(tau, "ndim", 0) else tau
    delay = delay[..., None] if getattr(delay, "ndim", 0) else delay
    return clip_min((times - delay) / tau, 0.0)


class PhaseGenerator:
    """Base class: phase x(s) and its derivative dx/ds for s >= 0."""

    name = "base"

    def phase(self, s: Array) -> Array:
        """Phase at scaled times ``s`` (any shape)."""
        raise NotImplementedError

    def phase_derivative(self, s: Array) -> Array:
        """dx/ds at scaled times ``s`` (any shape)."""
        raise NotImplementedError

    def unbounded_phase(self, s: Array) -> Array:
        """Phase without clipping (used to place RBF centres outside [0, 1])."""
        raise NotImplementedError


class LinearPhase(PhaseGenerator):
    """x(s) = clip(s, 0, 1): the phase runs linearly from 0 to 1 over the duration tau, then stays at 1."""

    name = "linear"

    def phase(self, s: Array) -> Array:
        return clip(s, 0.0, 1.0)

    def phase_derivative(self, s: Array) -> Array:
        xp = namespace(s)
        return xp.where((s >= 0.0) & (s < 1.0), s * 0.0 + 1.0, s * 0.0)

    def unbounded_phase(self, s: Array) -> Array:
        return s


class ExpDecayPhase(PhaseGenerator):
    """x(s) = exp(-alpha_phase * s): the DMP canonical system tau dx/dt = -alpha_phase x (paper eq. 8)."""

    name = "exp"

    def __init__(self, alpha_phase: float = 3.0):
        if not alpha_phase > 0:
            raise ValueError(f"alpha_phase must be > 0, got {alpha_phase}")
        self.alpha_phase = float(alpha_phase)

    def phase(self, s: Array) -> Array:
        xp = namespace(s)
        return xp.exp(-self.alpha_phase * clip_min(s, 0.0))

    def phase_derivative(self, s: Array) -> Array:
        return -self.alpha_phase * self.phase(s)

    def unbounded_phase(self, s: Array) -> Array:
        xp = namespace(s)
        return xp.exp(-self.alpha_phase * s)


def make_phase(kind: str, alpha_phase: float = 3.0) -> PhaseGenerator:
    """``"exp"`` -> :class:`ExpDecayPhase`, ``"linear"`` -> :class:`LinearPhase`."""
    if kind == "exp":
        return ExpDecayPhase(alpha_phase)
    if kind == "linear":
        return LinearPhase()
    raise ValueError(f"phase: unknown phase generator {kind!r}; allowed: 'exp', 'linear'")
