"""Closed-loop passes: controller i reads the state at sensor i and sets the currents of
section i (Sec. IV). Shared by the off-line design, the on-line phase and verification.

A batch of passes is one numba call (:func:`_rollout`): each row is flown section by
section, its controllers evaluated on the sensed state (``mlp.row_forward``), their
currents (``networks.currents_row``) clipped to the allowed range and the section
integrated (``physics.kernels.fly_section``, the code of ``Plant.section``). Each row may
fly its own plant (its recombination coefficient and load factor: the model errors that
vary from pass to pass), so an evaluation period's passes, whose controllers do not change,
are one call. A row's bits do not depend on the others in its batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from . import mlp
from .networks import Controller, currents_row
from ..physics import kernels
from ..physics.plant import Plant, mach_number
from ..portable import JIT, log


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

    def row(self, k: int) -> Rollout:
        """Pass k alone, as a batch of one."""
        pick = slice(k, k + 1)
        return Rollout(self.states[pick], self.log_alpha[pick], self.currents[pick],
                       self.utility[pick], self.choked[pick], self.x_choke[pick], self.start,
                       None if self.sensed is None else self.sensed[pick])


def exit_mach(episode: Rollout, plant: Plant) -> np.ndarray:
    """(batch,) exit Mach number of closed-loop passes; M_choke where the flow choked."""
    return np.where(episode.choked, plant.config.limits.choke_mach,
                    mach_number(episode.states[:, -1], plant.gamma))


def policy_log_alpha(controller: Controller, w: np.ndarray) -> np.ndarray:
    """(batch, 4) states -> (batch, N) log alpha of the controller."""
    return controller.log_alpha(w)


def explore(rng: np.random.Generator, eps: float, shape) -> np.ndarray:
    """Eqs. 8-9: the log-alpha offset log(1 + e) of exploring controls alpha x (1 + e),
    e uniform in [-eps, eps] (``config.exploration``), of the given shape."""
    return np.log1p(rng.uniform(-eps, eps, shape))


def section_currents(controller: Controller, log_alpha: np.ndarray) -> np.ndarray:
    """(batch, N) log alpha -> (batch, groups per section) currents, A/m^2 (Eq. 4)."""
    return controller.currents(log_alpha)


@numba.njit(**JIT)
def _rollout(thetas, f_mean, f_scale, basis, controller_max, current_min, current_max, w0,
             start, stop, offsets, offset, noise, noisy, beta, load, c, e, x0, states, log_alpha,
             currents, utility, choked, x_choke, finite):
    sections, nb = offsets.shape[1], basis.shape[1]
    groups = basis.shape[0]
    buffers = kernels.section_buffers(groups)
    h = np.empty(10)
    x = np.empty(4)
    z = np.empty(nb)
    cur = np.empty(groups)
    w_next = np.empty(4)
    scratch = np.empty(2 * 10)
    cr = c.copy()
    views = [mlp.split(thetas[i], 4, 10, nb) for i in range(sections)]
    for b in range(w0.shape[0]):
        cr[kernels.K] = load[b]
        w = w0[b]
        for i in range(start, stop):
            r0, r1, r2, r3 = w[0], w[1], w[2], w[3]
            if noisy:
                r0, r1, r2, r3 = (r0 * noise[b, i, 0], r1 * noise[b, i, 1],
                                  r2 * noise[b, i, 2], r3 * noise[b, i, 3])
            x[0] = (log(r0) - f_mean[i, 0]) / f_scale[i, 0]
            x[1] = (r1 - f_mean[i, 1]) / f_scale[i, 1]
            x[2] = (log(r2) - f_mean[i, 2]) / f_scale[i, 2]
            x[3] = (log(r3) - f_mean[i, 3]) / f_scale[i, 3]
            w1t, b1, w2, b2 = views[i]
            mlp.row_forward(w1t, b1, w2, b2, x, h, z, scratch)
            if offset:
                for j in range(nb):
                    z[j] = z[j] + offsets[b, i, j]
            currents_row(z, basis, controller_max[i], cur)
            for k in range(groups):
                if not np.isfinite(cur[k]):
                    finite[b] = False
                cur[k] = min(max(cur[k], current_min), current_max)
            if not finite[b]:
                break
            u, ch, xc = kernels.fly_section(w, cur, beta[b], cr, e, x0[i],
                                            i == sections - 1, buffers, w_next)
            for j in range(nb):
                log_alpha[b, i, j] = z[j]
            for k in range(groups):
                currents[b, i * groups + k] = cur[k]
            utility[b, i] = u
            for k in range(4):
                states[b, i + 1, k] = w_next[k]
            if ch:
                choked[b] = True
                x_choke[b] = xc
                break
            w = states[b, i + 1]


def rollout(plant: Plant, controllers: list[Controller], state: np.ndarray, start: int = 0,
            log_alpha_offset: np.ndarray | None = None,
            sensor_noise: np.ndarray | None = None, beta: np.ndarray | None = None,
            load_factor: np.ndarray | None = None, stop: int | None = None) -> Rollout:
    """Fly passes through sections start..end (or ..``stop`` - 1) under the controllers.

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
    beta, load_factor : ndarray, shape (batch,), optional
        Each pass's recombination coefficient (m^3/s) and load factor, where they vary
        from pass to pass (``ModelError.flight_physics``); default the plant's.
    stop : int, optional
        Stop before this section (the states at sensor ``stop`` are the last flown; the
        sections after it are NaN, as past a choke): default the exit.
    """
    sections = len(controllers)
    per = plant.config.groups_per_section
    state = np.ascontiguousarray(np.atleast_2d(state), dtype=np.float64)
    batch = len(state)
    n = controllers[0].basis.shape[1]
    if any(c.HIDDEN != 10 or len(c.basis) != per for c in controllers):
        raise ValueError(f"the rollout flies 4-10-{n} controllers of {per} groups")
    states = np.full((batch, sections + 1, 4), np.nan)
    log_alpha = np.full((batch, sections, n), np.nan)
    currents = np.full((batch, sections * per), np.nan)
    utility = np.full((batch, sections), np.nan)
    choked = np.zeros(batch, bool)
    x_choke = np.full(batch, np.nan)
    finite = np.ones(batch, bool)
    states[:, start] = state
    alive = np.all(np.isfinite(state), axis=1)
    rows = np.flatnonzero(alive)
    offset = log_alpha_offset is not None
    offsets = (np.ascontiguousarray(log_alpha_offset, dtype=np.float64)[rows] if offset
               else np.zeros((len(rows), sections, n)))
    noisy = sensor_noise is not None
    noise = (np.ascontiguousarray(sensor_noise, dtype=np.float64)[rows] if noisy
             else np.ones((1, 1, 4)))
    beta = np.full(len(rows), plant.beta) if beta is None else np.asarray(beta, float)[rows]
    load = (np.full(len(rows), plant.config.channel.load_factor) if load_factor is None
            else np.asarray(load_factor, float)[rows])
    lim = plant.config.limits
    out = [np.ascontiguousarray(a[rows]) for a in (states, log_alpha, currents, utility,
                                                   choked, x_choke, finite)]
    _rollout(np.stack([c.theta for c in controllers]),
             np.stack([c.features.mean for c in controllers]),
             np.stack([c.features.scale for c in controllers]),
             np.ascontiguousarray(controllers[0].basis),
             np.array([float(c.current_max) for c in controllers]), float(lim.current_min),
             float(lim.current_max), np.ascontiguousarray(state[rows]), start,
             sections if stop is None else stop, offsets,
             offset, noise, noisy, np.ascontiguousarray(beta), np.ascontiguousarray(load),
             plant.constants, plant.exit_constants,
             np.array([plant.section_start(i) for i in range(sections)]), *out)
    if not np.all(out[-1]):
        raise ValueError("beam currents must be finite (a controller's log alpha is not)")
    for full, part in zip((states, log_alpha, currents, utility, choked, x_choke), out):
        full[rows] = part
    sensed = None if sensor_noise is None else states * sensor_noise
    return Rollout(states, log_alpha, currents, utility, choked, x_choke, start, sensed)
