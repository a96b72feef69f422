"""The paper's tables from saved results: Table I (cost weights) and the results table.

Both are written as CSV (for machines: ``results/tables/*.csv``) and as Markdown (for the
pages: ``results/tables/*.md``). Every number comes from the config or from the on-line
stage's ``metrics.json``; the paper's own values come from :mod:`mhd_repro.cases`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

from .. import outputs
from ..cases import (CASE_KEYS, CASES, PAPER_EXIT_MACH_AFTER, PAPER_EXIT_MACH_BEFORE,
                     PAPER_TABLE_I)
from ..config import Config, load_config
from .markdown import to_markdown
from .runs import report_point

CONFIG_SECTIONS = ("cost",)
"""The config sections this stage reads; its rule tracks exactly these as params."""

WEIGHT_MEANING = {
    "p1": "exit-Mach error (M(x_f) - M_e)^2",
    "q1": "integral of (Q_beta - P_el)/(rho v): beam power spent minus power extracted, "
          "per unit mass flow",
    "r1": "integral of I_b^2: beam current",
    "r2": "(L - x_choke)/L, only if the flow chokes",
}
"""What each weight multiplies in Eq. 3 (the spec's reading of it)."""


def table_i(config: Config) -> pd.DataFrame:
    """Table I: the cost weights the run used, beside the paper's.

    Returns
    -------
    DataFrame
        Columns ``weight``, ``term``, ``value`` (from the config), ``paper``.
    """
    rows = [{"weight": name, "term": WEIGHT_MEANING[name],
             "value": getattr(config.cost, name), "paper": PAPER_TABLE_I[name]}
            for name in PAPER_TABLE_I]
    return pd.DataFrame(rows)


def results_table(metrics: dict[str, dict], optimum: dict) -> pd.DataFrame:
    """The results table: exit Mach at the report point and 9-point cost, per stage.

    Parameters
    ----------
    metrics : dict
        Case name -> that case's on-line ``metrics.json`` (all three cases). Their
        ``before`` entries are the same off-line design on the actual plant.
    optimum : dict
        ``optimum.json`` of the optimum stage (the actual plant's optimum at the 9 points).

    Returns
    -------
    DataFrame
        One row for the off-line design (before), one per case (after), one for the
        actual plant's optimum. Columns: ``stage``, ``steps``, ``exit_mach`` at the report
        point, ``paper`` (its Sec. VI value), ``difference`` (ours - paper),
        ``exit_mach_min``, ``exit_mach_max`` (over the 9 points of Eq. 20), ``mean_cost``
        (9-point mean J),
        ``gap_closed`` ((J_before - J_after) / (J_before - J_opt)).
    """
    missing = [c for c in CASE_KEYS if c not in metrics]
    if missing:
        raise ValueError(f"results table: no metrics for case(s) {missing}")
    first = metrics[CASE_KEYS[0]]
    before = first["before"]
    for case in CASE_KEYS[1:]:
        other = metrics[case]["before"]
        # One design, one plant: the cases must start from the same point.
        if abs(other["report_exit_mach"] - before["report_exit_mach"]) > 1e-9:
            raise ValueError(f"case {case} starts from exit Mach {other['report_exit_mach']} "
                             f"but {CASE_KEYS[0]} from {before['report_exit_mach']}")
    opt = optimum["plants"]["actual"]
    if abs(first["optimum"]["mean_cost"] - opt["mean_cost"]) > 1e-9:
        raise ValueError("the on-line metrics were computed against another optimum.json "
                         f"(mean cost {first['optimum']['mean_cost']} vs {opt['mean_cost']})")
    rows = [{"stage": "off-line design (before)", "steps": 0,
             "exit_mach": before["report_exit_mach"], "paper": PAPER_EXIT_MACH_BEFORE,
             "exit_mach_min": min(before["exit_mach"]), "exit_mach_max": max(before["exit_mach"]),
             "mean_cost": before["mean_cost"], "gap_closed": 0.0}]
    for case in CASE_KEYS:
        m = metrics[case]
        rows.append({"stage": CASES[case].label, "steps": m["steps"],
                     "exit_mach": m["after"]["report_exit_mach"],
                     "paper": PAPER_EXIT_MACH_AFTER[case],
                     "exit_mach_min": min(m["after"]["exit_mach"]),
                     "exit_mach_max": max(m["after"]["exit_mach"]),
                     "mean_cost": m["after"]["mean_cost"],
                     "gap_closed": m["gap_closed"]})      # online/stage.py's gap_closed
    report = first["report_point"]
    at_report = [p for p in opt["points"] if p["altitude_km"] == report["altitude_km"]
                 and p["mach"] == report["mach"]]
    rows.append({"stage": "optimum of the actual plant", "steps": None,
                 "exit_mach": at_report[0]["exit_mach"], "paper": None,
                 "exit_mach_min": opt["exit_mach_range"][0],
                 "exit_mach_max": opt["exit_mach_range"][1],
                 "mean_cost": opt["mean_cost"], "gap_closed": 1.0})
    table = pd.DataFrame(rows)
    table["steps"] = table["steps"].astype("Int64")   # integers, with a gap for the optimum
    table["difference"] = table["exit_mach"] - table["paper"]
    return table[["stage", "steps", "exit_mach", "paper", "difference", "exit_mach_min",
                  "exit_mach_max", "mean_cost", "gap_closed"]]


# --- writing ----------------------------------------------------------------------------
TABLE_I_COLUMNS = {"weight": ("weight", "{}"), "term": ("multiplies, in Eq. 3", "{}"),
                   "value": ("this run (config)", "{:g}"), "paper": ("paper (Table I)", "{:g}")}
"""Markdown header and format of each column of Table I."""


def results_columns(report: str) -> dict[str, tuple[str, str]]:
    """Markdown header and format of each column of the results table; ``report`` names
    the report point (:func:`mhd_repro.analysis.runs.report_point`)."""
    return {"stage": ("controllers", "{}"), "steps": ("time steps", "{:d}"),
            "exit_mach": (f"exit Mach at {report}", "{:.3f}"),
            "paper": ("paper (Sec. VI)", "{:.2f}"), "difference": ("difference", "{:+.3f}"),
            "exit_mach_9_points": ("exit Mach, 9 points", "{}"),
            "mean_cost": ("9-point mean J", "{:.3f}"),
            "gap_closed": ("gap to optimum closed", "{:.0%}")}


OUTPUTS = {"table_i_csv": "table1_cost_weights.csv", "table_i_md": "table1_cost_weights.md",
           "results_csv": "results.csv", "results_md": "results.md"}
"""The stage's outputs: name -> file name under --out-dir."""


def write_tables(config: Config, metrics: dict[str, dict], optimum: dict,
                 paths: dict[str, Path]) -> dict[str, Path]:
    """Write ``table1_cost_weights`` and ``results`` as CSV and Markdown to ``paths``
    (:data:`OUTPUTS`' names); returns the Markdown files."""
    results = results_table(metrics, optimum)
    shown = results.assign(exit_mach_9_points=[
        None if pd.isna(lo) else f"{lo:.3f}-{hi:.3f}"
        for lo, hi in zip(results["exit_mach_min"], results["exit_mach_max"])])
    written = {}
    for name, table, markdown in [
            ("table_i", table_i(config), to_markdown(table_i(config), TABLE_I_COLUMNS)),
            ("results", results, to_markdown(
                shown, results_columns(report_point(metrics.values()))))]:
        table.to_csv(paths[f"{name}_csv"], index=False)
        paths[f"{name}_md"].write_text(markdown)
        written[name] = paths[f"{name}_md"]
    return written


# --- CLI --------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mhd-repro tables``."""
    for case in CASE_KEYS:
        parser.add_argument(f"--{case}", type=Path, required=True, metavar="JSON",
                            help=f"results/online/{case}/metrics.json")
    parser.add_argument("--optimum", type=Path, required=True, metavar="JSON",
                        help="results/offline/optimum.json")
    outputs.add_arguments(parser, OUTPUTS, "results/tables")


def run(args) -> int:
    config = load_config(args.config, args.overrides)
    metrics = {case: json.loads(getattr(args, case).read_text()) for case in CASE_KEYS}
    optimum = json.loads(args.optimum.read_text())
    for path in write_tables(config, metrics, optimum, outputs.paths(args, OUTPUTS)).values():
        print(f"tables: wrote {path} (and .csv)")
    return 0
