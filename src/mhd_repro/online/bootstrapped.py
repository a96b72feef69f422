"""Case 3 (Sec. V.C): mixed Monte Carlo and bootstrapped, one sensor at a time, backwards.

As Case 2, but while sensor i+1 is learned the tuples T(i) = {w_i, alpha_i, U_i, w_{i+1}}
are stored (Eq. 16); once sensor i+1 is improved they give sensor i extra targets
U_i + Q(i+1)(w_{i+1}, f_NN(w_{i+1}, W_PI(i+1))) (Eq. 18), added to its observed Monte
Carlo errors (Eq. 17). Downstream Q networks keep being evaluated (not improved) so that
they track the states the upstream changes send them. Shorter periods: sensor 4 150 + 150,
sensor 3 125 + 100, sensor 2 90 + 60, sensor 1 50 + 50.

A frozen downstream network is evaluated on its own history (its last ``frozen_window``
samples), not on the learned sensor's 30-sample window: 30 consecutive passes cover one or
two altitudes of the flight, and LM steps on them pulled the network towards the current
leg and away from the other altitudes the verification averages over (seed 0: errors of
0.21, 0.21, 0.08 at sensors 2-4 while frozen, against 0.01-0.14 for Case 2's untouched
networks). All of a sensor's samples are valid targets of its Q-function: they were all
taken after its downstream policies were frozen.

    for sensor = 4, 3, 2, 1:
        for each evaluation period of its schedule:
            for each time step:
                fly one pass, the learned section exploring            (Eqs. 8-9)
                sensors >= learned: Monte Carlo sample, one LM step    (Eq. 10)
                    (the learned sensor's window also holds its bootstrapped targets;
                     a frozen sensor's is its own history)
                store T(learned - 1)                                   (Eq. 16)
            batch LM fits; improve the learned controller              (Eqs. 11-12)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..design.closed_loop import Rollout, policy_log_alpha
from .common import Learner, Sample, monte_carlo_samples, period_states


@dataclass(frozen=True)
class Transition:
    """T(i) of Eq. 16: one pass through section i, stored while sensor i+1 is learned."""

    state: np.ndarray
    """(4,) w_i."""
    log_alpha: np.ndarray
    """(N,) log alpha_i applied."""
    utility: float
    """U_i, the section's utility (Eq. 3)."""
    next_state: np.ndarray | None
    """(4,) w_{i+1}; None where the pass choked in section i."""


def transition(episode: Rollout, section: int) -> Transition:
    """T(section) of a one-pass episode (Eq. 16)."""
    w_next = episode.readings[0, section + 1]
    return Transition(episode.readings[0, section], episode.log_alpha[0, section],
                      float(episode.utility[0, section]),
                      w_next if np.all(np.isfinite(w_next)) else None)


def steps(config: Config) -> int:
    """Time steps of the run: every period of the schedule end to end."""
    return int(sum(sum(p) for p in config.online.cases.bootstrapped.schedule))


def bootstrapped_targets(learner: Learner, sensor: int, stored: list[Transition]
                         ) -> list[Sample]:
    """Eq. 18: U_i + Q(i+1)(w_{i+1}, policy_{i+1}(w_{i+1})) for the stored transitions of
    sensor i (U_i alone where the pass choked in section i and has no w_{i+1}); none for
    the last sensor, which has no downstream network."""
    downstream = sensor + 1
    if downstream == learner.sections:
        return []
    q_next = np.zeros(len(stored))
    flown = [k for k, tr in enumerate(stored) if tr.next_state is not None]
    if flown:
        w_next = np.stack([stored[k].next_state for k in flown])
        z_next = policy_log_alpha(learner.controllers[downstream], w_next)
        q_next[flown] = learner.q_networks[downstream](w_next, z_next)
    return [Sample(tr.state, tr.log_alpha, float(tr.utility + q))
            for tr, q in zip(stored, q_next)]


@dataclass
class Period:
    """One evaluation period's targets for the sensors being evaluated: its Monte Carlo
    samples, each sensor's whole history (a frozen sensor is evaluated on its history)
    and the learned sensor's bootstrapped targets."""

    learned: int
    """The sensor being learned (0-based); sensors downstream of it are frozen."""
    boot: list[Sample]
    """The learned sensor's bootstrapped targets for this period (Eq. 18)."""
    history: dict[int, list[Sample]]
    """Sensor -> all its samples so far, this period's included (shared across periods)."""
    samples: dict[int, list[Sample]]
    """Sensor (>= learned) -> its Monte Carlo samples of this period."""


def evaluate_pass(learner: Learner, period: Period, episode: Rollout) -> None:
    """Eq. 10 at the sensors at and downstream of the learned one: each adds its Monte
    Carlo sample and takes one LM step, the learned sensor on its window with the
    bootstrapped targets (Eq. 17), a frozen one on its own history."""
    frozen_window = learner.config.online.cases.bootstrapped.frozen_window
    for i, sample in monte_carlo_samples(episode, period.learned).items():
        period.samples[i].append(sample)
        period.history[i].append(sample)
        if i == period.learned:
            learner.evaluate(i, period.samples[i][-learner.config.online.window:] + period.boot)
        else:
            learner.evaluate(i, period.history[i][-frozen_window:])


def batch_fits(learner: Learner, period: Period) -> None:
    """The end of a period's batch LM fits: the learned sensor on the period's samples
    and bootstrapped targets, each frozen one on its own history."""
    frozen_window = learner.config.online.cases.bootstrapped.frozen_window
    learned = period.samples[period.learned] + period.boot
    if learned:
        learner.batch_fit(period.learned, learned)
    for i in range(period.learned + 1, learner.sections):
        if period.history[i]:
            learner.batch_fit(i, period.history[i][-frozen_window:])


def learn(learner: Learner) -> None:
    """Case 3 on ``learner`` (the module docstring's loop)."""
    schedule = learner.config.online.cases.bootstrapped.schedule
    stored: dict[int, list[Transition]] = {i: [] for i in range(learner.sections)}
    history: dict[int, list[Sample]] = {i: [] for i in range(learner.sections)}
    for sensor, periods in zip(reversed(range(learner.sections)), schedule, strict=True):
        for length in periods:
            period = Period(sensor, bootstrapped_targets(learner, sensor, stored[sensor]),
                            history, {i: [] for i in range(sensor, learner.sections)})
            parts = learner.period_parts(length)      # one, or the trust region's two
            for k, part in enumerate(parts):
                for episode, _ in learner.flight(part, explore=sensor):     # Eqs. 8-9
                    evaluate_pass(learner, period, episode)                   # Eq. 10
                    if sensor > 0:
                        stored[sensor - 1].append(transition(episode, sensor - 1))  # Eq. 16
                batch_fits(learner, period)
                details = learner.improvement(                               # Eqs. 11-12
                    sensor, period_states(period.samples[sensor]), k == len(parts) - 1)
            learner.record_improvement([details] if details is not None else [])
