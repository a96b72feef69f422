"""True-optimum reference: the 100 beam currents of one pass optimised directly.

At each verification point of Eq. 20 and for each plant (the nominal model and the
actual plant), minimise J (Eq. 3, as ``Plant.run`` computes it) over the currents j_b of
all groups, bounded to [current_min, current_max], with L-BFGS-B and the exact discrete
adjoint gradient of ``gradient.py``. The start is the best uniform current of a scan,
which puts the optimiser on the smooth, non-choking side of the cost (from uniform
500 A/m^2 L-BFGS-B stops at a choked point, J = +13.2, in the high-current corner). A
probe that chokes gets the plant's finite penalty cost and its exact slope, so the line
search backs off from it like from any other bad point; from a choking start at
30 A/m^2 the optimiser reaches the same optimum. A
seeded random restart per problem checks that the minimum does not depend on the start.

Neither the paper nor its usual reproductions have this reference: it tells how far the
off-line design is from the nominal optimum and how close on-line learning gets to the
actual plant's. Because an optimiser finds every place where the integrator is wrong
(spec section 1), every optimum is re-integrated with the ``solve_ivp`` reference and the
disagreement in exit Mach and J is reported, and the adjoint gradient is checked against
central finite differences of the plant at a perturbed optimum.

Outputs (``run``): ``optimum.json`` (per plant and point: exit Mach, J, choked,
iterations, reference re-check, gradient check; 9-point means; the nominal optimum's
currents flown on the actual plant) and ``optimum_currents.csv`` (plant, altitude_km,
mach, group, current).
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
import pandas as pd
from scipy.optimize import minimize

from ..config import PLANT_SECTIONS, Config, load_config
from ..physics.gradient import CostGradientKernel
from ..physics.plant import Plant
from ..physics.reference import reference_pass
from .optimum_io import Optimum, load_optimum  # noqa: F401  (the stage's outputs, as read)
from ..progress import log
from .. import outputs

CONFIG_SECTIONS = (*PLANT_SECTIONS, "seed", "verification")
"""The config sections this stage reads; its rule tracks exactly these as params."""

OUTPUTS = {"metrics": "optimum.json", "currents": "optimum_currents.csv"}
"""The stage's outputs: name -> file name under --out-dir (load_optimum reads both)."""

UNIFORM_SCAN = 256
"""Log-spaced uniform currents from 0.1 A/m^2 to current_max tried for the start."""
MAX_ITERATIONS = 2000
"""L-BFGS-B iteration limit (the optima here converge in tens of iterations)."""
FTOL = 1e-12
"""L-BFGS-B relative cost reduction at which it stops; J is accurate to ~1e-6 anyway."""
GTOL = 1e-8
"""L-BFGS-B projected-gradient bound, per A/m^2 (gradients start at ~1e-3)."""
MEMORY = 20
"""L-BFGS-B correction pairs kept."""
CHECK_COMPONENTS = 4
"""Gradient components compared with central finite differences per optimum."""
CHECK_STEP = 1e-2
"""Central-difference step relative to the group's current (0.1 A/m^2 at 10 A/m^2; an
absolute 0.1 A/m^2 is too coarse at 33 km, where the currents are 0.2-5 A/m^2). J of the
adaptive plant jumps by up to ~1e-8 where the step count changes, so this check agrees
only to ~1e-7 per A/m^2 (~1e-4 of the gradient); the exact agreement with the
frozen-step scheme is tested in tests/test_gradient.py."""
RESTART_SPREAD = 0.5
"""A second, random start per problem: start current x exp(0.5 N(0, 1)) per group; the
two optima agreeing says the minimum is not an accident of the uniform start."""
CHECK_PERTURBATION = 0.2
"""The check runs at j_opt x exp(0.2 N(0, 1)), where the gradient is not ~0."""


@dataclass(frozen=True)
class OptimumResult:
    """One optimised pass."""

    currents: np.ndarray
    """(groups,) optimal beam current densities j_b, A/m^2."""
    cost: float
    """J of Eq. 3 at the optimum."""
    exit_mach: float
    """Exit Mach number at the optimum (at the choke if choked)."""
    choked: bool
    x_choke: float
    """Choke position, m; NaN if not choked."""
    iterations: int
    """L-BFGS-B iterations."""
    evaluations: int
    """Passes (cost and gradient) the optimiser asked for."""
    converged: bool
    message: str
    projected_gradient: float
    """Largest |dJ/dj_b| over groups not held at a bound, per A/m^2."""
    start_current: float
    """The uniform j_b the optimiser started from, A/m^2 (NaN if x0 was given)."""
    start_cost: float
    """J of the start profile."""


def best_of_uniform_scan(plant: Plant, inlet: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The best uniform j_b (A/m^2) of a log-spaced scan over the allowed range, and its
    cost, for each inlet state (batch, 4): a scan point, not refined (the optimiser's
    start). ``baseline_policy.interpolated_uniform_current`` is the design's refined,
    interpolated counterpart."""
    lim = plant.config.limits
    grid = np.unique(np.concatenate([[lim.current_min], np.geomspace(
        max(lim.current_min, 0.1), lim.current_max, UNIFORM_SCAN)]))
    cost = plant.uniform_costs(inlet, grid)
    best = np.argmin(cost, axis=1)
    return grid[best], cost[np.arange(len(cost)), best]


def optimise_pass(plant: Plant, inlet: np.ndarray, x0: np.ndarray | None = None,
                  kernel: CostGradientKernel | None = None) -> OptimumResult:
    """Minimise J of one pass over its 100 beam currents (bounded L-BFGS-B, adjoint gradient).

    Parameters
    ----------
    plant : Plant
    inlet : ndarray, shape (4,)
        Inlet state w(0).
    x0 : ndarray, shape (groups,), optional
        Start currents, A/m^2; default the best uniform current of a scan.
    kernel : CostGradientKernel, optional
        Buffers to reuse (one per thread).
    """
    inlet = np.asarray(inlet, float).reshape(4)
    lim = plant.config.limits
    groups = plant.config.channel.groups
    kernel = kernel or CostGradientKernel(plant)
    start_current = np.nan
    if x0 is None:
        best, _ = best_of_uniform_scan(plant, inlet)
        start_current = float(best[0])
        x0 = np.full(groups, start_current)
    x0 = plant.clip_currents(x0)
    start_cost, _ = kernel.single(inlet, x0)
    evaluations = 0

    def objective(currents):
        nonlocal evaluations
        evaluations += 1
        return kernel.single(inlet, currents)

    res = minimize(objective, x0, jac=True, method="L-BFGS-B",
                   bounds=[(lim.current_min, lim.current_max)] * groups,
                   options=dict(maxiter=MAX_ITERATIONS, ftol=FTOL, gtol=GTOL, maxcor=MEMORY))
    currents = plant.clip_currents(res.x)
    cost, grad = kernel.single(inlet, currents)
    final = plant.run(inlet[None], currents[None])
    free = (currents > lim.current_min) & (currents < lim.current_max)
    return OptimumResult(
        currents=currents, cost=cost, exit_mach=float(final.exit_mach[0]),
        choked=bool(final.choked[0]), x_choke=float(final.x_choke[0]),
        iterations=int(res.nit), evaluations=evaluations, converged=bool(res.success),
        message=str(res.message),
        projected_gradient=float(np.max(np.abs(grad[free]), initial=0.0)),
        start_current=start_current, start_cost=float(start_cost))


def reference_check(plant: Plant, inlet: np.ndarray, currents: np.ndarray) -> dict:
    """Re-integrate a pass with ``reference.reference_pass`` and compare with the plant."""
    ours = plant.run(np.atleast_2d(inlet), np.atleast_2d(currents))
    ref = reference_pass(plant, np.asarray(inlet).reshape(4), currents)
    return {"exit_mach": float(ref.exit_mach[0]), "cost": float(ref.cost[0]),
            "choked": bool(ref.choked[0]),
            "exit_mach_error": float(abs(ours.exit_mach[0] - ref.exit_mach[0])),
            "cost_error": float(abs(ours.cost[0] - ref.cost[0]))}


def gradient_check(plant: Plant, inlet: np.ndarray, currents: np.ndarray,
                   rng: np.random.Generator) -> dict:
    """Adjoint gradient against central differences of ``Plant.run`` on a few groups.

    Runs at currents x exp(CHECK_PERTURBATION N(0,1)), where the gradient is not ~0;
    reports the largest error relative to the largest |dJ/dj_b| of the profile.
    """
    lim = plant.config.limits
    groups = len(currents)
    profile = np.clip(currents * np.exp(CHECK_PERTURBATION * rng.standard_normal(groups)),
                      lim.current_min, lim.current_max)
    chosen = np.sort(rng.choice(groups, CHECK_COMPONENTS, replace=False))
    # a step that stays inside the bounds (clipping would halve one side)
    eps = np.minimum(CHECK_STEP * np.maximum(profile[chosen], 0.1),
                     np.minimum(profile[chosen] - lim.current_min,
                                lim.current_max - profile[chosen]))
    _, grad = CostGradientKernel(plant).single(np.asarray(inlet).reshape(4), profile)
    probes = np.repeat(profile[None], 2 * len(chosen), axis=0)
    probes[np.arange(len(chosen)), chosen] += eps
    probes[len(chosen) + np.arange(len(chosen)), chosen] -= eps
    cost = plant.run(np.repeat(np.atleast_2d(inlet), len(probes), axis=0), probes).cost
    fd = (cost[:len(chosen)] - cost[len(chosen):]) / (2 * eps)
    error = np.abs(fd - grad[chosen])
    return {"groups": chosen.tolist(), "adjoint": grad[chosen].tolist(),
            "finite_difference": fd.tolist(), "epsilon": eps.tolist(),
            "max_abs_error": float(error.max()),
            "max_rel_error": float(error.max() / np.abs(grad).max())}


def solve_optima(config: Config, threads: int | None = None) -> tuple[dict, pd.DataFrame]:
    """All optima of the reference: the metrics (for optimum.json) and the currents table.

    for each plant and verification point: start from the best uniform current of a scan,
    and once more from a random perturbation of it (a restart: is the optimum unique?);
    optimise both (in threads)
    re-check each optimum: solve_ivp's cost and exit Mach, the adjoint gradient against
    finite differences
    fly the nominal optimum on the actual plant (the model error's cost)
    """
    points = np.column_stack(config.verification.points())   # (9, 2): altitude km, Mach
    plants = {kind: Plant(config, kind) for kind in Plant.KINDS}
    rng = np.random.default_rng(config.seed)
    threads = threads or numba.config.NUMBA_NUM_THREADS
    jobs = [(kind, i) for kind in Plant.KINDS for i in range(len(points))]
    inlets = {kind: plants[kind].inlet(points[:, 0], points[:, 1]) for kind in Plant.KINDS}
    # The scan is a batched (parallel) plant call; the optimisations then run in threads,
    # each with its own buffers, because the adjoint kernel releases the GIL.
    starts = {kind: best_of_uniform_scan(plants[kind], inlets[kind])[0] for kind in Plant.KINDS}

    groups = config.channel.groups
    restarts = {job: starts[job[0]][job[1]] * np.exp(RESTART_SPREAD * rng.standard_normal(groups))
                for job in jobs}
    solved = _optimise_all(plants, inlets, points, starts, restarts, threads)

    metrics = {"points": points.tolist(), "plants": {}}
    rows = []
    for kind in Plant.KINDS:
        entries = []
        for i, (altitude, mach) in enumerate(points):
            result, restart = solved[(kind, i)]
            entries.append(_checked_entry(plants[kind], inlets[kind][i], altitude, mach,
                                          result, restart, rng))
            rows += [{"plant": kind, "altitude_km": altitude, "mach": mach, "group": g,
                      "current": j} for g, j in enumerate(result.currents)]
        metrics["plants"][kind] = _summary(entries)
    metrics["nominal_optimum_on_actual"] = _nominal_on_actual(
        plants["actual"], inlets["actual"], points,
        np.stack([solved[("nominal", i)][0].currents for i in range(len(points))]))
    return metrics, pd.DataFrame(rows)


def _optimise_all(plants: dict[str, Plant], inlets: dict[str, np.ndarray], points: np.ndarray,
                  starts: dict[str, np.ndarray], restarts: dict, threads: int
                  ) -> dict[tuple[str, int], tuple[OptimumResult, OptimumResult]]:
    """(kind, point) -> (the optimum from the uniform start, the one from the restart),
    optimised in ``threads`` threads (each job its own kernel buffers)."""
    groups = next(iter(plants.values())).config.channel.groups

    def solve(job):
        kind, i = job
        plant = plants[kind]
        kernel = CostGradientKernel(plant)
        result = optimise_pass(plant, inlets[kind][i], np.full(groups, starts[kind][i]), kernel)
        result = OptimumResult(**{**result.__dict__, "start_current": float(starts[kind][i])})
        restart = optimise_pass(plant, inlets[kind][i], restarts[job], kernel)
        log(f"optimum {kind:7s} {points[i, 0]:4.1f} km M {points[i, 1]:.1f}: "
             f"J {result.start_cost:.4f} -> {result.cost:.4f}, exit M {result.exit_mach:.4f}, "
             f"{result.iterations} iterations, {result.message}; random restart J "
             f"{restart.cost - result.cost:+.1e} from it")
        return result, restart

    jobs = list(restarts)
    with ThreadPoolExecutor(max_workers=threads) as pool:
        return dict(zip(jobs, pool.map(solve, jobs)))


def _checked_entry(plant: Plant, inlet: np.ndarray, altitude: float, mach: float,
                   r: OptimumResult, restart: OptimumResult, rng: np.random.Generator) -> dict:
    """One point's optimum for optimum.json, re-checked against solve_ivp and with its
    gradient checked (``rng`` draws the checked directions)."""
    ref = reference_check(plant, inlet, r.currents)
    check = gradient_check(plant, inlet, r.currents, rng)
    log(f"re-check {plant.kind:7s} {altitude:4.1f} km M {mach:.1f}: reference exit M "
         f"{ref['exit_mach']:.5f} (error {ref['exit_mach_error']:.1e}), J error "
         f"{ref['cost_error']:.1e}; gradient rel. error {check['max_rel_error']:.1e}")
    return {
        "altitude_km": float(altitude), "mach": float(mach),
        "exit_mach": r.exit_mach, "cost": r.cost, "choked": r.choked,
        "x_choke": None if np.isnan(r.x_choke) else r.x_choke,
        "iterations": r.iterations, "evaluations": r.evaluations,
        "converged": r.converged, "message": r.message,
        "projected_gradient": r.projected_gradient,
        "start_current": r.start_current, "start_cost": r.start_cost,
        "current_min": float(r.currents.min()), "current_max": float(r.currents.max()),
        "reference": ref, "gradient_check": check,
        "restart": _restart_summary(r, restart)}


def _restart_summary(result: OptimumResult, restart: OptimumResult) -> dict:
    return {"start_cost": restart.start_cost, "cost": restart.cost,
            "cost_difference": restart.cost - result.cost,
            "max_current_difference": float(np.max(np.abs(restart.currents - result.currents))),
            "iterations": restart.iterations}


def _summary(entries: list[dict]) -> dict:
    return {"points": entries,
            "mean_cost": float(np.mean([e["cost"] for e in entries])),
            "mean_reference_cost": float(np.mean([e["reference"]["cost"] for e in entries])),
            "exit_mach_range": [min(e["exit_mach"] for e in entries),
                                max(e["exit_mach"] for e in entries)],
            "max_reference_exit_mach_error": max(e["reference"]["exit_mach_error"]
                                                 for e in entries),
            "max_reference_cost_error": max(e["reference"]["cost_error"] for e in entries),
            "max_gradient_rel_error": max(e["gradient_check"]["max_rel_error"]
                                          for e in entries),
            "max_gradient_abs_error": max(e["gradient_check"]["max_abs_error"]
                                          for e in entries),
            "min_restart_cost_difference": min(e["restart"]["cost_difference"]
                                               for e in entries),
            "all_converged": all(e["converged"] for e in entries),
            "any_choked": any(e["choked"] for e in entries)}


def _nominal_on_actual(actual: Plant, inlets: np.ndarray, points: np.ndarray,
                       currents: np.ndarray) -> dict:
    """The nominal optimum's currents flown on the actual plant (the model error's cost)."""
    flown = actual.run(inlets, currents)
    entries = []
    for i, (altitude, mach) in enumerate(points):
        ref = reference_check(actual, inlets[i], currents[i])
        entries.append({"altitude_km": float(altitude), "mach": float(mach),
                        "exit_mach": float(flown.exit_mach[i]), "cost": float(flown.cost[i]),
                        "choked": bool(flown.choked[i]), "reference": ref})
        log(f"nominal optimum on actual plant {altitude:4.1f} km M {mach:.1f}: exit M "
             f"{flown.exit_mach[i]:.4f}, J {flown.cost[i]:.4f}")
    return {"points": entries, "mean_cost": float(np.mean(flown.cost)),
            "mean_reference_cost": float(np.mean([e["reference"]["cost"] for e in entries])),
            "max_reference_exit_mach_error": max(e["reference"]["exit_mach_error"]
                                                 for e in entries)}


def report_point_profiles(config: Config, optimum: Optimum) -> dict:
    """Mach and current along the channel at the report point (30 km, M 8): each plant's
    optimum, and the nominal optimum flown on the actual plant (the figures read these)."""
    rp = config.verification.report_point
    alt, mach = rp.altitude_km, rp.mach
    actual = Plant(config, "actual")
    profiles = {kind: Plant(config, kind).profile(alt, mach, optimum.profile(kind, alt, mach))
                for kind in Plant.KINDS}
    profiles["nominal_on_actual"] = actual.profile(alt, mach, optimum.profile("nominal", alt, mach))
    return {"altitude_km": alt, "mach": mach, "profiles": profiles}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mhd-repro optimum``."""
    parser.add_argument("--config", type=Path, default=None, metavar="PATH",
                        help="experiment config (default config/config.yaml)")
    outputs.add_arguments(parser, OUTPUTS, "results/offline")


def run(args: argparse.Namespace) -> int:
    """Solve, re-check and write the true-optimum reference."""
    config = load_config(args.config, args.overrides)
    start = time.perf_counter()
    metrics, table = solve_optima(config)
    metrics["report_point"] = report_point_profiles(config, Optimum(metrics, table))
    paths = outputs.paths(args, OUTPUTS)
    paths["metrics"].write_text(json.dumps(metrics, indent=2) + "\n")
    table.to_csv(paths["currents"], index=False)
    for kind, s in metrics["plants"].items():
        log(f"{kind}: 9-point mean J {s['mean_cost']:.4f} (reference "
             f"{s['mean_reference_cost']:.4f}), exit M {s['exit_mach_range'][0]:.3f}-"
             f"{s['exit_mach_range'][1]:.3f}, max reference exit-Mach error "
             f"{s['max_reference_exit_mach_error']:.1e}")
    n = metrics["nominal_optimum_on_actual"]
    log(f"nominal optimum on the actual plant: 9-point mean J {n['mean_cost']:.4f}")
    log(f"optimum: {time.perf_counter() - start:.1f} s")
    return 0

