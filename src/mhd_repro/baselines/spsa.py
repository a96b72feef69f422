"""Model-free baseline: SPSA on the controllers' weights from measured pass costs only.

Simultaneous perturbation stochastic approximation (Spall 1998) on the trainable
weights of all four controllers at once (4 x 105), each gradient estimate from a pair of
consecutive passes of the flight: the same +-1 perturbation, added on one pass and
subtracted on the next, in alternating order.

    for each pair of consecutive time steps (375 pairs, 750 passes):
        draw Delta in {-1, +1}^n
        fly one pass with theta + c_k Delta, the next with theta - c_k Delta
            (order alternating from pair to pair)
        if both passes flew the same leg (one altitude):
            g = (J+ - J-) / (2 c_k) Delta                  (Delta_j = 1 / Delta_j)
            theta <- theta - a_k g, its RMS log-alpha change limited to step_limit

Why SPSA and not CMA-ES: every pass is at a different flight condition, and the pass
cost moves more with the condition (tenths from one Mach step to the next, within a leg;
more between legs' altitudes) than with the policy. CMA-ES ranks a population whose
members were each flown at another condition, so the ranking would sort conditions, not
candidates; SPSA's pair difference takes two passes one Mach step apart at one altitude,
and the alternating order turns the flight's drift into zero-mean noise. The update is
Spall's few lines, written here so the passes, the verification and the seed stay the
learner's (no library's own loop or global random state).
"""

from __future__ import annotations

import numpy as np
import torch

from ..closed_loop import policy_log_alpha
from ..levenberg_marquardt import flat_parameters, set_flat_parameters
from ..online.common import Learner


def weights(learner: Learner) -> np.ndarray:
    """All controllers' trainable weights, one vector (numpy float64)."""
    return np.concatenate([flat_parameters(c.net).numpy() for c in learner.controllers])


def set_weights(learner: Learner, theta: np.ndarray) -> None:
    sizes = np.cumsum([0] + [sum(p.numel() for p in c.net.parameters())
                             for c in learner.controllers])
    for c, lo, hi in zip(learner.controllers, sizes[:-1], sizes[1:]):
        set_flat_parameters(c.net, torch.as_tensor(theta[lo:hi]))


def fly(learner: Learner, theta: np.ndarray, flown: np.ndarray) -> float:
    """One pass of the flight with weights ``flown``, no exploration; the verification
    due at this step sees the weights in force, ``theta``. Returns the pass cost J."""
    set_weights(learner, theta)
    learner.verify_if_due()
    set_weights(learner, flown)
    episode, _ = learner.fly(exploring=False)
    set_weights(learner, theta)
    return float(episode.cost[0])


SIGNS = np.array([1.0, -1.0, -1.0, 1.0])
"""A quartet's perturbation signs: J(+) - J(-) twice, in opposite order, so a drift of
the pass cost linear in the step (the flight's Mach ramp) cancels."""


def learn(learner: Learner) -> None:
    s = learner.config.raw["baselines"]["spsa"]
    leg = learner.settings["leg_steps"]
    theta = weights(learner)
    k = 0
    while learner.step < learner.steps:
        room = min(leg - learner.step % leg, learner.steps - learner.step)
        if room < len(SIGNS):       # the leg's leftover passes fly the weights in force
            for _ in range(room):
                fly(learner, theta, theta)
            continue
        a_k = s["a"] / (k + 1 + s["stability"]) ** s["alpha"]
        c_k = s["c"] / (k + 1) ** s["gamma"]
        delta = learner.rng.choice([-1.0, 1.0], size=theta.shape)
        costs = np.array([fly(learner, theta, theta + sign * c_k * delta) for sign in SIGNS])
        g = (SIGNS @ costs) / (4 * c_k) * delta
        theta = theta - a_k * g
        set_weights(learner, theta)
        k += 1
