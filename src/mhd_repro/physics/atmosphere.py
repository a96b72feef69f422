"""Inlet state from altitude and flight Mach number (spec section 1).

The channel sees the undisturbed free stream: P, rho and the speed of sound come from the
US Standard Atmosphere 1976 (the ICAO standard atmosphere up to 80 km) at geometric
altitude, v = M a and n_e is the seed electron density.

The atmosphere is the ``ambiance`` package's (1.3), its formulas and constants and the
same numpy operations in the same order, written here because ``ambiance`` imports
``scipy.optimize`` (for inverse lookups this project does not use), 0.55 s of every
stage's start-up. ``tests/test_atmosphere.py`` checks it against ``ambiance`` bit for bit.

    H = r h / (r + h)                                    geopotential height, r = 6356766 m
    T = T_b + beta (H - H_b)                             the layer's linear temperature
    P = P_b (1 + beta / T_b (H - H_b))^(-g0 / (R beta))  (beta != 0)
    P = P_b exp(-g0 / (R T) (H - H_b))                   (beta == 0)
    rho = P / (R T),  a = sqrt(kappa R T)
"""

from __future__ import annotations

import numpy as np

G0 = 9.80665
"""Standard gravitational acceleration, m/s^2."""
R_AIR = 287.05287
"""Specific gas constant of air, J/(kg K) (the standard atmosphere's)."""
KAPPA = 1.4
"""Adiabatic index of the standard atmosphere (its speed of sound)."""
EARTH_RADIUS = 6_356_766
"""Nominal Earth's radius, m."""
LAYERS = np.array([
    # H_b (m), T_b (K), beta (K/m), P_b (Pa): ICAO 1993 table D, ambiance's LAYER_SPEC_PROP
    [-5.0e3, 320.65, -6.5e-3, 1.77687e+5],
    [0.00e3, 288.15, -6.5e-3, 1.01325e+5],
    [11.0e3, 216.65, 0.0e-3, 2.26320e+4],
    [20.0e3, 216.65, 1.0e-3, 5.47487e+3],
    [32.0e3, 228.65, 2.8e-3, 8.68014e+2],
    [47.0e3, 270.65, 0.0e-3, 1.10906e+2],
    [51.0e3, 270.65, -2.8e-3, 6.69384e+1],
    [71.0e3, 214.65, -2.0e-3, 3.95639e+0],
    [80.0e3, 196.65, -2.0e-3, 8.86272e-1],
])
"""The layers' bases; the last row is the top of the last layer."""
ALTITUDE_RANGE_M = (-5004.0, 81020.0)
"""Geometric altitudes, m, that the standard atmosphere here covers (ambiance's)."""


def standard_atmosphere(altitude: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(density kg/m^3, pressure Pa, speed of sound m/s) at geometric altitudes (m)."""
    h = np.asarray(altitude, dtype=float)
    geopotential = EARTH_RADIUS * h / (EARTH_RADIUS + h)
    layer = np.clip(np.searchsorted(LAYERS[:, 0], geopotential, side="right") - 1,
                    0, len(LAYERS) - 2)
    # ambiance adds each layer's value times 0 or 1 to zeros: the same numbers
    h_b, t_b, beta, p_b = (np.zeros_like(geopotential) + LAYERS[layer, c] for c in range(4))
    temperature = t_b + beta * (geopotential - h_b)
    flat = beta == 0
    exponent = np.divide(1, beta, out=np.zeros_like(beta), where=~flat)
    with np.errstate(over="ignore", invalid="ignore"):
        isothermal = p_b * np.exp((-G0 / (R_AIR * temperature)) * (geopotential - h_b))
        gradient = p_b * (1 + (beta / t_b) * (geopotential - h_b)) ** (exponent * (-G0 / R_AIR))
    pressure = np.where(flat, isothermal, gradient)
    return pressure / (R_AIR * temperature), pressure, np.sqrt(KAPPA * R_AIR * temperature)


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
    density, pressure, sound = standard_atmosphere(altitude)
    w = np.empty(altitude.shape + (4,))
    w[..., 0] = density
    w[..., 1] = mach * sound
    w[..., 2] = pressure
    w[..., 3] = electron_density
    return w
