"""The solve_ivp reference: self-consistent, and the plant agrees with it (spec section 1).

The spec asks for exit Mach within 1e-4 of a tight solve_ivp reference over the whole
envelope; these tests check a small sample that includes the stiff corner (27 km, M 7.2,
actual plant: densest flow, fastest recombination). The validation stage covers the grid.
"""

from __future__ import annotations

import numpy as np
import pytest

from mhd_repro.config import load_config
from mhd_repro.physics.plant import Plant
from mhd_repro.physics.reference import reference_pass
from mhd_repro.physics.validation import random_profiles

CONFIG = load_config()
GROUPS = CONFIG.channel.groups
MACH_TOLERANCE = CONFIG.raw["validation"]["mach_tolerance"]


@pytest.fixture(scope="module")
def actual() -> Plant:
    return Plant(CONFIG, "actual")


@pytest.fixture(scope="module")
def stiff_inlet(actual) -> np.ndarray:
    return actual.inlet(27.0, 7.2)[0]


@pytest.mark.parametrize("current", [80.0, 500.0])
def test_reference_is_converged_in_rtol(actual, stiff_inlet, current):
    # Measured at 80 A/m^2: |dM| 3.1e-7, |dJ| 4.6e-6; at 500 A/m^2 (chokes): |dx_choke| 6e-8.
    loose = reference_pass(actual, stiff_inlet, np.full(GROUPS, current), rtol=1e-8)
    tight = reference_pass(actual, stiff_inlet, np.full(GROUPS, current), rtol=1e-10)
    assert loose.choked[0] == tight.choked[0]
    assert loose.exit_mach[0] == pytest.approx(tight.exit_mach[0], abs=1e-6)
    assert loose.cost[0] == pytest.approx(tight.cost[0], abs=2e-5)
    if tight.choked[0]:
        assert loose.x_choke[0] == pytest.approx(tight.x_choke[0], abs=1e-6)


def test_radau_agrees_with_lsoda(actual, stiff_inlet):
    # Two different stiff methods: measured |dM| 1.5e-8, |dJ| 2.7e-7 at 40 A/m^2.
    currents = np.full(GROUPS, 40.0)
    lsoda = reference_pass(actual, stiff_inlet, currents, method="LSODA")
    radau = reference_pass(actual, stiff_inlet, currents, method="Radau")
    assert radau.exit_mach[0] == pytest.approx(lsoda.exit_mach[0], abs=1e-7)
    assert radau.cost[0] == pytest.approx(lsoda.cost[0], abs=1e-6)
    np.testing.assert_allclose(radau.sensor_states, lsoda.sensor_states, rtol=1e-7)


def _sample() -> list[tuple[str, float, float, np.ndarray]]:
    rng = np.random.default_rng(11)
    cases = [("actual", 27.0, 7.2, np.full(GROUPS, j)) for j in (40.0, 60.0, 80.0, 500.0)]
    cases.append(("actual", 27.0, 7.2, rng.uniform(40.0, 80.0, GROUPS)))
    for kind, (h, m) in zip(["nominal", "actual", "nominal", "actual"],
                            [(27.0, 8.8), (30.0, 8.0), (33.0, 7.2), (33.0, 8.8)]):
        cases.append((kind, h, m, random_profiles(rng, 1, GROUPS)[0]))
    return cases


def test_plant_matches_reference_on_a_sample():
    # Measured: |dM| <= 2.4e-6 (random 1-100 A/m^2 profiles; <= 2.5e-8 on the uniform
    # stiff corner), |dJ| <= 1.3e-4 (the p1 term amplifies dM by 2 p1 (M - M_e)),
    # |dx_choke| <= 2e-6 m.
    for kind, h, m, currents in _sample():
        plant = Plant(CONFIG, kind)
        inlet = plant.inlet(h, m)
        mine = plant.run(inlet, currents[None])
        ref = reference_pass(plant, inlet[0], currents)
        where = f"{kind} {h} km M {m}, mean j {currents.mean():.1f} A/m^2"
        assert mine.choked[0] == ref.choked[0], where
        assert abs(mine.exit_mach[0] - ref.exit_mach[0]) <= MACH_TOLERANCE, where
        assert abs(mine.cost[0] - ref.cost[0]) <= 1e-3, where
        if ref.choked[0]:
            assert abs(mine.x_choke[0] - ref.x_choke[0]) <= 1e-3, where   # spec: to 1e-3 m
        np.testing.assert_allclose(mine.section_utility, ref.section_utility, atol=1e-3,
                                   err_msg=where)
