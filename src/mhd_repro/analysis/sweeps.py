"""Sweep aggregation: the on-line runs of ``snakemake sweep`` as tables.

A sweep runs the three cases of Sec. V for every seed and every model error (the actual
plant's recombination factor beta_actual / beta_nominal). Each run's ``metrics.json``
gives one row of :func:`mhd_repro.analysis.runs.collect`; :func:`summarise` then reduces
the seeds of each (case, model error) to the mean, the spread (sample standard
deviation), the range and the worst case of each result. Whether a result trusts a
learning algorithm is decided by its spread and its worst seed, not by one lucky run.

"Worst" follows the cost of Eq. 3: for an exit Mach number the seed farthest from the
target M_e (the exit-Mach term of J), for the 9-point mean cost J the largest, for the
share of the gap to the optimum closed the smallest.

Outputs (:func:`write_tables`): ``runs.csv`` (one row per run), ``summary.csv`` (long:
case, recombination_factor, metric, seeds, mean, std, min, max, worst, worst_seed) and
``summary.md`` (a table for docs/seeds-and-sweeps.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from .. import outputs
from ..cases import CASES, PAPER_EXIT_MACH_AFTER, PAPER_EXIT_MACH_BEFORE
from .markdown import to_markdown
from .runs import add_run_arguments, collect, parse_runs

WORST = {"before_exit_mach": "target", "after_exit_mach": "target",
         "optimum_exit_mach": "target", "before_mean_cost": "max", "after_mean_cost": "max",
         "optimum_mean_cost": "max", "gap_closed": "min", "choked_episodes": "max"}
"""Which seed is the worst, per :data:`~mhd_repro.analysis.runs.METRICS` result: farthest
from M_e ("target"), largest or smallest value."""


def _worst_index(values: pd.Series, rule: str, exit_mach_target: float):
    if rule == "target":
        return (values - exit_mach_target).abs().idxmax()
    return values.idxmax() if rule == "max" else values.idxmin()


def summarise(runs: pd.DataFrame, exit_mach_target: float) -> pd.DataFrame:
    """Mean, spread, range and worst case over seeds, per (case, factor, metric).

    Parameters
    ----------
    runs : DataFrame
        :func:`~mhd_repro.analysis.runs.collect`'s table.
    exit_mach_target : float
        M_e of Eq. 3 (config ``cost.exit_mach_target``): the worst exit Mach is the one
        farthest from it.

    Returns
    -------
    DataFrame
        Columns case, recombination_factor, metric, seeds, mean, std (sample standard
        deviation over seeds; NaN for a single seed), min, max, worst, worst_seed.
    """
    rows = []
    for (case, factor), group in runs.groupby(["case", "recombination_factor"], sort=False):
        for metric, rule in WORST.items():
            values = group[metric].dropna()
            if values.empty:
                continue
            worst = _worst_index(values, rule, exit_mach_target)
            rows.append({"case": case, "recombination_factor": factor, "metric": metric,
                         "seeds": len(values), "mean": values.mean(),
                         "std": values.std(ddof=1) if len(values) > 1 else np.nan,
                         "min": values.min(), "max": values.max(),
                         "worst": values[worst], "worst_seed": int(group.loc[worst, "seed"])})
    return pd.DataFrame(rows)


def _mean_sd(stats: pd.DataFrame, metric: str, fmt: str) -> str:
    if metric not in stats.index:
        return "-"
    mean, std = stats.loc[metric, "mean"], stats.loc[metric, "std"]
    return fmt.format(mean) + ("" if pd.isna(std) else " ± " + fmt.format(std))


def _worst(stats: pd.DataFrame, metric: str, fmt: str) -> str:
    if metric not in stats.index:
        return "-"
    return f"{fmt.format(stats.loc[metric, 'worst'])} (seed {stats.loc[metric, 'worst_seed']})"


def readme_table(summary: pd.DataFrame, main_factor: float | None = None) -> pd.DataFrame:
    """One row per (case, factor), cells as printed in ``summary.md``.

    ``main_factor`` is the experiment's model error (config
    ``actual_plant.recombination_factor``), the one the paper's values belong to; they
    are left out at the other factors.
    """
    rows = []
    for (case, factor), group in summary.groupby(["case", "recombination_factor"], sort=False):
        stats = group.set_index("metric")
        at_main = main_factor is not None and np.isclose(factor, main_factor)
        rows.append({
            "case": CASES[case].label, "factor": f"{factor:g}",
            "seeds": str(stats.loc["after_exit_mach", "seeds"]),
            "before": _mean_sd(stats, "before_exit_mach", "{:.3f}"),
            "after": _mean_sd(stats, "after_exit_mach", "{:.3f}"),
            "after_worst": _worst(stats, "after_exit_mach", "{:.3f}"),
            "paper": (f"{PAPER_EXIT_MACH_BEFORE:.2f} -> {PAPER_EXIT_MACH_AFTER[case]:.2f}"
                      if at_main else "-"),
            "optimum": _mean_sd(stats, "optimum_exit_mach", "{:.3f}").split(" ")[0],
            "cost": _mean_sd(stats, "after_mean_cost", "{:.3f}"),
            "cost_worst": _worst(stats, "after_mean_cost", "{:.3f}"),
            "gap": _mean_sd(stats, "gap_closed", "{:.0%}"),
            "gap_worst": _worst(stats, "gap_closed", "{:.0%}"),
        })
    return pd.DataFrame(rows)


README_COLUMNS = {
    "case": "case", "factor": "beta_actual / beta_nominal", "seeds": "seeds",
    "before": "exit M before (off-line design)", "after": "exit M after, mean ± sd",
    "after_worst": "exit M after, worst", "paper": "paper, before -> after",
    "optimum": "exit M, optimum", "cost": "9-point mean J after, mean ± sd",
    "cost_worst": "J after, worst", "gap": "gap to optimum closed, mean ± sd",
    "gap_worst": "gap closed, worst"}
"""Header of each column of ``summary.md``."""


OUTPUTS = {"runs": "runs.csv", "summary": "summary.csv", "markdown": "summary.md"}
"""The stage's outputs: name -> file name under --out-dir."""


def write_tables(runs: pd.DataFrame, exit_mach_target: float, paths: dict[str, Path],
                 main_factor: float | None = None) -> dict[str, Path]:
    """Write the runs, the summary as CSV and as Markdown to ``paths`` (:data:`OUTPUTS`'
    names)."""
    summary = summarise(runs, exit_mach_target)
    runs.to_csv(paths["runs"], index=False)
    summary.to_csv(paths["summary"], index=False)
    columns = {name: (header, "{}") for name, header in README_COLUMNS.items()}
    paths["markdown"].write_text(to_markdown(readme_table(summary, main_factor), columns))
    return paths


# --- CLI --------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    outputs.add_arguments(parser, OUTPUTS, "results/sweeps")


def run(args) -> int:
    runs = collect(parse_runs(args))
    paths = write_tables(runs, args.exit_mach_target, outputs.paths(args, OUTPUTS),
                         args.main_factor)
    print(f"sweep: {len(runs)} runs -> " + ", ".join(str(p) for p in paths.values()))
    print(paths["markdown"].read_text())
    return 0
