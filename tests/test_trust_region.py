"""The trust-region improvement step (``online/trust_region.py``): a period split into
evaluation and trial, each step bounded by its sensor's radius, the verdict's three
outcomes (confirmed: radius grows; kept: it shrinks; rolled back: the old weights bit for
bit), and the cases flown with it."""

import dataclasses
import math

import numpy as np
import pytest

from conftest import small_config
from mhd_repro.config import ConfigError
from mhd_repro.design.closed_loop import policy_log_alpha
from mhd_repro.online import bootstrapped, sequential, simultaneous
from mhd_repro.online.common import make_learner, monte_carlo_samples, period_states
from mhd_repro.online.trust_region import parts

CASES = {"simultaneous": simultaneous, "sequential": sequential, "bootstrapped": bootstrapped}


def with_trust(config, **settings):
    """``config`` with ``rule: trust_region`` and some of its settings replaced."""
    imp = config.online.improvement
    imp = dataclasses.replace(imp, rule="trust_region", trust_region=dataclasses.replace(
        imp.trust_region, **settings))
    return config.replace(online=dataclasses.replace(config.online, improvement=imp))


@pytest.mark.parametrize("length, share, expected", [
    (150, 0.2, [120, 30]), (150, 0.33, [100, 50]), (50, 0.2, [40, 10]),
    (2, 0.2, [1, 1]), (10, 0.99, [1, 9]), (1, 0.5, [1])])
def test_a_period_splits_into_evaluation_and_trial(length, share, expected):
    assert parts(length, share) == expected
    assert sum(parts(length, share)) == length


def test_the_paper_and_the_band_keep_one_part(small_offline):
    config, design, q_nets, _ = small_offline
    for rule in ("paper", "exploration_band"):
        cfg = config.replace(online=dataclasses.replace(
            config.online, improvement=dataclasses.replace(config.online.improvement, rule=rule)))
        learner = make_learner(cfg, "sequential", design, q_nets, 40, 0.35)
        assert learner.trust is None and learner.period_parts(150) == [150]


def _propose(small_offline, sensor=3, **settings):
    """A learner with the trust region, a fitted period of 20 passes on ``sensor`` and the
    step on trial: (learner, states, weights before the step)."""
    config, design, q_nets, _ = small_offline
    learner = make_learner(with_trust(config, **settings), "sequential", design, q_nets, 40, 10.0)
    samples = [monte_carlo_samples(learner.time_step(explore=sensor)[0], sensor)[sensor]
               for _ in range(20)]
    learner.batch_fit(sensor, samples)
    states = period_states(samples)
    old = learner.controllers[sensor].theta.copy()
    assert learner.improvement(sensor, states, last=False) is None
    return learner, states, old


@pytest.mark.parametrize("radius", [1.0, 2.0])
def test_a_step_stays_within_its_sensors_radius(small_offline, radius):
    """No state of the period moves further than radius x log(1 + exploration); with
    radius 2 some move past the band (so the radius, not the band, is what holds them)."""
    learner, states, old = _propose(small_offline, initial_radius=radius)
    controller = learner.controllers[3]
    reach = math.log1p(learner.config.exploration)
    before = policy_log_alpha(dataclasses.replace(controller, theta=old), states)
    moved = np.abs(policy_log_alpha(controller, states) - before).max()
    assert 0 < moved <= radius * reach + 1e-12
    if radius > 1:
        assert moved > reach, moved


@pytest.mark.parametrize("settings, verdict, factor, kept", [
    ({}, "confirmed", 2.0, True),                               # rho = 1 >= confirm
    ({"confirm": 1.5}, "kept", 0.5, True),                      # reject <= rho < confirm
    ({"reject": 1.5, "confirm": 2.0}, "rolled_back", 0.5, False)])   # rho < reject
def test_the_verdict_sets_the_radius_and_keeps_or_rolls_back(small_offline, settings,
                                                             verdict, factor, kept):
    """Judged on the Q network the step was chosen on (no new evidence), the observed gain
    is the predicted one, rho = 1: the thresholds alone pick the outcome."""
    learner, states, old = _propose(small_offline, **settings)
    controller = learner.controllers[3]
    stepped = controller.theta.copy()
    details = learner.improvement(3, states, last=True)
    tr = details["trust_region"]
    assert tr["ratio"] == pytest.approx(1.0)
    assert tr["predicted_gain"] > 0
    assert tr["verdict"] == verdict
    assert tr["next_radius"] == pytest.approx(tr["radius"] * factor)
    assert learner.trust.radius[3] == tr["next_radius"]
    assert 3 not in learner.trust.pending
    np.testing.assert_array_equal(controller.theta, stepped if kept else old)


def test_the_radius_never_exceeds_its_cap(small_offline):
    learner, states, _ = _propose(small_offline, initial_radius=3.0, max_radius=4.0)
    details = learner.improvement(3, states, last=True)
    assert details["trust_region"]["verdict"] == "confirmed"
    assert learner.trust.radius[3] == 4.0


@pytest.mark.parametrize("case", CASES)
def test_a_case_rolls_every_step_back_when_no_trial_can_confirm(small_offline, case):
    """reject above any ratio a step can earn rolls every step back: the controllers end
    as the design's, bit for bit, and no improvement changes the 9-point cost."""
    config, design, q_nets, _ = small_offline
    cfg = with_trust(small_config(), reject=1e9, confirm=2e9)
    module = CASES[case]
    learner = make_learner(cfg, case, design, q_nets, module.steps(cfg),
                           cfg.raw["online"]["cases"][case]["step_limit"])
    start = [c.theta.copy() for c in learner.controllers]
    module.learn(learner)
    assert learner.step == module.steps(cfg)
    verdicts = [u["trust_region"]["verdict"] for imp in learner.improvements
                for u in imp["updates"]]
    assert verdicts and set(verdicts) <= {"rolled_back", "none"}
    assert "rolled_back" in verdicts
    for c, theta in zip(learner.controllers, start):
        np.testing.assert_array_equal(c.theta, theta)
    assert all(imp["mean_cost"] == learner.initial["mean_cost"]
               for imp in learner.improvements)


@pytest.mark.parametrize("case", CASES)
def test_a_case_with_the_trust_region_flies_its_schedule_and_judges_every_step(small_offline,
                                                                             case):
    """The passes are the schedule's, every improvement is a judged step, and the same
    seed gives the same history."""
    config, design, q_nets, _ = small_offline
    cfg = with_trust(small_config())
    module = CASES[case]
    runs = []
    for _ in range(2):
        learner = make_learner(cfg, case, design, q_nets, module.steps(cfg),
                               cfg.raw["online"]["cases"][case]["step_limit"])
        module.learn(learner)
        runs.append(learner)
    a, b = runs
    assert a.step == len(a.flight_log) == module.steps(cfg)
    assert a.improvements and all(u["trust_region"]["verdict"] in
                                  {"confirmed", "kept", "rolled_back", "none"}
                                  for imp in a.improvements for u in imp["updates"])
    assert a.improvements == b.improvements and a.flight_log == b.flight_log


def test_bad_trust_region_settings_name_the_key():
    with pytest.raises(ConfigError, match="trust_region.trial_share"):
        small_config(**{"online.improvement.trust_region.trial_share": 1.5})
