"""The improvement step whose reach follows the evidence (``online.improvement.rule:
trust_region``, our addition beside ``paper`` and ``exploration_band``).

Why. The exploration band (``common.py``) keeps every step within the exploration's reach,
log(1 + exploration), of the policy that was evaluated, because there the Q network was
fitted on the plant's returns and beyond it extrapolates optimistically along its own
gradient (the diagnosis, ``online/diagnosis.py``). That reach is right for a first step and
wrong for the rest: a step the plant confirmed moves the data with it, so the next one may
go further, and with the paper's two improvements per sensor in Cases 2 and 3 a fixed
reach stops them near 80% of the gap (docs/improvement-step.md). Halving their
periods to take more band-sized steps closes more, but then 6-12% of the steps raise the
cost: nothing checks a step before it stays. A trust region checks each step on the
plant and sets the next one's reach by what it found.

How, per evaluation period of the schedule (its passes and its count are the paper's):

1. The first ``1 - trial_share`` of the period's passes explore around the policy in force
   and fit its Q network, as every rule does; then a candidate step is taken by the same
   steepest descent, within the sensor's radius: every state's log alpha weight moves by at
   most ``radius`` (the band's test with its own bound).
2. The rest of the period, the trial, flies the candidate, still exploring: its passes are
   learning data like any other (they count against the period's passes, none is added),
   so the Q network refitted at the period's end knows the plant around the old policy and
   around the candidate.
3. The evidence is the refitted network's gain, Q'(w, old(w)) - Q'(w, candidate(w)), over
   the period's states, against the gain the network predicted when it chose the step,
   Q(w, old(w)) - Q(w, candidate(w)) (same states). Their ratio rho decides, as a trust
   region's does: rho < ``reject`` rolls the step back (the controller returns to the old
   weights, bit for bit) and shrinks the radius; rho < ``confirm`` keeps the step and shrinks
   the radius; otherwise the step stays and the radius grows, up to ``max_radius``.

The radius is in units of the exploration's reach (1: the band); each sensor has its own,
starting at ``initial_radius``. The improvement the period records (its 9-point check) is
the outcome, candidate kept or rolled back. With the trial the step is judged before it
stays, so a sensor's last step is judged too (Cases 2 and 3 learn it in no later period).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..design.networks import Controller, QNetwork
from .improvement import MeanQ


def parts(length: int, trial_share: float) -> list[int]:
    """A period of ``length`` passes as [evaluation, trial] (the trial at least one pass,
    the evaluation at least one; a one-pass period has no trial)."""
    if length < 2:
        return [length]
    trial = min(max(1, round(length * trial_share)), length - 1)
    return [length - trial, trial]


@dataclass
class Candidate:
    """A step on trial: the controller's weights before it, and the Q network it was
    chosen on."""

    old_theta: np.ndarray
    q_network: QNetwork
    details: dict


@dataclass
class TrustRegion:
    """Every sensor's radius (exploration reaches) and its step on trial, if any."""

    settings: object
    """``config.online.improvement.trust_region``."""
    reach: float
    """log(1 + exploration): radius 1 in log alpha."""
    sensors: int
    radius: list[float] = field(init=False)
    pending: dict[int, Candidate] = field(default_factory=dict)

    def __post_init__(self):
        self.radius = [float(self.settings.initial_radius)] * self.sensors

    @classmethod
    def of(cls, config, sensors: int) -> TrustRegion:
        return cls(config.online.improvement.trust_region, math.log1p(config.exploration),
                   sensors)

    def bound(self, sensor: int) -> float:
        """The largest |change| of log alpha at any state the sensor's step may make."""
        return self.radius[sensor] * self.reach

    def propose(self, sensor: int, controller: Controller, q: QNetwork, details: dict,
                old_theta: np.ndarray) -> None:
        """Put the step just taken (``controller.theta``, from ``old_theta``) on trial."""
        self.pending[sensor] = Candidate(old_theta, q.copy(), details)

    def judge(self, sensor: int, controller: Controller, q: QNetwork, states: np.ndarray
              ) -> dict:
        """The trial's verdict on the sensor's step (module docstring, 3): keeps or rolls
        back the step, sets the radius; the period's improvement details."""
        cand = self.pending.pop(sensor)
        s = self.settings
        new_theta = controller.theta.copy()
        before = MeanQ(controller, cand.q_network, states)
        predicted = before(cand.old_theta) - before(new_theta)
        after = MeanQ(controller, q, states)
        observed = after(cand.old_theta) - after(new_theta)
        radius = self.radius[sensor]
        if predicted <= 0.0:                      # no step was taken: nothing to judge
            rho, verdict = float("nan"), "none"
        else:
            rho = observed / predicted
            if rho < s.reject:
                verdict = "rolled_back"
                controller.theta = cand.old_theta
                self.radius[sensor] = radius * s.shrink
            elif rho < s.confirm:
                verdict = "kept"
                self.radius[sensor] = radius * s.shrink
            else:
                verdict = "confirmed"
                self.radius[sensor] = min(radius * s.grow, s.max_radius)
        return {**cand.details, "trust_region": {
            "radius": radius, "next_radius": self.radius[sensor], "predicted_gain": predicted,
            "observed_gain": observed, "ratio": rho, "verdict": verdict,
            "trial_states": len(states)}}
