"""The on-line stage's command: fly one case and write its results.

Outputs (:data:`OUTPUTS`, under ``--out-dir``, default ``results/online/<case>``, or each
by ``--output NAME=PATH``): ``verification.csv`` (step,
sensor, actual average Q, network average Q), ``flight_log.csv`` (step, altitude, Mach,
explored section, exit Mach, ...), ``metrics.json`` and the final networks
``networks.pt`` (not committed).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import pandas as pd
import torch

from ..cases import CASE_KEYS
from ..config import PLANT_SECTIONS, load_config
from . import bootstrapped, sequential, simultaneous
from ..design.optimum import load_optimum
from .common import finish, make_learner
from .. import outputs

CONFIG_SECTIONS = (*PLANT_SECTIONS, "seed", "envelope", "exploration", "online", "verification")
"""The config sections this stage reads; its rule tracks exactly these as params."""

OUTPUTS = {"metrics": "metrics.json", "verification": "verification.csv",
           "flight_log": "flight_log.csv", "networks": "networks.pt"}
"""A run's outputs: name -> file name under --out-dir (a baseline writes no verification)."""

CASES = {"simultaneous": simultaneous, "sequential": sequential, "bootstrapped": bootstrapped}
"""Case name -> algorithm module (Cases 1, 2, 3 of Sec. V)."""
assert tuple(CASES) == CASE_KEYS, "one algorithm module per case of cases.py, in its order"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("case", choices=list(CASES), help="update algorithm (Cases 1-3)")
    parser.add_argument("--design", type=Path, default=Path("results/offline/design.pt"))
    parser.add_argument("--q-networks", type=Path, default=Path("results/offline/q_networks.pt"))
    parser.add_argument("--optimum-dir", type=Path, default=None,
                        help="where the optimum stage wrote optimum.json and "
                             "optimum_currents.csv (for the gap to optimal)")
    outputs.add_arguments(parser, OUTPUTS, None)       # default results/online/<case>


def gap_closed(before: float, after: float, optimum: float) -> float:
    """Share of the gap to the optimum closed: (J_before - J_after) / (J_before - J_opt)."""
    return (before - after) / (before - optimum)


def add_optimum(metrics: dict, plant, optimum_dir: Path) -> None:
    """The true optimum's profile at the report point, its 9-point cost and the share of
    the gap to it the run closed, into a run's metrics."""
    optimum = load_optimum(optimum_dir)
    rp = metrics["report_point"]
    currents = optimum.profile("actual", rp["altitude_km"], rp["mach"])
    rp["profiles"]["optimum"] = plant.profile(rp["altitude_km"], rp["mach"], currents)
    mean = optimum.metrics["plants"]["actual"]["mean_cost"]
    metrics["optimum"] = {"mean_cost": mean,
                          "report_exit_mach": rp["profiles"]["optimum"]["exit_mach"]}
    metrics["gap_closed"] = gap_closed(metrics["before"]["mean_cost"],
                                       metrics["after"]["mean_cost"], mean)


def save(paths: dict[str, Path], learner, metrics: dict) -> None:
    """A run's outputs (:data:`OUTPUTS`, paths from :func:`mhd_repro.outputs.paths`): the
    verification (if it has Q networks), the flight log, the metrics and the networks."""
    if learner.q_networks:
        pd.DataFrame(learner.verification).to_csv(paths["verification"], index=False)
    pd.DataFrame(learner.flight_log).to_csv(paths["flight_log"], index=False)
    paths["metrics"].write_text(json.dumps(metrics, indent=2))
    torch.save({"controllers": [c.state_dict() for c in learner.controllers],
                "q_networks": [q.state_dict() for q in learner.q_networks]}, paths["networks"])


def run(args) -> int:
    config = load_config(args.config, args.overrides)
    torch.set_num_threads(1)
    module = CASES[args.case]
    step_limit = config.raw["online"]["cases"][args.case]["step_limit"]
    learner = make_learner(config, args.case, args.design, args.q_networks,
                           module.steps(config), step_limit)
    module.learn(learner)
    metrics = finish(learner)
    if args.optimum_dir is not None:
        add_optimum(metrics, learner.plant, args.optimum_dir)
    save(outputs.paths(args, OUTPUTS, Path("results/online") / args.case), learner, metrics)
    print(f"[{args.case}] exit Mach at the report point {metrics['before']['report_exit_mach']:.3f}"
          f" -> {metrics['after']['report_exit_mach']:.3f}; 9-point mean cost "
          f"{metrics['before']['mean_cost']:.3f} -> {metrics['after']['mean_cost']:.3f} "
          f"({time.time() - learner.started:.1f} s)")
    return 0
