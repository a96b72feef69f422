"""Inlet state from altitude and flight Mach number (spec section 1).

The channel sees the undisturbed free stream: P, rho and the speed of sound come from the
US Standard Atmosphere 1976 at geometric altitude (the ``ambiance`` package), v = M a and
n_e is the seed electron density.
"""

from __future__ import annotations

import numpy as np
from ambiance import Atmosphere

ALTITUDE_RANGE_M = (-5004.0, 81020.0)
"""Geometric altitudes, m, that ``ambiance`` covers."""


def inlet_state(altitude: np.ndarray | float, mach: np.ndarray | float,
                electron_density: float) -> np.ndarray:
    """Free-stream state at the channel inlet.

    Parameters
    ----------
    altitude : array_like, shape (batch,)
        Geometric altitude, m.
    mach : array_like, shape (batch,)
        Flight Mach number, > 1.
    electron_density : float
        Seed electron density n_e at the inlet, 1/m^3.

    Returns
    -------
    ndarray, shape (batch, 4)
        State w = [rho (kg/m^3), v (m/s), P (Pa), n_e (1/m^3)].
    """
    altitude, mach = np.broadcast_arrays(np.atleast_1d(np.asarray(altitude, float)),
                                         np.atleast_1d(np.asarray(mach, float)))
    lo, hi = ALTITUDE_RANGE_M
    if np.any(~np.isfinite(altitude)) or np.any(altitude < lo) or np.any(altitude > hi):
        raise ValueError(f"altitude must lie in [{lo / 1e3:g}, {hi / 1e3:g}] km "
                         "(the US Standard Atmosphere 1976)")
    if np.any(~np.isfinite(mach)) or np.any(mach <= 1.0):
        raise ValueError("flight Mach number must be > 1 (the channel model is supersonic)")
    atm = Atmosphere(altitude)
    w = np.empty(altitude.shape + (4,))
    w[..., 0] = atm.density
    w[..., 1] = mach * atm.speed_of_sound
    w[..., 2] = atm.pressure
    w[..., 3] = electron_density
    return w
