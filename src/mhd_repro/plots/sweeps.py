"""Sweep figures: exit Mach against seed and against model error, and Figs. 4, 6, 8 with
a band over seeds.

- ``exit_mach_seeds.png``: the exit Mach at the report point after each case, one
  point per seed, at the experiment's model error; mean and +-1 sample standard
  deviation, the off-line "before" of each seed, the paper's values and M_e marked.
- ``exit_mach_model_error.png``: exit Mach (a) and 9-point mean cost J (b) against the
  actual plant's recombination factor beta_actual / beta_nominal: each case's mean over
  seeds with its spread, the off-line design ("before") and the actual plant's optimum.
- ``q_band_<case>.png``: the paper's Figs. 4, 6, 8 over seeds: per sensor, the actual
  average Q of the verification points (solid) and the Q network's average (dashed), mean
  over seeds with the seeds' range shaded.

Every number is read from the on-line runs' results (``metrics.json``,
``verification.csv``), listed and tabled as for the sweep's tables
(:mod:`mhd_repro.analysis.sweeps`: ``--run``, ``collect``); the paper's values come from
:mod:`mhd_repro.cases`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .. import outputs  # noqa: E402
from ..analysis import sweeps  # noqa: E402
from ..cases import CASE_KEYS, PAPER_EXIT_MACH_AFTER, PAPER_EXIT_MACH_BEFORE  # noqa: E402
from .style import (CASE_COLOURS, LABELS, Q_PANEL_SENSORS, SENSOR_COLOURS,  # noqa: E402
                    STAGE_STYLES, case_title, figure_style, save, target_line)

CASE_OFFSETS = {"simultaneous": -1.0, "sequential": 0.0, "bootstrapped": 1.0}
"""Horizontal offset of each case's error bars, in units of 1.5 % of the factor range,
so that they do not hide one another."""


def seed_figure(runs: pd.DataFrame, main_factor: float, exit_mach_target: float
                ) -> plt.Figure:
    """Exit Mach after each case against seed, at the experiment's model error.

    Parameters
    ----------
    runs : DataFrame
        :func:`mhd_repro.analysis.runs.collect`'s table.
    main_factor : float
        The experiment's recombination factor (the paper's values belong to it).
    exit_mach_target : float
        M_e of Eq. 3.
    """
    here = runs[np.isclose(runs["recombination_factor"], main_factor)]
    if here.empty:
        raise ValueError(f"no run at the experiment's recombination factor {main_factor:g}")
    with figure_style():
        fig, axes = plt.subplots(1, len(CASE_KEYS), figsize=(11, 4.4), sharey=True)
        for ax, case in zip(axes, CASE_KEYS):
            rows = here[here["case"] == case].sort_values("seed")
            name, algorithm, _, _ = case_title(case)
            ax.set_title(f"{name}: {algorithm}")
            if rows.empty:
                ax.text(0.5, 0.5, "no runs", transform=ax.transAxes, ha="center")
                continue
            seeds, after = rows["seed"].to_numpy(), rows["after_exit_mach"].to_numpy()
            mean, std = after.mean(), after.std(ddof=1) if len(after) > 1 else 0.0
            span = (seeds.min() - 0.5, seeds.max() + 0.5)
            ax.fill_between(span, mean - std, mean + std, color=CASE_COLOURS[case], alpha=0.15,
                            lw=0, label=r"after: mean $\pm$ 1 sd")
            ax.hlines(mean, *span, color=CASE_COLOURS[case], lw=1.2)
            ax.plot(seeds, after, "o", color=CASE_COLOURS[case], label="after, per seed")
            ax.plot(seeds, rows["before_exit_mach"], "x", color=STAGE_STYLES["before"]["color"],
                    label="before (off-line design)")
            ax.axhline(PAPER_EXIT_MACH_AFTER[case], color=CASE_COLOURS[case], ls="--", lw=1,
                       label=f"paper after ({PAPER_EXIT_MACH_AFTER[case]:.2f})")
            ax.axhline(PAPER_EXIT_MACH_BEFORE, color=STAGE_STYLES["before"]["color"], ls=":",
                       lw=1, label=f"paper before ({PAPER_EXIT_MACH_BEFORE:.2f})")
            target_line(ax, exit_mach_target)
            ax.set_xticks(seeds)
            ax.set_xlim(*span)
            ax.set_xlabel("seed")
            ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2, fontsize=7)
        axes[0].set_ylabel("exit Mach at the report point")
        fig.suptitle(r"Exit Mach over seeds at $\beta_{actual} / \beta_{nominal}$ = "
                     f"{main_factor:g}")
        fig.tight_layout()
    return fig


def _errorbars(ax, table: pd.DataFrame, value: str, offset: float, **style) -> None:
    """Mean over seeds against factor, +-1 sample standard deviation as error bars."""
    stats = table.groupby("recombination_factor")[value].agg(["mean", "std"])
    ax.errorbar(stats.index.to_numpy() + offset, stats["mean"], yerr=stats["std"].fillna(0),
                capsize=3, marker="o", ms=4, **style)


def model_error_figure(runs: pd.DataFrame, main_factor: float, exit_mach_target: float
                       ) -> plt.Figure:
    """Exit Mach and 9-point mean J after each case against the model error.

    Each case is its mean over seeds with +-1 sample standard deviation; "before" is
    the off-line design flown on that actual plant (mean over seeds); the optimum is the
    actual plant's true optimum (one per factor). The paper's values are marked at the
    experiment's model error.
    """
    factors = np.sort(runs["recombination_factor"].unique())
    step = 0.015 * (np.ptp(factors) or 1.0)
    with figure_style():
        fig, (mach_ax, cost_ax) = plt.subplots(1, 2, figsize=(11, 4))
        for ax, value in ((mach_ax, "exit_mach"), (cost_ax, "mean_cost")):
            before = runs.drop_duplicates(["seed", "recombination_factor"])
            _errorbars(ax, before, f"before_{value}", 0.0, ls="--",
                       color=STAGE_STYLES["before"]["color"],
                       label=STAGE_STYLES["before"]["label"])
            optimum = runs.groupby("recombination_factor")[f"optimum_{value}"].mean()
            ax.plot(optimum.index, optimum, color=STAGE_STYLES["optimum"]["color"],
                    ls=STAGE_STYLES["optimum"]["ls"], marker="s", ms=4,
                    label=STAGE_STYLES["optimum"]["label"])
            for case in CASE_KEYS:
                rows = runs[runs["case"] == case]
                if not rows.empty:
                    _errorbars(ax, rows, f"after_{value}", CASE_OFFSETS[case] * step,
                               color=CASE_COLOURS[case], label=f"after {case_title(case)[0]}")
            ax.axvline(main_factor, color="0.7", lw=0.8)
            ax.set_xlabel(r"model error $\beta_{actual} / \beta_{nominal}$")
        for case in CASE_KEYS:
            mach_ax.plot(main_factor, PAPER_EXIT_MACH_AFTER[case], "*", ms=9, mfc="none",
                         color=CASE_COLOURS[case])
        mach_ax.plot(main_factor, PAPER_EXIT_MACH_BEFORE, "*", ms=9, mfc="none",
                     color=STAGE_STYLES["before"]["color"], label="paper (stars)")
        target_line(mach_ax, exit_mach_target)
        mach_ax.set_ylabel("exit Mach at the report point")
        cost_ax.set_ylabel("9-point mean cost J (Eq. 3)")
        mach_ax.set_title("(a) exit Mach; mean $\\pm$ 1 sd over seeds")
        cost_ax.set_title("(b) mean cost over the 9 points of Eq. 20")
        mach_ax.legend(fontsize=7)
        fig.tight_layout()
    return fig


def read_verification(run_dir: str | Path) -> pd.DataFrame:
    """``verification.csv`` of one run; ValueError if a column is missing."""
    path = Path(run_dir) / "verification.csv"
    table = pd.read_csv(path)
    missing = {"step", "sensor", "actual_q", "network_q"} - set(table.columns)
    if missing:
        raise ValueError(f"{path} lacks column(s) {sorted(missing)}")
    return table


def improvement_steps(run_dir: str | Path) -> list[int]:
    """Time steps at which the run improved a controller (from its ``metrics.json``)."""
    metrics = json.loads((Path(run_dir) / "metrics.json").read_text())
    return [int(i["step"]) for i in metrics.get("improvements", [])]


def q_band_figure(case: str, verification: dict[int, pd.DataFrame], improvements: list[int]
                  ) -> plt.Figure:
    """The paper's Fig. 4, 6 or 8 over seeds: average Q per sensor against time step.

    Parameters
    ----------
    case : str
        simultaneous, sequential or bootstrapped.
    verification : dict
        seed -> that run's ``verification.csv``. Only time steps verified in every seed
        are drawn (the schedules are fixed, so normally all).
    improvements : list of int
        Time steps of controller improvements (thin vertical lines).
    """
    if not verification:
        raise ValueError(f"no verification tables for the {case} case")
    name, algorithm, q_fig, _ = case_title(case)
    seeds = sorted(verification)
    with figure_style():
        fig, axes = plt.subplots(1, 4, figsize=(13, 3.4))
        for ax, letter, sensor in zip(axes, "abcd", Q_PANEL_SENSORS[case]):
            for column, ls, label in (("actual_q", "-", "actual"), ("network_q", "--", "network")):
                wide = pd.concat({s: verification[s][verification[s]["sensor"] == sensor]
                                  .set_index("step")[column] for s in seeds}, axis=1).dropna()
                if wide.empty:
                    raise ValueError(f"{case}: no time step verified at sensor {sensor} "
                                     "in every seed")
                steps = wide.index.to_numpy()
                colour = SENSOR_COLOURS[sensor - 1]
                # The actual average Q is that of the policy in force: it holds until the
                # next verification; the network's output moves with every LM step.
                step = "post" if column == "actual_q" else None
                ax.fill_between(steps, wide.min(axis=1), wide.max(axis=1), color=colour,
                                alpha=0.18 if column == "actual_q" else 0.09, lw=0, step=step)
                ax.plot(steps, wide.mean(axis=1), ls=ls, color=colour,
                        drawstyle="steps-post" if step else "default",
                        label=f"{label} (mean of {len(seeds)} seeds)")
            for step in sorted(set(improvements)):
                ax.axvline(step, color="0.8", lw=0.6, zorder=0)
            ax.set_title(f"({letter}) sensor {sensor}")
            ax.set_xlabel(LABELS["step"])
        axes[0].set_ylabel(LABELS["q"])
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{name} ({algorithm}), as the paper's Fig. {q_fig}: seeds "
                     f"{', '.join(map(str, seeds))}; shaded: range over seeds")
        fig.tight_layout()
    return fig


OUTPUTS = {"seeds": "exit_mach_seeds.png", "model_error": "exit_mach_model_error.png",
           **{f"q_band_{case}": f"q_band_{case}.png" for case in CASE_KEYS}}
"""The stage's outputs: name -> file name under --out-dir."""


def write_figures(runs: pd.DataFrame, main_factor: float, exit_mach_target: float,
                  paths: dict[str, Path]) -> list[Path]:
    """All sweep figures from :func:`mhd_repro.analysis.runs.collect`'s table, to ``paths``
    (:data:`OUTPUTS`' names).

    The Q bands read each run's ``verification.csv`` and ``metrics.json`` from its
    ``run_dir``.
    """
    written = [save(seed_figure(runs, main_factor, exit_mach_target), paths["seeds"]),
               save(model_error_figure(runs, main_factor, exit_mach_target),
                    paths["model_error"])]
    here = runs[np.isclose(runs["recombination_factor"], main_factor)]
    for case in CASE_KEYS:
        rows = here[here["case"] == case]
        verification = {int(r.seed): read_verification(r.run_dir) for r in rows.itertuples()}
        steps = [s for r in rows.itertuples() for s in improvement_steps(r.run_dir)]
        written.append(save(q_band_figure(case, verification, steps),
                            paths[f"q_band_{case}"]))
    return written


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sweeps.add_run_arguments(parser)
    outputs.add_arguments(parser, OUTPUTS, "figures/sweeps")


def run(args) -> int:
    if args.main_factor is None:
        raise ValueError("the sweep figures need --main-factor (the experiment's "
                         "recombination factor)")
    runs = sweeps.collect(sweeps.parse_runs(args))
    for path in write_figures(runs, args.main_factor, args.exit_mach_target,
                              outputs.paths(args, OUTPUTS)):
        print(f"sweep figure: {path}")
    return 0
