"""Levenberg-Marquardt on a Q network's weights (``online/levenberg_marquardt.py``): the
Cholesky solve against numpy's, the Gram matrices, the damped Gauss-Newton step against
torch's solve (``torch_reference.lm_step``, whose Jacobian is ``torch.func.jacrev``'s) in
sample space (fewer samples than weights) and in weight space, the two spaces against each
other, and the damping's schedule.

A solve's error is not a derivative's: it is the conditioning of the damped system times
the rounding of its entries, ~cond(J^T J + mu I) * 1e-16 (measured on these windows: 2e-15
at cond 3, 1e-14 at cond 100, 2e-13 at cond 1,300). The steps are compared at mu = 10,
where the systems' condition numbers are 20-190 (each test asserts below 1,000), to 1e-12
in max |a - b| / max |b| (tests/test_mlp.py says why that norm); measured, 3e-15 to 1e-13.
"""

import numpy as np
import pytest

from mhd_repro import torch_reference as tr
from mhd_repro.design import mlp
from mhd_repro.design.networks import QNetwork
from mhd_repro.online import levenberg_marquardt as lm

TOLERANCE = 1e-12
"""max |kernel - reference| / max |reference| of every solve and step."""

NIN, NH = QNetwork.INPUTS, QNetwork.HIDDEN
P = QNetwork.size()
"""221 weights."""

MU = 10.0
"""The damping the steps are compared at (module docstring)."""


def relative_error(a, b) -> float:
    """max |a - b| / max |b|."""
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def window(m, seed):
    """A Q network's weights and m samples (x (m, 9), y (m,)) it fits badly."""
    rng = np.random.default_rng(seed)
    theta = mlp.init(rng, NIN, NH, 1)
    return theta, rng.standard_normal((m, NIN)), 2.0 * rng.standard_normal(m)


def jacobian(theta, x):
    jac, y = np.empty((len(x), theta.size)), np.empty(len(x))
    mlp.jacobian(theta, x, NH, jac, y)
    return jac, y


def spd(rng, n, low=1.0, high=10.0):
    """A symmetric positive definite n x n matrix with eigenvalues in [low, high]."""
    q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return (q * rng.uniform(low, high, n)) @ q.T


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6, 7, 8, 9, 30, 221])
def test_cholesky_solve_matches_numpy(n):
    # n = 1..9: the four-pivot panels and their remainders of 1-3 pivots
    rng = np.random.default_rng(n)
    a, b, mu = spd(rng, n), rng.standard_normal(n), 0.5
    upper = np.triu(a) + np.tril(np.full((n, n), np.nan), -1)   # only the upper triangle
    kept = upper.copy()
    x = np.empty(n)
    lm.cholesky_solve(upper, mu, b, x)
    assert relative_error(x, np.linalg.solve(a + mu * np.eye(n), b)) <= TOLERANCE
    assert np.array_equal(upper, kept, equal_nan=True)            # a is not modified


def test_cholesky_solve_of_an_indefinite_matrix_is_nan():
    # The damped systems are positive definite by construction (mu > 0); an indefinite
    # one is not solved silently wrong: its pivot's square root is nan, and so is x.
    a = np.array([[1.0, 2.0], [2.0, 1.0]])
    x = np.empty(2)
    lm.cholesky_solve(a, 0.0, np.ones(2), x)
    assert np.all(np.isnan(x))


@pytest.mark.parametrize("m", [1, 3, 4, 5, 30])
def test_gram_matrices_are_j_jt_and_jt_j(m):
    theta, x, _ = window(m, seed=m)
    jac, _ = jacobian(theta, x)
    for sample_space, expected in ((True, jac @ jac.T), (False, jac.T @ jac)):
        gram = np.full(expected.shape, np.nan)
        lm._gram(jac, sample_space, gram)
        upper = np.triu_indices(len(expected))
        assert relative_error(gram[upper], expected[upper]) <= TOLERANCE


def condition(jac, mu):
    """cond(J^T J + mu I), from the singular values of J (J J^T's nonzero eigenvalues are
    J^T J's)."""
    s = np.linalg.svd(jac, compute_uv=False)
    smallest = s[-1] ** 2 if len(s) == jac.shape[1] else 0.0
    return (s[0] ** 2 + mu) / (smallest + mu)


@pytest.mark.parametrize("m", [30, 220, 221, 300],
                         ids=["sample-30", "sample-220", "weight-221", "weight-300"])
def test_step_matches_torch_solve(m):
    # m < 221 weights: sample space (the semi-batch window of 30, and the last m before the
    # switch); m >= 221: weight space (Case 3's 300 samples).
    theta, x, y = window(m, seed=10 + m)
    jac, _ = jacobian(theta, x)
    assert condition(jac, MU) < 1e3
    new = theta.copy()
    accepted, mu = lm.lm_step(new, x, y, NH, MU, 1e-2, 1e10, 8)
    assert accepted and mu == MU / 10                # accepted at the first try, at mu = 10
    expected = tr.lm_step(tr.tensor(theta), tr.tensor(x), tr.tensor(y), NH, MU).numpy()
    # theta + step is rounded to theta's ulp: small against the step's TOLERANCE here
    assert np.max(np.abs(expected)) > 1e-2 * np.max(np.abs(theta))
    assert relative_error(new - theta, expected) <= TOLERANCE


def sample_space_step(jac, r, mu):
    """J^T (J J^T + mu I)^-1 (-r) by the kernel's Gram matrix and solve."""
    gram, a = np.empty((len(r), len(r))), np.empty(len(r))
    lm._gram(jac, True, gram)
    lm.cholesky_solve(gram, mu, -r, a)
    return jac.T @ a


def weight_space_step(jac, r, mu):
    """(J^T J + mu I)^-1 (-J^T r) by the kernel's Gram matrix and solve."""
    p = jac.shape[1]
    gram, step = np.empty((p, p)), np.empty(p)
    lm._gram(jac, False, gram)
    lm.cholesky_solve(gram, mu, -(jac.T @ r), step)
    return step


@pytest.mark.parametrize("m", [30, 300])
def test_sample_and_weight_space_give_the_same_step(m):
    # the push-through identity (J^T J + mu I)^-1 J^T = J^T (J J^T + mu I)^-1, on both
    # sides of the switch
    theta, x, y = window(m, seed=20 + m)
    jac, f = jacobian(theta, x)
    assert condition(jac, MU) < 1e3
    weight = weight_space_step(jac, f - y, MU)
    assert relative_error(sample_space_step(jac, f - y, MU), weight) <= TOLERANCE


def test_accepted_step_divides_mu_by_ten_not_below_the_floor():
    theta, x, y = window(30, seed=40)
    new = theta.copy()
    assert lm.lm_step(new, x, y, NH, MU, 1e-2, 1e10, 1) == (True, 1.0)
    floored = theta.copy()
    assert lm.lm_step(floored, x, y, NH, MU, 5.0, 1e10, 1) == (True, 5.0)
    assert np.array_equal(floored, new)           # the floor acts after the step


def test_rejected_tries_multiply_mu_by_ten():
    # At mu = 0.01 the Gauss-Newton step of this window overshoots: the first try is
    # rejected, and a later one, at mu x10 per rejection, is accepted.
    theta, x, y = window(30, seed=41)
    mu0, floor = 0.01, 1e-3
    once = theta.copy()
    assert lm.lm_step(once, x, y, NH, mu0, floor, 1e10, 1) == (False, mu0 * 10.0)
    assert np.array_equal(once, theta)
    tries, mu = 0, mu0                            # the first mu accepted in one try
    while True:
        tries += 1
        alone = theta.copy()
        if lm.lm_step(alone, x, y, NH, mu, floor, 1e10, 1)[0]:
            break
        mu = mu * 10.0
    assert 1 < tries <= 8
    new = theta.copy()
    assert lm.lm_step(new, x, y, NH, mu0, floor, 1e10, 8) == (True, mu / 10.0)
    assert np.array_equal(new, alone)


def test_every_try_rejected_leaves_theta_unchanged():
    # Targets the network fits exactly: zero residuals, a zero step, no candidate with a
    # loss below zero. mu grows x10 a try, up to the ceiling.
    theta, x, _ = window(30, seed=42)
    y = mlp.evaluate(theta, x, NH, 1)[:, 0]
    new = theta.copy()
    assert lm.lm_step(new, x, y, NH, 1.0, 1e-2, 1e10, 3) == (False, 1000.0)
    assert np.array_equal(new, theta)
    assert lm.lm_step(new, x, y, NH, 1e8, 1e-2, 1e10, 4) == (False, 1e10)
    assert np.array_equal(new, theta)


@pytest.mark.parametrize("m", [30, 300])
def test_a_nan_target_leaves_theta_unchanged(m):
    # nan residuals make every candidate's loss nan, never below the current one
    theta, x, y = window(m, seed=43)
    y[m // 2] = np.nan
    damping = lm.Damping(mu=1.0)
    new = theta.copy()
    assert not lm.step(new, x, y, NH, damping)
    assert np.array_equal(new, theta)
    assert damping.mu == 1.0 * 10.0 ** lm.MAX_TRIES


def test_fit_is_repeated_steps_and_carries_the_damping():
    theta, x, y = window(30, seed=44)
    stepped, damping = theta.copy(), lm.Damping(mu=1.0)
    losses = []
    for _ in range(6):
        lm.step(stepped, x, y, NH, damping)
        losses.append(np.sum((mlp.evaluate(stepped, x, NH, 1)[:, 0] - y) ** 2))
    fitted, carried = theta.copy(), lm.Damping(mu=1.0)
    lm.fit(fitted, x, y, NH, carried, 6)
    assert np.array_equal(fitted, stepped) and carried.mu == damping.mu
    assert np.all(np.diff(losses) <= 0) and losses[-1] < losses[0]


def test_weights_and_samples_of_the_wrong_shape_are_refused():
    theta, x, y = window(30, seed=45)
    with pytest.raises(ValueError, match="LM weights"):     # two weights too many
        lm.step(np.concatenate([theta, [0.0, 0.0]]), x, y, NH, lm.Damping())
    with pytest.raises(ValueError, match="LM weights"):     # a column of inputs missing
        lm.step(theta, x[:, :-1], y, NH, lm.Damping())
    with pytest.raises(ValueError, match="LM samples"):     # fewer targets than samples
        lm.fit(theta, x, y[:-1], NH, lm.Damping(), 3)
    with pytest.raises(ValueError, match="LM damping"):
        lm.Damping(mu=0.0)