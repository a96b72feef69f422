"""Case 2 (Sec. V.B): one sensor at a time, backwards.

Q(4) depends on no downstream policy (Eqs. 13-15), so sensor 4 is evaluated and improved
first, then 3, 2, 1; the other networks stay frozen.

    for sensor = 4, 3, 2, 1:
        for each of its 2 improvements:
            for each of the 150 time steps of the evaluation period:
                fly one pass, the learned section exploring            (Eqs. 8-9)
                add its Monte Carlo sample; one semi-batch LM step     (Eq. 10)
            batch LM fit of its Q network on the period's samples
            improve its controller by steepest descent on Q            (Eqs. 11-12)
"""

from __future__ import annotations

from ..config import Config
from .common import Learner, monte_carlo_samples, period_states


def steps(config: Config) -> int:
    """Time steps of the run: every sensor's evaluation periods end to end."""
    case = config.online.cases.sequential
    return case.evaluation_steps * case.improvements_per_sensor * (config.channel.sensors - 1)


def learn(learner: Learner) -> None:
    case = learner.config.online.cases.sequential
    window = learner.config.online.window
    for sensor in reversed(range(learner.sections)):
        for _ in range(case.improvements_per_sensor):
            period, details = [], None
            parts = learner.period_parts(case.evaluation_steps)   # one, or trust region's two
            for k, part in enumerate(parts):
                for episode, _ in learner.flight(part, explore=sensor):
                    sample = monte_carlo_samples(episode, sensor).get(sensor)
                    if sample is not None:
                        period.append(sample)
                        learner.evaluate(sensor, period[-window:])
                if period:   # no sample: every pass of the period choked upstream of it
                    learner.batch_fit(sensor, period)
                    details = learner.improvement(sensor, period_states(period),
                                                  k == len(parts) - 1)
            learner.record_improvement([details] if details is not None else [])
