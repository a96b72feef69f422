"""The look shared by the result figures (Figs. 4-9 and the off-line design figure).

One place for sizes, colours and labels, so that the six case figures and the off-line
figure read as one family and a restyle is one edit (which, being a code input of every
figure rule, reruns the figures and nothing else).
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import matplotlib

from ..cases import CASES

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)

RC = {"font.size": 9, "axes.titlesize": 10, "axes.labelsize": 9, "legend.fontsize": 8,
      "axes.grid": True, "grid.alpha": 0.3, "lines.linewidth": 1.5, "figure.dpi": 130}
"""Matplotlib settings of every result figure."""

CASE_TITLES = {key: (c.name, c.algorithm, c.q_figure, c.profile_figure)
               for key, c in CASES.items()}
"""Case -> (paper's name, update algorithm of Sec. V, Q figure, profile figure)."""

SENSORS = (1, 2, 3, 4)
"""Sensors i whose controller and Q network learn; each starts section i (sensor 5 only
reads the exit). The channel's x splits into len(SENSORS) equal sections."""

Q_PANEL_SENSORS = {key: c.panel_sensors for key, c in CASES.items()}
"""The sensor in panels (a)-(d) of Figs. 4, 6, 8, as the paper orders them (cases.py)."""

SENSOR_COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:red"]
"""Colour of sensor i = 1..4 (improvement markers of Cases 2 and 3 use them too)."""

STAGE_STYLES = {
    "before": {"color": "tab:red", "ls": "--", "label": "before (off-line design)"},
    "after": {"color": "tab:blue", "ls": "-", "label": "after on-line learning"},
    "optimum": {"color": "0.25", "ls": ":", "label": "actual plant's optimum"},
}
"""Line style of each profile in Figs. 5, 7, 9."""

CASE_COLOURS = {"simultaneous": "tab:blue", "sequential": "tab:green",
                "bootstrapped": "tab:purple"}
"""Colour of each case in the figures over seeds (sweeps, learning curves, baselines)."""

LABELS = {
    "x": "position along the channel x (m)",
    "mach": "Mach number M",
    "current": r"e-beam current density $j_b$ (A/m$^2$)",
    "step": r"time step $T_k$ (one pass per step)",
    "q": "average Q (9 verification points)",
}
"""Axis labels, with units."""


@contextmanager
def figure_style():
    """Apply :data:`RC` inside the block only (tests and other figures keep theirs)."""
    with plt.rc_context(RC):
        yield


def case_title(case: str) -> tuple[str, str, int, int]:
    """``(name, algorithm, Q figure, profile figure)`` of a case; ValueError if unknown."""
    try:
        return CASE_TITLES[case]
    except KeyError:
        raise ValueError(f"unknown case {case!r}; expected one of {list(CASE_TITLES)}") from None


def target_line(ax, exit_mach_target: float) -> None:
    """M_e of Eq. 3 as a horizontal line, named at the right edge of ``ax``."""
    ax.axhline(exit_mach_target, color="0.5", lw=0.8, ls="-.")
    ax.text(1.0, exit_mach_target, r" $M_e$", transform=ax.get_yaxis_transform(),
            va="center", ha="left", fontsize=8, color="0.4")


def save(fig, path: str | Path) -> Path:
    """Write ``fig`` as PNG at its own dpi (parent directory created) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path
