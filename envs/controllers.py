"""Tracking controllers f(q_d, q) -> env action (paper section 3.2, Figure 1).

Every controller can be called per env step as ``controller(des_pos, des_vel, pos, vel)`` with [num_dof] numpy
arrays. The segment wrapper uses the equivalent two-phase form: ``prepare(des_pos, des_vel)`` once per segment
([L, num_dof] desired states; the desired-state part is computed for the whole segment at once), then
``step(i, pos, vel)`` per env step (``step_clipped(i, pos, vel, low, high, out)``: the same, clipped to the
action bounds into ``out``, one call per step). Both write the action into a pre-allocated buffer (no per-step
allocation); the returned array is that buffer, valid until the next call. Gains per task come from the task's
``mp_defaults``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mp3rl.envs.mp_config import ControllerConfig

try:  # the clip ufunc itself: np.clip's Python wrapper costs several times the clipping of a few entries
    from numpy._core.umath import clip as clip_into  # clip_into(x, low, high, out): the envs' per-step clip
except ImportError:  # pragma: no cover - numpy < 2
    from numpy.core.umath import clip as clip_into
_multiply, _subtract = np.multiply, np.subtract  # module-level names: one lookup each in the per-step calls

CONTROLLER_TYPES = ("pd", "position", "velocity", "metaworld")


def _gains(name: str, value: float | list[float], num_dof: int) -> np.ndarray:
    g = np.asarray(value, dtype=np.float64)
    if g.ndim == 0:
        return np.full(num_dof, float(g))
    if g.shape != (num_dof,):
        raise ValueError(f"controller.{name}: need a scalar or {num_dof} values (one per DoF), got {g.shape}")
    return g.copy()


class PDController:
    """Torque = p (q_d - q) + d (dq_d - dq) [+ bias()].

    Args:
        p_gains / d_gains: scalar or [num_dof] (N m / rad, N m s / rad or N / m, N s / m).
        num_dof: controlled DoF.
        bias: optional callable returning [num_dof] torques added every step, e.g. gravity compensation
            (box pushing, paper D.2: "gravity compensation in each time step, that does not have to be learnt").

    Attributes:
        feedforward: p q_d + d dq_d of the prepared segment, ``[L, num_dof]`` (a view of a reused buffer).
        unit_p: all position gains are 1 (the product p q is then skipped: the same result bit for bit).
    """

    def __init__(
        self,
        p_gains: float | list[float],
        d_gains: float | list[float],
        num_dof: int,
        bias: Callable[[], np.ndarray] | None = None,
    ):
        self.p_gains = _gains("p_gains", p_gains, num_dof)
        self.d_gains = _gains("d_gains", d_gains, num_dof)
        # Fixed at construction (prepare caches tiled copies): read-only, so an in-place change fails loudly.
        self.p_gains.flags.writeable = self.d_gains.flags.writeable = False
        self.bias = bias
        # 1.0 * q == q exactly: unit position gains (the reacher's p = 1) skip that product, same result bit for bit.
        self.unit_p = bool(np.all(self.p_gains == 1.0))
        self._out = np.empty(num_dof)
        self._tmp = np.empty(num_dof)
        self.feedforward = np.empty((0, num_dof))
        # Segment buffers, grown to the longest segment: the feedforward, a scratch, and the gains tiled to [L, dof]
        # (a flat elementwise product runs several times faster than one broadcast over rows of num_dof entries).
        self._segment_rows = 0
        self._ff_buf = self._tmp_buf = self._p_tiled = self._d_tiled = np.empty((0, num_dof))

    def prepare(self, des_pos: np.ndarray, des_vel: np.ndarray) -> None:
        """Pre-compute p q_d + d dq_d for a segment ([L, num_dof] each), into a buffer reused across segments."""
        length = des_pos.shape[0]
        if self._segment_rows < length:
            num_dof = self.p_gains.shape[0]
            self._ff_buf, self._tmp_buf = np.empty((length, num_dof)), np.empty((length, num_dof))
            self._p_tiled, self._d_tiled = np.tile(self.p_gains, (length, 1)), np.tile(self.d_gains, (length, 1))
            self._segment_rows = length
        ff, tmp = self._ff_buf[:length], self._tmp_buf[:length]
        np.multiply(self._p_tiled[:length], des_pos, ff)
        np.multiply(self._d_tiled[:length], des_vel, tmp)
        ff += tmp
        self.feedforward = ff

    def step(self, i: int, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Torque at step ``i`` of the prepared segment: (p q_d + d dq_d)_i - p q - d dq [+ bias()]."""
        out, tmp = self._out, self._tmp
        np.multiply(self.p_gains, pos, tmp)  # positional out=: the keyword costs a measurable share of a 5-entry op
        np.subtract(self.feedforward[i], tmp, out)
        np.multiply(self.d_gains, vel, tmp)
        np.subtract(out, tmp, out)
        if self.bias is not None:
            out += self.bias()
        return out

    def step_clipped(
        self, i: int, pos: np.ndarray, vel: np.ndarray, low: np.ndarray, high: np.ndarray, out: np.ndarray
    ) -> np.ndarray:
        """``clip(step(i, pos, vel), low, high)`` written into ``out`` ([num_dof]); one call per env step."""
        tmp, torque = self._tmp, self._out
        if self.unit_p:
            _subtract(self.feedforward[i], pos, torque)
        else:
            _multiply(self.p_gains, pos, tmp)
            _subtract(self.feedforward[i], tmp, torque)
        _multiply(self.d_gains, vel, tmp)
        _subtract(torque, tmp, torque)
        if self.bias is not None:
            torque += self.bias()
        return clip_into(torque, low, high, out)

    def __call__(self, des_pos: np.ndarray, des_vel: np.ndarray, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        out, tmp = self._out, self._tmp
        np.subtract(des_pos, pos, out=out)
        out *= self.p_gains
        np.subtract(des_vel, vel, out=tmp)
        tmp *= self.d_gains
        out += tmp
        if self.bias is not None:
            out += self.bias()
        return out


class _DesiredPassThrough:
    """Base of controllers whose action is a desired quantity itself."""

    _use_velocity = False

    def prepare(self, des_pos: np.ndarray, des_vel: np.ndarray) -> None:
        self._segment = des_vel if self._use_velocity else des_pos

    def step(self, i: int, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        return self._segment[i]

    def step_clipped(self, i, pos, vel, low, high, out):
        """``clip(step(i, pos, vel), low, high)`` written into ``out``."""
        return clip_into(self._segment[i], low, high, out)


class PositionController(_DesiredPassThrough):
    """Action = q_d (the env's own position servo tracks it)."""

    def __init__(self, num_dof: int):
        self._out = np.empty(num_dof)

    def __call__(self, des_pos, des_vel, pos, vel):
        self._out[:] = des_pos
        return self._out


class VelocityController(_DesiredPassThrough):
    """Action = dq_d."""

    _use_velocity = True

    def __init__(self, num_dof: int):
        self._out = np.empty(num_dof)

    def __call__(self, des_pos, des_vel, pos, vel):
        self._out[:] = des_vel
        return self._out


class MetaWorldController:
    """Meta-World action = [gain (x_d - x) for the end-effector position (3), gripper command (1)].

    The MP's 4 DoF are the end-effector position and the gripper; ``pos`` is the measured [x, y, z, gripper]
    (its gripper entry is not used: the desired gripper value is sent as the command, as the authors' code does).
    """

    def __init__(self, gain: float = 1.0, num_dof: int = 4):
        if num_dof != 4:
            raise ValueError(f"controller.type='metaworld' needs 4 MP DoF (x, y, z, gripper), got {num_dof}")
        self.gain = float(gain)
        self._out = np.empty(4)

    def __call__(self, des_pos, des_vel, pos, vel):
        out = self._out
        np.subtract(des_pos[:3], pos[:3], out=out[:3])
        out[:3] *= self.gain
        out[3] = des_pos[3]
        return out

    def prepare(self, des_pos: np.ndarray, des_vel: np.ndarray) -> None:
        self._des_pos = des_pos

    def step(self, i: int, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
        return self(self._des_pos[i], None, pos, vel)

    def step_clipped(self, i, pos, vel, low, high, out):
        """``clip(step(i, pos, vel), low, high)`` written into ``out``."""
        return clip_into(self(self._des_pos[i], None, pos, vel), low, high, out)


def make_controller(config: ControllerConfig, num_dof: int, bias: Callable[[], np.ndarray] | None = None):
    """The controller of ``config`` for ``num_dof`` DoF; ``bias`` only applies to ``"pd"``."""
    kind = config.type
    if kind == "pd":
        return PDController(config.p_gains, config.d_gains, num_dof, bias)
    if kind == "position":
        return PositionController(num_dof)
    if kind == "velocity":
        return VelocityController(num_dof)
    if kind == "metaworld":
        return MetaWorldController(config.gain, num_dof)
    raise ValueError(f"controller.type: unknown {kind!r}; allowed: {CONTROLLER_TYPES}")
