"""The channel as a Gymnasium environment: the API as gymnasium's checker sees it, and an
episode is the plant's pass, section by section."""

import contextlib
import io
import re
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from mhd_repro.config import load_config
from mhd_repro.online.flight import trajectory
from mhd_repro.gym_env import ChannelEnv
from mhd_repro.design.networks import gaussian_basis
from mhd_repro.design.baseline_policy import uniform_log_alpha
from mhd_repro.physics.plant import Plant, mach_number

# The example of docs/command-line.md, run as it is printed there.
README_EXAMPLE = """
from mhd_repro.gym_env import ChannelEnv; from mhd_repro.design.baseline_policy import uniform_log_alpha; import numpy as np
env = ChannelEnv(plant="actual")
obs, info = env.reset(seed=0, options={"altitude_km": 30.0, "mach": 8.0})
action, total, done = np.log(11.0) + uniform_log_alpha(), 0.0, False   # ~11 A/m^2 in every group
while not done: obs, reward, done, _, info = env.step(action); total += reward
print(f"exit Mach {info['exit_mach']:.3f}, total reward {total:.3f}")
"""

# What check_env says of the spaces by design (ChannelEnv's docstring): the action is log
# alpha itself, not a [-1, 1] box, and the model sets no upper bound on the state.
EXPECTED_WARNINGS = ("For Box action spaces, we recommend using a symmetric and normalized",
                     "A Box observation space maximum value is infinity")
REPORT_POINT = {"altitude_km": 30.0, "mach": 8.0}


@pytest.fixture(scope="module")
def config():
    return load_config()


def episode(env, action, **reset):
    """Fly one episode with ``action`` (5,) or a callable of the section; returns
    (observations (steps + 1, 4), rewards (steps,), last info)."""
    obs, info = env.reset(**reset)
    observations, rewards, terminated = [obs], [], False
    while not terminated:
        a = action(info["section"]) if callable(action) else action
        obs, reward, terminated, truncated, info = env.step(a)
        assert truncated is False
        observations.append(obs)
        rewards.append(reward)
    return np.array(observations), np.array(rewards), info


@pytest.mark.parametrize("flight_kind", ChannelEnv.FLIGHTS)
@pytest.mark.parametrize("kind", Plant.KINDS)
def test_check_env_passes_with_only_the_documented_warnings(kind, flight_kind):
    env = gymnasium.make("mhd_repro/Channel-v0", plant=kind, flight=flight_kind)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    messages = [str(w.message) for w in caught]
    assert len(messages) == len(EXPECTED_WARNINGS)
    assert all(any(e in m for m in messages) for e in EXPECTED_WARNINGS), messages


@pytest.mark.parametrize("kind", Plant.KINDS)
@pytest.mark.parametrize("altitude, mach, current", [(30.0, 8.0, 11.0), (27.0, 8.8, 16.0),
                                                     (33.0, 7.2, 40.0)])   # the last chokes
def test_the_rewards_sum_to_minus_the_cost_of_the_same_pass(config, kind, altitude, mach,
                                                            current):
    env = ChannelEnv(config, kind)
    rng = np.random.default_rng(1)
    log_alpha = np.log(current) + uniform_log_alpha() + 0.3 * rng.standard_normal((4, 5))
    obs, rewards, info = episode(env, lambda i: log_alpha[i],
                                 options={"altitude_km": altitude, "mach": mach})
    basis = gaussian_basis()
    currents = np.minimum(np.exp(log_alpha) @ basis.T, config.limits.current_max).ravel()
    whole = Plant(config, kind).fly(altitude, mach, currents[None])   # one integration
    # measured: 2e-15, the same RK4 steps (none straddles a group boundary) summed apart
    assert -rewards.sum() == pytest.approx(whole.cost[0], rel=1e-12)
    assert info["choked"] == whole.choked[0]
    assert info["exit_mach"] == pytest.approx(whole.exit_mach[0], rel=1e-12)
    sensors = len(rewards) if info["choked"] else len(rewards) + 1   # the last obs: the choke
    np.testing.assert_allclose(obs[:sensors], whole.sensor_states[0, :sensors], rtol=1e-12)
    if info["choked"]:
        assert info["x_choke"] == pytest.approx(whole.x_choke[0], rel=1e-12)


def test_the_actual_plant_differs_from_the_nominal_model(config):
    action = np.log(11.0) + uniform_log_alpha()
    nominal = episode(ChannelEnv(config, "nominal"), action, options=REPORT_POINT)
    actual = episode(ChannelEnv(config, "actual"), action, options=REPORT_POINT)
    np.testing.assert_array_equal(nominal[0][0], actual[0][0])       # the same inlet
    # 1.6 x the recombination: fewer electrons, less interaction, a faster exit
    assert np.all(actual[0][1:, 3] < nominal[0][1:, 3])
    assert actual[2]["exit_mach"] > nominal[2]["exit_mach"] + 0.1


def test_a_choking_action_ends_the_episode_with_the_penalty(config):
    env = ChannelEnv(config)
    env.reset(options=REPORT_POINT)
    obs, reward, terminated, _, info = env.step(env.action_space.high)
    assert terminated and info["choked"] and info["section"] == 1
    np.testing.assert_array_equal(info["currents"], config.limits.current_max)
    assert mach_number(obs, config.gas.gamma) == pytest.approx(config.limits.choke_mach,
                                                                abs=1e-6)
    assert 0 < info["x_choke"] < config.channel.length / 4
    plant = Plant(config)
    seg = plant.propagate(plant.inlet(30.0, 8.0), info["currents"][None])
    penalty = plant.exit_cost(np.array([info["exit_mach"]]), np.array([info["x_choke"]]))[0]
    assert -reward == pytest.approx(seg.choke_cost_integral[0] + penalty, rel=1e-12)
    assert penalty > config.cost.r2 * 0.75
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(env.action_space.high)


def test_actions_outside_the_box_are_clipped_to_it(config):
    env = ChannelEnv(config)
    low = episode(env, env.action_space.low, options=REPORT_POINT)
    lower = episode(env, env.action_space.low - 5.0, options=REPORT_POINT)
    np.testing.assert_array_equal(low[1], lower[1])


@pytest.mark.parametrize("flight_kind", ChannelEnv.FLIGHTS)
def test_the_seed_decides_everything(config, flight_kind):
    def three_episodes(seed):
        env = ChannelEnv(config, "actual", flight_kind)
        env.action_space.seed(seed)
        runs = [episode(env, lambda i: env.action_space.sample(), seed=seed)]
        runs += [episode(env, lambda i: env.action_space.sample()) for _ in range(2)]
        return ([r[0] for r in runs], [r[1] for r in runs],
                [(r[2]["altitude_km"], r[2]["mach"]) for r in runs])

    first, again, other = three_episodes(3), three_episodes(3), three_episodes(4)
    for a, b in zip(first[:2], again[:2]):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    assert first[2] == again[2]
    assert first[2][0][0] != other[2][0][0]   # a different seed, a different altitude


def test_the_trajectory_is_the_online_flight(config):
    env = ChannelEnv(config, flight="trajectory")
    conditions = [env.reset(seed=7)[1]] + [env.reset()[1] for _ in range(59)]
    expected = trajectory(config, 60, np.random.default_rng(7))   # gymnasium seeds PCG64 alike
    np.testing.assert_array_equal([c["altitude_km"] for c in conditions], expected.altitude_km)
    np.testing.assert_array_equal([c["mach"] for c in conditions], expected.mach)
    assert conditions[0]["mach"] == 7.2 and conditions[24]["mach"] == 8.8
    assert env.reset(seed=7)[1] == conditions[0]                 # a seeded reset restarts it


@pytest.mark.parametrize("make, problem", [
    (lambda c: ChannelEnv(c, plant="ideal"), "unknown plant 'ideal'"),
    (lambda c: ChannelEnv(c, flight="random"), "unknown flight 'random'"),
    (lambda c: ChannelEnv(c).reset(options={"altitude_km": 40.0, "mach": 8.0}),
     r"altitude_km 40.0 is outside the envelope \[27.0, 33.0\] km"),
    (lambda c: ChannelEnv(c).reset(options={"altitude_km": 30.0, "mach": 9.5}),
     r"mach 9.5 is outside the envelope \[7.2, 8.8\]"),
    (lambda c: ChannelEnv(c).reset(options={"altitude_km": 30.0}), "exactly"),
])
def test_bad_arguments_raise_value_errors_that_say_what(config, make, problem):
    with pytest.raises(ValueError, match=problem):
        make(config)


@pytest.mark.parametrize("action", [np.zeros(4), np.full(5, np.nan)])
def test_a_malformed_action_raises(config, action):
    env = ChannelEnv(config)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite log alpha of shape"):
        env.step(action)


def test_the_readme_example_runs(config):
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(README_EXAMPLE, {})
    printed = re.fullmatch(r"exit Mach (\S+), total reward (\S+)\n", out.getvalue())
    # ~ the nominal model's best uniform current here: on the actual plant the flow leaves
    # well above M_e = 1.5 (more recombination, less interaction)
    assert float(printed[1]) == pytest.approx(1.843, abs=2e-3)
    assert float(printed[2]) == pytest.approx(4.050, abs=2e-3)


# --- what off-the-shelf agents expect (issue 17) -----------------------------------------
def _agent_env(config, kind="actual", flight="envelope"):
    return ChannelEnv(config, kind, flight, observation="standardised", action="normalised")


@pytest.mark.parametrize("flight_kind", ChannelEnv.FLIGHTS)
def test_check_env_passes_the_agent_options_without_the_space_warnings(flight_kind):
    env = gymnasium.make("mhd_repro/Channel-v0", plant="actual", flight=flight_kind,
                         observation="standardised", action="normalised")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    messages = [str(w.message) for w in caught]
    assert not any(e in m for m in messages for e in EXPECTED_WARNINGS), messages


@pytest.mark.parametrize("altitude, mach, current", [(30.0, 8.0, 11.0), (33.0, 7.2, 40.0)])
def test_the_agent_options_fly_the_same_pass_and_say_the_section(config, altitude, mach,
                                                                  current):
    raw, agent = ChannelEnv(config, "actual"), _agent_env(config)
    rng = np.random.default_rng(2)
    log_alpha = np.log(current) + uniform_log_alpha() + 0.3 * rng.standard_normal((4, 5))
    lo, hi = raw.action_space.low, raw.action_space.high
    normalised = 2.0 * (log_alpha - lo) / (hi - lo) - 1.0
    options = {"altitude_km": altitude, "mach": mach}
    states, raw_rewards, raw_info = episode(raw, lambda i: log_alpha[i], options=options)
    obs, rewards, info = episode(agent, lambda i: normalised[i], options=options)
    # the reward sum is still -J of the pass, and the episode the same
    np.testing.assert_allclose(rewards, raw_rewards, rtol=1e-12)
    assert info["exit_mach"] == pytest.approx(raw_info["exit_mach"], rel=1e-12)
    # the one-hot says the section the next action sets; none after the last
    onehot = obs[:, 4:]
    assert onehot.shape[1] == 4
    for k in range(len(rewards)):
        np.testing.assert_array_equal(onehot[k], np.eye(4)[k])
    np.testing.assert_array_equal(onehot[-1], np.zeros(4))
    # log states standardised by the sensor's statistics: order one (raw n_e is ~1e17)
    assert np.all(np.abs(obs[:, :4]) <= ChannelEnv.CLIP)
    if not info["choked"]:
        assert np.all(np.abs(obs[:, :4]) < 3.0), obs


def test_unknown_agent_options_are_refused(config):
    with pytest.raises(ValueError, match="unknown observation 'scaled'"):
        ChannelEnv(config, observation="scaled")
    with pytest.raises(ValueError, match="unknown action 'alpha'"):
        ChannelEnv(config, action="alpha")


# --- the model-error families (physics/model_error.py) in the environment ---------------
LOAD = "actual_plant.load_factor_spread=0.1"
NOISE = "actual_plant.sensor_noise=[0.02,0.01,0.01,0.2]"
DRIFT = ("actual_plant.recombination_drift=0.4", "actual_plant.drift_passes=6")


def _passes(env, count, action, seed=5):
    """``count`` trajectory passes from a seeded reset: [(raw observations, rewards, info)]."""
    runs = [episode(env, action, seed=seed)]
    return runs + [episode(env, action) for _ in range(count - 1)]


@pytest.mark.parametrize("overrides", [(LOAD,), DRIFT])
def test_each_pass_flies_the_familys_plant_of_that_pass(overrides):
    """Pass p of the trajectory flies ModelError.flight_plant(p): the leg's load, or the
    drift's factor at p; the same action on the reference's plant gives other rewards."""
    from mhd_repro.physics.model_error import ModelError

    family = load_config(None, list(overrides))
    passes = 2 * family.online.leg_steps + 2          # into the third leg
    env = ChannelEnv(family, "actual", "trajectory", passes=passes)
    action = np.log(20.0) + uniform_log_alpha()
    runs = _passes(env, passes, action)
    errors = ModelError(family, passes)
    reference = Plant(family, "actual")
    differs = 0
    for p in (0, 1, family.online.leg_steps, passes - 1):
        _, rewards, info = runs[p]
        for plant, expect_same in ((errors.flight_plant(p), True), (reference, False)):
            _, own, _ = episode(_fixed(plant, family), action, options={
                "altitude_km": info["altitude_km"], "mach": info["mach"]})
            if expect_same:
                np.testing.assert_array_equal(rewards, own)
            else:
                differs += not np.array_equal(rewards, own)
    assert differs >= 3


def _fixed(plant, config):
    """An environment that flies ``plant`` at a given condition (the reference's code path)."""
    env = ChannelEnv(config, "nominal", "envelope")
    env.plant = env._episode_plant = plant
    return env


def test_sensors_read_the_familys_noise_and_the_plant_flies_the_true_state(config):
    """With sensor noise, each raw observation is the noiseless run's state times the
    family's draw for that pass and sensor; the rewards (the plant's) do not change."""
    from mhd_repro.physics.model_error import ModelError

    noisy = load_config(None, [NOISE])
    action = np.log(20.0) + uniform_log_alpha()
    with_noise = _passes(ChannelEnv(noisy, "actual", "trajectory", passes=3), 3, action)
    without = _passes(ChannelEnv(config, "actual", "trajectory"), 3, action)
    draws = ModelError(noisy, 3).flight_noise(3)                      # (passes, sensors, 4)
    for p, ((obs_n, rew_n, _), (obs, rew, _)) in enumerate(zip(with_noise, without)):
        np.testing.assert_array_equal(rew_n, rew)
        np.testing.assert_allclose(obs_n, obs * draws[p, :len(obs)], rtol=1e-15)
        assert not np.allclose(obs_n, obs)


def test_the_familys_draws_restart_with_a_seeded_reset_and_end_with_its_passes():
    family = load_config(None, [LOAD, NOISE])
    env = ChannelEnv(family, "actual", "trajectory", passes=2)
    action = np.log(20.0) + uniform_log_alpha()
    first = _passes(env, 2, action)
    again = _passes(env, 2, action)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a[0], b[0])
        np.testing.assert_array_equal(a[1], b[1])
    env.reset()          # a vectorised env's reset after the last pass: allowed, never flown
    with pytest.raises(ValueError, match="built for passes=2"):
        env.step(action)
    with pytest.raises(ValueError, match="needs passes=N"):
        ChannelEnv(family, "actual", "trajectory")
    ChannelEnv(family, "nominal", "trajectory")       # the nominal model has no family
