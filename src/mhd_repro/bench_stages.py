"""The on-line learner's, the Q initialisation's and the off-line design's part of
``mhd-repro bench``: each timed with the numba kernels and with the torch formulation they
replaced, alternately in one process, so that the ratio says what the kernels bought on
this machine whatever its load (its speed drifts by the hour).

The torch formulation (``torch_reference.py``, the networks as torch functions of the flat
weights) is put in by patching for the duration of a ``with torch_formulation(...)`` block,
so the shipped modules carry no switch:

- every network evaluated from Python (``Network.net``, ``Controller.currents``) in torch;
- closed-loop passes (``rollout`` as the design, the Q initialisation and the learner
  import it) flown section by section over the batch with torch controllers, the learner's
  passes one at a time (``Learner.flight``), as ``Learner.time_step`` flew them;
- the LM steps (``levenberg_marquardt.step``, ``fit``) with torch's closed-form jacobian and
  ``torch.linalg.solve`` (in sample space for the window, as before);
- the improvement's mean Q and its gradient (``common.MeanQ``) by torch autograd;
- the off-line fits (``fit_network``) and the controller designs (``design_controller``) by
  ``torch.optim.LBFGS`` on the torch losses, with the kernels' settings.

Both formulations do the same work: the same samples, the same iteration limits, the same
passes with the same random draws; each part counts it both ways (passes, LM steps,
improvements; L-BFGS runs, iterations, evaluations, samples). Their arithmetic differs
(torch's sigmoid and products against the kernels' sums in a fixed order), so they agree
to rounding, not to the bit. The learner's improvements follow rounding smoothly: its
final 9-point cost is compared within ``LEARNER_TOLERANCE``. An L-BFGS run amplifies it
until, after some 50-100 iterations, two runs part, so the Q initialisation's and the
design's results are shown side by side only, and their agreement is checked on a
lockstep probe instead: the first fit of the timed run made again both ways for
``PROBE_ITERATIONS`` iterations (:func:`lockstep`). Shared by both, and numba's: the
plant, the inputs' standardisation, the random draws.
"""

from __future__ import annotations

import dataclasses
import statistics
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

from .bench_formulations import FORMULATION, Work
from .config import Config
from .design import fitting, offline, qinit
from .online import common, simultaneous
from .progress import log

FORMULATIONS = ("numba", "torch")
REPEATS = 2
"""Rounds of the two formulations, the order flipped every round (numba first, then torch
first: ABBA), so a drift of the machine's speed cancels in the ratio."""

SMALL_DESIGN = {"states_per_sensor": 300, "fit_iterations": 40, "design_iterations": 20}
"""The off-line settings of the bench's design (the config's take minutes a run;
``--full-design`` times those)."""

SMALL_QINIT = {"q_samples_per_sensor": 1000, "fit_iterations": 100}
"""The settings of the bench's Q initialisation (``--full-qinit``: the config's)."""

SYNTHETIC_DESIGN = {"states_per_sensor": 300, "fit_iterations": 100, "design_iterations": 50,
                    "q_samples_per_sensor": 1000}
"""The off-line settings of the design (and its Q networks) made, untimed, for the learner
and the Q initialisation when no design is given: small, but a real one."""

WARM_UP = {"states_per_sensor": 40, "fit_iterations": 5, "design_iterations": 5,
           "design_sweeps": 1, "design_rounds": 1, "q_samples_per_sensor": 40}
"""A tiny design and Q initialisation, run untimed both ways before the timings: numba
loads (or compiles) its kernels, torch makes its first calls."""

LEARNER_TOLERANCE = 1e-6
"""Largest |difference| of the final 9-point mean cost between the two formulations'
Case 1 runs. Rounding in the Q networks moves an improvement's gradient by as little, and
the improvements follow it smoothly: on seed 0's design the two 750-pass runs end 2e-12
apart (the LM step's move from weight to sample space moved Case 1 by 1e-9 or less,
CHANGELOG.md). One LM step of the 1,900 left out moves it by 3e-5 (the 500th) to 3e-3 (the
first), measured on the same run: 1e-6 tells rounding from other work."""

PROBE_ITERATIONS = 20
"""L-BFGS iterations of the lockstep probe (:func:`lockstep`)."""

PROBE_TOLERANCE = 1e-8
"""Largest relative difference of the probe's final loss between the formulations. Up to
20 iterations the two L-BFGS runs follow each other to rounding: measured 3e-13 on a Q
network's 4,000 samples (1e-10 at 40 iterations, but 6% at 100: rounding grows through
the line searches until the runs part, so the timed fits, of 40-400 iterations, are
compared by their work and their results are only shown side by side). One iteration
fewer moves the probe's loss by 0.13, a history of 10 instead of 20 by 0.5."""

ONE_ULP_SPREAD = {("qinit", True): "5% in held-out RMS",
                  ("qinit", False): "0.07% in held-out RMS",
                  ("design", True): "2e-4 in 9-point mean cost",
                  ("design", False): "0.18 in 9-point mean cost"}
"""(part, at the config's settings) -> how far the kernels' own results move when the fits
(qinit) or the first fit (design) start one ulp away, measured on seed 0: how far the two
formulations' timed results may be apart without either doing other work."""


# --- timing ---------------------------------------------------------------------------------
def alternate(run: Callable[[], tuple[float, object]], outcome: Callable[[object], dict],
              repeats: int, label: str
              ) -> tuple[dict[str, list[float]], dict[str, list[dict]], dict[str, list[Work]]]:
    """``run()`` under each formulation, ``repeats`` rounds, the order flipped every round;
    ``run`` returns (the seconds it timed, what it made), ``outcome`` reads that with the
    kernels, after the formulation's block. Returns (seconds, outcomes, work), each per
    formulation a list over the rounds; the seconds are logged as they come."""
    seconds = {f: [] for f in FORMULATIONS}
    outcomes = {f: [] for f in FORMULATIONS}
    works = {f: [] for f in FORMULATIONS}
    for r in range(repeats):
        for name in (FORMULATIONS if r % 2 == 0 else FORMULATIONS[::-1]):
            work = Work()
            with FORMULATION[name](work):
                elapsed, made = run()
            seconds[name].append(elapsed)
            outcomes[name].append(outcome(made))
            works[name].append(work)
            log(f"bench: {label} round {r + 1}: {name} {elapsed:.2f} s")
    return seconds, outcomes, works


def warm_up(run: Callable[[], object]) -> None:
    """``run()`` once under each formulation, untimed."""
    for name in FORMULATIONS:
        with FORMULATION[name](Work()):
            run()


def timings(seconds: dict[str, list[float]]) -> dict:
    """Every time, the medians and the ratio torch / numba (of the medians, and per round)."""
    per_round = [t / n for n, t in zip(seconds["numba"], seconds["torch"])]
    median = {f: statistics.median(seconds[f]) for f in FORMULATIONS}
    return {"seconds": seconds, "median_seconds": median,
            "ratio": median["torch"] / median["numba"],
            "ratio_per_round": per_round}


def _torch_ran(works: dict[str, list[Work]]) -> dict:
    """The torch replacements' call counts in the first torch run, and whether any ran in
    a numba run."""
    prefix = "torch."
    calls = {k[len(prefix):]: v for k, v in works["torch"][0].counts.items()
             if k.startswith(prefix)}
    leaked = any(k.startswith(prefix) for w in works["numba"] for k in w.counts)
    return {"torch_calls": calls, "torch_calls_in_numba_runs": leaked}


def _same(values: list) -> bool:
    return all(v == values[0] for v in values)


def shrunk(config: Config, offline_settings: dict | None = None, **online) -> Config:
    """``config`` with some ``offline`` fields and some Case 1 fields (``evaluation_steps``,
    ``improvements``) or ``online`` fields (``batch_iterations``, ``candidates``) replaced."""
    changes = {}
    if offline_settings:
        changes["offline"] = dataclasses.replace(config.offline, **offline_settings)
    if online:
        on = config.online
        case = dataclasses.replace(on.cases.simultaneous, **{
            k: online.pop(k) for k in ("evaluation_steps", "improvements") if k in online})
        improvement = dataclasses.replace(on.improvement, **{
            k: online.pop(k) for k in ("candidates",) if k in online})
        changes["online"] = dataclasses.replace(
            on, **online, improvement=improvement,
            cases=dataclasses.replace(on.cases, simultaneous=case))
    return config.replace(**changes)


def synthetic_design(config: Config, directory: Path) -> tuple[Path, Path]:
    """A small design and its Q networks (``SYNTHETIC_DESIGN``), made untimed with the
    kernels, in ``directory``: (design.npz, q_networks.npz)."""
    small = shrunk(config, SYNTHETIC_DESIGN)
    design_path, q_path = directory / "design.npz", directory / "q_networks.npz"
    offline.save_design(offline.run_design(small), design_path)
    qinit.save_q_networks(qinit.initialise_q_networks(small, design_path)[0], q_path)
    return design_path, q_path


def lockstep(first_fit: tuple, iterations: int = PROBE_ITERATIONS) -> dict:
    """The first fit of a timed run (``Work.first_fit``: its network as it started, its
    inputs and targets) made again both ways, ``iterations`` L-BFGS iterations, untimed:
    the final losses, their relative difference and whether it is within
    ``PROBE_TOLERANCE``."""
    net, x, target = first_fit
    losses, weights = {}, {}
    for name in FORMULATIONS:
        fitted = net.copy()
        with FORMULATION[name](Work()):
            losses[name] = fitting.fit_network(fitted, x, target, iterations)
        weights[name] = fitted.theta
    relative = abs(losses["torch"] / losses["numba"] - 1)
    return {"iterations": iterations, "samples": len(x), "loss": losses,
            "relative_difference": relative,
            "max_weight_difference": float(np.max(np.abs(weights["torch"] - weights["numba"]))),
            "tolerance": PROBE_TOLERANCE, "agree": bool(relative <= PROBE_TOLERANCE)}


# --- the parts ------------------------------------------------------------------------------
def learner_benchmark(config: Config, design: Path, q_networks: Path,
                      repeats: int = REPEATS) -> dict:
    """Case 1 (``simultaneous.learn``) on the given design and Q networks, both ways:
    passes per second, the work each did and how far their results are apart (the final
    9-point mean cost, the passes flown). The learner is built (networks loaded, the
    "before" checked) outside the timing."""
    case = config.online.cases.simultaneous

    def make(cfg: Config) -> common.Learner:
        return common.make_learner(cfg, "simultaneous", design, q_networks,
                                   simultaneous.steps(cfg), case.step_limit)

    tiny = shrunk(config, evaluation_steps=12, improvements=1, batch_iterations=1,
                  candidates=2)
    warm_up(lambda: simultaneous.learn(make(tiny)))

    def run():
        learner = make(config)
        start = time.perf_counter()
        simultaneous.learn(learner)
        return time.perf_counter() - start, learner

    def outcome(learner):
        return {"passes": learner.step, "flight_log": learner.flight_log,
                "final_mean_cost": learner.check_points()["mean_cost"],
                "network_q": [v["network_q"] for v in learner.verification]}

    seconds, outcomes, works = alternate(run, outcome, repeats, "learner")
    result = timings(seconds)
    a, b = outcomes["numba"][0], outcomes["torch"][0]
    passes = a["passes"]
    flown = [(r["step"], r["altitude_km"], r["mach"], r["explored_section"])
             for r in a["flight_log"]]
    flown_torch = [(r["step"], r["altitude_km"], r["mach"], r["explored_section"])
                   for r in b["flight_log"]]
    work = {f: {**works[f][0].summary(), "passes": outcomes[f][0]["passes"]}
            for f in FORMULATIONS}
    cost_diff = abs(a["final_mean_cost"] - b["final_mean_cost"])
    result.update({
        "design": str(design), "q_networks": str(q_networks),
        "settings": {"evaluation_steps": case.evaluation_steps,
                     "improvements": case.improvements, "window": config.online.window,
                     "batch_iterations": config.online.batch_iterations,
                     "candidates": config.online.improvement.candidates},
        "passes": passes,
        "passes_per_s": {f: passes / result["median_seconds"][f] for f in FORMULATIONS},
        "work": work, "same_work": work["numba"] == work["torch"],
        "same_flight": flown == flown_torch,
        "max_exit_mach_difference": max(abs(r["exit_mach"] - s["exit_mach"]) for r, s in
                                        zip(a["flight_log"], b["flight_log"])),
        "final_mean_cost": {"numba": a["final_mean_cost"], "torch": b["final_mean_cost"]},
        "final_mean_cost_difference": cost_diff,
        "max_network_q_difference": float(np.max(np.abs(np.subtract(a["network_q"],
                                                                    b["network_q"])))),
        "tolerance": LEARNER_TOLERANCE, "agree": bool(cost_diff <= LEARNER_TOLERANCE),
        "rounds_reproduce": {f: _same([o["final_mean_cost"] for o in outcomes[f]])
                             for f in FORMULATIONS},
        **_torch_ran(works)})
    return result


def qinit_benchmark(config: Config, design: Path, full: bool = False,
                    repeats: int = REPEATS) -> dict:
    """The Q initialisation (``qinit.initialise_q_networks``) of ``design``, at
    ``SMALL_QINIT`` or (``full``) the config's settings, both ways: seconds, the work, and
    the Q networks' held-out RMS both ways."""
    settings = config if full else shrunk(config, SMALL_QINIT)
    warm_up(lambda: qinit.initialise_q_networks(shrunk(config, WARM_UP), design))

    def run():
        start = time.perf_counter()
        _, metrics = qinit.initialise_q_networks(settings, design)
        return time.perf_counter() - start, metrics

    seconds, outcomes, works = alternate(run, lambda metrics: metrics, repeats, "qinit")
    result = timings(seconds)
    rms = {f: [m["held_out_rms"] for m in outcomes[f][0]] for f in FORMULATIONS}
    work = {f: {**works[f][0].summary(), "samples": [m["samples"] for m in outcomes[f][0]]}
            for f in FORMULATIONS}
    probe = lockstep(works["numba"][0].first_fit)
    same = all(work["numba"][k] == work["torch"][k]
               for k in ("samples", "lbfgs_runs", "lbfgs_iteration_limits"))
    result.update({
        "design": str(design), "settings": "config" if full else SMALL_QINIT,
        "work": work, "same_work": same, "held_out_rms": rms,
        "max_relative_rms_difference": max(abs(t / n - 1) for n, t in
                                           zip(rms["numba"], rms["torch"])),
        "one_ulp_spread": ONE_ULP_SPREAD["qinit", full], "lockstep": probe,
        "agree": bool(same and probe["agree"]),
        "rounds_reproduce": {f: _same([[m["held_out_rms"] for m in o] for o in outcomes[f]])
                             for f in FORMULATIONS},
        **_torch_ran(works)})
    return result


def design_benchmark(config: Config, full: bool = False, repeats: int = REPEATS) -> dict:
    """One off-line design (``offline.run_design``: ``SMALL_DESIGN`` or, ``full``, the
    config's settings) both ways: seconds, the work, and the designs' 9-point mean cost on
    the nominal model (evaluated with the kernels, untimed)."""
    target = config if full else shrunk(config, SMALL_DESIGN)
    warm_up(lambda: offline.run_design(shrunk(config, WARM_UP)))

    def run():
        start = time.perf_counter()
        design = offline.run_design(target)
        return time.perf_counter() - start, design

    def outcome(design):
        samples = [[e["predictor"]["samples"] for e in sweep]
                   for sweep in design.metrics["sweeps"]]
        return {"nominal_mean_cost":
                offline.evaluate(target, design.controllers)["nominal"]["mean_cost"],
                "predictor_samples": samples}

    seconds, outcomes, works = alternate(run, outcome, repeats, "design")
    result = timings(seconds)
    cost = {f: outcomes[f][0]["nominal_mean_cost"] for f in FORMULATIONS}
    work = {f: {**works[f][0].summary(),
                "predictor_samples": outcomes[f][0]["predictor_samples"]}
            for f in FORMULATIONS}
    probe = lockstep(works["numba"][0].first_fit)
    same = all(work["numba"][k] == work["torch"][k]
               for k in ("predictor_samples", "lbfgs_runs", "lbfgs_iteration_limits"))
    result.update({
        "settings": "config" if full else SMALL_DESIGN,
        "states_per_sensor": target.offline.states_per_sensor, "work": work,
        "same_work": same, "nominal_mean_cost": cost,
        "nominal_mean_cost_difference": abs(cost["numba"] - cost["torch"]),
        "one_ulp_spread": ONE_ULP_SPREAD["design", full], "lockstep": probe,
        "agree": bool(same and probe["agree"]),
        "rounds_reproduce": {f: _same([o["nominal_mean_cost"] for o in outcomes[f]])
                             for f in FORMULATIONS},
        **_torch_ran(works)})
    return result


def run_parts(config: Config, parts, design: Path | None = None,
              q_networks: Path | None = None, full_design: bool = False,
              full_qinit: bool = False, repeats: int = REPEATS) -> dict:
    """The requested parts (``learner``, ``qinit``, ``design``), each a dict (see the
    functions above). Without ``design`` the learner and the Q initialisation use a small
    design made untimed (:func:`synthetic_design`); the learner needs ``q_networks`` with
    a given design."""
    if "learner" in parts and (design is None) != (q_networks is None):
        raise ValueError("the learner's bench takes --design and --q-networks together "
                         "(or neither: a small design made for it)")
    result = {}
    with tempfile.TemporaryDirectory(prefix="mhd-bench-") as tmp:
        made = design is None and bool({"learner", "qinit"} & set(parts))
        if made:
            log("bench: making a small design and its Q networks (untimed)")
            design, q_networks = synthetic_design(config, Path(tmp))
        if "learner" in parts:
            result["learner"] = learner_benchmark(config, design, q_networks, repeats)
            result["learner"]["synthetic_design"] = made
        if "qinit" in parts:
            result["qinit"] = qinit_benchmark(config, design, full_qinit, repeats)
            result["qinit"]["synthetic_design"] = made
        if "design" in parts:
            result["design"] = design_benchmark(config, full_design, repeats)
    return result
