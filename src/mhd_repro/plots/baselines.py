"""The baselines against Cases 1-3 at equal passes: ``figures/baselines.png``.

(a) the 9-point mean cost J of Eq. 3 and (b) the exit Mach at the report point, both
from the verification every 30 passes (no exploration, actual plant), against the passes
flown through the actual plant, for the three cases (with the paper's improvement step
and with the exploration band) and the two baselines: the mean over
seeds as a line, the seeds' range shaded; the off-line design's level (mean over seeds)
and the actual plant's optimum as horizontal lines; a vertical line at Case 1's budget,
the passes the baselines flew (750), where the table compares them (Case 2 goes on to
1200, Case 3 to 775).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

from ..analysis.baselines import LABELS, METHODS, read_budget  # noqa: E402
from ..analysis.runs import add_run_arguments, parse_runs, read_report_point  # noqa: E402
from ..cases import NEW_STEP  # noqa: E402
from .learning import design_and_optimum, mean_and_range, panels, read_curves  # noqa: E402
from .style import CASE_COLOURS, figure_style, save, target_line  # noqa: E402

COLOURS = {**CASE_COLOURS, **{key: CASE_COLOURS[case] for key, case in NEW_STEP.items()},
           "model_based": "tab:orange", "spsa": "tab:cyan"}
"""The cases keep their colours of the other figures, with either improvement step; red
is the design's level."""
LINES = {"model_based": "--", "spsa": "--", **{key: "-." for key in NEW_STEP}}
"""Baselines dashed, the cases solid with the paper's step, dash-dotted with the band."""


def baselines_figure(curves, exit_mach_target: float, budget: int, report: str
                     ) -> plt.Figure:
    """The two-panel figure of the module docstring from :func:`read_curves`' table;
    ``budget``: Case 1's passes (:func:`mhd_repro.analysis.baselines.read_budget`),
    ``report`` names the report point."""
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
        axes[0].text(budget, 1.0, f" {budget} passes (Case 1's budget)",
                     transform=axes[0].get_xaxis_transform(), va="top", fontsize=8,
                     color="0.4")
        target_line(axes[1], exit_mach_target)
        axes[0].set_title(f"(a) 9-point mean cost J over {seeds} seeds (lower is better)")
        axes[1].set_title(f"(b) exit Mach at {report} over {seeds} seeds")
        handles, labels = axes[1].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncol=3, frameon=False)
        fig.suptitle("Cases 1-3 and two baselines on the same flight: line, mean over seeds; "
                     "shade, range over seeds")
    return fig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")


def run(args) -> int:
    listed = parse_runs(args, METHODS)
    curves = read_curves(listed)
    save(baselines_figure(curves, args.exit_mach_target, read_budget(listed),
                          read_report_point(listed)), args.out)
    print(f"baselines: {curves.seed.nunique()} seeds, {curves.case.nunique()} methods "
          f"-> {args.out}")
    return 0
