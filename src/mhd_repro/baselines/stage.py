"""The baselines' command: fly one baseline over Case 1's flight and write its results.

Outputs (:data:`OUTPUTS`, under ``--out-dir``, default ``results/baselines/seed<s>/<method>``,
or each by ``--output NAME=PATH``): ``flight_log.csv``,
``metrics.json`` (as an on-line case's: before, after, the learning curve of the
verification every 30 passes, the optimum and the gap closed) and the final controllers
``networks.npz`` (not committed).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from .. import outputs
from ..config import PLANT_SECTIONS, load_config
from ..design.offline import load_design
from ..online.common import Learner, case_rng
from ..online.results import OUTPUTS as RUN_OUTPUTS
from ..online.results import add_optimum, check_optimum_plant, finish, save
from . import redesign, spsa

CONFIG_SECTIONS = (*PLANT_SECTIONS, "seed", "envelope", "exploration", "offline", "online",
                   "verification", "baselines")
"""The config sections this stage reads; its rule tracks exactly these as params."""

OUTPUTS = {name: file for name, file in RUN_OUTPUTS.items() if name != "verification"}
"""A baseline's outputs: an on-line run's but the verification of Q networks it has not."""

METHODS = {"model_based": redesign, "spsa": spsa}
"""Baseline name -> module (its ``learn`` flies the passes)."""
FLIGHT_OF = "simultaneous"
"""The case whose flight (and, for the redesign, exploration draws) the baselines fly."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("method", choices=list(METHODS), help="which baseline")
    parser.add_argument("--design", type=Path, default=Path("results/offline/design.npz"))
    parser.add_argument("--optimum-dir", type=Path, required=True,
                        help="where the optimum stage wrote optimum.json and "
                             "optimum_currents.csv (for the gap to optimal)")
    outputs.add_arguments(parser, OUTPUTS, None)   # default results/baselines/seed<s>/<method>


def run(args) -> int:
    config = load_config(args.config, args.overrides)
    if config.baselines is None:
        raise ValueError(f"{args.config or 'the config'} has no 'baselines' section")
    controllers, values, predictors = load_design(config, args.design)
    learner = Learner(config, args.method, controllers, [], math.inf,
                      case_rng(config, FLIGHT_OF), config.baselines.passes).start()
    check_optimum_plant(learner.plant, args.optimum_dir)
    if args.method == "model_based":
        redesign.learn(learner, values, predictors)   # the design's models start the refits
    else:
        spsa.learn(learner)                            # model-free: pass costs only
    metrics = finish(learner)
    add_optimum(metrics, learner.plant, args.optimum_dir)
    save(outputs.paths(args, OUTPUTS, Path(f"results/baselines/seed{config.seed}/{args.method}")),
         learner, metrics)
    print(f"[{args.method}] exit Mach at the report point "
          f"{metrics['before']['report_exit_mach']:.3f} -> "
          f"{metrics['after']['report_exit_mach']:.3f}; 9-point mean cost "
          f"{metrics['before']['mean_cost']:.3f} -> {metrics['after']['mean_cost']:.3f}, "
          f"gap closed {metrics['gap_closed']:.0%} ({time.time() - learner.started:.1f} s)")
    return 0
