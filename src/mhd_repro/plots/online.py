"""Figures of the on-line cases, from saved results only (the paper's Figs. 4-9).

- :func:`q_figure` (Figs. 4, 6, 8): per sensor, the actual average Q over the 9
  verification points (solid) and the Q network's average (dashed) against the time
  step, with the improvement steps marked.
- :func:`profile_figure` (Figs. 5, 7, 9): Mach number and beam current along the channel at
  the report point before and after the case, with the actual plant's optimum.

The command ``mhd-repro plot-online`` writes either from ``results/online/<case>/``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..config import load_config
from .channel import profile_panels
from .style import (
    LABELS,
    Q_PANEL_SENSORS,
    SENSOR_COLOURS,
    SENSORS,
    STAGE_STYLES,
    case_title,
    figure_style,
    plt,
    save,
)

CONFIG_SECTIONS = ("cost",)
"""The config sections this stage reads; its rule tracks exactly these as params."""

VERIFICATION_COLUMNS = ("step", "sensor", "actual_q", "network_q")


def improved_sensors(improvement: dict) -> list[int]:
    """The sensors whose controller an improvement changed (``metrics.json`` entry)."""
    return sorted({int(u["sensor"]) for u in improvement["updates"]})


def _mark_improvements(ax, improvements: list[dict], sensor: int, label_top: bool) -> None:
    # Every improvement changes the flow seen downstream, so each panel shows all of them;
    # the panel's own sensor's improvements are drawn solid, the others dotted.
    for imp in improvements:
        sensors = improved_sensors(imp)
        own = sensor in sensors
        colour = SENSOR_COLOURS[sensors[0] - 1] if len(sensors) == 1 else "0.35"
        ax.axvline(imp["step"], color=colour, lw=1.1 if own else 0.8,
                   ls="-" if own else ":", alpha=0.8 if own else 0.6, zorder=0)
        if label_top:
            text = "all" if len(sensors) == len(SENSORS) else ",".join(map(str, sensors))
            ax.annotate(text, (imp["step"], 1.0), xycoords=("data", "axes fraction"),
                        xytext=(0, 2), textcoords="offset points", ha="center", va="bottom",
                        fontsize=7, color=colour)


def policy_steps(steps: np.ndarray, values: np.ndarray, improvement_steps: list[int]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The actual average Q as the piecewise-constant curve it is.

    The verification passes are deterministic (no exploration) and the policy changes only
    at improvements, so the actual average Q holds its value from one improvement to the
    next. A verification at the step of an improvement sees the improved policy (it runs
    at the start of that step). Joining the verification points with straight lines would
    show the change before the improvement that caused it.

    Parameters
    ----------
    steps, values : ndarray, shape (n,)
        Verification steps (increasing) and the actual average Q there.
    improvement_steps : list of int
        Time steps at which controllers were improved.

    Returns
    -------
    x, y : ndarray
        Vertices of the step curve: flat between improvements, vertical at each.
    """
    breaks = np.array(sorted(improvement_steps), dtype=float)
    segment = np.searchsorted(breaks, steps, side="right")   # index of the policy in force
    x, y = [], []
    for k in np.unique(segment):
        mine = segment == k
        start = breaks[k - 1] if k > 0 else steps[mine][0]
        stop = breaks[k] if k < breaks.size else steps[mine][-1]
        x += [start, stop]
        y += [values[mine][0]] * 2
    return np.array(x), np.array(y)


def q_figure(metrics: dict, verification: pd.DataFrame) -> Figure:
    """The 4-panel average-Q figure of one case (Fig. 4, 6 or 8).

    Parameters
    ----------
    metrics : dict
        The case's ``metrics.json`` (``case``, ``steps``, ``improvements``).
    verification : DataFrame
        ``verification.csv``: columns ``step``, ``sensor`` (1-4), ``actual_q`` (mean over
        the verification points of the actual cost-to-go from that sensor, Eq. 19) and
        ``network_q`` (the Q network's mean for the same states and controls).

    Returns
    -------
    Figure
        Write it with :func:`~mhd_repro.plots.style.save`.
    """
    missing = [c for c in VERIFICATION_COLUMNS if c not in verification.columns]
    if missing:
        raise ValueError(f"verification table lacks column(s) {missing}")
    name, algorithm, q_fig, _ = case_title(metrics["case"])
    improvements = metrics["improvements"]
    with figure_style():
        fig, axes = plt.subplots(2, 2, figsize=(10, 6.6), sharex=True)
        for ax, letter, sensor in zip(axes.flat, "abcd", Q_PANEL_SENSORS[metrics["case"]]):
            rows = verification[verification["sensor"] == sensor].sort_values("step")
            if rows.empty:
                raise ValueError(f"verification table has no rows for sensor {sensor}")
            _mark_improvements(ax, improvements, sensor, label_top=True)
            steps, values = policy_steps(rows["step"].to_numpy(), rows["actual_q"].to_numpy(),
                                         [imp["step"] for imp in improvements])
            ax.plot(steps, values, "-", color="k", label="actual average Q")
            ax.plot(rows["step"], rows["actual_q"], "o", ms=2.5, color="k")
            ax.plot(rows["step"], rows["network_q"], "--s", ms=2.5, color="tab:purple",
                    label="network average Q")
            ax.set_title(f"({letter}) sensor {sensor}", loc="left", pad=12)
            ax.set_ylabel(LABELS["q"])
            ax.set_xlim(0, metrics["steps"])
        for ax in axes[1]:
            ax.set_xlabel(LABELS["step"])
        handles, labels = axes.flat[0].get_legend_handles_labels()
        handles[0] = Line2D([], [], color="k", marker="o", ms=2.5)
        handles.append(Line2D([], [], color="0.35", ls="-", lw=1.1))
        labels.append("improvement (number on top: sensor(s) improved; "
                      "solid where this panel's sensor was improved)")
        fig.legend(handles, labels, loc="lower center", ncol=3, frameon=False)
        fig.suptitle(f"{name} ({algorithm}), {metrics['steps']} time steps: "
                     f"average Q at the verification points (paper's Fig. {q_fig})")
        fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


def profile_figure(metrics: dict, exit_mach_target: float | None = None) -> Figure:
    """Mach and beam current along the channel at the report point (Fig. 5, 7 or 9).

    Parameters
    ----------
    metrics : dict
        The case's ``metrics.json``; reads ``report_point`` (``altitude_km``, ``mach``,
        ``profiles`` ``before``, ``after``, ``optimum``).
    exit_mach_target : float, optional
        M_e of Eq. 3 (config ``cost.exit_mach_target``), drawn as a reference.

    Returns
    -------
    Figure
    """
    name, algorithm, _, profile_fig = case_title(metrics["case"])
    rp = metrics["report_point"]
    profiles = {stage: rp["profiles"][stage] for stage in ("before", "after", "optimum")}
    with figure_style():
        fig, axes = plt.subplots(1, 2, figsize=(11, 4.8))
        handles = profile_panels(axes, profiles, STAGE_STYLES, exit_mach_target)
        axes[0].set_title("(a) Mach number", loc="left", pad=14)
        axes[1].set_title("(b) e-beam current (constant over each of the 100 groups)",
                          loc="left", pad=14)
        fig.legend(handles=handles, loc="lower center", ncol=2, frameon=False)
        fig.suptitle(f"{name} ({algorithm}): actual plant at {rp['altitude_km']:g} km, "
                     f"flight Mach {rp['mach']:g}, before and after {metrics['steps']} "
                     f"time steps (paper's Fig. {profile_fig})")
        fig.tight_layout(rect=(0, 0.1, 1, 1))
    return fig


# --- CLI --------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mhd-repro plot-online``."""
    parser.add_argument("figure", choices=["q", "profiles"],
                        help="q: average Q per sensor (Figs. 4, 6, 8); profiles: Mach and "
                             "current along the channel (Figs. 5, 7, 9)")
    parser.add_argument("--metrics", type=Path, required=True, metavar="JSON",
                        help="results/online/<case>/metrics.json")
    parser.add_argument("--verification", type=Path, default=None, metavar="CSV",
                        help="results/online/<case>/verification.csv (figure q)")
    parser.add_argument("--out", type=Path, required=True, metavar="PNG")


def run(args) -> int:
    metrics = json.loads(args.metrics.read_text())
    if args.figure == "q":
        if args.verification is None:
            raise ValueError("figure q needs --verification")
        fig = q_figure(metrics, pd.read_csv(args.verification))
    else:
        target = load_config(args.config, args.overrides).cost.exit_mach_target
        fig = profile_figure(metrics, exit_mach_target=target)
    save(fig, args.out)
    print(f"plot-online: wrote {args.out}")
    return 0
