"""The policy improvement's objective (``online/improvement.py``, Eqs. 11-12): the mean of
Q_i(w, ctrl_i(w; theta)) over states and its hand-written gradient in the controller's
weights, through the Q network, against ``torch.autograd`` of torch's formulation
(``torch_reference.mean_q``) on random networks.

The gradient's error is max |a - b| / max |b| (tests/test_mlp.py says why), within 1e-12,
the issue's tolerance; measured, 1e-16 to 1e-15.
"""

import numpy as np
import pytest
import torch

from mhd_repro import torch_reference as tr
from mhd_repro.design.networks import Controller, QNetwork, Standardizer, state_features
from mhd_repro.online.improvement import MeanQ, change

TOLERANCE = 1e-12
"""max |kernel - torch| / max |torch| of the gradient, and the mean's relative error."""

NOMINAL = np.array([0.0184, 2413.0, 1197.0, 1e12])
"""A state [rho kg/m^3, v m/s, P Pa, n_e 1/m^3] at the channel's inlet."""


def states(rng, n):
    """n states (n, 4) scattered around the nominal one."""
    w = NOMINAL * np.exp(rng.normal(scale=[0.1, 0.0, 0.1, 0.3], size=(n, 4)))
    w[:, 1] += rng.normal(scale=50.0, size=n)
    return w


def problem(seed, n):
    """A random controller and Q network (statistics fitted on 200 states, log alpha's
    and the target's of the right orders) and n states."""
    rng = np.random.default_rng(seed)
    f = state_features(states(rng, 200))
    controller = Controller.new(rng)
    controller.features = Standardizer.identity(4).fit(f)
    controller.theta = 2.0 * controller.theta          # sigmoids away from their linear part
    q = QNetwork.new(rng)
    q.theta = 2.0 * q.theta
    q.features = Standardizer.identity(4).fit(f)
    q.controls = Standardizer(0.1 * rng.standard_normal(5), 0.5 + rng.uniform(size=5))
    q.target = Standardizer(np.array([10.0]), np.array([4.0]))
    return controller, q, states(rng, n)


@pytest.mark.parametrize("n", [1, 3, 64, 65, 300])
def test_mean_q_and_gradient_match_torch_autograd(n):
    controller, q, w = problem(n, n)
    value, grad = MeanQ(controller, q, w).with_gradient(controller.theta)
    theta = torch.tensor(controller.theta, requires_grad=True)
    expected = tr.mean_q(theta, controller, q, w)
    expected.backward()
    expected_grad = theta.grad.numpy()
    assert abs(value - expected.item()) <= TOLERANCE * abs(expected.item())
    assert np.max(np.abs(grad - expected_grad)) <= TOLERANCE * np.max(np.abs(expected_grad))


def test_value_alone_and_log_alpha_are_the_same_bits():
    controller, q, w = problem(7, 50)
    mean_q = MeanQ(controller, q, w)
    other = controller.theta + 0.1
    value, _ = mean_q.with_gradient(controller.theta)
    mean_q(other)                                     # no state carried between calls
    assert mean_q(controller.theta) == value
    assert np.array_equal(mean_q.z, controller.log_alpha(w))
    assert mean_q.with_gradient(controller.theta)[0] == value


def test_change_is_rms_and_max():
    rng = np.random.default_rng(8)
    z0 = rng.standard_normal((40, 5))
    z = z0 + rng.standard_normal((40, 5))
    rms, largest = change(z, z0)
    d = z - z0
    assert rms == pytest.approx(np.sqrt(np.mean(d ** 2)), rel=1e-14)
    assert largest == np.max(np.abs(d))
