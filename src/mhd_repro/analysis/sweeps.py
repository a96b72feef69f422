"""Sweep aggregation: the on-line runs of ``snakemake sweep`` as tables.

A sweep runs the three cases of Sec. V for every seed and every model error (the actual
plant's recombination factor beta_actual / beta_nominal). Each run's ``metrics.json``
gives one row of :func:`collect`; :func:`summarise` then reduces the seeds of each
(case, model error) to the mean, the spread (sample standard deviation), the range and
the worst case of each result. Whether a result trusts a learning algorithm is decided
by its spread and its worst seed, not by one lucky run.

"Worst" follows the cost of Eq. 3: for an exit Mach number the seed farthest from the
target M_e (the exit-Mach term of J), for the 9-point mean cost J the largest, for the
share of the gap to the optimum closed the smallest.

Outputs (:func:`write_tables`): ``runs.csv`` (one row per run), ``summary.csv`` (long:
case, recombination_factor, metric, seeds, mean, std, min, max, worst, worst_seed) and
``summary.md`` (the README's table).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .. import outputs
from ..cases import CASE_KEYS as CASES
from ..cases import PAPER_EXIT_MACH_AFTER, PAPER_EXIT_MACH_BEFORE
from .tables import CASE_NAMES, to_markdown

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
"""Per-run results (columns of ``runs.csv``) and what each is."""

WORST = {"before_exit_mach": "target", "after_exit_mach": "target",
         "optimum_exit_mach": "target", "before_mean_cost": "max", "after_mean_cost": "max",
         "optimum_mean_cost": "max", "gap_closed": "min", "choked_episodes": "max"}
"""Which seed is the worst: farthest from M_e ("target"), largest or smallest value."""


def read_metrics(seed: int, case: str, run_dir: str | Path) -> dict:
    """``run_dir/metrics.json`` of the on-line stage, checked to be that case and seed.

    Raises ValueError if the file belongs to another case or seed than the caller says
    (a mislabelled run would silently move a point between curves).
    """
    path = Path(run_dir) / "metrics.json"
    metrics = json.loads(path.read_text())
    if metrics["case"] != case or int(metrics["seed"]) != int(seed):
        raise ValueError(f"{path} holds case {metrics['case']!r}, seed {metrics['seed']}; "
                         f"the run list expects case {case!r}, seed {seed}")
    return metrics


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
    """All runs of a sweep, one row each, sorted by case (paper order), factor, seed.

    Parameters
    ----------
    runs : list of (seed, recombination_factor, case, run_dir)
        ``run_dir`` holds the on-line stage's ``metrics.json`` (and ``verification.csv``).
    """
    if not runs:
        raise ValueError("a sweep needs at least one run")
    table = pd.DataFrame([read_run(*run) for run in runs])
    duplicated = table.duplicated(["seed", "recombination_factor", "case"])
    if duplicated.any():
        raise ValueError("the same (seed, factor, case) appears twice: "
                         f"{table.loc[duplicated, ['seed', 'recombination_factor', 'case']].values.tolist()}")
    order = {case: i for i, case in enumerate(CASES)}
    return (table.sort_values(["case", "recombination_factor", "seed"],
                              key=lambda col: col.map(order) if col.name == "case" else col)
            .reset_index(drop=True))


def _worst_index(values: pd.Series, rule: str, exit_mach_target: float):
    if rule == "target":
        return (values - exit_mach_target).abs().idxmax()
    return values.idxmax() if rule == "max" else values.idxmin()


def summarise(runs: pd.DataFrame, exit_mach_target: float) -> pd.DataFrame:
    """Mean, spread, range and worst case over seeds, per (case, factor, metric).

    Parameters
    ----------
    runs : DataFrame
        :func:`collect`'s table.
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
            "case": CASE_NAMES[case], "factor": f"{factor:g}",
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
def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """``--run SEED FACTOR CASE DIR`` (repeated) and ``--exit-mach-target``."""
    parser.add_argument("--run", nargs=4, action="append", required=True,
                        metavar=("SEED", "FACTOR", "CASE", "DIR"),
                        help="one on-line run: seed, recombination factor, case, and the "
                             "directory holding its metrics.json and verification.csv")
    parser.add_argument("--exit-mach-target", type=float, required=True, metavar="M_E",
                        help="M_e of Eq. 3 (config cost.exit_mach_target)")
    parser.add_argument("--main-factor", type=float, default=None, metavar="FACTOR",
                        help="the experiment's recombination factor (the paper's values "
                             "are shown there)")


def parse_runs(args, known=CASES) -> list[tuple[int, float, str, Path]]:
    """The ``--run`` arguments, typed; ValueError names a bad one. ``known``: the case
    (or baseline) names a run may have."""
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
