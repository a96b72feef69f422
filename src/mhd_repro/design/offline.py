"""Off-line design on the nominal model (the paper's Ref. 10; spec section 5).

Mixed predictive control and dynamic programming, backwards over the sensors:

    for each sweep:
        sample states at every sensor: inlet states over the envelope flown through the
            upstream sections, with alpha perturbed by exp(perturbation N(0,1)) (0.3) so
            that each controller sees states off its own path
        for i = 4, 3, 2, 1:
            fit section predictor i: (w_i, log alpha_i) -> (w_{i+1}, U_i) on nominal passes
            design controller i: minimise U_i + V*(i+1)(w_{i+1}), both predicted
            (resample around the design and refit, ``design_rounds`` times)
            fit V*(i) to the cost the designed controllers i..4 achieve from sensor i
                on the nominal plant
    V*(5) is the exit cost p1 (M_5 - M_e)^2.

The first sweep has no designed controllers yet: it flies the baseline policy (the best
uniform current for each flight condition, ``baseline_policy``), fits each controller to it,
spreads its first predictor samples wide and fits the controllers' and predictors'
standardisation statistics; later sweeps fly and start from the designed controllers
(``SweepStart``, the one place the two differ). Outputs: the networks (``design.npz``) and
``design_metrics.json`` with the design's exit Mach and cost at the 9 points of Eq. 20 on
the nominal model and on the actual plant (the paper's "before").
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .baseline_policy import baseline_log_alpha, fixed_policy_states
from .closed_loop import exit_mach, policy_log_alpha, rollout, section_currents
from ..config import PLANT_SECTIONS, Config, Offline, load_config
from .fitting import fit_controller, fit_predictor, fit_value, minimise
from . import networks
from .networks import Controller, SectionPredictor, ValueNetwork
from .objectives import design_problem
from ..physics.plant import Plant, mach_number
from ..progress import log
from .. import outputs

CONFIG_SECTIONS = (*PLANT_SECTIONS, "seed", "envelope", "offline", "verification")
"""The config sections this stage reads; its rule tracks exactly these as params."""


NET_STREAM = 3
"""The second key of the design's stream for network weights and held-out splits,
``default_rng([seed, NET_STREAM])`` (the states and perturbations draw from
``default_rng(seed)``)."""


# --- pieces -----------------------------------------------------------------------------
def exit_costs(config: Config) -> tuple[float, float, float]:
    """V*(5)'s constants, the exit cost p1 (M(w) - M_e)^2: (gamma, p1, M_e)."""
    return config.gas.gamma, config.cost.p1, config.cost.exit_mach_target


def exit_cost(config: Config, w: np.ndarray) -> np.ndarray:
    """V*(5) of states (batch, 4): p1 (M(w) - M_e)^2 (``plant.exit_mach_cost``)."""
    mach = mach_number(w, config.gas.gamma)
    return config.cost.p1 * np.square(mach - config.cost.exit_mach_target)


def section_integral(plant: Plant, index: int, w_next: np.ndarray, utility: np.ndarray
                     ) -> np.ndarray:
    """U_i without the exit terms (which V*(5) carries), for non-choked passes."""
    if index < plant.config.channel.sensors - 2:
        return utility
    return utility - plant.exit_cost(mach_number(w_next, plant.gamma), np.full(len(w_next), np.nan))


Transitions = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""A section's samples: (w_i (n, 4), log alpha_i (n, N), w_{i+1} (n, 4), U_i without the
exit terms (n,))."""


def section_transitions(plant: Plant, index: int, controller: Controller, w: np.ndarray,
                        log_alpha: np.ndarray) -> Transitions:
    """Section ``index`` flown from states w with log alpha (n, N); the passes that did
    not choke, as a predictor's training samples."""
    w_next, u, choked, _ = plant.section(w, section_currents(controller, log_alpha), index)
    keep = ~choked
    return (w[keep], log_alpha[keep], w_next[keep],
            section_integral(plant, index, w_next[keep], u[keep]))


# --- the design -------------------------------------------------------------------------
def design_controller(controller: Controller, predictor: SectionPredictor,
                      value_next: ValueNetwork | None, w, centre, radius: float,
                      iterations: int, exit_constants: tuple[float, float, float]) -> float:
    """Minimise the predicted U_i + V*(i+1)(w_{i+1}) over controller i's weights
    (``objectives.design_objective``; ``value_next`` None: the exit cost, with
    ``exit_constants`` (gamma, p1, M_e), ``exit_costs``).

    A trust region keeps log alpha within ``radius`` of the centre the predictor's data
    were drawn around: left free, L-BFGS walked to log alpha of +-200, where the
    predictor promised costs the plant does not have. Each design round recentres it.
    Returns the predicted objective (without the trust-region term).
    """
    objective, predicted = design_problem(controller, predictor, value_next, w, centre,
                                          radius, exit_constants)
    controller.theta = minimise(objective, controller.theta, iterations)
    return float(predicted(controller.theta))


@dataclass
class Design:
    """The off-line design: one controller, V* network and section predictor per section
    (sensor i's at index i - 1), and the metrics of its sweeps."""

    controllers: list[Controller]
    values: list[ValueNetwork]
    predictors: list[SectionPredictor]
    metrics: dict


@dataclass(frozen=True)
class SweepStart:
    """Where a sweep starts: the one place the first sweep differs from the later ones.

    The first sweep (``baseline`` given, (n, sections, N) log alpha of the baseline policy
    at the n sampled inlets) has no designed controllers yet: it flies the baseline
    policy, fits each controller to it before designing it, spreads its first round of
    predictor samples by ``predictor_spread`` and fits the controllers' and predictors'
    standardisation statistics (kept ever after). Later sweeps (``baseline`` None) fly the
    controllers as designed and start each design from them, spread by ``perturbation``.
    """

    baseline: np.ndarray | None
    spread: float
    """Spread of the first design round's log alpha samples around the start (dimensionless)."""

    @property
    def refit_statistics(self) -> bool:
        """Whether the predictors' standardisation statistics are fitted (first sweep)."""
        return self.baseline is not None

    def states(self, plant: Plant, controllers: list[Controller], inlet: np.ndarray,
               offsets: np.ndarray) -> np.ndarray:
        """(n, sensors, 4) the sweep's states: the inlets (n, 4) flown with log alpha
        perturbed by ``offsets`` (n, sections, N); NaN past a choke."""
        if self.baseline is None:
            return rollout(plant, controllers, inlet, 0, offsets).states
        return fixed_policy_states(plant, inlet, self.baseline + offsets)

    def centre(self, controller: Controller, index: int, rows: np.ndarray, w: np.ndarray,
               settings: Offline) -> np.ndarray:
        """(n, N) log alpha controller ``index`` starts its design from at states w (the
        sweep's states ``rows`` at its sensor); the first sweep fits the controller to it."""
        if self.baseline is None:
            return policy_log_alpha(controller, w)
        target = self.baseline[rows, index]
        fit_controller(controller, w, target, settings.fit_iterations)
        return target


def sweep_start(sweep: int, baseline: np.ndarray, settings: Offline) -> SweepStart:
    """Where sweep ``sweep`` (0-based) starts (``SweepStart``)."""
    if sweep == 0:
        return SweepStart(baseline, settings.predictor_spread)
    return SweepStart(None, settings.perturbation)


def design_rounds(plant: Plant, i: int, w: np.ndarray, controller: Controller,
                  predictor: SectionPredictor, value_next, centre: np.ndarray,
                  start: SweepStart, settings: Offline, rng: np.random.Generator,
                  net_rng: np.random.Generator) -> tuple[dict, float]:
    """``design_rounds`` rounds of: sample log alpha around the centre, fly section i on
    the nominal plant, refit predictor i on all samples so far, design controller i
    against it, recentre on the new design. The first round starts from ``centre`` with
    the sweep's spread; later ones from the design, spread by ``perturbation``. Returns
    (the last fit, the predicted objective)."""
    data, spread = None, start.spread
    for rnd in range(settings.design_rounds):
        z = centre + spread * rng.standard_normal(centre.shape)
        new = section_transitions(plant, i, controller, w, z)
        data = new if data is None else tuple(np.concatenate([a, b]) for a, b in zip(data, new))
        fit = fit_predictor(predictor, *data, settings, net_rng,
                            refit_statistics=(start.refit_statistics and rnd == 0),
                            gamma=plant.gamma)
        predicted = design_controller(controller, predictor, value_next, w, centre, spread,
                                      settings.design_iterations, exit_costs(plant.config))
        centre, spread = policy_log_alpha(controller, w), settings.perturbation
    return fit, predicted


def judge_on_plant(plant: Plant, i: int, w: np.ndarray, controller: Controller, value_next
                   ) -> tuple[float, np.ndarray]:
    """The design judged on the nominal plant itself, not on its predictor: mean of
    U_i + V*(i+1) over the states, and the choked flags."""
    z = policy_log_alpha(controller, w)
    w_next, u, choked, _ = plant.section(w, section_currents(controller, z), i)
    ok = ~choked
    v_next = (exit_cost(plant.config, w_next[ok]) if value_next is None
              else value_next(w_next[ok]))
    return float(np.mean(section_integral(plant, i, w_next[ok], u[ok]) + v_next)), choked


def design_sensor(plant: Plant, i: int, states: np.ndarray, start: SweepStart,
                  design: Design, settings: Offline, rng: np.random.Generator,
                  net_rng: np.random.Generator) -> dict:
    """Sensor i + 1's step of a sweep, from the sweep's states (n, sensors, 4) that reach
    it: design controller i against V*(i+2) (the exit cost past the last section), judge
    it on the nominal plant, fit V*(i+1) to the costs-to-go the controllers i.. achieve.
    Returns its metrics."""
    rows = np.flatnonzero(np.all(np.isfinite(states[:, i]), axis=1))
    w = states[rows, i]
    controller, value = design.controllers[i], design.values[i]
    last = i + 1 == len(design.values)
    value_next = None if last else design.values[i + 1]
    centre = start.centre(controller, i, rows, w, settings)
    fit, predicted = design_rounds(plant, i, w, controller, design.predictors[i], value_next,
                                   centre, start, settings, rng, net_rng)
    actual, choked = judge_on_plant(plant, i, w, controller, value_next)
    cost_to_go = rollout(plant, design.controllers, w, i).cost
    value_rms = fit_value(value, w, cost_to_go, settings, net_rng)
    return {"sensor": i + 1, "predictor": fit, "predicted_objective": predicted,
            "plant_objective": actual, "choked_fraction": float(choked.mean()),
            "value_held_out_rms": value_rms, "states": int(len(rows))}


def run_design(config: Config) -> Design:
    """The whole off-line design; deterministic under ``config.seed``.

    sample inlets over the envelope; baseline policy = best uniform current
    for each sweep (where it starts: ``sweep_start``):
        fly the inlets to every sensor (sweep 1: the baseline, later: the controllers),
            with log alpha perturbed
        for sensor i = 4..1 (V*(5) = the exit cost; ``design_sensor``):
            start from the baseline (sweep 1) or the designed controller
            rounds: sample, fit predictor i, design controller i against V*(i+1)
            judge the design on the nominal plant; fit V*(i) to the costs-to-go
    """
    settings = config.offline
    rng = np.random.default_rng(config.seed)
    net_rng = np.random.default_rng([config.seed, NET_STREAM])
    plant = Plant(config, "nominal")
    sections = config.channel.sensors - 1
    per = config.groups_per_section
    cmax = config.limits.current_max

    altitude, mach = config.envelope.sample(rng, settings.states_per_sensor)
    inlet = plant.inlet(altitude, mach)
    baseline = baseline_log_alpha(plant, altitude, mach, settings, config.envelope)

    # built in this order: their initial weights are the network stream's first draws
    controllers = [Controller.new(net_rng, groups=per, current_max=cmax)
                   for _ in range(sections)]
    predictors = [SectionPredictor.new(net_rng) for _ in range(sections)]
    values = [ValueNetwork.new(net_rng) for _ in range(sections)]
    design = Design(controllers, values, predictors, {"sweeps": []})

    for sweep in range(settings.design_sweeps):
        start = sweep_start(sweep, baseline, settings)
        offsets = settings.perturbation * rng.standard_normal(baseline.shape)
        states = start.states(plant, controllers, inlet, offsets)
        sweep_metrics = []
        for i in reversed(range(sections)):
            t0 = time.time()
            entry = design_sensor(plant, i, states, start, design, settings, rng, net_rng)
            sweep_metrics.append(entry)
            log(f"offline: sweep {sweep + 1} sensor {i + 1}: predicted "
                f"{entry['predicted_objective']:.3f}, plant {entry['plant_objective']:.3f}, "
                f"next-Mach rms {entry['predictor']['next_mach_rms']:.4f}, "
                f"V* rms {entry['value_held_out_rms']:.3f} ({time.time() - t0:.2f} s)")
        design.metrics["sweeps"].append(sweep_metrics)
    return design


def evaluate(config: Config, controllers: list[Controller]) -> dict:
    """Exit Mach and cost of the controllers at the 9 points, nominal and actual plant."""
    alt, mach = config.verification.points()
    out = {"altitude_km": alt.tolist(), "mach": mach.tolist()}
    for kind in Plant.KINDS:
        plant = Plant(config, kind)
        r = rollout(plant, controllers, plant.inlet(alt, mach))
        out[kind] = {"exit_mach": exit_mach(r, plant).tolist(), "cost": r.cost.tolist(),
                     "choked": r.choked.tolist(), "mean_cost": float(np.mean(r.cost)),
                     "currents": r.currents.tolist()}
    return out


# --- saving -----------------------------------------------------------------------------
def save_design(design: Design, path: Path) -> None:
    networks.save(path, controllers=design.controllers, values=design.values,
                  predictors=design.predictors)


def load_design(config: Config, path: Path):
    """(controllers, values, predictors) from ``design.npz``."""
    per, cmax = config.groups_per_section, config.limits.current_max
    nets = networks.load(path, controllers=lambda a: Controller.from_arrays(a, per, cmax),
                         values=ValueNetwork.from_arrays, predictors=SectionPredictor.from_arrays)
    return nets["controllers"], nets["values"], nets["predictors"]


# --- CLI --------------------------------------------------------------------------------
OUTPUTS = {"design": "design.npz", "metrics": "design_metrics.json"}
"""The stage's outputs: name -> file name under --out-dir."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    outputs.add_arguments(parser, OUTPUTS, "results/offline")


def run(args) -> int:
    config = load_config(args.config, args.overrides)
    t0 = time.time()
    design = run_design(config)
    paths = outputs.paths(args, OUTPUTS)
    save_design(design, paths["design"])
    metrics = {"design": design.metrics, "points": evaluate(config, design.controllers)}
    rp = config.verification.report_point
    pts = metrics["points"]
    k = config.verification.report_index()
    metrics["report_point"] = {
        "altitude_km": rp.altitude_km, "mach": rp.mach,
        "exit_mach_nominal": pts["nominal"]["exit_mach"][k],
        "exit_mach_actual": pts["actual"]["exit_mach"][k],
        "profiles": {kind: Plant(config, kind).profile(rp.altitude_km, rp.mach,
                                                       np.array(pts[kind]["currents"][k]))
                     for kind in Plant.KINDS}}
    paths["metrics"].write_text(json.dumps(metrics, indent=2))
    log(f"offline: design at ({rp.altitude_km} km, M {rp.mach}): exit Mach "
        f"{metrics['report_point']['exit_mach_nominal']:.3f} nominal, "
        f"{metrics['report_point']['exit_mach_actual']:.3f} actual; 9-point mean cost "
        f"{pts['nominal']['mean_cost']:.3f} nominal, {pts['actual']['mean_cost']:.3f} actual "
        f"({time.time() - t0:.1f} s)")
    return 0
