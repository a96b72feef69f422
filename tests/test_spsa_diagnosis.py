"""The SPSA diagnosis (baselines/ and analysis/spsa_diagnosis.py, plots/spsa_diagnosis.py) and the step
bound it led to (spsa.search's step_bound), on small instances:

- a bound that never binds gives the unbounded search's bits; a binding one moves no
  weight further than b c_k per update, and a toy cost whose differences are heavy-tailed
  (one huge evaluation) throws the unbounded search off and not the bounded one;
- the recorded run of a small flight (54 passes, 13 quartets, random controllers, a load that
  switches per leg) is the stage's SPSA run to the bit, its quartets each fly one leg's
  load, its replays at the leg's own load are the flown costs, and the table's steps are
  the weights' moves; without the load spread the nominal replay is the flight;
- the by-load and by-set summaries on hand-made rows; the figure draws.
"""

import json
import math

import numpy as np
import pandas as pd
import pytest
from conftest import small_config

from mhd_repro.analysis import spsa_diagnosis as tables_of
from mhd_repro.baselines import spsa_diagnosis as diagnosis
from mhd_repro.baselines import spsa
from mhd_repro.config import Spsa
from mhd_repro.design import mlp
from mhd_repro.design.baseline_policy import uniform_log_alpha
from mhd_repro.design.networks import Controller, Standardizer
from mhd_repro.online.common import Learner, case_rng
from mhd_repro.online.results import finish

GAINS = Spsa(a=0.03, c=0.02, alpha=0.602, gamma=0.101, stability=18)


def _toy(spike_at=None):
    """A quadratic in 10 weights; with ``spike_at`` one evaluation costs 1e3 more (the
    load's heavy-tailed difference, exaggerated)."""
    optimum = np.linspace(-0.2, 0.2, 10)
    count = [0]

    def evaluate(in_force, flown):
        count[0] += 1
        spike = 1e3 if count[0] == spike_at else 0.0
        return float(np.sum((flown - optimum) ** 2) + spike)
    return optimum, evaluate


def test_a_bound_that_never_binds_is_the_unbounded_search_and_one_that_binds_bounds():
    _, evaluate = _toy()
    plain = spsa.search(np.zeros(10), 200, 25, evaluate, GAINS, np.random.default_rng(3))
    _, evaluate = _toy()
    loose = spsa.search(np.zeros(10), 200, 25, evaluate, GAINS, np.random.default_rng(3),
                        step_bound=1e9)
    np.testing.assert_array_equal(plain, loose)
    passes, (_, evaluate), step = [], _toy(spike_at=2), [0]

    def counted(in_force, flown):
        step[0] += 1
        return evaluate(in_force, flown)
    spsa.search(np.zeros(10), 200, 25, diagnosis.recorder(counted, passes, lambda: step[0]),
                GAINS, np.random.default_rng(3), step_bound=0.5)
    starts = diagnosis.quartets(passes)
    assert len(starts) == 6 * 8                     # 8 legs of 25: 6 quartets each
    for k, i in enumerate(starts):
        after = passes[starts[k + 1]].in_force if k + 1 < len(starts) else None
        if after is not None:
            move = np.abs(after - passes[i].in_force)
            assert move.max() <= 0.5 * GAINS.c / (k + 1) ** GAINS.gamma * (1 + 1e-12)


def test_a_heavy_tailed_difference_throws_the_unbounded_search_off_not_the_bounded():
    optimum, evaluate = _toy(spike_at=2)            # the first quartet's J(-)
    plain = spsa.search(np.zeros(10), 600, 25, evaluate, GAINS, np.random.default_rng(3))
    optimum, evaluate = _toy(spike_at=2)
    bounded = spsa.search(np.zeros(10), 600, 25, evaluate, GAINS, np.random.default_rng(3),
                          step_bound=1.0)
    assert np.linalg.norm(plain - optimum) > 10.0   # measured 63.7
    assert np.linalg.norm(bounded - optimum) < np.linalg.norm(optimum)


def _controllers(seed=0):
    """Four controllers near 11 A/m^2 in every group, their weights' sigmoids live."""
    rng, out = np.random.default_rng(seed), []
    for _ in range(4):
        c = Controller.new(rng)
        c.features = Standardizer(np.array([-4.0, 7.5, 8.0, 30.0]), np.ones(4))
        _, _, w2, b2 = mlp.layers(c.theta, c.INPUTS, c.HIDDEN, c.OUTPUTS)   # views
        w2 *= 0.3
        b2[:] = np.log(11.0) + uniform_log_alpha()
        out.append(c)
    return out


@pytest.fixture(scope="module", params=[0.1, 0.0], ids=["load", "reference"])
def small_run(request):
    config = small_config(**{"baselines.passes": 54,
                             "actual_plant.load_factor_spread": request.param})
    run = diagnosis.fly(config, _controllers())
    return request.param, config, run, diagnosis.iterations(run)


def test_the_recorded_run_is_the_stages_run(small_run):
    _, config, run, _ = small_run
    learner = Learner(config, "spsa", _controllers(), [], math.inf,
                      case_rng(config, "simultaneous"), config.baselines.passes).start()
    spsa.learn(learner)
    assert json.dumps(finish(learner), indent=2) == json.dumps(run.metrics, indent=2)
    assert len(run.passes) == 54 and [p.step for p in run.passes] == list(range(54))


def test_each_quartet_flies_one_legs_load_and_the_table_is_the_run(small_run, tmp_path):
    spread, config, run, table = small_run
    assert list(table.columns) == list(diagnosis.COLUMNS)
    assert len(table) == 13 and table.leg.tolist() == [0] * 6 + [1] * 6 + [2]   # 54 passes
    loads = run.learner.model_error.leg_loads
    if spread:
        np.testing.assert_array_equal(table.load_factor, np.repeat(loads[:3], [6, 6, 1]))
        assert table.load_factor.nunique() == 3
    else:
        np.testing.assert_array_equal(table.difference, table.nominal_difference)
    costs = table[["cost_1", "cost_2", "cost_3", "cost_4"]].to_numpy()
    np.testing.assert_array_equal(table.difference, costs @ spsa.SIGNS / 2)
    np.testing.assert_allclose(table.step_rms, table.unbounded_step_rms, rtol=1e-12)
    assert table.mean_cost_after.iloc[-1] == run.metrics["after"]["mean_cost"]
    np.testing.assert_allclose(table.mean_cost_change.sum(), run.metrics["after"]["mean_cost"]
                               - run.metrics["before"]["mean_cost"], rtol=1e-9, atol=1e-12)
    diagnosis.write(run, table, tmp_path)
    passes = pd.read_csv(tmp_path / "passes.csv")
    assert passes.role.tolist()[:8] == ["+", "-", "-", "+"] * 2
    assert passes.role.iloc[24] == "in force"       # a leg's 25th pass
    assert diagnosis.reproduces(run, tmp_path / "metrics.json")
    (tmp_path / "metrics.json").write_text(json.dumps({**run.metrics, "steps": 55}, indent=2))
    assert not diagnosis.reproduces(run, tmp_path / "metrics.json")


def test_a_bounded_run_moves_no_weight_further_than_c_k(small_run):
    _, config, _, _ = small_run
    table = diagnosis.iterations(diagnosis.fly(config, _controllers(), step_bound=0.1))
    assert (table.step_rms <= 0.1 * table.c_k * (1 + 1e-12)).all()
    assert (table.step_rms < table.unbounded_step_rms).any()


def test_by_load_and_gap_summary_on_hand_made_rows():
    table = pd.DataFrame({"load_factor": [0.5, 0.52, 0.55, 0.6, 0.41],
                          "difference": [0.1, -0.2, 0.3, -2.0, 1.0],
                          "nominal_difference": [0.1, -0.2, 0.1, 0.1, 0.5],
                          "unbounded_step_rms": [0.001, 0.002, 0.03, 0.3, 0.05],
                          "c_k": [0.02] * 5, "mean_cost_change": [-0.1, -0.1, 0.2, 5.0, -0.2]})
    out = tables_of.by_load(table, 0.5).set_index("load_off_nominal")
    assert out.iterations.tolist() == [2, 1, 2]
    assert out.loc["0.07-inf", "median_difference"] == pytest.approx(1.5)
    assert out.loc["0.07-inf", "share_over_c_k"] == 1.0
    assert out.loc["0.07-inf", "cost_change_over_c_k"] == pytest.approx(4.8)
    assert out.loc["0-0.03", "cost_change_rest"] == pytest.approx(-0.2)
    gaps = pd.DataFrame({"variant": ["spsa"] * 4, "seed": [0, 1, 10, 11],
                         "gap_closed": [0.9, -0.5, 0.7, 0.8]})
    summary = tables_of.gap_summary(gaps, [10, 11]).set_index("set")
    assert summary.loc["development", "worst_seed"] == 1
    assert summary.loc["held-out", "mean"] == pytest.approx(0.75)
    assert summary.loc["development", "sd"] == pytest.approx(np.std([0.9, -0.5], ddof=1))


def test_the_figure_draws_the_shown_runs(small_run, tmp_path):
    from mhd_repro.plots import spsa_diagnosis as figure
    from mhd_repro.plots.style import save
    spread, _, run, table = small_run
    if not spread:
        pytest.skip("drawn once, from the load's run")
    shown = {"seed": 0, "set": "development", "passes": pd.DataFrame(diagnosis.pass_rows(run)),
             "iterations": {figure.UNBOUNDED: table.assign(gap_closed_after=0.5)}}
    fig = figure.diagnosis_figure([shown], 0.5)
    assert len(fig.axes) == 5
    assert save(fig, tmp_path / "f.png").stat().st_size > 10_000
