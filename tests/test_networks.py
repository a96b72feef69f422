"""The networks of Sec. IV: the fixed Gaussian layer (Eq. 5), positive clipped currents,
standardisation with constant features, shapes, seeded initial weights, saving."""

import numpy as np
import pytest

from mhd_repro.design import networks
from mhd_repro.design.networks import (Controller, QNetwork, SectionPredictor, Standardizer,
                                       ValueNetwork, gaussian_basis, state_features)


def test_gaussian_basis_values_and_shape():
    phi = gaussian_basis()
    assert phi.shape == (25, 5)
    k = np.arange(25)[:, None]
    c = np.array([0, 6, 12, 18, 24])[None, :]
    # portable.exp is fdlibm's, within 1 ulp of the true value (glibc's np.exp too)
    np.testing.assert_array_max_ulp(phi, np.exp(-((k - c) / 6.0) ** 2), maxulp=1)
    assert np.all(phi[[0, 6, 12, 18, 24], np.arange(5)] == 1.0)   # peaks at the centres


def test_controller_currents_positive_and_clipped():
    ctrl = Controller.new(np.random.default_rng(1), current_max=500.0)
    z = np.linspace(-30, 10, 5 * 40).reshape(40, 5)
    j = ctrl.currents(z)
    assert j.shape == (40, 25)
    assert np.all(j >= 0) and np.all(j <= 500.0)
    assert np.any(j == 500.0)                    # the large log alphas hit the clip
    expected = np.exp(z[:3]) @ gaussian_basis().T
    assert np.all(expected < 500.0)
    np.testing.assert_allclose(j[:3], expected, rtol=1e-14, atol=0)   # Eq. 4 below the clip


def test_standardizer_keeps_constant_feature_scale_one():
    x = np.stack([np.linspace(0, 1, 10), np.full(10, 27.6)], 1)   # e.g. log n_e at sensor 1
    s = Standardizer.identity(2).fit(x)
    assert s.scale[1] == 1.0
    assert s.mean[1] == pytest.approx(27.6, rel=1e-15)
    assert s.scale[0] == pytest.approx(np.std(x[:, 0], ddof=1), rel=1e-14)
    np.testing.assert_allclose(s.inverse(s(x)), x, rtol=1e-15, atol=1e-15)


def test_standardizer_needs_two_samples():
    with pytest.raises(ValueError, match="at least 2 samples"):
        Standardizer.identity(2).fit(np.ones((1, 2)))


def test_network_shapes_on_raw_states():
    rng = np.random.default_rng(0)
    w = np.array([[0.0184, 2413.0, 1197.0, 1e12]] * 3)
    z = np.zeros((3, 5))
    assert state_features(w).shape == (3, 4)
    controller = Controller.new(rng)
    assert controller.currents(controller.log_alpha(w)).shape == (3, 25)
    assert QNetwork.new(rng)(w, z).shape == (3,)
    assert ValueNetwork.new(rng)(w).shape == (3,)
    w_next, u = SectionPredictor.new(rng)(w, z)
    assert w_next.shape == (3, 4) and u.shape == (3,)
    assert np.all(w_next > 0)                    # log-feature increments keep states positive


def test_initialisation_is_seeded():
    a = Controller.new(np.random.default_rng(3)).theta
    b = Controller.new(np.random.default_rng(3)).theta
    c = Controller.new(np.random.default_rng(4)).theta
    assert a.shape == (Controller.size(),) == (4 * 10 + 10 + 10 * 5 + 5,)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("groups", [10, 25])
def test_basis_follows_group_count(groups):
    assert gaussian_basis(groups).shape == (groups, 5)
    assert Controller.new(np.random.default_rng(0), groups=groups).basis.shape == (groups, 5)


def test_saved_networks_load_bit_for_bit(tmp_path):
    rng = np.random.default_rng(5)
    w = np.abs(rng.normal([0.0184, 2413.0, 1197.0, 1e12], [0.002, 50.0, 100.0, 1e11], (20, 4)))
    z = rng.normal(size=(20, 5))
    controller, q = Controller.new(rng, groups=10, current_max=300.0), QNetwork.new(rng)
    controller.features.fit(state_features(w))
    q.features.fit(state_features(w))
    q.controls.fit(z)
    q.target.mean, q.target.scale = np.array([2.0]), np.array([0.5])
    networks.save(tmp_path / "nets.npz", controllers=[controller], q_networks=[q, q.copy()])
    loaded = networks.load(tmp_path / "nets.npz",
                           controllers=lambda a: Controller.from_arrays(a, 10, 300.0),
                           q_networks=QNetwork.from_arrays)
    (c2,), (q2, q3) = loaded["controllers"], loaded["q_networks"]
    assert c2.current_max == 300.0 and c2.basis.shape == (10, 5)
    np.testing.assert_array_equal(c2.currents(c2.log_alpha(w)),
                                  controller.currents(controller.log_alpha(w)))
    np.testing.assert_array_equal(q2(w, z), q(w, z))
    np.testing.assert_array_equal(q3(w, z), q(w, z))
    with pytest.raises(ValueError, match="no 'values' networks"):
        networks.load(tmp_path / "nets.npz", values=ValueNetwork.from_arrays)
    with pytest.raises(ValueError, match="weights, expected"):   # a Q network is no V*
        networks.load(tmp_path / "nets.npz", q_networks=ValueNetwork.from_arrays)
