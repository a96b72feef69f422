"""Model-based baseline: certainty-equivalence redesign on section models refitted on-line.

The off-line design's own machinery (Ref. 10; ``offline.py``) re-used on the actual
plant's observations: Case 1's flight with Case 1's exploration (the same random stream,
so the same altitudes and the same draws), and every 150 passes the section predictors
are refitted and the DP design is redone backwards on them.

    if nominal_weight > 0: draw nominal transitions of each section around the design
        (once, on the nominal model: no actual passes)
    for each of the 5 periods:
        fly 150 passes, one section (chosen uniformly) exploring          (Eqs. 8-9)
        store each section's transition (w_i, log alpha_i) -> (w_{i+1}, U_i)
        refit predictor i, warm-started, on the actual transitions so far and the
            nominal ones if ``nominal_weight`` > 0 (that share of the loss)
        propagate inlets over the envelope through the refitted predictors under the
            controllers in force, alpha perturbed as in the off-line design
        for i = 4..1 (V*(5) = the exit cost):
            redesign controller i: minimise predicted U_i + V*(i+1)(w_{i+1}), within
                ``trust_radius`` of the controller in force
            (i > 1) refit V*(i) to the cost-to-go controllers i..4 reach on the predictors

How the nominal data are weighted: through the warm start, not the loss. Each refit
starts from the predictor in force (at first the off-line design's, fitted on nominal
passes), so where the flight has not been the predictor stays what the nominal data made
it. Nominal transitions can also take a share ``nominal_weight`` of the loss; on seed 0 any
share hurt, because where both kinds of data exist they disagree by the model error and
the fit splits the difference (gap closed at 750 passes: 91% with none, 87% with 0.001,
73% with 0.01, 71% with 0.1, 45% with 0.5; predictor error on the actual transitions
0.005 with none, 0.1 with 0.1, in standardised units). The config's share is 0.
"""

from __future__ import annotations

import numpy as np

from ..design.closed_loop import policy_log_alpha, rollout
from ..design.fitting import fit_network, minimise, mse_objective, rms
from ..design.networks import SectionPredictor, ValueNetwork, state_features
from ..design.offline import (Transitions, design_controller, exit_cost, exit_costs,
                              section_integral, section_transitions)
from ..online.common import Learner
from ..physics.plant import Plant

# --- data -------------------------------------------------------------------------------
def observed(plant: Plant, episode) -> dict[int, Transitions]:
    """Each section's transition in one pass (sections past a choke give none)."""
    out = {}
    for i in range(episode.utility.shape[1]):
        w, w_next = episode.readings[:, i], episode.readings[:, i + 1]
        if np.all(np.isfinite(w_next)):
            out[i] = (w, episode.log_alpha[:, i], w_next,
                      section_integral(plant, i, w_next, episode.utility[:, i]))
    return out


def nominal_transitions(config, controllers, rng: np.random.Generator, n: int
                        ) -> dict[int, Transitions]:
    """n transitions per section on the nominal plant: inlets over the envelope flown by
    the controllers with alpha x exp(perturbation N(0, 1)), as the off-line design samples."""
    sigma = config.offline.perturbation
    plant = Plant(config, "nominal")
    inlet = plant.inlet(*config.envelope.sample(rng, n))
    shape = (n, len(controllers), controllers[0].basis.shape[1])
    states = rollout(plant, controllers, inlet, 0, sigma * rng.standard_normal(shape)).states
    out = {}
    for i, controller in enumerate(controllers):
        w = states[np.all(np.isfinite(states[:, i]), axis=1), i]
        z = policy_log_alpha(controller, w) + sigma * rng.standard_normal((len(w), shape[2]))
        out[i] = section_transitions(plant, i, controller, w, z)
    return out


def stack(samples: list[Transitions]) -> Transitions:
    return tuple(np.concatenate(parts) for parts in zip(*samples))


# --- the redesign -----------------------------------------------------------------------
def refit_predictor(predictor: SectionPredictor, actual: Transitions,
                    nominal: Transitions | None, nominal_weight: float, iterations: int
                    ) -> float:
    """Warm-started L-BFGS on (1 - weight) x mean error on the actual transitions +
    weight x mean error on the nominal ones (none if ``nominal`` is None); the
    predictor's statistics stay fixed.
    Returns the RMS next-state-feature error on the actual transitions, standardised."""
    def problem(w, z, w_next, u):
        inc = state_features(w_next) - state_features(w)
        target = np.concatenate([predictor.increment(inc), predictor.utility(u[:, None])], 1)
        return predictor.inputs(w, z), target

    xa, ya = problem(*actual)
    if nominal is None:
        fit_network(predictor, xa, ya, iterations)
    else:
        on_actual, on_nominal = mse_objective(predictor, xa, ya), mse_objective(predictor, *problem(*nominal))

        def loss(theta):
            (la, ga), (ln, gn) = on_actual(theta), on_nominal(theta)
            return ((1 - nominal_weight) * la + nominal_weight * ln,
                    (1 - nominal_weight) * ga + nominal_weight * gn)
        predictor.theta = minimise(loss, predictor.theta, iterations)
    return float(rms((predictor.net(xa) - ya)[:, :4]))


def predicted_states(predictors, controllers, inlet: np.ndarray, sigma: float,
                     rng: np.random.Generator) -> list[np.ndarray]:
    """States at sensors 1..4 of inlets flown through the predictors, the controllers'
    alpha perturbed by exp(sigma N(0, 1))."""
    states = [inlet]
    for predictor, controller in zip(predictors[:-1], controllers[:-1]):
        w = states[-1]
        z = controller.log_alpha(w)
        z = z + sigma * rng.standard_normal(z.shape)
        states.append(predictor(w, z)[0])
    return states


def predicted_cost_to_go(config, predictors, controllers, w: np.ndarray, start: int
                         ) -> np.ndarray:
    """Cost from sensor ``start`` of the controllers flown through the predictors."""
    total = np.zeros(len(w))
    for predictor, controller in zip(predictors[start:], controllers[start:]):
        w, u = predictor(w, controller.log_alpha(w))
        total = total + u
    return total + exit_cost(config, w)


def refit_value(value: ValueNetwork, w: np.ndarray, cost: np.ndarray, iterations: int) -> None:
    """Warm-started fit of V*(i) to costs-to-go; its statistics stay fixed."""
    fit_network(value, value.inputs(w), value.target(cost[:, None]), iterations)


def redesign(learner: Learner, predictors, values, actual, nominal, rng) -> list[dict]:
    """Refit the predictors, then the DP design backwards on them (module docstring)."""
    s = learner.config.baselines.redesign
    config, controllers = learner.config, learner.controllers
    errors = [refit_predictor(predictors[i], stack(actual[i]),
                              None if nominal is None else nominal[i],
                              s.nominal_weight, s.fit_iterations)
              for i in range(learner.sections)]
    inlet = learner.plant.inlet(*config.envelope.sample(rng, s.states))
    states = predicted_states(predictors, controllers, inlet, config.offline.perturbation, rng)
    for i in reversed(range(learner.sections)):
        value_next = values[i + 1] if i + 1 < learner.sections else None
        centre = policy_log_alpha(controllers[i], states[i])
        design_controller(controllers[i], predictors[i], value_next, states[i], centre,
                          s.trust_radius, s.design_iterations, exit_costs(config))
        if i > 0:
            cost = predicted_cost_to_go(config, predictors, controllers, states[i], i)
            refit_value(values[i], states[i], cost, s.fit_iterations)
    return [{"sensor": i + 1, "predictor_rms": errors[i], "transitions": len(actual[i])}
            for i in range(learner.sections)]


def learn(learner: Learner, values: list[ValueNetwork], predictors: list[SectionPredictor]
          ) -> None:
    """Fly and redesign; ``values`` and ``predictors`` (the off-line design's V* and
    section models) are refitted in place."""
    s = learner.config.baselines.redesign
    rng = np.random.default_rng([learner.config.seed, 1])
    nominal = None
    if s.nominal_weight > 0:
        nominal = nominal_transitions(learner.config, learner.controllers, rng,
                                      s.nominal_samples)
    actual: dict[int, list[Transitions]] = {i: [] for i in range(learner.sections)}
    period = learner.steps // s.periods
    for _ in range(s.periods):
        for episode, _ in learner.flight(period):
            for i, sample in observed(learner.plant, episode).items():
                actual[i].append(sample)
        learner.record_improvement(redesign(learner, predictors, values, actual, nominal, rng))
