"""The paper's improvement step against ours: ``figures/improvement_step.png``.

One panel per case: the 9-point mean cost J of Eq. 3 from the verification every 30
passes (no exploration, actual plant) against the passes flown, with the paper's step
(solid), with the exploration band (dash-dotted) and with the trust region (long dashes,
in black: it is the one that follows the evidence; the optimum is black dotted): the mean over seeds as a line, the
seeds' range shaded; the model-based redesign's mean (orange, dashed) over its 750
passes as the yardstick; the off-line design's level and the actual plant's optimum
(means over seeds) as horizontal lines.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

from ..analysis.improvement_step import METHODS, OURS, REFERENCE  # noqa: E402
from ..analysis.runs import add_run_arguments, parse_runs  # noqa: E402
from ..cases import CASE_KEYS, method_label  # noqa: E402
from .baselines import COLOURS  # noqa: E402
from .learning import design_and_optimum, mean_and_range, read_curves  # noqa: E402
from .style import case_title, figure_style, save  # noqa: E402


def improvement_step_figure(curves) -> plt.Figure:
    """The three-panel figure of the module docstring from :func:`read_curves`' table."""
    seeds = curves.seed.nunique()
    reference = curves[curves.case == REFERENCE]
    with figure_style():
        fig, axes = plt.subplots(1, 3, figsize=(13, 4.6), sharey=True,
                                 constrained_layout=True)
        for ax, case in zip(axes, CASE_KEYS):
            name, algorithm, *_ = case_title(case)
            band, trust = OURS[case]
            own = curves[curves.case.isin([case, *OURS[case], REFERENCE])]
            mean_and_range(ax, curves[curves.case == case], "mean_cost", COLOURS[case],
                           "paper's step (Eqs. 11-12), mean")
            mean_and_range(ax, curves[curves.case == band], "mean_cost",
                           COLOURS[case], "exploration band, mean", ls="-.", alpha=0.08)
            mean_and_range(ax, curves[curves.case == trust], "mean_cost",
                           "k", "trust region, mean", ls=(0, (6, 2)), alpha=0.06)
            mean_and_range(ax, reference, "mean_cost", COLOURS[REFERENCE],
                           f"{method_label(REFERENCE)}, mean", ls="--", alpha=0.0)
            design_and_optimum(ax, own, "mean_cost")
            ax.set_title(f"{name} ({algorithm})")
            ax.set_xlabel("passes through the actual plant")
            ax.legend(fontsize=7, loc="upper right")
        axes[0].set_ylabel("9-point mean cost J (Eq. 3), lower is better")
        fig.suptitle(f"The paper's improvement step against the band and the trust region, same "
                     f"flights, {seeds} seeds: line, mean; shade, range over seeds")
    return fig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")


def run(args) -> int:
    listed = parse_runs(args, METHODS)
    curves = read_curves(listed)
    save(improvement_step_figure(curves), args.out)
    print(f"improvement step: {curves.seed.nunique()} seeds, {curves.case.nunique()} "
          f"methods -> {args.out}")
    return 0
