"""What each policy improvement does at the 9 verification points (issue 16's diagnosis).

A case is flown exactly as its own stage flies it (the same rng, the same networks, the
same bits: the diagnosis only reads), and at every improvement it records, for each
improved controller i and each verification point p whose pass reaches sensor i under
the controllers as they were before the improvement (the state w_i there, the log alpha
z_old they applied, the cost-to-go from sensor i on the actual plant):

- the change the improvement makes to log alpha at that state, RMS over the N basis
  weights: ``log_alpha_change_rms`` = RMS(z_new(w_i) - z_old);
- the Q network's error there: ``q_error`` = Q_i(w_i, z_old) - actual cost-to-go;
- what the Q network predicts the change will do, Q_i(w_i, z_new) - Q_i(w_i, z_old)
  (``predicted_change``), and what it does on the actual plant with controller i changed
  alone and the downstream controllers as they were (the policy Q_i evaluates):
  ``actual_change``, the cost-to-go from w_i;
- the whole pass's cost at the point before and after the improvement (all controllers
  improved in the round: Case 1 improves four at once).

A step that the Q network says lowers the cost (``predicted_change`` < 0) but that raises
it on the plant (``actual_change`` > 0) is the failure the issue describes; the table and
the figure (``analysis/diagnosis.py``, ``plots/diagnosis.py``) count where it happens.
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import PLANT_SECTIONS, load_config
from ..design.closed_loop import policy_log_alpha, rollout
from ..design.networks import Controller
from .. import outputs
from . import stage
from .common import Learner, make_learner

CONFIG_SECTIONS = (*PLANT_SECTIONS, "seed", "envelope", "exploration", "online", "verification")
"""The config sections this stage reads: the on-line stage's (it flies the same runs)."""

OUTPUTS = {"improvements": "improvements.csv"}
"""Output name -> default file name under ``--out-dir``."""

COLUMNS = ("case", "seed", "improvement", "step", "sensor", "point", "altitude_km", "mach",
           "log_alpha_change_rms", "q_network", "actual_cost_to_go", "q_error",
           "predicted_change", "actual_change", "pass_cost_before", "pass_cost_after")
"""The columns of ``improvements.csv``, one row per (improvement, improved sensor, point)."""


@dataclass
class DiagnosedLearner(Learner):
    """A :class:`Learner` that records :data:`COLUMNS` at every improvement. It draws
    nothing from the rng and changes no network, so it flies the case's own run."""

    rows: list[dict] = field(default_factory=list, init=False)
    """One row per improvement, improved sensor and reached point."""
    before: list[Controller] | None = field(default=None, init=False)
    """The controllers as they were before the improvements of the round under way."""

    def improve(self, sensor: int, states: np.ndarray) -> dict:
        if self.before is None:
            self.before = [c.copy() for c in self.controllers]
        return super().improve(sensor, states)

    def record_improvement(self, details: list[dict]) -> None:
        if self.before is None:                 # a round that improved nothing
            self.before = [c.copy() for c in self.controllers]
        self.rows.extend(improvement_rows(self, self.before, [d["sensor"] - 1 for d in details],
                                          len(self.improvements) + 1))
        self.before = None
        super().record_improvement(details)


def improvement_rows(learner: Learner, before: list[Controller], sensors: list[int],
                     number: int) -> list[dict]:
    """:data:`COLUMNS` of improvement ``number`` (1-based) of ``sensors`` (0-based), the
    controllers having gone from ``before`` to ``learner.controllers``."""
    plant, points = learner.plant, learner.point_inlets
    old = rollout(plant, before, points)
    new = rollout(plant, learner.controllers, points)
    altitude, mach = learner.config.verification.points()
    rows = []
    for i in sensors:
        reached = np.flatnonzero(np.all(np.isfinite(old.states[:, i]), axis=1))
        w, z_old = old.states[reached, i], old.log_alpha[reached, i]
        z_new = policy_log_alpha(learner.controllers[i], w)
        mixed = before[:i] + [learner.controllers[i]] + before[i + 1:]
        alone = rollout(plant, mixed, w, i).cost
        q_old = learner.q_networks[i](w, z_old)
        q_new = learner.q_networks[i](w, z_new)
        actual = old.cost_to_go[reached, i]
        for k, p in enumerate(reached):
            rows.append({
                "case": learner.name, "seed": learner.config.seed, "improvement": number,
                "step": learner.step, "sensor": i + 1, "point": int(p),
                "altitude_km": float(altitude[p]), "mach": float(mach[p]),
                "log_alpha_change_rms": float(np.sqrt(np.mean((z_new[k] - z_old[k]) ** 2))),
                "q_network": float(q_old[k]), "actual_cost_to_go": float(actual[k]),
                "q_error": float(q_old[k] - actual[k]),
                "predicted_change": float(q_new[k] - q_old[k]),
                "actual_change": float(alone[k] - actual[k]),
                "pass_cost_before": float(old.cost[p]), "pass_cost_after": float(new.cost[p])})
    return rows


def diagnosed_learner(config, case: str, design: Path, q_networks: Path) -> DiagnosedLearner:
    """The case's learner as its stage builds it, diagnosing."""
    return make_learner(config, case, design, q_networks, stage.ALGORITHMS[case].steps(config),
                        config.online.cases[case].step_limit, DiagnosedLearner)


def write_rows(rows: list[dict], path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("case", choices=list(stage.ALGORITHMS), help="update algorithm (Cases 1-3)")
    parser.add_argument("--design", type=Path, default=Path("results/offline/design.npz"))
    parser.add_argument("--q-networks", type=Path, default=Path("results/offline/q_networks.npz"))
    outputs.add_arguments(parser, OUTPUTS, None)       # default results/diagnosis/<case>


def run(args) -> int:
    config = load_config(args.config, args.overrides)
    learner = diagnosed_learner(config, args.case, args.design, args.q_networks)
    stage.ALGORITHMS[args.case].learn(learner)
    paths = outputs.paths(args, OUTPUTS, Path("results/diagnosis") / args.case)
    write_rows(learner.rows, paths["improvements"])
    wrong = sum(r["predicted_change"] < 0 < r["actual_change"] for r in learner.rows)
    print(f"[{args.case}] {len(learner.improvements)} improvements, {len(learner.rows)} "
          f"(sensor, point) changes; predicted a gain and lost on the plant: {wrong}")
    return 0
