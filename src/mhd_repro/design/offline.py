"""Off-line design on the nominal model (the paper's Ref. 10; spec section 5).

Mixed predictive control and dynamic programming, backwards over the sensors:

    for each sweep:
        sample states at every sensor: inlet states over the envelope flown through the
            upstream sections, with alpha perturbed by exp(0.3 N(0,1)) so that each
            controller sees states off its own path
        for i = 4, 3, 2, 1:
            fit section predictor i: (w_i, log alpha_i) -> (w_{i+1}, U_i) on nominal passes
            design controller i: minimise U_i + V*(i+1)(w_{i+1}), both predicted
            (resample around the design and refit, ``design_rounds`` times)
            fit V*(i) to the cost the designed controllers i..4 achieve from sensor i
                on the nominal plant
    V*(5) is the exit cost p1 (M_5 - M_e)^2.

The first sweep flies a baseline (the best uniform current for each flight condition);
later sweeps fly the designed controllers. Outputs: the networks (``design.pt``) and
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
import torch
from scipy.interpolate import RegularGridInterpolator

from .closed_loop import exit_mach, policy_log_alpha, rollout, section_currents
from ..config import PLANT_SECTIONS, Config, Envelope, load_config
from .fitting import minimise, split
from .networks import (Controller, SectionPredictor, ValueNetwork, gaussian_basis,
                       state_features, tensor as t)
from ..physics.plant import Plant, exit_mach_cost, mach_number
from ..portable import sqrt
from ..progress import log
from .. import outputs

CONFIG_SECTIONS = (*PLANT_SECTIONS, "seed", "envelope", "offline", "verification")
"""The config sections this stage reads; its rule tracks exactly these as params."""


TRUST_WEIGHT = 100.0
"""Weight of the trust-region penalty, per (log alpha)^2 outside the region."""


# --- pieces -----------------------------------------------------------------------------
def uniform_log_alpha(groups: int = 25) -> np.ndarray:
    """(N,) log alpha whose Gaussian-basis profile best fits a uniform unit current."""
    basis = gaussian_basis(groups).numpy()
    alpha, *_ = np.linalg.lstsq(basis, np.ones(groups), rcond=None)
    return np.log(np.clip(alpha, 1e-3, None))


def interpolated_uniform_current(plant: Plant, altitude_km: np.ndarray, mach: np.ndarray,
                                 scan: tuple[float, float, int], grid: tuple[int, int],
                                 envelope: Envelope) -> np.ndarray:
    """(n,) the uniform current, A/m^2, of least cost J at each flight condition (the
    design's baseline; ``optimum.best_of_uniform_scan`` is the optimiser's unrefined,
    per-pass scan).

    A log-spaced scan refined by a parabola through the best three points (in log j), run
    on a ``grid`` (altitudes x Machs) over the envelope and interpolated bilinearly in
    (altitude, Mach, log j): the best uniform current is smooth in the flight condition,
    and scanning every sampled condition took a quarter of the design's time.
    """
    nodes = (np.linspace(*envelope.altitude_km, int(grid[0])),
             np.linspace(*envelope.mach, int(grid[1])))
    alt, mch = (a.ravel() for a in np.meshgrid(*nodes, indexing="ij"))
    currents = np.geomspace(scan[0], scan[1], int(scan[2]))
    n, m = len(alt), len(currents)
    cost = plant.uniform_costs(plant.inlet(alt, mch), currents)
    k = np.clip(np.argmin(cost, axis=1), 1, m - 2)
    rows = np.arange(n)
    c0, c1, c2 = cost[rows, k - 1], cost[rows, k], cost[rows, k + 1]
    step = np.log(currents[1] / currents[0])
    denom = c0 - 2 * c1 + c2
    shift = np.where(denom > 0, 0.5 * (c0 - c2) / np.where(denom > 0, denom, 1.0), 0.0)
    log_best = (np.log(currents[k]) + np.clip(shift, -1, 1) * step).reshape(len(nodes[0]), -1)
    interpolate = RegularGridInterpolator(nodes, log_best)
    return np.exp(interpolate(np.column_stack([altitude_km, mach])))


def exit_cost_torch(config: Config, w: torch.Tensor) -> torch.Tensor:
    """V*(5): the exit cost p1 (M(w) - M_e)^2 of states (batch, 4), differentiable (torch;
    Mach number as ``plant.mach_number``, exit term ``plant.exit_mach_cost``)."""
    mach = w[:, 1] / sqrt(config.gas.gamma * w[:, 2] / w[:, 0])
    return exit_mach_cost(mach, config.cost)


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


def fly_fixed(plant: Plant, inlet: np.ndarray, log_alpha: np.ndarray) -> np.ndarray:
    """States (n, sensors, 4) of passes flown with given log alpha (n, sections, N)."""
    basis = gaussian_basis(plant.config.groups_per_section).numpy()
    sections = log_alpha.shape[1]
    states = np.full((len(inlet), sections + 1, 4), np.nan)
    states[:, 0] = inlet
    for i in range(sections):
        rows = np.flatnonzero(np.all(np.isfinite(states[:, i]), axis=1))
        currents = np.minimum(np.exp(log_alpha[rows, i]) @ basis.T,
                              plant.config.limits.current_max)
        states[rows, i + 1] = plant.section(states[rows, i], currents, i)[0]
    return states


# --- the design -------------------------------------------------------------------------
@dataclass
class Design:
    controllers: list[Controller]
    values: list[ValueNetwork]
    predictors: list[SectionPredictor]
    metrics: dict


def fit_predictor(predictor: SectionPredictor, w, z, w_next, u, settings, generator,
                  refit_statistics: bool, gamma: float) -> dict:
    """Fit predictor i on samples; returns held-out errors against a mean-increment baseline."""
    w, z, w_next, u = t(w), t(z), t(w_next), t(u)
    inc = state_features(w_next) - state_features(w)
    if refit_statistics:
        predictor.features.fit(state_features(w))
        predictor.controls.fit(z)
        predictor.increment.fit(inc)
        predictor.utility.fit(u[:, None])
    target = torch.cat([predictor.increment(inc), predictor.utility(u[:, None])], 1)
    train, held = split(len(w), settings["held_out"], generator)
    x, target_train = predictor.inputs(w[train], z[train]), target[train]
    minimise(lambda: ((predictor.net(x) - target_train) ** 2).mean(),
             predictor.net.parameters(), settings["fit_iterations"])
    with torch.no_grad():
        err = predictor.standardised(w[held], z[held]) - target[held]
        trivial = target[held] - target[train].mean(0)
        w_hat, _ = predictor(w[held], z[held])
        mach_err = (mach_number(w_hat.numpy(), gamma) - mach_number(w_next[held].numpy(), gamma))
    return {"held_out_rms": sqrt(err.pow(2).mean(0)).tolist(),
            "trivial_rms": sqrt(trivial.pow(2).mean(0)).tolist(),
            "next_mach_rms": float(np.sqrt(np.mean(mach_err ** 2))),
            "samples": int(len(w))}


def design_controller(controller: Controller, predictor: SectionPredictor, value_next, w,
                      centre, radius: float, iterations: int) -> float:
    """Minimise the predicted U_i + V*(i+1)(w_{i+1}) over controller i's weights.

    A trust region keeps log alpha within ``radius`` of the centre the predictor's data
    were drawn around: left free, L-BFGS walked to log alpha of +-200, where the
    predictor promised costs the plant does not have. Each design round recentres it.
    Returns the predicted objective (without the trust-region term).
    """
    w, centre = t(w), t(centre)
    x = controller.inputs(w)

    def predicted():
        z = controller.net(x)
        w_next, u = predictor(w, z)
        return (u + value_next(w_next)).mean(), z

    def objective():
        value, z = predicted()
        outside = torch.relu((z - centre).abs() - radius)
        return value + TRUST_WEIGHT * outside.pow(2).sum(1).mean()

    minimise(objective, controller.net.parameters(), iterations)
    with torch.no_grad():
        return float(predicted()[0])


def fit_value(value: ValueNetwork, w, cost, settings, generator) -> float:
    """Fit V*(i) to achieved costs-to-go; returns the held-out RMS in cost units."""
    w, cost = t(w), t(cost)
    value.features.fit(state_features(w))
    value.target.fit(cost[:, None])
    target = value.target(cost[:, None])[:, 0]
    train, held = split(len(w), settings["held_out"], generator)
    x, target_train = value.inputs(w[train]), target[train]
    minimise(lambda: ((value.net(x)[:, 0] - target_train) ** 2).mean(),
             value.net.parameters(), settings["fit_iterations"])
    with torch.no_grad():
        return float(sqrt((value(w[held]) - cost[held]).pow(2).mean()))


def baseline_log_alpha(plant: Plant, altitude: np.ndarray, mach: np.ndarray, settings: dict,
                       envelope: Envelope) -> np.ndarray:
    """(n, sections, N) log alpha of the baseline policy: at each flight condition the
    best uniform current (``interpolated_uniform_current``) in every section."""
    config = plant.config
    sections = config.channel.sensors - 1
    per = config.groups_per_section
    base = np.log(interpolated_uniform_current(plant, altitude, mach,
                                               settings["baseline_currents"],
                                               settings["baseline_grid"], envelope))
    baseline = np.broadcast_to(base[:, None, None] + uniform_log_alpha(per)[None, None, :],
                               (len(base), sections, len(uniform_log_alpha(per)))).copy()
    log(f"offline: baseline uniform currents {np.exp(base).min():.1f}-{np.exp(base).max():.1f} A/m^2")
    return baseline


def start_policy(controller: Controller, w: np.ndarray, baseline: np.ndarray | None,
                 settings: dict) -> tuple[np.ndarray, float]:
    """Where controller i's design starts: (centre log alpha (n, N), spread of the first
    round's samples around it).

    First sweep (``baseline`` given): the controller is fitted to the baseline policy and
    the predictor's data spread wide (``predictor_spread``); later sweeps start from the
    controller as designed, with the perturbation's spread.
    """
    if baseline is None:
        return policy_log_alpha(controller, w), settings["perturbation"]
    controller.features.fit(state_features(t(w)))
    x, target = controller.inputs(t(w)), t(baseline)
    minimise(lambda: ((controller.net(x) - target) ** 2).mean(),
             controller.net.parameters(), settings["fit_iterations"])
    return baseline, settings["predictor_spread"]


def design_rounds(plant: Plant, i: int, w: np.ndarray, controller: Controller,
                  predictor: SectionPredictor, value_next, centre: np.ndarray, spread: float,
                  settings: dict, rng: np.random.Generator, gen: torch.Generator,
                  refit_statistics: bool) -> tuple[dict, float]:
    """``design_rounds`` rounds of: sample log alpha around the centre, fly section i on
    the nominal plant, refit predictor i on all samples so far, design controller i
    against it, recentre on the new design. Returns (the last fit, the predicted
    objective)."""
    data = None
    for rnd in range(settings["design_rounds"]):
        z = centre + spread * rng.standard_normal(centre.shape)
        new = section_transitions(plant, i, controller, w, z)
        data = new if data is None else tuple(np.concatenate([a, b]) for a, b in zip(data, new))
        fit = fit_predictor(predictor, *data, settings, gen,
                            refit_statistics=(refit_statistics and rnd == 0),
                            gamma=plant.gamma)
        predicted = design_controller(controller, predictor, value_next, w,
                                      centre, spread, settings["design_iterations"])
        centre = policy_log_alpha(controller, w)
        spread = settings["perturbation"]
    return fit, predicted


def judge_on_plant(plant: Plant, i: int, w: np.ndarray, controller: Controller, value_next
                   ) -> tuple[float, np.ndarray]:
    """The design judged on the nominal plant itself, not on its predictor: mean of
    U_i + V*(i+1) over the states, and the choked flags."""
    z = policy_log_alpha(controller, w)
    w_next, u, choked, _ = plant.section(w, section_currents(controller, z), i)
    ok = ~choked
    with torch.no_grad():
        v_next = value_next(t(w_next[ok])).numpy()
    return float(np.mean(section_integral(plant, i, w_next[ok], u[ok]) + v_next)), choked


def run_design(config: Config) -> Design:
    """The whole off-line design; deterministic under ``config.seed``.

    sample inlets over the envelope; baseline policy = best uniform current
    for each sweep:
        fly the inlets to every sensor (sweep 1: the baseline, later: the controllers),
            with log alpha perturbed
        for sensor i = 4..1 (V*(5) = the exit cost):
            start from the baseline (sweep 1) or the designed controller
            rounds: sample, fit predictor i, design controller i against V*(i+1)
            judge the design on the nominal plant; fit V*(i) to the costs-to-go
    """
    settings = config.raw["offline"]
    rng = np.random.default_rng(config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    plant = Plant(config, "nominal")
    sections = config.channel.sensors - 1
    per = config.groups_per_section
    cmax = config.limits.current_max
    sigma = settings["perturbation"]

    altitude, mach = config.envelope.sample(rng, settings["states_per_sensor"])
    inlet = plant.inlet(altitude, mach)
    baseline = baseline_log_alpha(plant, altitude, mach, settings, config.envelope)

    controllers = [Controller(gen, groups=per, current_max=cmax) for _ in range(sections)]
    predictors = [SectionPredictor(gen) for _ in range(sections)]
    values = [ValueNetwork(gen) for _ in range(sections)]
    metrics: dict = {"sweeps": []}
    value_exit = lambda w: exit_cost_torch(config, w)  # noqa: E731  (V*(5))

    for sweep in range(settings["design_sweeps"]):
        offsets = sigma * rng.standard_normal(baseline.shape)
        if sweep == 0:
            states = fly_fixed(plant, inlet, baseline + offsets)
        else:
            states = rollout(plant, controllers, inlet, 0, offsets).states
        sweep_metrics = []
        for i in reversed(range(sections)):
            t0 = time.time()
            rows = np.flatnonzero(np.all(np.isfinite(states[:, i]), axis=1))
            w = states[rows, i]
            value_next = values[i + 1] if i + 1 < sections else value_exit
            centre, spread = start_policy(controllers[i], w,
                                          baseline[rows, i] if sweep == 0 else None, settings)
            fit, predicted = design_rounds(plant, i, w, controllers[i], predictors[i],
                                           value_next, centre, spread, settings, rng, gen,
                                           refit_statistics=sweep == 0)
            actual, choked = judge_on_plant(plant, i, w, controllers[i], value_next)
            ctg = rollout(plant, controllers, w, i).cost
            value_rms = fit_value(values[i], w, ctg, settings, gen)
            entry = {"sensor": i + 1, "predictor": fit, "predicted_objective": predicted,
                     "plant_objective": actual, "choked_fraction": float(choked.mean()),
                     "value_held_out_rms": value_rms, "states": int(len(rows))}
            sweep_metrics.append(entry)
            log(f"offline: sweep {sweep + 1} sensor {i + 1}: predicted {predicted:.3f}, "
                f"plant {actual:.3f}, next-Mach rms {fit['next_mach_rms']:.4f}, "
                f"V* rms {value_rms:.3f} ({time.time() - t0:.2f} s)")
        metrics["sweeps"].append(sweep_metrics)
    return Design(controllers, values, predictors, metrics)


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
    torch.save({"controllers": [c.state_dict() for c in design.controllers],
                "values": [v.state_dict() for v in design.values],
                "predictors": [p.state_dict() for p in design.predictors]}, path)


def load_design(config: Config, path: Path):
    """(controllers, values, predictors) from ``design.pt``."""
    state = torch.load(path, weights_only=True)
    gen = torch.Generator().manual_seed(0)
    per, cmax = config.groups_per_section, config.limits.current_max
    nets = {"controllers": lambda: Controller(gen, groups=per, current_max=cmax),
            "values": lambda: ValueNetwork(gen), "predictors": lambda: SectionPredictor(gen)}
    out = []
    for key, make in nets.items():
        mods = []
        for sd in state[key]:
            m = make()
            m.load_state_dict(sd)
            mods.append(m)
        out.append(mods)
    return tuple(out)


# --- CLI --------------------------------------------------------------------------------
OUTPUTS = {"design": "design.pt", "metrics": "design_metrics.json"}
"""The stage's outputs: name -> file name under --out-dir."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    outputs.add_arguments(parser, OUTPUTS, "results/offline")


def run(args) -> int:
    config = load_config(args.config, args.overrides)
    torch.set_num_threads(1)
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
