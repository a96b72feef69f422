"""What the three on-line algorithms share (Sec. V): the flight loop with exploration,
Monte Carlo targets (Eq. 10), semi-batch LM policy evaluation, steepest-descent policy
improvement (Eqs. 11-12) and the verification of Eq. 19 every 30 time steps.

Everything runs on the actual plant; the networks start from the off-line design. A run:
:func:`make_learner` (or a baseline's :class:`Learner` and :meth:`Learner.start`), the
case's ``learn``, then ``results.finish`` for its metrics.

The improvement step has two rules (config ``online.improvement.rule``). ``paper``, the
default, is Eqs. 11-12: steepest descent on the mean Q over the period's states within an
RMS limit on the change of log alpha. ``exploration_band`` (our addition) also keeps every
state's action within the exploration's reach of the policy that was evaluated. Why: a Q
network is fitted on Monte Carlo returns of actions alpha x (1 + eps), |eps| <= 0.2
(Eqs. 8-9), so it knows the plant within log(1.2) = 0.18 of the policy's log alpha and
extrapolates beyond; descending along its own gradient, the extrapolation errs towards
promised gains. The diagnosis (``online/diagnosis.py``) measured that: the paper's steps
move log alpha 0.19-0.33 RMS, the plant returns about half of the gains the Q networks
predict, and the losses grow with the step's size, not with the Q error before it. The
band accepts only steps that stay where the evidence is, at every state the period saw.
The controller's weights are global, so the states the period did not see move too; the
band does not bound them, and measured at the 9 verification points they move about as
far as the reach (docs/improvement-step.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from ..design.closed_loop import Rollout, rollout
from ..design.closed_loop import exit_mach as rollout_exit_mach
from ..config import Config
from .flight import Trajectory, exploration_offset, trajectory
from .improvement import MeanQ, change
from .trust_region import TrustRegion, parts
from . import levenberg_marquardt as lm
from .levenberg_marquardt import Damping
from ..design.networks import Controller, QNetwork
from ..design.offline import load_design
from ..physics.model_error import ModelError
from ..physics.plant import Plant
from ..progress import Progress, log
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
    return {i: Sample(episode.readings[0, i], episode.log_alpha[0, i], float(ctg[i]))
            for i in range(explored, episode.utility.shape[1]) if np.isfinite(ctg[i])}


class SampleRows:
    """A Q network's samples as standardised rows: ``x`` (n, inputs), ``y`` (n,), and
    ``index``, id(sample) -> its row (the samples are kept, so that no id is reused)."""

    def __init__(self):
        self.index: dict[int, int] = {}
        self.samples: list[Sample] = []
        self.x = np.empty((0, 0))
        self.y = np.empty(0)

    def add(self, samples: list[Sample], x: np.ndarray, y: np.ndarray) -> None:
        start = len(self.samples)
        self.samples.extend(samples)
        for k, s in enumerate(samples):
            self.index[id(s)] = start + k
        self.x = x if start == 0 else np.concatenate([self.x, x])
        self.y = y if start == 0 else np.concatenate([self.y, y])


@dataclass
class Learner:
    """The on-line learner's state: networks, LM damping, flight, clocks and logs.

    Constructing one draws the flight (the rng's first draw); :meth:`start` then checks
    the controllers as given (the run's "before"), and each :meth:`time_step` flies one
    pass. A baseline's learner has no Q networks and an infinite step limit.
    """

    config: Config
    """The experiment config; its ``online`` section sets the windows, fits and steps."""
    name: str
    """The run's name: a case key (``simultaneous``, ...) or a baseline method
    (``model_based``, ``spsa``); the metrics' "case" and the log lines' prefix."""
    controllers: list[Controller]
    """The four controllers in force, updated in place."""
    q_networks: list[QNetwork]
    """The four Q networks, evaluated in place (none for a baseline)."""
    step_limit: float
    """Largest RMS change of log alpha one improvement may make."""
    rng: np.random.Generator
    """The run's random stream (:func:`case_rng`): the flight, then the exploration."""
    steps: int
    """Time steps (passes) of the run."""
    model_error: ModelError = field(init=False)
    """The actual plant as the flight meets it: each pass's plant, the sensors' noise."""
    plant: Plant = field(init=False)
    """The actual plant the verification flies (every pass's, unless the model error
    varies it: ``model_error.flight_plant``)."""
    damping: list[Damping] = field(init=False)
    """The LM damping of each Q network, carried from step to step."""
    trajectory: Trajectory = field(init=False)
    """The inlet condition of every time step (drawn on construction)."""
    inlets: tuple[Trajectory, np.ndarray] | None = field(default=None, init=False)
    """The trajectory and the inlet state of its every time step (steps, 4): the
    atmosphere once per trajectory, not once per pass (see :meth:`inlet`)."""
    point_inlets: np.ndarray = field(init=False)
    """(9, 4) the inlet states of the verification points."""
    point_noise: np.ndarray | None = field(init=False)
    """The verification's sensor noise (one draw per run), or None."""
    progress: Progress = field(init=False)
    """The stderr progress line, one count per time step."""
    initial: dict | None = field(default=None, init=False)
    """The check of :meth:`check_points` before any pass (set by :meth:`start`)."""
    step: int = 0
    """Time steps flown so far (the next one's index)."""
    verified_at: int = -1
    """The step of the last verification (a step is verified once)."""
    flight_log: list[dict] = field(default_factory=list)
    """Per time step: step, altitude, Mach, explored section (1-based, 0: none), exit
    Mach, choked, pass cost."""
    verification: list[dict] = field(default_factory=list)
    """Per verification and sensor: actual and network average Q (Eq. 19), points."""
    improvements: list[dict] = field(default_factory=list)
    """Per improvement: its details and the 9-point check after it."""
    curve: list[dict] = field(default_factory=list)
    """At each verification: step, 9-point mean cost, exit Mach at the report point."""
    started: float = field(default_factory=time.time)
    """Wall clock at construction, s (for the closing log line only)."""
    trust: TrustRegion | None = field(default=None, init=False)
    """The radii and the steps on trial (``online.improvement.rule: trust_region``)."""

    def __post_init__(self):
        self._rows = [SampleRows() for _ in self.q_networks]
        """Per sensor, the standardised rows of its samples (``_lm_problem``)."""
        self.model_error = ModelError(self.config, self.steps)
        self.plant = self.model_error.verification_plant
        floor = self.config.online.damping_floor
        self.damping = [Damping(mu=1.0, floor=floor) for _ in self.q_networks]
        self.trajectory = trajectory(self.config, self.steps, self.rng)
        self.point_inlets = self.plant.inlet(*self.config.verification.points())
        self.point_noise = self.model_error.check_noise(len(self.point_inlets))
        self.progress = Progress(range(self.steps), self.steps, f"[{self.name}] step", every=2.0)
        if self.config.online.improvement.rule == "trust_region":
            self.trust = TrustRegion.of(self.config, len(self.controllers))

    def start(self) -> Learner:
        """Check the controllers as given on the 9 points (the run's "before"); draws
        nothing from the rng. Returns the learner."""
        self.initial = self.check_points()
        return self

    @property
    def sections(self) -> int:
        return len(self.controllers)

    # -- one time step T_k: one pass through the channel -------------------------------
    def verify_if_due(self) -> None:
        """Verify the controllers in force if this step starts a verification period (once)."""
        if self.step % self.config.online.verify_every == 0 and self.verified_at != self.step:
            self.verify()

    def time_step(self, explore: int | None = None, exploring: bool = True
                  ) -> tuple[Rollout, int]:
        """Time step T_k: the verification if due, then one pass at this step's flight
        condition, one section exploring (Eqs. 8-9): ``explore`` (0-based), or one drawn
        uniformly. ``exploring=False`` flies the controllers as they are, drawing nothing
        from the rng (the flight log's explored section is then 0).
        Returns (the pass, the explored section, -1 if none)."""
        return next(self.flight(1, explore, exploring))

    def flight(self, count: int, explore: int | None = None, exploring: bool = True
               ) -> Iterator[tuple[Rollout, int]]:
        """The next ``count`` time steps (:meth:`time_step`), flown as one batch of passes:
        the controllers in force fly them all, so they must not change until the last is
        consumed (the Q networks may: the verification due at each step runs when that
        step is taken, after the previous steps' evaluation). Every random draw is the
        one its time step would make, in the same order."""
        count = min(count, self.steps - self.step)
        first = self.step
        sections, basis = self.sections, self.controllers[0].basis.shape[1]
        explored = np.full(count, -1)
        offsets = None
        if exploring:
            offsets = np.zeros((count, sections, basis))
            for k in range(count):
                explored[k], offsets[k] = exploration_offset(
                    self.rng, sections, basis, self.config.exploration, explore)
        beta, load = self.model_error.flight_physics(np.arange(first, first + count))
        before = [c.theta.copy() for c in self.controllers]
        episodes = rollout(self.plant, self.controllers, self.inlet(first, count), 0, offsets,
                           self.model_error.flight_noise(count), beta, load)
        exits = rollout_exit_mach(episodes, self.plant)
        costs = episodes.cost
        for k in range(count):
            self.verify_if_due()
            if any(not np.array_equal(b, c.theta) for b, c in zip(before, self.controllers)):
                raise RuntimeError(f"[{self.name}] the controllers changed inside a flight "
                                   "flown as one batch")
            alt, mach = self.trajectory.altitude_km[self.step], self.trajectory.mach[self.step]
            self.flight_log.append({"step": self.step, "altitude_km": float(alt),
                                    "mach": float(mach), "explored_section": int(explored[k]) + 1,
                                    "exit_mach": float(exits[k]),
                                    "choked": bool(episodes.choked[k]), "cost": float(costs[k])})
            self.step += 1
            self.progress.update(self.step, f"exit Mach {exits[k]:.3f}")
            yield episodes.row(k), int(explored[k])

    def inlet(self, step: int, count: int = 1) -> np.ndarray:
        """(count, 4) the inlet states of time steps ``step``.. of the trajectory in force."""
        if self.inlets is None or self.inlets[0] is not self.trajectory:
            self.inlets = (self.trajectory, self.plant.inlet(self.trajectory.altitude_km,
                                                             self.trajectory.mach))
        return self.inlets[1][step:step + count]

    # -- policy evaluation: semi-batch Levenberg-Marquardt ----------------------------
    def _lm_problem(self, sensor: int, samples: list[Sample]):
        """The Q network and its standardised inputs and targets of ``samples``. A
        sample's row is computed once and stored (``_rows``): the network's
        standardisation statistics never change on-line, and a window holds each sample up
        to 30 times, a frozen network's up to 300 (the same bits: a sample's row does not
        depend on the others)."""
        q = self.q_networks[sensor]
        store = self._rows[sensor]
        new = [s for s in samples if id(s) not in store.index]
        if new:
            store.add(new, q.inputs(np.stack([s.state for s in new]),
                                    np.stack([s.log_alpha for s in new])),
                      q.target(np.array([[s.target] for s in new]))[:, 0])
        rows = np.fromiter((store.index[id(s)] for s in samples), np.int64, len(samples))
        return q, store.x[rows], store.y[rows]

    def evaluate(self, sensor: int, samples: list[Sample]) -> None:
        """One LM step on the composite error of ``samples`` (the semi-batch window)."""
        q, x, y = self._lm_problem(sensor, samples)
        lm.step(q.theta, x, y, q.HIDDEN, self.damping[sensor])

    def batch_fit(self, sensor: int, samples: list[Sample]) -> None:
        """The short batch LM fit at the end of an evaluation period."""
        q, x, y = self._lm_problem(sensor, samples)
        lm.fit(q.theta, x, y, q.HIDDEN, self.damping[sensor], self.config.online.batch_iterations)

    # -- policy improvement: steepest descent on Q (Eqs. 11-12) -----------------------
    def period_parts(self, length: int) -> list[int]:
        """An evaluation period of ``length`` passes as the parts after each of which the
        case fits and calls :meth:`improvement`: the whole period, or with the trust
        region [evaluation, trial] (``trust_region.parts``)."""
        if self.trust is None:
            return [length]
        return parts(length, self.config.online.improvement.trust_region.trial_share)

    def improvement(self, sensor: int, states: np.ndarray, last: bool) -> dict | None:
        """The improvement at the end of one part of a period (:meth:`period_parts`), on
        its states so far; None where the part records none. Every rule but the trust
        region has one part: the step of :meth:`improve`. The trust region's first part
        puts a step on trial, its last judges it (``trust_region.py``)."""
        if self.trust is None:
            return self.improve(sensor, states)
        controller = self.controllers[sensor]
        if not last:
            old = controller.theta.copy()
            details = self.improve(sensor, states, self.trust.bound(sensor))
            self.trust.propose(sensor, controller, self.q_networks[sensor], details, old)
            return None
        if sensor not in self.trust.pending:
            return None
        return self.trust.judge(sensor, controller, self.q_networks[sensor], states)

    def improve(self, sensor: int, states: np.ndarray, bound: float | None = None) -> dict:
        """Lower the mean Q network output over ``states`` by steepest descent on the
        controller's weights, with an adaptive step and the RMS log-alpha step limit
        (the objective and its gradient: ``improvement.mean_q``).

        With ``online.improvement.rule: exploration_band`` a step is accepted only if it
        also keeps every log alpha weight at every one of ``states`` within the
        exploration's reach, log(1 + exploration), of the controller's before the
        improvement: the Q network was fitted on actions within that band of the
        policy's (Eqs. 8-9), and the diagnosis (``online/diagnosis.py``, docs/improvement-step.md) found the paper's steps losing on the plant where they
        leave it, the Q network extrapolating optimistically along its own gradient.
        ``bound`` replaces that reach (the trust region's radius).
        """
        imp = self.config.online.improvement
        band = math.log1p(self.config.exploration) if imp.rule == "exploration_band" else bound
        controller = self.controllers[sensor]
        mean_q = MeanQ(controller, self.q_networks[sensor], states)
        theta = controller.theta.copy()
        q_start = mean_q(theta)
        z0 = mean_q.z.copy()
        rate, accepted = imp.initial_step, 0
        value, grad = mean_q.with_gradient(theta)
        for _ in range(imp.candidates):
            candidate = theta - rate * grad
            q_new = mean_q(candidate)
            rms, largest = change(mean_q.z, z0)
            inside = band is None or largest <= band
            if q_new < value and rms <= self.step_limit and inside:
                theta = candidate
                value, grad = mean_q.with_gradient(theta)
                rate *= imp.grow
                accepted += 1
            else:
                rate *= imp.shrink
        controller.theta = theta
        mean_q(theta)
        rms = change(mean_q.z, z0)[0]
        return {"sensor": sensor + 1, "accepted_steps": accepted, "q_before": q_start,
                "q_after": value, "rms_log_alpha_change": rms, "states": len(states)}

    # -- verification (Eq. 19) on the 9 points of Eq. 20 ------------------------------
    def check_points(self) -> dict:
        """Exit Mach and cost at the 9 points, actual plant, no exploration."""
        r = rollout(self.plant, self.controllers, self.point_inlets,
                    sensor_noise=self.point_noise)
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
            net = q(r.readings[reached, i], r.log_alpha[reached, i])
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
        log(f"[{self.name}] step {self.step}: improved sensor(s) "
            f"{','.join(str(d['sensor']) for d in details) or 'none'}; exit Mach at report point "
            f"{check['report_exit_mach']:.3f}, 9-point mean cost {check['mean_cost']:.3f}")


def make_learner(config: Config, case: str, design: Path, q_networks: Path, steps: int,
                 step_limit: float, kind: type[Learner] = Learner) -> Learner:
    """A started learner (:meth:`Learner.start`) from the off-line networks; its rng is
    seeded by config and case. ``kind``: :class:`Learner` or a subclass (the diagnosis's)."""
    controllers, _, _ = load_design(config, design)
    qs = load_q_networks(q_networks)
    return kind(config, case, controllers, qs, step_limit, case_rng(config, case),
                steps).start()


def case_rng(config: Config, case: str) -> np.random.Generator:
    """A case's random stream, seeded by config and case; the flight is its first draw."""
    return np.random.default_rng([config.seed, sum(map(ord, case))])


def period_states(samples: list[Sample]) -> np.ndarray:
    """(m, 4) the states of an evaluation period's samples (for the improvement step)."""
    return np.stack([s.state for s in samples])
