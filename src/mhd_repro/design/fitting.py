"""Full-batch L-BFGS fitting of the off-line networks (tiny nets, a few thousand samples:
a second-order batch method converges in a few hundred iterations, deterministically)."""

from __future__ import annotations

from typing import Callable, Iterable

import torch

from ..portable import LBFGS


def minimise(loss_fn: Callable[[], torch.Tensor], params: Iterable[torch.nn.Parameter],
             iterations: int = 300) -> float:
    """Minimise ``loss_fn()`` over ``params`` with strong-Wolfe L-BFGS (torch's, with a
    correctly rounded square root in its line search: ``portable.LBFGS``); returns the
    final loss."""
    params = list(params)
    opt = LBFGS(params, lr=1.0, max_iter=iterations, history_size=20,
                tolerance_grad=1e-10, tolerance_change=1e-14, line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        return loss

    opt.step(closure)
    with torch.no_grad():
        return float(loss_fn())


def split(n: int, held_out: float, generator: torch.Generator):
    """Random train / held-out index split of n samples."""
    perm = torch.randperm(n, generator=generator)
    k = int(round(n * held_out))
    return perm[k:], perm[:k]
