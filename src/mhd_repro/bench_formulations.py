"""The two formulations ``mhd-repro bench`` times against each other (``bench_stages.py``):
the shipped numba kernels, and the torch formulation they replaced put in by patching for
the duration of a ``with torch_formulation(work)`` block (``bench_stages``' docstring
lists what each patch replaces). Both count their work in a :class:`Work`."""

from __future__ import annotations

import contextlib
import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable
from unittest import mock

import numpy as np
import torch
import torch.optim.lbfgs as torch_lbfgs

from . import torch_reference as ref
from .design import closed_loop, fitting, lbfgs, networks, offline, qinit
from .online import common, levenberg_marquardt


@dataclass
class Work:
    """What one timed run did: call counts (of the torch replacements, the LM steps, the
    improvements, the L-BFGS line searches), every L-BFGS run as (iteration limit,
    iterations made, evaluations of the loss) and the first fit's arguments."""

    counts: Counter = field(default_factory=Counter)
    fits: list[tuple[int, int, int]] = field(default_factory=list)
    first_fit: tuple | None = None
    """(network, inputs, targets) of the first ``fit_network`` call, as it was called."""

    def summary(self) -> dict:
        return {"lm_steps": self.counts["lm.step"], "lm_fits": self.counts["lm.fit"],
                "improvements": self.counts["improve"], "lbfgs_runs": len(self.fits),
                "lbfgs_iteration_limits": sum(f[0] for f in self.fits),
                "lbfgs_iterations": sum(f[1] for f in self.fits),
                "lbfgs_evaluations": sum(f[2] for f in self.fits)}


def _counted(work: Work, name: str, function: Callable) -> Callable:
    def counted(*args, **kwargs):
        work.counts[name] += 1
        return function(*args, **kwargs)
    return counted


def _kept_first(work: Work, function: Callable) -> Callable:
    def kept(net, x, target, iterations):
        if work.first_fit is None:
            work.first_fit = (net.copy(), np.array(x), np.array(target))
        return function(net, x, target, iterations)
    return kept


def _count_shared(work: Work, stack: contextlib.ExitStack) -> None:
    """Count the LM steps, batch fits and improvements and keep the first fit's arguments,
    whichever formulation is in force."""
    for owner, name, key in ((levenberg_marquardt, "step", "lm.step"),
                             (levenberg_marquardt, "fit", "lm.fit"),
                             (common.Learner, "improve", "improve")):
        stack.enter_context(mock.patch.object(owner, name,
                                              _counted(work, key, getattr(owner, name))))
    for owner in (fitting, qinit):
        stack.enter_context(mock.patch.object(owner, "fit_network",
                                              _kept_first(work, owner.fit_network)))


TORCH_FUNCTIONS = ("mlp_forward", "lm_iteration", "lbfgs", "improvement_objective",
                   "design_objective", "rollout")
"""``torch_reference``'s functions that every torch replacement goes through: a numba run
counts any call of them (``torch_calls_in_numba_runs``: a patch left in place)."""


@contextlib.contextmanager
def numba_formulation(work: Work):
    """The shipped code, its L-BFGS runs recorded in ``work`` (a Python call per fit and
    per line search, against the milliseconds of an iteration), and any call of the torch
    formulation counted."""
    stock = lbfgs.minimise

    def recorded(objective, theta, max_iter, **kwargs):
        before = work.counts["line searches"]
        x, evaluations = stock(objective, theta, max_iter, **kwargs)
        work.fits.append((max_iter, work.counts["line searches"] - before, evaluations))
        return x, evaluations

    with contextlib.ExitStack() as stack:
        stack.enter_context(mock.patch.object(lbfgs, "minimise", recorded))
        stack.enter_context(mock.patch.object(
            lbfgs, "_strong_wolfe", _counted(work, "line searches", lbfgs._strong_wolfe)))
        for name in TORCH_FUNCTIONS:
            stack.enter_context(mock.patch.object(
                ref, name, _counted(work, f"torch.{name}", getattr(ref, name))))
        _count_shared(work, stack)
        yield work


class TorchMeanQ:
    """``improvement.MeanQ`` by torch autograd (``torch_reference.improvement_objective``)."""

    def __init__(self, controller, q, states: np.ndarray):
        self.controller, self.q, self.states = controller, q, states
        self.z = np.empty((len(states), controller.basis.shape[1]))

    def _value(self, theta: torch.Tensor) -> torch.Tensor:
        value, z = ref.improvement_objective(theta, self.controller, self.q, self.states)
        self.z = z.detach().numpy()
        return value

    def __call__(self, theta: np.ndarray) -> float:
        with torch.no_grad():
            return float(self._value(ref.tensor(theta)))

    def with_gradient(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        flat = ref.tensor(theta).requires_grad_(True)
        value = self._value(flat)
        grad, = torch.autograd.grad(value, flat)
        return float(value.detach()), grad.numpy()


@contextlib.contextmanager
def torch_formulation(work: Work):
    """The torch formulation patched in (``bench_stages``' docstring), torch on one thread
    as the stages ran it; every replacement counted in ``work.counts`` under
    ``torch.<name>``."""

    def net(self, x, theta=None):
        with torch.no_grad():
            return ref.mlp_forward(ref.tensor(self.theta if theta is None else theta),
                                   ref.tensor(x), self.INPUTS, self.HIDDEN,
                                   self.OUTPUTS).numpy()

    def currents(self, log_alpha):
        with torch.no_grad():
            return ref.currents(self, ref.tensor(log_alpha)).numpy()

    def lm_step(theta, x, y, hidden, damping, max_tries=levenberg_marquardt.MAX_TRIES):
        with torch.no_grad():
            new, accepted, damping.mu = ref.lm_iteration(
                ref.tensor(theta), ref.tensor(x), ref.tensor(y), hidden, damping.mu,
                damping.floor, damping.ceiling, max_tries)
        theta[:] = new.numpy()
        return accepted

    def lm_fit(theta, x, y, hidden, damping, iterations,
               max_tries=levenberg_marquardt.MAX_TRIES):
        flat, x, y = ref.tensor(theta), ref.tensor(x), ref.tensor(y)
        with torch.no_grad():
            for _ in range(iterations):
                flat, _, damping.mu = ref.lm_iteration(flat, x, y, hidden, damping.mu,
                                                       damping.floor, damping.ceiling,
                                                       max_tries)
        theta[:] = flat.numpy()

    def minimise(loss, theta, iterations):
        before = work.counts["line searches"]
        theta, evaluations = ref.lbfgs(loss, theta, iterations)
        work.fits.append((iterations, work.counts["line searches"] - before, evaluations))
        return theta

    def fit_network(net, x, target, iterations):
        x = ref.tensor(x)
        target = ref.tensor(np.asarray(target).reshape(len(x), net.OUTPUTS))
        net.theta = minimise(lambda th: ref.mse(th, x, target, net.HIDDEN), net.theta,
                             iterations)
        with torch.no_grad():
            return float(ref.mse(ref.tensor(net.theta), x, target, net.HIDDEN))

    def design_controller(controller, predictor, value_next, w, centre, radius, iterations,
                          exit_constants):
        def objective(theta, radius=radius):
            return ref.design_objective(theta, controller, predictor, value_next, w, centre,
                                        radius, exit_constants)
        controller.theta = minimise(objective, controller.theta, iterations)
        with torch.no_grad():        # the predicted objective: no trust-region term
            return float(objective(ref.tensor(controller.theta), radius=math.inf))

    def pass_by_pass(stock):
        def flight(self, count, explore=None, exploring=True):
            for _ in range(min(count, self.steps - self.step)):
                yield from stock(self, 1, explore, exploring)
        return flight

    rollout = _counted(work, "torch.rollout", ref.rollout)
    patches = [(networks.Network, "net", _counted(work, "torch.net", net)),
               (networks.Controller, "currents", _counted(work, "torch.currents", currents)),
               (closed_loop, "rollout", rollout), (offline, "rollout", rollout),
               (qinit, "rollout", rollout), (common, "rollout", rollout),
               (common.Learner, "flight", pass_by_pass(common.Learner.flight)),
               (common, "MeanQ", _counted(work, "torch.mean_q", TorchMeanQ)),
               (levenberg_marquardt, "step", _counted(work, "torch.lm_step", lm_step)),
               (levenberg_marquardt, "fit", _counted(work, "torch.lm_fit", lm_fit)),
               (fitting, "fit_network", _counted(work, "torch.fit_network", fit_network)),
               (qinit, "fit_network", _counted(work, "torch.fit_network", fit_network)),
               (offline, "design_controller",
                _counted(work, "torch.design_controller", design_controller)),
               (torch_lbfgs, "_strong_wolfe",
                _counted(work, "line searches", torch_lbfgs._strong_wolfe))]
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with contextlib.ExitStack() as stack:
            for owner, name, value in patches:
                stack.enter_context(mock.patch.object(owner, name, value))
            _count_shared(work, stack)
            yield work
    finally:
        torch.set_num_threads(threads)


FORMULATION = {"numba": numba_formulation, "torch": torch_formulation}


