"""torch's transcendental functions, computed so the same inputs give the same bits on every
x86-64 CPU with AVX2 and FMA (``numerics.py`` pins the libraries' code paths; this
module replaces the operations whose results no pin fixes).

torch's float64 ``exp``, ``log``, ``sqrt`` and ``sigmoid`` are not correctly rounded
(its ``sqrt`` differs from the IEEE square root in 131 of 10,000 values in [1e-4, 10]
natively, in 1,474 under ``qemu-x86_64 -cpu Haswell``; ``exp`` differs from glibc's in 59
of 10,000), and which bits they give follows the code path the library picks for the CPU.
Measured under the emulated Haswell: ``sqrt`` (and ``pow(x, 0.5)``, which is ``sqrt``)
changed bits; ``exp``, ``log`` and ``sigmoid`` did not at the sizes the stages use, but
nothing guarantees that they cannot on another CPU. So all four are routed here:

- the forward pass runs in numpy, whose baseline loops (``NPY_ENABLE_CPU_FEATURES=X86_V2``)
  call glibc's libm for ``exp`` and ``log`` (the same FMA build on every AVX2 + FMA CPU)
  and the IEEE, correctly rounded square root for ``sqrt``;
- the backward pass uses only exactly rounded multiplications, subtractions and
  divisions, in torch's own formulas (``exp``: g y, ``log``: g / x, ``sqrt``: g / (2 y),
  ``sigmoid``: g (1 - y) y), so gradients and their bits do not depend on the CPU either.
  It runs them on numpy arrays (torch's scalar build is a third of numpy's speed there),
  the same bits as in torch; under double backward and functorch transforms, in torch.
- the sigmoid, forward and derivative, is one numba pass (no fast-math: ``math.exp`` is
  glibc's ``exp`` and no multiply-add is fused, so numpy's bits) instead of numpy's four
  passes over the design's (4800, 30) hidden layers.

Each is an ``autograd.Function`` in the ``setup_context`` form with a ``vmap`` rule (the
functions are element-wise), so ``torch.func.jacrev`` and ``vmap`` work through them.
:class:`Sigmoid` replaces ``nn.Sigmoid`` in the networks, and :class:`LBFGS` is torch's
strong-Wolfe L-BFGS with a correctly rounded square root in its cubic interpolation.
Operations left to torch (``+ - * /``, matrix products and solves under MKL's
COMPATIBLE,STRICT branch, sums and means, ``std``, whose square root is the scalar IEEE
one, ``pow`` with exponent 2) give the same bits on every such CPU (measured under the
emulated Haswell; ``tests/test_portable_ops.py`` lists what a stage may call).
"""

from __future__ import annotations

import inspect
import math
import types

import numba
import numpy as np
import torch
import torch.optim.lbfgs as _torch_lbfgs
from torch._functorch.utils import unwrap_dead_wrappers as _unwrap_dead_wrappers
from torch import nn


def _numpy_unary(function, x: torch.Tensor) -> torch.Tensor:
    with np.errstate(all="ignore"):           # torch is silent on log(0), exp(1000), ...
        return torch.from_numpy(np.asarray(function(x.detach().numpy())))


@numba.njit(cache=True, fastmath=False)
def _sigmoid_kernel(a: np.ndarray, out: np.ndarray) -> None:
    for i in range(a.size):
        out[i] = 1.0 / (1.0 + math.exp(-a[i]))


@numba.njit(cache=True, fastmath=False)
def _sigmoid_derivative_kernel(grad: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
    for i in range(y.size):
        out[i] = grad[i] * (1 - y[i]) * y[i]


def _flat_map(kernel, *arrays: np.ndarray) -> np.ndarray:
    """``kernel(*flat arrays, out)`` over arrays of one shape, as an array of that shape."""
    flat = [np.ascontiguousarray(a, dtype=np.float64).reshape(-1) for a in arrays]
    out = np.empty_like(flat[0])
    kernel(*flat, out)
    return out.reshape(np.shape(arrays[0]))


def _sigmoid_numpy(a: np.ndarray) -> np.ndarray:
    """1 / (1 + e^-a) in one pass for float64 (numba, no fast-math: its ``math.exp`` is
    glibc's, so the bits of numpy's ``1.0 / (1.0 + np.exp(-a))``, without its three
    temporaries: 1.0 ms against 1.65 ms on a (4800, 30) hidden layer, measured); other
    dtypes by numpy's formula."""
    if np.asarray(a).dtype != np.float64:
        return 1.0 / (1.0 + np.exp(-a))
    return _flat_map(_sigmoid_kernel, a)


def _sigmoid_derivative(grad, y):
    """d sigmoid: grad (1 - y) y, torch's formula; on float64 arrays in one numba pass
    (the same bits: no fast-math, so no multiply-add is fused)."""
    if isinstance(grad, np.ndarray) and grad.dtype == np.float64 and y.dtype == np.float64:
        return _flat_map(_sigmoid_derivative_kernel, grad, y)
    return grad * (1 - y) * y


class _Elementwise(torch.autograd.Function):
    """An element-wise function computed by ``numpy_function``; its backward is
    ``derivative(grad, saved)``, with ``saved`` the output (``saves_output``) or the input.
    Subclasses set the three."""

    numpy_function = None
    saves_output = True

    @staticmethod
    def derivative(grad: torch.Tensor, saved: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    @classmethod
    def forward(cls, x):
        return _numpy_unary(cls.numpy_function, x)

    @classmethod
    def setup_context(cls, ctx, inputs, output):
        ctx.save_for_backward(output if cls.saves_output else inputs[0])

    @classmethod
    def backward(cls, ctx, grad):
        saved, = ctx.saved_tensors
        if torch.is_grad_enabled() or torch._C._are_functorch_transforms_active():
            return cls.derivative(grad, saved)      # double backward, jacrev: stay in torch
        # The same formula on the arrays: + - * / are correctly rounded in numpy and torch
        # alike, so the bits are torch's, at numpy's speed (torch's scalar build, pinned
        # by ``numerics.py``, is a third of it on the design's hidden layers).
        return torch.from_numpy(np.asarray(cls.derivative(grad.numpy(), saved.detach().numpy())))

    @classmethod
    def vmap(cls, info, in_dims, x):
        return cls.apply(x), in_dims[0]

    @classmethod
    def apply(cls, x):
        """torch's ``Function.apply`` without its per-call ``inspect.signature``.

        torch binds the call's arguments to ``forward``'s signature on every call to
        fill in defaults; ``forward`` has one argument and no default, and that binding
        was 15% of an on-line run. Outside functorch transforms this is what torch then
        does; inside them (``jacrev``, ``vmap``) torch's own ``apply`` runs.
        """
        if torch._C._are_functorch_transforms_active():
            return super().apply(x)
        return super(torch.autograd.Function, cls).apply(*_unwrap_dead_wrappers((x,)))


class _Exp(_Elementwise):
    numpy_function = np.exp
    derivative = staticmethod(lambda grad, y: grad * y)          # d e^x = e^x


class _Log(_Elementwise):
    numpy_function = np.log
    saves_output = False
    derivative = staticmethod(lambda grad, x: grad / x)          # d log x = 1 / x


class _Sqrt(_Elementwise):
    numpy_function = np.sqrt
    derivative = staticmethod(lambda grad, y: grad / (2 * y))    # d sqrt x = 1 / (2 sqrt x)


class _Sigmoid(_Elementwise):
    numpy_function = _sigmoid_numpy
    derivative = staticmethod(_sigmoid_derivative)                 # d s = s (1 - s)


def exp(x: torch.Tensor) -> torch.Tensor:
    """e^x, element-wise, by glibc's exp (differentiable)."""
    return _Exp.apply(x)


def log(x: torch.Tensor) -> torch.Tensor:
    """Natural logarithm, element-wise, by glibc's log (differentiable)."""
    return _Log.apply(x)


def sqrt(x: torch.Tensor) -> torch.Tensor:
    """Square root, element-wise, correctly rounded (differentiable)."""
    return _Sqrt.apply(x)


def sigmoid(x: torch.Tensor) -> torch.Tensor:
    """1 / (1 + e^-x), element-wise, with glibc's exp (differentiable)."""
    return _Sigmoid.apply(x)


class Sigmoid(nn.Module):
    """``nn.Sigmoid`` by :func:`sigmoid` (no parameters: state dicts are unchanged)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return sigmoid(x)


# --- L-BFGS ------------------------------------------------------------------------------
def _cubic_interpolate(x1, f1, g1, x2, f2, g2, bounds=None):
    """torch's ``torch.optim.lbfgs._cubic_interpolate`` (torch 2.13), line for line, with
    ``math.sqrt`` (correctly rounded) for ``d2_square.sqrt()``."""
    if bounds is not None:
        xmin_bound, xmax_bound = bounds
    else:
        xmin_bound, xmax_bound = (x1, x2) if x1 <= x2 else (x2, x1)
    d1 = g1 + g2 - 3 * (f1 - f2) / (x1 - x2)
    d2_square = d1**2 - g1 * g2
    if d2_square >= 0:
        d2 = math.sqrt(d2_square)
        if x1 <= x2:
            min_pos = x2 - (x2 - x1) * ((g2 + d2 - d1) / (g2 - g1 + 2 * d2))
        else:
            min_pos = x1 - (x1 - x2) * ((g1 + d2 - d1) / (g1 - g2 + 2 * d2))
        return min(max(min_pos, xmin_bound), xmax_bound)
    return (xmin_bound + xmax_bound) / 2.0


def _rebound(function, **names):
    """A copy of ``function`` whose global names ``names`` are replaced (torch unchanged)."""
    copy = types.FunctionType(function.__code__, {**function.__globals__, **names},
                              function.__name__, function.__defaults__, function.__closure__)
    copy.__kwdefaults__ = function.__kwdefaults__
    copy.__qualname__, copy.__doc__ = function.__qualname__, function.__doc__
    return copy


_strong_wolfe = _rebound(_torch_lbfgs._strong_wolfe, _cubic_interpolate=_cubic_interpolate)


class LBFGS(torch.optim.LBFGS):
    """torch's L-BFGS, whose strong-Wolfe line search takes a correctly rounded square
    root in its cubic interpolation.

    torch's ``_cubic_interpolate`` calls ``Tensor.sqrt`` on a 0-dim tensor, which is not
    correctly rounded and not the same on every CPU: under an emulated Haswell the
    design's first predictor fit left the native trajectory at its 43rd loss evaluation.
    ``step`` is torch's own, its ``_strong_wolfe`` torch's own, each run with this
    module's ``_cubic_interpolate`` in place of torch's (the functions' code objects are
    reused with one global name rebound; torch's module is not modified). Everything else
    is torch's: same algorithm, same iterations; only that square root's last bit moves.
    """

    step = torch.no_grad()(_rebound(inspect.unwrap(torch.optim.LBFGS.step),
                                    _strong_wolfe=_strong_wolfe))
