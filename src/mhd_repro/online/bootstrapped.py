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

import numpy as np
import torch

from ..design.closed_loop import policy_log_alpha
from ..design.networks import tensor as t
from .common import Learner, Sample, monte_carlo_samples, period_states


def steps(config) -> int:
    return int(sum(sum(p) for p in config.raw["online"]["cases"]["bootstrapped"]["schedule"]))


def bootstrapped_targets(learner: Learner, sensor: int, tuples: list[tuple]) -> list[Sample]:
    """Eq. 18: U_i + Q(i+1)(w_{i+1}, policy_{i+1}(w_{i+1})) for the stored tuples of sensor i
    (U_i alone where the pass choked in section i and has no w_{i+1})."""
    downstream = sensor + 1
    q_next = np.zeros(len(tuples))
    flown = [k for k, tp in enumerate(tuples) if tp[3] is not None]
    if flown:
        w_next = np.stack([tuples[k][3] for k in flown])
        z_next = policy_log_alpha(learner.controllers[downstream], w_next)
        with torch.no_grad():
            q_next[flown] = learner.q_networks[downstream](t(w_next), t(z_next)).numpy()
    return [Sample(w, z, float(u + q)) for (w, z, u, _), q in zip(tuples, q_next)]


def learn(learner: Learner) -> None:
    case = learner.config.raw["online"]["cases"]["bootstrapped"]
    schedule, frozen_window = case["schedule"], case["frozen_window"]
    window = learner.settings["window"]
    tuples: dict[int, list[tuple]] = {i: [] for i in range(learner.sections)}
    history: dict[int, list[Sample]] = {i: [] for i in range(learner.sections)}
    for k, sensor in enumerate(reversed(range(learner.sections))):
        for length in schedule[k]:
            boot = (bootstrapped_targets(learner, sensor, tuples[sensor])
                    if sensor + 1 < learner.sections else [])
            period = {i: [] for i in range(sensor, learner.sections)}
            for _ in range(length):
                episode, _ = learner.fly(explore=sensor)
                for i, sample in monte_carlo_samples(episode, sensor).items():
                    period[i].append(sample)
                    history[i].append(sample)
                    if i == sensor:
                        learner.evaluate(i, period[i][-window:] + boot)
                    else:
                        learner.evaluate(i, history[i][-frozen_window:])
                if sensor > 0:                                              # Eq. 16
                    w_next = episode.states[0, sensor]
                    tuples[sensor - 1].append((
                        episode.states[0, sensor - 1], episode.log_alpha[0, sensor - 1],
                        float(episode.utility[0, sensor - 1]),
                        w_next if np.all(np.isfinite(w_next)) else None))
            if period[sensor] or boot:
                learner.batch_fit(sensor, period[sensor] + boot)
            for i in range(sensor + 1, learner.sections):
                if history[i]:
                    learner.batch_fit(i, history[i][-frozen_window:])
            learner.record_improvement([learner.improve(sensor, period_states(period[sensor]))])
