"""The model-error map and each family's learning curves: ``figures/model_errors.png``
and ``figures/model_error_curves.png``.

The map: families (rows) by methods (columns), each cell the share of the gap closed at
750 passes (Case 1's budget), mean over seeds, the worst seed under it; the row's best
cell framed. The curves: one panel per family, the gap closed at every verification (the
9 points every 30 passes) against the passes flown, mean over seeds, for every method,
in the colours and line styles of ``figures/baselines.png``, with its marks: on each
method's curve, the median passes after which 80% (circle) and 90% (diamond) of the gap
stay closed to the run's end (the table's columns; none where the median seed never gets
there).
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .. import outputs  # noqa: E402
from ..analysis.model_errors import (BUDGET, FAMILIES, FAMILY_LABELS, METHODS,  # noqa: E402
                                     add_run_arguments, parse_runs, read_run)
from ..analysis.runs import read_metrics  # noqa: E402
from ..cases import OFF_THE_SHELF, gap_closed, method_label  # noqa: E402
from .baselines import COLOURS as METHOD_COLOURS  # noqa: E402
from .baselines import LINES, mark_passes, marks_legend, median_passes  # noqa: E402
from .style import figure_style, save  # noqa: E402

COLOURS = {**METHOD_COLOURS, "sac": "tab:brown", "warm_sac": "peru", "warm_td3": "tab:olive"}
"""The methods' colours of figures/baselines.png; SAC brown, the warm-started agents
lighter."""
FLOOR = -0.5
"""The curves' axis stops here: SAC from scratch starts far below the design (the map
and the table give its values)."""


def read_gap_curves(listed) -> pd.DataFrame:
    """One row per run and verification: family, method, seed, step, gap closed."""
    rows = []
    for seed, family, method, run_dir in listed:
        m = read_metrics(seed, method, run_dir)
        before, optimum = m["before"]["mean_cost"], m["optimum"]["mean_cost"]
        rows += [{"family": family, "method": method, "seed": seed, "step": p["step"],
                  "gap_closed": gap_closed(before, p["mean_cost"], optimum)}
                 for p in m["curve"]]
    return pd.DataFrame(rows)


def map_figure(runs: pd.DataFrame) -> plt.Figure:
    """The families-by-methods map of the module docstring from ``runs.csv``'s rows."""
    families = [f for f in FAMILIES if f in set(runs.family)]
    methods = [m for m in METHODS if m in set(runs.method)]
    column = f"gap_closed_{BUDGET}"
    mean = runs.pivot_table(index="family", columns="method", values=column, aggfunc="mean")
    worst = runs.pivot_table(index="family", columns="method", values=column, aggfunc="min")
    mean, worst = mean.loc[families, methods], worst.loc[families, methods]
    seeds = runs.seed.nunique()
    with figure_style():
        fig, ax = plt.subplots(figsize=(max(11, 1.05 * len(methods)), 1.3 + 0.9 * len(families)),
                               constrained_layout=True)
        image = ax.imshow(mean.to_numpy(float), cmap="viridis", vmin=0.0, vmax=1.0,
                          aspect="auto")
        ax.grid(False)
        for i, family in enumerate(families):
            best = int(np.nanargmax(mean.loc[family].to_numpy(float)))
            for j, method in enumerate(methods):
                value = mean.loc[family, method]
                ax.text(j, i, f"{value:.0%}\nworst {worst.loc[family, method]:.0%}",
                        ha="center", va="center", fontsize=8 if abs(value) < 10 else 6.5,
                        color="black" if value > 0.6 else "white",
                        fontweight="bold" if j == best else "normal")
            ax.add_patch(plt.Rectangle((best - 0.5, i - 0.5), 1, 1, fill=False,
                                       edgecolor="red", lw=2))
        ax.set_xticks(range(len(methods)), [method_label(m) for m in methods], rotation=20,
                      ha="right")
        ax.set_yticks(range(len(families)), [FAMILY_LABELS[f] for f in families])
        fig.colorbar(image, ax=ax, label=f"gap closed at {BUDGET} passes, mean over seeds",
                     format=matplotlib.ticker.PercentFormatter(1.0))
        ax.set_title(f"Share of the gap to the optimum closed in {BUDGET} passes through the "
                     f"actual plant, {seeds} seeds (framed: the family's best on the mean)")
    return fig


def curves_figure(curves: pd.DataFrame, runs: pd.DataFrame) -> plt.Figure:
    """One panel per family: the gap closed against passes, mean over seeds, per method,
    marked at the median passes to 80% and 90% of the gap (from ``runs``, a row per run:
    :func:`~mhd_repro.analysis.model_errors.read_run`)."""
    families = [f for f in FAMILIES if f in set(curves.family)]
    cols = 2
    rows = -(-len(families) // cols)
    seeds = curves.seed.nunique()
    with figure_style():
        fig, axes = plt.subplots(rows, cols, figsize=(10, 3.6 * rows), sharey=True,
                                 squeeze=False, constrained_layout=True)
        for ax, family in zip(axes.flat, families):
            part = curves[curves.family == family]
            medians = median_passes(runs[runs.family == family])
            below = []
            for method in [m for m in METHODS if m in set(part.method)]:
                mean = part[part.method == method].groupby("step").gap_closed.mean()
                ax.plot(mean.index, mean.to_numpy(), color=COLOURS[method],
                        ls=LINES.get(method, "-"), lw=1.3, label=method_label(method))
                mark_passes(ax, mean, medians[method], COLOURS[method])
                if mean.min() < FLOOR:
                    below.append(f"{method_label(method).replace('Stable-Baselines3, ', '')} "
                                 f"leaves the axis: "
                                 f"{mean.iloc[1]:.0%} at {mean.index[1]} passes, "
                                 f"{mean.iloc[-1]:.0%} at {mean.index[-1]}")
            if below:
                ax.text(0.98, 0.03, "\n".join(below), transform=ax.transAxes, ha="right",
                        va="bottom", fontsize=7, color=COLOURS["sac"])
            ax.axvline(BUDGET, color="0.5", lw=0.8)
            ax.axhline(1.0, color="k", lw=0.8, ls=":")
            ax.axhline(0.0, color="tab:red", lw=0.8, ls=":")
            ax.set_title(FAMILY_LABELS[family])
            ax.set_xlabel("passes through the actual plant")
            ax.set_ylabel("gap closed (0: off-line design, 1: optimum)")
            ax.yaxis.set_major_formatter(matplotlib.ticker.PercentFormatter(1.0))
            ax.set_ylim(max(FLOOR, ax.get_ylim()[0]), 1.05)
        for ax in list(axes.flat)[len(families):]:
            ax.set_visible(False)
        handles = axes.flat[0].get_legend_handles_labels()[0] + marks_legend()
        fig.legend(handles=handles, loc="outside lower center", ncol=3, frameon=False,
                   fontsize=7)
        fewer = ", ".join(f"{method_label(m).replace('Stable-Baselines3, ', '')}: {n}"
                          for m in OFF_THE_SHELF
                          if (n := curves[curves.method == m].seed.nunique()))
        fig.suptitle(f"Gap closed against passes per model-error family, mean over {seeds} "
                     f"seeds; grey line: {BUDGET} passes; axis cut at {FLOOR:.0%}"
                     f"{chr(10) + 'seeds flown by the deep-RL agents: ' + fewer if fewer else ''}")
    return fig


OUTPUTS = {"map": "model_errors.png", "curves": "model_error_curves.png"}
"""The stage's outputs: name -> file name under --out-dir."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    outputs.add_arguments(parser, OUTPUTS, None)


def run(args) -> int:
    listed = parse_runs(args)
    runs = pd.DataFrame([read_run(*run) for run in listed])
    paths = outputs.paths(args, OUTPUTS)
    save(map_figure(runs), paths["map"])
    save(curves_figure(read_gap_curves(listed), runs), paths["curves"])
    print(f"model errors: {runs.family.nunique()} families, {runs.method.nunique()} methods, "
          f"{runs.seed.nunique()} seeds -> {paths['map']}, {paths['curves']}")
    return 0
