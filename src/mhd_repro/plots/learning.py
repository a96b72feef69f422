"""Learning curves over the config's seeds: what on-line learning buys, step by step.

``learning_curves.png``: (a) the 9-point mean cost J of Eq. 3 and (b) the exit Mach at
the report point, both from the verification every 30 time steps (no exploration, actual
plant), against the time step, for the three cases: the mean over seeds as a line, the
seeds' range shaded; the off-line design's level ("before", mean over seeds) and the
actual plant's optimum as horizontal lines, the paper's values and M_e marked in (b).
Read from each run's ``metrics.json`` (``curve``, ``before``, ``optimum``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..analysis.runs import (Listed, add_run_arguments, parse_runs,  # noqa: E402
                             read_metrics, read_report_point)
from ..cases import CASE_KEYS, PAPER_EXIT_MACH_AFTER, PAPER_EXIT_MACH_BEFORE  # noqa: E402
from .style import (CASE_COLOURS, LABELS, STAGE_STYLES, case_title,  # noqa: E402
                    figure_style, save, target_line)


def read_curves(runs: list[Listed]) -> pd.DataFrame:
    """Long table of every run's learning curve: case, seed, step, mean_cost,
    report_exit_mach, and the run's before/optimum levels."""
    rows = []
    for seed, _factor, case, run_dir in runs:
        metrics = read_metrics(seed, case, run_dir)
        if not metrics.get("curve"):
            raise ValueError(f"{run_dir}/metrics.json has no learning curve ('curve')")
        for point in metrics["curve"]:
            rows.append({"case": case, "seed": int(seed), **point,
                         "before_mean_cost": metrics["before"]["mean_cost"],
                         "before_exit_mach": metrics["before"]["report_exit_mach"],
                         "optimum_mean_cost": metrics["optimum"]["mean_cost"],
                         "optimum_exit_mach": metrics["optimum"]["report_exit_mach"]})
    return pd.DataFrame(rows)


def mean_and_range(ax, part: pd.DataFrame, value: str, colour, label: str, ls: str = "-",
                   alpha: float = 0.15) -> None:
    """One method's curve of ``value`` against the step: the mean over seeds as a line,
    the seeds' range shaded. The policy in force holds until the next verification, so
    steps, not slopes. Nothing if ``part`` is empty."""
    if part.empty:
        return
    by_step = part.groupby("step")[value]
    steps = np.array(sorted(part.step.unique()))
    ax.plot(steps, by_step.mean().loc[steps], color=colour, ls=ls, drawstyle="steps-post",
            label=label)
    ax.fill_between(steps, by_step.min().loc[steps], by_step.max().loc[steps], color=colour,
                    alpha=alpha, lw=0, step="post")


def panels(axes, report: str) -> tuple[tuple, tuple]:
    """(axis, curve column, y label) of the two panels of a figure over passes: (a) the
    9-point mean cost J, (b) the exit Mach at the report point, named ``report``."""
    return ((axes[0], "mean_cost", "9-point mean cost J (Eq. 3)"),
            (axes[1], "report_exit_mach", f"exit Mach at {report}"))


def design_and_optimum(ax, curves: pd.DataFrame, value: str) -> None:
    """The off-line design's level (mean over seeds) and the optimum's, as lines."""
    level = value.replace("report_", "")
    ax.axhline(curves[f"before_{level}"].mean(), **{**STAGE_STYLES["before"],
               "label": "off-line design (before), mean"})
    ax.axhline(curves[f"optimum_{level}"].mean(), **STAGE_STYLES["optimum"])


def learning_figure(curves: pd.DataFrame, exit_mach_target: float, report: str
                    ) -> plt.Figure:
    """The two-panel learning-curve figure (see the module docstring); ``report`` names
    the report point (:func:`mhd_repro.analysis.runs.report_point`)."""
    seeds = curves.seed.nunique()
    with figure_style():
        fig, axes = plt.subplots(1, 2, figsize=(10, 4.6), constrained_layout=True)
        for ax, value, label in panels(axes, report):
            for case in CASE_KEYS:
                name, algorithm, *_ = case_title(case)
                mean_and_range(ax, curves[curves.case == case], value, CASE_COLOURS[case],
                               f"{name} ({algorithm}), mean", alpha=0.15)
            design_and_optimum(ax, curves, value)
            ax.set_xlabel(LABELS["step"])
            ax.set_ylabel(label)
        ax = axes[1]
        ax.plot([0], [PAPER_EXIT_MACH_BEFORE], "k^", ms=6, label="paper, before")
        for case in CASE_KEYS:
            end = curves[curves.case == case].step.max()
            ax.plot([end], [PAPER_EXIT_MACH_AFTER[case]], "v", color=CASE_COLOURS[case],
                    mec="k", ms=7)
        ax.plot([], [], "v", color="0.7", mec="k", label="paper, after (at the case's end)")
        target_line(ax, exit_mach_target)
        axes[0].set_title(f"(a) 9-point mean cost J over {seeds} seeds")
        axes[1].set_title(f"(b) exit Mach at {report} over {seeds} seeds")
        handles, labels = axes[1].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncol=3, frameon=False)
        fig.suptitle("On-line learning from the off-line design: line, mean over seeds; "
                     "band, range over seeds")
    return fig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")


def run(args) -> int:
    listed = parse_runs(args)
    curves = read_curves(listed)
    save(learning_figure(curves, args.exit_mach_target, read_report_point(listed)), args.out)
    print(f"learning curves: {curves.seed.nunique()} seeds -> {args.out}")
    return 0
