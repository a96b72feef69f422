"""Full-batch L-BFGS fitting of the off-line networks (tiny nets, a few thousand samples:
a second-order batch method converges in a few hundred iterations, deterministically):
``minimise``, ``fit_network`` (mean squared error on standardised inputs and targets), and
the off-line design's fits of its section predictors, controllers (to the baseline
policy) and V* networks (``design/offline.py``)."""

from __future__ import annotations

import numpy as np

from ..config import Offline
from . import lbfgs, mlp
from .networks import Controller, Network, SectionPredictor, ValueNetwork, state_features
from ..physics.plant import mach_number


def minimise(objective: lbfgs.Objective, theta: np.ndarray, iterations: int = 300
             ) -> np.ndarray:
    """Minimise ``objective`` (theta -> (loss, gradient)) from ``theta`` with strong-Wolfe
    L-BFGS (``lbfgs.minimise``: history 20, tolerances 1e-10 on the gradient and 1e-14 on
    the change); returns the final weights."""
    return lbfgs.minimise(objective, theta, iterations, history_size=20, tolerance_grad=1e-10,
                          tolerance_change=1e-14)[0]


def mse_objective(net: type[Network] | Network, x: np.ndarray, target: np.ndarray):
    """theta -> (mean squared error of the network's trainable layers on standardised
    inputs x (n, INPUTS) against targets (n, OUTPUTS), its gradient)."""
    xt = np.ascontiguousarray(np.asarray(x, dtype=np.float64).T)
    target = np.ascontiguousarray(target, dtype=np.float64).reshape(len(x), net.OUTPUTS)

    def objective(theta):
        grad = np.empty_like(theta)
        return mlp.mse_and_gradient(theta, xt, target, net.HIDDEN, grad), grad
    return objective


def fit_network(net: Network, x: np.ndarray, target: np.ndarray, iterations: int) -> float:
    """Fit ``net``'s weights (in place) to targets on standardised inputs by L-BFGS from
    its current weights; returns the final mean squared error."""
    objective = mse_objective(net, x, target)
    net.theta = minimise(objective, net.theta, iterations)
    return objective(net.theta)[0]


def split(n: int, held_out: float, rng: np.random.Generator):
    """Random train / held-out index split of n samples."""
    perm = rng.permutation(n)
    k = int(round(n * held_out))
    return perm[k:], perm[:k]


def rms(x: np.ndarray, axis=None) -> np.ndarray:
    """Root mean square (numpy's sums, a reported error, not a trained quantity)."""
    return np.sqrt(np.mean(np.square(x), axis=axis))


def fit_predictor(predictor: SectionPredictor, w, z, w_next, u, settings: Offline,
                  rng: np.random.Generator, refit_statistics: bool, gamma: float) -> dict:
    """Fit predictor i on samples (``offline.Transitions``; its standardisation statistics too if
    ``refit_statistics``); returns held-out errors against a mean-increment baseline."""
    f = state_features(w)
    inc = state_features(w_next) - f
    if refit_statistics:
        predictor.features.fit(f)
        predictor.controls.fit(z)
        predictor.increment.fit(inc)
        predictor.utility.fit(u[:, None])
    target = np.concatenate([predictor.increment(inc), predictor.utility(u[:, None])], 1)
    train, held = split(len(w), settings.held_out, rng)
    fit_network(predictor, predictor.inputs(w[train], z[train]), target[train],
                settings.fit_iterations)
    err = predictor.standardised(w[held], z[held]) - target[held]
    trivial = target[held] - target[train].mean(0)
    w_hat, _ = predictor(w[held], z[held])
    mach_err = mach_number(w_hat, gamma) - mach_number(w_next[held], gamma)
    return {"held_out_rms": rms(err, 0).tolist(), "trivial_rms": rms(trivial, 0).tolist(),
            "next_mach_rms": float(rms(mach_err)), "samples": int(len(w))}


def fit_controller(controller: Controller, w: np.ndarray, log_alpha: np.ndarray,
                   iterations: int) -> None:
    """Fit controller i (its standardisation statistics too) to a policy's log alpha
    (n, N) at states w (n, 4): the first sweep's start from the baseline policy."""
    controller.features.fit(state_features(w))
    fit_network(controller, controller.inputs(w), log_alpha, iterations)


def fit_value(value: ValueNetwork, w, cost, settings: Offline, rng: np.random.Generator
              ) -> float:
    """Fit V*(i) to achieved costs-to-go; returns the held-out RMS in cost units."""
    value.features.fit(state_features(w))
    value.target.fit(cost[:, None])
    target = value.target(cost[:, None])
    train, held = split(len(w), settings.held_out, rng)
    fit_network(value, value.inputs(w[train]), target[train], settings.fit_iterations)
    return float(rms(value(w[held]) - cost[held]))
