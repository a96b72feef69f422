"""The networks' elementary functions (``portable.py``): ``exp`` within 1 ulp of the true
value and right in its tails, the vectorised ``exp_into`` and ``sigmoid_into`` with the
scalar functions' bits element by element, and ``log`` (glibc's) against numpy's.

The true value is numpy's in ``np.longdouble`` (x87 extended precision on x86-64, a
64-bit significand: its own error, ~1e-19 relative, is 1/2000 of a float64 ulp), and an
error is counted in ulps of the float64 result, ``np.spacing``.
"""

import math

import numba
import numpy as np

from mhd_repro import portable

assert np.finfo(np.longdouble).nmant >= 63, "the reference needs 80-bit long doubles"

LOW, HIGH = portable.VECTOR_RANGE


@numba.njit
def scalar_exp(x, out):
    """out[i] = portable.exp(x[i]), the scalar function, one call each."""
    for i in range(x.size):
        out[i] = portable.exp(x[i])


@numba.njit
def scalar_sigmoid(x, out):
    for i in range(x.size):
        out[i] = portable.sigmoid(x[i])


def ulps(result, x, function):
    """|result - function(x)| in ulps of the float64 result, function(x) in long double."""
    true = function(x.astype(np.longdouble))
    error = np.abs(result.astype(np.longdouble) - true) / np.spacing(np.abs(result)).astype(
        np.longdouble)
    return error.astype(np.float64)


def bits(a):
    return np.asarray(a, dtype=np.float64).view(np.int64)


def arguments(seed):
    """10^6 values uniform over the range where exp is finite and nonzero, and more where
    its result is subnormal (-745 to -708), near 1 (|x| < 1) and near 0."""
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.uniform(-745.0, 709.7, 1_000_000),
                           rng.uniform(-745.2, -708.0, 100_000),
                           rng.uniform(-1.0, 1.0, 100_000),
                           rng.normal(scale=1e-6, size=10_000)])


EDGES = np.array([0.0, -0.0, 5e-324, -5e-324, 1e-300, -1e-300, LOW, HIGH,
                  np.nextafter(LOW, -np.inf), np.nextafter(HIGH, np.inf),
                  -LOW, -HIGH, -708.4, -709.0, -709.5, -720.0, -745.0, -745.13321910194111,
                  -745.13321910194122, -746.0, -800.0, 709.5, 709.78, 709.782712893384,
                  709.7827128933841, 710.0, 800.0, 1e308, -1e308,
                  np.inf, -np.inf, np.nan])
"""Arguments at the ends of the vector range and of the finite results, the signed zeros,
infinities and nan."""


def test_exp_within_one_ulp():
    x = arguments(1)
    result = np.empty_like(x)
    scalar_exp(x, result)
    # measured: 0.894 ulp at most (glibc's, np.exp's here: 0.506); 10% of the values are
    # not the nearest float64 (an error above 0.5 ulp), as fdlibm's bound allows
    assert ulps(result, x, np.exp).max() < 1.0


def test_exp_tails():
    # Overflow: the largest argument with a finite exp is fdlibm's threshold, 709.78...;
    # the next float64 above it has an exp beyond the largest float64 by more than half an
    # ulp, so inf is the correctly rounded value there.
    threshold = 709.782712893384
    assert np.isfinite(portable.exp(threshold))
    assert ulps(np.array([portable.exp(threshold)]), np.array([threshold]), np.exp)[0] < 1.0
    above = np.nextafter(threshold, np.inf)
    assert portable.exp(above) == math.inf
    assert np.float64(np.exp(np.longdouble(above))) == math.inf
    # Underflow: below -745.13... the true value is less than half the smallest
    # subnormal, 5e-324, and rounds to zero; above it, exp is that subnormal.
    threshold = -745.1332191019411
    assert portable.exp(threshold) == 5e-324
    below = np.nextafter(threshold, -np.inf)
    assert portable.exp(below) == 0.0
    assert np.float64(np.exp(np.longdouble(below))) == 0.0
    assert portable.exp(-1e308) == 0.0 and portable.exp(-np.inf) == 0.0
    assert portable.exp(1e308) == math.inf and portable.exp(np.inf) == math.inf
    assert math.isnan(portable.exp(np.nan))
    assert portable.exp(0.0) == 1.0 and portable.exp(-0.0) == 1.0
    # Around both thresholds, a million ulps either side: inf and 0 exactly where the
    # correctly rounded exp is inf or 0.
    for t in (709.782712893384, -745.1332191019411):
        x = t + np.spacing(t) * np.arange(-10 ** 6, 10 ** 6, 997, dtype=np.float64)
        result = np.empty_like(x)
        scalar_exp(x, result)
        with np.errstate(over="ignore"):
            rounded = np.exp(x.astype(np.longdouble)).astype(np.float64)
        assert np.array_equal(np.isinf(result), np.isinf(rounded))
        assert np.array_equal(result == 0.0, rounded == 0.0)


def test_exp_subnormal_results_within_one_ulp():
    x = np.random.default_rng(2).uniform(-745.13, -708.0, 200_000)
    result = np.empty_like(x)
    scalar_exp(x, result)
    assert np.any(result < np.finfo(np.float64).smallest_normal)
    assert ulps(result, x, np.exp).max() < 1.0


def test_exp_into_has_the_scalar_bits():
    x = np.concatenate([arguments(3), EDGES,
                        np.random.default_rng(4).uniform(-800.0, 800.0, 1000)])
    expected = np.empty_like(x)
    scalar_exp(x, expected)
    out = np.empty_like(x)
    portable.exp_into(x, out, np.empty_like(x), x.size)
    assert np.array_equal(bits(out), bits(expected))
    assert np.array_equal(bits(portable.exp_array(x.reshape(-1, 2)).ravel()), bits(expected))
    # the first n elements only
    n = 777
    part = np.full_like(x, -1.0)
    portable.exp_into(x, part, np.empty(n), n)
    assert np.array_equal(bits(part[:n]), bits(expected[:n])) and np.all(part[n:] == -1.0)


def test_sigmoid_into_has_the_scalar_bits():
    rng = np.random.default_rng(5)
    x = np.concatenate([rng.normal(scale=10.0, size=100_000), rng.uniform(-800, 800, 10_000),
                        EDGES, -EDGES])
    expected = np.empty_like(x)
    scalar_sigmoid(x, expected)
    out = np.empty_like(x)
    portable.sigmoid_into(x, out, np.empty_like(x), x.size)
    assert np.array_equal(bits(out), bits(expected))
    scalar = np.array([portable.sigmoid(v) for v in x[-2 * EDGES.size:]])
    assert np.array_equal(bits(scalar), bits(expected[-2 * EDGES.size:]))
    assert portable.sigmoid(-800.0) == 0.0 and portable.sigmoid(800.0) == 1.0


def test_log_is_glibc_and_within_one_ulp():
    rng = np.random.default_rng(6)
    x = np.concatenate([np.exp(rng.uniform(-700.0, 700.0, 1_000_000)),
                        rng.uniform(0.5, 2.0, 100_000),
                        [5e-324, 1e-310, np.finfo(np.float64).smallest_normal, 1.0,
                         np.finfo(np.float64).max]])
    result = portable.log_array(x)
    assert np.array_equal(bits(result[::1000]), bits([math.log(v) for v in x[::1000]]))
    error = ulps(result, x, np.log)
    error[result == 0.0] = 0.0                                 # log(1) = 0 exactly
    assert result[x == 1.0][0] == 0.0 and error.max() < 1.0  # measured: 0.514 ulp
    # numpy's log, at the baseline its loops are pinned to (numerics.py), is glibc's
    assert np.array_equal(bits(result), bits(np.log(x)))
    assert portable.log(2.0) == math.log(2.0)
    special = portable.log_array(np.array([0.0, -0.0, -1.0, np.inf, -np.inf, np.nan]))
    assert special[0] == special[1] == -math.inf and special[3] == math.inf
    assert np.all(np.isnan(special[[2, 4, 5]]))
