"""Model-free baseline: SPSA on the controllers' weights from measured pass costs only.

Simultaneous perturbation stochastic approximation (Spall 1998) on the trainable
weights of all four controllers at once (4 x 105 = 420), each gradient estimate from a
quartet of consecutive passes of the flight with one +-1 perturbation: added, subtracted,
subtracted, added.

    for each leg of 25 passes (one altitude, Mach ramping):
        for each of its 6 quartets of passes (the 25th flies the weights in force):
            draw Delta in {-1, +1}^420
            fly 4 passes with theta + c_k Delta, theta - c_k Delta, theta - c_k Delta,
                theta + c_k Delta: costs J1..J4
            g = ((J1 - J2) + (J4 - J3)) / (4 c_k) Delta          (1 / Delta_j = Delta_j)
            theta <- theta - a_k g
    a_k = a / (k + 1 + A)^0.602, c_k = c / (k + 1)^0.101 (Spall's gains)

The verification every 30 passes sees the weights in force, never a perturbed pass.

Why quartets: from one pass to the next the flight's Mach changes and the pass cost with
it, by 0.12-0.15 per step on seed 0's design, more than a perturbation moves it (the pair
difference has a spread of 0.085 at c = 0.01). In (+, -, -, +) a drift linear in the step
cancels; a pair would carry it into every estimate.

Why a step bound (config ``baselines.spsa.step_bound``; the shipped config flies without
one, Spall's update as written): under a load factor that switches from leg to leg
(config ``model_errors.load_disturbance``) a quartet still flies one leg, so one load,
and the Mach ramp leaves little in its difference (median 0.0009 against 0.019). But on legs above the design's load the Lorentz
force (1 - k) decelerates less, the exit Mach sits further above M_e (1.62-1.64 against
1.55 near k = 0.5, the development seeds' first 150 passes) where its cost is steeper,
and the 95th percentile of |J(+) - J(-)| is 0.27 at k = 0.53-0.57 and 0.37 above, against
0.09-0.13 elsewhere and 0.064 on the reference family. Each weight moves by a_k (J(+) -
J(-)) / (2 c_k), so a few such differences, most of them early where a_k is largest,
moved every weight by 1.2-22 c_k: 16 of the 17 updates that raised the 9-point cost by
more than 0.1 (+11.4 in all, +10.8 on legs above k = 0.53; the reference family has one,
+0.17). A bound of c_k, the perturbation's own size, keeps each move inside the region
the difference measured (``baselines/spsa_diagnosis.py``).

Why SPSA and not CMA-ES: every pass is at a different flight condition, and the pass
cost moves more with the condition (tenths from one Mach step to the next, within a leg;
more between legs' altitudes) than with the policy. CMA-ES ranks a population whose
members were each flown at another condition, so the ranking would sort conditions, not
candidates; SPSA's differences take passes one Mach step apart at one altitude, with the
drift cancelled. The update is
Spall's few lines, written here so the passes, the verification and the seed stay the
learner's (no library's own loop or global random state).
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..config import Spsa
from ..online.common import Learner


def weights(learner: Learner) -> np.ndarray:
    """All controllers' trainable weights, one vector (a copy), controller 1's first."""
    return np.concatenate([c.theta for c in learner.controllers])


def set_weights(learner: Learner, theta: np.ndarray) -> None:
    """Give each controller its part of ``theta`` (:func:`weights`' layout)."""
    sizes = np.cumsum([c.theta.size for c in learner.controllers])[:-1]
    for c, part in zip(learner.controllers, np.split(np.asarray(theta, float), sizes)):
        c.theta = part.copy()


def pass_cost(learner: Learner, theta: np.ndarray, flown: np.ndarray) -> float:
    """One pass of the flight with weights ``flown``, no exploration; the verification
    due at this step sees the weights in force, ``theta``. Returns the pass cost J."""
    set_weights(learner, theta)
    learner.verify_if_due()
    set_weights(learner, flown)
    episode, _ = learner.time_step(exploring=False)
    return float(episode.cost[0])


SIGNS = np.array([1.0, -1.0, -1.0, 1.0])
"""A quartet's perturbation signs: J(+) - J(-) twice, in opposite order, so a drift of
the pass cost linear in the step (the flight's Mach ramp) cancels."""


def search(theta: np.ndarray, passes: int, leg: int, evaluate: Callable, gains: Spsa,
           rng: np.random.Generator, step_bound: float | None = None) -> np.ndarray:
    """SPSA over ``passes`` evaluations in legs of ``leg``; returns the final weights.

    ``evaluate(in_force, flown)`` flies the next pass with weights ``flown`` while
    ``in_force`` are the weights the search holds, and returns its cost. Quartets never
    straddle a leg (a new altitude); a leg's leftover passes fly the weights in force.
    ``gains``: Spall's a, c, alpha, gamma and stability (module docstring).
    ``step_bound``: None (Spall's update as written, the stage's) or b > 0: each update
    moves every weight by at most b c_k (the module docstring's "Why a step bound").
    """
    k, done = 0, 0
    while done < passes:
        room = min(leg - done % leg, passes - done)
        if room < len(SIGNS):
            for _ in range(room):
                evaluate(theta, theta)
            done += room
            continue
        a_k = gains.a / (k + 1 + gains.stability) ** gains.alpha
        c_k = gains.c / (k + 1) ** gains.gamma
        delta = rng.choice([-1.0, 1.0], size=theta.shape)
        costs = np.array([evaluate(theta, theta + sign * c_k * delta) for sign in SIGNS])
        # SIGNS @ costs: two differences J(+) - J(-), each ~ 2 c_k (grad . delta)
        step = a_k * (SIGNS @ costs) / (len(SIGNS) * c_k)     # of every weight, +-
        if step_bound is not None:
            step = min(max(step, -step_bound * c_k), step_bound * c_k)
        theta = theta - step * delta
        done += len(SIGNS)
        k += 1
    return theta


def learn(learner: Learner) -> None:
    """SPSA over the learner's passes, legs of the flight's ``online.leg_steps``."""
    theta = search(weights(learner), learner.steps, learner.config.online.leg_steps,
                   lambda in_force, flown: pass_cost(learner, in_force, flown),
                   learner.config.baselines.spsa, learner.rng,
                   learner.config.baselines.spsa.step_bound)
    set_weights(learner, theta)
