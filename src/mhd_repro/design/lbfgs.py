"""L-BFGS with a strong-Wolfe line search over a flat float64 weight vector: torch's
``torch.optim.LBFGS`` (torch 2.13, itself minFunc's algorithm), step for step, on numpy
arrays, with every vector reduction a numba loop in index order.

The off-line fits used torch's optimiser until the networks left torch (docs/time.md). The algorithm is kept as it was: the same history, the same first step
min(1, 1 / |g|_1), the same bracketing and zoom with cubic interpolation, the same
stopping tests (``tolerance_grad`` on max |g|, ``tolerance_change`` on the step and the
loss, at most 5/4 evaluations per iteration), so a fit converges as before; only the
arithmetic under it is new: every dot product and norm is a sequential sum in index order
(:func:`dot`), the same on every CPU, and the square root in the cubic interpolation is
the IEEE one (``math.sqrt``).
"""

from __future__ import annotations

import math
from typing import Callable

import numba
import numpy as np

from ..portable import JIT

Objective = Callable[[np.ndarray], tuple[float, np.ndarray]]
"""theta -> (loss, its gradient): the gradient a fresh array the optimiser may keep."""


@numba.njit(**JIT)
def dot(a, b):
    """a . b summed in index order."""
    s = 0.0
    for i in range(a.size):
        s = s + a[i] * b[i]
    return s


@numba.njit(**JIT)
def _abs_max(a):
    m = 0.0
    for i in range(a.size):
        v = abs(a[i])
        if v > m:
            m = v
    return m


@numba.njit(**JIT)
def _abs_sum(a):
    s = 0.0
    for i in range(a.size):
        s = s + abs(a[i])
    return s


@numba.njit(**JIT)
def _direction(g, dirs, steps, ro, count, oldest, h_diag, al, d):
    """The two-loop recursion: d = -H g with the ``count`` pairs stored from ring position
    ``oldest`` (torch's loop collapsed to one buffer)."""
    size = dirs.shape[0]
    for i in range(g.size):
        d[i] = -g[i]
    for m in range(count - 1, -1, -1):
        i = (oldest + m) % size
        al[m] = dot(steps[i], d) * ro[i]
        a = -al[m]
        y = dirs[i]
        for k in range(d.size):
            d[k] = d[k] + a * y[k]
    for k in range(d.size):
        d[k] = d[k] * h_diag
    for m in range(count):
        i = (oldest + m) % size
        be = dot(dirs[i], d) * ro[i]
        a = al[m] - be
        s = steps[i]
        for k in range(d.size):
            d[k] = d[k] + a * s[k]


def _cubic_interpolate(x1, f1, g1, x2, f2, g2, bounds=None):
    """torch's ``_cubic_interpolate``, with the IEEE square root."""
    if bounds is not None:
        xmin_bound, xmax_bound = bounds
    else:
        xmin_bound, xmax_bound = (x1, x2) if x1 <= x2 else (x2, x1)
    d1 = g1 + g2 - 3 * (f1 - f2) / (x1 - x2)
    d2_square = d1 ** 2 - g1 * g2
    if d2_square >= 0:
        d2 = math.sqrt(d2_square)
        if x1 <= x2:
            min_pos = x2 - (x2 - x1) * ((g2 + d2 - d1) / (g2 - g1 + 2 * d2))
        else:
            min_pos = x1 - (x1 - x2) * ((g1 + d2 - d1) / (g1 - g2 + 2 * d2))
        return min(max(min_pos, xmin_bound), xmax_bound)
    return (xmin_bound + xmax_bound) / 2.0


def _strong_wolfe(obj_func, t, d, f, g, gtd, c1=1e-4, c2=0.9, tolerance_change=1e-9,
                  max_ls=25):
    """torch's ``_strong_wolfe``: returns (f, g, t, evaluations)."""
    d_norm = _abs_max(d)
    f_new, g_new = obj_func(t)
    ls_func_evals = 1
    gtd_new = dot(g_new, d)
    t_prev, f_prev, g_prev, gtd_prev = 0, f, g, gtd
    done = False
    ls_iter = 0
    bracket_gtd = None
    while ls_iter < max_ls:
        if f_new > (f + c1 * t * gtd) or (ls_iter > 1 and f_new >= f_prev):
            bracket, bracket_f = [t_prev, t], [f_prev, f_new]
            bracket_g, bracket_gtd = [g_prev, g_new], [gtd_prev, gtd_new]
            break
        if abs(gtd_new) <= -c2 * gtd:
            bracket, bracket_f, bracket_g = [t], [f_new], [g_new]
            done = True
            break
        if gtd_new >= 0:
            bracket, bracket_f = [t_prev, t], [f_prev, f_new]
            bracket_g, bracket_gtd = [g_prev, g_new], [gtd_prev, gtd_new]
            break
        min_step = t + 0.01 * (t - t_prev)
        max_step = t * 10
        tmp = t
        t = _cubic_interpolate(t_prev, f_prev, gtd_prev, t, f_new, gtd_new,
                               bounds=(min_step, max_step))
        t_prev, f_prev, g_prev, gtd_prev = tmp, f_new, g_new, gtd_new
        f_new, g_new = obj_func(t)
        ls_func_evals += 1
        gtd_new = dot(g_new, d)
        ls_iter += 1
    if ls_iter == max_ls:
        bracket, bracket_f, bracket_g = [0, t], [f, f_new], [g, g_new]

    insuf_progress = False
    low_pos, high_pos = (0, 1) if bracket_f[0] <= bracket_f[-1] else (1, 0)
    while not done and ls_iter < max_ls:
        if abs(bracket[1] - bracket[0]) * d_norm < tolerance_change:
            break
        t = _cubic_interpolate(bracket[0], bracket_f[0], bracket_gtd[0],
                               bracket[1], bracket_f[1], bracket_gtd[1])
        eps = 0.1 * (max(bracket) - min(bracket))
        if min(max(bracket) - t, t - min(bracket)) < eps:
            if insuf_progress or t >= max(bracket) or t <= min(bracket):
                if abs(t - max(bracket)) < abs(t - min(bracket)):
                    t = max(bracket) - eps
                else:
                    t = min(bracket) + eps
                insuf_progress = False
            else:
                insuf_progress = True
        else:
            insuf_progress = False
        f_new, g_new = obj_func(t)
        ls_func_evals += 1
        gtd_new = dot(g_new, d)
        ls_iter += 1
        if f_new > (f + c1 * t * gtd) or f_new >= bracket_f[low_pos]:
            bracket[high_pos], bracket_f[high_pos] = t, f_new
            bracket_g[high_pos], bracket_gtd[high_pos] = g_new, gtd_new
            low_pos, high_pos = (0, 1) if bracket_f[0] <= bracket_f[1] else (1, 0)
        else:
            if abs(gtd_new) <= -c2 * gtd:
                done = True
            elif gtd_new * (bracket[high_pos] - bracket[low_pos]) >= 0:
                bracket[high_pos], bracket_f[high_pos] = bracket[low_pos], bracket_f[low_pos]
                bracket_g[high_pos] = bracket_g[low_pos]
                bracket_gtd[high_pos] = bracket_gtd[low_pos]
            bracket[low_pos], bracket_f[low_pos] = t, f_new
            bracket_g[low_pos], bracket_gtd[low_pos] = g_new, gtd_new
    t = bracket[low_pos]
    return bracket_f[low_pos], bracket_g[low_pos], t, ls_func_evals


def minimise(objective: Objective, theta: np.ndarray, max_iter: int, history_size: int = 20,
             tolerance_grad: float = 1e-10, tolerance_change: float = 1e-14,
             lr: float = 1.0) -> tuple[np.ndarray, int]:
    """Minimise ``objective`` from ``theta`` (not modified) by L-BFGS with a strong-Wolfe
    line search, torch's ``LBFGS(lr, max_iter, history_size, tolerance_grad,
    tolerance_change, line_search_fn="strong_wolfe").step``.
    Returns (the final theta, the number of objective evaluations)."""
    x = np.array(theta, dtype=np.float64)
    max_eval = max_iter * 5 // 4
    loss, g = objective(x)
    current_evals = 1
    if _abs_max(g) <= tolerance_grad:
        return x, current_evals
    p = x.size
    dirs, steps = np.empty((history_size, p)), np.empty((history_size, p))
    ro, al = np.empty(history_size), np.empty(history_size)
    count, oldest, h_diag = 0, 0, 1.0
    d = np.empty(p)
    t = 0.0
    prev_g = None
    n_iter = 0
    while n_iter < max_iter:
        n_iter += 1
        if n_iter == 1:
            np.negative(g, out=d)
        else:
            y = g - prev_g
            s = d * t
            ys = dot(y, s)
            if ys > 1e-10:
                slot = (oldest + count) % history_size
                if count == history_size:
                    oldest = (oldest + 1) % history_size
                else:
                    count += 1
                dirs[slot], steps[slot], ro[slot] = y, s, 1.0 / ys
                h_diag = ys / dot(y, y)
            _direction(g, dirs, steps, ro, count, oldest, h_diag, al, d)
        prev_g = g
        prev_loss = loss
        t = min(1.0, 1.0 / _abs_sum(g)) * lr if n_iter == 1 else lr
        gtd = dot(g, d)
        if gtd > -tolerance_change:
            break
        direction = d.copy()
        loss, g, t, ls_evals = _strong_wolfe(lambda step: objective(x + step * direction),
                                             t, direction, loss, g, gtd,
                                             max_ls=max_eval - current_evals)
        x = x + t * direction
        opt_cond = _abs_max(g) <= tolerance_grad
        current_evals += ls_evals
        if n_iter == max_iter or current_evals >= max_eval or opt_cond:
            break
        if _abs_max(direction * t) <= tolerance_change:
            break
        if abs(loss - prev_loss) < tolerance_change:
            break
    return x, current_evals
