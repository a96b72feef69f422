"""The baselines against Cases 1-3 at equal passes: ``figures/baselines.png``.

(a) the 9-point mean cost J of Eq. 3 and (b) the exit Mach at the report point, both
from the verification every 30 passes (no exploration, actual plant), against the passes
flown through the actual plant, for the three cases (with the paper's improvement step
and with the exploration band) and the two baselines: the mean over
seeds as a line, the seeds' range shaded; the off-line design's level (mean over seeds)
and the actual plant's optimum as horizontal lines; a vertical line at Case 1's budget,
the passes the baselines flew (750), where the table compares them (Case 2 goes on to
1200, Case 3 to 775). On each method's mean cost in (a), a marker at the median passes
after which 80% (circle) and 90% (diamond) of the gap stay closed to the run's end
(:func:`mhd_repro.analysis.baselines.passes_to`, the table's columns); none where the
median seed never gets there.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import pandas as pd  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from ..analysis.baselines import (LABELS, LEVELS, METHODS, PASSES_TO,  # noqa: E402
                                  lower_median, read_budget, read_run)
from ..analysis.runs import add_run_arguments, parse_runs, read_report_point  # noqa: E402
from ..cases import NEW_STEP, step_of  # noqa: E402
from .learning import design_and_optimum, mean_and_range, panels, read_curves  # noqa: E402
from .style import CASE_COLOURS, figure_style, save, target_line  # noqa: E402

COLOURS = {**CASE_COLOURS, **{key: CASE_COLOURS[case] for key, case in NEW_STEP.items()},
           "model_based": "tab:orange", "spsa": "tab:cyan"}
"""The cases keep their colours of the other figures, with either improvement step; red
is the design's level."""
LINES = {"model_based": "--", "spsa": "--",
         **{key: {"band": "-.", "trust": ":"}[step_of(key)] for key in NEW_STEP}}
"""Baselines dashed, the cases solid with the paper's step, dash-dotted with the band,
dotted with the trust region."""
MARKS = {0.8: "o", 0.9: "D"}
"""Share of the gap -> the marker at a method's median passes to it (of
:data:`~mhd_repro.analysis.baselines.LEVELS`; 50% left out: most methods are there at
their first improvement, where the marks would pile up)."""


def median_passes(runs: pd.DataFrame) -> dict[str, dict[float, float]]:
    """Method -> share of :data:`MARKS` -> the median over seeds of its passes to that
    share (:func:`~mhd_repro.analysis.baselines.lower_median`, ``inf`` for never), from
    a row per run with the table's ``passes_to_*`` columns."""
    columns = dict(zip(LEVELS, PASSES_TO))
    return {method: {level: lower_median(part[columns[level]].to_numpy(float))
                     for level in MARKS}
            for method, part in runs.groupby("method")}


def mark_passes(ax, mean: pd.Series, medians: dict[float, float], colour) -> None:
    """On a method's mean curve (``mean``: value by step), a marker of :data:`MARKS` at
    each median passes that is not never."""
    for level, marker in MARKS.items():
        if math.isfinite(medians[level]):
            ax.plot([medians[level]], [mean.loc[medians[level]]], marker=marker, ms=5,
                    color=colour, mec="k", mew=0.6, ls="none", zorder=3)


def marks_legend() -> list[Line2D]:
    """Legend entries saying what the markers of :func:`mark_passes` are."""
    return [Line2D([], [], marker=marker, color="0.6", mec="k", mew=0.6, ls="none",
                   label=f"median passes to {level:.0%} of the gap, kept to the end")
            for level, marker in MARKS.items()]


def baselines_figure(curves, medians: dict[str, dict[float, float]], exit_mach_target: float,
                     budget: int, report: str) -> plt.Figure:
    """The two-panel figure of the module docstring from :func:`read_curves`' table;
    ``medians``: :func:`median_passes` of the runs; ``budget``: Case 1's passes
    (:func:`mhd_repro.analysis.baselines.read_budget`), ``report`` names the report
    point."""
    seeds = curves.seed.nunique()
    with figure_style():
        fig, axes = plt.subplots(1, 2, figsize=(10, 5.4), constrained_layout=True)
        for ax, value, label in panels(axes, report):
            for method in METHODS:
                mean_and_range(ax, curves[curves.case == method], value, COLOURS[method],
                               f"{LABELS[method]}, mean", ls=LINES.get(method, "-"),
                               alpha=0.05 if method in NEW_STEP else 0.10)
            design_and_optimum(ax, curves, value)
            ax.axvline(budget, color="0.5", lw=0.8)
            ax.set_xlabel("passes through the actual plant (one per time step)")
            ax.set_ylabel(label)
        for method in [m for m in METHODS if m in medians]:
            mean = curves[curves.case == method].groupby("step").mean_cost.mean()
            mark_passes(axes[0], mean, medians[method], COLOURS[method])
        axes[0].text(budget, 1.0, f" {budget} passes (Case 1's budget)",
                     transform=axes[0].get_xaxis_transform(), va="top", fontsize=8,
                     color="0.4")
        target_line(axes[1], exit_mach_target)
        axes[0].set_title(f"(a) 9-point mean cost J over {seeds} seeds (lower is better)")
        axes[1].set_title(f"(b) exit Mach at {report} over {seeds} seeds")
        handles = axes[1].get_legend_handles_labels()[0] + marks_legend()
        fig.legend(handles=handles, loc="outside lower center", ncol=3, frameon=False)
        fig.suptitle("Cases 1-3 and two baselines on the same flight: line, mean over seeds; "
                     "shade, range over seeds")
    return fig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")


def run(args) -> int:
    listed = parse_runs(args, METHODS)
    curves = read_curves(listed)
    budget = read_budget(listed)
    runs = pd.DataFrame([read_run(seed, method, run_dir, budget)
                         for seed, _, method, run_dir in listed])
    save(baselines_figure(curves, median_passes(runs), args.exit_mach_target, budget,
                          read_report_point(listed)), args.out)
    print(f"baselines: {curves.seed.nunique()} seeds, {curves.case.nunique()} methods "
          f"-> {args.out}")
    return 0
