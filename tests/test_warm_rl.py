"""SAC and TD3 warm-started from the off-line design (baselines/warm_rl.py), on tiny
instances: the pre-trained actor flies the design's actions, the critics' pre-training
fits, a seed decides a run, bad arguments say what is wrong, metrics.json has its keys."""

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3", reason="the optional extra [sac]")

from mhd_repro import cli                                    # noqa: E402
from mhd_repro.baselines import warm_rl                      # noqa: E402
from mhd_repro.config import load_config                     # noqa: E402
from mhd_repro.design.offline import load_design             # noqa: E402
from mhd_repro.gym_env import ChannelEnv, log_state_statistics  # noqa: E402

REPO_ROOT = Path(__file__).resolve().parents[1]
OPTIMUM = REPO_ROOT / "results" / "offline"
TOLERANCE = {"rms_log_alpha": 0.1, "max_abs_log_alpha": 0.4}
"""The tiny pre-training's actor against the design on fresh nominal passes, in log alpha
(10% of alpha in rms; the stage's default pre-training gets to about 0.005)."""
SAC_KEYS = {"case", "seed", "steps", "env_steps", "before", "after", "curve",
            "report_point", "optimum", "gap_closed"}
"""sac.py's metrics keys."""


@pytest.fixture(scope="module")
def design(request):
    """The main run's off-line design if the workflow made it, else a small one."""
    path = REPO_ROOT / "results" / "offline" / "design.npz"
    return path if path.exists() else request.getfixturevalue("small_offline")[1]


def argv(design, *extra):
    """A tiny TD3 run: 4 passes, pre-trained on 40 nominal passes."""
    return ["warm-rl", "--agent", "td3", "--design", str(design), "--optimum-dir", str(OPTIMUM),
            "--passes", "4", "--evaluate-every", "2", "--pretrain-passes", "40",
            "--actor-iterations", "40", "--critic-iterations", "20", *extra]


@pytest.fixture(scope="module")
def pretrained(design):
    """A SAC agent pre-trained on 100 nominal passes: (config, model, its metrics)."""
    torch, _ = warm_rl.load_torch(native=False)          # the portable pins, one thread
    config = load_config()
    args = argparse.Namespace(agent="sac", design=design, learning_rate=None,
                              pretrain_passes=100, actor_iterations=300, critic_iterations=150)
    model, info = warm_rl.build(args, config, torch)
    return config, model, info


def test_the_pretrained_actor_flies_the_designs_actions_on_nominal_passes(pretrained, design):
    config, model, _ = pretrained
    controllers, _, _ = load_design(config, design)
    raw = ChannelEnv(config, "nominal", "envelope")                   # log alpha, raw states
    agent = ChannelEnv(config, "nominal", "envelope", observation="standardised",
                       action="normalised")
    stats = log_state_statistics(config)
    errors = []
    for k in range(12):
        state, info = raw.reset(seed=100 + k)
        obs, info = agent.reset(options={key: info[key] for key in ("altitude_km", "mach")})
        done = False
        while not done:
            i = info["section"]
            # the stage's observations are the env's
            np.testing.assert_allclose(obs, warm_rl.observe(state[None], i, stats)[0], atol=1e-12)
            design_action = controllers[i].log_alpha(state[None])[0]
            errors.append(model.predict(obs, deterministic=True)[0]
                          - warm_rl.normalise(design_action, config))
            state, _, done, _, _ = raw.step(design_action)
            obs, _, _, _, info = agent.step(warm_rl.normalise(design_action, config))
    err = np.abs(errors) * 0.5 * (np.log(config.limits.current_max) - np.log(1e-3))
    assert len(errors) == 48
    assert np.sqrt(np.mean(err ** 2)) < TOLERANCE["rms_log_alpha"]
    assert err.max() < TOLERANCE["max_abs_log_alpha"]


def test_the_critics_pretraining_lowers_their_error_and_fills_the_targets(pretrained):
    _, model, info = pretrained
    critic = info["critic"]
    assert critic["samples"] > 200
    for before, after in zip(critic["held_out_rms_before"], critic["held_out_rms_after"]):
        assert after < 0.2 * before and after < 0.2 * critic["target_sd"]
    for q, target in zip(model.critic.parameters(), model.critic_target.parameters()):
        assert q.data.equal(target.data)


def test_sacs_exploration_starts_at_the_papers(pretrained):
    """The squashed sd of the pre-trained policy: the sd of log(1 + U(-0.2, 0.2)),
    normalised, at the design's mean tanh slope; the temperature aims at its entropy."""
    _, model, info = pretrained
    sd = 0.116568 * 2 / (np.log(500.0) - np.log(1e-3))
    assert info["exploration_sd"] == pytest.approx(sd, rel=1e-4)
    log_std = model.actor.log_std
    assert not log_std.weight.any()
    assert log_std.bias.detach().numpy() == pytest.approx(info["exploration"]["log_std"], rel=1e-6)
    assert -4.2 < info["exploration"]["log_std"] < -3.6
    assert model.target_entropy == info["exploration"]["target_entropy"] < -10


def test_a_seed_decides_the_run_and_metrics_json_has_the_keys(tmp_path, design):
    runs = []
    for name in ("a", "b"):
        assert cli.main(argv(design, "--out-dir", str(tmp_path / name))) == 0
        runs.append(json.loads((tmp_path / name / "metrics.json").read_text()))
        assert (tmp_path / name / "agent.zip").is_file()
    first, second = runs
    assert SAC_KEYS | {"agent", "pretraining", "wall_time_s", "torch"} <= set(first)
    assert first["agent"] == "td3" and first["case"] == "warm_td3" and first["steps"] == 4
    assert [p["step"] for p in first["curve"]] == [0, 2, 4]
    assert set(first["wall_time_s"]) == {"pretraining", "online", "total"}
    assert {"actor", "critic", "exploration", "points", "gamma"} <= set(first["pretraining"])
    assert set(first["pretraining"]["points"]) == {"nominal", "actual"}
    assert first["pretraining"]["exploration"]["target_policy_noise"] == pytest.approx(
        first["pretraining"]["exploration_sd"])
    for run in runs:
        del run["wall_time_s"]
    assert first == second


@pytest.mark.parametrize("change, message", [
    ({"agent": "ppo"}, "unknown agent 'ppo'"),
    ({"passes": 10, "evaluate_every": 4}, "must be a positive multiple"),
    ({"pretrain_passes": 1}, "--pretrain-passes must be at least 2"),
    ({"critic_iterations": 0}, "--critic-iterations must be at least 1"),
    ({"learning_rate": -1e-4}, "--learning-rate must be positive"),
    ({"design": Path("no/such/design.npz")}, "no such file"),
])
def test_bad_arguments_raise_value_errors_that_say_what(design, change, message):
    args = cli.build_parser("warm-rl").parse_args(argv(design, "--out-dir", "/nonexistent"))
    vars(args).update(change)
    with pytest.raises(ValueError, match=message):
        warm_rl.run(args)


def test_native_torch_refuses_once_torch_is_loaded():
    import torch  # noqa: F401  (this process's torch keeps the portable pins)

    with pytest.raises(ValueError, match="before torch loads"):
        warm_rl.load_torch(native=True)
