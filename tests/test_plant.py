"""Physics and behaviour of the batched plant (spec sections 1-3).

Tolerances are measured, then given a margin; each comment says what was measured.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mhd_repro.config import from_mapping, load_config
from mhd_repro.physics.plant import Plant
from mhd_repro.physics.validation import conservation_residuals, random_profiles

CONFIG = load_config()
GROUPS = CONFIG.channel.groups
PER = CONFIG.groups_per_section
CORNERS = [(27.0, 7.2), (30.0, 8.0), (33.0, 8.8)]


@pytest.fixture(scope="module")
def nominal() -> Plant:
    return Plant(CONFIG, "nominal")


@pytest.fixture(scope="module")
def actual() -> Plant:
    return Plant(CONFIG, "actual")


def uniform(current: float, batch: int = 1) -> np.ndarray:
    return np.full((batch, GROUPS), float(current))


def test_inlet_mach_is_flight_mach(nominal):
    altitude = np.array([27.0, 30.0, 33.0, 31.3])
    mach = np.array([7.2, 8.0, 8.8, 7.77])
    result = nominal.fly(altitude, mach, uniform(11.0, 4))
    np.testing.assert_allclose(result.sensor_mach[:, 0], mach, rtol=1e-14)


def _stiff_profiles(seed: int = 2) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.vstack([uniform(11.0), uniform(60.0), random_profiles(rng, 3, GROUPS),
                      uniform(500.0)])


@pytest.mark.parametrize("kind", Plant.KINDS)
def test_mass_flux_constant(kind):
    # rho v A is conserved by the equations; RK4 keeps it only to its truncation error.
    # Measured worst case over these profiles: 1.1e-8 (33 km, random 1-100 A/m^2 profile,
    # nominal); the validation grid's worst is 1.2e-8. 1e-7 leaves a 10x margin.
    plant = Plant(CONFIG, kind)
    currents = _stiff_profiles()
    for h, m in CORNERS:
        inlet = np.repeat(plant.inlet(h, m), len(currents), axis=0)
        assert conservation_residuals(plant, inlet, currents)["mass_flux"].max() < 1e-7


def test_mass_flux_deviation_is_truncation_error():
    # Halving the step control must shrink the deviation like h^4 (measured x17.1, x16.4), so it
    # is the integrator's error, not a missing term in the equations.
    currents = _stiff_profiles()[2:3]
    deviation = []
    for scale in (1.0, 0.5):
        it = CONFIG.integrator
        scaled = dataclasses.replace(it, relaxation_fraction=it.relaxation_fraction * scale,
                                     transient_fraction=it.transient_fraction * scale)
        plant = Plant(dataclasses.replace(CONFIG, integrator=scaled), "nominal")
        deviation.append(conservation_residuals(plant, plant.inlet(33.0, 8.8),
                                                currents)["mass_flux"][0])
    assert deviation[0] / deviation[1] > 10.0


@pytest.mark.parametrize("kind", Plant.KINDS)
def test_total_enthalpy_changes_by_the_net_energy_source(kind):
    # h0(x) - h0(0) = int S_E / (rho v) dx, the integral read from the cost integral.
    # Measured worst relative residual: 1.5e-9 (33 km, random profile).
    plant = Plant(CONFIG, kind)
    currents = _stiff_profiles()
    for h, m in CORNERS:
        inlet = np.repeat(plant.inlet(h, m), len(currents), axis=0)
        assert conservation_residuals(plant, inlet, currents)["energy"].max() < 1e-8


@pytest.mark.parametrize("altitude_km, mach", CORNERS)
def test_zero_current_gives_no_interaction(nominal, altitude_km, mach):
    # Without electrons the flow is untouched: M and J stay as they are to round-off.
    inlet = nominal.inlet(altitude_km, mach)
    inlet[:, 3] = 0.0
    dark = nominal.run(inlet, uniform(0.0))
    assert dark.exit_mach[0] == pytest.approx(mach, abs=1e-12)
    exit_term = CONFIG.cost.p1 * (dark.exit_mach[0] - CONFIG.cost.exit_mach_target) ** 2
    assert dark.cost[0] == pytest.approx(exit_term, abs=1e-12)


@pytest.mark.parametrize("altitude_km, mach", CORNERS)
def test_seed_electrons_alone_interact_weakly_and_linearly(nominal, altitude_km, mach):
    # Only the seed n_e = 1e12 1/m^3 conducts (and barely recombines over 3 m): measured
    # |dM| = 1.9e-5, 5.8e-5, 1.7e-4 at 27, 30, 33 km, and a net-power term of -7e-6 to
    # -6e-5. The interaction is first order in sigma, so halving the seed halves it.
    inlet = nominal.inlet(altitude_km, mach)
    half = inlet.copy()
    half[:, 3] *= 0.5
    seeded, halved = nominal.run(np.vstack([inlet, half]), uniform(0.0, 2)).exit_mach
    assert 0.0 < mach - seeded < 3e-4
    assert (mach - seeded) / (mach - halved) == pytest.approx(2.0, rel=2e-3)


def test_exit_mach_falls_with_current_until_choking(nominal):
    currents = np.arange(0.0, 31.0)
    result = nominal.fly(30.0, 8.0, np.repeat(currents[:, None], GROUPS, axis=1))
    flowing = ~result.choked
    assert flowing[0] and result.choked[-1]
    first_choke = np.argmax(result.choked)
    assert np.all(result.choked[first_choke:])          # once choked, more current chokes too
    assert np.all(np.diff(result.exit_mach[flowing]) < 0)
    assert np.all(np.diff(result.x_choke[first_choke:]) < 0)   # and it chokes earlier


@pytest.mark.parametrize("profile", ["uniform 60", "random"])
def test_integrator_converges_at_order_four(profile):
    # Self-convergence (no reference needed): the differences between successive halvings
    # of the step control fall by 2^p. Measured p = 4.06, 4.07, 3.97 (uniform 60 A/m^2)
    # and 4.19, 4.06, 4.00 (random 1-100 A/m^2) at 27 km, M 7.2, actual plant.
    currents = (uniform(60.0) if profile == "uniform 60"
                else random_profiles(np.random.default_rng(0), 1, GROUPS))
    exit_mach = []
    for k in range(5):
        it = CONFIG.integrator
        scaled = dataclasses.replace(it, relaxation_fraction=it.relaxation_fraction * 2.0 ** -k,
                                     transient_fraction=it.transient_fraction * 2.0 ** -k)
        plant = Plant(dataclasses.replace(CONFIG, integrator=scaled), "actual")
        exit_mach.append(plant.fly(27.0, 7.2, currents).exit_mach[0])
    differences = np.abs(np.diff(exit_mach))
    order = -np.polyfit(np.arange(len(differences)), np.log2(differences), 1)[0]
    assert 3.6 < order < 4.5


# Spec section 1, reference values (solve_ivp LSODA, rtol 1e-10, constant current).
# Tolerance: half a unit in the last printed digit plus 1e-6 for the plant's own error
# (measured: |dM| <= 4.9e-6 and |dJ| <= 4.2e-6 against the printed, rounded values).
REFERENCE_TABLE = [
    (30.0, 8.0, 11.0, "nominal", 1.52128, -7.04148, None),
    (30.0, 8.0, 11.0, "actual", 1.84226, -4.05534, None),
    (33.0, 8.8, 2.5, "nominal", 1.49248, -9.58089, None),
    (30.0, 8.0, 30.0, "nominal", CONFIG.limits.choke_mach, 3.52927, 2.2462),
]


@pytest.mark.parametrize("altitude_km, mach, current, kind, exit_mach, cost, x_choke",
                         REFERENCE_TABLE)
def test_spec_reference_table(altitude_km, mach, current, kind, exit_mach, cost, x_choke):
    result = Plant(CONFIG, kind).fly(altitude_km, mach, uniform(current))
    assert result.exit_mach[0] == pytest.approx(exit_mach, abs=6e-6)
    assert result.cost[0] == pytest.approx(cost, abs=6e-6)
    assert result.choked[0] == (x_choke is not None)
    if x_choke is not None:
        assert result.x_choke[0] == pytest.approx(x_choke, abs=6e-5)
    else:
        assert np.isnan(result.x_choke[0])


def test_choking_is_detected_and_reported(nominal):
    result = nominal.fly(30.0, 8.0, uniform(30.0))
    cost = CONFIG.cost
    length = CONFIG.channel.length
    x_choke = result.x_choke[0]
    assert result.choked[0] and 0.0 < x_choke < length and np.isfinite(result.cost[0])
    assert result.exit_mach[0] == pytest.approx(CONFIG.limits.choke_mach, abs=1e-6)
    # Sensors and sections downstream of the choke have no state and no utility.
    section_of_choke = int(x_choke // (length / (CONFIG.channel.sensors - 1)))
    assert np.all(np.isfinite(result.section_utility[0, :section_of_choke + 1]))
    assert np.all(np.isnan(result.section_utility[0, section_of_choke + 1:]))
    assert np.all(np.isnan(result.sensor_states[0, section_of_choke + 1:]))
    # The section where the pass ends carries the exit terms and the penalty: all sum to J.
    assert np.nansum(result.section_utility[0]) == pytest.approx(result.cost[0], abs=1e-12)
    penalty = cost.r2 * (length - x_choke) / length
    exit_terms = cost.p1 * (result.exit_mach[0] - cost.exit_mach_target) ** 2 + penalty
    integral = nominal.propagate(nominal.inlet(30.0, 8.0), uniform(30.0)).end_cost_integral[0]
    assert result.cost[0] == pytest.approx(integral + exit_terms, abs=1e-12)


def test_section_utilities_sum_to_cost_when_not_choked(nominal):
    currents = random_profiles(np.random.default_rng(3), 8, GROUPS) * 0.3
    result = nominal.fly(np.full(8, 28.0), np.full(8, 8.5), currents)
    assert not result.choked.any()
    np.testing.assert_allclose(result.section_utility.sum(axis=1), result.cost, rtol=0,
                               atol=1e-12)


def test_actual_plant_differs_only_through_beta(nominal, actual):
    factor = CONFIG.actual_plant.recombination_factor
    assert actual.beta == nominal.beta * factor
    np.testing.assert_array_equal(actual.constants, nominal.constants)
    np.testing.assert_array_equal(actual.inlet(30.0, 8.0), nominal.inlet(30.0, 8.0))
    # A nominal model whose beta is the actual one reproduces the actual plant bit for bit.
    raw = {**CONFIG.raw, "plasma": {**CONFIG.raw["plasma"], "recombination": actual.beta}}
    twin = Plant(from_mapping(raw), "nominal")
    currents = random_profiles(np.random.default_rng(4), 3, GROUPS)
    a = actual.fly(30.0, 8.0, currents)
    b = twin.fly(30.0, 8.0, currents)
    np.testing.assert_array_equal(a.exit_mach, b.exit_mach)
    np.testing.assert_array_equal(a.cost, b.cost)
    assert not np.array_equal(a.exit_mach, nominal.fly(30.0, 8.0, currents).exit_mach)


def _batch(seed: int, n: int):
    rng = np.random.default_rng(seed)
    return (rng.uniform(27.0, 33.0, n), rng.uniform(7.2, 8.8, n),
            random_profiles(rng, n, GROUPS))


def test_same_input_same_bits(actual):
    altitude, mach, currents = _batch(5, 32)
    a = actual.fly(altitude, mach, currents, profiles=True)
    b = actual.fly(altitude, mach, currents, profiles=True)
    for field in ("exit_mach", "cost", "x_choke", "section_utility", "profiles"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_batching_invariance(actual):
    # Bit-identical: each pass is one prange iteration running the same float operations
    # whatever the batch; nothing is reduced across passes.
    altitude, mach, currents = _batch(6, 200)
    batch = actual.fly(altitude, mach, currents)
    for b in (0, 57, 199):
        alone = actual.fly(altitude[b], mach[b], currents[b:b + 1])
        assert alone.exit_mach[0] == batch.exit_mach[b]
        assert alone.cost[0] == batch.cost[b]
        np.testing.assert_array_equal(alone.section_utility[0], batch.section_utility[b])


def test_sections_chain_to_a_whole_pass(actual):
    altitude, mach, currents = _batch(7, 64)
    whole = actual.fly(altitude, mach, currents)
    assert 0 < whole.choked.sum() < 64          # both kinds of passes are exercised
    state = actual.inlet(altitude, mach)
    alive = np.ones(64, bool)
    utility = np.full((64, 4), np.nan)
    for i in range(4):
        rows = np.flatnonzero(alive)
        nxt, u, choked, x_choke = actual.section(state[rows], currents[rows, i * PER:(i + 1) * PER], i)
        utility[rows, i] = u
        np.testing.assert_allclose(x_choke[choked], whole.x_choke[rows[choked]], atol=1e-12)
        alive[rows[choked]] = False
        state[rows[~choked]] = nxt[~choked]
        np.testing.assert_allclose(state[rows[~choked]], whole.sensor_states[rows[~choked], i + 1],
                                   rtol=1e-12)
    np.testing.assert_array_equal(np.isnan(utility), np.isnan(whole.section_utility))
    np.testing.assert_allclose(utility, whole.section_utility, rtol=0, atol=1e-12)


def test_bad_inputs_raise_value_error(nominal):
    inlet = nominal.inlet(30.0, 8.0)
    with pytest.raises(ValueError, match="unknown plant"):
        Plant(CONFIG, "real")
    bad = uniform(11.0)
    bad[0, 40] = np.nan
    with pytest.raises(ValueError, match="finite"):
        nominal.run(inlet, bad)
    with pytest.raises(ValueError, match="shape"):
        nominal.run(inlet[:, :3], uniform(11.0))
    with pytest.raises(ValueError, match="shape"):
        nominal.run(np.repeat(inlet, 2, axis=0), uniform(11.0, 3))
    with pytest.raises(ValueError, match="groups"):
        nominal.run(inlet, np.full((1, GROUPS // 2), 11.0))
    with pytest.raises(ValueError, match="groups"):
        nominal.section(inlet, np.full((1, PER + 1), 11.0), 0)
    with pytest.raises(ValueError, match="section index"):
        nominal.section(inlet, np.full((1, PER), 11.0), 4)
    with pytest.raises(ValueError, match="Mach"):
        nominal.inlet(30.0, 0.8)


def test_currents_are_clipped_to_range(nominal):
    lim = CONFIG.limits
    above = nominal.fly(30.0, 8.0, uniform(lim.current_max + 100.0))
    at_max = nominal.fly(30.0, 8.0, uniform(lim.current_max))
    below = nominal.fly(30.0, 8.0, uniform(lim.current_min - 5.0))
    at_min = nominal.fly(30.0, 8.0, uniform(lim.current_min))
    assert above.cost[0] == at_max.cost[0] and above.x_choke[0] == at_max.x_choke[0]
    assert below.cost[0] == at_min.cost[0] and below.exit_mach[0] == at_min.exit_mach[0]
    np.testing.assert_array_equal(nominal.clip_currents([-1.0, 250.0, 900.0]),
                                  [lim.current_min, 250.0, lim.current_max])

