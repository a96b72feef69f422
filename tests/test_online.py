"""On-line learning (Sec. V): the LM step, Monte Carlo and bootstrapped targets, policy
improvement, schedules, exploration, verification period and determinism."""

import numpy as np
import pytest
import torch
from scipy.optimize import least_squares

from conftest import small_config
from mhd_repro.closed_loop import policy_log_alpha, rollout
from mhd_repro.config import load_config
from mhd_repro.flight import exploration_offset, flight
from mhd_repro.levenberg_marquardt import Damping, flat_parameters, lm_fit
from mhd_repro.online import bootstrapped, sequential, simultaneous
from mhd_repro.online.common import make_learner, monte_carlo_samples, period_states


def test_lm_matches_scipy_least_squares():
    rng = np.random.default_rng(0)
    x = np.linspace(0, 2, 40)
    y = 1.5 * np.exp(-1.3 * x) + 0.2 + 0.01 * rng.standard_normal(40)
    ref = least_squares(lambda p: p[0] * np.exp(p[1] * x) + p[2] - y, [1.0, -1.0, 0.0],
                        method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    f = lambda th, xx: th[0] * torch.exp(th[1] * xx) + th[2]  # noqa: E731
    theta = lm_fit(f, torch.tensor([1.0, -1.0, 0.0], dtype=torch.float64), torch.tensor(x),
                   torch.tensor(y), Damping(mu=1.0, floor=1e-12), 100)
    np.testing.assert_allclose(theta.numpy(), ref.x, atol=1e-7)


def test_schedule_lengths_are_the_papers():
    config = load_config()
    assert simultaneous.steps(config) == 750
    assert sequential.steps(config) == 1200
    assert bootstrapped.steps(config) == 775


def test_flight_legs_ramp_mach_and_hold_altitude():
    config = load_config()
    f = flight(config, 150, np.random.default_rng(0))
    assert f.mach[0] == 7.2 and f.mach[24] == 8.8 and f.mach[25] == 8.8 and f.mach[49] == 7.2
    legs = f.altitude_km.reshape(6, 25)
    assert np.all(legs == legs[:, :1])                         # one altitude per leg
    assert len(np.unique(legs[:, 0])) == 6
    assert np.all((legs >= 27) & (legs <= 33))


def test_exploration_touches_one_section():
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(200):
        section, offset = exploration_offset(rng, 4, 5, 0.2)
        assert np.flatnonzero(np.any(offset != 0, axis=1)).tolist() == [section]
        assert np.all(np.abs(np.expm1(offset)) <= 0.2)         # alpha x (1 + eps), |eps| <= 0.2
        seen.add(section)
    assert seen == {0, 1, 2, 3}
    assert exploration_offset(rng, 4, 5, 0.2, section=2)[0] == 2


@pytest.fixture
def learner(small_offline):
    config, design, q_nets, _ = small_offline
    return make_learner(config, "simultaneous", design, q_nets, 40, 0.2)


def test_monte_carlo_targets_are_sums_of_section_utilities(learner):
    for explored in range(4):
        episode, _ = learner.fly(explore=explored)
        samples = monte_carlo_samples(episode, explored)
        assert sorted(samples) == list(range(explored, 4))     # sensors i >= explored only
        for i, s in samples.items():
            assert s.target == pytest.approx(np.sum(episode.utility[0, i:]), rel=1e-12)
            np.testing.assert_array_equal(s.state, episode.states[0, i])


def _weights(networks):
    return [flat_parameters(n.net) for n in networks]


@pytest.mark.parametrize("sensor", [1, 3])
def test_policy_improvement_lowers_the_actual_cost_to_go_on_its_states(learner, sensor):
    # One evaluation period of a sensor as the cases run it: passes exploring its
    # section, the batch LM fit of its Q network on their Monte Carlo samples, then the
    # improvement on their states. Judged on the actual plant, not on Q: the passes
    # flown again from the sensor under the improved controller cost less on average
    # (measured: -0.0073 for sensor 2, -0.349 for sensor 4). Without the fit the off-line
    # Q, fitted on the nominal model, can point the wrong way: +0.033 for sensor 2 on
    # Case 2's flight.
    samples = [monte_carlo_samples(learner.fly(explore=sensor)[0], sensor)[sensor]
               for _ in range(20)]
    learner.batch_fit(sensor, samples)
    states = period_states(samples)
    before = rollout(learner.plant, learner.controllers, states, start=sensor).cost
    z_before = policy_log_alpha(learner.controllers[sensor], states)
    controllers, q_nets = _weights(learner.controllers), _weights(learner.q_networks)
    result = learner.improve(sensor, states)
    after = rollout(learner.plant, learner.controllers, states, start=sensor).cost
    assert result["accepted_steps"] > 0
    assert after.mean() < before.mean(), after - before
    # only the improved controller moved; no Q network did
    for i, (old, new) in enumerate(zip(controllers, _weights(learner.controllers))):
        assert torch.equal(old, new) == (i != sensor), i
    assert all(map(torch.equal, q_nets, _weights(learner.q_networks)))
    # the reported numbers are the networks' own
    z_after = policy_log_alpha(learner.controllers[sensor], states)
    with torch.no_grad():
        q = [learner.q_networks[sensor](torch.as_tensor(states), torch.as_tensor(z)).mean().item()
             for z in (z_before, z_after)]
    assert [result["q_before"], result["q_after"]] == pytest.approx(q, rel=1e-12)
    rms = np.sqrt(np.mean((z_after - z_before) ** 2))
    assert result["rms_log_alpha_change"] == pytest.approx(rms, rel=1e-9)
    assert 0 < rms <= learner.step_limit


def test_a_zero_step_limit_changes_no_weight(learner):
    states = np.stack([learner.fly()[0].states[0, 1] for _ in range(20)])
    controllers = _weights(learner.controllers)
    learner.step_limit = 0.0
    result = learner.improve(1, states)
    assert result["accepted_steps"] == 0 and result["rms_log_alpha_change"] == 0.0
    assert all(map(torch.equal, controllers, _weights(learner.controllers)))


def test_bootstrapped_target_is_equation_18(learner):
    episode, _ = learner.fly(explore=2)
    w1, z1, u1, w2 = (episode.states[0, 1], episode.log_alpha[0, 1],
                      float(episode.utility[0, 1]), episode.states[0, 2])
    (sample,) = bootstrapped.bootstrapped_targets(learner, 1, [(w1, z1, u1, w2)])
    z2 = policy_log_alpha(learner.controllers[2], w2[None])
    with torch.no_grad():
        q2 = learner.q_networks[2](torch.as_tensor(w2[None]), torch.as_tensor(z2)).item()
    assert sample.target == pytest.approx(u1 + q2, rel=1e-12)
    np.testing.assert_array_equal(sample.state, w1)
    (choked,) = bootstrapped.bootstrapped_targets(learner, 1, [(w1, z1, 7.0, None)])
    assert choked.target == 7.0                                # no downstream state: U_i alone


def _run(case, module, small_offline):
    config, design, q_nets, _ = small_offline
    step_limit = config.raw["online"]["cases"][case]["step_limit"]
    lrn = make_learner(config, case, design, q_nets, module.steps(config), step_limit)
    module.learn(lrn)
    return lrn


@pytest.mark.parametrize("case,module", [("simultaneous", simultaneous),
                                         ("sequential", sequential),
                                         ("bootstrapped", bootstrapped)])
def test_cases_follow_their_schedule_and_verify_every_30_steps(case, module, small_offline):
    lrn = _run(case, module, small_offline)
    config = small_offline[0]
    assert lrn.step == module.steps(config) == len(lrn.flight_log)
    steps = sorted({row["step"] for row in lrn.verification})
    assert steps == list(range(0, lrn.step, 30))
    explored = [row["explored_section"] for row in lrn.flight_log]
    if case == "simultaneous":
        assert set(explored) == {1, 2, 3, 4}
    else:                                                      # the learned section explores
        assert explored[0] == 4 and explored[-1] == 1 and explored == sorted(explored, reverse=True)


def test_same_seed_same_history(small_offline):
    a = _run("simultaneous", simultaneous, small_offline)
    b = _run("simultaneous", simultaneous, small_offline)
    assert a.flight_log == b.flight_log
    assert a.verification == b.verification
    assert a.improvements == b.improvements


def test_a_different_seed_flies_a_different_flight(small_offline):
    _, design, q_nets, _ = small_offline
    a = make_learner(small_config(), "simultaneous", design, q_nets, 50, 0.2)
    b = make_learner(small_config(seed=1), "simultaneous", design, q_nets, 50, 0.2)
    assert not np.array_equal(a.trajectory.altitude_km, b.trajectory.altitude_km)
