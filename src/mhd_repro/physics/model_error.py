"""The actual plant as a flight meets it: the model-error families beyond the
recombination factor (config ``actual_plant``, docs/model-errors.md).

Spec section 2 makes the actual plant the nominal model with beta x
``recombination_factor``: a smooth, stationary error. The families add three departures,
each zero by default:

- ``sensor_noise``: the sensors read w x exp(sd N(0, 1)), one draw per reading and state
  variable (rho, v, P, n_e). The plant flies the true w; whatever reads a sensor
  (controllers, Q networks, predictors, the verification's Q averages) sees the reading.
  The cost is the plant's own.
- ``recombination_drift``: the factor moves linearly from ``recombination_factor`` at the
  first pass to ``end_factor`` at pass ``drift_passes``, then stays. The gap is measured
  against the plant at the end: the verification flies it, and its optimum is the
  optimum stage's at ``end_factor``.
- ``load_factor_spread``: each leg of the flight flies load factor k + spread x U(-1, 1),
  a quantity outside w, so the same (w, alpha) gives other outcomes from leg to leg. The
  verification flies k itself.

Every draw here has its own stream seeded by the config seed alone, so a seed's methods
meet the same loads and the same verification readings, and no draw of the flight or the
exploration moves (a family's run differs from the reference run in the family alone).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import Config
from .plant import Plant

NOISE_STREAM, LOAD_STREAM, CHECK_NOISE_STREAM = 101, 102, 103
"""The second key of each family's random stream, ``default_rng([seed, key])``: apart
from every other stream of the package."""


def plant_variant(config: Config, recombination_factor: float | None = None,
                  load_factor: float | None = None) -> Plant:
    """The actual plant of ``config`` with its recombination factor or load factor
    replaced (None: as configured)."""
    ap, ch = config.actual_plant, config.channel
    if recombination_factor is not None:
        ap = dataclasses.replace(ap, recombination_factor=recombination_factor)
    if load_factor is not None:
        ch = dataclasses.replace(ch, load_factor=load_factor)
    return Plant(dataclasses.replace(config, actual_plant=ap, channel=ch), "actual")


class ModelError:
    """The actual plant's departures for one flight of ``config`` (module docstring)."""

    def __init__(self, config: Config, steps: int):
        self.config = config
        ap = config.actual_plant
        self.departures = ap.departures
        """The config's departures ({} for the reference: recombination x factor alone)."""
        self.verification_plant = (plant_variant(config, ap.end_factor)
                                   if ap.recombination_drift else Plant(config, "actual"))
        """The plant the verification flies (the gap's yardstick): at the drift's end."""
        self.sd = np.asarray(ap.sensor_noise, float)
        self.noisy = bool(np.any(self.sd > 0))
        self.noise_rng = np.random.default_rng([config.seed, NOISE_STREAM])
        leg = config.online.leg_steps
        legs = -(-max(steps, 1) // leg)
        k = config.channel.load_factor
        loads = k + ap.load_factor_spread * np.random.default_rng(
            [config.seed, LOAD_STREAM]).uniform(-1.0, 1.0, legs)
        self.leg_loads = loads if ap.load_factor_spread else None
        """(legs,) the load factor of each leg, or None."""
        self._load_plants = ({} if self.leg_loads is None else
                             {j: plant_variant(config, load_factor=float(v))
                              for j, v in enumerate(loads)})

    def recombination_factor(self, step: int) -> float:
        """The actual recombination factor of pass ``step`` (0-based)."""
        ap = self.config.actual_plant
        return ap.recombination_factor + ap.recombination_drift * min(
            step / ap.drift_passes, 1.0)

    def flight_plant(self, step: int) -> Plant:
        """The plant pass ``step`` flies."""
        if self.leg_loads is not None:
            return self._load_plants[step // self.config.online.leg_steps]
        if self.config.actual_plant.recombination_drift:
            return plant_variant(self.config, self.recombination_factor(step))
        return self.verification_plant

    def flight_physics(self, steps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(beta (n,) m^3/s, load factor (n,)) of the plants passes ``steps`` fly: the
        values of :meth:`flight_plant`'s plants, for the rollout of many passes at once."""
        steps = np.asarray(steps, dtype=np.int64)
        recombination = self.config.plasma.recombination
        if self.config.actual_plant.recombination_drift and self.leg_loads is None:
            beta = np.array([recombination * self.recombination_factor(int(k)) for k in steps])
        else:
            beta = np.full(len(steps), recombination
                           * self.config.actual_plant.recombination_factor)
        if self.leg_loads is not None:
            load = self.leg_loads[steps // self.config.online.leg_steps]
        else:
            load = np.full(len(steps), self.config.channel.load_factor)
        return beta, load

    def flight_noise(self, batch: int) -> np.ndarray | None:
        """(batch, sensors, 4) multiplicative readings' noise of the passes to come, or
        None without sensor noise (nothing drawn)."""
        if not self.noisy:
            return None
        return self._noise(self.noise_rng, batch)

    def check_noise(self, points: int) -> np.ndarray | None:
        """The verification's readings' noise: one draw per run, the same at every
        verification (so that the learning curve shows the controllers' change, not a
        new draw), and for every method of a seed."""
        if not self.noisy:
            return None
        return self._noise(np.random.default_rng([self.config.seed, CHECK_NOISE_STREAM]),
                           points)

    def _noise(self, rng: np.random.Generator, batch: int) -> np.ndarray:
        sensors = self.config.channel.sensors
        return np.exp(self.sd * rng.standard_normal((batch, sensors, 4)))
