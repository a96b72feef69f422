"""The adjoint gradient of J (Eq. 3) with respect to the beam currents."""

import numpy as np
import pytest

from mhd_repro.config import load_config
from mhd_repro.physics.gradient import CostGradientKernel, cost_gradient, rhs_vjp
from mhd_repro.design.optimum import optimise_pass
from mhd_repro.physics.kernels import rhs, rk4
from mhd_repro.physics.plant import Plant, mach_number

EPSILON = 0.1
"""A/m^2, central-difference step on the adaptive plant. J of the adaptive scheme jumps
where a group gains or loses an RK4 step or leaves the transient step rule: measured as
the largest deviation of J from a quadratic over +-0.1 A/m^2 (``_noise_floor``), 1e-10 to
1e-8 (the largest in group 0, where the inlet transient is). The FD error from it is
~noise / eps, ~1e-8 per A/m^2 at this step against gradients of 1e-4-1e-3; the truncation
error is ~1e-5 of the gradient (measured: FD errors 3e-9 to 2e-8). Smaller steps let the
jumps dominate (at 0.01 A/m^2 a 4e-9 jump gave a 2e-7 error)."""


@pytest.fixture(scope="module")
def config():
    return load_config()


@pytest.fixture(scope="module")
def nominal(config):
    return Plant(config, "nominal")


def _central_difference(plant, inlet, currents, groups, eps):
    probes = np.repeat(currents[None], 2 * len(groups), axis=0)
    probes[np.arange(len(groups)), groups] += eps
    probes[len(groups) + np.arange(len(groups)), groups] -= eps
    cost = plant.run(np.repeat(inlet, len(probes), axis=0), probes).cost
    return (cost[:len(groups)] - cost[len(groups):]) / (2 * eps)


def _noise_floor(plant, inlet, currents, group, half_width=0.1, points=201):
    """Largest deviation of J from a quadratic along one current: the adaptive scheme's
    step-count jumps, which no smooth derivative sees."""
    t = np.linspace(-half_width, half_width, points)
    probes = np.repeat(currents[None], points, axis=0)
    probes[:, group] += t
    cost = plant.run(np.repeat(inlet, points, axis=0), probes).cost
    return np.max(np.abs(cost - np.polyval(np.polyfit(t, cost, 2), t)))


def test_rhs_vjp_matches_complex_step_of_plant_rhs(nominal):
    # The hand-written reverse mode against a complex step of the plant's own rhs, at a
    # state in the middle of the channel and one near choking, low and high current.
    c = nominal.constants
    seed = np.array([0.3, -1.2, 0.7, 2e-5, 1.1])
    w = nominal.inlet(30.0, 8.0)[0]
    for state in ([w[0] * 1.3, w[1] * 0.6, w[2] * 5.0, 3e17],
                  [w[0] * 4.0, w[1] * 0.3, w[2] * 40.0, 1e18]):
        for j in (2.0, 60.0):
            args = [*state, j]
            jac = np.empty((5, 5))
            for k in range(5):
                step = 1e-30 * abs(args[k])
                z = [complex(a) for a in args]
                z[k] += 1j * step
                jac[:, k] = [d.imag / step for d in rhs(*z, nominal.beta, c)]
            vjp = np.array(rhs_vjp(*args, nominal.beta, c, *seed))
            np.testing.assert_allclose(vjp, seed @ jac, rtol=1e-12)


@pytest.mark.parametrize("j", [11.0, 30.0])
def test_forward_sweep_is_the_plants(nominal, j):
    # 11 A/m^2 flows, 30 A/m^2 chokes at x = 2.2462 m (spec table): same J, exit Mach,
    # choke position and step count as Plant.run, to rounding.
    inlet = nominal.inlet(30.0, 8.0)
    currents = np.full((1, 100), j)
    ours = cost_gradient(nominal, inlet, currents)
    plant = nominal.run(inlet, currents)
    np.testing.assert_allclose(ours.cost, plant.cost, rtol=1e-13)
    np.testing.assert_allclose(ours.exit_mach, plant.exit_mach, rtol=1e-13)
    assert ours.choked[0] == plant.choked[0] == (j == 30.0)
    np.testing.assert_allclose(ours.x_choke, plant.x_choke, rtol=1e-13)
    assert ours.steps[0] == nominal.propagate(inlet, currents).steps[0]


def test_adjoint_is_the_exact_derivative_of_the_frozen_step_scheme(nominal, config):
    # Replaying the recorded steps (same h, same groups) makes the scheme a smooth map of
    # the currents; its central differences must match the adjoint to rounding, far
    # tighter than the adaptive plant allows.
    inlet = nominal.inlet(27.0, 8.8)
    currents = np.full(100, 30.0) * np.exp(0.2 * np.random.default_rng(3).standard_normal(100))
    kernel = CostGradientKernel(nominal)
    result = kernel(inlet, currents[None])
    h, group = kernel.step_record(0, result.steps[0])
    assert not result.choked[0]
    c, beta, cost = nominal.constants, nominal.beta, config.cost

    def replay(profile):
        y = (*inlet[0], 0.0)
        for hs, g in zip(h, group):
            k1 = rhs(y[0], y[1], y[2], y[3], profile[g], beta, c)
            y = rk4(*y, k1, profile[g], beta, c, hs)
        mach = mach_number(np.array(y[:4]), nominal.gamma)
        return y[4] + cost.p1 * (mach - cost.exit_mach_target) ** 2

    assert replay(currents) == pytest.approx(result.cost[0], rel=1e-14)
    eps = 1e-3
    for g in (0, 41, 99):
        up, down = currents.copy(), currents.copy()
        up[g] += eps
        down[g] -= eps
        fd = (replay(up) - replay(down)) / (2 * eps)
        assert fd == pytest.approx(result.gradient[0, g], rel=1e-6)


@pytest.mark.parametrize("where", ["uniform", "near_optimum"])
def test_gradient_matches_finite_differences_of_the_plant(nominal, where):
    # Against central differences of Plant.run itself (adaptive steps), at a flowing
    # uniform profile and at a perturbed optimum, with the measured FD noise floor.
    inlet = nominal.inlet(30.0, 8.0)
    currents = np.full(100, 11.0)
    if where == "near_optimum":
        best = optimise_pass(nominal, inlet[0]).currents
        currents = best * np.exp(0.2 * np.random.default_rng(0).standard_normal(100))
    groups = np.array([0, 12, 50, 87, 99])
    grad = cost_gradient(nominal, inlet, currents[None]).gradient[0]
    fd = _central_difference(nominal, inlet, currents, groups, EPSILON)
    noise = max(_noise_floor(nominal, inlet, currents, g) for g in groups)
    assert noise < 5e-8, "the adaptive scheme's J is rougher than the tolerance assumes"
    np.testing.assert_allclose(grad[groups], fd, rtol=1e-4, atol=2 * noise / EPSILON + 1e-9)


def test_choked_gradient_includes_the_moving_choke(nominal):
    # At 30 A/m^2 the flow chokes at 2.25 m; more current moves the choke upstream and
    # raises r2 (L - x_choke) / L. The adjoint gets this through the implicit choke
    # position; central differences of the plant see it directly.
    inlet = nominal.inlet(30.0, 8.0)
    currents = np.full(100, 30.0)
    result = cost_gradient(nominal, inlet, currents[None])
    assert result.choked[0]
    groups = np.array([0, 30, 60, 74])
    fd = _central_difference(nominal, inlet, currents, groups, EPSILON)
    np.testing.assert_allclose(result.gradient[0, groups], fd, rtol=1e-4)
    # groups downstream of the choke do not act on the flow
    assert np.all(result.gradient[0, 75:] == 0.0)


def test_a_pass_longer_than_the_step_record_raises(nominal):
    # The forward sweep stops where the record is full (the OVERFLOW step count) instead
    # of writing past it; both entry points refuse the pass.
    kernel = CostGradientKernel(nominal)
    capacity = 10
    kernel._ys, kernel._hs = np.empty((1, capacity, 5)), np.empty((1, capacity))
    kernel._gs = np.empty((1, capacity), np.int64)
    inlet = nominal.inlet(30.0, 8.0)
    with pytest.raises(RuntimeError, match="more than"):
        kernel.single(inlet[0], np.full(100, 11.0))
    with pytest.raises(RuntimeError, match="more than"):
        kernel(inlet, np.full((1, 100), 11.0))
