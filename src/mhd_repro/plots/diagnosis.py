"""What each policy improvement does at the 9 points: ``figures/improvement_diagnosis.png``.

Top row, one panel per case, every improved controller at every point its pass reached,
over all seeds: the change of the cost-to-go the Q network predicted (x) against the
change on the actual plant with that controller alone changed (y); lower is better, so
points above zero on the left of zero are predicted gains that were losses. Colour:
altitude; marker: sensor. The fourth panel: the 9-point mean cost change each
improvement made, mean over seeds with the seeds' range.

Bottom row, for the Case 1 seed whose predicted gains lost the most on the plant: per
improvement and sensor (rows) and point (columns), the RMS change of log alpha, the Q
network's error before the step (Q - actual cost-to-go) and the actual change; and, over
all cases and seeds, the share of predicted gains lost on the plant against the size of
the step, with the exploration's reach marked (the actions the Q networks were fitted on).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from ..analysis.diagnosis import by_improvement, gains_and_losses, read_rows  # noqa: E402
from ..cases import CASE_KEYS, CASES  # noqa: E402
from .style import CASE_COLOURS, figure_style, save  # noqa: E402

MARKERS = {1: "o", 2: "s", 3: "^", 4: "D"}
"""Sensor -> marker."""
ALTITUDE_COLOURS = ("tab:blue", "tab:green", "tab:red", "tab:purple", "tab:brown")
"""The verification altitudes, lowest first."""
STEP_BINS = (0.0, 0.1, 0.2, 0.3, 0.5, 5.0)
"""Bins of the RMS change of log alpha for panel (h)."""
MIN_BIN = 20
"""Fewest changes a bin of panel (h) needs to be drawn."""


def worst_seed(rows, case: str = "simultaneous") -> int:
    """The seed of ``case`` whose predicted gains rose most on the plant (summed)."""
    part = rows[rows.case == case]
    part = part[gains_and_losses(part)[0]]
    loss = part.actual_change.clip(lower=0).groupby(part.seed).sum()
    return int(loss.idxmax())


def _colour(altitudes, a) -> str:
    return ALTITUDE_COLOURS[altitudes.index(a) % len(ALTITUDE_COLOURS)]


def _scatter(ax, part, altitudes) -> None:
    for sensor, sub in part.groupby("sensor"):
        ax.scatter(sub.predicted_change, sub.actual_change, s=9, marker=MARKERS.get(sensor, "o"),
                   c=[_colour(altitudes, a) for a in sub.altitude_km], alpha=0.5,
                   linewidths=0, label=f"sensor {sensor}")
    lim = np.nanpercentile(np.abs(np.r_[part.predicted_change, part.actual_change]), 99) * 1.1
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.plot([-lim, lim], [-lim, lim], color="0.5", lw=0.7)
    ax.axhline(0, color="0.3", lw=0.6)
    ax.axvline(0, color="0.3", lw=0.6)
    gain, lost = gains_and_losses(part)
    ax.text(0.02, 0.98, f"predicted gain, lost on the plant:\n{lost.sum()} of {gain.sum()}",
            transform=ax.transAxes, va="top", fontsize=8)
    ax.set_xlabel("predicted change of the cost-to-go, Q(w, z_new) - Q(w, z_old)")
    ax.set_ylabel("actual change (this controller alone)")


def _heatmap(fig, ax, grid, labels, points, title, diverging: bool) -> None:
    if diverging:
        lim = np.nanmax(np.abs(grid)) or 1.0
        image = ax.imshow(grid, cmap="RdBu_r", vmin=-lim, vmax=lim, aspect="auto")
    else:
        image = ax.imshow(grid, cmap="viridis", aspect="auto")
    ax.set_yticks(range(len(labels)), labels, fontsize=6)
    ax.set_xticks(range(len(points)), points, fontsize=6, rotation=90)
    ax.set_title(title, fontsize=9)
    fig.colorbar(image, ax=ax, shrink=0.8)


def diagnosis_figure(rows, exploration: float) -> plt.Figure:
    """The figure of the module docstring from :func:`read_rows`' frame; ``exploration``:
    the config's eps of Eqs. 8-9, whose reach log(1 + eps) panel (h) marks (the Q networks
    see actions only this far from the policy's, in any one weight)."""
    reach = float(np.log1p(exploration))
    altitudes = sorted(rows.altitude_km.unique())
    cases = [c for c in CASE_KEYS if c in set(rows.case)]
    with figure_style():
        fig = plt.figure(figsize=(17, 9.5), constrained_layout=True)
        grid = fig.add_gridspec(2, 4)
        for k, case in enumerate(cases[:3]):
            ax = fig.add_subplot(grid[0, k])
            _scatter(ax, rows[rows.case == case], altitudes)
            ax.set_title(f"({'abc'[k]}) {CASES[case].label}, {rows[rows.case == case].seed.nunique()} seeds")
        handles = [plt.Line2D([], [], ls="", marker="o", color=_colour(altitudes, a),
                              label=f"{a:g} km") for a in altitudes]
        handles += [plt.Line2D([], [], ls="", marker=m, color="0.3", label=f"sensor {s}")
                    for s, m in MARKERS.items()]
        fig.axes[0].legend(handles=handles, loc="lower right", fontsize=7, ncol=2)
        ax = fig.add_subplot(grid[0, 3])
        table = by_improvement(rows)
        for case in cases:
            part = table[table.case == case]
            ax.errorbar(part.improvement, part.mean_change,
                        yerr=[part.mean_change - part.min_change, part.max_change - part.mean_change],
                        color=CASE_COLOURS[case], marker="o", capsize=3, label=CASES[case].label)
        ax.axhline(0, color="0.3", lw=0.6)
        ax.set_xlabel("improvement")
        ax.set_ylabel("mean pass cost change at the points")
        ax.set_title("(d) per improvement, seeds' range")
        ax.legend(fontsize=7)

        seed = worst_seed(rows)
        part = rows[(rows.case == "simultaneous") & (rows.seed == seed)]
        keys = sorted(set(zip(part.improvement, part.sensor)))
        points = sorted(set(zip(part.point, part.altitude_km, part.mach)))
        labels = [f"imp. {i}, sensor {s}" for i, s in keys]
        names = [f"{a:g} km, M {m:g}" for _, a, m in points]
        index = {p[0]: j for j, p in enumerate(points)}
        for k, (column, title, diverging) in enumerate((
                ("log_alpha_change_rms", "(e) RMS change of log alpha", False),
                ("q_error", "(f) Q error before the step, Q - actual", True),
                ("actual_change", "(g) actual change of the cost-to-go", True))):
            values = np.full((len(keys), len(points)), np.nan)
            for r in part.itertuples():
                values[keys.index((r.improvement, r.sensor)), index[r.point]] = getattr(r, column)
            _heatmap(fig, fig.add_subplot(grid[1, k]), values, labels, names,
                     f"{title}: Case 1, seed {seed}", diverging)
        ax = fig.add_subplot(grid[1, 3])
        gain, lost = gains_and_losses(rows)
        centres = [(lo + min(hi, 0.7)) / 2 for lo, hi in zip(STEP_BINS[:-1], STEP_BINS[1:])]
        for case in cases:
            mine = gain & (rows.case == case)
            binned = np.digitize(rows.log_alpha_change_rms[mine], STEP_BINS[1:-1])
            lost_here = lost[mine].to_numpy()
            shares = [lost_here[binned == b].mean()
                      if (binned == b).sum() >= MIN_BIN else np.nan for b in range(len(centres))]
            ax.plot(centres, shares, marker="o", color=CASE_COLOURS[case], label=CASES[case].label)
        ax.axvline(reach, color="0.5", ls=":")
        ax.text(reach, 0.98, f" exploration's reach, log(1 + {exploration:g})", transform=ax.get_xaxis_transform(),
                va="top", fontsize=7, color="0.4")
        ax.set_xlabel("RMS change of log alpha at the state (binned)")
        ax.set_ylabel("share of predicted gains lost on the plant")
        ax.set_ylim(0, 1)
        ax.set_title("(h) losses against the step's size, all seeds", fontsize=9)
        ax.legend(fontsize=7)
        fig.suptitle("What each improvement does at the 9 points: the Q network's prediction "
                     "against the actual plant (lower is better)")
    return fig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", type=Path, help="the diagnosis runs' improvements.csv")
    parser.add_argument("--exploration", type=float, required=True,
                        help="the config's exploration eps (Eqs. 8-9), marked in panel (h)")
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")


def run(args) -> int:
    rows = read_rows(args.files)
    save(diagnosis_figure(rows, args.exploration), args.out)
    print(f"improvement diagnosis: {rows.seed.nunique()} seeds, {rows.case.nunique()} cases "
          f"-> {args.out}")
    return 0
