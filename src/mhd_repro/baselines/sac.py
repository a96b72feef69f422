"""An off-the-shelf deep RL agent, as a Gymnasium user would try first: SAC
(Stable-Baselines3, the optional extra ``pip install -e '.[sac]'``) from scratch on the
channel environment (``gym_env.py``), flown over the on-line flight on the actual plant.

What a new user would do, and no more: ``SAC("MlpPolicy", env, seed=seed)`` with
Stable-Baselines3's defaults, on ``ChannelEnv(plant="actual", flight="trajectory",
observation="standardised", action="normalised")``. One environment episode is one pass
(four steps, one per section), so the passes are counted as finished episodes. The agent
starts from nothing: no off-line design, no nominal model. Its policy is checked as the
cases' controllers are, on the 9 points of Eq. 20 with deterministic actions, every
``--evaluate-every`` passes; the gap closed is against the seed's off-line design on the
actual plant (the cases' "before") and the optimum. Its draws follow the config seed, but
Stable-Baselines3's arithmetic (Adam, its distributions) takes no portability pin: these
rows are the same on one machine, not to the bit on every CPU.

Outputs: ``metrics.json`` (an on-line run's keys: before, after, the learning curve, the
optimum and the gap closed) and the agent ``sac.zip`` (not committed).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from .. import outputs
from ..config import PLANT_SECTIONS, load_config
from ..design.closed_loop import exit_mach, rollout
from ..design.offline import load_design
from ..gym_env import ChannelEnv
from ..online.results import add_optimum, check_optimum_plant
from ..physics.model_error import ModelError
from ..physics.plant import Plant
from ..progress import log

CONFIG_SECTIONS = (*PLANT_SECTIONS, "seed", "envelope", "online", "verification")
"""The config sections this stage reads; its rule tracks exactly these as params."""
OUTPUTS = {"metrics": "metrics.json", "agent": "sac.zip"}
"""The stage's outputs: name -> file name under --out-dir."""
NAME = "sac"
"""The method's name in the run lists (``cases.OFF_THE_SHELF``)."""


def environment(config, flight: str = "trajectory", passes: int = 1) -> ChannelEnv:
    """The environment as such an agent wants it (module docstring); ``passes``: the
    flight's length, for a model-error family's draws (``ChannelEnv``)."""
    return ChannelEnv(config, "actual", flight, observation="standardised",
                      action="normalised", passes=passes)


def verification_plant(config) -> Plant:
    """The plant the 9 points fly: the actual plant, at a drift's end with a drift
    (``ModelError.verification_plant``, as the cases' verification)."""
    return ModelError(config, 1).verification_plant


def check_points(model, config) -> dict:
    """The deterministic policy on the 9 points: mean cost J and exit Mach at the report
    point (as ``Learner.check_points``: the verification's plant and, with sensor noise,
    its one draw of readings)."""
    env = environment(config, "envelope")
    points = list(zip(*config.verification.points()))
    noise = env.verification_noise(len(points))
    costs, exits = [], []
    for k, (alt, mach) in enumerate(points):
        options = {"altitude_km": float(alt), "mach": float(mach)}
        if noise is not None:
            options["readings_noise"] = noise[k]
        obs, _ = env.reset(options=options)
        total, done, info = 0.0, False, {}
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, done, _, info = env.step(action)
            total += reward
        costs.append(-total)
        exits.append(info["exit_mach"])
    k = config.verification.report_index()
    return {"mean_cost": float(np.mean(costs)), "report_exit_mach": float(exits[k]),
            "cost": costs, "exit_mach": exits}


def design_check(config, design: Path) -> dict:
    """The seed's off-line design on the 9 points of the actual plant: the gap's start."""
    controllers, _, _ = load_design(config, design)
    errors = ModelError(config, 1)
    plant = errors.verification_plant
    inlets = plant.inlet(*config.verification.points())
    r = rollout(plant, controllers, inlets, sensor_noise=errors.check_noise(len(inlets)))
    exits = exit_mach(r, plant)
    return {"mean_cost": float(np.mean(r.cost)),
            "report_exit_mach": float(exits[config.verification.report_index()]),
            "cost": r.cost.tolist(), "exit_mach": exits.tolist()}


def train(model, config, passes: int, every: int, name: str, started: float,
          first: dict) -> tuple[list[dict], dict, int]:
    """Trains a Stable-Baselines3 ``model`` on its environment for ``passes`` passes
    (finished episodes), checking its deterministic policy on the 9 points every ``every``
    (:func:`check_points`): (the learning curve, from the check ``first``; the last check;
    the passes flown). Shared by this stage and the warm-started agents'."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Passes(BaseCallback):
        """Stops learning after ``target`` finished episodes (passes)."""

        def __init__(self):
            super().__init__()
            self.passes, self.target = 0, 0

        def _on_step(self) -> bool:
            self.passes += int(np.sum(self.locals["dones"]))
            return self.passes < self.target

    counter, check = Passes(), first
    curve = [{"step": 0, "mean_cost": first["mean_cost"],
              "report_exit_mach": first["report_exit_mach"]}]
    for target in range(every, passes + 1, every):
        counter.target = target
        model.learn(total_timesteps=10 ** 9, callback=counter, reset_num_timesteps=False)
        check = check_points(model, config)
        curve.append({"step": counter.passes, "mean_cost": check["mean_cost"],
                      "report_exit_mach": check["report_exit_mach"]})
        log(f"[{name}] {counter.passes} passes: 9-point mean cost {check['mean_cost']:.3f}, "
            f"exit Mach at the report point {check['report_exit_mach']:.3f} "
            f"({time.time() - started:.0f} s)")
    return curve, check, counter.passes


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--design", type=Path, default=Path("results/offline/design.npz"),
                        help="the seed's off-line design (the gap's start only)")
    parser.add_argument("--optimum-dir", type=Path, required=True,
                        help="where the optimum stage wrote optimum.json and "
                             "optimum_currents.csv")
    parser.add_argument("--passes", type=int, default=750,
                        help="passes through the actual plant (episodes) to train for")
    parser.add_argument("--evaluate-every", type=int, default=150,
                        help="passes between checks of the policy on the 9 points")
    outputs.add_arguments(parser, OUTPUTS, None)


def run(args) -> int:
    try:
        from stable_baselines3 import SAC
    except ImportError:
        raise ValueError("the SAC baseline needs Stable-Baselines3, an optional extra: "
                         "pip install -e '.[sac]'") from None
    if args.passes < 1 or args.evaluate_every < 1 or args.passes % args.evaluate_every:
        raise ValueError(f"--passes {args.passes} must be a positive multiple of "
                         f"--evaluate-every {args.evaluate_every}")
    config = load_config(args.config, args.overrides)
    torch.set_num_threads(1)
    started = time.time()
    check_optimum_plant(verification_plant(config), args.optimum_dir)

    env = environment(config, passes=args.passes)
    env.reset(seed=config.seed)                 # the flight's draws follow the seed
    model = SAC("MlpPolicy", env, seed=config.seed, verbose=0, device="cpu")
    before = design_check(config, args.design)
    curve, check, flown = train(model, config, args.passes, args.evaluate_every, NAME,
                                started, check_points(model, config))
    rp = config.verification.report_point
    metrics = {"case": NAME, "seed": config.seed, "steps": flown,
               "env_steps": int(model.num_timesteps),
               "before": before, "after": {"mean_cost": check["mean_cost"],
                                           "report_exit_mach": check["report_exit_mach"],
                                           "cost": check["cost"],
                                           "exit_mach": check["exit_mach"]},
               "curve": curve,
               "report_point": {"altitude_km": rp.altitude_km, "mach": rp.mach,
                                "profiles": {}},
               **({"model_error": config.actual_plant.departures}
                  if config.actual_plant.departures else {})}
    add_optimum(metrics, verification_plant(config), args.optimum_dir)
    paths = outputs.paths(args, OUTPUTS,
                          Path(f"results/model_errors/reference/seed{config.seed}/sac"))
    paths["metrics"].write_text(json.dumps(metrics, indent=2))
    model.save(paths["agent"])
    print(f"[{NAME}] {flown} passes: 9-point mean cost {before['mean_cost']:.3f} -> "
          f"{check['mean_cost']:.3f}, gap closed {metrics['gap_closed']:.0%} "
          f"({time.time() - started:.0f} s)")
    return 0
