"""Movement primitives (paper section 3.1, appendix B): phase generators, normalised RBF basis (optionally zero
padded), ProMP, DMP and ProDMP, batched over leading dimensions, numpy or torch, float32 or float64.

Typical use::

    mp = ProDMP(num_dof=7, num_basis=5, tau=1.0)
    pos, vel = mp.trajectory(params, times, init_time, init_pos, init_vel)   # [..., T, 7] each

The env side binds the env's time grid once and calls :meth:`~.base.MovementPrimitive.plan` (batch 1, numpy,
pre-computed basis at the segment's query times).
"""

from mp3rl.envs.primitives.base import MovementPrimitive
from mp3rl.envs.primitives.basis import NormalizedRBFBasis
from mp3rl.envs.primitives.dmp import DMP
from mp3rl.envs.primitives.factory import MP_TYPES, build_primitive
from mp3rl.envs.primitives.phase import ExpDecayPhase, LinearPhase, make_phase, scaled_time
from mp3rl.envs.primitives.prodmp import ProDMP
from mp3rl.envs.primitives.promp import ProMP

__all__ = [
    "DMP",
    "ExpDecayPhase",
    "LinearPhase",
    "MP_TYPES",
    "MovementPrimitive",
    "NormalizedRBFBasis",
    "ProDMP",
    "ProMP",
    "build_primitive",
    "make_phase",
    "scaled_time",
]
