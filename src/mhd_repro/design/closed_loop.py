"""Closed-loop passes: controller i reads the state at sensor i and sets the currents of
section i (Sec. IV). Shared by the off-line design, the on-line phase and verification."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from .networks import DTYPE, Controller
from ..physics.plant import Plant, mach_number


@dataclass(frozen=True)
class Rollout:
    """Closed-loop passes from sensor ``start``; sensors/sections before it are NaN."""

    states: np.ndarray
    """(batch, sensors, 4) w at each sensor; NaN past a choke and before ``start``."""
    log_alpha: np.ndarray
    """(batch, sections, N) log alpha applied in each section (NaN where not flown)."""
    currents: np.ndarray
    """(batch, groups) beam currents applied, A/m^2 (NaN where not flown)."""
    utility: np.ndarray
    """(batch, sections) U_i; the exit terms belong to the section where the pass ends."""
    choked: np.ndarray
    """(batch,) bool: the flow choked somewhere downstream of ``start``."""
    x_choke: np.ndarray
    """(batch,) choke position from the inlet, m; NaN if not choked."""
    start: int = 0
    sensed: np.ndarray | None = None
    """(batch, sensors, 4) what the sensors read (physics/model_error.py), if noisy."""

    @property
    def readings(self) -> np.ndarray:
        """(batch, sensors, 4) w as the sensors read it: what anything that learns sees
        (the true ``states`` without sensor noise)."""
        return self.states if self.sensed is None else self.sensed

    @property
    def cost_to_go(self) -> np.ndarray:
        """(batch, sections) sum of utilities from each section to the exit (NaN before start
        and where the section was not reached)."""
        u = np.where(np.isnan(self.utility), 0.0, self.utility)
        ctg = np.cumsum(u[:, ::-1], axis=1)[:, ::-1]
        return np.where(np.isnan(self.utility), np.nan, ctg)

    @property
    def cost(self) -> np.ndarray:
        """(batch,) cost from sensor ``start`` to the exit."""
        return self.cost_to_go[:, self.start]


def exit_mach(episode: Rollout, plant: Plant) -> np.ndarray:
    """(batch,) exit Mach number of closed-loop passes; M_choke where the flow choked."""
    return np.where(episode.choked, plant.config.limits.choke_mach,
                    mach_number(episode.states[:, -1], plant.gamma))


def policy_log_alpha(controller: Controller, w: np.ndarray) -> np.ndarray:
    """(batch, 4) states -> (batch, N) log alpha of the controller (no gradient)."""
    with torch.no_grad():
        return controller.log_alpha(torch.as_tensor(w, dtype=DTYPE)).numpy()


def explore(rng: np.random.Generator, eps: float, shape) -> np.ndarray:
    """Eqs. 8-9: the log-alpha offset log(1 + e) of exploring controls alpha x (1 + e),
    e uniform in [-eps, eps] (``config.exploration``), of the given shape."""
    return np.log1p(rng.uniform(-eps, eps, shape))


def section_currents(controller: Controller, log_alpha: np.ndarray) -> np.ndarray:
    """(batch, N) log alpha -> (batch, groups per section) currents, A/m^2 (Eq. 4)."""
    with torch.no_grad():
        return controller.currents(torch.as_tensor(log_alpha, dtype=DTYPE)).numpy()


def rollout(plant: Plant, controllers: list[Controller], state: np.ndarray, start: int = 0,
            log_alpha_offset: np.ndarray | None = None,
            sensor_noise: np.ndarray | None = None) -> Rollout:
    """Fly passes through sections start..end under the controllers.

    Parameters
    ----------
    plant : Plant
    controllers : list of Controller, one per section
    state : ndarray, shape (batch, 4)
        w at sensor ``start``.
    start : int
        First section flown (0-based).
    log_alpha_offset : ndarray, shape (batch, sections, N), optional
        Added to each controller's log alpha: exploration (log(1 + eps), Eqs. 8-9) or the
        off-line design's perturbation (0.3 N(0, 1)).
    sensor_noise : ndarray, shape (batch, sensors, 4), optional
        Each sensor reads w times this (``ModelError.flight_noise``): the controllers act
        on the readings, the plant flies the true states.
    """
    sections = len(controllers)
    per = plant.config.groups_per_section
    batch = len(state)
    n = controllers[0].basis.shape[1]
    states = np.full((batch, sections + 1, 4), np.nan)
    log_alpha = np.full((batch, sections, n), np.nan)
    currents = np.full((batch, sections * per), np.nan)
    utility = np.full((batch, sections), np.nan)
    choked = np.zeros(batch, bool)
    x_choke = np.full(batch, np.nan)
    states[:, start] = state
    alive = np.all(np.isfinite(state), axis=1)
    for i in range(start, sections):
        rows = np.flatnonzero(alive)
        if len(rows) == 0:
            break
        w = states[rows, i]
        z = policy_log_alpha(controllers[i], w if sensor_noise is None
                             else w * sensor_noise[rows, i])
        if log_alpha_offset is not None:
            z = z + log_alpha_offset[rows, i]
        j = section_currents(controllers[i], z)
        w_next, u, ch, xc = plant.section(w, j, i)
        log_alpha[rows, i] = z
        currents[rows, i * per:(i + 1) * per] = j
        utility[rows, i] = u
        states[rows, i + 1] = w_next
        choked[rows[ch]] = True
        x_choke[rows[ch]] = xc[ch]
        alive[rows[ch]] = False
    sensed = None if sensor_noise is None else states * sensor_noise
    return Rollout(states, log_alpha, currents, utility, choked, x_choke, start, sensed)
