"""Tracking controllers: the formulas, per-DoF gains, the bias callback, the Meta-World action, errors."""

import numpy as np
import pytest

from mp3rl.envs.controllers import (
    MetaWorldController,
    PDController,
    PositionController,
    VelocityController,
    make_controller,
)
from mp3rl.envs.mp_config import ControllerConfig

QD, DQD = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.0, -1.0])
Q, DQ = np.array([0.5, -1.0, 0.5]), np.array([0.1, 0.2, 0.0])


def test_pd_torque_with_per_dof_gains_and_bias():
    pd = PDController([10.0, 20.0, 30.0], 2.0, num_dof=3)
    np.testing.assert_allclose(pd(QD, DQD, Q, DQ), [10 * 0.5 + 2 * 0.2, 20 * -1.0 + 2 * -0.2, 0.0 + 2 * -1.0])
    bias = np.array([0.0, 9.81, -1.0])
    with_bias = PDController(1.0, 0.0, num_dof=3, bias=lambda: bias)
    np.testing.assert_allclose(with_bias(QD, DQD, Q, DQ), (QD - Q) + bias)
    out1 = pd(QD, DQD, Q, DQ)
    out2 = pd(Q, DQ, Q, DQ)
    assert out1 is out2 and np.all(out2 == 0)  # the output buffer is reused (no per-step allocation)


def test_position_velocity_and_metaworld_controllers():
    np.testing.assert_array_equal(PositionController(3)(QD, DQD, Q, DQ), QD)
    np.testing.assert_array_equal(VelocityController(3)(QD, DQD, Q, DQ), DQD)
    mw = MetaWorldController(gain=2.0)
    des, cur = np.array([0.1, 0.2, 0.3, 0.8]), np.array([0.0, 0.25, 0.3, -1.0])
    np.testing.assert_allclose(mw(des, np.zeros(4), cur, np.zeros(4)), [0.2, -0.1, 0.0, 0.8])


def test_make_controller_and_errors():
    assert isinstance(make_controller(ControllerConfig(type="pd", p_gains=[1.0, 2.0]), 2), PDController)
    assert isinstance(make_controller(ControllerConfig(type="metaworld"), 4), MetaWorldController)
    with pytest.raises(ValueError, match="controller.type"):
        make_controller(ControllerConfig(type="torque"), 2)
    with pytest.raises(ValueError, match="p_gains"):
        make_controller(ControllerConfig(type="pd", p_gains=[1.0, 2.0, 3.0]), 2)
    with pytest.raises(ValueError, match="4 MP DoF"):
        make_controller(ControllerConfig(type="metaworld"), 7)
