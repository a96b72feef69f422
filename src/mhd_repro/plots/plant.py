"""The plant validation figure: channel profiles, convergence order, error over the grid,
drawn from the data the validation stage saved (``results/plant/validation_figure.json``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

KIND_COLOURS = {"nominal": "tab:blue", "actual": "tab:red"}
ERROR_FLOOR = 1e-15
"""Exit-Mach errors are drawn no lower than this (round-off; a zero has no logarithm)."""


def _profile_panels(axes, data: dict) -> None:
    x = data["x"]
    altitudes = sorted(set(data["altitude_km"]))
    machs = sorted(set(data["mach"]))
    colours = dict(zip(altitudes, ["tab:blue", "tab:green", "tab:red", "tab:purple"]))
    styles = dict(zip(machs, [":", "-", "--", "-."]))
    panels = [("profile_mach", "Mach number M"),
              ("pressure", "pressure P (Pa)"),
              ("electron_density", r"electron density $n_e$ (m$^{-3}$)"),
              ("conductivity", r"conductivity $\sigma$ (S/m)")]
    for ax, (key, label) in zip(axes, panels):
        for b, (h, m) in enumerate(zip(data["altitude_km"], data["mach"])):
            ax.plot(x, data[key][b], color=colours.get(h, "k"), ls=styles.get(m, "-"),
                    lw=1.3, label=f"{h:g} km, M {m:g}")
        ax.set_xlabel("x (m)")
        ax.set_ylabel(label)
        ax.set_xlim(x[0], x[-1])
        ax.grid(alpha=0.3)
    mach_ax, ne_ax = axes[0], axes[2]
    mach_ax.axhline(data["exit_mach_target"], color="0.4", lw=0.8, ls="-.")
    mach_ax.axhline(data["choke_mach"], color="0.4", lw=0.8)
    mach_ax.text(0.03, data["exit_mach_target"], r"$M_e$", va="bottom", fontsize=8)
    mach_ax.text(0.03, data["choke_mach"], r"$M_{choke}$", va="bottom", fontsize=8)
    choked = np.isfinite(data["x_choke"])
    mach_ax.plot(data["x_choke"][choked], np.full(choked.sum(), data["choke_mach"]), "kx",
                 ms=6, label="choke")
    mach_ax.set_title(f"nominal model, uniform $j_b$ = {data['current']:g} A/m$^2$ "
                      "at the verification points", fontsize=10, loc="left")
    mach_ax.legend(fontsize=7, ncol=2, loc="upper right", title="altitude, flight Mach",
                   title_fontsize=7)
    # n_e relaxes from the seed to n_eq within centimetres: a log x axis shows both ends.
    ne_ax.set_xscale("log")
    ne_ax.set_xlim(x[1], x[-1])
    ne_ax.set_yscale("log")
    ne_ax.axhline(data["equilibrium_density"], color="0.4", lw=0.8, ls="-.")
    ne_ax.set_xlabel("x (m, log scale)")
    mantissa, exponent = f"{data['equilibrium_density']:.1e}".split("e")
    ne_ax.text(x[1] * 1.3, data["equilibrium_density"] * 2.5,
               r"$n_{eq} = \sqrt{j_b\epsilon_b / (Z e Y \beta)}$"
               rf" = ${mantissa}\times10^{{{int(exponent)}}}$ m$^{{-3}}$ at every point"
               "\n(the seed, 1e12 m$^{-3}$ at x = 0, is off this log axis)", fontsize=7)
    ne_ax.set_ylim(data["equilibrium_density"] / 100, data["equilibrium_density"] * 20)


def _convergence_panel(ax, data: dict) -> None:
    for (name, study), marker in zip(data["cases"].items(), ["o", "s"]):
        h = np.asarray(study["mean_step_m"])
        err = np.maximum(np.asarray(study["exit_mach_error"]), ERROR_FLOOR)
        label = name.replace("A/m^2", "A/m$^2$")
        ax.loglog(h * 1e3, err, marker=marker, label=f"{label} (order {study['order']:.2f})")
    h = np.asarray(next(iter(data["cases"].values()))["mean_step_m"]) * 1e3
    err0 = max(s["exit_mach_error"][0] for s in data["cases"].values())
    ax.loglog(h, 2 * err0 * (h / h[0]) ** 4, "k--", lw=1, label="slope 4")
    ax.set_xlabel("mean RK4 step (mm)")
    ax.set_ylabel(r"|$M_{exit}$ - reference|")
    ax.set_title(f"convergence: {data['altitude_km']:g} km, M {data['mach']:g}, "
                 f"{data['kind']} plant", fontsize=10, loc="left")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3, which="both")


def _error_panel(ax, scatter: dict, tolerance: float) -> None:
    for kind, s in scatter.items():
        err = np.maximum(s["error"], ERROR_FLOOR)
        uniform = np.asarray(s["uniform"], bool)
        choked = np.asarray(s["choked"], bool)
        colour = KIND_COLOURS[kind]
        for mask, marker, what in [(uniform & ~choked, "o", "uniform"),
                                   (~uniform & ~choked, "^", "random 1-100 A/m$^2$"),
                                   (choked, "x", "choked (any profile)")]:
            style = ({"facecolors": "none", "edgecolors": colour} if marker == "^"
                     else {"color": colour})
            ax.scatter(s["mean_current"][mask], err[mask], s=22, marker=marker, alpha=0.75,
                       label=f"{kind}, {what}", **style)
    ax.axhline(tolerance, color="k", ls="--", lw=1)
    ax.text(0.1, tolerance * 1.6, f"spec tolerance {tolerance:g}", fontsize=7)
    ax.set_xscale("symlog", linthresh=1.0)
    ax.set_yscale("log")
    ax.set_xlim(-0.3, None)
    ax.set_ylim(ERROR_FLOOR / 3, tolerance * 30)
    ax.set_xlabel(r"mean beam current over the channel (A/m$^2$, linear below 1)")
    ax.set_ylabel(r"|$M_{exit}$ plant - reference|")
    ax.set_title("RK4 plant vs solve_ivp (LSODA, rtol 1e-10) over the grid", fontsize=10,
                 loc="left")
    ax.legend(fontsize=7, loc="lower right", ncol=2)
    ax.grid(alpha=0.3, which="both")


def _arrays(value):
    """JSON's lists back as arrays (None as NaN; lists of bools stay bool)."""
    if isinstance(value, dict):
        return {key: _arrays(v) for key, v in value.items()}
    if isinstance(value, list):
        flat = np.asarray(value, dtype=object).ravel()
        if flat.size and all(isinstance(v, bool) for v in flat):
            return np.asarray(value, dtype=bool)
        if all(v is None or isinstance(v, (int, float)) for v in flat):
            return np.asarray(value, dtype=float)
        return [_arrays(v) for v in value]
    return value


def read_figure_data(path: str | Path) -> dict:
    """The figure data ``validation.plain`` wrote, with its arrays as numpy arrays."""
    return _arrays(json.loads(Path(path).read_text()))


FIGURE_RC = {"font.size": 9}
"""The figure's matplotlib settings (its fonts are set as it is drawn)."""


def validation_figure(data: dict) -> plt.Figure:
    """The 2 x 3 validation figure (call inside ``plt.rc_context(FIGURE_RC)``).

    Parameters
    ----------
    data : dict
        ``profiles`` (``validation.profile_data``), ``convergence`` (the metrics'
        convergence entry), ``scatter`` (per plant kind: ``mean_current``, ``uniform``,
        ``error`` over the grid) and ``tolerance``.
    """
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    _profile_panels([axes[0, 0], axes[0, 1], axes[0, 2], axes[1, 0]], data["profiles"])
    _convergence_panel(axes[1, 1], data["convergence"])
    _error_panel(axes[1, 2], data["scatter"], data["tolerance"])
    fig.tight_layout()
    return fig



def write_validation_figure(data: dict, path: str | Path) -> None:
    """Draw ``validation_figure(data)`` and write it as a PNG to ``path``."""
    with plt.rc_context(FIGURE_RC):
        fig = validation_figure(data)
        fig.savefig(path, dpi=120)
        plt.close(fig)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``mhd-repro plot-plant``."""
    parser.add_argument("--data", type=Path, default=Path("results/plant/validation_figure.json"),
                        metavar="JSON", help="the validation stage's figure data")
    parser.add_argument("--out", type=Path, default=Path("figures/plant_validation.png"),
                        metavar="PNG")


def run(args) -> int:
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_validation_figure(read_figure_data(args.data), args.out)
    print(f"plot-plant: wrote {args.out}")
    return 0
