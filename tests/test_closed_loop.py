"""Closed-loop passes through a choke: what the plant reports (tested in test_plant.py)
must reach the cost-to-go, the exit Mach and the Monte Carlo targets unchanged.

Controllers held at a current_max of 30 A/m^2 give uniform 30 A/m^2 (Eq. 4 clamps),
which on the nominal plant chokes at 30 km, M 8 at x = 2.2462 m, J = 3.52927 (spec
table), in section 3; at 33 km, M 8.8 at 1.05 m, in section 2; at 27 km, M 7.2 it flows.
"""

import numpy as np
import pytest

from mhd_repro.design.closed_loop import exit_mach, rollout
from mhd_repro.config import load_config
from mhd_repro.design import mlp
from mhd_repro.design.networks import Controller
from mhd_repro.online.flight import Trajectory
from mhd_repro.online.common import make_learner, monte_carlo_samples
from mhd_repro.physics.plant import Plant, mach_number

ALTITUDE, MACH = [30.0, 33.0, 27.0], [8.0, 8.8, 7.2]
CHOKED_SECTION = [2, 1, None]
"""0-based section each pass chokes in (None: it flows to the exit)."""


def saturated_controller(current_max: float) -> Controller:
    """A controller whose 25 currents all sit at its current_max, whatever the state."""
    controller = Controller.new(np.random.default_rng(0), current_max=current_max)
    _, _, w2, b2 = mlp.layers(controller.theta, Controller.INPUTS, Controller.HIDDEN,
                              Controller.OUTPUTS)       # views of theta
    w2[:] = 0.0
    b2[:] = 20.0                                    # alpha = e^20: far above the clamp
    return controller


@pytest.fixture(scope="module")
def choking():
    config = load_config()
    plant = Plant(config)
    controllers = [saturated_controller(30.0)] * 4
    inlet = plant.inlet(ALTITUDE, MACH)
    return config, plant, controllers, inlet, rollout(plant, controllers, inlet)


def test_a_choked_pass_stops_at_the_choke(choking):
    config, plant, _, inlet, r = choking
    np.testing.assert_array_equal(r.choked, [True, True, False])
    assert r.x_choke[0] == pytest.approx(2.2462, abs=1e-3)           # spec table
    whole = plant.run(inlet, np.full((3, 100), 30.0))                # the open-loop pass
    np.testing.assert_allclose(r.x_choke, whole.x_choke, rtol=1e-12)
    per = config.groups_per_section
    for row, section in enumerate(CHOKED_SECTION):
        if section is None:
            assert np.all(np.isfinite(r.utility[row])) and np.all(r.currents[row] == 30.0)
            continue
        # nothing is flown, measured or owed downstream of the choke
        assert np.all(np.isnan(r.utility[row, section + 1:]))
        assert np.all(np.isnan(r.cost_to_go[row, section + 1:]))
        assert np.all(np.isnan(r.states[row, section + 1:]))
        assert np.all(np.isnan(r.log_alpha[row, section + 1:]))
        assert np.all(np.isnan(r.currents[row, (section + 1) * per:]))
        assert np.all(r.currents[row, :(section + 1) * per] == 30.0)
        assert np.all(np.isfinite(r.cost_to_go[row, :section + 1]))


def test_the_cost_to_go_upstream_of_a_choke_carries_the_penalty(choking):
    config, plant, _, inlet, r = choking
    assert r.cost[0] == pytest.approx(3.52927, abs=1e-4)             # spec table
    whole = plant.run(inlet, np.full((3, 100), 30.0))
    np.testing.assert_allclose(r.cost, whole.cost, rtol=1e-9)
    np.testing.assert_allclose(r.utility, whole.section_utility, rtol=1e-9)
    # The choke's section owes its integral up to the choke, p1 (M_choke - M_e)^2 and
    # r2 (L - x_choke) / L; the integral comes from the whole-channel integration.
    cost, length = config.cost, config.channel.length
    segment = plant.propagate(inlet, np.full((3, 100), 30.0))
    for row, section in enumerate(CHOKED_SECTION[:2]):
        start = segment.cost_integral[row, section * config.groups_per_section]
        integral = segment.choke_cost_integral[row] - start
        penalty = cost.r2 * (length - r.x_choke[row]) / length
        # the cost reads the last flowing state of the choke bisection, 1.4e-9 and 2.3e-9
        # above M_choke (measured)
        m_choke = mach_number(segment.choke_state[row], plant.gamma)
        assert m_choke == pytest.approx(config.limits.choke_mach, abs=1e-8)
        exit_term = cost.p1 * (m_choke - cost.exit_mach_target) ** 2
        assert r.utility[row, section] == pytest.approx(integral + exit_term + penalty,
                                                        rel=1e-9)
        assert penalty > 6.0                # 30 km: 25 x 0.754 / 3; what makes J positive
        upstream = r.cost_to_go[row, :section + 1]
        np.testing.assert_allclose(upstream, np.cumsum(r.utility[row, section::-1])[::-1],
                                   rtol=1e-12)


def test_exit_mach_of_a_choked_pass_is_the_choke_mach(choking):
    config, plant, _, _, r = choking
    m = exit_mach(r, plant)
    np.testing.assert_array_equal(m[:2], [config.limits.choke_mach] * 2)
    assert m[2] == mach_number(r.states[2, -1], plant.gamma) > config.limits.choke_mach


@pytest.mark.parametrize("row", range(3))
def test_monte_carlo_samples_only_for_the_sensors_a_pass_reached(choking, row):
    _, plant, controllers, inlet, _ = choking
    episode = rollout(plant, controllers, inlet[row:row + 1])
    section = CHOKED_SECTION[row]
    reached = list(range(4 if section is None else section + 1))
    for explored in range(4):
        samples = monte_carlo_samples(episode, explored)
        assert sorted(samples) == [i for i in reached if i >= explored]
        for i, s in samples.items():
            assert np.isfinite(s.target) and np.all(np.isfinite(s.state))
            assert np.all(np.isfinite(s.log_alpha))
            assert s.target == pytest.approx(np.sum(episode.utility[0, i:len(reached)]),
                                             rel=1e-12)


def test_the_learner_turns_choked_passes_into_finite_targets(small_offline):
    # The on-line phase flies the actual plant: at 30 A/m^2 it chokes at 30 km, M 8 in
    # section 4 (x = 2.78 m), at 33 km, M 8.8 in section 2 (1.31 m), and flows at 27 km.
    config, design, q_nets, _ = small_offline
    learner = make_learner(config, "sequential", design, q_nets, 3, 0.35)
    learner.controllers = [saturated_controller(30.0) for _ in range(4)]
    learner.trajectory = Trajectory(np.array(ALTITUDE), np.array(MACH))
    for reached in ([0, 1, 2, 3], [0, 1], [0, 1, 2, 3]):
        episode, _ = learner.time_step(explore=0)      # exploration cannot lift the clamp
        log = learner.flight_log[-1]
        assert np.all(episode.currents[np.isfinite(episode.currents)] == 30.0)
        assert log["choked"] == (log["altitude_km"] != 27.0)
        assert log["choked"] == (log["exit_mach"] == config.limits.choke_mach)
        assert np.isfinite(log["cost"])
        samples = monte_carlo_samples(episode, 0)
        assert sorted(samples) == reached
        for i, sample in samples.items():
            learner.evaluate(i, [sample])
            assert np.all(np.isfinite(learner.q_networks[i].theta))
    # the verification at step 0 averaged each sensor over the points that reached it
    alt, mach = config.verification.points()
    flown = learner.plant.fly(alt, mach, np.full((len(alt), 100), 30.0))
    rows = learner.verification
    assert [r["sensor"] for r in rows] == [1, 2, 3, 4]
    assert [r["points"] for r in rows] == \
        np.all(np.isfinite(flown.sensor_states[:, :4]), axis=2).sum(0).tolist()
    assert 0 < rows[3]["points"] < 9
    assert all(np.isfinite(r["actual_q"]) and np.isfinite(r["network_q"]) for r in rows)
