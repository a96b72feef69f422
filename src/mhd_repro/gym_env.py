"""The channel as a Gymnasium environment: one episode is one pass at one flight
condition, one step per section (controller i's view of Sec. IV).

Registered as ``mhd_repro/Channel-v0`` on import, for ``gymnasium.make``.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces

from .config import Config, load_config
from .online.flight import Trajectory, trajectory
from .design.networks import N_BASIS, basis_currents, gaussian_basis
from .physics.model_error import ModelError
from .physics.plant import Plant, mach_number

ALPHA_MIN = 1e-3
"""Smallest basis weight alpha, A/m^2: below it a section's beam is off in effect (the
same floor as ``design.baseline_policy.uniform_log_alpha``)."""


class ChannelEnv(gymnasium.Env):
    """Four steps through the channel: observe w_i at sensor i, set section i's currents.

    Parameters
    ----------
    config : Config, str, Path or None
        The experiment config (default ``config/config.yaml``).
    plant : {"nominal", "actual"}
        The nominal model or the actual plant (spec section 2).
    flight : {"envelope", "trajectory"}
        "envelope": each reset draws altitude and Mach uniformly over the envelope.
        "trajectory": each reset takes the next time step of the on-line flight (spec
        section 6, ``online.flight.trajectory``): legs of ``online.leg_steps`` passes,
        Mach 7.2 -> 8.8 then back, one altitude per leg; a seeded reset restarts it.

    observation : {"raw", "standardised"}
        "raw": w_i = [rho (kg/m^3), v (m/s), P (Pa), n_e (1/m^3)], float64 (4,), in SI
        units as the plant uses them; bounds (0, inf): the model sets no upper limit.
        "standardised" (what off-the-shelf agents expect): (log w_i - mean) / sd with the
        mean and sd of log w at sensor i over passes of the nominal model
        (:func:`log_state_statistics`), clipped to [-10, 10], then the section the next
        action sets, one-hot (4,): float64 (8,). n_e spans 1e12-1e18 1/m^3 along the
        channel beside rho near 1e-2 kg/m^3; logs put them on one scale, and the one-hot
        tells a single policy which section it is setting. After the last step (or at a
        choke) the one-hot is all zeros.
        Where the flow chokes the last observation is the state at the choke (M = M_choke).
    action : {"log_alpha", "normalised"}
        "log_alpha": log alpha_i, float64 (5,), in [log ALPHA_MIN, log current_max]: one
        weight at current_max already gives the largest current at its centre (Eq. 4 then
        clamps). "normalised": the same box mapped linearly onto [-1, 1].
        Actions outside are clipped to the box; a wrong shape or a non-finite value raises.

    Reward: -U_i, the section's utility (Eq. 3); the exit terms (exit-Mach error, or the
    choke penalty where the flow chokes) sit in the last step. An episode terminates at
    the exit or at a choke; it is never truncated.

    passes : int or None
        With ``plant="actual"`` and a model-error family in the config
        (``actual_plant``: sensor noise, a recombination drift, a load per leg;
        ``physics/model_error.py``), the flight's length in passes, for the family's draws:
        the trajectory's pass p flies ``ModelError.flight_plant(p)`` and its sensors read
        w x the family's noise of that pass (the plant flies the true w); a condition given
        in ``options`` or drawn over the envelope flies the plant the verification flies.
        A seeded reset restarts the family's draws with the flight. Without a family
        (the reference: recombination x factor alone) nothing changes and nothing is drawn.

    ``reset(options={"altitude_km": a, "mach": m})`` flies that condition (inside the
    envelope) instead; ``"readings_noise"`` (sensors, 4) may be added to read its sensors
    with that multiplicative noise (the verification's draw, :meth:`verification_noise`).
    Info: "altitude_km", "mach", "section" (the section the next action sets, 0-3; after
    the last step the number of sections flown); each step adds
    "currents" (25,) A/m^2 and "choked", at a choke "x_choke" (m from the inlet), and at
    the end "exit_mach" (at the exit, or M_choke).
    """

    metadata = {"render_modes": []}
    FLIGHTS = ("envelope", "trajectory")

    OBSERVATIONS = ("raw", "standardised")
    ACTIONS = ("log_alpha", "normalised")
    CLIP = 10.0
    """Standardised observations are clipped to +-CLIP (a choke's state can be far out)."""

    def __init__(self, config: Config | str | Path | None = None, plant: str = "nominal",
                 flight: str = "envelope", observation: str = "raw",
                 action: str = "log_alpha", passes: int | None = None):
        self.config = config if isinstance(config, Config) else load_config(config)
        self.plant = Plant(self.config, plant)
        self._passes = passes
        self._errors = (self._model_error() if plant == "actual"
                        and self.config.actual_plant.departures else None)
        self._episode_plant, self._noise, self._pass = self.plant, None, 0
        for name, value, known in (("flight", flight, self.FLIGHTS),
                                   ("observation", observation, self.OBSERVATIONS),
                                   ("action", action, self.ACTIONS)):
            if value not in known:
                raise ValueError(f"unknown {name} '{value}': choose one of {', '.join(known)}")
        self.flight, self.observation, self.action = flight, observation, action
        self.sections = self.config.channel.sensors - 1
        lim = self.config.limits
        # the controllers' fixed Gaussian layer: the currents of a given log alpha (Eq. 4)
        self._basis = gaussian_basis(self.config.groups_per_section)
        self._log_alpha_box = (np.log(ALPHA_MIN), np.log(lim.current_max))
        if observation == "raw":
            self.observation_space = spaces.Box(0.0, np.inf, (4,), np.float64)
        else:
            self._mean, self._sd = log_state_statistics(self.config)
            low = np.r_[np.full(4, -self.CLIP), np.zeros(self.sections)]
            high = np.r_[np.full(4, self.CLIP), np.ones(self.sections)]
            self.observation_space = spaces.Box(low, high, dtype=np.float64)
        if action == "log_alpha":
            self.action_space = spaces.Box(*self._log_alpha_box, (N_BASIS,), np.float64)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, (N_BASIS,), np.float64)
        self._trajectory: Trajectory | None = None
        self._time_step = 0
        self._done = True   # no episode until reset()

    def _model_error(self) -> ModelError:
        if self._passes is None or self._passes < 1:
            raise ValueError("the actual plant with a model-error family needs passes=N, "
                             "the flight's length, for the family's draws")
        return ModelError(self.config, self._passes)

    def verification_noise(self, points: int) -> np.ndarray | None:
        """(points, sensors, 4) the verification's readings' noise, or None."""
        return None if self._errors is None else self._errors.check_noise(points)

    def _episode(self, options: dict | None) -> None:
        """The plant this episode flies and its readings' noise (the model-error family's)."""
        if self._errors is None:
            return
        if options or self.flight == "envelope":
            self._episode_plant = self._errors.verification_plant
            self._noise = None if not options else options.get("readings_noise")
            return
        if self._pass >= self._passes:
            # a vectorised env resets once more after the last pass: allowed, never flown
            self._episode_plant, self._noise = None, None
            self._pass += 1
            return
        self._episode_plant = self._errors.flight_plant(self._pass)
        noise = self._errors.flight_noise(1)
        self._noise = None if noise is None else noise[0]
        self._pass += 1

    def _condition(self, options: dict | None) -> tuple[float, float]:
        """(altitude km, Mach) of this episode."""
        env = self.config.envelope
        if options:
            if set(options) - {"readings_noise"} != {"altitude_km", "mach"}:
                raise ValueError("options must give exactly 'altitude_km' and 'mach' "
                                 f"(and optionally 'readings_noise'), got {sorted(options)}")
            for key, unit in (("altitude_km", " km"), ("mach", "")):
                lo, hi = getattr(env, key)
                if not lo <= options[key] <= hi:
                    raise ValueError(f"{key} {options[key]} is outside the envelope "
                                     f"[{lo}, {hi}]{unit}")
            return float(options["altitude_km"]), float(options["mach"])
        if self.flight == "envelope":
            return (float(self.np_random.uniform(*env.altitude_km)),
                    float(self.np_random.uniform(*env.mach)))
        if self._trajectory is None or self._time_step == len(self._trajectory.mach):
            # two legs at a time (up, then down): the draws continue trajectory()'s sequence
            self._trajectory = trajectory(self.config, 2 * self.config.online.leg_steps,
                                          self.np_random)
            self._time_step = 0
        k, self._time_step = self._time_step, self._time_step + 1
        return float(self._trajectory.altitude_km[k]), float(self._trajectory.mach[k])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._trajectory = None   # a seeded reset restarts the flight
            if self._errors is not None:
                self._errors, self._pass = self._model_error(), 0
        self._altitude, self._mach = self._condition(options)
        self._episode(options)
        self._state = self.plant.inlet(self._altitude, self._mach)
        self._section, self._done = 0, False
        return self._observe(self._state[0]), self._info()

    def _observe(self, w: np.ndarray) -> np.ndarray:
        """The observation of state ``w`` (4,) read at sensor ``self._section``."""
        if self.observation == "raw":
            return w.copy() if self._noise is None else w * self._noise[self._section]
        onehot = np.zeros(self.sections)
        if self._section < self.sections and not self._done:
            onehot[self._section] = 1.0
        row = min(self._section, self.sections)
        if self._noise is not None:
            w = w * self._noise[row]                 # the sensor's reading
        z = np.clip((np.log(w) - self._mean[row]) / self._sd[row], -self.CLIP, self.CLIP)
        return np.r_[z, onehot]

    def _info(self) -> dict:
        return {"altitude_km": self._altitude, "mach": self._mach, "section": self._section}

    def step(self, action):
        if self._done:
            raise RuntimeError("no episode running: call reset()")
        action = np.asarray(action, float)
        if action.shape != self.action_space.shape or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be a finite log alpha of shape "
                             f"{self.action_space.shape}, got {action!r}")
        z = np.clip(action, self.action_space.low, self.action_space.high)
        if self.action == "normalised":
            lo, hi = self._log_alpha_box
            z = lo + (z + 1.0) * 0.5 * (hi - lo)
        currents = basis_currents(z[None], self._basis, self.config.limits.current_max)
        plant = self._episode_plant
        if plant is None:
            raise ValueError(f"pass {self._pass} of a flight built for passes="
                             f"{self._passes}: the model-error family's draws end there")
        state, utility, choked, x_choke = plant.section(self._state, currents, self._section)
        if choked[0]:
            # the section's own pass again, for the state where it choked
            state = plant.propagate(self._state, currents).choke_state
        self._state, self._section = state, self._section + 1
        terminated = self._done = bool(choked[0]) or self._section == self.sections
        info = {**self._info(), "currents": currents[0], "choked": bool(choked[0])}
        if choked[0]:
            info["x_choke"] = float(x_choke[0])
        if terminated:
            info["exit_mach"] = float(mach_number(state[0], plant.gamma))
        return self._observe(state[0]), float(-utility[0]), terminated, False, info


def log_state_statistics(config: Config) -> tuple[np.ndarray, np.ndarray]:
    """(sensors, 4) mean and sd of log w at each sensor, from the nominal model's passes
    at the envelope's corners and centre under uniform currents of 1, 11 and 60 A/m^2
    (the observation's standardisation: fixed by the config, the same for every seed and
    never fitted on the actual plant). The sd is floored at 0.05 (the inlet's n_e is the
    same everywhere)."""
    plant = Plant(config, "nominal")
    env = config.envelope
    alt = np.array([env.altitude_km[0], env.altitude_km[0], env.altitude_km[1],
                    env.altitude_km[1], np.mean(env.altitude_km)])
    mach = np.array([env.mach[0], env.mach[1], env.mach[0], env.mach[1], np.mean(env.mach)])
    currents = np.array([1.0, 11.0, 60.0])
    groups = config.channel.groups
    inlet = np.repeat(plant.inlet(alt, mach), len(currents), axis=0)
    profile = np.repeat(np.tile(currents, len(alt))[:, None], groups, axis=1)
    states = np.log(plant.run(inlet, profile).sensor_states)     # (passes, sensors, 4)
    return np.nanmean(states, axis=0), np.maximum(np.nanstd(states, axis=0), 0.05)


gymnasium.register(id="mhd_repro/Channel-v0", entry_point=ChannelEnv)
