"""The baselines (issue 11): each one's pieces on small problems with known answers, the
stage's determinism under a seed, the comparison table's arithmetic and the target's DAG.
The table's seed sets, its passes to each share of the gap (against hand-counted curves)
and its ranking's robustness (a first place that differs between the sets is printed
"not robust"), and the figure's marks at those passes.

- The redesign, given exact transitions (actual plant = nominal model), brings a
  deliberately detuned design back to the design's cost: the DP machinery it re-uses
  works on-line.
- SPSA finds the minimum of a smooth toy cost from noisy evaluations whose level drifts
  with the pass, as the flight's does; its quartets never straddle a leg.
"""

import argparse
import copy
import json
import math
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import flown_seeds, small_config

from mhd_repro.analysis import baselines as compare
from mhd_repro.analysis import improvement_step as step_table
from mhd_repro.baselines import redesign, spsa
from mhd_repro.cases import method_case_and_rule
from mhd_repro.config import DEFAULT_CONFIG, Spsa
from mhd_repro.design import mlp
from mhd_repro.design.offline import load_design
from mhd_repro.online.common import Learner, case_rng
from test_workflow import bare_clone, planned  # noqa: F401  (the module-scoped clone fixture)


def _learner(config, controllers):
    """A started learner without Q networks flying Case 1's flight (one step: only checks)."""
    return Learner(config, "model_based", controllers, [], math.inf,
                   case_rng(config, "simultaneous"), 1).start()


# --- the model-based redesign ------------------------------------------------------------
def test_a_redesign_on_exact_transitions_recovers_the_design(small_offline):
    """Actual plant = nominal model; the design's controllers detuned by +0.4 in every log
    alpha lose 1.0 of 9-point cost. Two redesigns on exact transitions drawn around the
    controllers in force bring it back to the design's cost (measured: -6.71 design, -5.67
    detuned, -6.53 after one redesign, -6.69 after two)."""
    _, design, _, _ = small_offline
    config = small_config(**{"actual_plant.recombination_factor": 1.0,
                             "baselines.redesign.states": 300})
    controllers, values, predictors = load_design(config, design)
    designed = _learner(config, copy.deepcopy(controllers)).initial["mean_cost"]
    detuned = copy.deepcopy(controllers)
    for c in detuned:
        b2 = mlp.layers(c.theta, c.INPUTS, c.HIDDEN, c.OUTPUTS)[3]    # a view of theta
        b2 += 0.4
    learner = _learner(config, detuned)
    lost = learner.initial["mean_cost"] - designed
    assert lost > 0.5
    rng = np.random.default_rng(0)
    for _ in range(2):
        exact = redesign.nominal_transitions(config, learner.controllers, rng, 300)
        redesign.redesign(learner, predictors, values, {i: [exact[i]] for i in range(4)},
                          None, rng)
    assert learner.check_points()["mean_cost"] <= designed + 0.05 * lost


def test_the_nominal_share_of_the_loss_pulls_the_fit_towards_the_nominal_data(small_offline):
    """Actual and nominal transitions at the same inputs whose utilities differ by delta:
    with a share w of the loss on the nominal ones the refitted predictor's utility sits
    w x delta from the actual one (the least-squares compromise), 0 with no nominal data."""
    _, design, _, _ = small_offline
    config = small_config()
    controllers, _, predictors = load_design(config, design)
    actual = redesign.nominal_transitions(config, controllers, np.random.default_rng(2), 200)[2]
    delta = 0.3
    shifted = (*actual[:3], actual[3] + delta)
    for share, nominal in ((0.0, None), (0.25, shifted)):
        predictor = copy.deepcopy(predictors[2])
        redesign.refit_predictor(predictor, actual, nominal, share, 200)
        _, u = predictor(actual[0], actual[1])
        offset = float(np.mean(u - actual[3]))
        assert offset == pytest.approx(share * delta, abs=0.01 * delta)


def test_observed_transitions_are_the_passes_sections(small_offline):
    """One pass gives each section's (w_i, log alpha_i, w_{i+1}, U_i without exit terms);
    the sections' utilities plus the exit cost add up to the pass cost."""
    _, design, _, _ = small_offline
    config = small_config()
    controllers, _, _ = load_design(config, design)
    learner = _learner(config, copy.deepcopy(controllers))
    episode, _ = learner.time_step()
    got = redesign.observed(learner.plant, episode)
    assert sorted(got) == [0, 1, 2, 3]
    for i, (w, z, w_next, u) in got.items():
        np.testing.assert_array_equal(w, episode.states[:, i])
        np.testing.assert_array_equal(z, episode.log_alpha[:, i])
        np.testing.assert_array_equal(w_next, episode.states[:, i + 1])
    exit_cost = episode.utility[0, 3] - got[3][3][0]
    assert exit_cost != 0
    total = sum(got[i][3][0] for i in range(4)) + exit_cost
    assert total == pytest.approx(episode.cost[0], rel=1e-12)


# --- SPSA ------------------------------------------------------------------------------
SPSA = Spsa(a=0.1, c=0.05, alpha=0.602, gamma=0.101, stability=50)


def _toy(drift: float, noise: float, seed: int = 0):
    """A smooth cost |theta - theta*|^2 in 10 dimensions whose level drifts by ``drift``
    per evaluation (resetting every leg of 25), with Gaussian noise: evaluate and log."""
    rng = np.random.default_rng(seed)
    optimum = rng.uniform(-1, 1, 10)
    log = []

    def evaluate(in_force, flown):
        log.append((in_force.copy(), flown.copy()))
        level = drift * (len(log) % 25)
        return float(np.sum((flown - optimum) ** 2) + level + noise * rng.standard_normal())
    return optimum, evaluate, log


@pytest.mark.parametrize("drift", [0.0, 0.5])
def test_spsa_finds_the_minimum_of_a_noisy_quadratic(drift):
    """From theta = 0 (distance 2.0) to within 0.1 of the minimum in 3000 noisy
    evaluations (measured 0.046), also when the level drifts by 0.5 per evaluation (10x
    the noise): the (+, -, -, +) quartets cancel a linear drift exactly."""
    optimum, evaluate, _ = _toy(drift, noise=0.05)
    theta = spsa.search(np.zeros(10), 3000, 25, evaluate, SPSA, np.random.default_rng(1))
    assert np.linalg.norm(optimum) > 2.0
    assert np.linalg.norm(theta - optimum) < 0.1


def test_spsa_pairs_would_not_cancel_the_drift(monkeypatch):
    """The control of the test above: (+, -) pairs under the same drift end far off
    (measured 0.73)."""
    optimum, evaluate, _ = _toy(0.5, noise=0.05)
    monkeypatch.setattr(spsa, "SIGNS", np.array([1.0, -1.0]))
    theta = spsa.search(np.zeros(10), 3000, 25, evaluate, SPSA, np.random.default_rng(1))
    assert np.linalg.norm(theta - optimum) > 0.5


def test_spsa_quartets_stay_inside_a_leg_and_the_rest_fly_the_weights_in_force():
    _, evaluate, log = _toy(0.0, noise=0.0)
    spsa.search(np.zeros(10), 110, 25, evaluate, SPSA, np.random.default_rng(1))
    assert len(log) == 110
    perturbed = [not np.array_equal(in_force, flown) for in_force, flown in log]
    expected = []
    for n in (25, 25, 25, 25, 10):          # legs of 25; 110 passes end inside the fifth
        expected += [True] * (n // 4 * 4) + [False] * (n % 4)
    assert perturbed == expected
    # within a quartet the weights in force do not move; +c, -c, -c, +c around them
    for q in range(6):
        (t0, f0), (t1, f1), (t2, f2), (t3, f3) = log[4 * q:4 * q + 4]
        assert all(np.array_equal(t0, t) for t in (t1, t2, t3))
        np.testing.assert_allclose(f0 - t0, -(f1 - t0))
        np.testing.assert_allclose(f2, f1)
        np.testing.assert_allclose(f3, f0)


# --- the stage: determinism, outputs ----------------------------------------------------
@pytest.fixture(scope="module")
def tiny_config_file(tmp_path_factory):
    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    data["baselines"]["passes"] = 60
    data["baselines"]["redesign"].update(periods=2, states=200, fit_iterations=20,
                                         design_iterations=20)
    path = tmp_path_factory.mktemp("baselines") / "config.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _run(method, config_file, design, optimum_dir, out):
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "baseline", method,
                           "--config", str(config_file), "--design", str(design),
                           "--optimum-dir", str(optimum_dir), "--out-dir", str(out)],
                          capture_output=True, text=True,
                          env={**os.environ, "NUMBA_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
    metrics = json.loads((out / "metrics.json").read_text())
    return metrics, (out / "flight_log.csv").read_text()


@pytest.mark.parametrize("method", ["model_based", "spsa"])
def test_same_seed_same_run(method, tiny_config_file, small_offline, tmp_path):
    """Two runs of the stage on one seed: the same metrics and flight log, bit for bit;
    the flight is Case 1's; the curve verifies every 30 passes."""
    from mhd_repro.config import load_config
    from mhd_repro.online.flight import trajectory
    _, design, _, _ = small_offline
    optimum_dir = DEFAULT_CONFIG.parents[1] / "results" / "offline"
    a = _run(method, tiny_config_file, design, optimum_dir, tmp_path / "a")
    b = _run(method, tiny_config_file, design, optimum_dir, tmp_path / "b")
    assert a == b
    metrics, log = a
    assert metrics["case"] == method and metrics["steps"] == 60
    assert [p["step"] for p in metrics["curve"]] == [0, 30, 60]
    flown = pd.read_csv(tmp_path / "a" / "flight_log.csv")
    config = load_config(tiny_config_file)
    case1 = trajectory(config, 60, case_rng(config, "simultaneous"))
    np.testing.assert_array_equal(flown.altitude_km, case1.altitude_km)
    np.testing.assert_array_equal(flown.mach, case1.mach)


def test_the_stage_refuses_a_config_without_baselines(tmp_path, small_offline):
    data = yaml.safe_load(DEFAULT_CONFIG.read_text())
    del data["baselines"]
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(data))
    _, design, _, _ = small_offline
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "baseline", "spsa", "--config",
                           str(path), "--design", str(design), "--optimum-dir", "results/offline"],
                          capture_output=True, text=True)
    assert done.returncode == 2 and "no 'baselines' section" in done.stderr


# --- the comparison ---------------------------------------------------------------------
def _metrics(method, seed, costs, exit_mach):
    """metrics.json of a run whose curve has the given 9-point costs every 150 passes
    (the design's cost 0, the optimum's -2: a cost c closes -c/2 of the gap)."""
    case, rule = method_case_and_rule(method)
    return {"case": case, "seed": seed, "steps": 150 * (len(costs) - 1),
            **({"improvement_rule": rule} if rule else {}),
            "before": {"mean_cost": costs[0], "report_exit_mach": 1.6},
            "optimum": {"mean_cost": -2.0, "report_exit_mach": 1.49},
            "report_point": {"altitude_km": 30.0, "mach": 8.0},
            "curve": [{"step": 150 * k, "mean_cost": c, "report_exit_mach": exit_mach}
                      for k, c in enumerate(costs)]}


def _costs(gaps):
    """The costs of :func:`_metrics` whose curve closes ``gaps`` of the gap."""
    return [-2.0 * g for g in gaps]


def _write(tmp_path, method, seed, gaps):
    """A run directory of ``method`` and ``seed`` closing ``gaps`` every 150 passes; its
    ``--run`` entry (seed, factor, method, directory)."""
    run = tmp_path / f"{method}{seed}"
    run.mkdir()
    (run / "metrics.json").write_text(json.dumps(_metrics(method, seed, _costs(gaps), 1.5)))
    return (seed, 1.6, method, run)


def _table(tmp_path, listed, held_out=()):
    """The baselines table of the listed runs through the command line: its outputs."""
    from mhd_repro import cli

    argv = ["baseline-table", "--exit-mach-target", "1.5", "--out-dir", str(tmp_path / "out")]
    for seed, factor, method, run in listed:
        argv += ["--run", str(seed), str(factor), method, str(run)]
    if held_out:
        argv += ["--held-out", *map(str, held_out)]
    assert cli.main(argv) == 0
    out = tmp_path / "out"
    return (pd.read_csv(out / "runs.csv"), pd.read_csv(out / "baselines.csv"),
            pd.read_csv(out / "baselines_ranking.csv"), (out / "baselines.md").read_text())


def test_gap_closed_is_read_from_the_curve_at_the_passes(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.json").write_text(json.dumps(
        _metrics("spsa", 3, [0.0, -1.0, -1.5, -1.5, -1.6, -1.8], 1.52)))
    row = compare.read_run(3, "spsa", run, budget=750)
    assert row["gap_closed_150"] == pytest.approx(0.5)
    assert row["gap_closed_300"] == pytest.approx(0.75)
    assert row["gap_closed_750"] == pytest.approx(0.9)
    assert row["exit_mach_750"] == 1.52
    (run / "metrics.json").write_text(json.dumps(_metrics("spsa", 3, [0.0, -1.0], 1.5)))
    with pytest.raises(ValueError, match="no point at 300 passes"):
        compare.read_run(3, "spsa", run, budget=750)


def test_the_budget_is_the_passes_the_baselines_flew(tmp_path):
    runs = []
    for method, seed, costs in [("simultaneous", 0, [0.0] * 6), ("sequential", 0, [0.0] * 9),
                                ("spsa", 0, [0.0] * 6), ("model_based", 1, [0.0] * 6)]:
        run = tmp_path / f"{method}{seed}"
        run.mkdir()
        (run / "metrics.json").write_text(json.dumps(_metrics(method, seed, costs, 1.5)))
        runs.append((seed, 1.6, method, run))
    assert compare.read_budget(runs) == 750          # Case 2's 1200 passes do not count
    (run / "metrics.json").write_text(json.dumps(_metrics("model_based", 1, [0.0] * 5, 1.5)))
    with pytest.raises(ValueError, match=r"same passes.*\[600, 750\]"):
        compare.read_budget(runs)
    with pytest.raises(ValueError, match="no baseline run"):
        compare.read_budget(runs[:2])


def test_summary_is_mean_and_sample_sd_over_seeds():
    runs = pd.DataFrame([{"method": "spsa", "seed": s, "gap_closed_150": g,
                          "gap_closed_300": g, "gap_closed_750": g, "exit_mach_750": 1.5,
                          "passes_to_50": 150.0, "passes_to_80": 300.0, "passes_to_90": 450.0}
                         for s, g in enumerate([0.2, 0.4, 0.6])])
    summary = compare.summarise(compare.with_sets(runs, []), 750)
    assert list(summary.set.unique()) == ["development", "all"]
    row = summary[summary.set == "all"].set_index("metric").loc["gap_closed_150"]
    assert (row["mean"], row.sd, row["min"], row["max"]) == pytest.approx((0.4, 0.2, 0.2, 0.6))


# Hand-counted curves, the gap closed every 150 passes from 0 to 750 (Case 2's to 1200),
# and their passes to 50%, 80% and 90% of the gap kept to the end (inf: never).
NEVER = math.inf
HAND_COUNTED = {
    "dips": ([0, 0.85, 0.7, 0.82, 0.9, 0.95], (150, 450, 600)),    # 80% at 150, lost at 300
    "never": ([0, 0.3, 0.45, 0.6, 0.55, 0.4], (NEVER, NEVER, NEVER)),   # 50% at 450, lost
    "last": ([0, 0.5, 0.6, 0.7, 0.75, 0.81], (150, 750, NEVER)),   # 80% at its last point
    "long": ([0, 0.6, 0.7, 0.85, 0.85, 0.9, 0.7, 0.85, 0.86], (150, 1050, NEVER)),  # 1200
}


@pytest.mark.parametrize("name", list(HAND_COUNTED))
def test_the_passes_to_each_share_of_the_gap_are_the_hand_counted_ones(tmp_path, name):
    """From the first verification after which the gap closed stays at or above the share
    to the curve's end: a curve that falls back below it counts from its return (dips), one
    below it at the end never (never), one there only at its last point at that point
    (last), a Case 2 flown past the budget on its whole curve: at 90% at 750 passes but
    below after, at 80% from 1050 (long)."""
    gaps, expected = HAND_COUNTED[name]
    method = "sequential" if name == "long" else "spsa"
    seed, _, _, run = _write(tmp_path, method, 0, gaps)
    row = compare.read_run(seed, method, run, budget=750)
    assert tuple(row[c] for c in compare.PASSES_TO) == expected


def test_the_tables_give_the_median_and_worst_passes_and_never(tmp_path):
    """Three seeds of one method, the dips, never and last curves above: to 50%, 150, 150
    and never (median 150, worst never); to 80%, 450, never, 750 (the median 750); to 90%,
    600 and twice never (the median never). Four seeds: the lower median, a seed's own
    count (450, 750, 1050, never: 750)."""
    listed = [_write(tmp_path, "spsa", seed, HAND_COUNTED[name][0])
              for seed, name in enumerate(("dips", "never", "last"))]
    runs, summary, _, md = _table(tmp_path, listed)
    stats = summary[(summary.set == "all") & summary.metric.str.startswith("passes_to")
                    ].set_index("metric")
    assert stats["median"].tolist() == [150, 750, NEVER]
    assert stats["max"].tolist() == [NEVER] * 3
    assert stats["mean"].isna().all() and stats["sd"].isna().all()     # undefined with a never
    assert runs.passes_to_80.tolist() == [450, NEVER, 750]
    assert "| 150 (never) | 750 (never) | never |" in md
    assert compare.lower_median(np.array([450, 750, 1050, NEVER])) == 750


def test_held_out_seeds_are_a_set_of_their_own_beside_the_development_seeds(tmp_path):
    """Two development seeds and two held-out: the CSV has each statistic per set
    (development, held-out, all), the markdown the development and held-out values side by
    side and which seeds they are; a held-out seed without a run is refused."""
    listed = [_write(tmp_path, method, seed, [0, 0.2, 0.4, 0.6, 0.8, 0.5 + 0.1 * seed])
              for method in ("spsa", "model_based") for seed in range(4)]
    runs, summary, _, md = _table(tmp_path, listed, held_out=[2, 3])
    assert runs.set.tolist() == ["development"] * 2 + ["held-out"] * 2 + ["development"] * 2 \
        + ["held-out"] * 2
    at750 = summary[summary.metric == "gap_closed_750"].set_index(["set", "method"])
    assert at750.loc[("development", "spsa"), "mean"] == pytest.approx(0.55)
    assert at750.loc[("held-out", "spsa"), "mean"] == pytest.approx(0.75)
    assert at750.loc[("all", "spsa"), "seeds"] == 4
    assert "| SPSA (model-free) | 2 / 2 | 20% ± 0% / 20% ± 0% |" in md
    assert "Cells a / b: the development seeds (0-1) / the held-out seeds (2-3)." in md
    with pytest.raises(ValueError, match=r"held-out seed\(s\) \[7\] have no run"):
        compare.with_sets(runs, [7])


def test_a_first_place_that_differs_between_the_seed_sets_is_printed_not_robust(tmp_path):
    """SPSA first on the development seeds (85% against 70%), the redesign on the
    held-out ones (85% against 55%) and on all (77.5% against 70%): no method is picked,
    the line says "not robust" and gives each set's first two. Without the held-out seeds
    (one set) the same runs pick the redesign."""
    gaps = {"spsa": [0.9, 0.8, 0.5, 0.6], "model_based": [0.7, 0.7, 0.8, 0.9]}
    listed = [_write(tmp_path, method, seed, [0, 0.2, 0.3, 0.4, 0.5, g])
              for method, per_seed in gaps.items() for seed, g in enumerate(per_seed)]
    _, _, ranking, md = _table(tmp_path, listed, held_out=[2, 3])
    assert ranking["first"].tolist() == ["spsa", "model_based", "model_based"]
    assert (ranking.verdict == "not robust").all()
    line = md.strip().splitlines()[-1]
    assert line.startswith("- First at 750 passes: **not robust**. On the development "
                           "seeds: SPSA (model-free) 85.0%, then model-based redesign 70.0%")
    assert "On the held-out seeds: model-based redesign 85.0%, then SPSA" in line
    assert "On all the seeds: model-based redesign 77.5%" in line
    _, _, ranking, md = _table(tmp_path / "one", listed)
    assert ranking.set.tolist() == ["development", "all"]
    assert (ranking.verdict == "model_based").all()
    assert md.strip().splitlines()[-1].startswith(
        "- First at 750 passes: **model-based redesign**. On the development seeds: "
        "model-based redesign 77.5%, then SPSA (model-free) 70.0%")


def test_the_paired_difference_is_over_the_seeds_both_flew():
    """By hand: SPSA on seeds 0 and 1 (90%, 70%: mean 80%), the redesign on 0-2 (50%,
    60%, 100%: mean 70%). First SPSA, then the redesign; paired on seeds 0 and 1 the
    differences are 40 and 10 points: mean 25, sd sqrt(2 x 15^2) = 21.2, SPSA ahead on
    both (the difference of the means, 10 points, would hide that seed 2 is the
    redesign's best)."""
    runs = pd.DataFrame([{"method": m, "seed": s, "gap_closed_750": g}
                         for m, per_seed in (("spsa", [0.9, 0.7]),
                                             ("model_based", [0.5, 0.6, 1.0]))
                         for s, g in enumerate(per_seed)])
    row = compare.ranking(compare.with_sets(runs, []), "gap_closed_750",
                          compare.METHODS).set_index("set").loc["all"]
    assert (row["first"], row.second) == ("spsa", "model_based")
    assert (row.first_mean, row.second_mean) == pytest.approx((0.8, 0.7))
    assert (row.paired_seeds, row.first_ahead) == (2, 2)
    assert row.difference_mean == pytest.approx(0.25)
    assert row.difference_sd == pytest.approx(math.sqrt(2 * 0.15 ** 2))


def test_the_figure_marks_each_methods_median_passes_to_80_and_90_percent(tmp_path):
    """On panel (a), a circle at the median passes to 80% and a diamond at those to 90%
    on each method's mean cost, none where the median is never: SPSA's seeds (dips, last,
    dips) at 450 and 600, the redesign's (never, never, last) none."""
    import matplotlib.pyplot as plt

    from mhd_repro.plots.baselines import baselines_figure, median_passes
    from mhd_repro.plots.learning import read_curves

    listed = [_write(tmp_path, method, seed, HAND_COUNTED[name][0])
              for method, names in (("spsa", ("dips", "last", "dips")),
                                    ("model_based", ("never", "never", "last")))
              for seed, name in enumerate(names)]
    runs = pd.DataFrame([compare.read_run(s, m, d, 750) for s, _, m, d in listed])
    medians = median_passes(runs)
    assert medians == {"spsa": {0.8: 450, 0.9: 600}, "model_based": {0.8: NEVER, 0.9: NEVER}}
    curves = read_curves(listed)
    fig = baselines_figure(curves, medians, 1.5, 750, "(30 km, M 8)")
    marks = {line.get_marker(): (line.get_xdata()[0], line.get_ydata()[0])
             for line in fig.axes[0].lines if line.get_marker() in ("o", "D")}
    spsa = curves[curves.case == "spsa"].groupby("step").mean_cost.mean()
    assert marks == {"o": (450, spsa[450]), "D": (600, spsa[600])}
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "median passes to 80% of the gap, kept to the end" in labels
    plt.close(fig)


# --- the target -------------------------------------------------------------------------
def test_baselines_target_runs_both_methods_per_seed_outside_all(bare_clone):  # noqa: F811
    seeds = len(flown_seeds(yaml.safe_load(DEFAULT_CONFIG.read_text())))
    jobs = planned(bare_clone, "baselines", force=True)
    assert jobs["baseline"] == 2 * seeds
    assert jobs["baseline_table"] == 1 and jobs["figure_baselines"] == 1
    assert jobs["online"] + jobs["seed_online"] == 3 * seeds    # Cases 1-3 of every seed
    assert jobs["band_online"] == 6 * seeds     # ... and with the band and the trust region
    assert jobs["improvement_step_table"] == 1 and jobs["figure_improvement_step"] == 1
    in_all = planned(bare_clone, "all", force=True)
    assert "baseline" not in in_all and "band_online" not in in_all


# --- the improvement step: each case with the paper's step and with the band ----------
def _step_runs(tmp_path, costs_of):
    """Run directories of the improvement-step table, ``costs_of(method, seed)`` giving
    each run's 9-point costs every 150 passes (before, after each improvement)."""
    runs = []
    for method in step_table.METHODS:
        for seed in (0, 1):
            run = tmp_path / f"{method}{seed}"
            run.mkdir()
            costs = costs_of(method, seed)
            m = _metrics(method, seed, costs, 1.5)
            m["after"] = {"mean_cost": costs[-1], "report_exit_mach": 1.5}
            if method != "model_based":
                m["improvements"] = [{"mean_cost": c} for c in costs[1:]]
            (run / "metrics.json").write_text(json.dumps(m))
            runs.append((seed, 1.6, method, run))
    return runs


def test_the_improvement_step_table_counts_the_improvements_that_raised_the_cost(tmp_path):
    def costs_of(method, seed):
        if method.endswith("_band"):
            return [0.0, -1.0, -1.5, -1.5, -1.6, -1.9]       # never worse, 95% closed
        if method == "model_based":
            return [0.0, -1.2, -1.5, -1.7, -1.8, -1.8]        # 90% at 750
        return [0.0, -1.0, -0.9, -1.5, -1.4, -1.6 - 0.1 * seed]   # two rises of five
    runs = pd.DataFrame([step_table.read_run(s, m, d)
                         for s, _, m, d in _step_runs(tmp_path, costs_of)])
    paper = runs[runs.method == "simultaneous"].iloc[0]
    assert (paper.improvements, paper.improvements_not_worse) == (5, 3)
    assert paper.gap_closed_end == pytest.approx(0.8)
    band = runs[runs.method == "sequential_band"].iloc[0]
    assert (band.improvements, band.improvements_not_worse) == (5, 5)
    summary = step_table.summarise(compare.with_sets(runs, []))
    text = step_table.markdown(summary, {"development": [0, 1], "all": [0, 1]})
    assert "| Case 1, simultaneous | 2 | 750 | 82.5% ± 3.5% | 80.0% |" in text
    assert "6 of 10 (60%)" in text and "10 of 10 (100%)" in text
    rows = [line.split(" | ")[0].lstrip("| ") for line in text.splitlines()[2:9]]
    assert rows == ["Case 1, simultaneous", "Case 1, simultaneous, exploration band",
                    "Case 1, simultaneous, trust region", "Case 2, sequential",
                    "Case 2, sequential, exploration band",
                    "Case 2, sequential, trust region", "Case 3, bootstrapped"], rows
    assert text.rstrip().endswith("ahead of the model-based redesign (90.0%, +5.0 points).")


def test_the_improvement_step_table_gives_each_seed_set_its_line(tmp_path):
    """Seed 0 a development seed, seed 1 held out: the band's Case 1 ahead of the
    redesign on the one (95% against 90%), behind on the other (85% against 90%); the
    table shows both seeds' values side by side and a line per set."""
    def costs_of(method, seed):
        if method.endswith("_band"):
            return [0.0, -1.0, -1.2, -1.4, -1.6, -1.9 if seed == 0 else -1.7]
        if method.endswith("_trust"):
            return [0.0, -1.0, -1.1, -1.2, -1.3, -1.5]        # behind the band on both
        return [0.0, -1.0, -1.2, -1.4, -1.6, -1.8]
    runs = _step_runs(tmp_path, costs_of)
    args = argparse.Namespace(run=[[str(s), str(f), m, str(d)] for s, f, m, d in runs])
    args.out_dir, args.outputs, args.held_out = tmp_path / "out", [], [1]
    assert step_table.run(args) == 0
    text = (tmp_path / "out" / "improvement_step.md").read_text()
    assert "| Case 1, simultaneous, exploration band | 1 / 1 | 750 / 750 |" in text
    lines = text.strip().splitlines()
    assert lines[-2].startswith("On the development seeds, at 750 passes the best case with "
                                "one of our steps (Case 1, simultaneous, exploration band) "
                                "closes 95.0%")
    assert lines[-2].endswith("ahead of the model-based redesign (90.0%, +5.0 points).")
    assert lines[-1].startswith("On the held-out seeds, at 750 passes")
    assert lines[-1].endswith("behind the model-based redesign (90.0%, -5.0 points).")
    csv = pd.read_csv(tmp_path / "out" / "improvement_step.csv")
    assert csv.set.unique().tolist() == ["development", "held-out", "all"]


def test_a_band_run_listed_as_the_paper_case_is_refused(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    m = _metrics("simultaneous_band", 0, [0.0] * 6, 1.5)
    m["after"] = {"mean_cost": 0.0, "report_exit_mach": 1.5}
    (run / "metrics.json").write_text(json.dumps(m))
    assert step_table.read_run(0, "simultaneous_band", run)["passes"] == 750
    with pytest.raises(ValueError, match="improvement rule 'exploration_band'.*expects "
                                         "case 'simultaneous' \\(rule 'paper'\\)"):
        step_table.read_run(0, "simultaneous", run)


def test_the_improvement_step_table_needs_every_method(tmp_path):
    runs = [r for r in _step_runs(tmp_path, lambda m, s: [0.0, -1.0, -1.0, -1.0, -1.0, -1.0])
            if r[2] != "bootstrapped_band"]
    args = argparse.Namespace(run=[[str(s), str(f), m, str(d)] for s, f, m, d in runs])
    args.out_dir, args.outputs, args.held_out = tmp_path / "out", [], []
    with pytest.raises(ValueError, match=r"no run of \['bootstrapped_band'\]"):
        step_table.run(args)
    assert not (tmp_path / "out").exists()
