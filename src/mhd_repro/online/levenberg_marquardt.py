"""Levenberg-Marquardt on a network's flattened weights (policy evaluation, Sec. V).

The semi-batch method of spec section 6: one damped Gauss-Newton step per time step on
the composite error of a window of samples, damping mu x10 on a rejected step and /10 on
an accepted one, never below ``floor`` (the problem is in standardised units, so a
fixed floor is meaningful); and a short batch fit at the end of an evaluation period.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
import torch.nn.functional as F
from torch.func import functional_call, jacrev

from .. import portable


def flat_parameters(module: torch.nn.Module) -> torch.Tensor:
    """The module's trainable weights as one vector (a copy)."""
    return torch.cat([p.detach().reshape(-1) for p in module.parameters()])


def set_flat_parameters(module: torch.nn.Module, flat: torch.Tensor) -> None:
    """Write a weight vector back into the module."""
    torch.nn.utils.vector_to_parameters(flat.detach().clone(), module.parameters())


def _mlp_layers(module: torch.nn.Module) -> tuple[torch.nn.Linear, torch.nn.Linear] | None:
    """The two Linear layers of a ``Linear, portable.Sigmoid, Linear`` network, else None."""
    layers = list(module.children()) if isinstance(module, torch.nn.Sequential) else []
    if (len(layers) == 3 and isinstance(layers[0], torch.nn.Linear)
            and isinstance(layers[1], portable.Sigmoid) and isinstance(layers[2], torch.nn.Linear)):
        return layers[0], layers[2]
    return None


def functional(module: torch.nn.Module) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """f(flat_weights, x) -> module(x) flattened, differentiable in the weights.

    The networks' ``Linear, portable.Sigmoid, Linear`` is written out: the same
    ``F.linear`` calls as ``nn.Linear.forward`` on the same views of the weights (so the
    same bits, value and gradient), without ``functional_call``'s module swapping, which
    took a quarter of an LM step. Other modules go through ``functional_call``.
    """
    mlp = _mlp_layers(module)
    if mlp is not None:
        first, second = mlp
        shapes = [first.weight.shape, first.bias.shape, second.weight.shape, second.bias.shape]
        sizes = [s.numel() for s in shapes]

        def mlp_f(flat: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
            w1, b1, w2, b2 = (t.reshape(s) for t, s in zip(torch.split(flat, sizes), shapes))
            return F.linear(portable.sigmoid(F.linear(x, w1, b1)), w2, b2).reshape(-1)
        return mlp_f
    return module_functional(module)


def module_functional(module: torch.nn.Module
                      ) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """:func:`functional` for any module, by ``functional_call`` (what the learner used
    for every network before its MLPs were written out; ``mhd-repro bench`` times both)."""
    names = [n for n, _ in module.named_parameters()]
    shapes = [p.shape for p in module.parameters()]
    sizes = [p.numel() for p in module.parameters()]

    def f(flat: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        params = {n: t.reshape(s) for n, t, s in zip(names, torch.split(flat, sizes), shapes)}
        return functional_call(module, params, (x,)).reshape(-1)
    return f


def jacobian(module: torch.nn.Module) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """J(flat_weights, x): d module(x) / d weights, shape (batch, weights), for ``functional``.

    The Q networks (Linear, ``portable.Sigmoid``, Linear to one output) get it in closed
    form, with the chain rule written out: the LM step needs it every time step for every
    network being evaluated, and ``torch.func.jacrev`` (one reverse pass per sample) spent
    60% of the on-line stage's time on it. Other modules fall back to ``jacrev``.
    """
    mlp = _mlp_layers(module)
    if mlp is None or mlp[1].out_features != 1:
        return jacrev(functional(module))
    hidden, inputs = mlp[0].out_features, mlp[0].in_features
    sizes = [hidden * inputs, hidden, hidden, 1]

    def jac(flat: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        w1, b1, w2, _ = torch.split(flat, sizes)
        h = portable.sigmoid(x @ w1.reshape(hidden, inputs).T + b1)     # (batch, hidden)
        d_pre = w2 * h * (1 - h)                         # d out / d (W1 x + b1), (batch, hidden)
        d_w1 = (d_pre[:, :, None] * x[:, None, :]).reshape(len(x), -1)   # row-major as W1
        return torch.cat([d_w1, d_pre, h, torch.ones(len(x), 1, dtype=flat.dtype)], 1)
    return jac


@dataclass
class Damping:
    """The LM damping of one network, carried from step to step."""

    mu: float = 1.0
    floor: float = 1e-2
    ceiling: float = 1e10


class DampedStep:
    """The damped Gauss-Newton step -(J^T J + mu I)^-1 J^T r for any damping mu > 0.

    With fewer samples m than weights p (the semi-batch window: 30 samples, 221 weights)
    it is solved in sample space, by the push-through identity
    (J^T J + mu I)^-1 J^T = J^T (J J^T + mu I)^-1: an m x m system instead of p x p, the
    same step up to rounding (``tests/test_online.py`` compares the two). It was 60% of
    an on-line run in weight space. With m >= p the weight-space system is the smaller.
    """

    def __init__(self, jac: torch.Tensor, r: torch.Tensor, sample_space: bool | None = None):
        self.sample_space = (len(jac) < jac.shape[1]) if sample_space is None else sample_space
        self.jac = jac
        if self.sample_space:
            self.gram, self.rhs = jac @ jac.T, r
        else:
            self.gram, self.rhs = jac.T @ jac, jac.T @ r
        self.eye = torch.eye(len(self.gram), dtype=jac.dtype)

    def __call__(self, mu: float) -> torch.Tensor:
        if not mu > 0:
            raise ValueError(f"the LM damping must be positive, got {mu}")
        solved = torch.linalg.solve(self.gram + mu * self.eye, -self.rhs)
        return self.jac.T @ solved if self.sample_space else solved


def lm_step(f: Callable, theta: torch.Tensor, x: torch.Tensor, y: torch.Tensor,
            damping: Damping, max_tries: int = 8, jac_fn: Callable | None = None
            ) -> tuple[torch.Tensor, bool]:
    """One Levenberg-Marquardt step on sum (f(theta, x) - y)^2.

    ``jac_fn(theta, x)`` gives df/dtheta (default ``jacrev(f)``; :func:`jacobian` has the
    closed form for the Q networks). Returns (new theta, accepted). On rejection mu grows
    x10 and the step is retried up to ``max_tries`` times; on acceptance mu shrinks /10
    (not below the floor).
    """
    r = f(theta, x) - y
    loss = float(r @ r)
    step = DampedStep((jac_fn or jacrev(f))(theta, x), r)
    for _ in range(max_tries):
        candidate = theta + step(damping.mu)
        r_new = f(candidate, x) - y
        if float(r_new @ r_new) < loss:
            damping.mu = max(damping.mu / 10.0, damping.floor)
            return candidate.detach(), True
        damping.mu = min(damping.mu * 10.0, damping.ceiling)
    return theta, False


def lm_fit(f: Callable, theta: torch.Tensor, x: torch.Tensor, y: torch.Tensor,
           damping: Damping, iterations: int, jac_fn: Callable | None = None) -> torch.Tensor:
    """``iterations`` LM steps (the batch fit at the end of an evaluation period)."""
    for _ in range(iterations):
        theta, _ = lm_step(f, theta, x, y, damping, jac_fn=jac_fn)
    return theta
