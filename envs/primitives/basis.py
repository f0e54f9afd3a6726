"""Normalised radial basis functions over the phase, optionally zero-padded (ProMP "number of zero basis").

Centre placement and bandwidths follow MP_PyTorch 0.1.4 (the paper does not specify them): ``num_basis`` centres
equally spaced in scaled time over [-o d, 1 + o d] with o = ``num_basis_outside`` and d = 1 / (n - 2 o - 1),
mapped to the phase; bandwidth h_i = ``basis_bandwidth_factor`` / (c_{i+1} - c_i)^2 (the last gap uses one more
centre; with an exponential phase and exactly two basis functions it is doubled, as MP_PyTorch does).
phi_i(x) = exp(-h_i (x - c_i)^2 / 2), normalised b_i = phi_i / sum_j phi_j (a single basis is not normalised).

Zero padding adds ``num_basis_zero_start`` / ``num_basis_zero_goal`` basis functions at the start / end whose
weights are fixed to 0: they take part in the normalisation but return no column, so the trajectory is pinned
near the initial position at the start (and held at the end).
"""

from __future__ import annotations

import numpy as np

from mp3rl.envs.primitives._backend import Array, as_array, is_torch, namespace
from mp3rl.envs.primitives.phase import ExpDecayPhase, PhaseGenerator


class NormalizedRBFBasis:
    """Normalised RBF basis b(x(s)) as a function of scaled time s.

    Args:
        phase: phase generator x(s).
        num_basis: learned basis functions N (>= 0).
        basis_bandwidth_factor: width factor (larger = narrower).
        num_basis_outside: centres placed outside the phase range on each side.
        num_basis_zero_start / num_basis_zero_goal: zero-weight basis functions at the start / end.
    """

    def __init__(
        self,
        phase: PhaseGenerator,
        num_basis: int,
        basis_bandwidth_factor: float = 3.0,
        num_basis_outside: int = 0,
        num_basis_zero_start: int = 0,
        num_basis_zero_goal: int = 0,
    ):
        for name, value in (
            ("num_basis", num_basis),
            ("num_basis_outside", num_basis_outside),
            ("num_basis_zero_start", num_basis_zero_start),
            ("num_basis_zero_goal", num_basis_zero_goal),
        ):
            if int(value) != value or value < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
        if not basis_bandwidth_factor > 0:
            raise ValueError(f"basis_bandwidth_factor must be > 0, got {basis_bandwidth_factor}")
        self.phase = phase
        self.num_basis = int(num_basis)
        self.num_basis_zero_start = int(num_basis_zero_start)
        self.num_basis_zero_goal = int(num_basis_zero_goal)
        self.num_basis_outside = int(num_basis_outside)
        self.basis_bandwidth_factor = float(basis_bandwidth_factor)
        self.num_total = self.num_basis + self.num_basis_zero_start + self.num_basis_zero_goal
        self.centers, self.bandwidths = self._centers_and_bandwidths()
        self._cache: dict = {}

    def _centers_and_bandwidths(self) -> tuple[np.ndarray, np.ndarray]:
        n, o = self.num_total, self.num_basis_outside
        if n == 0:
            return np.zeros(0), np.zeros(0)
        if n == 1:
            return self.phase.unbounded_phase(np.array([0.5])), np.array([self.basis_bandwidth_factor])
        if n - 2 * o - 1 <= 0:
            raise ValueError(f"num_basis_outside={o} too large for {n} basis functions (need n - 2*outside > 1)")
        d = 1.0 / (n - 2 * o - 1)
        centers_s = np.linspace(-o * d, 1.0 + o * d, n)
        centers_s = np.append(centers_s, centers_s[-1] + (centers_s[1] - centers_s[0]))
        centers_p = self.phase.unbounded_phase(centers_s)
        gaps = np.diff(centers_p)
        if isinstance(self.phase, ExpDecayPhase) and n == 2:
            gaps[-1] *= 2.0
        return centers_p[:-1], self.basis_bandwidth_factor / gaps**2

    def _params(self, like: Array):
        torch_ = is_torch(like)
        dtype = like.dtype if not torch_ else like.dtype
        key = (torch_, str(dtype))
        got = self._cache.get(key)
        if got is None:
            from mp3rl.envs.primitives._backend import numpy_dtype

            nd = numpy_dtype(dtype)
            got = (as_array(self.centers, torch_, nd), as_array(self.bandwidths, torch_, nd))
            self._cache[key] = got
        return got

    def _all_basis_dx(self, x: Array, with_derivative: bool):
        """All n (padded included) basis values [..., n] at phases ``x`` [...], and d/dx if asked."""
        xp = namespace(x)
        centers, bandwidths = self._params(x)
        diff = x[..., None] - centers
        phi = xp.exp(-0.5 * bandwidths * diff**2)
        if self.num_total == 1:
            return phi, (-bandwidths * diff * phi if with_derivative else None)
        total = phi.sum(-1, keepdims=True) if not is_torch(x) else phi.sum(-1, keepdim=True)
        b = phi / total
        if not with_derivative:
            return b, None
        g = -bandwidths * diff
        mean_g = (b * g).sum(-1, keepdims=True) if not is_torch(x) else (b * g).sum(-1, keepdim=True)
        return b, b * (g - mean_g)

    def _learned(self, values: Array) -> Array:
        start = self.num_basis_zero_start
        return values[..., start : start + self.num_basis]

    def basis(self, s: Array) -> Array:
        """Learned basis columns at scaled times ``s`` [...] -> [..., num_basis]."""
        if self.num_total == 0:
            return s[..., None][..., :0]
        b, _ = self._all_basis_dx(self.phase.phase(s), False)
        return self._learned(b)

    def basis_and_derivative(self, s: Array) -> tuple[Array, Array]:
        """Basis [..., num_basis] and its derivative with respect to scaled time s, db/ds = db/dx dx/ds."""
        if self.num_total == 0:
            empty = s[..., None][..., :0]
            return empty, empty
        b, db_dx = self._all_basis_dx(self.phase.phase(s), True)
        return self._learned(b), self._learned(db_dx) * self.phase.phase_derivative(s)[..., None]
