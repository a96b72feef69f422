"""A run's results, shared by the on-line cases and the baselines: its metrics (spec
section 6), the optimum it is scored against and the files it writes.

Kept apart from ``online/stage.py``, which imports the three case algorithms, so that the
baselines' stage (which flies none of them) depends on no case module.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from ..cases import gap_closed
from ..design import networks
from ..design.optimum_io import load_optimum
from ..physics.plant import Plant
from .common import Learner

OUTPUTS = {"metrics": "metrics.json", "verification": "verification.csv",
           "flight_log": "flight_log.csv", "networks": "networks.npz"}
"""A run's outputs: name -> file name under --out-dir (a baseline writes no verification)."""


def finish(learner: Learner) -> dict:
    """Close the run: final verification and the metrics of spec section 6 (the before
    values are the learner's :meth:`~Learner.start` check)."""
    initial = learner.initial
    if initial is None:
        raise RuntimeError(f"[{learner.name}] the learner was never started (Learner.start)")
    learner.verify()
    final = learner.check_points()
    alt, mach = learner.config.verification.points()
    k = learner.config.verification.report_index()
    profiles = {name: learner.plant.profile(alt[k], mach[k], check["rollout"].currents[k])
                for name, check in (("before", initial), ("after", final))}
    metrics = {
        "case": learner.name, "steps": learner.step, "step_limit": learner.step_limit,
        "seed": learner.config.seed,
        "verification_points": {"altitude_km": alt.tolist(), "mach": mach.tolist()},
        "before": {"report_exit_mach": initial["report_exit_mach"],
                   "exit_mach": initial["exit_mach"].tolist(),
                   "cost": initial["cost"].tolist(),
                   "mean_cost": initial["mean_cost"]},
        "after": {"report_exit_mach": final["report_exit_mach"],
                  "exit_mach": final["exit_mach"].tolist(), "cost": final["cost"].tolist(),
                  "mean_cost": final["mean_cost"]},
        "report_point": {"altitude_km": float(alt[k]), "mach": float(mach[k]),
                         "profiles": profiles},
        "improvements": learner.improvements,
        "curve": learner.curve,
        "choked_episodes": int(sum(r["choked"] for r in learner.flight_log)),
    }
    if learner.model_error.departures:
        # Which model error beyond the recombination factor flew (the run lists check it).
        metrics["model_error"] = learner.model_error.departures
    return metrics


def check_optimum_plant(plant: Plant, optimum_dir: Path) -> None:
    """Refuse an optimum of another plant: its currents flown on ``plant`` (the one the
    verification flies) must give the cost it records (a drifting plant's run wants the
    optimum at the drift's end, config ``actual_plant``). The stages call it before they
    fly, so that a wrong ``--optimum-dir`` costs no run."""
    optimum = load_optimum(optimum_dir)
    points = optimum.metrics["plants"]["actual"]["points"]
    alt = [p["altitude_km"] for p in points]
    mach = [p["mach"] for p in points]
    currents = np.stack([optimum.profile("actual", a, m) for a, m in zip(alt, mach)])
    cost = float(np.mean(plant.fly(alt, mach, currents).cost))
    recorded = optimum.metrics["plants"]["actual"]["mean_cost"]
    if not math.isclose(cost, recorded, rel_tol=1e-6, abs_tol=1e-9):
        raise ValueError(
            f"{optimum_dir}: its optimum's currents cost {cost:.6f} on the plant this run "
            f"verifies on, not the {recorded:.6f} it records: an optimum of another plant "
            f"(recombination factor {plant.config.actual_plant.recombination_factor:g}?)")


def add_optimum(metrics: dict, plant: Plant, optimum_dir: Path) -> None:
    """The true optimum's profile at the report point, its 9-point cost and the share of
    the gap to it the run closed (:func:`mhd_repro.cases.gap_closed`), into a run's
    metrics."""
    optimum = load_optimum(optimum_dir)
    rp = metrics["report_point"]
    currents = optimum.profile("actual", rp["altitude_km"], rp["mach"])
    rp["profiles"]["optimum"] = plant.profile(rp["altitude_km"], rp["mach"], currents)
    mean = optimum.metrics["plants"]["actual"]["mean_cost"]
    metrics["optimum"] = {"mean_cost": mean,
                          "report_exit_mach": rp["profiles"]["optimum"]["exit_mach"]}
    metrics["gap_closed"] = gap_closed(metrics["before"]["mean_cost"],
                                       metrics["after"]["mean_cost"], mean)


def write_rows(path: Path, rows: list[dict]) -> None:
    """Rows (dicts) as CSV, columns in their first appearance: pandas' ``to_csv`` format
    (floats as their shortest repr, NaN as an empty field), without importing pandas."""
    columns = list(dict.fromkeys(key for row in rows for key in row))
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow(["" if isinstance(v, float) and math.isnan(v) else v
                             for v in (row.get(c, "") for c in columns)])


def save(paths: dict[str, Path], learner: Learner, metrics: dict) -> None:
    """A run's outputs (:data:`OUTPUTS`, paths from :func:`mhd_repro.outputs.paths`): the
    verification (if it has Q networks), the flight log, the metrics and the networks."""
    if learner.q_networks:
        write_rows(paths["verification"], learner.verification)
    write_rows(paths["flight_log"], learner.flight_log)
    paths["metrics"].write_text(json.dumps(metrics, indent=2))
    networks.save(paths["networks"], controllers=learner.controllers,
                  q_networks=learner.q_networks)
