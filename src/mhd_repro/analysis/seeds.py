"""The results table over the config's seeds, and the paper's values judged against it.

Every seed runs the whole chain (off-line design, Q initialisation, the three cases) at
the experiment's model error. One seed's comparison with the paper is a draw: the paper
reports one run, so its number is judged as one more draw of ours. For each row of the
results table (the design "before", each case "after", the actual plant's optimum) and
each measure (exit Mach at the report point, 9-point mean J, gap to the optimum closed)
this gives the mean, the sample standard deviation, the range, the value of the config's
``seed`` (the run Figs. 4-9 draw), and the 95% prediction interval of one run,

    mean +- t(0.975, n - 1) sd sqrt(1 + 1/n),

with whether the paper's value lies in it.

Outputs (:func:`write_tables`): ``runs.csv`` (one row per seed and case, as
:func:`mhd_repro.analysis.runs.collect` reads it), ``seeds.csv`` (long: stage, measure,
statistics) and ``seeds.md`` (the README's table).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from .. import outputs
from ..cases import CASE_KEYS, CASES, PAPER_EXIT_MACH_AFTER, PAPER_EXIT_MACH_BEFORE
from .markdown import to_markdown
from .runs import add_run_arguments, collect, parse_runs, read_report_point

CONFIDENCE = 0.95
"""Coverage of the prediction interval of one run."""

MEASURES = ("exit_mach", "mean_cost", "gap_closed")
"""The results table's measures: exit Mach at the report point, 9-point mean J, gap to
the optimum closed."""


def measure_names(report: str) -> dict[str, str]:
    """Measure -> its name in ``seeds.md`` (the results table's columns); ``report`` names
    the report point (:func:`mhd_repro.analysis.runs.report_point`)."""
    return {"exit_mach": f"exit Mach at {report}", "mean_cost": "9-point mean J",
            "gap_closed": "gap to optimum closed"}


def prediction_interval(values, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The interval that holds one more run with probability ``confidence``, for normal
    draws: mean +- t((1 + c)/2, n - 1) sd sqrt(1 + 1/n). NaNs for fewer than two values."""
    values = np.asarray(values, float)
    n = len(values)
    if n < 2:
        return np.nan, np.nan
    half = (stats.t.ppf((1 + confidence) / 2, n - 1) * values.std(ddof=1)
            * np.sqrt(1 + 1 / n))
    return float(values.mean() - half), float(values.mean() + half)


def per_stage(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (stage, seed) with the three measures, from ``collect``'s table.

    The design ("before") and the optimum do not depend on the case: they are read from
    the first case's run and checked against the others (a mismatch means the runs came
    from different designs).
    """
    rows = []
    for seed, group in runs.groupby("seed", sort=True):
        group = group.set_index("case")
        missing = [c for c in CASE_KEYS if c not in group.index]
        if missing:
            raise ValueError(f"seed {seed}: no run of case(s) {missing}")
        for column in ("before_exit_mach", "before_mean_cost", "optimum_mean_cost"):
            if np.ptp(group.loc[list(CASE_KEYS), column].to_numpy()) > 1e-12:
                raise ValueError(f"seed {seed}: the cases disagree on {column} "
                                 f"{group[column].tolist()}: not one design and optimum")
        first = group.loc[CASE_KEYS[0]]
        rows.append({"stage": "before", "seed": seed, "exit_mach": first.before_exit_mach,
                     "mean_cost": first.before_mean_cost, "gap_closed": 0.0})
        rows += [{"stage": case, "seed": seed, "exit_mach": group.loc[case, "after_exit_mach"],
                  "mean_cost": group.loc[case, "after_mean_cost"],
                  "gap_closed": group.loc[case, "gap_closed"]} for case in CASE_KEYS]
        rows.append({"stage": "optimum", "seed": seed, "exit_mach": first.optimum_exit_mach,
                     "mean_cost": first.optimum_mean_cost, "gap_closed": 1.0})
    return pd.DataFrame(rows)


STAGE_NAMES = {"before": "off-line design (before)",
               **{key: case.label for key, case in CASES.items()},
               "optimum": "optimum of the actual plant"}
"""Stage -> its row name (the results table's)."""
PAPER = {("before", "exit_mach"): PAPER_EXIT_MACH_BEFORE,
         **{(case, "exit_mach"): value for case, value in PAPER_EXIT_MACH_AFTER.items()}}
"""The paper's values (Sec. VI): the exit Mach at the report point only."""


def statistics(runs: pd.DataFrame, main_seed: int) -> pd.DataFrame:
    """The seed statistics of every (stage, measure) of the results table.

    Returns
    -------
    DataFrame
        Columns stage, measure, seeds, mean, sd, min, max, main_seed (the value of the
        config's seed), paper (NaN where the paper gives none), pi_low, pi_high (95%
        prediction interval of one run) and paper_in_interval (NaN without a paper value).
        The definitional rows (gap closed by the design, 0, and by the optimum, 1) are
        left out.
    """
    table = per_stage(runs)
    if main_seed not in set(table.seed):
        raise ValueError(f"the config's seed {main_seed} is not among the seeds run "
                         f"{sorted(set(table.seed))}")
    rows = []
    for stage in STAGE_NAMES:
        part = table[table.stage == stage].set_index("seed")
        for measure in MEASURES:
            if measure == "gap_closed" and stage in ("before", "optimum"):
                continue
            values = part[measure].to_numpy(float)
            low, high = prediction_interval(values)
            paper = PAPER.get((stage, measure), np.nan)
            rows.append({"stage": stage, "measure": measure, "seeds": len(values),
                         "mean": values.mean(),
                         "sd": values.std(ddof=1) if len(values) > 1 else np.nan,
                         "min": values.min(), "max": values.max(),
                         "main_seed": part.loc[main_seed, measure], "paper": paper,
                         "pi_low": low, "pi_high": high,
                         "paper_in_interval": (np.nan if np.isnan(paper)
                                               else bool(low <= paper <= high))})
    return pd.DataFrame(rows)


def readme_table(table: pd.DataFrame, report: str) -> pd.DataFrame:
    """``statistics`` as printed in ``seeds.md``: one row per (stage, measure); ``report``
    names the report point."""
    names = measure_names(report)

    def fmt(measure, value):
        if pd.isna(value):
            return "-"
        return f"{value:.0%}" if measure == "gap_closed" else f"{value:.3f}"

    rows = []
    for r in table.itertuples():
        rows.append({
            "stage": STAGE_NAMES[r.stage], "measure": names[r.measure],
            "mean_sd": f"{fmt(r.measure, r.mean)} ± {fmt(r.measure, r.sd)}",
            "range": f"{fmt(r.measure, r.min)} - {fmt(r.measure, r.max)}",
            "main_seed": fmt(r.measure, r.main_seed),
            "interval": f"{fmt(r.measure, r.pi_low)} - {fmt(r.measure, r.pi_high)}",
            "paper": "-" if pd.isna(r.paper) else f"{r.paper:.2f}",
            "inside": "-" if pd.isna(r.paper_in_interval) else
                      ("yes" if r.paper_in_interval else "no")})
    return pd.DataFrame(rows)


def readme_columns(seeds: int, main_seed: int) -> dict[str, tuple[str, str]]:
    """Headers of ``seeds.md``."""
    return {"stage": ("controllers", "{}"), "measure": ("measure", "{}"),
            "mean_sd": (f"mean ± sd, {seeds} seeds", "{}"), "range": ("min - max", "{}"),
            "main_seed": (f"seed {main_seed}", "{}"),
            "interval": (f"{CONFIDENCE:.0%} prediction interval of one run", "{}"),
            "paper": ("paper (Sec. VI)", "{}"), "inside": ("paper inside", "{}")}


OUTPUTS = {"runs": "runs.csv", "csv": "seeds.csv", "markdown": "seeds.md"}
"""The stage's outputs: name -> file name under --out-dir."""


def write_tables(runs: pd.DataFrame, main_seed: int, paths: dict[str, Path], report: str
                 ) -> dict[str, Path]:
    """Write the per-seed runs, the statistics as CSV and as Markdown to ``paths``
    (:data:`OUTPUTS`' names); ``report`` names the report point."""
    table = statistics(runs, main_seed)
    runs.drop(columns=["run_dir"]).to_csv(paths["runs"], index=False)
    table.to_csv(paths["csv"], index=False)
    paths["markdown"].write_text(to_markdown(readme_table(table, report),
                                             readme_columns(runs.seed.nunique(), main_seed)))
    return paths


# --- CLI --------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    parser.add_argument("--main-seed", type=int, required=True,
                        help="the config's seed (the run the figures draw)")
    outputs.add_arguments(parser, OUTPUTS, None)


def run(args) -> int:
    listed = parse_runs(args)
    runs = collect(listed)
    paths = write_tables(runs, args.main_seed, outputs.paths(args, OUTPUTS),
                         read_report_point(listed))
    print(f"seeds: {runs.seed.nunique()} seeds -> " + ", ".join(map(str, paths.values())))
    print(paths["markdown"].read_text())
    return 0
