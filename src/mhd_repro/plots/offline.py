"""The off-line design figure, from saved results only (``figures/offline_design.png``).

Mach number and beam current along the channel at the report point: the DP design
against the direct optimum of the 100 currents, on the nominal model (where the design was
made) and on the actual plant (where the on-line phase starts from it). On the actual
plant the nominal optimum is drawn too: it shows what the model error alone costs.

The command ``mhd-repro plot-offline`` writes it from ``design_metrics.json`` and
``optimum.json`` (their ``report_point.profiles``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from matplotlib.figure import Figure

from ..config import load_config
from .channel import profile_panels
from .style import figure_style, plt, save

CONFIG_SECTIONS = ("cost",)
"""The config sections this stage reads; its rule tracks exactly these as params."""

PLANT_TITLES = {"nominal": "nominal model (the design's model)",
                "actual": "actual plant (recombination x1.6)"}

STYLES = {
    "design": {"color": "tab:red", "ls": "--", "label": "off-line DP design"},
    "optimum": {"color": "0.25", "ls": ":", "label": "optimum of this plant"},
    "nominal_on_actual": {"color": "tab:orange", "ls": "-.",
                          "label": "nominal model's optimum, flown on this plant"},
}
"""Line style of each profile."""


def design_profiles(design_metrics: dict, optimum_metrics: dict) -> dict[str, dict]:
    """The profiles of the figure, per plant: ``{plant: {name: profile}}``.

    Parameters
    ----------
    design_metrics : dict
        ``design_metrics.json``; reads ``report_point.profiles.{nominal, actual}``.
    optimum_metrics : dict
        ``optimum.json``; reads ``report_point.profiles.{nominal, actual,
        nominal_on_actual}``.
    """
    try:
        design = design_metrics["report_point"]["profiles"]
        optimum = optimum_metrics["report_point"]["profiles"]
        return {"nominal": {"design": design["nominal"], "optimum": optimum["nominal"]},
                "actual": {"design": design["actual"], "optimum": optimum["actual"],
                           "nominal_on_actual": optimum["nominal_on_actual"]}}
    except KeyError as err:
        raise ValueError(f"off-line figure: the metrics lack report_point.profiles entry "
                         f"{err}; rerun the design and optimum stages") from None


def offline_design_figure(profiles: dict[str, dict], report_point: dict,
                          exit_mach_target: float | None = None) -> Figure:
    """Mach and current along the channel, design vs optimum, both plants.

    Parameters
    ----------
    profiles : dict
        ``{"nominal": {name: profile}, "actual": {name: profile}}`` as
        :func:`design_profiles` returns; a profile is ``{x (G+1,) m, mach (G+1,),
        current (G,) A/m^2, exit_mach, cost}``; names are keys of :data:`STYLES`.
    report_point : dict
        ``altitude_km`` and ``mach`` of the flight condition.
    exit_mach_target : float, optional
        M_e of Eq. 3, drawn as a reference.

    Returns
    -------
    Figure
    """
    with figure_style():
        fig, axes = plt.subplots(2, 2, figsize=(11, 9), sharex=True)
        for column, (kind, title) in enumerate(PLANT_TITLES.items()):
            panel = axes[:, column]
            handles = profile_panels(panel, profiles[kind], STYLES, exit_mach_target)
            # Below the column: the curves fill every corner of the panels.
            panel[1].legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.13))
            panel[0].set_title(f"({'ab'[column]}) Mach number, {title}", loc="left", pad=14)
            panel[1].set_title(f"({'cd'[column]}) e-beam current, {title}", loc="left",
                               pad=14)
            panel[0].set_xlabel("")
        for row in axes:   # one scale per row, so the plants compare at a glance
            low = min(ax.get_ylim()[0] for ax in row)
            high = max(ax.get_ylim()[1] for ax in row)
            for ax in row:
                ax.set_ylim(low, high)
        fig.suptitle(f"Off-line design vs. the direct optimum of the 100 currents, at "
                     f"{report_point['altitude_km']:g} km, flight Mach {report_point['mach']:g}")
        fig.tight_layout()
    return fig


# --- CLI --------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mhd-repro plot-offline``."""
    parser.add_argument("--design-metrics", type=Path, required=True, metavar="JSON",
                        help="results/offline/design_metrics.json")
    parser.add_argument("--optimum", type=Path, required=True, metavar="JSON",
                        help="results/offline/optimum.json")
    parser.add_argument("--out", type=Path, required=True, metavar="PNG")


def run(args) -> int:
    design = json.loads(args.design_metrics.read_text())
    optimum = json.loads(args.optimum.read_text())
    target = load_config(args.config, args.overrides).cost.exit_mach_target
    save(offline_design_figure(design_profiles(design, optimum), design["report_point"],
                               exit_mach_target=target), args.out)
    print(f"plot-offline: wrote {args.out}")
    return 0
