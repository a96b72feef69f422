"""What the three on-line algorithms share (Sec. V): the flight loop with exploration,
Monte Carlo targets (Eq. 10), semi-batch LM policy evaluation, steepest-descent policy
improvement (Eqs. 11-12) and the verification of Eq. 19 every 30 time steps.

Everything runs on the actual plant; the networks start from the off-line design.
"""

from __future__ import annotations

import copy
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..design.closed_loop import Rollout, rollout
from ..design.closed_loop import exit_mach as rollout_exit_mach
from ..config import Config
from .flight import exploration_offset, flight
from .levenberg_marquardt import (Damping, flat_parameters, functional, jacobian, lm_fit,
                                   lm_step, set_flat_parameters)
from ..design.networks import Controller, QNetwork, tensor as t
from ..design.offline import load_design
from ..physics.plant import Plant
from ..portable import sqrt
from ..progress import Progress
from ..design.qinit import load_q_networks


@dataclass(frozen=True)
class Sample:
    """One Monte Carlo sample of Eq. 10 (or a bootstrapped one, Eq. 18) for a Q network."""

    state: np.ndarray
    """(4,) w_i."""
    log_alpha: np.ndarray
    """(N,) log alpha_i applied."""
    target: float
    """Cost-to-go target from sensor i."""


def monte_carlo_samples(episode: Rollout, explored: int) -> dict[int, Sample]:
    """Eq. 10: sensors at and downstream of the explored section whose pass reached them.

    The target is the sum of the observed section utilities from sensor i to the exit
    (the exit cost and any choking penalty sit in the utility of the last section flown).
    """
    ctg = episode.cost_to_go[0]
    return {i: Sample(episode.states[0, i], episode.log_alpha[0, i], float(ctg[i]))
            for i in range(explored, episode.utility.shape[1]) if np.isfinite(ctg[i])}


@dataclass
class Learner:
    """The on-line learner's state: networks, LM damping, flight, clocks and logs."""

    config: Config
    case: str
    controllers: list[Controller]
    q_networks: list[QNetwork]
    step_limit: float
    rng: np.random.Generator
    steps: int
    plant: Plant = field(init=False)
    damping: list[Damping] = field(init=False)
    step: int = 0
    verified_at: int = -1
    """The step of the last verification (a step is verified once)."""
    flight_log: list[dict] = field(default_factory=list)
    verification: list[dict] = field(default_factory=list)
    improvements: list[dict] = field(default_factory=list)
    curve: list[dict] = field(default_factory=list)
    """At each verification: step, 9-point mean cost, exit Mach at the report point."""
    started: float = field(default_factory=time.time)

    def __post_init__(self):
        self.plant = Plant(self.config, "actual")
        floor = self.config.raw["online"]["damping_floor"]
        self.damping = [Damping(mu=1.0, floor=floor) for _ in self.q_networks]
        self.trajectory = flight(self.config, self.steps, self.rng)
        self.settings = self.config.raw["online"]
        self.initial = self.check_points()
        self.progress = Progress(range(self.steps), self.steps, f"[{self.case}] step", every=2.0)

    @property
    def sections(self) -> int:
        return len(self.controllers)

    # -- one time step T_k: one pass through the channel -------------------------------
    def verify_if_due(self) -> None:
        """Verify the controllers in force if this step starts a verification period (once)."""
        if self.step % self.settings["verify_every"] == 0 and self.verified_at != self.step:
            self.verify()

    def fly(self, explore: int | None = None, exploring: bool = True) -> tuple[Rollout, int]:
        """One episode at this step's flight condition, one section exploring (Eqs. 8-9);
        ``exploring=False`` flies the controllers as they are, drawing nothing from the rng
        (the flight log's explored section is then 0)."""
        self.verify_if_due()
        explored, offset = -1, None
        if exploring:
            explored, offset = exploration_offset(self.rng, self.sections,
                                                  self.controllers[0].basis.shape[1],
                                                  self.config.exploration, explore)
            offset = offset[None]
        alt, mach = self.trajectory.altitude_km[self.step], self.trajectory.mach[self.step]
        episode = rollout(self.plant, self.controllers, self.plant.inlet(alt, mach), 0, offset)
        exit_mach = float(rollout_exit_mach(episode, self.plant)[0])
        self.flight_log.append({"step": self.step, "altitude_km": float(alt), "mach": float(mach),
                                "explored_section": explored + 1, "exit_mach": exit_mach,
                                "choked": bool(episode.choked[0]),
                                "cost": float(episode.cost[0])})
        self.step += 1
        self.progress.update(self.step, f"exit Mach {exit_mach:.3f}")
        return episode, explored

    # -- policy evaluation: semi-batch Levenberg-Marquardt ----------------------------
    def _lm_problem(self, sensor: int, samples: list[Sample]):
        q = self.q_networks[sensor]
        w = t(np.stack([s.state for s in samples]))
        z = t(np.stack([s.log_alpha for s in samples]))
        x = q.inputs(w, z).detach()
        y = q.target(t([[s.target] for s in samples]))[:, 0].detach()
        return functional(q.net), jacobian(q.net), flat_parameters(q.net), x, y

    def evaluate(self, sensor: int, samples: list[Sample]) -> None:
        """One LM step on the composite error of ``samples`` (the semi-batch window)."""
        f, jac, theta, x, y = self._lm_problem(sensor, samples)
        theta, _ = lm_step(f, theta, x, y, self.damping[sensor], jac_fn=jac)
        set_flat_parameters(self.q_networks[sensor].net, theta)

    def batch_fit(self, sensor: int, samples: list[Sample]) -> None:
        """The short batch LM fit at the end of an evaluation period."""
        f, jac, theta, x, y = self._lm_problem(sensor, samples)
        theta = lm_fit(f, theta, x, y, self.damping[sensor], self.settings["batch_iterations"],
                       jac_fn=jac)
        set_flat_parameters(self.q_networks[sensor].net, theta)

    # -- policy improvement: steepest descent on Q (Eqs. 11-12) -----------------------
    def improve(self, sensor: int, states: np.ndarray) -> dict:
        """Lower the mean Q network output over ``states`` by steepest descent on the
        controller's weights, with an adaptive step and the RMS log-alpha step limit."""
        imp = self.settings["improvement"]
        controller, q = self.controllers[sensor], self.q_networks[sensor]
        w = t(states)
        x = controller.inputs(w).detach()
        f = functional(controller.net)
        theta = flat_parameters(controller.net)
        n = controller.basis.shape[1]

        def mean_q(th):
            z = f(th, x).reshape(-1, n)
            return q(w, z).mean(), z

        z0 = f(theta, x).reshape(-1, n).detach()
        with torch.no_grad():
            q_start = float(mean_q(theta)[0])
        rate, accepted = imp["initial_step"], 0
        theta = theta.requires_grad_(True)
        value, _ = mean_q(theta)
        grad, = torch.autograd.grad(value, theta)
        value = float(value.detach())
        for _ in range(imp["candidates"]):
            with torch.no_grad():
                candidate = theta - rate * grad
                q_new, z_new = mean_q(candidate)
                rms = float(sqrt(((z_new - z0) ** 2).mean()))
            if float(q_new) < value and rms <= self.step_limit:
                theta = candidate.detach().requires_grad_(True)
                value, _ = mean_q(theta)
                grad, = torch.autograd.grad(value, theta)
                value = float(value.detach())
                rate *= imp["grow"]
                accepted += 1
            else:
                rate *= imp["shrink"]
        set_flat_parameters(controller.net, theta.detach())
        with torch.no_grad():
            rms = float(sqrt(((mean_q(theta)[1] - z0) ** 2).mean()))
        return {"sensor": sensor + 1, "accepted_steps": accepted, "q_before": q_start,
                "q_after": value, "rms_log_alpha_change": rms, "states": len(states)}

    # -- verification (Eq. 19) on the 9 points of Eq. 20 ------------------------------
    def check_points(self) -> dict:
        """Exit Mach and cost at the 9 points, actual plant, no exploration."""
        alt, mach = self.config.verification.points()
        r = rollout(self.plant, self.controllers, self.plant.inlet(alt, mach))
        exit_mach = rollout_exit_mach(r, self.plant)
        return {"rollout": r, "exit_mach": exit_mach, "cost": r.cost,
                "report_exit_mach": float(exit_mach[self.config.verification.report_index()]),
                "mean_cost": float(np.mean(r.cost))}

    def verify(self) -> None:
        """Actual average cost-to-go per sensor and the Q networks' average (Eq. 19), and
        the learning curve: 9-point mean cost and exit Mach at the report point."""
        self.verified_at = self.step
        check = self.check_points()
        self.curve.append({"step": self.step, "mean_cost": check["mean_cost"],
                           "report_exit_mach": check["report_exit_mach"]})
        r = check["rollout"]
        ctg = r.cost_to_go
        for i, q in enumerate(self.q_networks):
            reached = np.isfinite(ctg[:, i])
            with torch.no_grad():
                net = q(t(r.states[reached, i]), t(r.log_alpha[reached, i])).numpy()
            self.verification.append({"step": self.step, "sensor": i + 1,
                                      "actual_q": float(ctg[reached, i].mean()),
                                      "network_q": float(net.mean()),
                                      "points": int(reached.sum())})

    def record_improvement(self, details: list[dict]) -> None:
        """The value after every improvement (never the best one): spec section 6."""
        check = self.check_points()
        self.improvements.append({"step": self.step, "updates": details,
                                  "report_exit_mach": check["report_exit_mach"],
                                  "exit_mach": check["exit_mach"].tolist(),
                                  "mean_cost": check["mean_cost"]})
        print(f"[{self.case}] step {self.step}: improved sensor(s) "
              f"{','.join(str(d['sensor']) for d in details)}; exit Mach at report point "
              f"{check['report_exit_mach']:.3f}, 9-point mean cost {check['mean_cost']:.3f}",
              file=sys.stderr, flush=True)



def make_learner(config: Config, case: str, design: Path, q_networks: Path, steps: int,
                 step_limit: float) -> Learner:
    """A learner starting from the off-line networks; its rng is seeded by config and case."""
    controllers, _, _ = load_design(config, design)
    qs = load_q_networks(q_networks)
    return Learner(config, case, copy.deepcopy(controllers), copy.deepcopy(qs), step_limit,
                   case_rng(config, case), steps)


def case_rng(config: Config, case: str) -> np.random.Generator:
    """A case's random stream, seeded by config and case; the flight is its first draw."""
    return np.random.default_rng([config.seed, sum(map(ord, case))])


def finish(learner: Learner) -> dict:
    """Close the run: final verification and the metrics of spec section 6."""
    learner.verify()
    final = learner.check_points()
    alt, mach = learner.config.verification.points()
    k = learner.config.verification.report_index()
    profiles = {name: learner.plant.profile(alt[k], mach[k], check["rollout"].currents[k])
                for name, check in (("before", learner.initial), ("after", final))}
    return {
        "case": learner.case, "steps": learner.step, "step_limit": learner.step_limit,
        "seed": learner.config.seed,
        "verification_points": {"altitude_km": alt.tolist(), "mach": mach.tolist()},
        "before": {"report_exit_mach": learner.initial["report_exit_mach"],
                   "exit_mach": learner.initial["exit_mach"].tolist(),
                   "cost": learner.initial["cost"].tolist(),
                   "mean_cost": learner.initial["mean_cost"]},
        "after": {"report_exit_mach": final["report_exit_mach"],
                  "exit_mach": final["exit_mach"].tolist(), "cost": final["cost"].tolist(),
                  "mean_cost": final["mean_cost"]},
        "report_point": {"altitude_km": float(alt[k]), "mach": float(mach[k]),
                         "profiles": profiles},
        "improvements": learner.improvements,
        "curve": learner.curve,
        "choked_episodes": int(sum(r["choked"] for r in learner.flight_log)),
    }


def period_states(samples: list[Sample]) -> np.ndarray:
    """(m, 4) the states of an evaluation period's samples (for the improvement step)."""
    return np.stack([s.state for s in samples])
