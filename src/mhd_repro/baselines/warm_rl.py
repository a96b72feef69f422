"""SAC and TD3 (Stable-Baselines3) warm-started from the seed's off-line design, as a
practitioner would start them; the environment, the checks and the gap closed are
``sac.py``'s (its helpers, imported), the agent is pre-trained on the nominal model first.

- Actor: regressed (MSE in the env's normalised action) on the design's actions at the
  states of nominal passes over the envelope, half flown by the design, half perturbed
  upstream (:func:`perturbation`) so that it copies the design off its path too, where the
  actual plant takes it. SAC's squashed mean is fitted; its log-std head is then set to
  the constant whose squashed sd is the paper's exploration (alpha x (1 + e), e uniform in
  +-``exploration``: sd 0.116 in log alpha, 0.018 normalised), the temperature learned from
  :data:`ENT_COEF` towards that starting policy's entropy. TD3: its actor likewise, its
  action noise and target-policy noise Gaussians of that sd (SB3's 0.2 is 11 times it).
- Critics: regressed on the return-to-go (:data:`GAMMA` = 1: a pass is four steps and J
  is undiscounted; SAC's soft targets add the starting policy's entropy term) of nominal
  passes with the design's actions explored as on-line (Eq. 7's data), and, in half of
  them, one section's perturbed by the design's own ``offline.perturbation`` so that the
  critics see what a larger step costs; then copied to the target critics.
- On-line: ``learning_starts=0`` (SB3 flies uniform random actions until then), the
  learning rate :data:`LEARNING_RATES`, on the actual plant over Case 1's flight, passes
  counted and checked as ``sac.py`` does. The replay buffer starts empty: nominal
  transitions would stay among its samples for the whole run, pulling the critics back to
  the model being corrected (500 passes of them changed little: seed 0, 150 passes).

torch takes the package's portable pins unless ``--native-torch`` lifts them for torch
alone (MKL's ``AUTO,STRICT`` branch, the CPU's best and reproducible on it; ATen's CPU
capability), in the command's own process: it must act before torch loads.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from .. import numerics, outputs
from ..config import PLANT_SECTIONS, load_config
from ..design.closed_loop import exit_mach, explore, policy_log_alpha, rollout
from ..design.offline import load_design
from ..gym_env import ALPHA_MIN, ChannelEnv, log_state_statistics
from ..online.results import add_optimum, check_optimum_plant
from ..physics.model_error import ModelError
from ..physics.plant import Plant
from ..progress import log

CONFIG_SECTIONS = (*PLANT_SECTIONS, "seed", "envelope", "online", "verification",
                   "offline", "exploration")
"""The config sections this stage reads."""
OUTPUTS = {"metrics": "metrics.json", "agent": "agent.zip"}
AGENTS = ("sac", "td3")
GAMMA = 1.0
ENT_COEF = 0.01
"""SAC's initial temperature, about the critics' curvature x sd^2 (0.005 of cost over the
exploration's sd): the entropy then holds the exploration where it started."""
LEARNING_RATES = {"sac": 3e-6, "td3": 1e-5}
"""On-line: a hundredth of SB3's defaults. At them and at a tenth of them the actor climbs
the critics' errors and chokes the flow within 30 passes (seed 0)."""
COMMON = 1.0
"""sd of the log factor on a whole section's currents in :func:`perturbation`."""
NATIVE_TORCH = {"MKL_CBWR": "AUTO,STRICT", "ATEN_CPU_CAPABILITY": None}
BATCH, FIT_RATE = 256, 1e-3
"""Pre-training: minibatch, and Adam's step, decaying linearly to zero."""


def _setenv(values: dict) -> None:
    for key, value in values.items():
        os.environ.pop(key, None) if value is None else os.environ.update({key: value})


def load_torch(native: bool):
    """(torch, its settings), loaded on the portable paths or :data:`NATIVE_TORCH`'s (the
    variables are put back once torch and MKL have read them)."""
    saved = {key: os.environ.get(key) for key in NATIVE_TORCH}
    if native and "torch" in sys.modules:
        raise ValueError("--native-torch must act before torch loads, and torch is "
                         "loaded already in this process")
    _setenv(NATIVE_TORCH if native else {})
    import torch

    settings = {"cpu_capability": torch.backends.cpu.get_cpu_capability(),
                "mkl_cbwr": hex(numerics.mkl_cbwr() or 0)}      # both read their variable
    _setenv(saved)
    torch.set_num_threads(1)
    return torch, settings


def exploration_sd(config) -> float:
    """sd of the exploration's log(1 + e), e uniform in +-eps, in the normalised action."""
    eps = config.exploration
    sd = np.std(np.log1p(np.linspace(-eps, eps, 200001)))
    return float(sd * 2.0 / (np.log(config.limits.current_max) - np.log(ALPHA_MIN)))


def normalise(log_alpha, config, clip=True):
    """log alpha -> the env's normalised action ([log ALPHA_MIN, log current_max] -> +-1)."""
    lo, hi = np.log(ALPHA_MIN), np.log(config.limits.current_max)
    a = 2 * (log_alpha - lo) / (hi - lo) - 1
    return np.clip(a, -1, 1) if clip else a


def observe(w, section, stats, sections=4):
    """The env's standardised observations (``ChannelEnv._observe``) of states w (m, 4)."""
    mean, sd = stats
    row = min(section, sections)
    z = np.clip((np.log(w) - mean[row]) / sd[row], -ChannelEnv.CLIP, ChannelEnv.CLIP)
    return np.hstack([z, np.eye(sections + 1)[np.full(len(w), section), :sections]])


def perturbation(config, rng, shape):
    """log-alpha offsets off the design's path: its own ``offline.perturbation`` N(0, 1) a
    weight and COMMON N(0, 1) on a whole section, which moves n_e (and the states
    downstream) as a model error of the recombination does; the former alone hardly
    widens the states, whose spread is the envelope's."""
    return (config.offline.perturbation * rng.standard_normal(shape)
            + COMMON * rng.standard_normal((*shape[:-1], 1)))


def nominal_passes(config, controllers, rng, passes, upstream=False, exploring=False,
                   wide=False) -> dict:
    """Steps of nominal passes over the envelope: rows of obs, the design's action at the
    state, the action flown (both normalised), return-to-go and steps left after it. ``upstream``: every section's log alpha perturbed (:func:`perturbation`);
    ``exploring``: explored (Eqs. 8-9); ``wide``: one drawn section's by
    ``offline.perturbation`` N(0, 1) instead, and only the steps from it on kept."""
    plant, stats = Plant(config, "nominal"), log_state_statistics(config)
    sections, n = len(controllers), controllers[0].basis.shape[1]
    alt, mach = config.envelope.sample(rng, passes)
    shape = (passes, sections, n)
    offsets = perturbation(config, rng, shape) if upstream else np.zeros(shape)
    if exploring:
        offsets = offsets + explore(rng, config.exploration, shape)
    first = rng.integers(0, sections, passes) if wide else np.zeros(passes, int)
    if wide:
        offsets[np.arange(passes), first] = (config.offline.perturbation
                                             * rng.standard_normal((passes, n)))
    r = rollout(plant, controllers, plant.inlet(alt, mach), 0, offsets)
    flown = np.isfinite(r.utility)
    rows = []
    for i in range(sections):      # (a clipped action would not be the one flown)
        inside = np.all(np.abs(normalise(r.log_alpha[:, i], config, clip=False)) <= 1, 1)
        k = flown[:, i] & (first <= i) & inside
        w = r.states[k, i]
        rows.append({"obs": observe(w, i, stats), "design": policy_log_alpha(controllers[i], w),
                     "action": r.log_alpha[k, i], "ret": -r.cost_to_go[k, i],
                     "left": np.sum(flown[k, i + 1:], axis=1)})
    data = {key: np.concatenate([row[key] for row in rows]) for key in rows[0]}
    data["design"], data["action"] = (normalise(data[key], config) for key in ("design", "action"))
    return data


def deterministic(model, obs):
    """The actor's deterministic action (SAC: its squashed mean)."""
    if hasattr(model.actor, "get_action_dist_params"):
        return model.actor.get_action_dist_params(obs)[0].tanh()
    return model.actor(obs)


def fit(torch, params, loss_of, n, iterations, rng):
    """Adam on minibatches of n samples (indices drawn from rng)."""
    opt = torch.optim.Adam(params, lr=FIT_RATE)
    for it in range(iterations):
        opt.param_groups[0]["lr"] = FIT_RATE * (1.0 - it / iterations)
        opt.zero_grad()
        loss_of(torch.as_tensor(rng.integers(0, n, BATCH))).backward()
        opt.step()


def residual(torch, model, data, config) -> dict:
    """The actor's deterministic action against the design's, in log alpha."""
    with torch.no_grad():
        a = deterministic(model, torch.as_tensor(data["obs"], dtype=torch.float32)).numpy()
    err = (a - data["design"]) * 0.5 * (np.log(config.limits.current_max) - np.log(ALPHA_MIN))
    return {"rms_log_alpha": float(np.sqrt(np.mean(err ** 2))),
            "max_abs_log_alpha": float(np.max(np.abs(err)))}


def pretrain_actor(torch, model, data, iterations, rng):
    """Fit the actor's deterministic action to the design's; copy it to TD3's target."""
    obs, target = (torch.as_tensor(data[k], dtype=torch.float32) for k in ("obs", "design"))
    fit(torch, model.actor.parameters(),
        lambda i: torch.mean((deterministic(model, obs[i]) - target[i]) ** 2),
        len(obs), iterations, rng)
    if hasattr(model, "actor_target"):
        model.actor_target.load_state_dict(model.actor.state_dict())


def set_exploration(torch, model, data, sd) -> dict:
    """SAC's log-std head -> the constant whose squashed sd is ``sd`` at the design's mean
    slope of tanh; the temperature's target -> that policy's entropy."""
    slope = 1.0 - data["design"] ** 2
    c = float(np.log(sd / np.mean(slope)))
    with torch.no_grad():
        model.actor.log_std.weight.zero_()
        model.actor.log_std.bias.fill_(c)
    entropy = float(slope.shape[1] * (0.5 * np.log(2 * np.pi * np.e) + c)
                    + np.mean(np.log(slope).sum(1)))
    model.target_entropy = entropy
    return {"log_std": c, "target_entropy": entropy, "ent_coef_init": ENT_COEF}


def pretrain_critic(torch, model, data, iterations, rng, bonus=0.0) -> dict:
    """Fit the critics to the return-to-go (+ ``bonus`` a step left: SAC's soft value),
    a tenth held out; copy them to the target critics."""
    obs, act = (torch.as_tensor(data[k], dtype=torch.float32) for k in ("obs", "action"))
    ret = torch.as_tensor(data["ret"] + bonus * data["left"], dtype=torch.float32)[:, None]
    order = torch.as_tensor(rng.permutation(len(obs)))
    held, train = order[: len(obs) // 10], order[len(obs) // 10:]

    def rms(idx):
        with torch.no_grad():
            return [float(torch.sqrt(torch.mean((q - ret[idx]) ** 2)))
                    for q in model.critic(obs[idx], act[idx])]

    before = rms(held)
    fit(torch, model.critic.parameters(),
        lambda i: sum(torch.mean((q - ret[train[i]]) ** 2)
                      for q in model.critic(obs[train[i]], act[train[i]])),
        len(train), iterations, rng)
    model.critic_target.load_state_dict(model.critic.state_dict())
    return {"held_out_rms_before": before, "held_out_rms_after": rms(held),
            "target_sd": float(ret.std()), "samples": len(obs)}


def points(config, kind, model=None, controllers=None) -> dict:
    """Mean cost and report exit Mach on the 9 points of plant ``kind``: of the model's
    deterministic policy in the env (``sac.check_points``'s loop), or of the design. The
    actual plant is the verification's (at a drift's end), read without noise."""
    k = config.verification.report_index()
    if controllers is not None:
        plant = (ModelError(config, 1).verification_plant if kind == "actual"
                 else Plant(config, kind))
        r = rollout(plant, controllers, plant.inlet(*config.verification.points()))
        return {"mean_cost": float(np.mean(r.cost)),
                "report_exit_mach": float(exit_mach(r, plant)[k])}
    env = ChannelEnv(config, kind, "envelope", observation="standardised", action="normalised",
                     passes=1)
    costs, exits = [], []
    for alt, mach in zip(*config.verification.points()):
        obs, _ = env.reset(options={"altitude_km": float(alt), "mach": float(mach)})
        total, done, info = 0.0, False, {}
        while not done:
            obs, reward, done, _, info = env.step(model.predict(obs, deterministic=True)[0])
            total += reward
        costs.append(-total)
        exits.append(info["exit_mach"])
    return {"mean_cost": float(np.mean(costs)), "report_exit_mach": float(exits[k])}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--agent", choices=AGENTS, required=True, help="the SB3 agent")
    parser.add_argument("--design", type=Path, default=Path("results/offline/design.npz"),
                        help="the seed's off-line design (the agent's start, the gap's start)")
    parser.add_argument("--optimum-dir", type=Path, required=True,
                        help="where the optimum stage wrote optimum.json and "
                             "optimum_currents.csv")
    for name, default, text in (
            ("passes", 750, "passes through the actual plant (episodes) to train for"),
            ("evaluate-every", 150, "passes between checks of the policy on the 9 points"),
            ("pretrain-passes", 2000, "nominal passes of each pre-training data set"),
            ("actor-iterations", 3000, "Adam steps of the actor's regression"),
            ("critic-iterations", 4000, "Adam steps of the critics' regression")):
        parser.add_argument(f"--{name}", type=int, default=default, help=text)
    parser.add_argument("--learning-rate", type=float, default=None,
                        help=f"on-line learning rate (default {LEARNING_RATES})")
    parser.add_argument("--native-torch", action="store_true",
                        help="lift the portable pins for torch alone (module docstring)")
    outputs.add_arguments(parser, OUTPUTS, None)


def check_arguments(args) -> None:
    if args.agent not in AGENTS:
        raise ValueError(f"unknown agent '{args.agent}': choose one of {', '.join(AGENTS)}")
    if args.passes < 1 or args.evaluate_every < 1 or args.passes % args.evaluate_every:
        raise ValueError(f"--passes {args.passes} must be a positive multiple of "
                         f"--evaluate-every {args.evaluate_every}")
    for name, least in (("pretrain_passes", 2), ("actor_iterations", 1),
                        ("critic_iterations", 1)):
        if getattr(args, name) < least:
            raise ValueError(f"--{name.replace('_', '-')} must be at least {least}, got "
                             f"{getattr(args, name)}")
    if args.learning_rate is not None and not args.learning_rate > 0:
        raise ValueError(f"--learning-rate must be positive, got {args.learning_rate}")
    if not Path(args.design).is_file():
        raise ValueError(f"--design {args.design}: no such file")


def build(args, config, torch):
    """The agent, pre-trained: (model, the pre-training's metrics)."""
    try:
        from stable_baselines3 import SAC, TD3
        from stable_baselines3.common.noise import NormalActionNoise
    except ImportError:
        raise ValueError("the warm-started agents need Stable-Baselines3, an optional "
                         "extra: pip install -e '.[sac]'") from None
    from .sac import environment

    controllers, _, _ = load_design(config, args.design)
    env = environment(config, passes=getattr(args, "passes", 1))
    env.reset(seed=config.seed)                 # the flight's draws follow the seed
    sd, shape = exploration_sd(config), env.action_space.shape
    rate = args.learning_rate or LEARNING_RATES[args.agent]
    common = dict(seed=config.seed, verbose=0, device="cpu", gamma=GAMMA, learning_starts=0,
                  learning_rate=rate)
    if args.agent == "sac":
        model = SAC("MlpPolicy", env, ent_coef=f"auto_{ENT_COEF}", **common)
    else:
        model = TD3("MlpPolicy", env, action_noise=NormalActionNoise(np.zeros(shape),
                                                                     np.full(shape, sd)),
                    target_policy_noise=sd, target_noise_clip=2.5 * sd, **common)
    rng = np.random.default_rng([config.seed, 31])
    half = args.pretrain_passes // 2
    flown = nominal_passes(config, controllers, rng, args.pretrain_passes - half)
    perturbed = nominal_passes(config, controllers, rng, half, upstream=True)
    both = {k: np.concatenate([flown[k], perturbed[k]]) for k in ("obs", "design")}
    info = {"passes": args.pretrain_passes, "gamma": GAMMA, "learning_rate": rate,
            "exploration_sd": sd, "actor": {"iterations": args.actor_iterations,
                                            "untrained": residual(torch, model, flown, config)}}
    pretrain_actor(torch, model, both, args.actor_iterations, rng)
    info["actor"].update(data=residual(torch, model, both, config),
                         design_passes=residual(torch, model, flown, config))
    if args.agent == "sac":
        info["exploration"] = set_exploration(torch, model, flown, sd)
        bonus = ENT_COEF * info["exploration"]["target_entropy"]
    else:
        bonus, info["exploration"] = 0.0, {"action_noise_sd": sd, "target_policy_noise": sd,
                                           "target_noise_clip": 2.5 * sd}
    explored = nominal_passes(config, controllers, rng, args.pretrain_passes - half,
                              exploring=True)
    wide = nominal_passes(config, controllers, rng, half, exploring=True, wide=True)
    info["critic"] = {"iterations": args.critic_iterations, "soft_bonus_per_step": bonus,
                      **pretrain_critic(torch, model, {k: np.concatenate([explored[k], wide[k]])
                                                       for k in explored},
                                        args.critic_iterations, rng, bonus)}
    info["points"] = {kind: {"design": points(config, kind, controllers=controllers),
                             "pretrained": points(config, kind, model)}
                      for kind in ("nominal", "actual")}
    return model, info


def run(args) -> int:
    check_arguments(args)
    config = load_config(args.config, args.overrides)
    started = time.time()
    torch, torch_settings = load_torch(args.native_torch)
    from .sac import check_points, design_check, train, verification_plant
    check_optimum_plant(verification_plant(config), args.optimum_dir)
    model, pretraining = build(args, config, torch)
    name, pretrained = f"warm_{args.agent}", time.time()
    before, check = design_check(config, args.design), check_points(model, config)
    log(f"[{name}] pre-trained ({pretrained - started:.0f} s): log alpha rms "
        f"{pretraining['actor']['design_passes']['rms_log_alpha']:.4f} on the design's "
        f"passes; 9-point mean cost {check['mean_cost']:.3f} (design {before['mean_cost']:.3f})")
    curve, check, flown = train(model, config, args.passes, args.evaluate_every, name,
                                started, check)
    rp = config.verification.report_point
    metrics = {"case": name, "agent": args.agent, "seed": config.seed,
               "steps": flown, "env_steps": int(model.num_timesteps), "before": before,
               "after": {k: check[k] for k in ("mean_cost", "report_exit_mach", "cost",
                                               "exit_mach")},
               "curve": curve,
               "report_point": {"altitude_km": rp.altitude_km, "mach": rp.mach, "profiles": {}},
               "pretraining": pretraining, "torch": torch_settings,
               **({"model_error": config.actual_plant.departures}
                  if config.actual_plant.departures else {})}
    add_optimum(metrics, verification_plant(config), args.optimum_dir)
    done = time.time()
    metrics["wall_time_s"] = {"pretraining": pretrained - started, "online": done - pretrained,
                              "total": done - started}
    paths = outputs.paths(args, OUTPUTS, Path(f"results/model_errors/reference/"
                                              f"seed{config.seed}/{name}"))
    paths["metrics"].write_text(json.dumps(metrics, indent=2))
    model.save(paths["agent"])
    print(f"[{name}] {flown} passes: 9-point mean cost {before['mean_cost']:.3f} "
          f"(design) -> {curve[0]['mean_cost']:.3f} (pre-trained) -> {check['mean_cost']:.3f}"
          f", gap closed {metrics['gap_closed']:.0%} ({done - started:.0f} s)")
    return 0
