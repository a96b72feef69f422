"""The standard atmosphere of the inlet states (``physics/atmosphere.py``), written out so
that the stages start without ``scipy``: the bits of ``ambiance``, whose formulas it
copies, over the whole range it covers, and the physics it must keep."""

import sys
import subprocess

import numpy as np
import pytest
from ambiance import Atmosphere

from mhd_repro.physics.atmosphere import ALTITUDE_RANGE_M, inlet_state, standard_atmosphere

LAYER_BASES_M = (0.0, 11e3, 20e3, 32e3, 47e3, 51e3, 71e3)


def altitudes() -> np.ndarray:
    """Random and evenly spaced geometric altitudes over the range, the layers' bases (as
    geopotential heights, converted back to geometric) and the envelope's edges."""
    rng = np.random.default_rng(0)
    r = 6_356_766
    bases = np.array([r * H / (r - H) for H in LAYER_BASES_M])
    return np.concatenate([rng.uniform(*ALTITUDE_RANGE_M, 20000),
                           np.linspace(*ALTITUDE_RANGE_M, 8601), bases,
                           np.nextafter(bases, -np.inf), [27e3, 30e3, 33e3]])


def test_the_bits_of_ambiance():
    h = altitudes()
    reference = Atmosphere(h)
    density, pressure, sound = standard_atmosphere(h)
    np.testing.assert_array_equal(density, reference.density)
    np.testing.assert_array_equal(pressure, reference.pressure)
    np.testing.assert_array_equal(sound, reference.speed_of_sound)


def test_the_inlet_state_is_the_free_stream():
    w = inlet_state([27e3, 33e3], [7.2, 8.8], 1e12)
    density, pressure, sound = standard_atmosphere(np.array([27e3, 33e3]))
    np.testing.assert_array_equal(w[:, 0], density)
    np.testing.assert_array_equal(w[:, 1], [7.2, 8.8] * sound)
    np.testing.assert_array_equal(w[:, 2], pressure)
    assert np.all(w[:, 3] == 1e12)
    # higher is thinner, and the ideal gas holds with the standard atmosphere's R
    assert w[1, 0] < w[0, 0] and w[1, 2] < w[0, 2]
    temperature = w[:, 2] / (w[:, 0] * 287.05287)
    np.testing.assert_allclose(np.sqrt(1.4 * 287.05287 * temperature), sound, rtol=1e-14)


def test_sea_level_and_the_stratosphere_as_tabulated():
    density, pressure, sound = standard_atmosphere(np.array([0.0, 30e3]))
    assert pressure[0] == pytest.approx(101325.0, rel=1e-12)
    assert density[0] == pytest.approx(1.225, rel=1e-6)
    assert sound[0] == pytest.approx(340.294, rel=1e-5)
    # US Standard Atmosphere 1976 at 30 km geometric: 1197.0 Pa, 0.018410 kg/m^3
    assert pressure[1] == pytest.approx(1197.0, rel=1e-3)
    assert density[1] == pytest.approx(0.018410, rel=1e-3)


@pytest.mark.parametrize("altitude", [ALTITUDE_RANGE_M[0] - 1, ALTITUDE_RANGE_M[1] + 1, np.nan])
def test_outside_the_range_is_refused(altitude):
    with pytest.raises(ValueError, match="altitude must lie in"):
        inlet_state(altitude, 8.0, 1e12)


def test_a_stage_starts_without_scipy():
    """What the module is for: flying the plant imports no scipy (0.55 s of start-up)."""
    code = ("import sys, mhd_repro; from mhd_repro.config import load_config; "
            "from mhd_repro.physics.plant import Plant; "
            "Plant(load_config(None)).inlet([30.0], [8.0]); "
            "print('scipy.optimize' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == "False"
