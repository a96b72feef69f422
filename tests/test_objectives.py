"""The controller design's objective (``design/objectives.py``): its value and its
hand-written gradient in the controller's weights, through the section predictor and V*
(or the exit cost after the last section) and the trust-region penalty, against
``torch.autograd`` of torch's formulation (``torch_reference.design_objective``) on random
networks; the blocked kernel against the row-by-row definition, bit for bit.

The gradient's error is max |a - b| / max |b| (tests/test_mlp.py says why), within 1e-12,
the issue's tolerance; measured, 1e-16 to 1e-15.
"""

import numpy as np
import pytest
import torch

from mhd_repro import torch_reference as tr
from mhd_repro.design import objectives
from mhd_repro.design.networks import (Controller, SectionPredictor, Standardizer,
                                       ValueNetwork, state_features)

TOLERANCE = 1e-12
"""max |kernel - torch| / max |torch| of the gradient, and the objective's relative error."""

EXIT_COST = (1.4, 20.0, 1.5)
"""(gamma, p1, M_e) of the shipped config."""

NOMINAL = np.array([0.0184, 2413.0, 1197.0, 1e12])
"""A state [rho kg/m^3, v m/s, P Pa, n_e 1/m^3] at the channel's inlet."""

BATCHES = (1, 3, 64, 65, 300)
"""States: a partial block of the blocked kernel's 64-row lanes, one block, a block and one
row, several blocks."""


def states(rng, n):
    """n states (n, 4) scattered around the nominal one."""
    w = NOMINAL * np.exp(rng.normal(scale=[0.1, 0.0, 0.1, 0.3], size=(n, 4)))
    w[:, 1] += rng.normal(scale=50.0, size=n)
    return w


def networks(seed):
    """A random controller, section predictor and V* with standardisation statistics of
    the right orders: features fitted on 200 states, log alpha ~ 0 +- 1, increments of a
    section's size."""
    rng = np.random.default_rng(seed)
    f = state_features(states(rng, 200))
    controller = Controller.new(rng)
    controller.features = Standardizer.identity(4).fit(f)
    predictor = SectionPredictor.new(rng)
    predictor.features = Standardizer.identity(4).fit(f)
    predictor.controls = Standardizer(0.1 * rng.standard_normal(5), 0.5 + rng.uniform(size=5))
    predictor.increment = Standardizer(np.array([0.05, -100.0, 0.05, 0.1]),
                                       np.array([0.02, 30.0, 0.03, 0.05]))
    predictor.utility = Standardizer(np.array([3.0]), np.array([2.0]))
    value = ValueNetwork.new(rng)
    value.features = Standardizer.identity(4).fit(f)
    value.target = Standardizer(np.array([10.0]), np.array([4.0]))
    return rng, controller, predictor, value


def problem(seed, n, trust):
    """(controller, predictor, V*, states, centre, radius): ``trust`` "inside" puts every
    log alpha inside the trust region (no penalty: the gradient is the predictor's and
    V*'s alone), "mixed" about half of them outside it (the penalty's gradient too)."""
    rng, controller, predictor, value = networks(seed)
    w = states(rng, n)
    z = controller.log_alpha(w)
    if trust == "inside":
        return controller, predictor, value, w, z, 1e6
    return controller, predictor, value, w, z + rng.normal(scale=0.5, size=z.shape), 0.3


def torch_objective(controller, predictor, value_next, w, centre, radius):
    theta = torch.tensor(controller.theta, requires_grad=True)
    j = tr.design_objective(theta, controller, predictor, value_next, w, centre, radius,
                            EXIT_COST)
    j.backward()
    return j.item(), theta.grad.numpy()


def kernel_arguments(controller, predictor, value_next, w, centre, radius):
    """The arguments of ``design_objective_rows`` and of ``design_objective`` (without the
    gradient), written out as ``design_problem`` builds them."""
    f = state_features(w)
    xc, xp = controller.features(f), predictor.features(f)
    last = value_next is None
    v = value_next if not last else ValueNetwork(np.zeros(ValueNetwork.size()),
                                                 features=Standardizer.identity(4),
                                                 target=Standardizer.identity(1))
    statistics = (radius, predictor.theta, predictor.controls.mean, predictor.controls.scale,
                  predictor.increment.mean, predictor.increment.scale, predictor.utility.mean,
                  predictor.utility.scale, v.theta, v.features.mean, v.features.scale,
                  v.target.mean, v.target.scale, last, *EXIT_COST)
    rows = (np.ascontiguousarray(xc), np.ascontiguousarray(xp), f,
            np.ascontiguousarray(centre)) + statistics
    pf = objectives.predictor_fixed_part(predictor.theta, np.ascontiguousarray(xp.T), 5)
    blocked = (np.ascontiguousarray(xc.T), pf, np.ascontiguousarray(f.T),
               np.ascontiguousarray(centre.T)) + statistics
    return rows, blocked


@pytest.mark.parametrize("trust", ["inside", "mixed"])
@pytest.mark.parametrize("last", [False, True], ids=["value_next", "exit_cost"])
@pytest.mark.parametrize("n", BATCHES)
def test_objective_and_gradient_match_torch_autograd(n, last, trust):
    controller, predictor, value, w, centre, radius = problem(n, n, trust)
    value_next = None if last else value
    outside = np.abs(controller.log_alpha(w) - centre) > radius
    if trust == "mixed" and n > 1:
        assert 0.2 < outside.mean() < 0.8             # the penalty is active, not everywhere
    objective, predicted = objectives.design_problem(controller, predictor, value_next, w,
                                                     centre, radius, EXIT_COST)
    j, grad = objective(controller.theta)
    expected, expected_grad = torch_objective(controller, predictor, value_next, w, centre,
                                              radius)
    assert abs(j - expected) <= TOLERANCE * abs(expected)
    assert np.max(np.abs(grad - expected_grad)) <= TOLERANCE * np.max(np.abs(expected_grad))
    # the row-by-row definition too, so that a failure of the bit-identity test below
    # says which kernel is wrong
    rows, _ = kernel_arguments(controller, predictor, value_next, w, centre, radius)
    grad_rows = np.empty_like(grad)
    j_rows = objectives.design_objective_rows(controller.theta, *rows, grad_rows)[0]
    assert abs(j_rows - expected) <= TOLERANCE * abs(expected)
    assert np.max(np.abs(grad_rows - expected_grad)) <= TOLERANCE * np.max(
        np.abs(expected_grad))
    # the prediction alone: torch's objective with no trust region
    alone, _ = torch_objective(controller, predictor, value_next, w, centre, np.inf)
    assert abs(predicted(controller.theta) - alone) <= TOLERANCE * abs(alone)


@pytest.mark.parametrize("trust", ["inside", "mixed"])
@pytest.mark.parametrize("last", [False, True], ids=["value_next", "exit_cost"])
@pytest.mark.parametrize("n", BATCHES + (4800,))
def test_blocked_kernel_has_the_rows_bits(n, last, trust):
    controller, predictor, value, w, centre, radius = problem(1000 + n, n, trust)
    value_next = None if last else value
    rows, blocked = kernel_arguments(controller, predictor, value_next, w, centre, radius)
    theta = controller.theta
    grad_rows, grad = np.full_like(theta, np.nan), np.full_like(theta, np.nan)
    j_rows = objectives.design_objective_rows(theta, *rows, grad_rows)
    j = objectives.design_objective(theta, *blocked, grad)
    assert j == j_rows
    assert np.array_equal(grad, grad_rows)
    # without the gradient, the same values
    assert objectives.design_objective(theta, *blocked, np.empty(0)) == j
    assert objectives.design_objective_rows(theta, *rows, np.empty(0)) == j_rows
    # and the arguments are design_problem's
    objective, _ = objectives.design_problem(controller, predictor, value_next, w, centre,
                                             radius, EXIT_COST)
    j_problem, grad_problem = objective(theta)
    assert j_problem == j[0] and np.array_equal(grad_problem, grad)
