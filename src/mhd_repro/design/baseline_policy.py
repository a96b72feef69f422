"""The off-line design's baseline policy: the best uniform current for each flight condition.

The design's first sweep has no designed controllers yet; it flies this policy instead
(``offline.run_design``), and fits each controller to it before designing. A uniform current
j is the log alpha ``log j + uniform_log_alpha()`` in every section; the best j at each
flight condition is scanned on a coarse grid over the envelope and interpolated
(``interpolated_uniform_current``).
"""

from __future__ import annotations

import numpy as np

from ..config import Envelope, Offline
from .networks import basis_currents, gaussian_basis
from ..physics.plant import Plant
from ..progress import log


def uniform_log_alpha(groups: int = 25) -> np.ndarray:
    """(N,) log alpha whose Gaussian-basis profile best fits a uniform unit current."""
    basis = gaussian_basis(groups)
    alpha, *_ = np.linalg.lstsq(basis, np.ones(groups), rcond=None)
    return np.log(np.clip(alpha, 1e-3, None))


def interpolated_uniform_current(plant: Plant, altitude_km: np.ndarray, mach: np.ndarray,
                                 scan: tuple[float, float, int], grid: tuple[int, int],
                                 envelope: Envelope) -> np.ndarray:
    """(n,) the uniform current, A/m^2, of least cost J at each flight condition (the
    design's baseline; ``optimum.best_of_uniform_scan`` is the optimiser's unrefined,
    per-pass scan).

    A log-spaced scan refined by a parabola through the best three points (in log j), run
    on a ``grid`` (altitudes x Machs) over the envelope and interpolated bilinearly in
    (altitude, Mach, log j): the best uniform current is smooth in the flight condition,
    and scanning every sampled condition took a quarter of the design's time.
    """
    from scipy.interpolate import RegularGridInterpolator   # here: 0.7 s the other stages skip

    nodes = (np.linspace(*envelope.altitude_km, int(grid[0])),
             np.linspace(*envelope.mach, int(grid[1])))
    alt, mch = (a.ravel() for a in np.meshgrid(*nodes, indexing="ij"))
    currents = np.geomspace(scan[0], scan[1], int(scan[2]))
    n, m = len(alt), len(currents)
    cost = plant.uniform_costs(plant.inlet(alt, mch), currents)
    k = np.clip(np.argmin(cost, axis=1), 1, m - 2)
    rows = np.arange(n)
    c0, c1, c2 = cost[rows, k - 1], cost[rows, k], cost[rows, k + 1]
    step = np.log(currents[1] / currents[0])
    denom = c0 - 2 * c1 + c2
    shift = np.where(denom > 0, 0.5 * (c0 - c2) / np.where(denom > 0, denom, 1.0), 0.0)
    log_best = (np.log(currents[k]) + np.clip(shift, -1, 1) * step).reshape(len(nodes[0]), -1)
    interpolate = RegularGridInterpolator(nodes, log_best)
    return np.exp(interpolate(np.column_stack([altitude_km, mach])))


def baseline_log_alpha(plant: Plant, altitude: np.ndarray, mach: np.ndarray,
                       settings: Offline, envelope: Envelope) -> np.ndarray:
    """(n, sections, N) log alpha of the baseline policy at n flight conditions (altitude
    km, Mach, each (n,)): the best uniform current (``interpolated_uniform_current``, scanned
    over ``settings.baseline_currents`` on ``settings.baseline_grid``) in every section."""
    config = plant.config
    sections = config.channel.sensors - 1
    per = config.groups_per_section
    base = np.log(interpolated_uniform_current(plant, altitude, mach,
                                               settings.baseline_currents,
                                               settings.baseline_grid, envelope))
    baseline = np.broadcast_to(base[:, None, None] + uniform_log_alpha(per)[None, None, :],
                               (len(base), sections, len(uniform_log_alpha(per)))).copy()
    log(f"offline: baseline uniform currents {np.exp(base).min():.1f}-"
        f"{np.exp(base).max():.1f} A/m^2")
    return baseline


def fixed_policy_states(plant: Plant, inlet: np.ndarray, log_alpha: np.ndarray
                        ) -> np.ndarray:
    """States (n, sensors, 4) of passes flown from inlet states (n, 4) with given log alpha
    (n, sections, N), open loop; NaN past a choke."""
    basis = gaussian_basis(plant.config.groups_per_section)
    sections = log_alpha.shape[1]
    states = np.full((len(inlet), sections + 1, 4), np.nan)
    states[:, 0] = inlet
    for i in range(sections):
        rows = np.flatnonzero(np.all(np.isfinite(states[:, i]), axis=1))
        currents = basis_currents(log_alpha[rows, i], basis, plant.config.limits.current_max)
        states[rows, i + 1] = plant.section(states[rows, i], currents, i)[0]
    return states
