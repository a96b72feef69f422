"""The controller design's objective through the section predictor and V*, and its
gradient in the controller's weights, as one numba kernel (``offline.design_controller``,
the redesign baseline).

For states w_i (n rows), controller i's log alpha z = ctrl(w_i), the predictor's
(w_{i+1}, U_i) at (w_i, z), and the cost-to-go after the section, V*(i+1)(w_{i+1}), or the
exit cost p1 (M(w_{i+1}) - M_e)^2 after the last section:

    J(theta) = mean(U_i + V_next) + TRUST_WEIGHT mean(sum_j relu(|z_j - c_j| - radius)^2)

with c the trust region's centre (``offline.design_controller``). V*(i+1) reads the
predicted features f_{i+1} = f(w_i) + predicted increment directly, where torch's
formulation read log(exp(f_{i+1})): the same number in exact arithmetic, without the
round trip.

The gradient is the chain rule written out row by row (``mlp.row_backward``); each
weight's gradient is summed over the rows in order. tests/test_objectives.py checks it
against ``torch.autograd`` of the same objective.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import mlp
from .networks import Controller, SectionPredictor, ValueNetwork, state_features
from ..portable import JIT, exp

TRUST_WEIGHT = 100.0
"""Weight of the trust-region penalty, per (log alpha)^2 outside the region."""


@numba.njit(**JIT)
def design_objective_rows(theta, xc, xp, f, centre, radius, pred, pc_mean, pc_scale,
                          inc_mean, inc_scale, u_mean, u_scale, value, v_mean, v_scale,
                          vt_mean, vt_scale, last, gamma, p1, exit_target, grad):
    """J(theta) (module docstring) and, if ``grad`` has theta's size, its gradient, one
    row at a time: the definition :func:`design_objective`'s bits are tested against.

    xc (n, 4): the controller's standardised inputs; xp (n, 4): the predictor's
    standardised features; f (n, 4): the states' features; centre (n, N). ``pred``,
    ``value``: the predictor's and V*(i+1)'s weights (``value`` unused if ``last``), with
    their standardisation statistics; ``gamma``, ``p1``, ``exit_target``: the exit cost's.
    """
    n = xc.shape[0]
    nb = centre.shape[1]
    want = grad.size == theta.size
    if want:
        for i in range(grad.size):
            grad[i] = 0.0
    c1t, cb1, c2, cb2 = mlp.split(theta, 4, 10, nb)
    g1t, gb1, g2, gb2 = mlp.split(grad if want else theta, 4, 10, nb)
    p1t, pb1, p2, pb2 = mlp.split(pred, 4 + nb, 30, 5)
    v1t, vb1, v2, vb2 = mlp.split(value, 4, 20, 1)
    hc = np.empty(10)
    z = np.empty(nb)
    hp = np.empty(30)
    xpr = np.empty(4 + nb)
    out = np.empty(5)
    hv = np.empty(20)
    fn = np.empty(4)
    xv = np.empty(4)
    vout = np.empty(1)
    scratch = np.empty(2 * 30)
    dout = np.empty(5)
    dxp = np.empty(4 + nb)
    dz = np.empty(nb)
    dv = np.empty(1)
    dxv = np.empty(4)
    total, trust = 0.0, 0.0
    for r in range(n):
        mlp.row_forward(c1t, cb1, c2, cb2, xc[r], hc, z, scratch)
        for k in range(4):
            xpr[k] = xp[r, k]
        for j in range(nb):
            xpr[4 + j] = (z[j] - pc_mean[j]) / pc_scale[j]
        mlp.row_forward(p1t, pb1, p2, pb2, xpr, hp, out, scratch)
        for k in range(4):
            fn[k] = f[r, k] + (out[k] * inc_scale[k] + inc_mean[k])
        u = out[4] * u_scale[0] + u_mean[0]
        if last:
            rho, v, p = exp(fn[0]), fn[1], exp(fn[2])
            sound = math.sqrt(gamma * p / rho)
            mach = v / sound
            err = mach - exit_target
            v_next = p1 * (err * err)
        else:
            for k in range(4):
                xv[k] = (fn[k] - v_mean[k]) / v_scale[k]
            mlp.row_forward(v1t, vb1, v2, vb2, xv, hv, vout, scratch)
            v_next = vout[0] * vt_scale[0] + vt_mean[0]
        total = total + (u + v_next)
        outside = 0.0
        for j in range(nb):
            excess = abs(z[j] - centre[r, j]) - radius
            if excess > 0.0:
                outside = outside + excess * excess
        trust = trust + outside
        if not want:
            continue
        # backward: d J / d (u + v_next) = 1 / n for this row
        g = 1.0 / n
        dout[4] = g * u_scale[0]
        if last:
            dmach = g * (p1 * (2.0 * err))
            # mach = v / sqrt(gamma exp(f2 - f0)): d/df1 = 1 / sound,
            # d/df0 = mach / 2, d/df2 = -mach / 2
            dfn0 = dmach * (0.5 * mach)
            dout[0] = dfn0 * inc_scale[0]
            dout[1] = (dmach / sound) * inc_scale[1]
            dout[2] = -dfn0 * inc_scale[2]
            dout[3] = 0.0
        else:
            dv[0] = g * vt_scale[0]
            mlp.row_backward(v1t, v2, xv, hv, dv, g1t, gb1, g2, gb2, dxv, scratch, False, True)
            for k in range(4):
                dout[k] = (dxv[k] / v_scale[k]) * inc_scale[k]
        mlp.row_backward(p1t, p2, xpr, hp, dout, g1t, gb1, g2, gb2, dxp, scratch, False, True)
        for j in range(nb):
            dz[j] = dxp[4 + j] / pc_scale[j]
            d = z[j] - centre[r, j]
            excess = abs(d) - radius
            if excess > 0.0:
                dz[j] = dz[j] + (TRUST_WEIGHT / n) * (2.0 * excess) * (1.0 if d > 0 else -1.0)
        mlp.row_backward(c1t, c2, xc[r], hc, dz, g1t, gb1, g2, gb2, dz, scratch, True, False)
    return total / n + TRUST_WEIGHT * (trust / n), total / n


@numba.njit(**JIT)
def predictor_fixed_part(pred, xpt, nb):
    """(30, n) the predictor's hidden pre-activations from its bias and the 4 feature
    inputs alone, in input order: fixed while the controller is designed, the rest of each
    sum (the 5 log alpha inputs) continues from it in :func:`design_objective`."""
    p1t, pb1, _, _ = mlp.split(pred, 4 + nb, 30, 5)
    n = xpt.shape[1]
    out = np.empty((30, n))
    for j in range(30):
        oj = out[j]
        bj = pb1[j]
        for r in range(n):
            oj[r] = bj
        for k in range(4):
            w = p1t[k, j]
            xk = xpt[k]
            for r in range(n):
                oj[r] = oj[r] + w * xk[r]
    return out


@numba.njit(**JIT)
def design_objective(theta, xct, pf, ft, centret, radius, pred, pc_mean, pc_scale,
                     inc_mean, inc_scale, u_mean, u_scale, value, v_mean, v_scale,
                     vt_mean, vt_scale, last, gamma, p1, exit_target, grad):
    """:func:`design_objective_rows`, its bits, ``mlp.LANES`` rows at a time in vector
    lanes; the inputs transposed (xct, ft (4, n), centret (N, n)) and the predictor's
    fixed part pf (:func:`predictor_fixed_part`) in place of its features."""
    L = mlp.LANES
    n = xct.shape[1]
    nb = centret.shape[0]
    want = grad.size == theta.size
    if want:
        for i in range(grad.size):
            grad[i] = 0.0
    c1t, cb1, c2, cb2 = mlp.split(theta, 4, 10, nb)
    g1t, gb1, g2, gb2 = mlp.split(grad if want else theta, 4, 10, nb)
    p1t, pb1, p2, pb2 = mlp.split(pred, 4 + nb, 30, 5)
    v1t, vb1, v2, vb2 = mlp.split(value, 4, 20, 1)
    pre_c, hc, dpc = np.empty((10, L)), np.empty((10, L)), np.empty((10, L))
    z, zq, dz = np.empty((nb, L)), np.empty((nb, L)), np.empty((nb, L))
    pre_p, hp, dpp = np.empty((30, L)), np.empty((30, L)), np.empty((30, L))
    out, dout = np.empty((5, L)), np.empty((5, L))
    fn, xv, dxv = np.empty((4, L)), np.empty((4, L)), np.empty((4, L))
    pre_v, hv, dpv = np.empty((20, L)), np.empty((20, L)), np.empty((20, L))
    vout, dv = np.empty((1, L)), np.empty((1, L))
    dxp = np.empty((nb, L))
    u, vn = np.empty(L), np.empty(L)
    hb, db = np.empty((L, 10)), np.empty((L, 10))
    scratch = np.empty(30 * L)
    total, trust = 0.0, 0.0
    g = 1.0 / n
    for r0 in range(0, n, L):
        m = min(L, n - r0)
        mlp.lanes_forward(c1t, cb1, c2, cb2, xct, r0, m, pre_c, hc, z, scratch)
        for j in range(nb):
            zj, qj = z[j], zq[j]
            mj, sj = pc_mean[j], pc_scale[j]
            for b in range(m):
                qj[b] = (zj[b] - mj) / sj
        for j in range(30):
            pj = pre_p[j]
            fj = pf[j, r0:r0 + m]
            for b in range(m):
                pj[b] = fj[b]
            for k in range(nb):
                w = p1t[4 + k, j]
                qk = zq[k]
                for b in range(m):
                    pj[b] = pj[b] + w * qk[b]
        mlp.sigmoid_lanes(pre_p, hp, scratch, m)
        for o in range(5):
            oo = out[o]
            bo = pb2[o]
            for b in range(m):
                oo[b] = bo
            for j in range(30):
                w = p2[o, j]
                hj = hp[j]
                for b in range(m):
                    oo[b] = oo[b] + w * hj[b]
        for k in range(4):
            fk, nk, ok = ft[k, r0:r0 + m], fn[k], out[k]
            sk, mk = inc_scale[k], inc_mean[k]
            for b in range(m):
                nk[b] = fk[b] + (ok[b] * sk + mk)
        for b in range(m):
            u[b] = out[4, b] * u_scale[0] + u_mean[0]
        if last:
            for b in range(m):
                rho, v, p = exp(fn[0, b]), fn[1, b], exp(fn[2, b])
                sound = math.sqrt(gamma * p / rho)
                mach = v / sound
                err = mach - exit_target
                vn[b] = p1 * (err * err)
                if want:
                    dmach = g * (p1 * (2.0 * err))
                    dfn0 = dmach * (0.5 * mach)
                    dout[0, b] = dfn0 * inc_scale[0]
                    dout[1, b] = (dmach / sound) * inc_scale[1]
                    dout[2, b] = -dfn0 * inc_scale[2]
                    dout[3, b] = 0.0
        else:
            for k in range(4):
                nk, xk = fn[k], xv[k]
                mk, sk = v_mean[k], v_scale[k]
                for b in range(m):
                    xk[b] = (nk[b] - mk) / sk
            mlp.lanes_forward(v1t, vb1, v2, vb2, xv, 0, m, pre_v, hv, vout, scratch)
            for b in range(m):
                vn[b] = vout[0, b] * vt_scale[0] + vt_mean[0]
        for b in range(m):
            total = total + (u[b] + vn[b])
            outside = 0.0
            for j in range(nb):
                excess = abs(z[j, b] - centret[j, r0 + b]) - radius
                if excess > 0.0:
                    outside = outside + excess * excess
            trust = trust + outside
        if not want:
            continue
        for b in range(m):
            dout[4, b] = g * u_scale[0]
        if not last:
            for b in range(m):
                dv[0, b] = g * vt_scale[0]
            mlp.lanes_hidden_gradient(v2, dv, hv, m, dpv)
            mlp.lanes_input_gradient(v1t, dpv, m, 0, dxv)
            for k in range(4):
                dk, ok = dxv[k], dout[k]
                sv, si = v_scale[k], inc_scale[k]
                for b in range(m):
                    ok[b] = (dk[b] / sv) * si
        mlp.lanes_hidden_gradient(p2, dout, hp, m, dpp)
        mlp.lanes_input_gradient(p1t, dpp, m, 4, dxp)
        for j in range(nb):
            for b in range(m):
                dz[j, b] = dxp[j, b] / pc_scale[j]
                d = z[j, b] - centret[j, r0 + b]
                excess = abs(d) - radius
                if excess > 0.0:
                    dz[j, b] = dz[j, b] + (TRUST_WEIGHT / n) * (2.0 * excess) * (
                        1.0 if d > 0 else -1.0)
        mlp.lanes_hidden_gradient(c2, dz, hc, m, dpc)
        mlp.lanes_weight_gradient(xct, r0, m, hc, dz, dpc, g1t, gb1, g2, gb2, hb, db)
    return total / n + TRUST_WEIGHT * (trust / n), total / n


def design_problem(controller: Controller, predictor: SectionPredictor,
                   value_next: ValueNetwork | None, w: np.ndarray, centre: np.ndarray,
                   radius: float, exit_cost: tuple[float, float, float]):
    """(objective theta -> (J, gradient), predicted theta -> mean(U_i + V_next)) of
    controller i at states w (n, 4); ``value_next`` None after the last section, whose
    ``exit_cost`` is (gamma, p1, M_e)."""
    f = state_features(w)
    xct = np.ascontiguousarray(controller.features(f).T)
    pf = predictor_fixed_part(predictor.theta, np.ascontiguousarray(predictor.features(f).T),
                              controller.OUTPUTS)
    centre = np.ascontiguousarray(np.asarray(centre, dtype=np.float64).T)
    last = value_next is None
    v = value_next if not last else None
    zero4, one4, one1 = np.zeros(4), np.ones(4), np.ones(1)
    args = (xct, pf, np.ascontiguousarray(f.T), centre, float(radius), predictor.theta,
            predictor.controls.mean, predictor.controls.scale, predictor.increment.mean,
            predictor.increment.scale, predictor.utility.mean, predictor.utility.scale,
            np.zeros(ValueNetwork.size()) if last else v.theta,
            zero4 if last else v.features.mean, one4 if last else v.features.scale,
            np.zeros(1) if last else v.target.mean, one1 if last else v.target.scale,
            last, *exit_cost)
    nothing = np.empty(0)

    def objective(theta):
        grad = np.empty_like(theta)
        return design_objective(theta, *args, grad)[0], grad

    def predicted(theta):
        return design_objective(theta, *args, nothing)[1]
    return objective, predicted
