"""Exact gradient of a pass's cost J (Eq. 3) with respect to its beam currents.

Method: a discrete adjoint of the plant's own RK4 scheme with the step sequence frozen.
The forward sweep repeats ``kernels.integrate_pass`` step for step (same ``group_step``,
``rk4``, ``flowing`` and bisection, so it returns the plant's J to the last bit) and
records the state at the start of every step, the step length h and the group. The
backward sweep carries the adjoint lambda = dJ/dy from the exit to the inlet through the
four RK4 stages of each step (stages recomputed from the recorded start state), using a
hand-written vector-Jacobian product of ``kernels.rhs``; every stage's dependence on the
group's current j_b accumulates into dJ/dj_b of that group. Cost: one forward pass plus
about three passes' worth of arithmetic, for all 100 components at once.

Why this method. Complex step or finite differences need one pass per component (100
passes per gradient); forward sensitivities carry a 5 x 100 matrix along the channel.
The adjoint gives all 100 for the price of a few passes, which keeps the 18 optimisations
of the true-optimum reference to seconds. Why frozen steps: the plant's step length
depends on the state and the current (it follows the local n_e relaxation length), and
the number of steps per group jumps by one as it moves, so J(j_b) of the discrete
scheme is smooth only piecewise, with jumps of the size of its truncation error. The
frozen-step derivative is the exact derivative of the smooth branch the current profile
sits on (what an optimiser needs); it differs from the derivative of the underlying ODE
only by the derivative of the truncation error, far below the finite-difference noise
floor of the adaptive scheme (measured in ``tests/test_gradient.py``).

Choking: where M reaches M_choke the pass ends inside a step of length h_c found by
bisection, x_choke = x_start + h_c, and J = J_int + p1 (M_choke - M_e)^2 + r2 (L -
x_choke)/L. h_c depends on the currents through M^2(y(h_c)) = M_choke^2 (implicit
function theorem), which the backward sweep adds to the adjoint of the last step, with
d y / d h_c from a complex step of ``kernels.rk4``. The choked branch's gradient is then
exact too, so the optimiser sees a finite cost and a meaningful slope on the cliff.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .kernels import (B2, FASTMATH, GAMMA, ION, K, LG, Q1, QB, R1AG2, SIGMA, choke_step,
                      flowing, group_step, rhs, rk4)
from .plant import Plant

MAX_STEPS = 60_000
"""Steps recorded per pass; the plant takes ~1,000-6,000 (more only near choking)."""

# Layout of cost_par (``CostGradientKernel.cost_par``): the weights p1 and r2 of Eq. 3,
# the exit Mach target M_e and the channel length L.
P1, MACH_TARGET, R2, CHANNEL = range(4)

# Layout of a pass's row of ``out``, the results ``_pass_gradient`` writes besides dJ/dj_b.
OUT_COST, OUT_MACH, OUT_CHOKED, OUT_X_CHOKE, OUT_STEPS = range(5)
OUT_SIZE = 5
OVERFLOW = -1
"""out[OUT_STEPS] (and ``_forward_sweep``'s step count) of a pass that needs more than
``MAX_STEPS`` steps: the record overflowed, nothing else was computed."""

COMPLEX_STEP = 1e-30
"""Imaginary step length for dPhi/dh at the choke (exact to rounding: no subtraction)."""
INVERSE_COMPLEX_STEP = 1e30
"""1 / COMPLEX_STEP as a literal (the division rounds to another float)."""


@numba.njit(cache=True, fastmath=FASTMATH)
def rhs_vjp(rho, v, P, n, j, beta, c, a_rho, a_v, a_P, a_n, a_J):
    """Vector-Jacobian product of ``kernels.rhs``: seeds a (adjoints of drho, dv, dP, dn_e,
    dJ) to (a . d rhs / d rho, ... / d v, ... / d P, ... / d n_e, ... / d j_b).

    Reverse mode, line by line through ``kernels.rhs`` (checked against a complex step of
    ``kernels.rhs`` itself in the tests).
    """
    g = c[GAMMA]
    k = c[K]
    b2 = c[B2]
    sigma = c[SIGMA] * n / rho
    q_beam = c[QB] * j
    lorentz = -sigma * v * b2 * (1.0 - k)
    p_el = k * (1.0 - k) * sigma * v * v * b2
    mach2 = rho * v * v / (g * P)
    num = (g - 1.0) / g * (q_beam - p_el) - v * lorentz
    den = P * (1.0 - mach2)
    dv = num / den
    dlnv = dv / v
    net = q_beam - p_el
    # adjoints of the intermediates, accumulated output by output
    b_rho = 0.0
    b_v = 0.0
    b_P = 0.0
    b_n = 0.0
    b_j = 2.0 * c[R1AG2] * j * a_J
    # dJ = q1 net / (rho v) + r1 a_g^2 j^2
    b_net = a_J * c[Q1] / (rho * v)
    b_rho -= a_J * c[Q1] * net / (rho * rho * v)
    b_v -= a_J * c[Q1] * net / (rho * v * v)
    # dn = (q_beam ion - beta n^2) / v - n dlnv
    b_qb = a_n * c[ION] / v
    b_n += a_n * (-2.0 * beta * n / v - dlnv)
    b_v -= a_n * (q_beam * c[ION] - beta * n * n) / (v * v)
    b_dlnv = -a_n * n
    # dP = lorentz - rho v dv
    b_lor = a_P
    b_rho -= a_P * v * dv
    b_v -= a_P * rho * dv
    b_dv = -a_P * rho * v
    # drho = -rho dlnv
    b_rho -= a_rho * dlnv
    b_dlnv -= a_rho * rho
    # dlnv = dv / v
    b_dv += b_dlnv / v + a_v
    b_v -= b_dlnv * dlnv / v
    # dv = num / den
    b_num = b_dv / den
    b_den = -b_dv * dv / den
    b_P += b_den * (1.0 - mach2)
    b_m2 = -b_den * P
    b_rho += b_m2 * mach2 / rho
    b_v += b_m2 * 2.0 * mach2 / v
    b_P -= b_m2 * mach2 / P
    # num = (g-1)/g net - v lorentz
    b_net += b_num * (g - 1.0) / g
    b_v -= b_num * lorentz
    b_lor -= b_num * v
    # net = q_beam - p_el
    b_qb += b_net
    b_pel = -b_net
    # p_el = k (1-k) b2 sigma v^2 ; lorentz = -(1-k) b2 sigma v
    b_sigma = b_pel * k * (1.0 - k) * b2 * v * v - b_lor * (1.0 - k) * b2 * v
    b_v += b_pel * 2.0 * p_el / v + b_lor * lorentz / v
    # sigma = c n / rho ; q_beam = c j
    b_n += b_sigma * c[SIGMA] / rho
    b_rho -= b_sigma * sigma / rho
    b_j += b_qb * c[QB]
    return b_rho, b_v, b_P, b_n, b_j


@numba.njit(cache=True, fastmath=FASTMATH)
def _rk4_vjp(y, j, beta, c, h, lam):
    """Adjoint of one frozen-h RK4 step: lam = dJ/dy(end) -> (dJ/dy(start), dJ/dj_b)."""
    k1 = rhs(y[0], y[1], y[2], y[3], j, beta, c)
    s2 = (y[0] + 0.5 * h * k1[0], y[1] + 0.5 * h * k1[1], y[2] + 0.5 * h * k1[2],
          y[3] + 0.5 * h * k1[3])
    k2 = rhs(s2[0], s2[1], s2[2], s2[3], j, beta, c)
    s3 = (y[0] + 0.5 * h * k2[0], y[1] + 0.5 * h * k2[1], y[2] + 0.5 * h * k2[2],
          y[3] + 0.5 * h * k2[3])
    k3 = rhs(s3[0], s3[1], s3[2], s3[3], j, beta, c)
    s4 = (y[0] + h * k3[0], y[1] + h * k3[1], y[2] + h * k3[2], y[3] + h * k3[3])
    w = h / 6.0
    # y_end = y + w (k1 + 2 k2 + 2 k3 + k4); stage i's input is y + (h or h/2) k_{i-1}
    g4 = rhs_vjp(s4[0], s4[1], s4[2], s4[3], j, beta, c,
                 w * lam[0], w * lam[1], w * lam[2], w * lam[3], w * lam[4])
    g3 = rhs_vjp(s3[0], s3[1], s3[2], s3[3], j, beta, c,
                 2 * w * lam[0] + h * g4[0], 2 * w * lam[1] + h * g4[1],
                 2 * w * lam[2] + h * g4[2], 2 * w * lam[3] + h * g4[3], 2 * w * lam[4])
    g2 = rhs_vjp(s2[0], s2[1], s2[2], s2[3], j, beta, c,
                 2 * w * lam[0] + 0.5 * h * g3[0], 2 * w * lam[1] + 0.5 * h * g3[1],
                 2 * w * lam[2] + 0.5 * h * g3[2], 2 * w * lam[3] + 0.5 * h * g3[3],
                 2 * w * lam[4])
    g1 = rhs_vjp(y[0], y[1], y[2], y[3], j, beta, c,
                 w * lam[0] + 0.5 * h * g2[0], w * lam[1] + 0.5 * h * g2[1],
                 w * lam[2] + 0.5 * h * g2[2], w * lam[3] + 0.5 * h * g2[3], w * lam[4])
    # the cost integral J enters no rhs: its adjoint passes through unchanged
    lam_start = (lam[0] + g1[0] + g2[0] + g3[0] + g4[0], lam[1] + g1[1] + g2[1] + g3[1] + g4[1],
                 lam[2] + g1[2] + g2[2] + g3[2] + g4[2], lam[3] + g1[3] + g2[3] + g3[3] + g4[3],
                 lam[4])
    return lam_start, g1[4] + g2[4] + g3[4] + g4[4]


# The pieces of ``_pass_gradient``: inlined into it (numba inline="always"), so the pass
# still compiles to one function (called, they cost ~1 % more time), with the operations
# of the single function they were cut from, in its order (its results to the last bit).
@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def _forward_sweep(w0, currents, beta, c, ys, hs, gs):
    """``kernels.integrate_pass``'s loop from the inlet state w0, recording every step.

    Step s starts from ys[s] (the state y = (rho, v, P, n_e, J integral)), is hs[s] long
    and lies in group gs[s]; a choking pass's last step is the partial one, to the choke.
    Returns (exit state, steps, choked, x_choke), exit state at the choke if choked and
    x_choke NaN if not; steps is ``OVERFLOW`` if the pass needs more steps than the
    record holds.
    """
    capacity = hs.shape[0]
    y = (w0[0], w0[1], w0[2], w0[3], 0.0)
    n_steps = 0
    for g in range(currents.shape[0]):
        j = currents[g]
        x = 0.0
        length = c[LG]
        while x < length:
            if n_steps == capacity:
                return y, OVERFLOW, False, np.nan
            k1 = rhs(y[0], y[1], y[2], y[3], j, beta, c)
            h = group_step(y, k1, j, beta, c, length - x)
            y_new = rk4(y[0], y[1], y[2], y[3], y[4], k1, j, beta, c, h)
            for i in range(5):
                ys[n_steps, i] = y[i]
            gs[n_steps] = g
            hs[n_steps] = h
            n_steps += 1
            if not flowing(y_new, c):
                h_choke, y_choke = choke_step(y, k1, j, beta, c, h)
                hs[n_steps - 1] = h_choke
                return y_choke, n_steps, True, g * length + x + h_choke
            y = y_new
            x = length if h == length - x else x + h
    return y, n_steps, False, np.nan


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def _exit_cost(y, choked, x_choke, c, cost_par):
    """(J, exit Mach M, M^2) of the exit state y: J = J_int + p1 (M - M_e)^2, plus
    r2 (L - x_choke) / L if the pass choked."""
    mach2 = y[0] * y[1] * y[1] / (c[GAMMA] * y[2])
    mach = np.sqrt(mach2)
    cost = y[4] + cost_par[P1] * (mach - cost_par[MACH_TARGET]) ** 2
    if choked:
        cost += cost_par[R2] * (cost_par[CHANNEL] - x_choke) / cost_par[CHANNEL]
    return cost, mach, mach2


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def _exit_adjoint(y, mach, cost_par):
    """lambda = dJ/dy at the exit state y: the exit term p1 (M - M_e)^2 with
    M = v sqrt(rho / (gamma P)), and 1 for the cost integral J_int."""
    dm = 2.0 * cost_par[P1] * (mach - cost_par[MACH_TARGET]) * mach
    return (dm / (2.0 * y[0]), dm / y[1], -dm / (2.0 * y[2]), 0.0, 1.0)


@numba.njit(cache=True, fastmath=FASTMATH, inline="always")
def _through_choke(y_s, j, beta, c, h_c, lam, y_choke, mach2, cost_par):
    """The adjoint lam of the choke state, moved onto the end of the last (partial) step
    from y_s, whose length h_c depends on y_s and j_b: h_c solves M^2(Phi(y_s, j, h_c)) =
    M_choke^2, so dJ/dtheta = (lam - sc grad M^2)^T dPhi/dtheta with
    sc = (lam^T dPhi/dh - r2 / L) / (grad M^2 . dPhi/dh); dPhi/dh by a complex step of
    ``kernels.rk4``, grad M^2 at the choke state (M^2 = mach2 there).
    """
    k1 = rhs(y_s[0], y_s[1], y_s[2], y_s[3], j, beta, c)
    dy = rk4(y_s[0], y_s[1], y_s[2], y_s[3], y_s[4], k1, j, beta, c,
             complex(h_c, COMPLEX_STEP))
    dphi = (dy[0].imag * INVERSE_COMPLEX_STEP, dy[1].imag * INVERSE_COMPLEX_STEP,
            dy[2].imag * INVERSE_COMPLEX_STEP, dy[3].imag * INVERSE_COMPLEX_STEP,
            dy[4].imag * INVERSE_COMPLEX_STEP)
    gm = (mach2 / y_choke[0], 2.0 * mach2 / y_choke[1], -mach2 / y_choke[2])
    gm_dphi = gm[0] * dphi[0] + gm[1] * dphi[1] + gm[2] * dphi[2]
    lam_dphi = (lam[0] * dphi[0] + lam[1] * dphi[1] + lam[2] * dphi[2]
                + lam[3] * dphi[3] + lam[4] * dphi[4])
    sc = (lam_dphi - cost_par[R2] / cost_par[CHANNEL]) / gm_dphi
    return (lam[0] - sc * gm[0], lam[1] - sc * gm[1], lam[2] - sc * gm[2], lam[3], lam[4])


@numba.njit(cache=True, fastmath=FASTMATH, nogil=True)
def _pass_gradient(w0, currents, beta, c, cost_par, ys, hs, gs, grad, out):
    """Cost, exit Mach and dJ/dj_b of one pass (into grad, (groups,)).

    cost_par is laid out as (P1, MACH_TARGET, R2, CHANNEL); ys (MAX, 5), hs (MAX,), gs
    (MAX,) receive the step record (``_forward_sweep``); out (OUT_SIZE,) receives J, exit
    Mach, choked (1.0 or 0.0), x_choke and the steps at OUT_COST ... OUT_STEPS, or only
    out[OUT_STEPS] = OVERFLOW if the record overflows (grad is then left as it was).
    """
    y_exit, steps, choked, x_choke = _forward_sweep(w0, currents, beta, c, ys, hs, gs)
    if steps == OVERFLOW:
        out[OUT_STEPS] = OVERFLOW
        return
    cost, mach, mach2 = _exit_cost(y_exit, choked, x_choke, c, cost_par)
    out[OUT_COST] = cost
    out[OUT_MACH] = mach
    out[OUT_CHOKED] = 1.0 if choked else 0.0
    out[OUT_X_CHOKE] = x_choke
    out[OUT_STEPS] = steps
    # backward sweep: lam = dJ/dy carried from the exit to the inlet, step by step
    lam = _exit_adjoint(y_exit, mach, cost_par)
    for g in range(currents.shape[0]):
        grad[g] = 0.0
    for s in range(steps - 1, -1, -1):
        y_s = (ys[s, 0], ys[s, 1], ys[s, 2], ys[s, 3], ys[s, 4])
        j = currents[gs[s]]
        if choked and s == steps - 1:
            lam = _through_choke(y_s, j, beta, c, hs[s], lam, y_exit, mach2, cost_par)
        lam, dj = _rk4_vjp(y_s, j, beta, c, hs[s], lam)
        grad[gs[s]] += dj


@numba.njit(parallel=True, cache=True, fastmath=FASTMATH)
def _batch_gradient(w0, currents, beta, c, cost_par, ys, hs, gs, grad, out):
    for b in numba.prange(w0.shape[0]):
        _pass_gradient(w0[b], currents[b], beta, c, cost_par, ys[b], hs[b], gs[b], grad[b],
                       out[b])


@dataclass(frozen=True)
class CostGradient:
    """Cost of passes and its gradient with respect to the beam currents."""

    cost: np.ndarray
    """(batch,) J of Eq. 3, as ``Plant.run`` computes it."""
    gradient: np.ndarray
    """(batch, groups) dJ/dj_b, per A/m^2."""
    exit_mach: np.ndarray
    """(batch,) exit Mach number (at the choke if choked)."""
    choked: np.ndarray
    """(batch,) bool."""
    x_choke: np.ndarray
    """(batch,) choke position, m; NaN if not choked."""
    steps: np.ndarray
    """(batch,) RK4 steps of the forward sweep."""


class CostGradientKernel:
    """Reusable buffers for the adjoint gradient of one plant's passes.

    Parameters
    ----------
    plant : Plant
        The nominal model or the actual plant.
    batch : int
        Passes per call (one buffer of ``MAX_STEPS`` recorded steps each).
    """

    def __init__(self, plant: Plant, batch: int = 1):
        self.plant = plant
        cost = plant.config.cost
        self.cost_par = np.array([cost.p1, cost.exit_mach_target, cost.r2,
                                  plant.config.channel.length])
        self._ys = np.empty((batch, MAX_STEPS, 5))
        self._hs = np.empty((batch, MAX_STEPS))
        self._gs = np.empty((batch, MAX_STEPS), np.int64)
        self.batch = batch

    def single(self, inlet: np.ndarray, currents: np.ndarray) -> tuple[float, np.ndarray]:
        """(J, dJ/dj_b (groups,)) of one pass; releases the GIL (threads may share a plant).

        Parameters
        ----------
        inlet : ndarray, shape (4,)
            Inlet state w(0).
        currents : ndarray, shape (groups,)
            j_b of each group, A/m^2 (clipped to the allowed range).
        """
        currents = np.ascontiguousarray(self.plant.clip_currents(currents))
        grad = np.empty(len(currents))
        out = np.empty(OUT_SIZE)
        _pass_gradient(np.ascontiguousarray(inlet, float), currents, self.plant.beta,
                       self.plant.constants, self.cost_par, self._ys[0], self._hs[0],
                       self._gs[0], grad, out)
        if out[OUT_STEPS] == OVERFLOW:
            raise RuntimeError(f"pass needs more than {MAX_STEPS} RK4 steps")
        return float(out[OUT_COST]), grad

    def step_record(self, row: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """(h (steps,) m, group (steps,)) of the last call's pass ``row``: the frozen
        step sequence the gradient differentiates (the last one ends at a choke)."""
        return self._hs[row, :steps].copy(), self._gs[row, :steps].copy()

    def __call__(self, inlet: np.ndarray, currents: np.ndarray) -> CostGradient:
        """Cost and gradient of a batch: inlet (batch, 4), currents (batch, groups) A/m^2."""
        inlet = np.ascontiguousarray(np.atleast_2d(inlet), float)
        currents = np.ascontiguousarray(np.atleast_2d(self.plant.clip_currents(currents)))
        batch = len(currents)
        if batch > self.batch or inlet.shape != (batch, 4):
            raise ValueError(f"need inlet ({batch}, 4) and at most {self.batch} passes")
        grad = np.empty(currents.shape)
        out = np.empty((batch, OUT_SIZE))
        _batch_gradient(inlet, currents, self.plant.beta, self.plant.constants,
                        self.cost_par, self._ys, self._hs, self._gs, grad, out)
        if np.any(out[:, OUT_STEPS] == OVERFLOW):
            raise RuntimeError(f"a pass needs more than {MAX_STEPS} RK4 steps")
        return CostGradient(out[:, OUT_COST], grad, out[:, OUT_MACH], out[:, OUT_CHOKED] > 0.5,
                            out[:, OUT_X_CHOKE], out[:, OUT_STEPS].astype(np.int64))


def cost_gradient(plant: Plant, inlet: np.ndarray, currents: np.ndarray) -> CostGradient:
    """J (Eq. 3) and dJ/dj_b of a batch of passes by the discrete adjoint.

    Parameters
    ----------
    plant : Plant
    inlet : ndarray, shape (batch, 4)
        Inlet states w(0).
    currents : ndarray, shape (batch, groups)
        Beam current densities j_b, A/m^2.
    """
    currents = np.atleast_2d(currents)
    return CostGradientKernel(plant, len(currents))(inlet, currents)
