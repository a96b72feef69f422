"""Full-batch L-BFGS fitting of the off-line networks (tiny nets, a few thousand samples:
a second-order batch method converges in a few hundred iterations, deterministically):
``minimise``, and the off-line design's fits of its section predictors, controllers (to
the baseline policy) and V* networks (``design/offline.py``)."""

from __future__ import annotations

from typing import Callable, Iterable

import numpy as np
import torch

from ..config import Offline
from .networks import Controller, SectionPredictor, ValueNetwork, state_features, tensor as t
from ..physics.plant import mach_number
from ..portable import LBFGS, sqrt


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


def fit_predictor(predictor: SectionPredictor, w, z, w_next, u, settings: Offline,
                  generator: torch.Generator, refit_statistics: bool, gamma: float) -> dict:
    """Fit predictor i on samples (``offline.Transitions``; its standardisation statistics too if
    ``refit_statistics``); returns held-out errors against a mean-increment baseline."""
    w, z, w_next, u = t(w), t(z), t(w_next), t(u)
    inc = state_features(w_next) - state_features(w)
    if refit_statistics:
        predictor.features.fit(state_features(w))
        predictor.controls.fit(z)
        predictor.increment.fit(inc)
        predictor.utility.fit(u[:, None])
    target = torch.cat([predictor.increment(inc), predictor.utility(u[:, None])], 1)
    train, held = split(len(w), settings.held_out, generator)
    x, target_train = predictor.inputs(w[train], z[train]), target[train]
    minimise(lambda: ((predictor.net(x) - target_train) ** 2).mean(),
             predictor.net.parameters(), settings.fit_iterations)
    with torch.no_grad():
        err = predictor.standardised(w[held], z[held]) - target[held]
        trivial = target[held] - target[train].mean(0)
        w_hat, _ = predictor(w[held], z[held])
        mach_err = (mach_number(w_hat.numpy(), gamma) - mach_number(w_next[held].numpy(), gamma))
    return {"held_out_rms": sqrt(err.pow(2).mean(0)).tolist(),
            "trivial_rms": sqrt(trivial.pow(2).mean(0)).tolist(),
            "next_mach_rms": float(np.sqrt(np.mean(mach_err ** 2))),
            "samples": int(len(w))}


def fit_controller(controller: Controller, w: np.ndarray, log_alpha: np.ndarray,
                   iterations: int) -> None:
    """Fit controller i (its standardisation statistics too) to a policy's log alpha
    (n, N) at states w (n, 4): the first sweep's start from the baseline policy."""
    controller.features.fit(state_features(t(w)))
    x, target = controller.inputs(t(w)), t(log_alpha)
    minimise(lambda: ((controller.net(x) - target) ** 2).mean(),
             controller.net.parameters(), iterations)


def fit_value(value: ValueNetwork, w, cost, settings: Offline, generator: torch.Generator
              ) -> float:
    """Fit V*(i) to achieved costs-to-go; returns the held-out RMS in cost units."""
    w, cost = t(w), t(cost)
    value.features.fit(state_features(w))
    value.target.fit(cost[:, None])
    target = value.target(cost[:, None])[:, 0]
    train, held = split(len(w), settings.held_out, generator)
    x, target_train = value.inputs(w[train]), target[train]
    minimise(lambda: ((value.net(x)[:, 0] - target_train) ** 2).mean(),
             value.net.parameters(), settings.fit_iterations)
    with torch.no_grad():
        return float(sqrt((value(w[held]) - cost[held]).pow(2).mean()))
