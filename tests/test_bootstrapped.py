"""Case 3's evaluation windows (online/bootstrapped.py): the learned sensor's LM steps see
its last 30 Monte Carlo samples plus its bootstrapped targets (Eq. 17); a frozen
downstream sensor's see its own history, up to ``frozen_window`` samples."""

import copy

import pytest

from conftest import small_config
from mhd_repro.online import bootstrapped
from mhd_repro.online.common import make_learner


@pytest.fixture()
def recorded(small_offline, monkeypatch):
    _, design, q_nets, _ = small_offline
    config = small_config(**{"online.cases.bootstrapped.schedule": [[40], [40], [10], [10]],
                             "online.cases.bootstrapped.frozen_window": 50})
    learner = make_learner(config, "bootstrapped", design, q_nets,
                           bootstrapped.steps(config), 0.35)
    calls = []
    evaluate = learner.evaluate
    monkeypatch.setattr(learner, "evaluate", lambda sensor, samples: (
        calls.append((learner.step, sensor, len(samples), copy.copy(samples))),
        evaluate(sensor, samples))[1])
    bootstrapped.learn(learner)
    return config, calls


def test_frozen_sensors_are_evaluated_on_their_own_history(recorded):
    config, calls = recorded
    window = config.raw["online"]["window"]
    # (the step counter has already advanced when a pass's samples are evaluated)
    # sensor 4 (index 3) is learned in passes 1-40, then frozen while sensor 3 learns
    own = [n for step, sensor, n, _ in calls if sensor == 3 and step <= 40]
    frozen = [n for step, sensor, n, _ in calls if sensor == 3 and 40 < step <= 80]
    assert max(own) == window                              # the 30-sample window
    assert frozen[0] == min(len(own) + 1, 50)              # its whole history so far ...
    assert max(frozen) == 50                               # ... up to frozen_window
    # the learned sensor 3's window holds its bootstrapped targets (Eq. 17), one per pass
    # of sensor 4's learning, on top
    learned = [n for step, sensor, n, _ in calls if sensor == 2 and 40 < step <= 80]
    assert learned[0] == 1 + 40 and max(learned) == window + 40


def test_a_frozen_window_holds_its_latest_samples(recorded):
    _, calls = recorded
    frozen = [(step, samples) for step, sensor, _, samples in calls
              if sensor == 3 and 40 < step <= 80]
    (first_step, first), (last_step, last) = frozen[0], frozen[-1]
    # the newest sample of each call is the pass just flown: windows move with the flight
    assert last[-1] is not first[-1]
    assert any(s is first[-1] for s in last) == (last_step - first_step < 50)
