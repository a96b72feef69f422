"""Mach number and beam current along the channel: the panels that Figs. 5, 7, 9 and
the off-line design figure share (one pass at one flight condition per profile)."""

from __future__ import annotations

import numpy as np
from matplotlib.lines import Line2D

from .style import LABELS, SENSORS


def _check_profile(stage: str, p: dict) -> None:
    x, mach, current = (np.asarray(p[k]) for k in ("x", "mach", "current"))
    if x.ndim != 1 or mach.shape != x.shape or current.shape != (x.size - 1,):
        raise ValueError(f"profile {stage!r}: want x and mach at the G+1 group boundaries and "
                         f"current per group; got {x.shape}, {mach.shape}, {current.shape}")


def profile_panels(axes, profiles: dict[str, dict], styles: dict[str, dict],
                   exit_mach_target: float | None = None, zoom: bool = True) -> list:
    """Draw Mach (``axes[0]``) and beam current (``axes[1]``) along the channel.

    Parameters
    ----------
    axes : sequence of two Axes
    profiles : dict
        Name -> ``{x (G+1,) m, mach (G+1,), current (G,) A/m^2, exit_mach, cost}``.
        Currents are constant over each group, so they are drawn as steps.
    styles : dict
        Name -> line keywords including ``label``.
    exit_mach_target : float, optional
        M_e of Eq. 3, drawn as a reference line.
    zoom : bool
        Add an inset of the last section's Mach number, where the profiles part.

    Returns
    -------
    list
        Legend handles, one per profile (label with exit Mach and cost J).
    """
    mach_ax, current_ax = axes
    inset = mach_ax.inset_axes([0.47, 0.42, 0.5, 0.45]) if zoom else None
    handles = []
    for stage, p in profiles.items():
        _check_profile(stage, p)
        style = dict(styles[stage])
        label = f"{style.pop('label')}: exit M {p['exit_mach']:.3f}, J {p['cost']:.3f}"
        x, mach, current = (np.asarray(p[k]) for k in ("x", "mach", "current"))
        handles += mach_ax.plot(x, mach, label=label, **style)
        current_ax.stairs(current, x, baseline=None, **style)
        if inset is not None:
            last = x >= x[-1] - (x[-1] - x[0]) / len(SENSORS) - 1e-12
            inset.plot(x[last], mach[last], **style)
    # Sensors 2-4 sit at the section boundaries (every G/4 groups).
    boundaries = x[:: (x.size - 1) // len(SENSORS)][1:-1]
    for ax in axes:
        for i, xb in enumerate(boundaries):
            ax.axvline(xb, color="0.6", lw=0.7, ls="-", zorder=0)
            ax.annotate(f"sensor {i + 2}", (xb, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(0, 2), textcoords="offset points", ha="center", va="bottom",
                        fontsize=7, color="0.4")
        ax.set_xlabel(LABELS["x"])
        ax.set_xlim(x[0], x[-1])
    if exit_mach_target is not None:
        for ax in [mach_ax] + ([inset] if inset is not None else []):
            ax.axhline(exit_mach_target, color="tab:green", lw=0.9, ls="-.", zorder=0)
        handles.append(Line2D([], [], color="tab:green", lw=0.9, ls="-.",
                              label=f"target exit Mach $M_e$ = {exit_mach_target:g} (Eq. 3)"))
    if inset is not None:
        inset.set_title("last section, zoomed", fontsize=7, pad=2)
        inset.tick_params(labelsize=7)
    mach_ax.set_ylabel(LABELS["mach"])
    current_ax.set_ylabel(LABELS["current"])
    current_ax.set_ylim(bottom=0)
    return handles
