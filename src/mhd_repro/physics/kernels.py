"""The plant's numba kernels: the equations (``rhs``), one RK4 step, the step control and
the batched integration of passes (spec sections 1-3; the numerics are described in
``plant.py``). ``plant.Plant`` calls them; ``gradient.py`` repeats their forward loop step
for step (it calls ``rhs``, ``rk4``, ``flowing``, ``group_step`` and ``choke_step``)
and reads the same constants vector.

The kernels take the plant's constants as one float vector ``c`` (``pack_constants``),
read through the layout indices below (``c[GAMMA]`` ...): numba compiles a global int as
a constant.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from ..config import Config
from .constants import AIR_MOLECULE_MASS, ELEMENTARY_CHARGE

# No fast-math: with it (even without 'nnan'/'ninf') a kernel compiled in the running
# process and the same kernel loaded from numba's cache gave results differing in the last
# bits, so a fresh clone's first run differed from its second and training amplified that
# into a different design. Exact IEEE arithmetic costs ~10% of throughput.
FASTMATH = False

# Layout of the constants vector the kernels read (``pack_constants``).
(GAMMA, SIGMA, B2, K, QB, ION, Q1, R1AG2, MC2, RELAX, TRANS, NEAR, HMAX, CHOKE,
 HMIN, TOL, LG) = range(17)


# The plasma's closures, one home each: the kernels and the validation stage call these
# (numba compiles them for scalars and for numpy arrays alike, with the same operations in
# the same order).
@numba.njit(cache=True, fastmath=FASTMATH)
def conductivity(rho, n, c):
    """sigma = e n_e muN / N with N = rho / m_air, S/m."""
    return c[SIGMA] * n / rho


@numba.njit(cache=True, fastmath=FASTMATH)
def electrical_power(sigma, v, c):
    """P_el = k (1 - k) sigma v^2 B^2, W/m^3, the power the load extracts."""
    k = c[K]
    return k * (1.0 - k) * sigma * v * v * c[B2]


@numba.njit(cache=True, fastmath=FASTMATH)
def equilibrium_density(j, beta, c):
    """n_eq = sqrt(j_b eps_b / (Z e Y beta)), 1/m^3: where ionization by a current j_b
    (A/m^2) balances recombination beta (m^3/s)."""
    return math.sqrt(c[QB] * j * c[ION] / beta)


@numba.njit(cache=True, fastmath=FASTMATH)
def rhs(rho, v, P, n, j, beta, c):
    """dw/dx and the cost integrand for one pass; returns (drho, dv, dP, dn_e, dJ)."""
    g = c[GAMMA]
    k = c[K]
    sigma = conductivity(rho, n, c)
    q_beam = c[QB] * j                             # Q_b = j_b eps_b / Z
    lorentz = -sigma * v * c[B2] * (1.0 - k)       # S_F
    p_el = electrical_power(sigma, v, c)
    mach2 = rho * v * v / (g * P)
    dv = ((g - 1.0) / g * (q_beam - p_el) - v * lorentz) / (P * (1.0 - mach2))
    dlnv = dv / v
    drho = -rho * dlnv
    dP = lorentz - rho * v * dv
    dn = (q_beam * c[ION] - beta * n * n) / v - n * dlnv
    dJ = c[Q1] * (q_beam - p_el) / (rho * v) + c[R1AG2] * j * j   # Eq. 3 integrand
    return drho, dv, dP, dn, dJ


@numba.njit(cache=True, fastmath=FASTMATH)
def rk4(y0, y1, y2, y3, y4, k1, j, beta, c, h):
    """One classic RK4 step of length h from y = (y0..y4) = [rho, v, P, n_e, J], with
    k1 = rhs(y) given; returns the new y."""
    a = rhs(y0 + 0.5 * h * k1[0], y1 + 0.5 * h * k1[1], y2 + 0.5 * h * k1[2],
            y3 + 0.5 * h * k1[3], j, beta, c)
    b = rhs(y0 + 0.5 * h * a[0], y1 + 0.5 * h * a[1], y2 + 0.5 * h * a[2],
            y3 + 0.5 * h * a[3], j, beta, c)
    d = rhs(y0 + h * b[0], y1 + h * b[1], y2 + h * b[2], y3 + h * b[3], j, beta, c)
    s = h / 6.0
    return (y0 + s * (k1[0] + 2.0 * a[0] + 2.0 * b[0] + d[0]),
            y1 + s * (k1[1] + 2.0 * a[1] + 2.0 * b[1] + d[1]),
            y2 + s * (k1[2] + 2.0 * a[2] + 2.0 * b[2] + d[2]),
            y3 + s * (k1[3] + 2.0 * a[3] + 2.0 * b[3] + d[3]),
            y4 + s * (k1[4] + 2.0 * a[4] + 2.0 * b[4] + d[4]))


@numba.njit(cache=True, fastmath=FASTMATH)
def flowing(y, c):
    """True while the step result is finite and above the choking Mach number."""
    if not (math.isfinite(y[0]) and math.isfinite(y[1]) and math.isfinite(y[2])
            and math.isfinite(y[3]) and y[0] > 0.0 and y[2] > 0.0):
        return False
    return y[0] * y[1] * y[1] / (c[GAMMA] * y[2]) >= c[MC2]


@numba.njit(cache=True, fastmath=FASTMATH)
def step_size(y, k1, j, beta, c):
    n_eq = equilibrium_density(j, beta, c)
    lam = 2.0 * beta * max(y[3], n_eq) / y[1]
    # On the slow manifold (n_e within a few per cent of n_eq) RK4 only needs stability
    # and the slow drift; inside the transient that opens a group it must resolve it.
    fraction = c[RELAX] if abs(y[3] - n_eq) < c[NEAR] * n_eq else c[TRANS]
    h = c[HMAX]
    if lam * h > fraction:
        h = fraction / lam
    mach2 = y[0] * y[1] * y[1] / (c[GAMMA] * y[2])
    dmach2 = mach2 * (2.0 * k1[1] / y[1] + k1[0] / y[0] - k1[2] / y[2])
    if dmach2 < 0.0:
        h_choke = max(c[CHOKE] * (mach2 - c[MC2]) / -dmach2, c[HMIN])
        h = min(h, h_choke)
    return h


@numba.njit(cache=True, fastmath=FASTMATH)
def group_step(y, k1, j, beta, c, remaining):
    """The step inside a group: never past its end, and leaving no sliver before it (a
    step that would stop within a quarter step of the boundary goes to the boundary)."""
    h = step_size(y, k1, j, beta, c)
    if h >= remaining or remaining - h < 0.25 * h:
        return remaining
    return h


@numba.njit(cache=True, fastmath=FASTMATH)
def choke_step(y, k1, j, beta, c, h):
    """The step of length h from y crossed M_choke: bisect its length to the crossing.

    Returns (length, state there); the state is y itself if even the shortest trial chokes.
    """
    lo, hi = 0.0, h
    y_new = y
    while hi - lo > c[TOL]:
        mid = 0.5 * (lo + hi)
        trial = rk4(y[0], y[1], y[2], y[3], y[4], k1, j, beta, c, mid)
        if flowing(trial, c):
            lo = mid
            y_new = trial
        else:
            hi = mid
    return lo, y_new


@numba.njit(cache=True, fastmath=FASTMATH)
def integrate_pass(b, w0, currents, beta, c, states, choked, x_choke, choke_state, steps):
    """Integrate pass b from w0[b] over the groups of currents[b] (see ``propagate``)."""
    groups = currents.shape[1]
    y = (w0[b, 0], w0[b, 1], w0[b, 2], w0[b, 3], 0.0)
    for i in range(5):
        states[b, 0, i] = y[i]
    choked[b] = False
    n_steps = 0
    for g in range(groups):
        j = currents[b, g]
        x = 0.0
        length = c[LG]
        while x < length:
            k1 = rhs(y[0], y[1], y[2], y[3], j, beta[b], c)
            h = group_step(y, k1, j, beta[b], c, length - x)
            y_new = rk4(y[0], y[1], y[2], y[3], y[4], k1, j, beta[b], c, h)
            n_steps += 1
            if not flowing(y_new, c):
                lo, y_new = choke_step(y, k1, j, beta[b], c, h)
                choked[b] = True
                x_choke[b] = g * length + x + lo
                for i in range(5):
                    choke_state[b, i] = y_new[i]
                break
            y = y_new
            x = length if h == length - x else x + h
        if choked[b]:
            for gg in range(g + 1, groups + 1):
                for i in range(5):
                    states[b, gg, i] = np.nan
            break
        for i in range(5):
            states[b, g + 1, i] = y[i]
    steps[b] = n_steps


@numba.njit(parallel=True, cache=True, fastmath=FASTMATH)
def propagate(w0, currents, beta, c, states, choked, x_choke, choke_state, steps):
    """Integrate each pass b from w0[b] over the groups of currents[b], in parallel.

    states (batch, groups + 1, 5) receives [rho, v, P, n_e, J] at every group boundary
    (NaN past a choke); choke_state (batch, 5) the state where M reached M_choke.
    """
    for b in numba.prange(currents.shape[0]):
        integrate_pass(b, w0, currents, beta, c, states, choked, x_choke, choke_state, steps)


@numba.njit(cache=True, fastmath=FASTMATH)
def propagate_serial(w0, currents, beta, c, states, choked, x_choke, choke_state, steps):
    """``propagate`` on the calling thread: a small batch (the on-line phase flies one
    pass per time step) would wait longer for sleeping worker threads (~8 ms on a loaded
    machine) than it takes to integrate (~0.2 ms)."""
    for b in range(currents.shape[0]):
        integrate_pass(b, w0, currents, beta, c, states, choked, x_choke, choke_state, steps)


SERIAL_BATCH = 32
"""Batches smaller than this run on the calling thread."""


# --- one section of one pass, for kernels that fly controllers (design/closed_loop.py) ----
EXIT_P1, EXIT_TARGET, EXIT_R2, EXIT_LENGTH = range(4)
"""Layout of the exit-cost vector ``e`` (``pack_exit``): p1, M_e, r2, L."""


@numba.njit(cache=True, fastmath=FASTMATH)
def fly_section(w, currents, beta, c, e, x0, last, buffers, w_next):
    """One pass through one section from state w (4,) under ``currents`` (groups,), as
    ``Plant.section`` computes it: w_next (4,) receives the state at the next sensor
    (NaN where the flow chokes); returns (utility U_i, choked, x_choke from the inlet).
    The utility carries the exit terms of Eq. 3 if the section is the last (``last``) or
    the flow chokes in it. ``x0``: the section's start, m; ``buffers``: ``section_buffers``."""
    w0, cur, beta1, states, choked, x_choke, choke_state, steps = buffers
    for i in range(4):
        w0[0, i] = w[i]
    for g in range(currents.size):
        cur[0, g] = currents[g]
    beta1[0] = beta
    integrate_pass(0, w0, cur, beta1, c, states, choked, x_choke, choke_state, steps)
    groups = currents.size
    if choked[0]:
        utility = choke_state[0, 4]
        end0, end1, end2 = choke_state[0, 0], choke_state[0, 1], choke_state[0, 2]
        xc = x_choke[0] + x0
        for i in range(4):
            w_next[i] = np.nan
    else:
        utility = states[0, groups, 4]
        end0, end1, end2 = states[0, groups, 0], states[0, groups, 1], states[0, groups, 2]
        xc = np.nan
        for i in range(4):
            w_next[i] = states[0, groups, i]
    if choked[0] or last:
        mach = end1 / math.sqrt(c[GAMMA] * end2 / end0)
        err = mach - e[EXIT_TARGET]
        penalty = e[EXIT_R2] * (e[EXIT_LENGTH] - xc) / e[EXIT_LENGTH] if choked[0] else 0.0
        utility += e[EXIT_P1] * (err * err) + penalty
    return utility, choked[0], xc


@numba.njit(cache=True, fastmath=FASTMATH)
def section_buffers(groups):
    """The scratch arrays of :func:`fly_section` for sections of ``groups`` groups."""
    return (np.empty((1, 4)), np.empty((1, groups)), np.empty(1),
            np.empty((1, groups + 1, 5)), np.zeros(1, np.bool_), np.full(1, np.nan),
            np.full((1, 5), np.nan), np.zeros(1, np.int64))


@numba.njit(cache=True, fastmath=FASTMATH)
def sections(w, currents, beta, c, e, x0, last, w_next, utility, choked, x_choke):
    """:func:`fly_section` for each row of w (batch, 4), currents (batch, groups) and
    beta (batch,), on the calling thread."""
    buffers = section_buffers(currents.shape[1])
    for b in range(w.shape[0]):
        utility[b], choked[b], x_choke[b] = fly_section(w[b], currents[b], beta[b], c, e,
                                                        x0, last, buffers, w_next[b])


def pack_exit(config: Config) -> np.ndarray:
    """The exit-cost vector ``e`` of :func:`fly_section` (layout above) for ``config``."""
    return np.array([config.cost.p1, config.cost.exit_mach_target, config.cost.r2,
                     config.channel.length])


def pack_constants(config: Config) -> np.ndarray:
    """The constants vector ``c`` of the kernels (layout above) for ``config``."""
    ch, pl, it = config.channel, config.plasma, config.integrator
    c = np.zeros(17)
    c[GAMMA] = config.gas.gamma
    c[SIGMA] = ELEMENTARY_CHARGE * pl.mobility_density * AIR_MOLECULE_MASS
    c[B2] = ch.magnetic_field ** 2
    c[K] = ch.load_factor
    c[QB] = pl.beam_energy / ch.beam_path
    c[ION] = 1.0 / (ELEMENTARY_CHARGE * pl.ion_pair_energy)
    c[Q1] = config.cost.q1
    c[R1AG2] = config.cost.r1 * ch.group_beam_area ** 2
    c[MC2] = config.limits.choke_mach ** 2
    c[RELAX] = it.relaxation_fraction
    c[TRANS] = it.transient_fraction
    c[NEAR] = it.equilibrium_band
    c[HMAX] = it.max_step
    c[CHOKE] = it.choke_fraction
    c[HMIN] = it.choke_min_step
    c[TOL] = it.choke_tolerance
    c[LG] = ch.length / ch.groups
    return c
