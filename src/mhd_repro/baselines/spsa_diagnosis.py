"""Why SPSA fails on the load disturbance: one SPSA run of the baselines' stage flown
again, pass by pass, with what each gradient estimate saw (docs/model-errors.md).

:func:`fly` builds the learner as ``baselines/stage.py`` does and runs the same
``spsa.search`` through an ``evaluate`` that records every pass, so its metrics are the
stage's to the bit (the command compares them with the committed run's and refuses a
run that differs). Afterwards, outside the run (no draw, no pass of the flight, the
metrics already taken), each SPSA iteration's quartet is replayed (:func:`iterations`):

- its four passes, the same inlets and weights, at the nominal load factor k (the one
  the verification flies): what the perturbation alone gives there;
- the weights in force on the same four passes at the leg's load: what the flight's
  Mach ramp alone leaves in the quartet's difference;
- and the 9-point check of the weights after the update.

A replay at the leg's own load must give the flown costs to the bit, or :func:`iterations`
raises. Sensor noise, which a replay cannot redraw, is refused.

One row per iteration (:data:`COLUMNS`): the leg and its load, a_k and c_k, the four pass
costs, ``difference`` (mean of the quartet's two J(+) - J(-), ~ 2 c_k grad . Delta),
``nominal_difference`` and ``drift_difference`` (the two replays), ``gradient_norm``
(|SIGNS . J| / (4 c_k) sqrt(n)), ``step_rms`` (the RMS change of the n weights the update
made), ``unbounded_step_rms`` (what Spall's update asks for) and ``mean_cost_change``,
``mean_cost_after`` and ``gap_closed_after`` (the 9-point check after the update).

Outputs of a run (:func:`write`, under its directory): ``iterations.csv``, ``passes.csv``
(the flight log with each pass's load factor, leg and role: +, - or in force) and
``metrics.json`` (the run's, as the stage writes it).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from . import spsa
from .stage import FLIGHT_OF
from ..cases import gap_closed
from ..config import Config
from ..design.closed_loop import rollout
from ..design.networks import Controller
from ..online.common import Learner, case_rng
from ..online.results import add_optimum, finish, write_rows

COLUMNS = ("iteration", "step", "leg", "load_factor", "altitude_km", "mach", "a_k", "c_k",
           "cost_1", "cost_2", "cost_3", "cost_4", "difference", "nominal_difference",
           "drift_difference", "gradient_norm", "unbounded_step_rms", "step_rms",
           "mean_cost_change", "mean_cost_after", "gap_closed_after")
"""The columns of :func:`iterations`' frame (the module docstring)."""

@dataclass
class Pass:
    """One evaluation of the search: pass index, weights in force and flown, cost."""

    step: int
    in_force: np.ndarray
    flown: np.ndarray
    cost: float


@dataclass
class Run:
    """An instrumented SPSA run: the learner after it, its metrics, its passes."""

    learner: Learner
    metrics: dict
    passes: list[Pass]
    theta: np.ndarray
    step_bound: float | None


def recorder(evaluate, passes: list[Pass], step_of):
    """``evaluate`` of ``spsa.search`` appending each pass to ``passes`` (``step_of()``:
    the index of the pass about to fly)."""
    def recorded(in_force, flown):
        step = step_of()
        cost = evaluate(in_force, flown)
        passes.append(Pass(step, np.array(in_force), np.array(flown), float(cost)))
        return cost
    return recorded


def fly(config: Config, controllers: list[Controller], optimum_dir: Path | None = None,
        step_bound: float | None = None) -> Run:
    """The stage's SPSA run of ``config`` from ``controllers``, recorded; with
    ``step_bound`` (``spsa.search``'s) the bounded variant. ``optimum_dir``: add the
    optimum and the gap closed to the metrics, as the stage does (None: not)."""
    learner = Learner(config, "spsa", controllers, [], math.inf, case_rng(config, FLIGHT_OF),
                      config.baselines.passes).start()
    passes: list[Pass] = []
    evaluate = recorder(lambda in_force, flown: spsa.pass_cost(learner, in_force, flown),
                        passes, lambda: learner.step)
    theta = spsa.search(spsa.weights(learner), learner.steps, config.online.leg_steps,
                        evaluate, config.baselines.spsa, learner.rng, step_bound)
    spsa.set_weights(learner, theta)
    metrics = finish(learner)
    if optimum_dir is not None:
        add_optimum(metrics, learner.plant, optimum_dir)
    return Run(learner, metrics, passes, theta, step_bound)


def quartets(passes: list[Pass]) -> list[int]:
    """The index in ``passes`` of each iteration's first pass: four perturbed passes in a
    row around one in-force weight vector (``spsa.SIGNS``)."""
    n, first, i = len(spsa.SIGNS), [], 0
    while i < len(passes):
        if np.array_equal(passes[i].in_force, passes[i].flown):
            i += 1
            continue
        group = passes[i:i + n]
        if len(group) < n or any(not np.array_equal(p.in_force, group[0].in_force)
                                 for p in group):
            raise ValueError(f"pass {passes[i].step}: not the start of a quartet")
        first.append(i)
        i += n
    return first


def _loads(learner: Learner) -> np.ndarray:
    """(steps,) the load factor each pass of the learner's flight flies."""
    return learner.model_error.flight_physics(np.arange(learner.steps))[1]


def replay(learner: Learner, weights: np.ndarray, step: int, load: float) -> float:
    """The cost of pass ``step`` flown again with ``weights`` at load factor ``load``
    (the flight's inlet and recombination): no draw, no pass of the flight."""
    beta, _ = learner.model_error.flight_physics(np.array([step]))
    spsa.set_weights(learner, weights)
    episode = rollout(learner.plant, learner.controllers, learner.inlet(step, 1), 0, None,
                      None, beta, np.array([load]))
    return float(episode.cost[0])


def iterations(run: Run) -> pd.DataFrame:
    """One row per SPSA iteration of ``run`` (:data:`COLUMNS`), replays included; leaves
    the learner's controllers at the run's final weights."""
    learner, config = run.learner, run.learner.config
    if learner.model_error.noisy:
        raise ValueError("the diagnosis replays passes, and cannot redraw sensor noise")
    gains, leg_steps = config.baselines.spsa, config.online.leg_steps
    nominal = config.channel.load_factor
    loads, before = _loads(learner), learner.initial["mean_cost"]
    optimum = run.metrics.get("optimum", {}).get("mean_cost")
    rows, signs = [], spsa.SIGNS
    starts = quartets(run.passes)
    for k, i in enumerate(starts):
        group = run.passes[i:i + len(signs)]
        step, theta = group[0].step, group[0].in_force
        load = float(loads[step])
        if len({float(loads[p.step]) for p in group}) != 1 or \
                len({p.step // leg_steps for p in group}) != 1:
            raise ValueError(f"pass {step}: a quartet across two legs or loads")
        costs = np.array([p.cost for p in group])
        again = np.array([replay(learner, p.flown, p.step, load) for p in group])
        if not np.array_equal(again, costs):
            raise ValueError(f"pass {step}: the replay at the leg's load is not the flight")
        at_nominal = np.array([replay(learner, p.flown, p.step, nominal) for p in group])
        in_force = np.array([replay(learner, theta, p.step, load) for p in group])
        after = (run.passes[starts[k + 1]].in_force if k + 1 < len(starts) else run.theta)
        a_k = gains.a / (k + 1 + gains.stability) ** gains.alpha
        c_k = gains.c / (k + 1) ** gains.gamma
        spsa.set_weights(learner, after)
        mean_after = learner.check_points()["mean_cost"]
        change = mean_after - (rows[-1]["mean_cost_after"] if rows else before)
        total = float(signs @ costs)
        rows.append({
            "iteration": k, "step": step, "leg": step // leg_steps, "load_factor": load,
            "altitude_km": float(learner.trajectory.altitude_km[step]),
            "mach": float(learner.trajectory.mach[step]), "a_k": a_k, "c_k": c_k,
            **{f"cost_{j + 1}": float(c) for j, c in enumerate(costs)},
            "difference": total / 2, "nominal_difference": float(signs @ at_nominal) / 2,
            "drift_difference": float(signs @ in_force) / 2,
            "gradient_norm": abs(total) / (len(signs) * c_k) * math.sqrt(theta.size),
            "unbounded_step_rms": abs(a_k * total / (len(signs) * c_k)),
            "step_rms": float(np.sqrt(np.mean((after - theta) ** 2))),
            "mean_cost_change": change, "mean_cost_after": mean_after,
            "gap_closed_after": (np.nan if optimum is None
                                 else gap_closed(before, mean_after, optimum))})
    spsa.set_weights(learner, run.theta)
    return pd.DataFrame(rows, columns=list(COLUMNS))


def pass_rows(run: Run) -> list[dict]:
    """The flight log with each pass's leg, load factor and role in its quartet (+ or -,
    ``spsa.SIGNS``) or ``in force``."""
    loads, leg = _loads(run.learner), run.learner.config.online.leg_steps
    role = {p.step: "in force" for p in run.passes}
    for i in quartets(run.passes):
        for sign, p in zip(spsa.SIGNS, run.passes[i:i + len(spsa.SIGNS)]):
            role[p.step] = "+" if sign > 0 else "-"
    return [{**row, "leg": row["step"] // leg, "load_factor": float(loads[row["step"]]),
             "role": role[row["step"]]} for row in run.learner.flight_log]


def write(run: Run, table: pd.DataFrame, directory: Path) -> None:
    """A run's outputs (module docstring) under ``directory``."""
    directory.mkdir(parents=True, exist_ok=True)
    table.to_csv(directory / "iterations.csv", index=False)
    write_rows(directory / "passes.csv", pass_rows(run))
    (directory / "metrics.json").write_text(json.dumps(run.metrics, indent=2))


def reproduces(run: Run, committed: Path) -> bool:
    """The run's metrics are the committed run's, byte for byte as the stage writes them."""
    return json.dumps(run.metrics, indent=2) == Path(committed).read_text()
