"""``mhd-repro bench``: the batched plant against the solve_ivp reference, and the on-line
learner, the Q initialisation and the off-line design with the numba kernels against the
torch formulation they replaced (``bench_stages.py``), each pair in one process. torch is
imported only for those three parts.

Passes are random flight conditions in the envelope with smooth, controller-like current
profiles (per section, 5 Gaussian bumps with log-uniform heights, as the controllers'
fixed Gaussian layer makes them; spec section 4), so the timing sees the step control
that learning sees. Goals (the lead's): one pass <= 2 ms, >= 20,000 passes/s at batch
10,000. Not a test: the numbers depend on the machine and on its load.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numba
import numpy as np

from .config import Config, load_config
from .design.networks import gaussian_basis
from .physics.plant import Plant
from .physics.reference import reference_pass

PARTS = ("plant", "learner", "qinit", "design")
BATCHES = (1, 100, 10_000)
REFERENCE_PASSES = 5
"""solve_ivp takes ~0.03-0.5 s a pass: a handful gives its rate."""
LATENCY_REPEATS = 200
"""Single passes timed for the latency (the median is reported)."""
GOAL_LATENCY_MS = 2.0
GOAL_PASSES_PER_S = 20_000.0
GOAL_BATCH = 10_000

BUMP_HEIGHTS = (1.0, 40.0)
"""A/m^2: log-uniform bump heights; overlapping bumps add up ~1.8x, so the currents span
about 2-70 A/m^2, the span of the designed controllers over the envelope (spec section 4)."""


def smooth_currents(rng: np.random.Generator, n: int, config: Config) -> np.ndarray:
    """(n, groups) currents, A/m^2: per section sum_j alpha_j phi_j(k), the controllers'
    Gaussian basis (``networks.gaussian_basis``, spec section 4)."""
    per = config.groups_per_section
    sections = config.channel.sensors - 1
    phi = gaussian_basis(per)                                         # (per, 5)
    low, high = np.log(BUMP_HEIGHTS[0]), np.log(BUMP_HEIGHTS[1])
    alpha = np.exp(rng.uniform(low, high, size=(n, sections, phi.shape[1])))
    return np.einsum("nsj,kj->nsk", alpha, phi).reshape(n, sections * per)


def benchmark(config: Config, batches=BATCHES, reference_passes: int = REFERENCE_PASSES,
              latency_repeats: int = LATENCY_REPEATS, kind: str = "nominal") -> dict:
    """Time the plant at each batch size and the reference on a few passes.

    Returns a dict of plain numbers (see ``run`` for the keys).
    """
    rng = np.random.default_rng(config.seed)
    plant = Plant(config, kind)
    n = max(max(batches), reference_passes, 1)
    altitude, mach = config.envelope.sample(rng, n)
    inlet = plant.inlet(altitude, mach)
    currents = smooth_currents(rng, n, config)
    plant.run(inlet[:2], currents[:2])          # numba: load or compile before timing

    threads = numba.get_num_threads()
    single_pass_ms = _latency_ms(plant, inlet, currents, latency_repeats)
    # A parallel region of one pass still wakes every worker thread; on a loaded machine
    # that synchronisation, not the integration, dominates (measured 8 ms vs 0.16 ms).
    numba.set_num_threads(1)
    try:
        single_thread_ms = _latency_ms(plant, inlet, currents, latency_repeats)
    finally:
        numba.set_num_threads(threads)

    plant_rows = []
    for batch in batches:
        repeats = 3 if batch <= 1000 else 2     # best of a few: the machine is shared
        best = float("inf")
        for _ in range(repeats):
            start = time.perf_counter()
            plant.run(inlet[:batch], currents[:batch])
            best = min(best, time.perf_counter() - start)
        plant_rows.append({"batch": int(batch), "seconds": best, "passes_per_s": batch / best})

    ref_mach = []
    start = time.perf_counter()
    for b in range(reference_passes):
        ref_mach.append(reference_pass(plant, inlet[b], currents[b]).exit_mach[0])
    ref_seconds = time.perf_counter() - start
    ref_rate = reference_passes / ref_seconds if reference_passes else float("nan")
    mach_err = (np.abs(plant.run(inlet[:reference_passes], currents[:reference_passes]).exit_mach
                       - np.array(ref_mach)).max() if reference_passes else float("nan"))

    largest = plant_rows[-1]
    at_goal = next((r for r in plant_rows if r["batch"] == GOAL_BATCH), None)
    return {
        "plant_kind": kind, "threads": int(threads),
        "load_average_1min": float(os.getloadavg()[0]),
        "plant": plant_rows, "single_pass_ms": single_pass_ms,
        "single_pass_ms_one_thread": single_thread_ms,
        "reference": {"passes": int(reference_passes), "seconds": ref_seconds,
                      "passes_per_s": ref_rate},
        "speedup_single_pass": (1e3 / single_pass_ms) / ref_rate,
        "speedup_largest_batch": largest["passes_per_s"] / ref_rate,
        "reference_max_exit_mach_error": float(mach_err),
        "goals": {"single_pass_ms": GOAL_LATENCY_MS,
                  "single_pass_met": bool(single_pass_ms <= GOAL_LATENCY_MS),
                  "passes_per_s_at_batch": GOAL_BATCH,
                  "passes_per_s": GOAL_PASSES_PER_S,
                  "passes_per_s_met": (bool(at_goal["passes_per_s"] >= GOAL_PASSES_PER_S)
                                       if at_goal else None)},
    }


def _latency_ms(plant: Plant, inlet: np.ndarray, currents: np.ndarray, repeats: int) -> float:
    """Median wall time of one pass, ms, cycling through the prepared passes."""
    latency = []
    for i in range(repeats):
        b = i % len(inlet)
        start = time.perf_counter()
        plant.run(inlet[b:b + 1], currents[b:b + 1])
        latency.append(time.perf_counter() - start)
    return float(np.median(latency) * 1e3) if latency else float("nan")


def format_table(result: dict) -> str:
    """The benchmark as a human-readable table."""
    lines = [f"plant ({result['plant_kind']}, numba threads {result['threads']}, "
             f"load average {result['load_average_1min']:.2f} on {os.cpu_count()} CPUs)",
             f"{'batch':>8} {'seconds':>10} {'passes/s':>12}"]
    for row in result["plant"]:
        lines.append(f"{row['batch']:>8} {row['seconds']:>10.4f} {row['passes_per_s']:>12.0f}")
    ref = result["reference"]
    goals = result["goals"]
    met = {True: "met", False: "MISSED", None: "not measured"}
    lines += [
        f"single pass latency (median): {result['single_pass_ms']:.3f} ms "
        f"(goal <= {goals['single_pass_ms']:g} ms: {met[goals['single_pass_met']]}); "
        f"with one numba thread: {result['single_pass_ms_one_thread']:.3f} ms",
        f"throughput at batch {goals['passes_per_s_at_batch']}: goal >= "
        f"{goals['passes_per_s']:.0f} passes/s: {met[goals['passes_per_s_met']]}",
        f"reference solve_ivp: {ref['passes_per_s']:.2f} passes/s over {ref['passes']} passes",
        f"speed-up: single pass x{result['speedup_single_pass']:.0f}, "
        f"largest batch x{result['speedup_largest_batch']:.0f}",
        f"max |exit Mach plant - reference| on those passes: "
        f"{result['reference_max_exit_mach_error']:.2e}"]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mhd-repro bench`` (``--config`` is the CLI's common option)."""
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--batches", type=int, nargs="+", default=list(BATCHES),
                        help="batch sizes to time")
    parser.add_argument("--reference-passes", type=int, default=REFERENCE_PASSES,
                        help="solve_ivp passes to time")
    parser.add_argument("--latency-repeats", type=int, default=LATENCY_REPEATS,
                        help="single passes timed for the latency")
    parser.add_argument("--parts", nargs="+", choices=PARTS, default=list(PARTS),
                        help="what to time (default: all); learner, qinit and design each "
                             "with the numba kernels and with the torch formulation, "
                             "alternately")
    parser.add_argument("--repeats", type=int, default=None, metavar="N",
                        help="rounds of the two formulations per part (default "
                             "bench_stages.REPEATS, 2)")
    parser.add_argument("--design", type=Path, default=None,
                        help="the design the learner flies and the Q initialisation starts "
                             "from (default: a small one, made untimed)")
    parser.add_argument("--q-networks", type=Path, default=None,
                        help="the learner's Q networks (needed with --design)")
    parser.add_argument("--full-design", action="store_true",
                        help="time the design at the config's settings (minutes) instead "
                             "of small ones")
    parser.add_argument("--full-qinit", action="store_true",
                        help="time the Q initialisation at the config's settings instead "
                             "of small ones")


def _times(r: dict, unit=None) -> list[str]:
    """Each round's times of a part, then the ratio torch / numba."""
    lines = []
    for k, (n, t) in enumerate(zip(r["seconds"]["numba"], r["seconds"]["torch"])):
        order = "numba first" if k % 2 == 0 else "torch first"
        rate = f" ({unit / n:.1f} and {unit / t:.1f} passes/s)" if unit else ""
        lines.append(f"  round {k + 1} ({order}): numba {n:.2f} s, torch {t:.2f} s{rate}")
    per = r["ratio_per_round"]
    lines.append(f"  torch / numba: x{r['ratio']:.2f} (medians of {len(per)} rounds; per "
                 f"round x{min(per):.2f}-x{max(per):.2f})")
    return lines


def _ran(r: dict) -> str:
    calls = ", ".join(f"{k} {v}" for k, v in sorted(r["torch_calls"].items()))
    leak = "; NUMBA RUNS CALLED TORCH" if r["torch_calls_in_numba_runs"] else ""
    repro = "" if all(r["rounds_reproduce"].values()) else "; ROUNDS DIFFER"
    return f"  torch calls in its run: {calls}{leak}{repro}"


def _fits(work: dict) -> str:
    return (f"{work['lbfgs_runs']} L-BFGS runs, {work['lbfgs_iteration_limits']} iterations "
            f"allowed, {work['lbfgs_iterations']} made, {work['lbfgs_evaluations']} "
            f"evaluations")


def _lockstep(probe: dict) -> str:
    return (f"  lockstep probe (the first fit again, {probe['iterations']} iterations on "
            f"{probe['samples']} samples): loss {probe['loss']['numba']:.10g} numba, "
            f"{probe['loss']['torch']:.10g} torch, relative difference "
            f"{probe['relative_difference']:.1e} (tolerance {probe['tolerance']:g}): "
            f"{'agree' if probe['agree'] else 'DISAGREE'}")


def format_stages(result: dict) -> str:
    """The learner's, the Q initialisation's and the design's timings as lines."""
    lines = []
    same = {True: "the same", False: "DIFFERENT"}
    if "learner" in result:
        r = result["learner"]
        s, wn, wt = r["settings"], r["work"]["numba"], r["work"]["torch"]
        source = "a small design made for the bench" if r["synthetic_design"] else r["design"]
        lines += [f"on-line learner: Case 1, {s['improvements']} periods of "
                  f"{s['evaluation_steps']} passes (window {s['window']}, batch fits of "
                  f"{s['batch_iterations']} LM iterations, {s['candidates']} improvement "
                  f"candidates), on {source}", *_times(r, r["passes"]),
                  f"  passes/s: numba {r['passes_per_s']['numba']:.1f}, torch "
                  f"{r['passes_per_s']['torch']:.1f}",
                  f"  work: {same[r['same_work']]} both ways: {wn['passes']} passes, "
                  f"{wn['lm_steps']} LM steps, {wn['lm_fits']} batch fits, "
                  f"{wn['improvements']} improvements (torch: {wt['passes']}, "
                  f"{wt['lm_steps']}, {wt['lm_fits']}, {wt['improvements']}); the same "
                  f"flight conditions and explorations: {'yes' if r['same_flight'] else 'NO'}, "
                  f"exit Mach within {r['max_exit_mach_difference']:.1e}",
                  f"  final 9-point mean cost: numba {r['final_mean_cost']['numba']:.12g}, "
                  f"torch {r['final_mean_cost']['torch']:.12g}, |difference| "
                  f"{r['final_mean_cost_difference']:.1e} (tolerance {r['tolerance']:g}): "
                  f"{'agree' if r['agree'] else 'DISAGREE'}; Q networks' verification "
                  f"values within {r['max_network_q_difference']:.1e}", _ran(r)]
    if "qinit" in result:
        r = result["qinit"]
        wn, wt = r["work"]["numba"], r["work"]["torch"]
        size = ("the config's settings" if r["settings"] == "config" else
                ", ".join(f"{k} {v}" for k, v in r["settings"].items()))
        source = "a small design made for the bench" if r["synthetic_design"] else r["design"]
        rms = {f: ", ".join(f"{v:.4g}" for v in r["held_out_rms"][f]) for f in r["held_out_rms"]}
        lines += [f"Q initialisation ({size}) of {source}", *_times(r),
                  f"  work: {same[r['same_work']]} both ways: samples per sensor "
                  f"{wn['samples']}; numba {_fits(wn)}; torch {_fits(wt)}",
                  f"  held-out RMS per sensor: numba {rms['numba']}; torch {rms['torch']} "
                  f"(up to {r['max_relative_rms_difference']:.1%} apart; a one-ulp start "
                  f"moves them by {r['one_ulp_spread']})", _lockstep(r["lockstep"]),
                  _ran(r)]
    if "design" in result:
        r = result["design"]
        wn, wt = r["work"]["numba"], r["work"]["torch"]
        size = ("the config's settings" if r["settings"] == "config" else
                ", ".join(f"{k} {v}" for k, v in r["settings"].items()))
        lines += [f"off-line design ({size})", *_times(r),
                  f"  work: {same[r['same_work']]} both ways: predictor samples "
                  f"{wn['predictor_samples']}; numba {_fits(wn)}; torch {_fits(wt)}",
                  f"  9-point mean cost on the nominal model: numba "
                  f"{r['nominal_mean_cost']['numba']:.5f}, torch "
                  f"{r['nominal_mean_cost']['torch']:.5f} (a one-ulp start moves it by "
                  f"{r['one_ulp_spread']})", _lockstep(r["lockstep"]), _ran(r)]
    if lines:
        lines.insert(0, "numba kernels against the torch formulation (torch on one thread; "
                        "the same work both ways, not the same bits):")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run the benchmark and print it; always exit 0 (the goals are reported, not enforced)."""
    config = load_config(args.config, args.overrides)
    result = {}
    if "plant" in args.parts:
        result = benchmark(config, batches=tuple(args.batches),
                           reference_passes=args.reference_passes,
                           latency_repeats=args.latency_repeats)
    stages = [p for p in args.parts if p != "plant"]
    if stages:
        from . import bench_stages      # imports torch
        repeats = bench_stages.REPEATS if args.repeats is None else args.repeats
        result.update(bench_stages.run_parts(
            config, stages, args.design, args.q_networks, full_design=args.full_design,
            full_qinit=args.full_qinit, repeats=repeats))
    text = [format_table(result)] if "plant" in args.parts else []
    if stages:
        text.append(format_stages(result))
    print(json.dumps(result, indent=2) if args.json else "\n".join(text))
    return 0
