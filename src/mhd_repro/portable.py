"""The networks' elementary functions, with the same bits on every x86-64 CPU by
construction: numba kernels made of IEEE ``+ - * /`` alone (and glibc's ``log``).

Why not a library's ``exp``. The networks call ``exp`` about 150,000 times per loss
evaluation of a section predictor (its sigmoid layer of 30 on 4,800 samples), so its speed
bounds the off-line design, and its last bit is amplified by the design into a different
design. glibc's ``exp`` is correctly rounded in practice and the same on every CPU with AVX2
and FMA, but it is a scalar call (5-11 ns a value measured here) that no compiler can
vectorise, and it picks another code path on a CPU without FMA. numpy's and torch's
vectorised ``exp`` loops differ in their last bits between their AVX2 and AVX-512 builds.

So :func:`exp` is fdlibm's ``e_exp.c`` (Sun Microsystems, 1993; the algorithm of FreeBSD's
and musl's libm), written here:

    x = k ln2 + r,  k = round(x / ln2),  |r| <= ln2 / 2
        (Cody and Waite: r = (x - k ln2_hi) - k ln2_lo, ln2_hi with 32 trailing zero
         bits, so k ln2_hi is exact for |k| < 2^20 and x - k ln2_hi is exact)
    c = r - r^2 (P1 + r^2 (P2 + r^2 (P3 + r^2 (P4 + r^2 P5))))     (Remez, |error| < 2^-59)
    exp(r) = 1 - ((k ln2_lo - r c / (2 - c)) - (x - k ln2_hi))
    exp(x) = 2^k exp(r)                                  (exact: a power of two, no rounding)

fdlibm's error analysis bounds the result within 1 ulp of the true value; measured against
``np.exp`` in 80-bit extended precision, the largest error here is 0.89 ulp over 10^6
values in [-708, 709] (tests/test_portable.py), against 0.504 for glibc (about a tenth of
the results are not the nearest float64, which the 1-ulp bound allows). Every operation
is an IEEE ``+ - * /`` on float64, rounded to nearest, in an order the source fixes:
numba compiles without fast-math, so LLVM neither reassociates nor contracts ``a * b + c``
into a fused multiply-add (which would round once instead of twice); the bits are the
same on any CPU whatever its vector width, and the loop over an array (:func:`exp_into`)
vectorises: 3.2-3.8 ns a value against glibc's 7.6-15.5 ns, measured side by side here.
Only two steps differ from fdlibm's C, neither in its error bound: k is rounded to nearest
even by adding and subtracting 1.5 * 2^52 (fdlibm rounds half away from zero), so the loop
has no branch, and 2^k is built from its exponent bits (or ``ldexp``, exact) instead of
adding k to the exponent of the result. Outside [-708, 709], where the result overflows,
underflows or is subnormal, the scalar path takes over: infinity above 709.78, zero below
-745.13, and between -745.13 and -708 2^k exp(r) rounded once by ``ldexp``.

:func:`log` is glibc's (``math.log``): it is called on the states' features alone (three
values a state), never in a training loop, and glibc selects one FMA build of it on every
CPU with AVX2 and FMA (``numerics.py``). :func:`sigmoid_into` is 1 / (1 + exp(-x)).
"""

from __future__ import annotations

import math

import numba
import numpy as np

JIT = dict(cache=True, fastmath=False, error_model="numpy", nogil=True)
"""The options of every network kernel: cached, exact IEEE arithmetic (no fast-math),
numpy's division semantics (inf or nan, not an exception, so that a division does not stop
a loop from vectorising)."""

_INV_LN2 = 1.44269504088896338700e+00
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_P1 = 1.66666666666666019037e-01
_P2 = -2.77777777770155933842e-03
_P3 = 6.61375632143793436117e-05
_P4 = -1.65339022054652515390e-06
_P5 = 4.13813679705723846039e-08
_SHIFT = 6755399441055744.0          # 1.5 * 2^52: x + SHIFT - SHIFT rounds x to an integer
_SHIFT_BITS = 0x4338000000000000       # its bit pattern: bits(x + SHIFT) - this = round(x)
_OVERFLOW = 7.09782712893383973096e+02  # above: exp overflows
_UNDERFLOW = -7.45133219101941108420e+02  # below: exp underflows to zero
VECTOR_RANGE = (-708.0, 709.0)
"""Arguments whose 2^k is a normal number (|k| <= 1022): the vector loop's range."""


@numba.njit(inline='always', **JIT)
def _exp_r(x, kf):
    """exp(x - kf ln2) for the integer-valued kf (fdlibm's reduction and polynomial)."""
    hi = x - kf * _LN2_HI
    lo = kf * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    return 1.0 - ((lo - (r * c) / (2.0 - c)) - hi)


@numba.njit(**JIT)
def exp(x):
    """e^x of a float64 (module docstring): within 1 ulp, the same bits on every CPU."""
    if x != x:
        return x
    if x > _OVERFLOW:
        return math.inf
    if x < _UNDERFLOW:
        return 0.0
    kf = (x * _INV_LN2 + _SHIFT) - _SHIFT
    return math.ldexp(_exp_r(x, kf), int(kf))


@numba.njit(**JIT)
def exp_into(x, out, scratch, n):
    """out[:n] = exp(x[:n]), vectorised; the bits of :func:`exp` element by element.
    ``scratch``: a float64 array of at least n elements (it holds 2^k)."""
    lo, hi = VECTOR_RANGE
    bits = scratch.view(np.int64)
    for j in range(n):
        v = x[j]
        v = v if v > lo else lo
        v = v if v < hi else hi
        t = v * _INV_LN2 + _SHIFT
        out[j] = _exp_r(v, t - _SHIFT)
        scratch[j] = t
    for j in range(n):
        bits[j] = (bits[j] - _SHIFT_BITS + 1023) << 52
    for j in range(n):
        out[j] = out[j] * scratch[j]
    for j in range(n):
        if not lo <= x[j] <= hi:        # overflow, subnormal, zero or nan: the scalar path
            out[j] = exp(x[j])


@numba.njit(inline='always', **JIT)
def sigmoid_into(x, out, scratch, n):
    """out[:n] = 1 / (1 + exp(-x[:n])), vectorised (``scratch`` as :func:`exp_into`'s; x
    and out must be different arrays: the scalar fallback rereads x after out is written)."""
    lo, hi = VECTOR_RANGE
    bits = scratch.view(np.int64)
    for j in range(n):
        v = -x[j]
        v = v if v > lo else lo
        v = v if v < hi else hi
        t = v * _INV_LN2 + _SHIFT
        scratch[j] = t
        out[j] = _exp_r(v, t - _SHIFT)
    for j in range(n):
        bits[j] = (bits[j] - _SHIFT_BITS + 1023) << 52
    for j in range(n):
        out[j] = 1.0 / (1.0 + out[j] * scratch[j])
    for j in range(n):
        if not -hi <= x[j] <= -lo:
            out[j] = 1.0 / (1.0 + exp(-x[j]))


@numba.njit(**JIT)
def sigmoid(x):
    """1 / (1 + exp(-x)) of a float64, the bits of :func:`sigmoid_into`."""
    return 1.0 / (1.0 + exp(-x))


@numba.njit(**JIT)
def log(x):
    """Natural logarithm: glibc's (module docstring)."""
    return math.log(x)


@numba.njit(**JIT)
def _exp_array(x, out):
    scratch = np.empty(x.size)
    exp_into(x.reshape(-1), out.reshape(-1), scratch, x.size)


@numba.njit(**JIT)
def _log_array(x, out):
    flat, res = x.reshape(-1), out.reshape(-1)
    for j in range(flat.size):
        res[j] = math.log(flat[j])


def exp_array(x) -> np.ndarray:
    """exp of every element of a float64 array (any shape), by :func:`exp`."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    out = np.empty_like(x)
    _exp_array(x, out)
    return out


def log_array(x) -> np.ndarray:
    """log of every element of a float64 array (any shape), by :func:`log`."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    out = np.empty_like(x)
    with np.errstate(all="ignore"):
        _log_array(x, out)
    return out
