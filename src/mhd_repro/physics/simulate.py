"""``mhd-repro simulate``: one pass through the channel at a flight condition.

The user speaks km, Mach and A/m^2; everything inside is SI. Beyond the plant's own
result (exit Mach, Eq. 3 cost, choking, sensors, section utilities) this reports the
generator's power budget from the energy balance of the channel: with constant area,
rho v A h0 changes only by S_E = Q_b - P_el (spec section 1), so

    P_electrical = P_beam - mdot (h0(x_end) - h0(0)),   h0 = gamma/(gamma-1) P/rho + v^2/2,

exact to the integrator's accuracy, and P_beam = (eps_b / Z) A * integral of j_b dx is
exact for the piecewise-constant currents.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

import numpy as np

from .atmosphere import ALTITUDE_RANGE_M
from ..config import Config, load_config
from .plant import Plant, PassResult, mach_number


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--altitude", type=float, required=True, metavar="KM",
                        help="geometric altitude, km (US Standard Atmosphere 1976)")
    parser.add_argument("--mach", type=float, required=True, metavar="M",
                        help="flight Mach number, > 1")
    parser.add_argument("--current", required=True, metavar="VALUE_OR_FILE",
                        help="beam current density j_b, A/m^2: one number for every group, "
                             "or a file with one value per group (one per line or CSV)")
    parser.add_argument("--plant", choices=Plant.KINDS, default="nominal",
                        help="nominal model or the actual plant (default: nominal)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object instead of the human-readable summary")
    parser.add_argument("--profile", action="store_true",
                        help="also give the state at every group boundary along the channel")


def read_currents(value: str, config: Config) -> np.ndarray:
    """Beam currents, shape (groups,), A/m^2, from a number or a file of ``groups`` numbers.

    Raises ValueError (or FileNotFoundError) with a message naming the problem.
    """
    groups = config.channel.groups
    try:
        currents = np.full(groups, float(value))
        source = f"--current {value}"
    except ValueError:
        path = Path(value)
        if not path.is_file():
            raise FileNotFoundError(
                f"--current '{value}' is neither a number nor an existing file") from None
        tokens = [t for line in path.read_text().splitlines()
                  if not line.lstrip().startswith("#") for t in re.split(r"[,\s]+", line) if t]
        try:
            currents = np.array([float(t) for t in tokens])
        except ValueError as err:
            raise ValueError(f"current file {path}: {err}") from None
        if len(currents) != groups:
            raise ValueError(f"current file {path} has {len(currents)} values, "
                             f"expected {groups} (one per beam group)")
        source = f"current file {path}"
    lim = config.limits
    if not np.all(np.isfinite(currents)):
        raise ValueError(f"{source}: beam currents must be finite numbers")
    bad = np.flatnonzero((currents < lim.current_min) | (currents > lim.current_max))
    if bad.size:
        where = (f" (group {bad[0] + 1} is {currents[bad[0]]:g})"
                 if source.startswith("current file") else "")
        raise ValueError(f"{source}: beam currents must lie in [{lim.current_min:g}, "
                         f"{lim.current_max:g}] A/m^2{where}")
    return currents


def check_flight_condition(altitude_km: float, mach: float) -> None:
    """Raise ValueError unless the flight condition lies inside the models' range."""
    lo, hi = (a / 1e3 for a in ALTITUDE_RANGE_M)
    if not (math.isfinite(altitude_km) and lo <= altitude_km <= hi):
        raise ValueError(f"--altitude {altitude_km:g} km is outside the US Standard "
                         f"Atmosphere 1976 ({lo:g} to {hi:g} km)")
    if not (math.isfinite(mach) and mach > 1.0):
        raise ValueError(f"--mach {mach:g}: the flight Mach number must be > 1 "
                         "(the channel model is supersonic)")


def _num(x) -> float | None:
    x = float(x)
    return None if math.isnan(x) else x


def summary(result: PassResult, budget: dict[str, float], gamma: float) -> dict:
    """The pass as a JSON-ready mapping (NaN -> None)."""
    out = {
        "exit_mach": _num(result.exit_mach[0]),
        "cost": _num(result.cost[0]),
        "choked": bool(result.choked[0]),
        "x_choke": _num(result.x_choke[0]),
        "sensor_mach": [_num(m) for m in result.sensor_mach[0]],
        "section_utility": [_num(u) for u in result.section_utility[0]],
        "mass_flow_kg_s": budget["mass_flow"],
        "beam_power_w": budget["beam_power"],
        "electrical_power_w": budget["electrical_power"],
    }
    if result.profiles is not None:
        w = result.profiles[0]
        out["profile"] = {"x_m": result.x.tolist(),
                          **{k: [_num(v) for v in w[:, i]]
                             for i, k in enumerate(("rho", "v", "P", "n_e"))},
                          "mach": [_num(m) for m in mach_number(w, gamma)]}
    return out


def _human(args, result: dict, config: Config, currents: np.ndarray) -> str:
    j = (f"{currents[0]:g} A/m^2 in all groups" if np.all(currents == currents[0])
         else f"{currents.min():g} to {currents.max():g} A/m^2 (mean {currents.mean():.4g})")
    fmt = lambda v, spec: "-" if v is None else format(v, spec)   # noqa: E731
    sensors = "  ".join(f"{x:.2f} m: {fmt(m, '.5f')}"
                        for x, m in zip(config.sensor_positions, result["sensor_mach"]))
    lines = [
        f"{args.plant} plant, {args.altitude:g} km, M_inf {args.mach:g}, j_b {j}",
        f"exit Mach            {result['exit_mach']:.5f}",
        f"cost J (Eq. 3)       {result['cost']:.5f}",
        "choked               " + (f"yes, at x = {result['x_choke']:.4f} m"
                                   if result["choked"] else "no"),
        f"sensor Mach          {sensors}",
        "section utility      " + "  ".join(f"U{i + 1}: {fmt(u, '.5f')}"
                                           for i, u in enumerate(result["section_utility"])),
        f"mass flow            {result['mass_flow_kg_s']:.4f} kg/s",
        f"electrical power     {result['electrical_power_w'] / 1e6:.4f} MW (extracted)",
        f"beam power           {result['beam_power_w'] / 1e6:.4f} MW",
    ]
    if "profile" in result:
        p = result["profile"]
        lines.append(f"{'x (m)':>8} {'j_b (A/m^2)':>12} {'Mach':>9} {'P (Pa)':>11} "
                     f"{'n_e (1/m^3)':>12}")
        for i, x in enumerate(p["x_m"]):
            jb = currents[min(i, len(currents) - 1)]
            lines.append(f"{x:8.3f} {jb:12.4g} {fmt(p['mach'][i], '9.5f'):>9} "
                         f"{fmt(p['P'][i], '11.2f'):>11} {fmt(p['n_e'][i], '12.4e'):>12}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config, args.overrides)
    check_flight_condition(args.altitude, args.mach)
    currents = read_currents(args.current, config)
    plant = Plant(config, args.plant)
    inlet = plant.inlet(args.altitude, args.mach)
    result = plant.run(inlet, currents[None], profiles=args.profile)
    budget = plant.power_budget(plant.propagate(inlet, currents[None]), currents)
    out = summary(result, budget, plant.gamma)
    print(json.dumps(out) if args.json else _human(args, out, config, currents))
    return 0
