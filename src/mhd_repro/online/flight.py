"""The on-line flight (spec section 6) and its exploration (Eqs. 8-9)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..design.closed_loop import explore


@dataclass(frozen=True)
class Trajectory:
    """The flight's inlet conditions per time step T_k: one pass of the channel each."""

    altitude_km: np.ndarray
    """(steps,) altitude of each step, km (one draw per leg)."""
    mach: np.ndarray
    """(steps,) flight Mach number of each step."""


def trajectory(config: Config, steps: int, rng: np.random.Generator) -> Trajectory:
    """The first ``steps`` time steps of the flight, in legs of ``online.leg_steps`` steps:
    Mach 7.2 -> 8.8 on odd legs, 8.8 -> 7.2 on even legs.

    Each leg's altitude is drawn uniformly from the envelope by ``rng`` (one draw of all
    the legs' altitudes, nothing else).
    """
    leg = config.online.leg_steps
    lo, hi = config.envelope.mach
    legs = -(-steps // leg)
    altitude = np.repeat(rng.uniform(*config.envelope.altitude_km, legs), leg)
    ramp = np.linspace(lo, hi, leg)
    mach = np.concatenate([ramp if k % 2 == 0 else ramp[::-1] for k in range(legs)])
    return Trajectory(altitude[:steps], mach[:steps])


def exploration_offset(rng: np.random.Generator, sections: int, basis: int, eps: float,
                       section: int | None = None) -> tuple[int, np.ndarray]:
    """Eqs. 8-9: one section explores, alpha x (1 + eps), eps uniform in [-eps, eps].

    Returns (explored section (0-based), log-alpha offset (sections, basis)); the section
    is drawn uniformly unless given (Cases 2 and 3 explore the section being learned).
    """
    if section is None:
        section = int(rng.integers(sections))
    offset = np.zeros((sections, basis))
    offset[section] = explore(rng, eps, basis)
    return section, offset
