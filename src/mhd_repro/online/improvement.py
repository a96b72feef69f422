"""The policy improvement's objective (Eqs. 11-12): the mean of Q_i(w, ctrl_i(w)) over an
evaluation period's states, and its gradient in controller i's weights, as one numba
kernel (``common.Learner.improve`` walks the steepest descent on it).

Per state: z = ctrl(w) (``mlp.row_forward``), Q = Q_i(w, z) in cost units; the gradient
is the chain rule back through the Q network to z and through the controller to its
weights (``mlp.row_backward``), each weight's gradient summed over the states in order.
tests/test_improvement.py checks it against ``torch.autograd``.
"""

from __future__ import annotations

import numba
import numpy as np

from ..design import mlp
from ..design.networks import Controller, QNetwork, state_features
from ..portable import JIT


@numba.njit(**JIT)
def mean_q(theta, xc, xq, qc_mean, qc_scale, q_theta, qt_mean, qt_scale, z_out, grad):
    """mean over rows of Q(w, ctrl(w)); z_out (n, N) receives ctrl(w), and ``grad`` (if
    of theta's size) the gradient. xc (n, 4): the controller's standardised inputs; xq
    (n, 4): the Q network's standardised features of the same states."""
    n = xc.shape[0]
    nb = z_out.shape[1]
    want = grad.size == theta.size
    if want:
        for i in range(grad.size):
            grad[i] = 0.0
    c1t, cb1, c2, cb2 = mlp.split(theta, 4, 10, nb)
    g1t, gb1, g2, gb2 = mlp.split(grad if want else theta, 4, 10, nb)
    q1t, qb1, q2, qb2 = mlp.split(q_theta, 4 + nb, 20, 1)
    hc = np.empty(10)
    hq = np.empty(20)
    xr = np.empty(4 + nb)
    q = np.empty(1)
    dq = np.empty(1)
    dx = np.empty(4 + nb)
    dz = np.empty(nb)
    scratch = np.empty(2 * 20)
    total = 0.0
    for r in range(n):
        z = z_out[r]
        mlp.row_forward(c1t, cb1, c2, cb2, xc[r], hc, z, scratch)
        for k in range(4):
            xr[k] = xq[r, k]
        for j in range(nb):
            xr[4 + j] = (z[j] - qc_mean[j]) / qc_scale[j]
        mlp.row_forward(q1t, qb1, q2, qb2, xr, hq, q, scratch)
        total = total + (q[0] * qt_scale[0] + qt_mean[0])
        if want:
            dq[0] = qt_scale[0] / n
            mlp.row_backward(q1t, q2, xr, hq, dq, g1t, gb1, g2, gb2, dx, scratch, False, True)
            for j in range(nb):
                dz[j] = dx[4 + j] / qc_scale[j]
            mlp.row_backward(c1t, c2, xc[r], hc, dz, g1t, gb1, g2, gb2, dz, scratch, True, False)
    return total / n


@numba.njit(**JIT)
def change(z, z0):
    """(RMS, max |.|) of z - z0 over every element (the sum in index order)."""
    s, m = 0.0, 0.0
    for r in range(z.shape[0]):
        for j in range(z.shape[1]):
            d = z[r, j] - z0[r, j]
            s = s + d * d
            if abs(d) > m:
                m = abs(d)
    return np.sqrt(s / z.size), m


class MeanQ:
    """theta -> mean Q_i(w, ctrl_i(w; theta)) over fixed states w (n, 4), optionally with
    its gradient; ``z`` holds the last evaluation's log alpha (n, N)."""

    def __init__(self, controller: Controller, q: QNetwork, states: np.ndarray):
        f = state_features(states)
        self.args = (np.ascontiguousarray(controller.features(f)),
                     np.ascontiguousarray(q.features(f)), q.controls.mean, q.controls.scale,
                     q.theta, q.target.mean, q.target.scale)
        self.z = np.empty((len(states), controller.basis.shape[1]))
        self._none = np.empty(0)

    def __call__(self, theta: np.ndarray) -> float:
        return mean_q(theta, *self.args, self.z, self._none)

    def with_gradient(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        grad = np.empty_like(theta)
        return mean_q(theta, *self.args, self.z, grad), grad
