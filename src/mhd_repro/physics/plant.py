"""The plant: steady quasi-1D MHD channel with e-beam ionization (spec sections 1-3).

State w = [rho (kg/m^3), v (m/s), P (Pa), n_e (1/m^3)], position x (m) plays the role of
time. The channel area is constant (spec), so dlnA/dx = 0 and its terms vanish from the
equations. The cost integrand of Eq. 3 is integrated as a fifth state J with the same
scheme.

Numerics. The n_e equation is stiff at high current: its relaxation length
v / (2 beta n_e) falls to about a millimetre. Classic RK4 is kept, but each step is cut
to ``relaxation_fraction`` of the local relaxation length, measured with
max(n_e, n_eq), n_eq = sqrt(ionization rate / beta), so that a step opening a group
with a higher current already sees the relaxation it is heading into. At hλ <= 0.5 RK4
is well inside its stability region (|hλ| < 2.78) and accurate to ~4e-4 per step on the
decaying transient. Steps never straddle a group boundary (the current is discontinuous
there), and near choking they shrink with the distance to M_choke. The crossing of
M_choke is located inside the step by bisection on the step length. How we know this is
right: ``reference.py`` integrates the same equations with ``solve_ivp`` (LSODA, rtol
1e-10, restarted at every group), the validation stage compares the two over the
envelope, and the tests pin the spec's reference table and the convergence order.

Everything is batched: one call integrates many passes (flight conditions x current
profiles) in parallel with numba. The numba kernels (``rhs``, the RK4 step, the step
control, the batched loop) live in ``kernels.py``; this module is the plant's Python face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels
from .atmosphere import inlet_state
from ..config import Config


def total_enthalpy(w: np.ndarray, gamma: float) -> np.ndarray:
    """h0 = gamma/(gamma-1) P/rho + v^2/2 of states w (..., 4), J/kg."""
    return gamma / (gamma - 1.0) * w[..., 2] / w[..., 0] + 0.5 * w[..., 1] ** 2


def mach_number(w: np.ndarray, gamma: float) -> np.ndarray:
    """Mach number of states w (..., >= 3): M = v / sqrt(gamma P / rho)."""
    return w[..., 1] / np.sqrt(gamma * w[..., 2] / w[..., 0])


def exit_mach_cost(mach, cost):
    """p1 (M - M_e)^2: the exit-Mach term of Eq. 3 (``cost`` the config's cost section).

    One formula for numpy arrays (``Plant.exit_cost``) and torch tensors (the design's
    V*(5), ``offline.exit_cost_torch``): the same operations in the same order.
    """
    return cost.p1 * (mach - cost.exit_mach_target) ** 2


def split_section_utilities(boundary_cost: np.ndarray, end_cost_integral: np.ndarray,
                            exit_cost: np.ndarray, x_end: np.ndarray, channel) -> np.ndarray:
    """(batch, sections) U_i of whole passes from the cost integral at the sensors.

    boundary_cost (batch, sensors) is the running integral of Eq. 3's integrand at each
    sensor (NaN past a choke), end_cost_integral (batch,) and x_end (batch,) m where the
    pass ends (the exit, or the choke), exit_cost (batch,) its exit terms. Each section
    takes its difference of the integral; the section where the pass ends takes its
    partial integral and the exit terms; sections past a choke stay NaN.
    """
    utility = np.diff(boundary_cost, axis=1)
    sections = channel.sensors - 1
    last = np.minimum((x_end / (channel.length / sections)).astype(int), sections - 1)
    rows = np.arange(len(last))
    utility[rows, last] = end_cost_integral - boundary_cost[rows, last] + exit_cost
    return utility


@dataclass(frozen=True)
class Segment:
    """Result of integrating a batch over consecutive groups (the kernel's raw output)."""

    states: np.ndarray
    """(batch, groups + 1, 4) state at each group boundary; NaN past a choke."""
    cost_integral: np.ndarray
    """(batch, groups + 1) running integral of Eq. 3's integrand from the segment start."""
    choked: np.ndarray
    """(batch,) bool: M fell to M_choke inside the segment."""
    x_choke: np.ndarray
    """(batch,) choke position from the segment start, m; NaN if not choked."""
    choke_state: np.ndarray
    """(batch, 4) state at the choke; NaN if not choked."""
    choke_cost_integral: np.ndarray
    """(batch,) cost integral up to the choke; NaN if not choked."""
    steps: np.ndarray
    """(batch,) RK4 steps taken."""

    @property
    def end_state(self) -> np.ndarray:
        """(batch, 4) state where the segment ends: its last boundary, or the choke."""
        return np.where(self.choked[:, None], self.choke_state, self.states[:, -1])

    @property
    def end_cost_integral(self) -> np.ndarray:
        return np.where(self.choked, self.choke_cost_integral, self.cost_integral[:, -1])


@dataclass(frozen=True)
class PassResult:
    """One pass through the whole channel per batch row."""

    exit_mach: np.ndarray
    """(batch,) Mach number at the exit, or at the choke."""
    cost: np.ndarray
    """(batch,) J of Eq. 3 (SI form of spec section 3, choking penalty included)."""
    choked: np.ndarray
    """(batch,) bool."""
    x_choke: np.ndarray
    """(batch,) choke position, m; NaN if not choked."""
    sensor_states: np.ndarray
    """(batch, sensors, 4) w at each sensor; NaN at sensors past a choke."""
    sensor_mach: np.ndarray
    """(batch, sensors) Mach number at each sensor; NaN past a choke."""
    section_utility: np.ndarray
    """(batch, sections) U_i; the exit terms belong to the section where the pass ends,
    sections downstream of a choke are NaN (no state, no utility)."""
    x: np.ndarray | None = None
    """(groups + 1,) group boundaries, m (profiles only)."""
    profiles: np.ndarray | None = None
    """(batch, groups + 1, 4) state at each group boundary (profiles only)."""


class Plant:
    """The channel with one recombination coefficient: the nominal model or the actual plant.

    Parameters
    ----------
    config : Config
        The experiment config (spec values).
    kind : {"nominal", "actual"}
        "actual" multiplies beta by ``actual_plant.recombination_factor`` (spec section 2).
    """

    KINDS = ("nominal", "actual")

    def __init__(self, config: Config, kind: str = "nominal"):
        if kind not in self.KINDS:
            raise ValueError(f"unknown plant '{kind}': choose one of {', '.join(self.KINDS)}")
        self.config = config
        self.kind = kind
        ch, pl = config.channel, config.plasma
        self.beta = pl.recombination * (config.actual_plant.recombination_factor
                                        if kind == "actual" else 1.0)
        self.gamma = config.gas.gamma
        self.group_length = ch.length / ch.groups
        self.constants = kernels.pack_constants(config)
        """The kernels' constants vector (``kernels.pack_constants``)."""
        self.exit_constants = kernels.pack_exit(config)
        """The exit terms' constants (``kernels.pack_exit``)."""

    # -- building blocks -------------------------------------------------------------
    def inlet(self, altitude_km, mach) -> np.ndarray:
        """(batch, 4) free-stream inlet state at altitude (km) and flight Mach."""
        return inlet_state(np.asarray(altitude_km, float) * 1e3, mach,
                           self.config.plasma.inlet_electron_density)

    def clip_currents(self, currents) -> np.ndarray:
        """Currents as a float array clipped to [current_min, current_max] A/m^2."""
        currents = np.asarray(currents, float)
        if not np.all(np.isfinite(currents)):
            raise ValueError("beam currents must be finite")
        lim = self.config.limits
        return np.clip(currents, lim.current_min, lim.current_max)

    def propagate(self, state: np.ndarray, currents: np.ndarray) -> Segment:
        """Integrate a batch over consecutive groups.

        Parameters
        ----------
        state : ndarray, shape (batch, 4)
            w at the first group's upstream boundary.
        currents : ndarray, shape (batch, groups)
            j_b of each group, A/m^2 (clipped to the allowed range).
        """
        state = np.ascontiguousarray(np.atleast_2d(state), float)
        currents = np.ascontiguousarray(np.atleast_2d(self.clip_currents(currents)))
        batch, groups = currents.shape
        if state.shape != (batch, 4):
            raise ValueError(f"state must have shape ({batch}, 4), got {state.shape}")
        if not np.all(np.isfinite(state)):
            raise ValueError("start states must be finite (mask choked passes first)")
        states = np.empty((batch, groups + 1, 5))
        choked = np.zeros(batch, bool)
        x_choke = np.full(batch, np.nan)
        choke_state = np.full((batch, 5), np.nan)
        steps = np.zeros(batch, np.int64)
        kernel = (kernels.propagate_serial if batch < kernels.SERIAL_BATCH
                  else kernels.propagate)
        kernel(state, currents, np.full(batch, self.beta), self.constants,
               states, choked, x_choke, choke_state, steps)
        return Segment(states[..., :4], states[..., 4], choked, x_choke,
                       choke_state[:, :4], choke_state[:, 4], steps)

    def exit_cost(self, exit_mach: np.ndarray, x_choke: np.ndarray) -> np.ndarray:
        """Exit terms of Eq. 3: p1 (M - M_e)^2 + r2 (L - x_choke) / L where choked."""
        cost = self.config.cost
        penalty = np.where(np.isnan(x_choke), 0.0,
                           cost.r2 * (self.config.channel.length - x_choke)
                           / self.config.channel.length)
        return exit_mach_cost(exit_mach, cost) + penalty

    @staticmethod
    def _check_groups(currents, groups: int) -> None:
        # propagate() takes any number of groups; a whole pass or a section may not.
        if np.atleast_2d(currents).shape[-1] != groups:
            raise ValueError(f"currents must have {groups} groups per pass, "
                             f"got shape {np.shape(currents)}")

    # -- what the stages call --------------------------------------------------------
    def section(self, state: np.ndarray, currents: np.ndarray, index: int):
        """One section: sensor ``index`` (0-based) to sensor ``index + 1``.

        Returns ``(next_state, utility, choked, x_choke)``: next_state (batch, 4) is NaN
        where the flow choked; the utility U_i includes the exit terms if this is the last
        section or the flow choked in it; x_choke is measured from the inlet. One numba
        call (``kernels.sections``), the code the closed-loop rollouts fly.
        """
        sections = self.config.channel.sensors - 1
        if not 0 <= index < sections:
            raise ValueError(f"section index must be in 0..{sections - 1}")
        self._check_groups(currents, self.config.groups_per_section)
        state = np.ascontiguousarray(np.atleast_2d(state), float)
        currents = np.ascontiguousarray(np.atleast_2d(self.clip_currents(currents)))
        batch = len(currents)
        if state.shape != (batch, 4):
            raise ValueError(f"state must have shape ({batch}, 4), got {state.shape}")
        if not np.all(np.isfinite(state)):
            raise ValueError("start states must be finite (mask choked passes first)")
        next_state = np.empty((batch, 4))
        utility, x_choke = np.empty(batch), np.empty(batch)
        choked = np.zeros(batch, bool)
        kernels.sections(state, currents, np.full(batch, self.beta), self.constants,
                         self.exit_constants, self.section_start(index),
                         index == sections - 1, next_state, utility, choked, x_choke)
        return next_state, utility, choked, x_choke

    def section_start(self, index: int) -> float:
        """Where section ``index`` (0-based) starts, m from the inlet."""
        return index * self.config.channel.length / (self.config.channel.sensors - 1)

    def run(self, inlet: np.ndarray, currents: np.ndarray, profiles: bool = False
            ) -> PassResult:
        """Whole passes through the channel.

        Parameters
        ----------
        inlet : ndarray, shape (batch, 4)
            Inlet state w(0).
        currents : ndarray, shape (batch, groups)
            j_b of all groups, A/m^2.
        profiles : bool
            Also return the state at every group boundary.
        """
        ch = self.config.channel
        self._check_groups(currents, ch.groups)
        seg = self.propagate(inlet, currents)
        per = ch.groups // (ch.sensors - 1)
        sensor_states = seg.states[:, ::per]
        exit_mach = mach_number(seg.end_state, self.gamma)
        exit_cost = self.exit_cost(exit_mach, seg.x_choke)
        cost = seg.end_cost_integral + exit_cost
        x_end = np.where(seg.choked, seg.x_choke, ch.length)
        utility = split_section_utilities(seg.cost_integral[:, ::per], seg.end_cost_integral,
                                          exit_cost, x_end, ch)
        return PassResult(
            exit_mach=exit_mach, cost=cost, choked=seg.choked, x_choke=seg.x_choke,
            sensor_states=sensor_states,
            sensor_mach=mach_number(sensor_states, self.gamma), section_utility=utility,
            x=np.linspace(0.0, ch.length, ch.groups + 1) if profiles else None,
            profiles=seg.states if profiles else None)

    def power_budget(self, segment: Segment, currents: np.ndarray) -> dict[str, float]:
        """Mass flow (kg/s), beam and extracted electrical power (W) of one pass (batch 1).

        The electrical power comes from the energy balance over the length flown:
        P_electrical = P_beam - mdot (h0(x_end) - h0(0)).
        """
        ch = self.config.channel
        inlet, end = segment.states[0, 0], segment.end_state[0]
        mass_flow = inlet[0] * inlet[1] * ch.area
        x_end = segment.x_choke[0] if segment.choked[0] else ch.length
        edges = np.arange(ch.groups + 1) * self.group_length
        lit = np.clip(x_end - edges[:-1], 0.0, self.group_length)   # length of each group flown
        q_beam = self.config.plasma.beam_energy / ch.beam_path         # Q_b / j_b, V/m
        beam = q_beam * ch.area * float(np.sum(self.clip_currents(currents) * lit))
        delta_h0 = total_enthalpy(end, self.gamma) - total_enthalpy(inlet, self.gamma)
        return {"mass_flow": float(mass_flow), "beam_power": beam,
                "electrical_power": beam - float(mass_flow * delta_h0)}

    def uniform_costs(self, inlet: np.ndarray, currents) -> np.ndarray:
        """(batch, m) cost J of each inlet state (batch, 4) under each uniform current
        (m,) A/m^2 in all groups: the scans that start the design and the optimiser."""
        inlet = np.atleast_2d(inlet)
        currents = np.asarray(currents, float)
        n, m = len(inlet), len(currents)
        profile = np.repeat(np.tile(currents, n)[:, None], self.config.channel.groups, axis=1)
        return self.run(np.repeat(inlet, m, axis=0), profile).cost.reshape(n, m)

    def fly(self, altitude_km, mach, currents, profiles: bool = False) -> PassResult:
        """Passes at flight conditions (km, Mach) with the given currents (batch, groups)."""
        currents = np.atleast_2d(currents)
        inlet = self.inlet(altitude_km, mach)
        if len(inlet) == 1 and len(currents) > 1:
            inlet = np.repeat(inlet, len(currents), axis=0)
        return self.run(inlet, currents, profiles)

    def profile(self, altitude_km: float, mach: float, currents: np.ndarray) -> dict:
        """Mach number along the channel for one current profile, as plain lists (the
        figures of the Mach and current profiles read these from the stages' metrics).

        Returns {"x": (groups + 1,) m, "mach": (groups + 1,), "current": (groups,) A/m^2,
        "exit_mach", "cost"}; Mach is NaN past a choke.
        """
        currents = np.asarray(currents, float)
        r = self.fly(altitude_km, mach, currents[None], profiles=True)
        return {"x": r.x.tolist(), "mach": mach_number(r.profiles[0], self.gamma).tolist(),
                "current": currents.tolist(), "exit_mach": float(r.exit_mach[0]),
                "cost": float(r.cost[0])}
