"""Levenberg-Marquardt on a Q network's flat weights (policy evaluation, Sec. V), as numba
kernels.

The semi-batch method of spec section 6: one damped Gauss-Newton step per time step on
the composite error of a window of samples, damping mu x10 on a rejected step and /10 on
an accepted one, never below ``floor`` (the problem is in standardised units, so a
fixed floor is meaningful); and a short batch fit at the end of an evaluation period.

The step is -(J^T J + mu I)^-1 J^T r. With fewer samples m than weights p (the semi-batch
window: 30 samples, 221 weights) it is solved in sample space by the push-through
identity (J^T J + mu I)^-1 J^T = J^T (J J^T + mu I)^-1, an m x m system; otherwise
(Case 3's frozen networks on 300 samples) in weight space. Either system is symmetric
positive definite (mu > 0) and solved by Cholesky (U^T U, the outer-product form whose
inner loops run along rows). Every sum has an order fixed by the data: the Gram matrix's
entries over the weights (or the samples) in index order, the Cholesky updates in pivot
order. ``tests/test_levenberg_marquardt.py`` checks the two spaces against each other
and the step against torch's solve.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from ..design import mlp
from ..portable import JIT


@dataclass
class Damping:
    """The LM damping of one network, carried from step to step."""

    mu: float = 1.0
    floor: float = 1e-2
    ceiling: float = 1e10

    def __post_init__(self):
        if not (self.mu > 0 and 0 < self.floor <= self.ceiling):
            raise ValueError(f"the LM damping must be positive with 0 < floor <= ceiling, "
                             f"got mu {self.mu}, floor {self.floor}, ceiling {self.ceiling}")


@numba.njit(**JIT)
def _update(target, f0, r0, f1, r1, f2, r2, f3, r3, start, end, sign):
    """target[k] += sign (f0 r0[k]), then f1 r1[k], f2 r2[k], f3 r3[k], for k in
    start..end: four rank-one updates fused into one pass, each element's operations in
    the order of four separate passes (the same bits, a quarter of the memory traffic)."""
    t, a, b, c, d = (target[start:end], r0[start:end], r1[start:end], r2[start:end],
                     r3[start:end])
    for k in range(end - start):
        v = t[k]
        v = v + sign * (f0 * a[k])
        v = v + sign * (f1 * b[k])
        v = v + sign * (f2 * c[k])
        v = v + sign * (f3 * d[k])
        t[k] = v


@numba.njit(**JIT)
def cholesky_solve(a, mu, b, out):
    """Solve (a + mu I) out = b for symmetric positive definite a + mu I, from the upper
    triangle of a (not modified).

    U^T U = a + mu I in the outer-product form: for each pivot j in order, the pivot row
    is divided by sqrt(u_jj), then every later row i loses u_ji times it; each element's
    updates come in pivot order. Four pivots are applied to the later rows in one pass
    (``_update``), once their own rows are done: the same operations in the same order.
    """
    n = a.shape[0]
    u = np.empty((n, n))
    for i in range(n):
        for k in range(i, n):
            u[i, k] = a[i, k]
        u[i, i] = u[i, i] + mu
    j = 0
    while j < n:
        block = min(4, n - j)
        for p in range(j, j + block):            # the panel: rows j..j+block-1
            d = np.sqrt(u[p, p])
            u[p, p] = d
            row = u[p]
            for k in range(p + 1, n):
                row[k] = row[k] / d
            for i in range(p + 1, j + block):
                f = row[i]
                target = u[i]
                for k in range(i, n):
                    target[k] = target[k] - f * row[k]
        for i in range(j + block, n):            # the trailing rows, four pivots at a time
            target = u[i]
            if block == 4:
                _update(target, u[j, i], u[j], u[j + 1, i], u[j + 1], u[j + 2, i], u[j + 2],
                        u[j + 3, i], u[j + 3], i, n, -1.0)
            else:
                for p in range(j, j + block):
                    f = u[p, i]
                    row = u[p]
                    for k in range(i, n):
                        target[k] = target[k] - f * row[k]
        j += block
    for i in range(n):                       # U^T y = b
        s = b[i]
        for k in range(i):
            s = s - u[k, i] * out[k]
        out[i] = s / u[i, i]
    for i in range(n - 1, -1, -1):           # U x = y
        s = out[i]
        for k in range(i + 1, n):
            s = s - u[i, k] * out[k]
        out[i] = s / u[i, i]


@numba.njit(**JIT)
def _gram(jac, sample_space, gram):
    """The upper triangle of J J^T (sample space) or J^T J (weight space) into ``gram``,
    each entry summed in index order (over the weights, or over the samples), four terms
    of the sum per pass (``_update``)."""
    m, p = jac.shape
    for i in range(gram.shape[0]):
        for k in range(gram.shape[0]):
            gram[i, k] = 0.0
    rows = jac.T.copy() if sample_space else jac    # the sum runs over these rows
    count, size = rows.shape
    c = 0
    while c + 4 <= count:
        r0, r1, r2, r3 = rows[c], rows[c + 1], rows[c + 2], rows[c + 3]
        for i in range(size):
            _update(gram[i], r0[i], r0, r1[i], r1, r2[i], r2, r3[i], r3, i, size, 1.0)
        c += 4
    for cc in range(c, count):
        r = rows[cc]
        for i in range(size):
            f = r[i]
            g = gram[i]
            for k in range(i, size):
                g[k] = g[k] + f * r[k]


@numba.njit(**JIT)
def _residuals(theta, x, y, nh, out, r):
    """r = f(theta, x) - y and its squared norm (in sample order)."""
    mlp.forward(theta, x, nh, 1, out, out, False)
    s = 0.0
    for a in range(x.shape[0]):
        r[a] = out[a, 0] - y[a]
        s = s + r[a] * r[a]
    return s


@numba.njit(**JIT)
def lm_step(theta, x, y, nh, mu, floor, ceiling, max_tries):
    """One Levenberg-Marquardt step on sum (f(theta, x) - y)^2 of a one-output network:
    theta is updated in place if a step is accepted. On rejection mu grows x10 and the
    step is retried up to ``max_tries`` times; on acceptance mu shrinks /10 (not below the
    floor). Returns (accepted, mu)."""
    m, p = x.shape[0], theta.size
    jac = np.empty((m, p))
    f = np.empty(m)
    mlp.jacobian(theta, x, nh, jac, f)
    r = np.empty(m)
    loss = 0.0
    for a in range(m):
        r[a] = f[a] - y[a]
        loss = loss + r[a] * r[a]
    sample_space = m < p
    size = m if sample_space else p
    gram = np.empty((size, size))
    _gram(jac, sample_space, gram)
    rhs = np.empty(size)
    if sample_space:
        for a in range(m):
            rhs[a] = -r[a]
    else:
        for i in range(p):
            rhs[i] = 0.0
        for a in range(m):
            ra = r[a]
            row = jac[a]
            for i in range(p):
                rhs[i] = rhs[i] - ra * row[i]
    solved = np.empty(size)
    step = np.empty(p)
    candidate = np.empty(p)
    out = np.empty((m, 1))
    r_new = np.empty(m)
    for _ in range(max_tries):
        cholesky_solve(gram, mu, rhs, solved)
        if sample_space:
            for i in range(p):
                step[i] = 0.0
            for a in range(m):
                s = solved[a]
                row = jac[a]
                for i in range(p):
                    step[i] = step[i] + s * row[i]
        else:
            for i in range(p):
                step[i] = solved[i]
        for i in range(p):
            candidate[i] = theta[i] + step[i]
        if _residuals(candidate, x, y, nh, out, r_new) < loss:
            mu = max(mu / 10.0, floor)
            for i in range(p):
                theta[i] = candidate[i]
            return True, mu
        mu = min(mu * 10.0, ceiling)
    return False, mu


@numba.njit(**JIT)
def lm_fit(theta, x, y, nh, mu, floor, ceiling, iterations, max_tries):
    """``iterations`` LM steps (the batch fit at the end of an evaluation period);
    returns mu."""
    for _ in range(iterations):
        _, mu = lm_step(theta, x, y, nh, mu, floor, ceiling, max_tries)
    return mu


MAX_TRIES = 8
"""Dampings tried per LM step before it is rejected."""


def _problem(theta: np.ndarray, x: np.ndarray, y: np.ndarray, hidden: int):
    """x and y as the kernels take them, after checking the shapes they do not check."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    if x.ndim != 2 or y.shape != (len(x),) or len(x) == 0:
        raise ValueError(f"LM samples: x must be (m, inputs) and y (m,), m > 0; got x "
                         f"{x.shape}, y {y.shape}")
    if theta.dtype != np.float64 or theta.shape != (mlp.size(x.shape[1], hidden, 1),):
        raise ValueError(f"LM weights: a {x.shape[1]}-{hidden}-1 network has "
                         f"{mlp.size(x.shape[1], hidden, 1)} float64 weights, got "
                         f"{theta.dtype} {theta.shape}")
    return x, y


def step(theta: np.ndarray, x: np.ndarray, y: np.ndarray, hidden: int, damping: Damping,
         max_tries: int = MAX_TRIES) -> bool:
    """:func:`lm_step` from Python: theta (updated in place), standardised inputs x
    (m, inputs) and targets y (m,); the damping is updated. Returns whether a step was
    accepted."""
    x, y = _problem(theta, x, y, hidden)
    accepted, damping.mu = lm_step(theta, x, y, hidden, damping.mu, damping.floor,
                                   damping.ceiling, max_tries)
    return accepted


def fit(theta: np.ndarray, x: np.ndarray, y: np.ndarray, hidden: int, damping: Damping,
        iterations: int, max_tries: int = MAX_TRIES) -> None:
    """:func:`lm_fit` from Python (theta updated in place, the damping carried)."""
    x, y = _problem(theta, x, y, hidden)
    damping.mu = lm_fit(theta, x, y, hidden, damping.mu, damping.floor, damping.ceiling,
                        iterations, max_tries)
