"""The joint refinement's own torque model (host/refine.py, ``_Model``): closed-form torques with
analytic gradients and Hessians, which Newton's method trusts. Checked against the host's inverse
dynamics (host.energy.joint_torques, built on protocol.arm) and against central differences of
itself, at random states."""

from __future__ import annotations

import numpy as np

from host.energy import COULOMB_SPEED, joint_torques
from host.refine import _Model
from protocol.robot import load_robot

ROBOT = load_robot()
RNG = np.random.default_rng(19)
# (q1, q2, q̇1, q̇2, q̈1, q̈2): poses over the joints' range, speeds up to the limit, 20 rad/s²
POINTS = RNG.uniform([-3.0, -3.0, -2.1, -2.1, -20.0, -20.0], [3.0, 3.0, 2.1, 2.1, 20.0, 20.0], (64, 6))


def test_its_torques_are_the_hosts_inverse_dynamics() -> None:
    model = _Model(ROBOT)
    model.speed = COULOMB_SPEED  # the model's Coulomb smoothing (the solver's first stages widen it)
    x = POINTS
    expected = joint_torques(ROBOT, x[:, 0:2], x[:, 2:4], x[:, 4:6])
    np.testing.assert_allclose(model.torque(x), expected, rtol=1e-12, atol=1e-12)


def test_its_gradients_and_hessians_are_its_torques_derivatives() -> None:
    model = _Model(ROBOT)  # the first stage's smoothing: derivatives that differences resolve
    tau, grad, hess = model.torques(POINTS)
    np.testing.assert_array_equal(tau, model.torque(POINTS))
    step = 1e-6
    for k in range(6):
        e = np.zeros(6)
        e[k] = step
        up, down = model.torques(POINTS + e), model.torques(POINTS - e)
        np.testing.assert_allclose(grad[:, :, k], (up[0] - down[0]) / (2 * step), rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(hess[:, :, :, k], (up[1] - down[1]) / (2 * step), rtol=1e-5, atol=1e-6)
