"""The plant validation stage: the batched RK4 plant against the solve_ivp reference.

Over the config's ``validation`` grid (altitudes x Mach numbers x current profiles, both
plants) the stage measures how far the plant is from ``reference.reference_pass`` (exit
Mach, cost J, choke position, choke flags), how well it keeps the conservation laws
(mass flux and the total-enthalpy balance), the power budget at the spec's sanity anchor,
the integrator's convergence order, and the speed of both integrators. It writes one JSON
of plain numbers and, beside it, the data of the validation figure (profiles, convergence,
errors over the grid), which ``plots.plant`` draws in a rule of its own: compute never
plots.

The energy balance is checked through the cost integral, which the plant integrates with
the same RK4 stages as the state: its integrand is
q1 (Q_b - P_el) / (rho v) + r1 (j_b a_g)^2, so

    (J_integral(x) - r1 a_g^2 sum_g j_g^2 dx_g) / q1 = int_0^x S_E / (rho v) dx,

and since rho v is constant along a constant-area channel that is exactly the change of
the total enthalpy h0 = gamma/(gamma-1) P/rho + v^2/2 (spec section 1).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import itertools
import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from . import kernels
from ..config import PLANT_SECTIONS, Config, load_config
from ..progress import log
from .plant import Plant, mach_number, total_enthalpy
from .reference import reference_pass

CONFIG_SECTIONS = (*PLANT_SECTIONS, "seed", "verification", "validation")
"""The config sections this stage reads; its rule tracks exactly these as params."""

CURRENT_RANGE = (1.0, 100.0)
"""A/m^2: random profiles are drawn log-uniform in this range (the stiff regime)."""

CONVERGENCE_LEVELS = 5
"""Step-control refinements 2^-k, k = 0..4, of the convergence study."""

CONVERGENCE_CASE = {"altitude_km": 27.0, "mach": 7.2, "kind": "actual", "uniform": 60.0}
"""The stiff corner: lowest altitude and Mach (densest flow), faster recombination."""

CONVERGENCE_REFERENCE = {"method": "Radau", "rtol": 1e-10}
"""Radau at 1e-10 agrees with Radau at 1e-12 to ~1e-14 in exit Mach on these cases; the
default LSODA at 1e-10 is off by up to ~3e-9, which would floor the refined levels."""


PROFILE_GROUPS = 1500
"""Sampling of the profile figure: every 2 mm (the current there is uniform)."""


def random_profiles(rng: np.random.Generator, n: int, groups: int,
                    low: float = CURRENT_RANGE[0], high: float = CURRENT_RANGE[1]
                    ) -> np.ndarray:
    """(n, groups) piecewise-constant currents, each group log-uniform in [low, high] A/m^2."""
    return np.exp(rng.uniform(np.log(low), np.log(high), size=(n, groups)))


def validation_cases(config: Config, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The grid: every (altitude, Mach) point with the uniform and the random profiles.

    Returns a dict with ``altitude_km`` (N,), ``mach`` (N,), ``currents`` (N, groups)
    in A/m^2 and ``uniform`` (N,) bool (False for random profiles).
    """
    val = config.validation
    groups = config.channel.groups
    uniform = np.repeat(np.asarray(val.currents, float)[:, None], groups, axis=1)
    alt, mach, currents, is_uniform = [], [], [], []
    for h in val.grid_altitude_km:
        for m in val.grid_mach:
            profiles = np.vstack([uniform, random_profiles(rng, val.random_profiles, groups)])
            alt += [h] * len(profiles)
            mach += [m] * len(profiles)
            currents.append(profiles)
            is_uniform += [True] * len(uniform) + [False] * val.random_profiles
    return {"altitude_km": np.array(alt), "mach": np.array(mach),
            "currents": np.vstack(currents), "uniform": np.array(is_uniform)}


REFERENCE_KEYS = ("exit_mach", "cost", "choked", "x_choke")
"""What the comparison reads of a reference pass."""


def _reference_values(plant: Plant, inlet: np.ndarray, currents: np.ndarray) -> tuple:
    r = reference_pass(plant, inlet, currents)
    return tuple(getattr(r, key)[0] for key in REFERENCE_KEYS)


def workers() -> int:
    """Processes for the reference passes: numba's thread count (the rule's threads)."""
    return max(1, int(os.environ.get("NUMBA_NUM_THREADS", "1")))


@contextlib.contextmanager
def reference_map(count: int):
    """The ``map`` the reference passes run through: ``count`` processes (``spawn``, not
    ``fork``, as numba's threads may be running), or the builtin for one. Each pass runs
    on its own, so its values are those of one process."""
    if count <= 1:
        yield map
        return
    with ProcessPoolExecutor(count, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield pool.map


def compare_with_reference(plant: Plant, cases: dict[str, np.ndarray], mapper=map) -> dict:
    """Plant and reference on every case; per-case arrays and the timing of both. The
    reference passes (solve_ivp, whose right-hand side is a Python call per evaluation)
    run through ``mapper`` (:func:`reference_map`)."""
    inlet = plant.inlet(cases["altitude_km"], cases["mach"])
    currents = cases["currents"]
    result = plant.run(inlet, currents)
    repeats = 3                       # best of a few: the machine is shared
    plant_time = min(_timed(lambda: plant.run(inlet, currents)) for _ in range(repeats))
    ref = {key: [] for key in REFERENCE_KEYS}
    start = time.perf_counter()
    passes = mapper(_reference_values, itertools.repeat(plant), inlet, currents)
    for b, values in enumerate(passes):
        for key, value in zip(REFERENCE_KEYS, values):
            ref[key].append(value)
        if (b + 1) % 20 == 0 or b + 1 == len(inlet):
            log(f"  {plant.kind}: reference pass {b + 1}/{len(inlet)}")
    ref_time = time.perf_counter() - start
    return {"plant": result, "reference": {k: np.array(v) for k, v in ref.items()},
            "plant_passes_per_s": len(inlet) / plant_time,
            "reference_passes_per_s": len(inlet) / ref_time}


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def error_summary(plant_result, ref: dict[str, np.ndarray]) -> dict[str, float]:
    """Max/mean absolute plant-reference differences; x_choke where both choke."""
    both = plant_result.choked & ref["choked"]
    out = {"cases": int(len(ref["exit_mach"])),
           "choked_cases": int(both.sum()),
           "choke_disagreements": int(np.sum(plant_result.choked != ref["choked"]))}
    for name, a, b in [("exit_mach", plant_result.exit_mach, ref["exit_mach"]),
                       ("cost", plant_result.cost, ref["cost"]),
                       ("x_choke", plant_result.x_choke[both], ref["x_choke"][both])]:
        err = np.abs(a - b)
        out[f"{name}_max_abs_error"] = float(err.max()) if err.size else 0.0
        out[f"{name}_mean_abs_error"] = float(err.mean()) if err.size else 0.0
    return out


def conservation_residuals(plant: Plant, inlet: np.ndarray, currents: np.ndarray
                           ) -> dict[str, np.ndarray]:
    """Conservation along the channel at every group boundary the pass reaches.

    Returns ``mass_flux`` (batch,): max_x |rho v (x) / rho v (0) - 1|, and ``energy``
    (batch,): max_x |h0(x) - h0(0) - int_0^x S_E/(rho v) dx| / h0(0), the integral taken
    from the cost integral (module docstring).
    """
    currents = plant.clip_currents(np.atleast_2d(currents))
    seg = plant.propagate(inlet, currents)
    w = seg.states
    flux = w[..., 0] * w[..., 1]
    mass = np.nanmax(np.abs(flux / flux[:, :1] - 1.0), axis=1)
    cfg = plant.config
    current_term = cfg.cost.r1 * cfg.channel.group_beam_area ** 2 * plant.group_length \
        * np.concatenate([np.zeros((len(currents), 1)), np.cumsum(currents ** 2, axis=1)], axis=1)
    source = (seg.cost_integral - current_term) / cfg.cost.q1
    h0 = total_enthalpy(w, plant.gamma)
    energy = np.nanmax(np.abs(h0 - h0[:, :1] - source), axis=1) / h0[:, 0]
    return {"mass_flux": mass, "energy": energy}


def power_budget(plant: Plant, altitude_km: float, mach: float, current: float) -> dict:
    """Mass flow, beam power and extracted electrical power of one uniform-current pass.

    P_el is derived from the energy balance (``Plant.power_budget``) and cross-checked by
    the trapezoidal rule on the group-boundary profile.
    """
    cfg = plant.config
    ch = cfg.channel
    inlet = plant.inlet(altitude_km, mach)
    currents = np.full((1, ch.groups), float(current))
    seg = plant.propagate(inlet, currents)
    if seg.choked[0]:
        raise ValueError("the power budget needs a pass that does not choke")
    w = seg.states[0]
    budget = plant.power_budget(seg, currents[0])
    sigma = kernels.conductivity(w[:, 0], w[:, 3], plant.constants)
    p_el = kernels.electrical_power(sigma, w[:, 1], plant.constants)
    quadrature = float(np.trapezoid(p_el, dx=plant.group_length) * ch.area)
    return {"altitude_km": altitude_km, "mach": mach, "current": current,
            "mass_flow_kg_s": budget["mass_flow"], "beam_power_W": budget["beam_power"],
            "electrical_power_W": budget["electrical_power"],
            "electrical_power_trapezoid_W": quadrature,
            "exit_mach": float(mach_number(seg.states[0, -1], plant.gamma))}


def convergence_study(config: Config, altitude_km: float, mach: float, currents: np.ndarray,
                      kind: str, levels: int | None = None) -> dict:
    """Exit-Mach error against a tight reference as the step control is refined.

    Level k scales both ``relaxation_fraction`` and ``transient_fraction`` by 2^-k.
    The order is the least-squares slope of log(error) against log(mean step).
    ``levels`` defaults to ``CONVERGENCE_LEVELS``, the reference to ``CONVERGENCE_REFERENCE``
    (both read at call time, so a quick test can lower them).
    """
    levels = CONVERGENCE_LEVELS if levels is None else levels
    ref_plant = Plant(config, kind)
    inlet = ref_plant.inlet(altitude_km, mach)
    reference = reference_pass(ref_plant, inlet[0], currents, **CONVERGENCE_REFERENCE)
    mean_step, error = [], []
    for k in range(levels):
        it = config.integrator
        scaled = dataclasses.replace(it, relaxation_fraction=it.relaxation_fraction * 2.0 ** -k,
                                     transient_fraction=it.transient_fraction * 2.0 ** -k)
        plant = Plant(config.replace(integrator=scaled), kind)
        seg = plant.propagate(inlet, currents[None])
        exit_mach = mach_number(seg.end_state, plant.gamma)[0]
        mean_step.append(config.channel.length / seg.steps[0])
        error.append(abs(exit_mach - reference.exit_mach[0]))
    mean_step, error = np.array(mean_step), np.array(error)
    order = np.polyfit(np.log(mean_step), np.log(np.maximum(error, 1e-300)), 1)[0]
    return {"mean_step_m": mean_step.tolist(), "exit_mach_error": error.tolist(),
            "order": float(order), "reference": dict(CONVERGENCE_REFERENCE)}


def profile_data(config: Config, groups: int = PROFILE_GROUPS) -> dict:
    """Profiles along the channel at the verification points, nominal, ``plot_current``.

    The current is uniform, so splitting the channel into ``groups`` groups changes only
    where the state is sampled (every L / groups), not the physics: it resolves the n_e
    rise from the seed density within the first centimetres.
    """
    fine = config.replace(channel=dataclasses.replace(config.channel, groups=groups))
    plant = Plant(fine, "nominal")
    alt, mach = config.verification.points()
    current = config.validation.plot_current
    result = plant.fly(alt, mach, np.full((len(alt), groups), current), profiles=True)
    w = result.profiles
    return {"x": result.x, "altitude_km": alt, "mach": mach, "current": current,
            "choke_mach": config.limits.choke_mach,
            "exit_mach_target": config.cost.exit_mach_target,
            "equilibrium_density": float(kernels.equilibrium_density(
                float(current), plant.beta, plant.constants)),
            "x_choke": result.x_choke,
            "profile_mach": mach_number(w, plant.gamma), "pressure": w[..., 2],
            "electron_density": w[..., 3],
            "conductivity": kernels.conductivity(w[..., 0], w[..., 3], plant.constants)}


def validate_plant(config: Config) -> tuple[dict, dict]:
    """Run the whole stage; returns (metrics for the JSON, data for the figure).

    draw the grid (uniform and random profiles at every altitude x Mach)
    for each plant: plant vs reference on the grid, conservation residuals, speed
    the power budget at the report point
    the convergence order at the stiff corner (a random and a uniform profile)
    the profiles along the channel at the verification points (the figure)
    """
    rng = np.random.default_rng(config.seed)
    cases = validation_cases(config, rng)
    tolerance = config.validation.mach_tolerance
    x_tolerance = config.validation.x_choke_tolerance
    log(f"validation grid: {len(cases['mach'])} cases per plant")
    metrics = {"cases_per_plant": int(len(cases["mach"])), "mach_tolerance": tolerance,
               "x_choke_tolerance_m": x_tolerance, "plants": {}}
    scatter = {}
    with reference_map(workers()) as mapper:          # one set of processes for both plants
        for kind in Plant.KINDS:
            metrics["plants"][kind], scatter[kind] = plant_summary(
                Plant(config, kind), cases, tolerance, x_tolerance, mapper)
    metrics["within_tolerance"] = all(p["within_tolerance"] for p in metrics["plants"].values())
    metrics["choke_disagreements"] = sum(p["choke_disagreements"]
                                         for p in metrics["plants"].values())

    anchor = config.verification.report_point
    metrics["power_budget"] = power_budget(Plant(config, "nominal"), anchor.altitude_km,
                                           anchor.mach, config.validation.plot_current)
    log(f"power budget: {metrics['power_budget']}")

    metrics["convergence"] = convergence(config, rng)
    return metrics, {"profiles": profile_data(config), "scatter": scatter,
                     "convergence": metrics["convergence"], "tolerance": tolerance}


def plant_summary(plant: Plant, cases: dict[str, np.ndarray], tolerance: float,
                  x_tolerance: float, mapper=map) -> tuple[dict, dict]:
    """One plant on the grid: (its metrics: errors against the reference, tolerances met,
    conservation residuals, speed; the figure's scatter: per case the mean current, the
    profile kind, the choke flag and the exit-Mach error)."""
    comparison = compare_with_reference(plant, cases, mapper)
    summary = error_summary(comparison["plant"], comparison["reference"])
    summary["within_tolerance"] = bool(
        summary["exit_mach_max_abs_error"] <= tolerance
        and summary["x_choke_max_abs_error"] <= x_tolerance)
    inlet = plant.inlet(cases["altitude_km"], cases["mach"])
    residuals = conservation_residuals(plant, inlet, cases["currents"])
    summary["mass_flux_max_rel_deviation"] = float(residuals["mass_flux"].max())
    summary["energy_max_rel_residual"] = float(residuals["energy"].max())
    # Speeds go to the log, not the metrics: a committed result must not change when
    # only the machine's load does (the benchmark is `mhd-repro bench`).
    log(f"  {plant.kind}: max |dM_exit| = {summary['exit_mach_max_abs_error']:.2e}, "
        f"choke disagreements {summary['choke_disagreements']}, "
        f"mass flux {summary['mass_flux_max_rel_deviation']:.1e}, "
        f"energy {summary['energy_max_rel_residual']:.1e}; "
        f"{comparison['plant_passes_per_s']:.0f} passes/s against the reference's "
        f"{comparison['reference_passes_per_s']:.1f}")
    scatter = {"mean_current": cases["currents"].mean(axis=1),
               "uniform": cases["uniform"], "choked": comparison["plant"].choked,
               "error": np.abs(comparison["plant"].exit_mach
                               - comparison["reference"]["exit_mach"])}
    return summary, scatter


def convergence(config: Config, rng: np.random.Generator) -> dict:
    """The convergence study at ``CONVERGENCE_CASE`` for a random profile (drawn from
    ``rng``) and a uniform one; ``order`` is the mean of their orders."""
    case = CONVERGENCE_CASE
    stiff = {"random profile": random_profiles(rng, 1, config.channel.groups)[0],
             f"uniform {case['uniform']:g} A/m^2": np.full(config.channel.groups, case["uniform"])}
    result = {"altitude_km": case["altitude_km"], "mach": case["mach"],
              "kind": case["kind"], "cases": {}}
    for name, currents in stiff.items():
        study = convergence_study(config, case["altitude_km"], case["mach"], currents,
                                  case["kind"])
        result["cases"][name] = study
        log(f"convergence, {name}: order {study['order']:.2f}")
    result["order"] = float(np.mean([s["order"] for s in result["cases"].values()]))
    return result


def plain(value):
    """``value`` (the figure data: dicts of arrays and numbers) as JSON-ready Python: arrays
    as (nested) lists, NaN as None (JSON has no NaN); ``plots.plant.read_figure_data``
    reads it back, every float exactly."""
    if isinstance(value, dict):
        return {key: plain(v) for key, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, float) and np.isnan(value):
        return None
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mhd-repro validate`` (``--config`` is the CLI's common option)."""
    parser.add_argument("--json-out", default="results/plant/validation.json",
                        help="metrics JSON to write")
    parser.add_argument("--figure-data", default="results/plant/validation_figure.json",
                        help="data of the validation figure to write (JSON; "
                             "'mhd-repro plot-plant' draws it)")


def run(args: argparse.Namespace) -> int:
    """Run the stage; exit status 1 if the plant misses a tolerance or a choke flag."""
    start = time.perf_counter()
    config = load_config(args.config, args.overrides)
    metrics, figure_data = validate_plant(config)
    for path in (args.json_out, args.figure_data):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json_out).write_text(json.dumps(metrics, indent=2) + "\n")
    Path(args.figure_data).write_text(json.dumps(plain(figure_data), allow_nan=False) + "\n")
    log(f"wrote {args.json_out} and {args.figure_data} in {time.perf_counter() - start:.1f} s")
    return 0 if metrics["within_tolerance"] and metrics["choke_disagreements"] == 0 else 1
