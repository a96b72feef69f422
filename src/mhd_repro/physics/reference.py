"""Reference integration with ``scipy.integrate.solve_ivp``: the yardstick of the plant.

Same equations as ``kernels.rhs`` (one source of physics), integrated by LSODA at
rtol 1e-10 and restarted at every group boundary, where the current jumps. A terminal
event stops the pass where M reaches M_choke. Slow (about a second per pass); used by
the validation stage, the benchmark and the tests, never in learning.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from .kernels import rhs
from .plant import Plant, PassResult, mach_number, split_section_utilities

RTOL = 1e-10
ATOL = np.array([1e-16, 1e-10, 1e-10, 1e0, 1e-14])
"""Absolute tolerances for [rho, v, P, n_e, J]: far below every state's scale."""


def reference_pass(plant: Plant, inlet: np.ndarray, currents: np.ndarray,
                   method: str = "LSODA", rtol: float = RTOL) -> PassResult:
    """One pass, shape (4,) inlet and (groups,) currents, integrated by solve_ivp.

    Returns a PassResult with batch 1 and profiles at the group boundaries.
    """
    c = plant.constants
    currents = plant.clip_currents(currents)
    ch = plant.config.channel
    mach2_choke = plant.config.limits.choke_mach ** 2
    groups = len(currents)
    states = np.full((groups + 1, 5), np.nan)
    y = np.concatenate([np.asarray(inlet, float), [0.0]])
    states[0] = y
    x_choke = np.nan
    end = y

    def choke(_x, s, *_):
        return s[0] * s[1] ** 2 / (c[0] * s[2]) - mach2_choke
    choke.terminal = True
    choke.direction = -1

    for g, j in enumerate(currents):
        x0 = g * plant.group_length
        sol = solve_ivp(lambda _x, s: rhs(s[0], s[1], s[2], s[3], j, plant.beta, c),
                        (x0, x0 + plant.group_length), y, method=method, rtol=rtol,
                        atol=ATOL, events=choke)
        end = sol.y[:, -1]
        if sol.status == 1:
            x_choke = float(sol.t_events[0][0])
            end = sol.y_events[0][0]
            break
        if not sol.success:
            raise RuntimeError(f"reference integration failed in group {g}: {sol.message}")
        y = end
        states[g + 1] = y
    exit_mach = mach_number(end[None, :4], plant.gamma)
    x_choke_arr = np.array([x_choke])
    exit_cost = plant.exit_cost(exit_mach, x_choke_arr)
    per = groups // (ch.sensors - 1)
    sensor_states = states[None, ::per, :4]
    x_end = ch.length if np.isnan(x_choke) else x_choke
    utility = split_section_utilities(states[None, ::per, 4], end[4:5], exit_cost,
                                      np.array([x_end]), ch)
    return PassResult(
        exit_mach=exit_mach, cost=end[4] + exit_cost, choked=np.array([not np.isnan(x_choke)]),
        x_choke=x_choke_arr, sensor_states=sensor_states,
        sensor_mach=mach_number(sensor_states, plant.gamma), section_utility=utility,
        x=np.linspace(0.0, ch.length, groups + 1), profiles=states[None, :, :4])
