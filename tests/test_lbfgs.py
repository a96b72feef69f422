"""L-BFGS (``design/lbfgs.py``) against the torch optimiser it was ported from,
``torch.optim.LBFGS(line_search_fn="strong_wolfe")`` with the same history and
tolerances: the same number of objective evaluations and of line searches (iterations),
the same points evaluated, one after the other; and that it decreases a loss and makes
at most ``max_iter`` iterations.

Both optimisers minimise the same numpy objective (torch's closure calls it and hands
back its gradient), so any difference is the optimisers' own arithmetic: torch's dot
products are BLAS's, with another summation order, and its square root in the cubic
interpolation is torch's, so the points are not bit-identical. The differences start in
the last bit and L-BFGS amplifies them: measured, up to 3e-14 over the 23 evaluations of
the network fit below and 1e-12 over Rosenbrock's 61; the tolerance on every point is
1e-10 in max |a - b| / max |b|. (Over hundreds of iterations of a network fit they grow
to O(1), a chaotic trajectory: the runs are compared over tens of iterations only.)
"""

import importlib

import numpy as np
import pytest
import torch

from mhd_repro.design import lbfgs, mlp

TOLERANCE = 1e-10
"""max |ours - torch's| / max |torch's| of every evaluated point (module docstring)."""

TORCH_LBFGS = importlib.import_module("torch.optim.lbfgs")
"""torch's module (``torch.optim`` does not export it by name): its ``_strong_wolfe``."""

TOLERANCE_GRAD, TOLERANCE_CHANGE = 1e-10, 1e-14
"""The off-line fits' stopping tolerances (``fitting.minimise``)."""


def network_fit():
    """theta -> (mean squared error, gradient) of a 4-10-5 network on 64 rows of smooth
    targets, and its initial weights."""
    rng = np.random.default_rng(3)
    x = rng.standard_normal((64, 4))
    target = np.sin(x @ rng.standard_normal((4, 5)))
    xt = np.ascontiguousarray(x.T)

    def objective(theta):
        grad = np.empty_like(theta)
        return mlp.mse_and_gradient(theta, xt, target, 10, grad), grad
    return objective, mlp.init(rng, 4, 10, 5)


def rosenbrock(theta):
    """The 6-dimensional Rosenbrock function of three pairs, and its gradient."""
    a, b = theta[0::2], theta[1::2]
    grad = np.empty_like(theta)
    grad[0::2] = -400.0 * a * (b - a * a) - 2.0 * (1.0 - a)
    grad[1::2] = 200.0 * (b - a * a)
    return float(np.sum(100.0 * (b - a * a) ** 2 + (1.0 - a) ** 2)), grad


ROSENBROCK_START = np.array([-1.2, 1.0, -1.2, 1.0, 0.5, 0.3])


def recording(objective, points):
    def wrapped(theta):
        points.append(np.array(theta))
        return objective(theta)
    return wrapped


def counting(module, monkeypatch):
    """A list that gets an element at each line search of ``module`` (an iteration that
    gets as far as its line search)."""
    searches, strong_wolfe = [], module._strong_wolfe

    def counted(*args, **kwargs):
        searches.append(1)
        return strong_wolfe(*args, **kwargs)
    monkeypatch.setattr(module, "_strong_wolfe", counted)
    return searches


def ours(objective, theta, max_iter, history_size, monkeypatch):
    """(final theta, evaluations, line searches, evaluated points) of
    ``lbfgs.minimise``."""
    points = []
    searches = counting(lbfgs, monkeypatch)
    final, evaluations = lbfgs.minimise(recording(objective, points), theta, max_iter,
                                        history_size, TOLERANCE_GRAD, TOLERANCE_CHANGE)
    return final, evaluations, len(searches), points


def torchs(objective, theta, max_iter, history_size, monkeypatch):
    """The same from ``torch.optim.LBFGS``."""
    points = []
    searches = counting(TORCH_LBFGS, monkeypatch)
    param = torch.tensor(theta, dtype=torch.float64, requires_grad=True)
    optimiser = torch.optim.LBFGS([param], lr=1.0, max_iter=max_iter,
                                  history_size=history_size, tolerance_grad=TOLERANCE_GRAD,
                                  tolerance_change=TOLERANCE_CHANGE,
                                  line_search_fn="strong_wolfe")
    evaluate = recording(objective, points)

    def closure():
        loss, grad = evaluate(param.detach().numpy())
        param.grad = torch.tensor(grad, dtype=torch.float64)
        return torch.tensor(loss, dtype=torch.float64)
    optimiser.step(closure)
    return param.detach().numpy(), optimiser.state[param]["func_evals"], len(searches), points


def assert_same_run(objective, theta, max_iter, history_size, monkeypatch):
    """Assert that both optimisers make the same evaluations and line searches, at the
    same points (module docstring); returns (evaluations, line searches)."""
    final, evaluations, searches, points = ours(objective, theta, max_iter, history_size,
                                                monkeypatch)
    t_final, t_evaluations, t_searches, t_points = torchs(objective, theta, max_iter,
                                                          history_size, monkeypatch)
    assert (evaluations, searches) == (t_evaluations, t_searches)
    assert len(points) == len(t_points) == evaluations
    errors = [np.max(np.abs(a - b)) / np.max(np.abs(b)) for a, b in zip(points, t_points)]
    assert max(errors) <= TOLERANCE
    assert np.max(np.abs(final - t_final)) <= TOLERANCE * np.max(np.abs(t_final))
    return evaluations, searches


@pytest.mark.parametrize("max_iter, history_size", [(20, 20), (15, 3)],
                         ids=["history-20", "history-3-wraps"])
def test_matches_torch_on_a_network_fit(max_iter, history_size, monkeypatch):
    # history 3 over 15 iterations: the ring of stored pairs is full and wraps around
    objective, theta = network_fit()
    assert assert_same_run(objective, theta, max_iter, history_size,
                           monkeypatch)[1] == max_iter


def test_matches_torch_on_rosenbrock_to_convergence(monkeypatch):
    # stopped by the tolerances, long before max_iter (61 evaluations)
    evaluations, searches = assert_same_run(rosenbrock, ROSENBROCK_START, 100, 20,
                                            monkeypatch)
    assert searches < 100 and evaluations < 100 * 5 // 4
    final, _ = lbfgs.minimise(rosenbrock, ROSENBROCK_START, 100, 20, TOLERANCE_GRAD,
                              TOLERANCE_CHANGE)
    assert np.max(np.abs(final - 1.0)) < 1e-6


@pytest.mark.parametrize("max_iter", [1, 2, 5])
def test_decreases_the_loss_and_respects_max_iter(max_iter, monkeypatch):
    # At most max_iter iterations, and torch's budget of max_iter * 5 // 4 evaluations
    # (checked after a line search, which may take one more: max_iter 2 stops after one
    # iteration of two evaluations).
    objective, theta = network_fit()
    start = theta.copy()
    final, evaluations, searches, _ = ours(objective, theta, max_iter, 20, monkeypatch)
    assert 1 <= searches <= max_iter
    assert evaluations <= max_iter * 5 // 4 + 1
    assert objective(final)[0] < objective(theta)[0]
    assert np.array_equal(theta, start)               # the start is not modified
    assert assert_same_run(objective, theta, max_iter, 20, monkeypatch) == (evaluations,
                                                                            searches)


def test_returns_at_once_from_a_stationary_point(monkeypatch):
    final, evaluations, searches, _ = ours(rosenbrock, np.ones(6), 20, 20, monkeypatch)
    assert (evaluations, searches) == (1, 0)
    assert np.array_equal(final, np.ones(6))
    assert assert_same_run(rosenbrock, np.ones(6), 20, 20, monkeypatch) == (1, 0)
