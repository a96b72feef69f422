"""The one-hidden-layer sigmoid networks of the paper as numba kernels over float64 arrays.

Every network of the project (controller 4-10-5, Q 9-20-1, V* 4-20-1, section predictor
9-30-5; ``networks.py``) is y = W2 s(W1 x + b1) + b2 with s the sigmoid, its weights one
flat vector ``theta``:

    theta = [W1^T (inputs x hidden, row-major), b1 (hidden), W2 (outputs x hidden), b2]

(W1 stored transposed, so that both layers' weights run along the hidden units, the axis
every loop below vectorises over). The kernels, each a loop over rows (samples):

- :func:`forward`: y for every row, and the hidden layer if asked;
- :func:`mse_and_gradient`: the mean squared error against targets and its gradient in
  theta (the off-line fits, the Q initialisation, the baselines' refits);
- :func:`row_forward`, :func:`row_backward`: one row, for kernels that chain networks
  (the controller design through a predictor and V*, ``objectives.py``; the improvement's
  gradient of mean Q, ``online/improvement.py``): the backward pass takes the gradient in y
  and adds the gradient in theta and/or returns the gradient in x;
- :func:`jacobian`: dy/dtheta of a one-output network per row (the LM steps).

Arithmetic. Each row's value is computed by the same operations in the same order at any
batch size (a row never reads another), so a row has the same bits alone or among 4,800.
Every sum has an order fixed by the data: over the inputs in their order for a hidden
unit, over the hidden units in order for an output, and over the rows in order for a
gradient (each weight's gradient accumulated row after row). The loops that vectorise run
along the hidden units, where no sum is: a sum is never split across vector lanes, so the
vector width (AVX2, AVX-512 or none) changes no bit. The sigmoid's exp is ``portable``'s.
(numba vectorises a loop only if its index is the bare counter of a ``range(n)``: an
offset index may be negative for all numba knows and is wrapped around, so every loop
below runs over a view.) The derivatives are checked against ``torch.autograd`` in
tests/test_mlp.py.
"""

from __future__ import annotations

import numba
import numpy as np

from ..portable import JIT, sigmoid_into


def size(inputs: int, hidden: int, outputs: int) -> int:
    """The number of weights of an inputs-hidden-outputs network."""
    return inputs * hidden + hidden + outputs * hidden + outputs


def init(rng: np.random.Generator, inputs: int, hidden: int, outputs: int) -> np.ndarray:
    """Initial weights: every weight and bias of a layer uniform in +-1/sqrt(fan in) (the
    default of torch's ``nn.Linear``), drawn layer by layer in the flat order."""
    b1, b2 = 1.0 / np.sqrt(inputs), 1.0 / np.sqrt(hidden)
    return np.concatenate([rng.uniform(-b1, b1, inputs * hidden), rng.uniform(-b1, b1, hidden),
                           rng.uniform(-b2, b2, outputs * hidden), rng.uniform(-b2, b2, outputs)])


def layers(theta, inputs: int, hidden: int, outputs: int):
    """(W1 (hidden, inputs), b1, W2 (outputs, hidden), b2) of ``theta``, as torch's
    ``nn.Linear`` holds them (for the tests' torch oracle and for reading)."""
    a = inputs * hidden
    b, c = a + hidden, a + hidden + outputs * hidden
    return (theta[:a].reshape(inputs, hidden).T, theta[a:b],
            theta[b:c].reshape(outputs, hidden), theta[c:])


@numba.njit(**JIT)
def split(theta, nin, nh, nout):
    """Views (W1^T (nin, nh), b1, W2 (nout, nh), b2) of a flat weight vector."""
    a = nin * nh
    b = a + nh
    c = b + nout * nh
    return (theta[:a].reshape(nin, nh), theta[a:b], theta[b:c].reshape(nout, nh),
            theta[c:c + nout])


@numba.njit(**JIT)
def row_forward(w1t, b1, w2, b2, x, h, y, scratch):
    """One row: h = s(W1 x + b1) (nh), y = W2 h + b2 (nout). ``scratch``: 2 nh values."""
    nin, nh = w1t.shape
    nout = w2.shape[0]
    pre = scratch[nh:2 * nh]
    for j in range(nh):
        pre[j] = b1[j]
    for k in range(nin):
        xk = x[k]
        wk = w1t[k]
        for j in range(nh):
            pre[j] = pre[j] + wk[j] * xk
    sigmoid_into(pre, h, scratch, nh)
    for o in range(nout):
        s = b2[o]
        wo = w2[o]
        for j in range(nh):
            s = s + wo[j] * h[j]
        y[o] = s


@numba.njit(**JIT)
def row_backward(w1t, w2, x, h, dy, g1t, gb1, g2, gb2, dx, scratch, weights, inputs):
    """One row's backward pass from dy (nout) = d loss / d y: if ``weights``, add
    d loss / d theta to the gradient's views (g1t, gb1, g2, gb2: ``split`` of it); if
    ``inputs``, set dx (nin) = d loss / d x. ``h``: the row's hidden layer from
    :func:`row_forward`; ``scratch``: nh values."""
    nin, nh = w1t.shape
    nout = w2.shape[0]
    dpre = scratch[:nh]
    for j in range(nh):
        dpre[j] = 0.0
    for o in range(nout):
        g = dy[o]
        wo = w2[o]
        if weights:
            gb2[o] += g
            go = g2[o]
            for j in range(nh):
                go[j] = go[j] + g * h[j]
        for j in range(nh):
            dpre[j] = dpre[j] + g * wo[j]
    for j in range(nh):
        dpre[j] = dpre[j] * (1.0 - h[j]) * h[j]
    if weights:
        for j in range(nh):
            gb1[j] = gb1[j] + dpre[j]
        for k in range(nin):
            xk = x[k]
            gk = g1t[k]
            for j in range(nh):
                gk[j] = gk[j] + dpre[j] * xk
    if inputs:
        for k in range(nin):
            s = 0.0
            wk = w1t[k]
            for j in range(nh):
                s = s + wk[j] * dpre[j]
            dx[k] = s


@numba.njit(**JIT)
def forward(theta, x, nh, nout, y, hidden, keep):
    """y (n, nout) of rows x (n, nin); the hidden layers into ``hidden`` (n, nh) if
    ``keep`` (else ``hidden`` may be any 2-d array)."""
    n, nin = x.shape
    w1t, b1, w2, b2 = split(theta, nin, nh, nout)
    h = np.empty(nh)
    scratch = np.empty(2 * nh)
    for r in range(n):
        row_forward(w1t, b1, w2, b2, x[r], h, y[r], scratch)
        if keep:
            hr = hidden[r]
            for j in range(nh):
                hr[j] = h[j]


LANES = 64
"""Rows the blocked kernels take at a time, in vector lanes."""


@numba.njit(**JIT)
def _add4(target, a, fa, b, fb, c, fc, d, fd):
    """target[j] += a[j] fa, then b[j] fb, c[j] fc, d[j] fd: four rows' terms of a sum
    over rows, in one pass, in row order (the bits of four passes)."""
    for j in range(target.size):
        t = target[j]
        t = t + a[j] * fa
        t = t + b[j] * fb
        t = t + c[j] * fc
        t = t + d[j] * fd
        target[j] = t


@numba.njit(**JIT)
def lanes_forward(w1t, b1, w2, b2, xt, r0, m, pre, ht, yt, scratch):
    """Rows r0..r0+m-1 of inputs xt (nin, n), each row a vector lane: pre and ht (nh,
    LANES) the hidden layer's input and output, yt (nout, LANES) the outputs. Each row's
    operations are :func:`row_forward`'s, in its order."""
    nin, nh = w1t.shape
    nout = w2.shape[0]
    for j in range(nh):
        pj = pre[j]
        bj = b1[j]
        for b in range(m):
            pj[b] = bj
        for k in range(nin):
            w = w1t[k, j]
            xk = xt[k, r0:r0 + m]
            for b in range(m):
                pj[b] = pj[b] + w * xk[b]
    sigmoid_lanes(pre, ht, scratch, m)
    for o in range(nout):
        yo = yt[o]
        bo = b2[o]
        for b in range(m):
            yo[b] = bo
        for j in range(nh):
            w = w2[o, j]
            hj = ht[j]
            for b in range(m):
                yo[b] = yo[b] + w * hj[b]


@numba.njit(**JIT)
def sigmoid_lanes(pre, ht, scratch, m):
    """ht[:, :m] = sigmoid(pre[:, :m]) (one pass over a full block)."""
    if m == pre.shape[1]:
        sigmoid_into(pre.reshape(-1), ht.reshape(-1), scratch, pre.size)
    else:
        for j in range(pre.shape[0]):
            sigmoid_into(pre[j], ht[j], scratch, m)


@numba.njit(**JIT)
def lanes_hidden_gradient(w2, dyt, ht, m, dpt):
    """dpt (nh, LANES) = d loss / d pre-activation from dyt (nout, LANES) = d loss / d y,
    row by row in :func:`row_backward`'s order."""
    nout, nh = w2.shape
    for j in range(nh):
        dj = dpt[j]
        for b in range(m):
            dj[b] = 0.0
        for o in range(nout):
            w = w2[o, j]
            do = dyt[o]
            for b in range(m):
                dj[b] = dj[b] + do[b] * w
        hj = ht[j]
        for b in range(m):
            dj[b] = dj[b] * (1.0 - hj[b]) * hj[b]


@numba.njit(**JIT)
def lanes_input_gradient(w1t, dpt, m, first, dxt):
    """dxt (count, LANES): d loss / d x for inputs first..first+count-1, from dpt."""
    nh = w1t.shape[1]
    for k in range(dxt.shape[0]):
        dk = dxt[k]
        for b in range(m):
            dk[b] = 0.0
        for j in range(nh):
            w = w1t[first + k, j]
            dj = dpt[j]
            for b in range(m):
                dk[b] = dk[b] + w * dj[b]


@numba.njit(**JIT)
def lanes_weight_gradient(xt, r0, m, ht, dyt, dpt, g1t, gb1, g2, gb2, hb, db):
    """Add the rows' terms of d loss / d theta to the gradient's views, each weight's sum in
    row order, four rows per pass (``_add4``); hb, db (LANES, nh): scratch."""
    nin, nh = g1t.shape
    nout = g2.shape[0]
    for j in range(nh):
        for b in range(m):
            hb[b, j] = ht[j, b]
            db[b, j] = dpt[j, b]
    b = 0
    while b < m:
        if b + 4 <= m:
            for o in range(nout):
                gb2[o] = (((gb2[o] + dyt[o, b]) + dyt[o, b + 1]) + dyt[o, b + 2]) + dyt[o, b + 3]
                _add4(g2[o], hb[b], dyt[o, b], hb[b + 1], dyt[o, b + 1],
                      hb[b + 2], dyt[o, b + 2], hb[b + 3], dyt[o, b + 3])
            _add4(gb1, db[b], 1.0, db[b + 1], 1.0, db[b + 2], 1.0, db[b + 3], 1.0)
            for k in range(nin):
                _add4(g1t[k], db[b], xt[k, r0 + b], db[b + 1], xt[k, r0 + b + 1],
                      db[b + 2], xt[k, r0 + b + 2], db[b + 3], xt[k, r0 + b + 3])
            b += 4
        else:
            for o in range(nout):
                g = dyt[o, b]
                gb2[o] += g
                go = g2[o]
                for j in range(nh):
                    go[j] = go[j] + g * hb[b, j]
            for j in range(nh):
                gb1[j] = gb1[j] + db[b, j]
            for k in range(nin):
                xk = xt[k, r0 + b]
                gk = g1t[k]
                for j in range(nh):
                    gk[j] = gk[j] + db[b, j] * xk
            b += 1


@numba.njit(**JIT)
def mse_and_gradient(theta, xt, target, nh, grad):
    """mean((y - target)^2) over every row and output, and its gradient in theta (into
    ``grad``), of inputs given transposed, xt (nin, n); the squared errors and each
    weight's gradient summed row after row.

    The bits of :func:`mse_and_gradient_rows` on xt.T, faster: ``LANES`` rows at a time
    in vector lanes (every row's sums over inputs and hidden units still in order), and
    the gradient's terms added four rows per pass (each weight's sum still in row order)."""
    nin, n = xt.shape
    nout = target.shape[1]
    w1t, b1, w2, b2 = split(theta, nin, nh, nout)
    for i in range(grad.size):
        grad[i] = 0.0
    g1t, gb1, g2, gb2 = split(grad, nin, nh, nout)
    pre, ht, dpt = np.empty((nh, LANES)), np.empty((nh, LANES)), np.empty((nh, LANES))
    yt, dyt = np.empty((nout, LANES)), np.empty((nout, LANES))
    hb, db = np.empty((LANES, nh)), np.empty((LANES, nh))
    scratch = np.empty(LANES * nh)
    total = 0.0
    count = n * nout
    for r0 in range(0, n, LANES):
        m = min(LANES, n - r0)
        lanes_forward(w1t, b1, w2, b2, xt, r0, m, pre, ht, yt, scratch)
        for b in range(m):
            for o in range(nout):
                d = yt[o, b] - target[r0 + b, o]
                total = total + d * d
                dyt[o, b] = 2.0 * d / count
        lanes_hidden_gradient(w2, dyt, ht, m, dpt)
        lanes_weight_gradient(xt, r0, m, ht, dyt, dpt, g1t, gb1, g2, gb2, hb, db)
    return total / count


@numba.njit(**JIT)
def mse_and_gradient_rows(theta, x, target, nh, grad):
    """mean((y - target)^2) over every row and output, and its gradient in theta (into
    ``grad``); the squared errors and each weight's gradient summed row after row: one
    row at a time through :func:`row_forward` and :func:`row_backward`, the definition
    :func:`mse_and_gradient`'s bits are tested against."""
    n, nin = x.shape
    nout = target.shape[1]
    w1t, b1, w2, b2 = split(theta, nin, nh, nout)
    for i in range(grad.size):
        grad[i] = 0.0
    g1t, gb1, g2, gb2 = split(grad, nin, nh, nout)
    h = np.empty(nh)
    y = np.empty(nout)
    dy = np.empty(nout)
    scratch = np.empty(2 * nh)
    total = 0.0
    count = n * nout
    for r in range(n):
        row_forward(w1t, b1, w2, b2, x[r], h, y, scratch)
        tr = target[r]
        for o in range(nout):
            d = y[o] - tr[o]
            total = total + d * d
            dy[o] = 2.0 * d / count
        row_backward(w1t, w2, x[r], h, dy, g1t, gb1, g2, gb2, dy, scratch, True, False)
    return total / count


@numba.njit(**JIT)
def jacobian(theta, x, nh, jac, y):
    """dy/dtheta (n, size) of a one-output network at rows x (n, nin), and y (n,)."""
    n, nin = x.shape
    w1t, b1, w2, b2 = split(theta, nin, nh, 1)
    h = np.empty(nh)
    out = np.empty(1)
    scratch = np.empty(2 * nh)
    w2r = w2[0]
    for r in range(n):
        xr = x[r]
        row_forward(w1t, b1, w2, b2, xr, h, out, scratch)
        y[r] = out[0]
        j1t, jb1, j2, jb2 = split(jac[r], nin, nh, 1)
        for j in range(nh):
            jb1[j] = w2r[j] * (1.0 - h[j]) * h[j]
        for k in range(nin):
            xk = xr[k]
            jk = j1t[k]
            for j in range(nh):
                jk[j] = jb1[j] * xk
        j2r = j2[0]
        for j in range(nh):
            j2r[j] = h[j]
        jb2[0] = 1.0


def evaluate(theta: np.ndarray, x: np.ndarray, hidden: int, outputs: int) -> np.ndarray:
    """y (n, outputs) of a network at rows x (n, inputs): :func:`forward` from Python."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.empty((len(x), outputs))
    forward(np.ascontiguousarray(theta, dtype=np.float64), x, hidden, outputs, y,
            np.empty((1, hidden)), False)
    return y
