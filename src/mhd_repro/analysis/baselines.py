"""The baselines against Cases 1-3 at equal passes through the actual plant, over seeds.

Every run's learning curve (the verification on the 9 points every 30 passes, no
exploration) gives, at 150, 300 and 750 passes, the share of the gap between the
off-line design and the actual plant's optimum closed, (J_before - J) / (J_before - J_opt)
of the 9-point mean cost J, and the exit Mach at the report point after the budget: the
passes the baselines flew, Case 1's 750 (config ``baselines.passes``). Case 2 flies 1200
passes and Case 3 775: they are read at the budget, mid-run for Case 2. The three cases
flown with the exploration band (``simultaneous_band``, ...: the new improvement step of
``online/common.py``) are rows of their own beside the paper's.

Outputs: ``runs.csv`` (one row per method and seed), ``baselines.csv`` (long: method,
metric, seeds, mean, sd, min, max) and ``baselines.md`` (the README's table, mean +- sd).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from .. import outputs
from ..cases import BASELINES, CASE_KEYS, NEW_STEP, gap_closed, method_label
from .markdown import to_markdown
from .runs import Listed, add_run_arguments, parse_runs, read_metrics, read_report_point

PASSES = (150, 300, 750)
"""Passes at which the gap closed is compared."""
METHODS = CASE_KEYS + tuple(NEW_STEP) + tuple(BASELINES)
"""The rows, in order: Cases 1-3 (the paper's step), the same with the exploration band
(``online.improvement.rule``), the baselines."""
LABELS = {method: method_label(method) for method in METHODS}
"""Method -> its row name (:func:`mhd_repro.cases.method_label`)."""


def read_budget(runs: list[Listed]) -> int:
    """The passes the baselines flew (the ``steps`` of their ``metrics.json``), at which
    the exit Mach is compared; ValueError if the list has no baseline run or they flew
    different numbers of passes."""
    steps = {int(read_metrics(seed, method, run_dir)["steps"])
             for seed, _, method, run_dir in runs if method in BASELINES}
    if len(steps) != 1:
        raise ValueError("the baseline runs must all fly the same passes (the budget), "
                         f"they flew {sorted(steps) or 'none: no baseline run'}")
    return steps.pop()


def at(curve: list[dict], passes: int, key: str, where: Path) -> float:
    """The learning curve's ``key`` at ``passes`` (ValueError if the run never got there)."""
    for point in curve:
        if point["step"] == passes:
            return float(point[key])
    raise ValueError(f"{where}: the learning curve has no point at {passes} passes")


def read_run(seed: int, method: str, run_dir: Path, budget: int) -> dict:
    """One row of ``runs.csv``; ``budget``: the passes after which the exit Mach is read."""
    return run_row(read_metrics(seed, method, run_dir), seed, method, run_dir, budget)


def run_row(m: dict, seed: int, method: str, run_dir: Path, budget: int) -> dict:
    """:func:`read_run`'s row of a run's metrics ``m`` (read and checked by the caller)."""
    before, optimum = m["before"]["mean_cost"], m["optimum"]["mean_cost"]
    row = {"method": method, "seed": seed, "passes": int(m["steps"]),
           "before_mean_cost": before, "optimum_mean_cost": optimum}
    for n in PASSES:
        row[f"gap_closed_{n}"] = gap_closed(before, at(m["curve"], n, "mean_cost", run_dir),
                                            optimum)
    row[f"exit_mach_{budget}"] = at(m["curve"], budget, "report_exit_mach", run_dir)
    return row


def summarise(runs: pd.DataFrame, budget: int) -> pd.DataFrame:
    """Long table: method, metric, seeds, mean, sd (sample), min, max."""
    return over_seeds(runs, METHODS, [f"gap_closed_{n}" for n in PASSES]
                      + [f"exit_mach_{budget}"])


def over_seeds(runs: pd.DataFrame, methods, metrics) -> pd.DataFrame:
    """Long table of ``runs`` (a row per method and seed): method, metric, seeds, mean,
    sd (sample), min, max, for the ``methods`` the runs have, in that order. A metric a
    method does not have (all NaN, e.g. a baseline's improvements) has no row."""
    rows = []
    for method in [m for m in methods if m in set(runs.method)]:
        part = runs[runs.method == method]
        for metric in metrics:
            v = part[metric].to_numpy(float)
            if np.isnan(v).all():
                continue
            rows.append({"method": method, "metric": metric, "seeds": len(v),
                         "mean": v.mean(), "sd": v.std(ddof=1) if len(v) > 1 else np.nan,
                         "min": v.min(), "max": v.max()})
    return pd.DataFrame(rows)


def readme_table(summary: pd.DataFrame, budget: int, report: str) -> str:
    """``baselines.md``: one row per method, mean ± sd over seeds; ``report`` names the
    report point."""
    wide = []
    for method, part in summary.groupby("method", sort=False):
        row = {"method": LABELS[method], "seeds": int(part.seeds.iloc[0])}
        for _, r in part.iterrows():
            pct = r.metric.startswith("gap")
            row[r.metric] = (f"{r['mean']:.0%} ± {r.sd:.0%}" if pct
                             else f"{r['mean']:.3f} ± {r.sd:.3f}")
        wide.append(row)
    columns = {"method": ("method", "{}"), "seeds": ("seeds", "{}"),
               **{f"gap_closed_{n}": (f"gap closed at {n} passes", "{}") for n in PASSES},
               f"exit_mach_{budget}": (f"exit Mach at {report} after {budget} passes", "{}")}
    return to_markdown(pd.DataFrame(wide), columns)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    outputs.add_arguments(parser, OUTPUTS, None)


OUTPUTS = {"runs": "runs.csv", "csv": "baselines.csv", "markdown": "baselines.md"}
"""The stage's outputs: name -> file name under --out-dir."""


def run(args) -> int:
    listed = parse_runs(args, METHODS)
    budget = read_budget(listed)
    runs = pd.DataFrame([read_run(seed, method, run_dir, budget)
                         for seed, _, method, run_dir in listed])
    summary = summarise(runs, budget)
    paths = outputs.paths(args, OUTPUTS)
    runs.to_csv(paths["runs"], index=False)
    summary.to_csv(paths["csv"], index=False)
    table = readme_table(summary, budget, read_report_point(listed))
    paths["markdown"].write_text(table)
    print(table)
    return 0
