"""The model-error families (issue 17): each departure does what its docstring says on
the plant, each family's small instance runs for real (pinned), the table ranks and
refuses what it should (a family whose first place differs between the seed sets is "not
robust"; SAC, on fewer seeds, paired on its own), gives the passes to each share of the
gap and marks them on the curves, the target plans each instance as its own job, and the
verdicts of docs/model-errors.md name the method the table ranks first.

- Sensor noise: the controllers act on readings, the plant flies the true state (the
  pass's states are the plant's own under the currents applied); the readings' log
  ratio has the configured sd.
- Drift: the factor is linear over ``drift_passes`` and then held; the verification
  flies the end plant.
- Load disturbance: one load per leg, the same for every method of a seed; the same
  (w, alpha) gives another outcome on another load; the verification flies k.
"""

import json
import re

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import flown_seeds, small_config

from mhd_repro.analysis import model_errors as table
from mhd_repro.analysis.baselines import with_sets
from mhd_repro.analysis.verdicts import NOT_ROBUST
from mhd_repro.config import DEFAULT_CONFIG, REPO_ROOT
from mhd_repro.design.closed_loop import rollout
from mhd_repro.design.offline import load_design
from mhd_repro.online import simultaneous
from mhd_repro.online.common import make_learner
from mhd_repro.online.results import finish
from mhd_repro.physics import kernels
from mhd_repro.physics.model_error import ModelError, plant_variant
from mhd_repro.physics.plant import Plant
from test_workflow import bare_clone, planned  # noqa: F401  (the module-scoped clone fixture)

FAMILIES = yaml.safe_load(DEFAULT_CONFIG.read_text())["model_errors"]
NOISE = FAMILIES["sensor_noise"]["sensor_noise"]


def _config(**actual):
    return small_config(**{f"actual_plant.{k}": v for k, v in actual.items()})


# --- the departures on the plant --------------------------------------------------------
def test_the_reference_changes_nothing():
    config = _config()
    me = ModelError(config, 100)
    assert me.departures == {} and me.flight_noise(3) is None and me.check_noise(9) is None
    assert me.flight_plant(57) is me.verification_plant
    assert me.verification_plant.beta == Plant(config, "actual").beta


def test_sensor_noise_is_read_not_flown(small_offline):
    config = _config(sensor_noise=NOISE)
    controllers, _, _ = load_design(config, small_offline[1])
    plant = Plant(config, "actual")
    inlet = plant.inlet(*config.envelope.sample(np.random.default_rng(0), 2000))
    noise = ModelError(config, 10).flight_noise(len(inlet))
    r = rollout(plant, controllers, inlet, sensor_noise=noise)
    # the plant flew the true states under the currents the controllers set from readings
    alive = ~r.choked
    again = plant.run(inlet[alive], r.currents[alive])
    np.testing.assert_array_equal(r.states[alive], again.sensor_states)
    np.testing.assert_allclose(r.cost[alive], again.cost, rtol=1e-12)   # sections summed
    ratio = np.log(r.readings[alive] / r.states[alive])
    np.testing.assert_allclose(ratio.std(axis=(0, 1)), NOISE, rtol=0.05)
    # the readings moved the actions: without noise the same inlets get other currents
    assert not np.allclose(rollout(plant, controllers, inlet).currents[alive],
                           r.currents[alive])


def test_the_drift_is_linear_then_held_and_verified_at_its_end():
    config = _config(recombination_drift=0.4, drift_passes=100)
    me = ModelError(config, 300)
    assert [me.recombination_factor(k) for k in (0, 50, 100, 250)] == pytest.approx(
        [1.6, 1.8, 2.0, 2.0])
    nominal = config.plasma.recombination
    assert me.flight_plant(50).beta == pytest.approx(1.8 * nominal, rel=1e-15)
    assert me.verification_plant.beta == pytest.approx(2.0 * nominal, rel=1e-15)


def test_the_load_changes_by_leg_alike_for_every_method_and_changes_the_outcome():
    config = _config(load_factor_spread=0.1)
    a, b = ModelError(config, 200), ModelError(config, 500)     # two methods' flights
    leg = config.online.leg_steps
    np.testing.assert_array_equal(a.leg_loads, b.leg_loads[:len(a.leg_loads)])
    assert np.all(np.abs(a.leg_loads - 0.5) <= 0.1) and np.ptp(a.leg_loads) > 0.05
    for step in range(200):                   # one load per leg, the leg's
        assert a.flight_plant(step).constants[kernels.K] == a.leg_loads[step // leg]
    assert a.verification_plant.constants[kernels.K] == config.channel.load_factor
    inlet = a.verification_plant.inlet([30.0], [8.0])
    currents = np.full((1, config.channel.groups), 11.0)
    low, high = (plant_variant(config, load_factor=k).run(inlet, currents).exit_mach[0]
                 for k in (0.4, 0.6))
    assert abs(high - low) > 1e-3
    assert (a.verification_plant.run(inlet, currents).exit_mach[0]
            == Plant(config, "actual").run(inlet, currents).exit_mach[0])


@pytest.mark.parametrize("family", list(FAMILIES))
def test_a_batch_of_passes_flies_each_passes_own_plant(family):
    # The flight flies an evaluation period as one batch (Learner.flight): each pass's
    # recombination coefficient and load factor are those of the plant it would fly alone.
    config = _config(**FAMILIES[family])
    me = ModelError(config, 300)
    steps = np.arange(300)
    beta, load = me.flight_physics(steps)
    assert beta.shape == load.shape == (300,)
    for k in steps:
        plant = me.flight_plant(int(k))
        assert beta[k] == plant.beta
        constants = me.verification_plant.constants.copy()
        constants[kernels.K] = load[k]
        np.testing.assert_array_equal(constants, plant.constants)
        np.testing.assert_array_equal(me.verification_plant.exit_constants,
                                      plant.exit_constants)


@pytest.mark.parametrize("family", list(FAMILIES))
def test_a_flight_flown_as_one_batch_is_its_passes_flown_one_by_one(small_offline, family):
    # The same draws in the same order (flight, exploration, sensor noise) and the same
    # bits: a pass does not depend on the others of its batch. 35 passes: past the
    # verification at step 30, which the batch runs when its step is taken.
    config = _config(**FAMILIES[family])
    _, design, q_nets, _ = small_offline
    one, each = (make_learner(config, "simultaneous", design, q_nets, 35, 0.2)
                 for _ in range(2))
    batch = list(one.flight(35))
    single = [each.time_step() for _ in range(35)]
    assert one.flight_log == each.flight_log
    assert one.verification == each.verification
    assert [k for _, k in batch] == [k for _, k in single]
    for (a, _), (b, _) in zip(batch, single):
        for name in ("states", "readings", "log_alpha", "currents", "utility", "choked"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), name)


# --- one small instance per family, for real (pinned) -----------------------------------
def _fly(small_offline, **actual):
    config = _config(**actual)
    _, design, q_nets, _ = small_offline
    learner = make_learner(config, "simultaneous", design, q_nets, simultaneous.steps(config),
                           config.online.cases["simultaneous"].step_limit)
    simultaneous.learn(learner)
    return learner, finish(learner)


@pytest.fixture(scope="module")
def reference_run(small_offline):
    return _fly(small_offline)


@pytest.mark.parametrize("family", [f for f in FAMILIES if f != "reference"])
def test_each_family_flies_a_small_instance(small_offline, reference_run, family,
                                            num_regression):
    learner, metrics = _fly(small_offline, **FAMILIES[family])
    ref_learner, ref = reference_run
    assert set(metrics["model_error"]) == table.FAMILIES[family]
    flown = pd.DataFrame(learner.flight_log)
    ref_flown = pd.DataFrame(ref_learner.flight_log)
    # the same flight and exploration draws as the reference: the family alone differs
    np.testing.assert_array_equal(flown.altitude_km, ref_flown.altitude_km)
    np.testing.assert_array_equal(flown.explored_section, ref_flown.explored_section)
    assert not np.allclose(flown.cost, ref_flown.cost)
    if family == "load_disturbance":          # verified at k itself: the design's check is
        assert metrics["before"] == ref["before"]    # the reference's
    else:                                     # readings or the end plant: another check
        assert metrics["before"]["mean_cost"] != ref["before"]["mean_cost"]
    num_regression.check({"before_mean_cost": metrics["before"]["mean_cost"],
                          "after_mean_cost": metrics["after"]["mean_cost"],
                          "report_exit_mach": metrics["after"]["report_exit_mach"],
                          "pass_cost_sum": float(flown.cost.sum())})


# --- the table --------------------------------------------------------------------------
def _write_run(root, family, method, seed, costs, passes=750):
    run = root / family / method / str(seed)
    run.mkdir(parents=True)
    steps = np.linspace(0, passes, len(costs)).astype(int).tolist()
    m = {"case": method, "seed": seed, "steps": passes,
         "before": {"mean_cost": costs[0], "report_exit_mach": 1.6},
         "after": {"mean_cost": costs[-1], "report_exit_mach": 1.5},
         "optimum": {"mean_cost": -1.0}, "report_point": {"altitude_km": 30.0, "mach": 8.0},
         "curve": [{"step": s, "mean_cost": c, "report_exit_mach": 1.5}
                   for s, c in zip(steps, costs)]}
    if method in ("simultaneous", "sequential", "bootstrapped"):
        m["improvement_rule"] = "paper"
    if table.FAMILIES[family]:
        m["model_error"] = {key: 0.1 for key in table.FAMILIES[family]}
    (run / "metrics.json").write_text(json.dumps(m))
    return (seed, family, method, run)


def _curve(gap):
    """Costs every 150 passes from 0 (before) to 750 that close ``gap`` at the end."""
    return [0.0, -0.2, -0.4, -0.6, -0.8, -gap]


def _rows(listed, held_out=()):
    return with_sets(pd.DataFrame([table.read_run(*r) for r in listed]), held_out)


def test_the_table_ranks_each_family_by_the_gap_closed_at_750_passes(tmp_path):
    runs = [_write_run(tmp_path, family, method, seed, _curve(gap + 0.01 * seed))
            for family, gaps in (("reference", {"model_based": 0.9, "simultaneous": 0.8}),
                                 ("sensor_noise", {"model_based": 0.5, "spsa": 0.7}))
            for method, gap in gaps.items() for seed in (0, 1)]
    ranks = table.ranking(_rows(runs))
    assert ranks.family.unique().tolist() == ["reference", "sensor_noise"]
    first = ranks.set_index(["family", "set"])["verdict"]
    assert first["reference", "all"] == "model_based"
    assert first["sensor_noise", "all"] == "spsa"
    lines = table.verdicts(ranks).splitlines()
    assert lines[1] == ("- sensor noise, first at 750 passes: **SPSA (model-free)**. On the "
                        "development seeds: SPSA (model-free) 70.5%, then model-based "
                        "redesign 50.5% (the paired difference 20.0 ± 0.0 points over 2 seeds, "
                        "the first ahead on 2).")


def test_a_family_ranked_differently_on_the_held_out_seeds_is_not_robust(tmp_path):
    """Sensor noise: the redesign first on the development seeds 0-1, SPSA on the
    held-out seeds 2-3 and on all; the reference agrees on every set. SAC flies the
    reference on seeds 0 and 1 only: ranked on its two, paired with the runner-up on
    those (by hand: SAC 95% and 85%, the redesign 90%, 80%, 99%, 99%; on the development
    seeds both +5 points, SAC ahead on both; on the held-out seeds SAC has no run)."""
    gaps = {("reference", "model_based"): [0.90, 0.80, 0.99, 0.99],
            ("reference", "sac"): [0.95, 0.85],
            ("sensor_noise", "model_based"): [0.7, 0.7, 0.3, 0.3],
            ("sensor_noise", "spsa"): [0.6, 0.6, 0.8, 0.8]}
    listed = [_write_run(tmp_path, family, method, seed, _curve(g))
              for (family, method), per_seed in gaps.items() for seed, g in enumerate(per_seed)]
    ranks = table.ranking(_rows(listed, held_out=[2, 3])).set_index(["family", "set"])
    assert ranks.loc[("sensor_noise", "development"), "first"] == "model_based"
    assert ranks.loc[("sensor_noise", "held-out"), "first"] == "spsa"
    assert (ranks.loc["sensor_noise", "verdict"] == "not robust").all()
    reference = ranks.loc["reference"]
    assert reference["first"].tolist() == ["sac", "model_based", "model_based"]
    assert (reference.verdict == "not robust").all()
    development = reference.loc["development"]
    assert (development.paired_seeds, development.first_ahead) == (2, 2)
    assert development.difference_mean == pytest.approx(0.05)
    assert development.difference_sd == pytest.approx(0.0, abs=1e-12)
    assert reference.loc["all", "second"] == "sac"        # 90.0% on its 2 against 92.0%
    assert reference.loc["all", "paired_seeds"] == 2
    assert reference.loc["all", "difference_mean"] == pytest.approx(-0.05)
    summary = table.summarise(_rows(listed, held_out=[2, 3]))
    md = table.markdown(summary, table.ranking(_rows(listed, held_out=[2, 3])),
                        {"development": [0, 1], "held-out": [2, 3], "all": [0, 1, 2, 3]},
                        "(30 km, M 8)")
    assert "- sensor noise, first at 750 passes: **not robust**. On the development seeds: " \
           "model-based redesign 70.0%, then SPSA (model-free) 60.0%" in md
    assert "| SAC (Stable-Baselines3, from scratch) | 2 / - |" in md


def test_the_curves_are_marked_at_each_methods_median_passes(tmp_path):
    """A family's panel marks a method at its median passes to 80% (circle) and to 90%
    (diamond) on its mean curve: three seeds at 80% from 450, 600 and 750, at 90% only
    at 750 or never (medians 600 and 750)."""
    import matplotlib.pyplot as plt

    from mhd_repro.plots.model_errors import curves_figure, read_gap_curves

    curves = {0: [0, -0.5, -0.7, -0.85, -0.9, -0.92], 1: [0, -0.5, -0.7, -0.75, -0.85, -0.95],
              2: [0, -0.5, -0.7, -0.75, -0.78, -0.85]}
    listed = [_write_run(tmp_path, "reference", "spsa", seed, costs)
              for seed, costs in curves.items()]
    fig = curves_figure(read_gap_curves(listed), pd.DataFrame([table.read_run(*r)
                                                               for r in listed]))
    marks = {line.get_marker(): line.get_xdata()[0] for line in fig.axes[0].lines
             if line.get_marker() in ("o", "D")}
    assert marks == {"o": 600, "D": 750}
    plt.close(fig)


def test_a_run_of_another_family_is_refused(tmp_path):
    seed, _, method, run = _write_run(tmp_path, "sensor_noise", "spsa", 0, _curve(0.5))
    with pytest.raises(ValueError, match="family 'load_disturbance'"):
        table.read_run(seed, "load_disturbance", method, run)
    with pytest.raises(ValueError, match="family 'reference'"):
        table.read_run(seed, "reference", method, run)


# --- the target -------------------------------------------------------------------------
def test_the_target_runs_every_method_per_family_and_seed_reusing_the_reference(
        bare_clone):  # noqa: F811
    raw = yaml.safe_load(DEFAULT_CONFIG.read_text())
    seeds, new = len(flown_seeds(raw)), len(FAMILIES) - 1
    jobs = planned(bare_clone, "model_errors", force=True)
    assert jobs["model_error_online"] == 3 * seeds * new
    assert jobs["model_error_band"] == 6 * seeds * new     # the band and the trust region
    assert jobs["model_error_baseline"] == 2 * seeds * new
    assert jobs["model_error_sac"] == len(raw["sac"]["seeds"])
    assert jobs["model_error_warm_rl"] == len(raw["warm_rl"]["agents"]) * len(
        raw["warm_rl"]["seeds"])
    families = raw["warm_rl"]["families"]
    assert jobs["model_error_warm_rl_family"] == len(families["agents"]) * len(
        families["seeds"]) * new
    # the reference family is the experiment: its runs are those of `all` and `baselines`
    assert jobs["online"] + jobs["seed_online"] == 3 * seeds
    assert jobs["band_online"] == 6 * seeds and jobs["baseline"] == 2 * seeds
    assert jobs["figure_spsa_diagnosis"] == 1
    # the drift's optimum is the sweep's at its end factor, once
    assert jobs["sweep_optimum"] == 1
    in_all = planned(bare_clone, "all", force=True)
    assert not {rule for rule in in_all if rule.startswith("model_error")}


@pytest.mark.parametrize("family, message", [
    ({"sensor_noise": {"sensor_noise": [0.02, -0.01, 0.01, 0.2]}},
     r"\['model_errors'\]\['sensor_noise'\]\['sensor_noise'\]\[1\]"),
    ({"recombination_drift": {"recombination_drift": -2.0, "drift_passes": 750}},
     r"model_errors.recombination_drift: config key 'actual_plant.recombination_drift'"),
    ({"magnetic_drift": {"magnetic_field": 6.0}}, r"'magnetic_drift' was unexpected"),
])
def test_bad_family_parameters_stop_the_workflow_naming_the_key(tmp_path, family, message):
    from test_config import _dry_run

    raw = yaml.safe_load(DEFAULT_CONFIG.read_text())
    raw["model_errors"].update(family)
    code, log = _dry_run(raw, tmp_path, "model_errors")
    assert code != 0
    assert re.search(message, log), log


@pytest.mark.parametrize("item, key", [
    ("actual_plant.sensor_noise=[0.02,0.01,-0.01,0.2]", "actual_plant.sensor_noise.2"),
    ("actual_plant.recombination_drift=-1.7", "actual_plant.recombination_drift"),
    ("actual_plant.load_factor_spread=0.5", "actual_plant.load_factor_spread"),
    ("actual_plant.drift_passes=0", "actual_plant.drift_passes"),
])
def test_a_stage_given_a_bad_family_value_says_the_key_in_one_line_and_writes_nothing(
        tmp_path, item, key):
    import subprocess
    import sys

    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "online", "simultaneous",
                           "--set", item, "--out-dir", str(out)],
                          capture_output=True, text=True, cwd=REPO_ROOT, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and f"config key '{key}'" in lines[0], done.stderr
    assert not out.exists()


# --- the verdicts of docs/model-errors.md --------------------------------------------------------------
def test_each_readme_verdict_names_the_method_the_table_ranks_first():
    """docs/model-errors.md's verdict of a family names the method the table ranks first on every
    seed set ("X wins"), or says the ranking is not robust."""
    from mhd_repro.cases import method_label

    committed = REPO_ROOT / "results" / "tables" / "model_errors_ranking.csv"
    if not committed.exists():
        pytest.skip("results/tables/model_errors_ranking.csv is not committed yet")
    ranks = pd.read_csv(committed)
    readme = (REPO_ROOT / "docs" / "model-errors.md").read_text()
    for family, part in ranks.groupby("family", sort=False):
        label = table.FAMILY_LABELS[family]
        verdict = re.search(rf"^- \*\*Verdict, {re.escape(label)}\*\*: (.*)$", readme, re.M)
        assert verdict, f"docs/model-errors.md has no verdict line for {label}"
        first = part.verdict.iloc[0]
        expected = first if first == NOT_ROBUST else f"{method_label(first)} wins"
        assert verdict[1].startswith(expected), verdict[1]


def test_the_committed_table_regenerates_from_the_committed_runs(tmp_path):
    """The table rule's own command (as a dry run prints it) on the committed runs writes
    the committed table byte for byte: the table docs/model-errors.md shows is what the runs say."""
    import subprocess
    import sys

    from mhd_repro import cli

    committed = REPO_ROOT / "results" / "tables" / "model_errors.csv"
    if not committed.exists():
        pytest.skip("results/tables/model_errors.csv is not committed yet")
    dry = subprocess.run([sys.executable, "-m", "snakemake", "-n", "-p", "--nolock",
                          "--forcerun", "model_error_table", "--", str(committed.relative_to(
                              REPO_ROOT))], cwd=REPO_ROOT, capture_output=True, text=True,
                         timeout=300)
    command = next(line for line in dry.stdout.splitlines()
                   if "mhd_repro model-error-table" in line)
    runs = re.findall(r"--run (\S+) (\S+) (\S+) (\S+)", command)
    assert len(runs) >= 4 * 10 * 8
    target = re.search(r"--exit-mach-target (\S+)", command)[1]
    argv = ["model-error-table", "--exit-mach-target", target, "--out-dir", str(tmp_path)]
    for seed, family, method, run_dir in runs:
        argv += ["--run", seed, family, method, str(REPO_ROOT / run_dir)]
    held_out = re.search(r"--held-out((?: \d+)+)", command)
    argv += ["--held-out", *held_out[1].split()] if held_out else []
    assert cli.main(argv) == 0
    for name in ("model_errors.csv", "model_errors.md", "model_errors_ranking.csv"):
        assert (tmp_path / name).read_text() == (committed.parent / name).read_text(), name


# --- SAC (optional: Stable-Baselines3) --------------------------------------------------
def test_the_sac_stage_flies_its_passes(tmp_path, small_offline):
    pytest.importorskip("stable_baselines3", reason="the optional extra [sac]")
    import subprocess
    import sys

    out = tmp_path / "sac"
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "sac", "--passes", "8",
                           "--evaluate-every", "4", "--design", str(small_offline[1]),
                           "--optimum-dir", str(REPO_ROOT / "results" / "offline"),
                           "--out-dir", str(out)],
                          capture_output=True, text=True, cwd=REPO_ROOT, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    m = json.loads((out / "metrics.json").read_text())
    assert m["case"] == "sac" and m["steps"] == 8
    assert [p["step"] for p in m["curve"]] == [0, 4, 8]
    assert 8 * 1 <= m["env_steps"] <= 8 * 4          # one episode is one pass, <= 4 steps
    assert np.isfinite(m["gap_closed"])


def test_the_sac_stage_without_the_extra_says_how_to_install_it(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "sac"
    code = ("import sys; sys.modules['stable_baselines3'] = None\n"   # as if not installed
            "from mhd_repro.cli import main\n"
            f"sys.exit(main(['sac', '--optimum-dir', 'results/offline', '--out-dir', {str(out)!r}]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          cwd=REPO_ROOT, timeout=300)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install -e '.[sac]'" in lines[0], done.stderr
    assert not out.exists()


def test_a_run_scored_against_an_optimum_of_another_plant_is_refused_before_it_flies(
        tmp_path, small_offline):
    import subprocess
    import sys

    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "online", "simultaneous",
                           "--set", "actual_plant.recombination_drift=0.4",
                           "--design", str(small_offline[1]),
                           "--q-networks", str(small_offline[2]),
                           "--optimum-dir", "results/offline", "--out-dir", str(out)],
                          capture_output=True, text=True, cwd=REPO_ROOT, timeout=300)
    assert done.returncode == 2
    lines = [line for line in done.stderr.strip().splitlines() if "error" in line]
    assert len(lines) == 1 and "an optimum of another plant" in lines[0], done.stderr
    assert "step" not in done.stderr             # refused before the first pass
    assert not out.exists()
