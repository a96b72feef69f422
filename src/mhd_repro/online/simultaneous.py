"""Case 1 (Sec. V.A): simultaneous all-sensor evaluation and improvement.

    for each of the 5 improvements:
        for each of the 150 time steps of the evaluation period:
            fly one pass, one section (chosen uniformly) exploring      (Eqs. 8-9)
            every sensor at or downstream of the explored section adds its
                Monte Carlo sample to its composite error              (Eq. 10)
            one semi-batch LM step per such Q network
        batch LM fit of each Q network on its period's samples
        improve all 4 controllers by steepest descent on their Q       (Eqs. 11-12)
"""

from __future__ import annotations

from ..config import Config
from .common import Learner, monte_carlo_samples, period_states


def steps(config: Config) -> int:
    """Time steps of the run: its evaluation periods end to end."""
    case = config.online.cases.simultaneous
    return case.evaluation_steps * case.improvements


def learn(learner: Learner) -> None:
    case = learner.config.online.cases.simultaneous
    window = learner.config.online.window
    for _ in range(case.improvements):
        period = {i: [] for i in range(learner.sections)}
        parts = learner.period_parts(case.evaluation_steps)     # one, or trust region's two
        for k, part in enumerate(parts):
            for episode, explored in learner.flight(part):
                for sensor, sample in monte_carlo_samples(episode, explored).items():
                    period[sensor].append(sample)
                    learner.evaluate(sensor, period[sensor][-window:])
            # a sensor whose period brought no sample (every pass explored downstream of
            # it; chance 0.75^150 for sensor 1) keeps its networks
            for sensor, samples in period.items():
                if samples:
                    learner.batch_fit(sensor, samples)
            details = [learner.improvement(sensor, period_states(samples), k == len(parts) - 1)
                       for sensor, samples in period.items() if samples]
        learner.record_improvement([d for d in details if d is not None])
