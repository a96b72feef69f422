"""The networks' kernels (``design/mlp.py``) against torch on random networks of the
project's four shapes: the forward pass, one row's backward pass (the chained kernels'
gradients in the weights and in the inputs), the mean squared error's gradient in the
weights (the off-line fits) and a one-output network's Jacobian (the LM steps) against
``torch.autograd``; the blocked kernel against the row-by-row definition, bit for bit.

Every comparison with torch is the largest error relative to the largest magnitude,
max |a - b| / max |b| (:func:`relative_error`): a gradient component is a sum over rows
of terms of both signs, and where it cancels to near zero its own relative error says
nothing about the kernel (the same absolute error that is 1e-16 of the gradient is 1e-3
of a component a thousand-fold smaller). The tolerance is 1e-12, the issue's; measured,
the errors are 1e-16 to 3e-15, the last bits of torch's sigmoid and summation orders.
"""

import numpy as np
import pytest
import torch

from mhd_repro import torch_reference as tr
from mhd_repro.design import mlp
from mhd_repro.design.networks import Controller, QNetwork, SectionPredictor, ValueNetwork

TOLERANCE = 1e-12
"""max |kernel - torch| / max |torch| of every comparison with torch (module docstring)."""

SHAPES = {net.__name__: (net.INPUTS, net.HIDDEN, net.OUTPUTS)
          for net in (Controller, QNetwork, ValueNetwork, SectionPredictor)}
"""(inputs, hidden, outputs) of the project's networks: 4-10-5, 9-20-1, 4-20-1, 9-30-5."""

L = mlp.LANES
BATCHES = (1, 2, 3, 4, 5, L - 1, L, L + 1, L + 2, L + 3, 2 * L, 4800)
"""Rows: the blocked kernel takes ``LANES`` (64) rows at a time and adds the gradient's
terms four rows per pass, so a partial block alone (1-5), one row short of a block, a
block and 1-3 rows more (a tail of single rows after the 4-row passes), two blocks, and the
section predictor's 4,800 samples."""


def relative_error(a, b) -> float:
    """max |a - b| / max |b| (module docstring)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def random_problem(shape, n, seed, spread=1.0):
    """theta, x (n, inputs), targets (n, outputs) of a random network: weights N(0, 1), so
    that the sigmoids work across their range (pre-activations of spread ~ sqrt(inputs));
    ``spread`` scales the inputs (300: a quarter to a half of the pre-activations beyond
    the exp's vector range of +-708, the scalar path)."""
    nin, nh, nout = shape
    rng = np.random.default_rng(seed)
    theta = rng.standard_normal(mlp.size(nin, nh, nout))
    x = spread * rng.standard_normal((n, nin))
    return theta, x, rng.standard_normal((n, nout))


def torch_mse_and_gradient(theta, x, target, nh):
    th = torch.tensor(theta, requires_grad=True)
    loss = tr.mse(th, tr.tensor(x), tr.tensor(target), nh)
    loss.backward()
    return loss.item(), th.grad.numpy()


def blocked(theta, x, target, nh):
    """``mse_and_gradient`` (inputs transposed), its gradient array filled with nan first:
    the kernel must set every element."""
    grad = np.full_like(theta, np.nan)
    loss = mlp.mse_and_gradient(theta, np.ascontiguousarray(x.T), target, nh, grad)
    return loss, grad


def rows(theta, x, target, nh):
    grad = np.full_like(theta, np.nan)
    loss = mlp.mse_and_gradient_rows(theta, x, target, nh, grad)
    return loss, grad


def test_size_and_layers_are_the_flat_layout():
    nin, nh, nout = SHAPES["SectionPredictor"]
    theta = np.arange(mlp.size(nin, nh, nout), dtype=np.float64)
    w1, b1, w2, b2 = mlp.layers(theta, nin, nh, nout)
    assert theta.size == 9 * 30 + 30 + 5 * 30 + 5
    assert w1.shape == (nh, nin) and w2.shape == (nout, nh)
    assert w1[3, 2] == 2 * nh + 3                     # W1 stored transposed, row-major
    assert b1[0] == nin * nh and w2[0, 0] == nin * nh + nh and b2[-1] == theta.size - 1


@pytest.mark.parametrize("name", SHAPES)
def test_forward_matches_torch(name):
    nin, nh, nout = SHAPES[name]
    theta, x, _ = random_problem(SHAPES[name], 300, seed=1)
    y = np.empty((300, nout))
    hidden = np.empty((300, nh))
    mlp.forward(theta, x, nh, nout, y, hidden, True)
    w1, b1, _, _ = mlp.layers(tr.tensor(theta), nin, nh, nout)
    expected_hidden = torch.sigmoid(tr.tensor(x) @ w1.T + b1).numpy()
    expected = tr.mlp_forward(tr.tensor(theta), tr.tensor(x), nin, nh, nout).numpy()
    assert relative_error(hidden, expected_hidden) <= TOLERANCE
    assert relative_error(y, expected) <= TOLERANCE
    assert np.array_equal(mlp.evaluate(theta, x, nh, nout), y)


@pytest.mark.parametrize("n", BATCHES)
@pytest.mark.parametrize("name", SHAPES)
def test_mse_gradient_matches_torch_autograd(name, n):
    nh = SHAPES[name][1]
    theta, x, target = random_problem(SHAPES[name], n, seed=n)
    loss, grad = torch_mse_and_gradient(theta, x, target, nh)
    for kernel in (blocked, rows):
        value, gradient = kernel(theta, x, target, nh)
        assert abs(value - loss) <= TOLERANCE * loss, kernel.__name__
        assert relative_error(gradient, grad) <= TOLERANCE, kernel.__name__


@pytest.mark.parametrize("name", SHAPES)
def test_row_backward_matches_torch_autograd(name):
    # One row's backward pass from a given dy, as the chained kernels use it (objectives.py,
    # improvement.py): the gradient in the weights added to what the views hold, and the
    # gradient in the inputs. (Taking the held values off again costs ~1e-16 of them, far
    # below the tolerance at these gradients of 0.2-1.5.)
    nin, nh, nout = SHAPES[name]
    theta, x, dy = random_problem(SHAPES[name], 1, seed=7)
    x, dy = x[0], dy[0]
    w1t, b1, w2, b2 = mlp.split(theta, nin, nh, nout)
    h, y, scratch = np.empty(nh), np.empty(nout), np.empty(2 * nh)
    mlp.row_forward(w1t, b1, w2, b2, x, h, y, scratch)
    held = np.random.default_rng(8).standard_normal(theta.size)
    grad, dx = held.copy(), np.full(nin, np.nan)
    mlp.row_backward(w1t, w2, x, h, dy, *mlp.split(grad, nin, nh, nout), dx, scratch, True,
                     True)
    th, xs = torch.tensor(theta, requires_grad=True), torch.tensor(x[None], requires_grad=True)
    (tr.mlp_forward(th, xs, nin, nh, nout)[0] * tr.tensor(dy)).sum().backward()
    assert relative_error(grad - held, th.grad.numpy()) <= TOLERANCE
    assert relative_error(dx, xs.grad.numpy()[0]) <= TOLERANCE
    # the inputs' gradient alone, the weights' views untouched
    dx_alone, untouched = np.full(nin, np.nan), held.copy()
    mlp.row_backward(w1t, w2, x, h, dy, *mlp.split(untouched, nin, nh, nout), dx_alone,
                     scratch, False, True)
    assert np.array_equal(dx_alone, dx) and np.array_equal(untouched, held)


@pytest.mark.parametrize("spread", [1.0, 300.0])
@pytest.mark.parametrize("n", BATCHES)
@pytest.mark.parametrize("name", SHAPES)
def test_blocked_kernel_has_the_rows_bits(name, n, spread):
    nh = SHAPES[name][1]
    theta, x, target = random_problem(SHAPES[name], n, seed=100 + n, spread=spread)
    loss, grad = blocked(theta, x, target, nh)
    loss_rows, grad_rows = rows(theta, x, target, nh)
    assert loss == loss_rows
    assert np.array_equal(grad, grad_rows)


@pytest.mark.parametrize("name", SHAPES)
def test_spread_inputs_take_the_scalar_path(name):
    # The bit-identity test above at spread 300 means something only if a good part of
    # the pre-activations leave the exp's vector range (+-708), where the scalar exp takes
    # over, and a good part stay in it.
    nin, nh, nout = SHAPES[name]
    theta, x, _ = random_problem(SHAPES[name], 4800, seed=104, spread=300.0)
    w1, b1, _, _ = mlp.layers(theta, nin, nh, nout)
    outside = np.mean(np.abs(x @ w1.T + b1) > 708.0)
    assert 0.1 < outside < 0.9


@pytest.mark.parametrize("n", [1, 3, 30, 300])
@pytest.mark.parametrize("name", ["QNetwork", "ValueNetwork"])
def test_jacobian_matches_torch_jacrev(name, n):
    nin, nh, _ = SHAPES[name]
    theta, x, _ = random_problem(SHAPES[name], n, seed=200 + n)
    jac = np.full((n, theta.size), np.nan)
    y = np.empty(n)
    mlp.jacobian(theta, x, nh, jac, y)
    expected = tr.jacobian(tr.tensor(theta), tr.tensor(x), nh).numpy()
    assert relative_error(jac, expected) <= TOLERANCE
    assert np.array_equal(y, mlp.evaluate(theta, x, nh, 1)[:, 0])


@pytest.mark.parametrize("name", SHAPES)
def test_a_row_has_the_same_bits_alone_and_in_a_batch(name):
    nin, nh, nout = SHAPES[name]
    theta, x, _ = random_problem(SHAPES[name], 4800, seed=3)
    y = mlp.evaluate(theta, x, nh, nout)
    for r in (0, 1, L - 1, L, 2 * L + 5, 4799):
        assert np.array_equal(mlp.evaluate(theta, x[r:r + 1], nh, nout)[0], y[r]), r
    # The blocked kernels' forward pass (rows in vector lanes) gives each row these bits
    # too, in a full block and in the last, partial one (4800 = 75 blocks exactly, so
    # 4799 rows for a partial one).
    w1t, b1, w2, b2 = mlp.split(theta, nin, nh, nout)
    xt = np.ascontiguousarray(x[:4799].T)
    pre, ht = np.empty((nh, L)), np.empty((nh, L))
    yt, scratch = np.empty((nout, L)), np.empty(nh * L)
    for r0 in (0, 4736):
        m = min(L, 4799 - r0)
        mlp.lanes_forward(w1t, b1, w2, b2, xt, r0, m, pre, ht, yt, scratch)
        assert np.array_equal(yt[:, :m].T, y[r0:r0 + m]), r0
