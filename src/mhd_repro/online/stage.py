"""The on-line stage's command: fly one case and write its results.

Outputs (:data:`~mhd_repro.online.results.OUTPUTS`, under ``--out-dir``, default
``results/online/<case>``, or each by ``--output NAME=PATH``): ``verification.csv`` (step,
sensor, actual average Q, network average Q), ``flight_log.csv`` (step, altitude, Mach,
explored section, exit Mach, ...), ``metrics.json`` and the final networks
``networks.npz`` (not committed).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..cases import CASE_KEYS
from ..config import PLANT_SECTIONS, load_config
from . import bootstrapped, sequential, simultaneous
from .common import make_learner
from .results import OUTPUTS, add_optimum, check_optimum_plant, finish, save
from .. import outputs

CONFIG_SECTIONS = (*PLANT_SECTIONS, "seed", "envelope", "exploration", "online", "verification")
"""The config sections this stage reads; its rule tracks exactly these as params."""

ALGORITHMS = {"simultaneous": simultaneous, "sequential": sequential,
              "bootstrapped": bootstrapped}
"""Case key -> the module of its algorithm (Cases 1, 2, 3 of Sec. V): ``steps(config)``
and ``learn(learner)``."""
assert tuple(ALGORITHMS) == CASE_KEYS, "one algorithm module per case of cases.py, in its order"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("case", choices=list(ALGORITHMS), help="update algorithm (Cases 1-3)")
    parser.add_argument("--design", type=Path, default=Path("results/offline/design.npz"))
    parser.add_argument("--q-networks", type=Path, default=Path("results/offline/q_networks.npz"))
    parser.add_argument("--optimum-dir", type=Path, default=None,
                        help="where the optimum stage wrote optimum.json and "
                             "optimum_currents.csv (for the gap to optimal)")
    outputs.add_arguments(parser, OUTPUTS, None)       # default results/online/<case>


def run(args) -> int:
    config = load_config(args.config, args.overrides)
    algorithm = ALGORITHMS[args.case]
    learner = make_learner(config, args.case, args.design, args.q_networks,
                           algorithm.steps(config), config.online.cases[args.case].step_limit)
    if args.optimum_dir is not None:
        check_optimum_plant(learner.plant, args.optimum_dir)
    algorithm.learn(learner)
    metrics = finish(learner)
    # Which improvement step flew (Eqs. 11-12, or the exploration band): the run lists of
    # the tables check it, so that a new-step run is never read as the paper's.
    metrics["improvement_rule"] = config.online.improvement.rule
    if args.optimum_dir is not None:
        add_optimum(metrics, learner.plant, args.optimum_dir)
    save(outputs.paths(args, OUTPUTS, Path("results/online") / args.case), learner, metrics)
    print(f"[{args.case}] exit Mach at the report point {metrics['before']['report_exit_mach']:.3f}"
          f" -> {metrics['after']['report_exit_mach']:.3f}; 9-point mean cost "
          f"{metrics['before']['mean_cost']:.3f} -> {metrics['after']['mean_cost']:.3f} "
          f"({time.time() - learner.started:.1f} s)")
    return 0
