"""The networks of Sec. IV: the fixed Gaussian layer (Eq. 5), positive clipped currents,
standardisation with constant features, shapes."""

import numpy as np
import pytest
import torch

from mhd_repro.design.networks import (DTYPE, Controller, QNetwork, SectionPredictor, Standardizer,
                                ValueNetwork, gaussian_basis, state_features)


def test_gaussian_basis_values_and_shape():
    phi = gaussian_basis()
    assert phi.shape == (25, 5)
    k = np.arange(25)[:, None]
    c = np.array([0, 6, 12, 18, 24])[None, :]
    np.testing.assert_allclose(phi.numpy(), np.exp(-((k - c) / 6.0) ** 2), rtol=0, atol=0)
    assert torch.all(phi[[0, 6, 12, 18, 24], torch.arange(5)] == 1.0)   # peaks at the centres


def test_controller_currents_positive_and_clipped():
    gen = torch.Generator().manual_seed(1)
    ctrl = Controller(gen, current_max=500.0)
    z = torch.linspace(-30, 10, 5 * 40, dtype=DTYPE).reshape(40, 5)
    j = ctrl.currents(z)
    assert j.shape == (40, 25)
    assert torch.all(j >= 0) and torch.all(j <= 500.0)
    assert torch.any(j == 500.0)                 # the large log alphas hit the clip
    expected = torch.exp(z[:3]) @ gaussian_basis().T
    torch.testing.assert_close(j[:3], expected)  # Eq. 4 below the clip


def test_standardizer_keeps_constant_feature_scale_one():
    x = torch.stack([torch.linspace(0, 1, 10, dtype=DTYPE),
                     torch.full((10,), 27.6, dtype=DTYPE)], 1)  # e.g. log n_e at sensor 1
    s = Standardizer(2).fit(x)
    assert s.scale[1] == 1.0
    torch.testing.assert_close(s.inverse(s(x)), x)


def test_network_shapes_on_raw_states():
    gen = torch.Generator().manual_seed(0)
    w = torch.tensor([[0.0184, 2413.0, 1197.0, 1e12]] * 3, dtype=DTYPE)
    z = torch.zeros(3, 5, dtype=DTYPE)
    assert state_features(w).shape == (3, 4)
    assert Controller(gen)(w).shape == (3, 25)
    assert QNetwork(gen)(w, z).shape == (3,)
    assert ValueNetwork(gen)(w).shape == (3,)
    w_next, u = SectionPredictor(gen)(w, z)
    assert w_next.shape == (3, 4) and u.shape == (3,)
    assert torch.all(w_next > 0)                 # log-feature increments keep states positive


def test_initialisation_is_seeded():
    a = Controller(torch.Generator().manual_seed(3)).state_dict()
    b = Controller(torch.Generator().manual_seed(3)).state_dict()
    c = Controller(torch.Generator().manual_seed(4)).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


@pytest.mark.parametrize("groups", [10, 25])
def test_basis_follows_group_count(groups):
    assert gaussian_basis(groups).shape == (groups, 5)
