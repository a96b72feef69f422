"""On-line learning (Sec. V): the LM fit against MINPACK's (its steps' algebra:
tests/test_levenberg_marquardt.py), Monte Carlo and bootstrapped targets, policy
improvement, schedules, exploration, batched flights, verification period and
determinism."""

import copy
import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from scipy.optimize import least_squares

from conftest import small_config
from mhd_repro.design.closed_loop import policy_log_alpha, rollout
from mhd_repro.config import load_config
from mhd_repro.online.flight import exploration_offset, trajectory
from mhd_repro.design import mlp
from mhd_repro.online import levenberg_marquardt as lm
from mhd_repro.online import bootstrapped, sequential, simultaneous
from mhd_repro.online.common import make_learner, monte_carlo_samples, period_states


def test_lm_matches_scipy_least_squares():
    # A one-sigmoid network, y = w2 s(w1 x + b1) + b2 (theta = [w1, b1, w2, b2]), fitted
    # to noisy samples of itself: the LM kernels and MINPACK's LM reach the same minimum.
    rng = np.random.default_rng(0)
    x = np.linspace(-3, 3, 40)[:, None]
    y = mlp.evaluate(np.array([1.3, 0.4, 1.5, 0.2]), x, 1, 1)[:, 0] \
        + 0.01 * rng.standard_normal(40)
    start = np.array([1.0, 0.0, 1.0, 0.0])
    ref = least_squares(lambda th: mlp.evaluate(th, x, 1, 1)[:, 0] - y, start,
                        method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    theta = start.copy()
    lm.fit(theta, x, y, 1, lm.Damping(mu=1.0, floor=1e-12), 100)
    np.testing.assert_allclose(theta, ref.x, atol=1e-7)      # measured: 3e-9


def test_schedule_lengths_are_the_papers():
    config = load_config()
    assert simultaneous.steps(config) == 750
    assert sequential.steps(config) == 1200
    assert bootstrapped.steps(config) == 775


def test_flight_legs_ramp_mach_and_hold_altitude():
    config = load_config()
    f = trajectory(config, 150, np.random.default_rng(0))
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
        episode, _ = learner.time_step(explore=explored)
        samples = monte_carlo_samples(episode, explored)
        assert sorted(samples) == list(range(explored, 4))     # sensors i >= explored only
        for i, s in samples.items():
            assert s.target == pytest.approx(np.sum(episode.utility[0, i:]), rel=1e-12)
            np.testing.assert_array_equal(s.state, episode.states[0, i])


def test_a_controller_changed_inside_a_batched_flight_is_an_error(learner):
    # The passes of a flight are flown at once by the controllers in force at its start:
    # a change before its last pass is consumed would not be flown, so it is refused.
    flight = learner.flight(3)
    next(flight)
    learner.controllers[1].theta[0] += 1e-3
    with pytest.raises(RuntimeError, match="controllers changed inside a flight"):
        next(flight)


def _weights(networks):
    return [n.theta.copy() for n in networks]


@pytest.mark.parametrize("sensor", [1, 3])
def test_policy_improvement_lowers_the_actual_cost_to_go_on_its_states(learner, sensor):
    # One evaluation period of a sensor as the cases run it: passes exploring its
    # section, the batch LM fit of its Q network on their Monte Carlo samples, then the
    # improvement on their states. Judged on the actual plant, not on Q: the passes
    # flown again from the sensor under the improved controller cost less on average
    # (measured: -0.113 for sensor 2, -0.379 for sensor 4). Without the fit the off-line
    # Q, fitted on the nominal model, can point the wrong way: it did for sensor 2 on
    # Case 2's flight with the torch-era design (+0.033; -0.083 with this one).
    samples = [monte_carlo_samples(learner.time_step(explore=sensor)[0], sensor)[sensor]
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
        assert np.array_equal(old, new) == (i != sensor), i
    assert all(map(np.array_equal, q_nets, _weights(learner.q_networks)))
    # the reported numbers are the networks' own
    z_after = policy_log_alpha(learner.controllers[sensor], states)
    q = [float(learner.q_networks[sensor](states, z).mean()) for z in (z_before, z_after)]
    assert [result["q_before"], result["q_after"]] == pytest.approx(q, rel=1e-12)
    rms = np.sqrt(np.mean((z_after - z_before) ** 2))
    assert result["rms_log_alpha_change"] == pytest.approx(rms, rel=1e-9)
    assert 0 < rms <= learner.step_limit


def test_a_zero_step_limit_changes_no_weight(learner):
    states = np.stack([learner.time_step()[0].states[0, 1] for _ in range(20)])
    controllers = _weights(learner.controllers)
    learner.step_limit = 0.0
    result = learner.improve(1, states)
    assert result["accepted_steps"] == 0 and result["rms_log_alpha_change"] == 0.0
    assert all(map(np.array_equal, controllers, _weights(learner.controllers)))


def test_bootstrapped_target_is_equation_18(learner):
    episode, _ = learner.time_step(explore=2)
    w1, z1, u1, w2 = (episode.states[0, 1], episode.log_alpha[0, 1],
                      float(episode.utility[0, 1]), episode.states[0, 2])
    (sample,) = bootstrapped.bootstrapped_targets(
        learner, 1, [bootstrapped.Transition(w1, z1, u1, w2)])
    z2 = policy_log_alpha(learner.controllers[2], w2[None])
    q2 = float(learner.q_networks[2](w2[None], z2)[0])
    assert sample.target == pytest.approx(u1 + q2, rel=1e-12)
    np.testing.assert_array_equal(sample.state, w1)
    (choked,) = bootstrapped.bootstrapped_targets(
        learner, 1, [bootstrapped.Transition(w1, z1, 7.0, None)])
    assert choked.target == 7.0                                # no downstream state: U_i alone


CASES = {"simultaneous": simultaneous, "sequential": sequential, "bootstrapped": bootstrapped}
SCHEDULES = {
    # 2 improvements of 20 steps (the small config's)
    "simultaneous": {},
    # two periods per sensor, so that the order of the loops shows: 4, 4, 3, 3, 2, 2, 1, 1
    "sequential": {"online.cases.sequential.evaluation_steps": 5,
                   "online.cases.sequential.improvements_per_sensor": 2},
    # periods of different lengths, the last one past the verification at step 30
    "bootstrapped": {"online.cases.bootstrapped.schedule": [[6, 4], [5, 4], [4, 3], [3, 3]]},
}
PERIODS = {
    # (length, improved sensors 1-based) per evaluation period
    "simultaneous": [(20, [1, 2, 3, 4])] * 2,
    "sequential": [(5, [s]) for s in (4, 4, 3, 3, 2, 2, 1, 1)],
    "bootstrapped": list(zip((6, 4, 5, 4, 4, 3, 3, 3), ([4], [4], [3], [3], [2], [2], [1], [1]))),
}


@dataclass
class Recorded:
    """A small run of one case with what its learner was asked to do, step by step."""

    learner: object
    config: object
    episodes: list = field(default_factory=list)
    """(pass step, Rollout, explored section) of every pass flown."""
    evaluations: list = field(default_factory=list)
    """(pass step, sensor, samples) of every semi-batch LM step."""
    fits: list = field(default_factory=list)
    """(step, sensor, samples) of every batch fit."""
    improved: list = field(default_factory=list)
    """(step, sensor, states) of every improvement."""
    snapshots: list = field(default_factory=list)
    """(step, controllers, Q networks): copies at the start and after every period."""

    def periods(self):
        """(first pass step, end step, 0-based sensors improved) per evaluation period."""
        periods = PERIODS[self.learner.name]
        ends = np.cumsum([length for length, _ in periods])
        return [(end - length, end, [s - 1 for s in sensors])
                for end, (length, sensors) in zip(ends, periods)]


def _recorded_run(case, small_offline):
    _, design, q_nets, _ = small_offline
    config = small_config(**SCHEDULES[case])
    module = CASES[case]
    lrn = make_learner(config, case, design, q_nets, module.steps(config),
                       config.raw["online"]["cases"][case]["step_limit"])
    rec = Recorded(lrn, config)
    flight, evaluate, batch_fit = lrn.flight, lrn.evaluate, lrn.batch_fit
    improve, record_improvement = lrn.improve, lrn.record_improvement

    def snapshot():
        rec.snapshots.append((lrn.step, copy.deepcopy(lrn.controllers),
                              copy.deepcopy(lrn.q_networks)))

    def recording_flight(count, explore=None, exploring=True):
        for episode, explored in flight(count, explore, exploring):
            rec.episodes.append((lrn.step - 1, episode, explored))
            yield episode, explored

    def recording_evaluate(sensor, samples):
        rec.evaluations.append((lrn.step - 1, sensor, list(samples)))
        evaluate(sensor, samples)

    def recording_batch_fit(sensor, samples):
        rec.fits.append((lrn.step, sensor, list(samples)))
        batch_fit(sensor, samples)

    def recording_improve(sensor, states):
        rec.improved.append((lrn.step, sensor, np.array(states)))
        return improve(sensor, states)

    def recording_record_improvement(details):
        record_improvement(details)
        snapshot()

    lrn.flight, lrn.evaluate = recording_flight, recording_evaluate
    lrn.batch_fit = recording_batch_fit
    lrn.improve, lrn.record_improvement = recording_improve, recording_record_improvement
    snapshot()
    module.learn(lrn)
    return rec


@pytest.fixture(scope="module")
def recorded(small_offline):
    """case -> its Recorded run (each case flown once per module)."""
    runs = {}

    def get(case):
        if case not in runs:
            runs[case] = _recorded_run(case, small_offline)
        return runs[case]
    return get


def _reached(episode, sensor):
    return bool(np.isfinite(episode.cost_to_go[0, sensor]))


@pytest.mark.parametrize("case", CASES)
def test_cases_follow_their_schedule_and_verify_every_30_steps(case, recorded):
    rec = recorded(case)
    lrn = rec.learner
    assert lrn.step == CASES[case].steps(rec.config) == len(lrn.flight_log)
    assert lrn.step == sum(length for length, _ in PERIODS[case])
    steps = sorted({row["step"] for row in lrn.verification})
    assert steps == list(range(0, lrn.step, 30))
    explored = [row["explored_section"] for row in lrn.flight_log]
    if case == "simultaneous":
        assert set(explored) == {1, 2, 3, 4}
    else:                                                      # the learned section explores
        assert explored == [s for length, (s,) in PERIODS[case] for _ in range(length)]
    # one improvement per period, at its end, of the case's sensors
    assert [(imp["step"], sorted(u["sensor"] for u in imp["updates"]))
            for imp in lrn.improvements] == \
        [(end, [s + 1 for s in sensors]) for _, end, sensors in rec.periods()]


@pytest.mark.parametrize("case", CASES)
def test_each_sensor_is_improved_on_the_states_its_period_reached(case, recorded):
    # A sensor's improvement sees the states of the period's passes that explored at or
    # upstream of it and reached it, in the order flown.
    rec = recorded(case)
    improved = iter(rec.improved)
    for first, end, sensors in rec.periods():
        for sensor in sensors:
            step, got_sensor, states = next(improved)
            expected = [ep.states[0, sensor] for k, ep, explored in rec.episodes
                        if first <= k < end and explored <= sensor and _reached(ep, sensor)]
            assert (step, got_sensor) == (end, sensor)
            assert len(expected) > 0
            np.testing.assert_array_equal(states, np.stack(expected))
    assert next(improved, None) is None


@pytest.mark.parametrize("case", CASES)
def test_each_pass_updates_the_q_networks_its_case_evaluates(case, recorded):
    # The semi-batch LM steps of every pass: which sensors, and on which window (the
    # period's last 30 Monte Carlo samples; Case 3 adds its bootstrapped targets, and
    # evaluates a frozen downstream sensor on its own history, last frozen_window samples).
    rec = recorded(case)
    window = rec.config.raw["online"]["window"]
    frozen_window = rec.config.raw["online"]["cases"]["bootstrapped"]["frozen_window"]
    assert [k for k, _, _ in rec.episodes] == list(range(rec.learner.step))
    calls = {}
    for k, sensor, samples in rec.evaluations:
        calls.setdefault(k, []).append((sensor, samples))
    history = {i: [] for i in range(4)}
    for first, end, sensors in rec.periods():
        period = {i: [] for i in range(4)}
        for k, episode, explored in rec.episodes[first:end]:
            low = explored if case == "simultaneous" else sensors[0]
            high = sensors[0] + 1 if case == "sequential" else 4
            evaluated = [i for i in range(low, high) if _reached(episode, i)]
            assert [sensor for sensor, _ in calls.get(k, [])] == evaluated, k
            for sensor, samples in calls.get(k, []):
                sample = (episode.states[0, sensor], episode.cost_to_go[0, sensor])
                period[sensor].append(sample)
                history[sensor].append(sample)
                frozen = case == "bootstrapped" and sensor > sensors[0]
                mc = history[sensor][-frozen_window:] if frozen else period[sensor][-window:]
                assert len(samples) >= len(mc)
                for s, (w, target) in zip(samples, mc):
                    np.testing.assert_array_equal(s.state, w)
                    assert s.target == target
                extra = len(samples) - len(mc)
                assert extra == 0 or (case == "bootstrapped" and sensor == sensors[0] < 3)


def _moved(before, after):
    """Indices of the networks whose weights differ between two copies of a list."""
    return {i for i, (a, b) in enumerate(zip(_weights(before), _weights(after)))
            if not np.array_equal(a, b)}


@pytest.mark.parametrize("case", CASES)
def test_a_period_moves_only_the_networks_its_case_trains(case, recorded):
    # Case 1 evaluates and improves all four; Case 2 one sensor's Q network and
    # controller, the others frozen; Case 3 also keeps evaluating the Q networks
    # downstream of the learned sensor.
    rec = recorded(case)
    periods = rec.periods()
    assert len(rec.snapshots) == len(periods) + 1
    for (_, c0, q0), (_, c1, q1), (_, _, sensors) in zip(rec.snapshots, rec.snapshots[1:],
                                                          periods):
        evaluated = {"simultaneous": {0, 1, 2, 3}, "sequential": set(sensors),
                     "bootstrapped": set(range(sensors[0], 4))}[case]
        assert _moved(c0, c1) == set(sensors)
        assert _moved(q0, q1) == evaluated


def test_case_3_bootstrapped_targets_reach_the_learned_sensors_fits(recorded):
    # While sensor i+1 is learned, every pass stores T(i) (Eq. 16). Each period of sensor
    # i then appends U_i + Q(i+1)(w_{i+1}, policy_{i+1}(w_{i+1})) for all of them, with
    # the networks as the period starts (Eq. 18), to its LM windows and its batch fit.
    rec = recorded("bootstrapped")
    periods = rec.periods()
    snapshots = {step: (c, q) for step, c, q in rec.snapshots}
    window = rec.config.raw["online"]["window"]
    for first, end, (learned,) in periods:
        if learned == 3:
            continue
        flown = [ep for k, ep, _ in rec.episodes
                 if any(a <= k < b and s == [learned + 1] for a, b, s in periods)]
        controllers, q_nets = snapshots[first]
        expected = []
        for ep in flown:
            w_next = ep.states[0, learned + 1]
            target = float(ep.utility[0, learned])
            if np.all(np.isfinite(w_next)):
                z = policy_log_alpha(controllers[learned + 1], w_next[None])
                target += float(q_nets[learned + 1](w_next[None], z)[0])
            expected.append((ep.states[0, learned], ep.log_alpha[0, learned], target))
        lists = [samples for k, sensor, samples in rec.evaluations
                 if first <= k < end and sensor == learned]
        lists += [samples for step, sensor, samples in rec.fits
                  if step == end and sensor == learned]
        assert len(lists) == end - first + 1
        for n, samples in enumerate(lists):
            mc = min(n + 1, window) if n < end - first else end - first
            boot = samples[mc:]
            assert len(boot) == len(expected)
            for s, (w, z, target) in zip(boot, expected):
                np.testing.assert_array_equal(s.state, w)
                np.testing.assert_array_equal(s.log_alpha, z)
                assert s.target == pytest.approx(target, rel=1e-12)


def test_same_seed_same_history(small_offline, recorded):
    a = recorded("simultaneous").learner
    config, design, q_nets, _ = small_offline
    b = make_learner(config, "simultaneous", design, q_nets, simultaneous.steps(config),
                     config.raw["online"]["cases"]["simultaneous"]["step_limit"])
    simultaneous.learn(b)
    assert a.flight_log == b.flight_log
    assert a.verification == b.verification
    assert a.improvements == b.improvements


def test_a_different_seed_flies_a_different_flight(small_offline):
    _, design, q_nets, _ = small_offline
    a = make_learner(small_config(), "simultaneous", design, q_nets, 50, 0.2)
    b = make_learner(small_config(seed=1), "simultaneous", design, q_nets, 50, 0.2)
    assert not np.array_equal(a.trajectory.altitude_km, b.trajectory.altitude_km)


@pytest.mark.parametrize("sensor", [1, 3])
def test_the_exploration_band_keeps_every_state_within_the_explorations_reach(small_offline,
                                                                             sensor):
    """With ``online.improvement.rule: exploration_band`` no state's log alpha weight moves
    further than log(1 + exploration) from the controller's before the improvement; the
    paper's rule, with the same generous RMS limit, moves some further (so the band is
    what holds them), and both lower the mean Q.

    The controller's weights are global, so no step leaves the states the period did not
    see unmoved; at the 9 verification points' states (in no period's data) the band
    moves log alpha about as far as its reach, the paper's step far beyond it."""
    config, design, q_nets, _ = small_offline
    reach = math.log1p(config.exploration)
    moved, unseen = {}, {}
    for rule in ("paper", "exploration_band"):
        cfg = config.replace(online=dataclasses.replace(
            config.online, improvement=dataclasses.replace(config.online.improvement, rule=rule)))
        learner = make_learner(cfg, "simultaneous", design, q_nets, 40, 10.0)
        samples = [monte_carlo_samples(learner.time_step(explore=sensor)[0], sensor)[sensor]
                   for _ in range(20)]
        learner.batch_fit(sensor, samples)
        states = period_states(samples)
        points = learner.check_points()["rollout"].states[:, sensor]
        z_before = policy_log_alpha(learner.controllers[sensor], states)
        z_points = policy_log_alpha(learner.controllers[sensor], points)
        result = learner.improve(sensor, states)
        assert result["accepted_steps"] > 0 and result["q_after"] < result["q_before"]
        moved[rule] = np.abs(policy_log_alpha(learner.controllers[sensor], states) - z_before).max()
        unseen[rule] = np.abs(policy_log_alpha(learner.controllers[sensor], points)
                              - z_points).max()
    assert moved["exploration_band"] <= reach
    assert moved["paper"] > reach, moved
    # Not a guarantee of the band, a measurement: 0.19-0.22 here (19.1-20.4 for the paper's
    # step), 0.17-0.24 per controller update over Case 1's flights on seeds 0-2 (the
    # torch-era results).
    assert unseen["exploration_band"] < 1.5 * reach < unseen["paper"], unseen
