"""The run lists of the stages over many on-line runs: where each run is and what it saved.

The seed statistics, the claims, the sweep tables, the baselines table and their figures
all read a list of runs, ``--run SEED FACTOR CASE DIR`` (repeated), each ``DIR`` holding
the on-line (or baseline) stage's ``metrics.json`` (and ``verification.csv``). This module
parses that list (:func:`add_run_arguments`, :func:`parse_runs`), reads a run's metrics,
checked to be the run the list says (:func:`read_metrics`), gives one row per run
(:func:`collect`: the ``runs.csv`` of the sweep and of the seed statistics) and the name
of the report point the runs share (:func:`report_point`).

An edit here reruns every rule that reads a run list; an edit of one of those stages
reruns that stage's rules only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd

from ..cases import CASE_KEYS, method_case_and_rule
from ..config import ReportPoint

Listed = tuple[int, float, str, Path]
"""One ``--run``: (seed, recombination factor, case or baseline, run directory)."""

METRICS = {
    "before_exit_mach": "exit Mach at the report point, off-line design on the actual plant",
    "after_exit_mach": "exit Mach at the report point after on-line learning",
    "optimum_exit_mach": "exit Mach at the report point, the actual plant's optimum",
    "before_mean_cost": "9-point mean J of Eq. 3, off-line design on the actual plant",
    "after_mean_cost": "9-point mean J after on-line learning",
    "optimum_mean_cost": "9-point mean J of the actual plant's optimum",
    "gap_closed": "share of the cost gap between design and optimum closed on-line",
    "choked_episodes": "time steps whose (explored) pass choked",
}
"""Per-run results (columns of :func:`collect`'s table, ``runs.csv``) and what each is."""


def read_metrics(seed: int, case: str, run_dir: str | Path) -> dict:
    """``run_dir/metrics.json`` of the on-line stage, checked to be that case and seed.

    ``case``: a case key, a new-step key (``simultaneous_band``: the case flown with the
    exploration band, :data:`mhd_repro.cases.NEW_STEP`) or a baseline. A case's run must
    have flown the improvement rule its key says (``improvement_rule`` of the metrics;
    a run without it predates the new step and flew the paper's).
    Raises ValueError if the file belongs to another case, rule or seed than the caller
    says (a mislabelled run would silently move a point between curves).
    """
    path = Path(run_dir) / "metrics.json"
    metrics = json.loads(path.read_text())
    expected, rule = method_case_and_rule(case)
    flown = metrics.get("improvement_rule", "paper")    # runs before the key: the paper's
    if (metrics["case"] != expected or int(metrics["seed"]) != int(seed)
            or (rule is not None and flown != rule)):
        raise ValueError(f"{path} holds case {metrics['case']!r} (improvement rule "
                         f"{flown!r}), seed {metrics['seed']}; the run list expects case "
                         f"{expected!r} (rule {rule!r}), seed {seed}")
    return metrics


def report_point(metrics: Iterable[dict]) -> str:
    """The name of the report point the runs share, ``(30 km, M 8)`` (as the config's
    :attr:`~mhd_repro.config.ReportPoint.label`), from their metrics' ``report_point``.

    Raises ValueError if there is no run or the runs were reported at different points.
    """
    labels = {ReportPoint(m["report_point"]["altitude_km"], m["report_point"]["mach"]).label
              for m in metrics}
    if len(labels) != 1:
        raise ValueError("the runs must share one report point, they have "
                         f"{sorted(labels) or 'none'}")
    return labels.pop()


def read_report_point(runs: Iterable[Listed]) -> str:
    """:func:`report_point` of the listed runs (:func:`parse_runs`), read from their
    ``metrics.json``."""
    return report_point(read_metrics(seed, case, run_dir) for seed, _, case, run_dir in runs)


def read_run(seed: int, factor: float, case: str, run_dir: str | Path) -> dict:
    """One row of :func:`collect` from ``run_dir/metrics.json`` (see :func:`read_metrics`)."""
    metrics = read_metrics(seed, case, run_dir)
    optimum = metrics.get("optimum") or {}
    return {
        "seed": int(seed), "recombination_factor": float(factor), "case": case,
        "steps": int(metrics["steps"]),
        "before_exit_mach": metrics["before"]["report_exit_mach"],
        "after_exit_mach": metrics["after"]["report_exit_mach"],
        "optimum_exit_mach": optimum.get("report_exit_mach", np.nan),
        "before_mean_cost": metrics["before"]["mean_cost"],
        "after_mean_cost": metrics["after"]["mean_cost"],
        "optimum_mean_cost": optimum.get("mean_cost", np.nan),
        "gap_closed": metrics.get("gap_closed", np.nan),
        "choked_episodes": metrics.get("choked_episodes", np.nan),
        "run_dir": str(run_dir),
    }


def collect(runs: list[tuple[int, float, str, str | Path]]) -> pd.DataFrame:
    """All runs of a list, one row each, sorted by case (paper order), factor, seed.

    Parameters
    ----------
    runs : list of (seed, recombination_factor, case, run_dir)
        ``run_dir`` holds the on-line stage's ``metrics.json`` (and ``verification.csv``).

    Returns
    -------
    DataFrame
        Columns seed, recombination_factor, case, steps, the :data:`METRICS`, run_dir.
    """
    if not runs:
        raise ValueError("a run list needs at least one run")
    table = pd.DataFrame([read_run(*run) for run in runs])
    key = ["seed", "recombination_factor", "case"]
    duplicated = table.duplicated(key)
    if duplicated.any():
        raise ValueError("the same (seed, factor, case) appears twice: "
                         f"{table.loc[duplicated, key].values.tolist()}")
    order = {case: i for i, case in enumerate(CASE_KEYS)}
    return (table.sort_values(["case", "recombination_factor", "seed"],
                              key=lambda col: col.map(order) if col.name == "case" else col)
            .reset_index(drop=True))


# --- CLI --------------------------------------------------------------------------------
def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """``--run SEED FACTOR CASE DIR`` (repeated), ``--exit-mach-target`` and
    ``--main-factor``."""
    parser.add_argument("--run", nargs=4, action="append", required=True,
                        metavar=("SEED", "FACTOR", "CASE", "DIR"),
                        help="one on-line run: seed, recombination factor, case, and the "
                             "directory holding its metrics.json and verification.csv")
    parser.add_argument("--exit-mach-target", type=float, required=True, metavar="M_E",
                        help="M_e of Eq. 3 (config cost.exit_mach_target)")
    parser.add_argument("--main-factor", type=float, default=None, metavar="FACTOR",
                        help="the experiment's recombination factor (the paper's values "
                             "are shown there)")


def parse_runs(args, known: Iterable[str] = CASE_KEYS) -> list[Listed]:
    """The ``--run`` arguments, typed; ValueError names a bad one. ``known``: the case
    (or baseline) names a run may have."""
    known = tuple(known)
    runs = []
    for seed, factor, case, run_dir in args.run:
        if case not in known:
            raise ValueError(f"--run {seed} {factor} {case}: unknown case, expected one of "
                             f"{list(known)}")
        try:
            runs.append((int(seed), float(factor), case, Path(run_dir)))
        except ValueError:
            raise ValueError(f"--run {seed} {factor} {case} {run_dir}: SEED must be an "
                             "integer and FACTOR a number") from None
    return runs
