"""The channel as a Gymnasium environment: one episode is one pass at one flight
condition, one step per section (controller i's view of Sec. IV).

Registered as ``mhd_repro/Channel-v0`` on import, for ``gymnasium.make``.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium
import numpy as np
import torch
from gymnasium import spaces

from .design.closed_loop import section_currents
from .config import Config, load_config
from .online.flight import Trajectory, trajectory
from .design.networks import N_BASIS, Controller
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

    Observation: w_i = [rho (kg/m^3), v (m/s), P (Pa), n_e (1/m^3)], float64 (4,), in SI
    units as the plant uses them; bounds (0, inf): the model sets no upper limit. Where
    the flow chokes the last observation is the state at the choke (M = M_choke).

    Action: log alpha_i, float64 (5,), in [log ALPHA_MIN, log current_max]: one weight at
    current_max already gives the largest current at its centre (Eq. 4 then clamps).
    Actions outside are clipped to the box; a wrong shape or a non-finite value raises.

    Reward: -U_i, the section's utility (Eq. 3); the exit terms (exit-Mach error, or the
    choke penalty where the flow chokes) sit in the last step. An episode terminates at
    the exit or at a choke; it is never truncated.

    ``reset(options={"altitude_km": a, "mach": m})`` flies that condition (inside the
    envelope) instead. Info: "altitude_km", "mach", "section" (the section the next action
    sets, 0-3; after the last step the number of sections flown); each step adds
    "currents" (25,) A/m^2 and "choked", at a choke "x_choke" (m from the inlet), and at
    the end "exit_mach" (at the exit, or M_choke).
    """

    metadata = {"render_modes": []}
    FLIGHTS = ("envelope", "trajectory")

    def __init__(self, config: Config | str | Path | None = None, plant: str = "nominal",
                 flight: str = "envelope"):
        self.config = config if isinstance(config, Config) else load_config(config)
        self.plant = Plant(self.config, plant)
        if flight not in self.FLIGHTS:
            raise ValueError(f"unknown flight '{flight}': choose one of "
                             f"{', '.join(self.FLIGHTS)}")
        self.flight = flight
        self.sections = self.config.channel.sensors - 1
        lim = self.config.limits
        # only its fixed Gaussian layer is used: the currents of a given log alpha (Eq. 4)
        self._basis = Controller(torch.Generator(), groups=self.config.groups_per_section,
                                 current_max=lim.current_max)
        self.observation_space = spaces.Box(0.0, np.inf, (4,), np.float64)
        self.action_space = spaces.Box(np.log(ALPHA_MIN), np.log(lim.current_max),
                                       (N_BASIS,), np.float64)
        self._trajectory: Trajectory | None = None
        self._time_step = 0
        self._done = True   # no episode until reset()

    def _condition(self, options: dict | None) -> tuple[float, float]:
        """(altitude km, Mach) of this episode."""
        env = self.config.envelope
        if options:
            if set(options) != {"altitude_km", "mach"}:
                raise ValueError("options must give exactly 'altitude_km' and 'mach', "
                                 f"got {sorted(options)}")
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
        self._altitude, self._mach = self._condition(options)
        self._state = self.plant.inlet(self._altitude, self._mach)
        self._section, self._done = 0, False
        return self._state[0].copy(), self._info()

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
        currents = section_currents(self._basis, z[None])
        state, utility, choked, x_choke = self.plant.section(self._state, currents,
                                                              self._section)
        if choked[0]:
            # the section's own pass again, for the state where it choked
            state = self.plant.propagate(self._state, currents).choke_state
        self._state, self._section = state, self._section + 1
        terminated = self._done = bool(choked[0]) or self._section == self.sections
        info = {**self._info(), "currents": currents[0], "choked": bool(choked[0])}
        if choked[0]:
            info["x_choke"] = float(x_choke[0])
        if terminated:
            info["exit_mach"] = float(mach_number(state[0], self.plant.gamma))
        return state[0].copy(), float(-utility[0]), terminated, False, info


gymnasium.register(id="mhd_repro/Channel-v0", entry_point=ChannelEnv)
