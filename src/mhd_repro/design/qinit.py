"""Q-network initialisation from the off-line design (Eq. 7; spec section 5).

For each sensor i, Q*(w_i, alpha_i) = U_i(w_i, alpha_i) + V*(i+1)(w_{i+1}) on the nominal
model, with V*(5) the exit cost (which the plant books into U_4, as the on-line Monte
Carlo targets do). Samples: states at sensor i flown by the designed controllers with
upstream alpha perturbed by exp(0.3 N(0,1)) (the design's ``perturbation``), and
alpha_i = policy x (1 + eps), eps uniform in the exploration range, the controls the
on-line phase will try.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from .closed_loop import explore, policy_log_alpha, rollout, section_currents
from ..config import Config, load_config
from .fitting import fit_network, rms, split
from . import networks
from .networks import QNetwork, state_features
from ..progress import log
from .offline import load_design
from ..physics.plant import Plant
from .. import outputs

CONFIG_SECTIONS = ("channel", "gas", "plasma", "limits", "cost", "integrator", "seed",
                   "envelope", "offline", "exploration")
"""The config sections this stage reads; its rule tracks exactly these as params. The
nominal model only: no actual_plant (a model error leaves the Q initialisation alone)."""


def q_samples(config: Config, controllers, values, rng: np.random.Generator, index: int,
              n: int):
    """Samples of Eq. 7 at sensor ``index`` (0-based): (w (m, 4), log alpha (m, N), Q (m,))."""
    plant = Plant(config, "nominal")
    sections = len(controllers)
    perturbation = config.offline.perturbation
    eps = config.exploration
    altitude, mach = config.envelope.sample(rng, n)
    offsets = perturbation * rng.standard_normal((n, sections, controllers[0].basis.shape[1]))
    w = rollout(plant, controllers, plant.inlet(altitude, mach), 0, offsets,
                stop=index).states[:, index]     # upstream of sensor ``index`` only
    w = w[np.all(np.isfinite(w), axis=1)]
    z = policy_log_alpha(controllers[index], w)
    z = z + explore(rng, eps, z.shape)
    w_next, utility, choked, _ = plant.section(w, section_currents(controllers[index], z), index)
    q = utility.copy()
    if index + 1 < sections:
        v_next = values[index + 1](np.where(choked[:, None], w, w_next))
        q += np.where(choked, 0.0, v_next)
    return w, z, q


def fit_q_network(q_net: QNetwork, w, z, q, iterations: int, held_out: float,
                  rng: np.random.Generator) -> dict:
    """Fit Q network i on samples of Eq. 7; returns held-out errors in cost units."""
    q_net.features.fit(state_features(w))
    q_net.controls.fit(z)
    q_net.target.fit(q[:, None])
    target = q_net.target(q[:, None])
    train, held = split(len(w), held_out, rng)
    fit_network(q_net, q_net.inputs(w[train], z[train]), target[train], iterations)
    err = q_net(w[held], z[held]) - q[held]
    return {"held_out_rms": float(rms(err)), "target_std": float(np.std(q, ddof=1)),
            "samples": int(len(w))}


def initialise_q_networks(config: Config, design_path: Path):
    """(q_networks, metrics) from the design; deterministic under ``config.seed``."""
    controllers, values, _ = load_design(config, design_path)
    settings = config.offline
    rng = np.random.default_rng([config.seed, 7])
    net_rng = np.random.default_rng([config.seed, 8])
    q_networks, metrics = [], []
    for i in range(len(controllers)):
        w, z, q = q_samples(config, controllers, values, rng, i, settings.q_samples_per_sensor)
        q_net = QNetwork.new(net_rng)
        fit = fit_q_network(q_net, w, z, q, settings.fit_iterations, settings.held_out, net_rng)
        fit["sensor"] = i + 1
        log(f"qinit: sensor {i + 1}: Q held-out rms {fit['held_out_rms']:.4f} "
            f"(target std {fit['target_std']:.3f}, {fit['samples']} samples)")
        q_networks.append(q_net)
        metrics.append(fit)
    return q_networks, metrics


def save_q_networks(q_networks, path: Path) -> None:
    networks.save(path, q_networks=q_networks)


def load_q_networks(path: Path) -> list[QNetwork]:
    return networks.load(path, q_networks=QNetwork.from_arrays)["q_networks"]


OUTPUTS = {"q_networks": "q_networks.npz", "metrics": "qinit_metrics.json"}
"""The stage's outputs: name -> file name under --out-dir."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--design", type=Path, default=Path("results/offline/design.npz"))
    outputs.add_arguments(parser, OUTPUTS, "results/offline")


def run(args) -> int:
    config = load_config(args.config, args.overrides)
    t0 = time.time()
    q_networks, metrics = initialise_q_networks(config, args.design)
    paths = outputs.paths(args, OUTPUTS)
    save_q_networks(q_networks, paths["q_networks"])
    paths["metrics"].write_text(json.dumps({"sensors": metrics}, indent=2))
    log(f"qinit: done ({time.time() - t0:.1f} s)")
    return 0
