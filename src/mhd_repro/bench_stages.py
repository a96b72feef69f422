"""The on-line learner's and the off-line design's part of ``mhd-repro bench``: each timed
as shipped and as it was before it was sped up, in the same process, so the ratio says
what the change bought on this machine whatever its load (issue 20).

``previous_implementation`` puts the earlier code paths back for the duration of a
``with`` block (by patching, so the shipped modules carry no switch):

- torch's own ``autograd.Function.apply`` for ``portable``'s element-wise functions (it
  binds every call's arguments with ``inspect.signature``);
- ``functional_call`` for the networks' functional form (``module_functional``);
- the LM step solved in weight space, a 221 x 221 system per try, not 30 x 30;
- the atmosphere computed on every pass instead of once per trajectory;
- the sigmoid in numpy's four passes (negate, exp, add, divide) instead of one numba
  pass, and the element-wise derivatives in torch instead of on numpy arrays.

The design uses the first and the last of these (the same bits either way): its two runs
must give the same bits (the bench says whether they did). The learner's LM step differs
in rounding between the two, so its two runs agree to rounding, not to the bit (the bench
reports the difference).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import time
from unittest import mock

import numpy as np
import torch

from . import portable
from .config import Config
from .design import offline
from .design.networks import Controller, QNetwork, state_features, tensor as t
from .online import common, levenberg_marquardt, simultaneous
from .physics.plant import Plant

SMALL_DESIGN = {"states_per_sensor": 300, "fit_iterations": 40, "design_iterations": 20}
"""The off-line settings of the bench's design (the shipped config's takes ~1-2 min a
run; ``--full-design`` times that one)."""


def _inlet_per_pass(learner: common.Learner, step: int) -> np.ndarray:
    tr = learner.trajectory
    return learner.plant.inlet(tr.altitude_km[step], tr.mach[step])


def _sigmoid_four_passes(a: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-a))


def _backward_in_torch(cls, ctx, grad):
    saved, = ctx.saved_tensors
    return cls.derivative(grad, saved)


@contextlib.contextmanager
def previous_implementation():
    """The learner and the fits with their earlier code paths (module docstring)."""
    stock_apply = torch.autograd.Function.apply.__func__
    with contextlib.ExitStack() as stack:
        stack.enter_context(mock.patch.object(portable._Elementwise, "apply",
                                              classmethod(stock_apply)))
        stack.enter_context(mock.patch.object(common, "functional",
                                              levenberg_marquardt.module_functional))
        stack.enter_context(mock.patch.object(
            levenberg_marquardt, "DampedStep",
            functools.partial(levenberg_marquardt.DampedStep, sample_space=False)))
        stack.enter_context(mock.patch.object(common.Learner, "inlet", _inlet_per_pass))
        stack.enter_context(mock.patch.object(portable._Sigmoid, "numpy_function",
                                              staticmethod(_sigmoid_four_passes)))
        stack.enter_context(mock.patch.object(portable._Elementwise, "backward",
                                              classmethod(_backward_in_torch)))
        yield


def synthetic_learner(config: Config) -> common.Learner:
    """A Case 1 learner with untrained networks drawn from the config seed and a step
    limit of 0: it flies, evaluates (LM steps, batch fits), tries its 40 improvement
    candidates per network and verifies like a real run, but never moves a controller,
    so both implementations fly the same passes (the bench needs no design). Each
    network's standardisation is fitted to envelope inlets; the controllers sit near
    10 A/m^2."""
    gen = torch.Generator().manual_seed(config.seed)
    plant = Plant(config, "actual")
    w = t(plant.inlet(*config.envelope.sample(np.random.default_rng(config.seed), 200)))
    controllers, q_networks = [], []
    for _ in range(config.channel.sensors - 1):
        controller = Controller(gen, groups=config.groups_per_section,
                                current_max=config.limits.current_max)
        controller.features.fit(state_features(w))
        with torch.no_grad():
            controller.net[2].bias.fill_(math.log(10.0 / 2.5))   # 5 bumps add up ~2.5x
            q = QNetwork(gen)
            q.features.fit(state_features(w))
            q.controls.fit(controller.log_alpha(w))
        controllers.append(controller)
        q_networks.append(q)
    return common.Learner(config, "simultaneous", controllers, q_networks, 0.0,
                          common.case_rng(config, "simultaneous"),
                          simultaneous.steps(config)).start()


def _time_learner(config: Config) -> tuple[float, common.Learner]:
    learner = synthetic_learner(config)
    start = time.perf_counter()
    simultaneous.learn(learner)
    return time.perf_counter() - start, learner


def learner_benchmark(config: Config) -> dict:
    """Case 1's learning loop on :func:`synthetic_learner`, as shipped and as before:
    passes per second, the ratio and whether both flew the same passes. (Their Q networks
    agree only to rounding at first: on untrained networks the LM's accept/reject
    decisions soon amplify that; ``tests/test_online.py`` checks the two steps agree.)"""
    warm = synthetic_learner(config)          # numba kernels loaded, torch warmed up
    for sensor, sample in common.monte_carlo_samples(*warm.time_step(explore=0)).items():
        warm.evaluate(sensor, [sample])
    seconds, learner = _time_learner(config)
    with previous_implementation():
        before, previous = _time_learner(config)
    passes = learner.step
    return {"passes": passes, "seconds": seconds, "passes_per_s": passes / seconds,
            "previous_seconds": before, "previous_passes_per_s": passes / before,
            "speedup": before / seconds,
            "same_passes": learner.flight_log == previous.flight_log}


def design_benchmark(config: Config, full: bool = False) -> dict:
    """One off-line design (the shipped settings if ``full``, else ``SMALL_DESIGN``), as
    shipped and as before; seconds each, the ratio and whether the two gave the same bits.
    A small design runs first, untimed: the first design of a process loads the kernels
    and warms torch up, and timed first it came out 25% slower than the same code after."""
    small = config.replace(offline=dataclasses.replace(config.offline, **SMALL_DESIGN))
    offline.run_design(small.replace(offline=dataclasses.replace(
        small.offline, fit_iterations=5, design_iterations=5)))
    if not full:
        config = small
    start = time.perf_counter()
    design = offline.run_design(config)
    seconds = time.perf_counter() - start
    with previous_implementation():
        start = time.perf_counter()
        previous = offline.run_design(config)
        before = time.perf_counter() - start
    same = all(torch.equal(a, b) for new, old in
               zip(design.controllers + design.values + design.predictors,
                   previous.controllers + previous.values + previous.predictors)
               for a, b in zip(new.state_dict().values(), old.state_dict().values()))
    return {"settings": "config" if full else SMALL_DESIGN, "seconds": seconds,
            "previous_seconds": before, "speedup": before / seconds, "same_bits": bool(same)}
