"""The results table over seeds (seeds.py) and the learning curves (plots/learning.py), on
synthetic runs whose statistics are known."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import synthetic_results as synth
from scipy import stats

from mhd_repro.analysis import seeds
from mhd_repro.analysis.runs import collect, read_report_point
from mhd_repro.plots import learning
from mhd_repro.cases import CASE_KEYS, PAPER_EXIT_MACH_AFTER, PAPER_EXIT_MACH_BEFORE

SEEDS = (0, 3, 5, 8)
TARGET = 1.5


def after_exit_mach(seed: int, case: str) -> float:
    """Case 1 spreads around its paper value 1.47; Case 2 sits far below 1.44's interval."""
    return {"simultaneous": 1.47 + 0.01 * (seed - 4), "sequential": 1.60 + 0.001 * seed,
            "bootstrapped": 1.50 + 0.002 * seed}[case]


def write_run(root, seed: int, case: str):
    metrics = synth.online_metrics(case)
    metrics["seed"] = seed
    metrics["before"]["report_exit_mach"] = 1.60 + 0.01 * seed
    metrics["before"]["mean_cost"] = -5.8 - 0.01 * seed
    metrics["after"]["report_exit_mach"] = after_exit_mach(seed, case)
    metrics["after"]["mean_cost"] = -6.1 - 0.01 * seed
    metrics["gap_closed"] = 0.5 + 0.05 * seed
    metrics["curve"] = [{"step": step, "mean_cost": -5.8 - 0.001 * step - 0.01 * seed,
                         "report_exit_mach": 1.6 - 0.0001 * step}
                        for step in range(0, metrics["steps"] + 1, 30)]
    out = root / f"seed{seed}" / case
    out.mkdir(parents=True)
    (out / "metrics.json").write_text(json.dumps(metrics))
    return out


@pytest.fixture()
def runs(tmp_path):
    return [(s, 1.6, c, write_run(tmp_path, s, c)) for s in SEEDS for c in CASE_KEYS]


def test_prediction_interval_of_one_run():
    values = np.array([1.0, 2.0, 4.0, 7.0])
    low, high = seeds.prediction_interval(values)
    half = stats.t.ppf(0.975, 3) * values.std(ddof=1) * np.sqrt(1 + 1 / 4)
    assert (low, high) == pytest.approx((3.5 - half, 3.5 + half), rel=1e-14)
    # wider than the mean's confidence interval by sqrt(n + 1): it is about one more run
    assert high - low == pytest.approx(2 * stats.t.ppf(0.975, 3) * values.std(ddof=1)
                                       / np.sqrt(4) * np.sqrt(5), rel=1e-14)
    assert all(np.isnan(seeds.prediction_interval([1.0])))


def test_statistics_over_seeds(runs):
    table = seeds.statistics(collect(runs), main_seed=3).set_index(["stage", "measure"])
    case1 = [after_exit_mach(s, "simultaneous") for s in SEEDS]
    row = table.loc[("simultaneous", "exit_mach")]
    assert row.seeds == len(SEEDS)
    assert row["mean"] == pytest.approx(np.mean(case1), abs=1e-15)
    assert row.sd == pytest.approx(np.std(case1, ddof=1), rel=1e-12)
    assert (row["min"], row["max"]) == (min(case1), max(case1))
    assert row.main_seed == after_exit_mach(3, "simultaneous")
    assert (row.pi_low, row.pi_high) == pytest.approx(seeds.prediction_interval(case1))
    assert row.paper == PAPER_EXIT_MACH_AFTER["simultaneous"] and row.paper_in_interval
    assert table.loc[("sequential", "exit_mach")].paper_in_interval == False  # noqa: E712
    assert table.loc[("before", "exit_mach")].paper == PAPER_EXIT_MACH_BEFORE
    # the paper gives exit Mach only; gap closed is definitional for design and optimum
    assert pd.isna(table.loc[("simultaneous", "mean_cost")].paper_in_interval)
    assert ("before", "gap_closed") not in table.index
    assert ("optimum", "gap_closed") not in table.index
    assert table.loc[("optimum", "mean_cost")].sd == 0.0
    assert table.loc[("bootstrapped", "gap_closed")]["mean"] == pytest.approx(
        np.mean([0.5 + 0.05 * s for s in SEEDS]))


def test_statistics_refuse_runs_that_do_not_fit(runs, tmp_path):
    table = collect(runs)
    with pytest.raises(ValueError, match="seed 1 is not among the seeds"):
        seeds.statistics(table, main_seed=1)
    with pytest.raises(ValueError, match="no run of case"):
        seeds.statistics(table[table.case != "sequential"], main_seed=0)
    # two cases of one seed that did not start from the same design
    other = table.copy()
    other.loc[(other.seed == 5) & (other.case == "bootstrapped"), "before_mean_cost"] += 0.1
    with pytest.raises(ValueError, match="seed 5: the cases disagree on before_mean_cost"):
        seeds.statistics(other, main_seed=0)


def test_seed_statistics_command_writes_csv_markdown_and_runs(runs, tmp_path):
    args = [a for s, f, c, d in runs for a in ("--run", str(s), str(f), c, str(d))]
    out = tmp_path / "tables"
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "seed-statistics", *args,
                           "--exit-mach-target", str(TARGET), "--main-seed", "0",
                           "--output", f"runs={tmp_path / 'runs.csv'}", "--out-dir", str(out)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    table = pd.read_csv(out / "seeds.csv")
    assert len(table) == 5 * 2 + 3          # exit Mach and J for 5 rows, gap for 3 cases
    assert len(pd.read_csv(tmp_path / "runs.csv")) == len(SEEDS) * 3
    markdown = (out / "seeds.md").read_text().splitlines()
    assert "| controllers | measure | mean ± sd, 4 seeds |" in markdown[0]
    case2 = next(line for line in markdown if line.startswith("| Case 2, sequential | exit"))
    assert case2.rstrip().endswith("| 1.44 | no |")


def test_learning_curves_draw_the_mean_and_range_over_seeds(runs):
    curves = learning.read_curves(runs)
    fig = learning.learning_figure(curves, TARGET, "(30 km, M 8)")
    cost_axis = fig.axes[0]
    line = next(l for l in cost_axis.lines if l.get_label().startswith("Case 1"))
    steps, mean = line.get_data()
    assert steps[0] == 0 and steps[-1] == 750
    expected = -5.8 - 0.001 * np.asarray(steps) - 0.01 * np.mean(SEEDS)
    np.testing.assert_allclose(mean, expected, rtol=0, atol=1e-12)
    band = cost_axis.collections[0].get_paths()[0].vertices
    for step in steps[:4]:    # the band holds the seeds' min and max from each verification
        ys = band[np.isclose(band[:, 0], step), 1]
        top, bottom = -5.8 - 0.001 * step - 0.01 * min(SEEDS), -5.8 - 0.001 * step - 0.01 * max(SEEDS)
        assert np.isclose(ys, top).any() and np.isclose(ys, bottom).any(), step
    # the design's level is the mean before over seeds
    before = [l for l in cost_axis.lines if "before" in l.get_label()][0]
    assert before.get_ydata()[0] == pytest.approx(np.mean([-5.8 - 0.01 * s for s in SEEDS]))


def test_learning_curves_need_the_curve(runs):
    seed, factor, case, run_dir = runs[0]
    metrics = json.loads((run_dir / "metrics.json").read_text())
    del metrics["curve"]
    (run_dir / "metrics.json").write_text(json.dumps(metrics))
    with pytest.raises(ValueError, match="no learning curve"):
        learning.read_curves(runs)


def test_the_tables_and_figures_name_the_runs_report_point(runs, tmp_path):
    for _, _, _, run_dir in runs:
        metrics = json.loads((run_dir / "metrics.json").read_text())
        metrics["report_point"].update(altitude_km=27.0, mach=7.2)
        (run_dir / "metrics.json").write_text(json.dumps(metrics))
    assert read_report_point(runs) == "(27 km, M 7.2)"
    paths = {name: tmp_path / file for name, file in seeds.OUTPUTS.items()}
    seeds.write_tables(collect(runs), 0, paths, read_report_point(runs))
    assert "| exit Mach at (27 km, M 7.2) |" in paths["markdown"].read_text()
    fig = learning.learning_figure(learning.read_curves(runs), TARGET, read_report_point(runs))
    assert fig.axes[1].get_title() == f"(b) exit Mach at (27 km, M 7.2) over {len(SEEDS)} seeds"
    # runs reported at another point than the rest are refused, not averaged
    metrics = json.loads((runs[0][3] / "metrics.json").read_text())
    metrics["report_point"]["mach"] = 8.0
    (runs[0][3] / "metrics.json").write_text(json.dumps(metrics))
    with pytest.raises(ValueError, match=r"share one report point.*\(27 km, M 8\)"):
        read_report_point(runs)
