"""The results table and the paper check over seeds, per seed set (seeds.py), and the
learning curves (plots/learning.py), on synthetic runs whose statistics are known."""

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
HELD_OUT = (10, 11, 12, 13)
TARGET = 1.5


def after_exit_mach(seed: int, case: str) -> float:
    """Case 1 spreads around its paper value 1.47 on SEEDS, and above it on HELD_OUT; Case
    2 sits far below 1.44's interval."""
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


@pytest.fixture()
def runs_with_held_out(tmp_path):
    return [(s, 1.6, c, write_run(tmp_path, s, c)) for s in SEEDS + HELD_OUT
            for c in CASE_KEYS]


def command_arguments(runs) -> list[str]:
    return [a for s, f, c, d in runs for a in ("--run", str(s), str(f), c, str(d))]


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
    table = seeds.statistics(collect(runs), main_seed=3)
    # without held-out seeds the development set is every seed: two sets, the same rows
    assert table["set"].unique().tolist() == ["development", "all"]
    development = table[table["set"] == "development"].drop(columns="set")
    pd.testing.assert_frame_equal(development.reset_index(drop=True), table[
        table["set"] == "all"].drop(columns="set").reset_index(drop=True))
    table = table.set_index(["stage", "measure", "set"])
    case1 = [after_exit_mach(s, "simultaneous") for s in SEEDS]
    row = table.loc[("simultaneous", "exit_mach", "all")]
    assert row.seeds == len(SEEDS)
    assert row["mean"] == pytest.approx(np.mean(case1), abs=1e-15)
    assert row.sd == pytest.approx(np.std(case1, ddof=1), rel=1e-12)
    assert (row["min"], row["max"]) == (min(case1), max(case1))
    assert row.main_seed == after_exit_mach(3, "simultaneous")
    assert (row.pi_low, row.pi_high) == pytest.approx(seeds.prediction_interval(case1))
    assert row.paper == PAPER_EXIT_MACH_AFTER["simultaneous"] and row.paper_in_interval
    assert table.loc[("sequential", "exit_mach", "all")].paper_in_interval == False  # noqa: E712
    assert table.loc[("before", "exit_mach", "all")].paper == PAPER_EXIT_MACH_BEFORE
    # the paper gives exit Mach only; gap closed is definitional for design and optimum
    assert pd.isna(table.loc[("simultaneous", "mean_cost", "all")].paper_in_interval)
    assert pd.isna(table.loc[("simultaneous", "mean_cost", "all")].paper_distance_sd)
    assert ("before", "gap_closed", "all") not in table.index
    assert ("optimum", "gap_closed", "all") not in table.index
    assert table.loc[("optimum", "mean_cost", "all")].sd == 0.0
    assert table.loc[("bootstrapped", "gap_closed", "all")]["mean"] == pytest.approx(
        np.mean([0.5 + 0.05 * s for s in SEEDS]))


@pytest.mark.parametrize("value, distance", [
    (1.2, 0.8), (1.9, 0.4), (1.5, 2.0),       # inside: to the nearer edge, positive
    (1.0, 0.0), (2.0, 0.0),                   # on an edge
    (0.5, -2.0), (2.75, -3.0),                # outside: negative, below or above
])
def test_distance_from_the_nearer_edge_in_sd(value, distance):
    """The interval 1.0 - 2.0 with sd 0.25, by hand."""
    assert seeds.distance_sd(value, 1.0, 2.0, 0.25) == pytest.approx(distance, abs=1e-12)


def test_paper_distance_in_the_statistics_by_hand(runs):
    """Case 1's four seeds are 1.43, 1.46, 1.48, 1.51: mean 1.47, the paper's value, so it
    lies t(0.975, 3) sqrt(1 + 1/4) = 3.558 sds inside either edge. Case 2's are 1.600,
    1.603, 1.605, 1.608: mean 1.604, sd 0.001 sqrt(34/3), and 1.44 lies below the lower
    edge by (1.604 - 1.44) / sd - 3.558 = 45.2 sds."""
    table = seeds.statistics(collect(runs), main_seed=0).set_index(["stage", "measure", "set"])
    edge = stats.t.ppf(0.975, 3) * np.sqrt(5 / 4)
    assert edge == pytest.approx(3.558, abs=1e-3)
    case1 = table.loc[("simultaneous", "exit_mach", "all")]
    assert case1.paper_distance_sd == pytest.approx(edge, rel=1e-9)
    case2 = table.loc[("sequential", "exit_mach", "all")]
    sd = 0.001 * np.sqrt(34 / 3)
    assert case2.sd == pytest.approx(sd, rel=1e-9)
    assert case2.paper_distance_sd == pytest.approx(-((1.604 - 1.44) / sd - edge), rel=1e-9)
    assert case2.paper_distance_sd == pytest.approx(-45.16, abs=0.01)


def test_each_seed_set_judges_the_paper_value_on_its_own(runs_with_held_out):
    """Case 1 ends around 1.47 on the development seeds and around 1.545 on the held-out
    ones: the paper's 1.47 is inside the development and the all-seed intervals and
    outside the held-out one, so the verdict is "not robust", not the majority's."""
    table = seeds.statistics(collect(runs_with_held_out), 0, HELD_OUT)
    assert table["set"].unique().tolist() == ["development", "held-out", "all"]
    rows = table.set_index(["stage", "measure", "set"])
    for name, members in (("development", SEEDS), ("held-out", HELD_OUT),
                          ("all", SEEDS + HELD_OUT)):
        row = rows.loc[("simultaneous", "exit_mach", name)]
        values = [after_exit_mach(s, "simultaneous") for s in members]
        assert row.seeds == len(members) and row["mean"] == pytest.approx(np.mean(values))
        assert (row.pi_low, row.pi_high) == pytest.approx(seeds.prediction_interval(values))
        low, high = row.pi_low, row.pi_high
        assert row.paper_distance_sd == pytest.approx(min(1.47 - low, high - 1.47) / row.sd)
    assert [rows.loc[("simultaneous", "exit_mach", s)].paper_in_interval
            for s in ("development", "held-out", "all")] == [True, False, True]
    assert rows.loc[("simultaneous", "exit_mach", "held-out")].paper_distance_sd < 0
    # the config's seed is a development seed: the held-out rows have no value of it
    assert pd.isna(rows.loc[("simultaneous", "exit_mach", "held-out")].main_seed)
    check = seeds.paper_check(table).set_index("stage")
    assert check.index.tolist() == ["before", *CASE_KEYS]
    assert check.loc["simultaneous", "verdict"] == "not robust"
    assert check.loc["simultaneous", "held-out_inside"] == False  # noqa: E712
    assert check.loc["before", "verdict"] == "outside"        # outside on every set
    assert check.loc["sequential", "verdict"] == "outside"


def test_a_set_of_one_seed_has_no_say_in_the_verdict(runs):
    """One held-out seed gives no interval: its row is NaN and the others decide."""
    table = seeds.statistics(collect(runs), 0, held_out=[8])
    row = table.set_index(["stage", "measure", "set"]).loc[("simultaneous", "exit_mach",
                                                           "held-out")]
    assert row.seeds == 1 and np.isnan(row.pi_low) and pd.isna(row.paper_in_interval)
    assert pd.isna(row.paper_distance_sd)
    check = seeds.paper_check(table).set_index("stage")
    assert check.loc["simultaneous", "verdict"] == "inside"
    assert pd.isna(check.loc["simultaneous", "held-out_inside"])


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
    with pytest.raises(ValueError, match=r"held-out seed\(s\) \[4\] have no run"):
        seeds.statistics(table, main_seed=0, held_out=[4, 5])
    with pytest.raises(ValueError, match="seed 3 is a held-out seed"):
        seeds.statistics(table, main_seed=3, held_out=[3, 5])


def test_seed_statistics_command_writes_csv_markdown_and_runs(runs, tmp_path):
    out = tmp_path / "tables"
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "seed-statistics",
                           *command_arguments(runs), "--exit-mach-target", str(TARGET),
                           "--main-seed", "0", "--output", f"runs={tmp_path / 'runs.csv'}",
                           "--out-dir", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    table = pd.read_csv(out / "seeds.csv")
    assert len(table) == 2 * (5 * 2 + 3)    # exit Mach and J for 5 rows, gap for 3 cases; 2 sets
    assert len(pd.read_csv(tmp_path / "runs.csv")) == len(SEEDS) * 3
    # without held-out seeds the tables read as over one set: no development column
    markdown = (out / "seeds.md").read_text().splitlines()
    assert markdown[0].startswith("| controllers | measure | mean ± sd, 4 seeds | min - max |")
    assert len(markdown) == 2 + 13 and "development" not in markdown[0]
    case2 = next(line for line in markdown if line.startswith("| Case 2, sequential | exit"))
    assert case2.rstrip().endswith("| 1.44 | no |")
    check = pd.read_csv(out / "paper_check.csv")
    assert check.stage.tolist() == ["before", *CASE_KEYS]
    assert check.verdict.tolist() == ["outside", "inside", "outside", "inside"]
    lines = (out / "paper_check.md").read_text().splitlines()
    assert lines[0] == ("| controllers | paper (Sec. VI) | all (4 seeds): 95% interval | "
                        "verdict |")
    assert len(lines) == 2 + 4
    assert lines[3].startswith("| Case 1, simultaneous | 1.47 | 1.") and lines[3].endswith(
        ", inside by 3.56 sd | inside |")


def test_the_tables_print_a_verdict_that_differs_between_sets_as_not_robust(
        runs_with_held_out, tmp_path):
    """The paper's 1.47 is inside Case 1's interval on the development seeds and outside
    it on the held-out ones: the paper check and the table of docs/paper.md say "not robust"."""
    out = tmp_path / "tables"
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "seed-statistics",
                           *command_arguments(runs_with_held_out), "--held-out",
                           *map(str, HELD_OUT), "--exit-mach-target", str(TARGET),
                           "--main-seed", "0", "--out-dir", str(out)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert set(pd.read_csv(out / "seeds.csv")["set"]) == {"development", "held-out", "all"}
    check = pd.read_csv(out / "paper_check.csv").set_index("stage")
    assert check.loc["simultaneous", ["development_inside", "held-out_inside", "all_inside",
                                      "verdict"]].tolist() == [True, False, True, "not robust"]
    lines = (out / "paper_check.md").read_text().splitlines()
    assert lines[0] == ("| controllers | paper (Sec. VI) | development (4 seeds): 95% interval "
                        "| held-out (4 seeds): 95% interval | all (8 seeds): 95% interval | "
                        "verdict |")
    case1 = next(line for line in lines if line.startswith("| Case 1, simultaneous"))
    cells = [c.strip() for c in case1.strip("|").split("|")]
    assert cells[2].endswith(", inside by 3.56 sd") and ", outside by " in cells[3]
    assert cells[-1] == "not robust"
    markdown = (out / "seeds.md").read_text().splitlines()
    assert ("| mean ± sd, 8 seeds | development (4) | held-out (4) | min - max | seed 0 |"
            in markdown[0])
    case1 = next(line for line in markdown if line.startswith("| Case 1, simultaneous | exit"))
    assert case1.rstrip().endswith("| 1.47 | not robust |")
    assert "| 1.470 ± 0.034 | 1.545 ± 0.013 |" in case1
    assert "not robust" in done.stdout


def test_seed_statistics_refuses_a_held_out_seed_without_a_run(runs, tmp_path):
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "seed-statistics",
                           *command_arguments(runs), "--held-out", "8", "42",
                           "--exit-mach-target", str(TARGET), "--main-seed", "0",
                           "--out-dir", str(tmp_path)], capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.strip() == ("mhd-repro: error: held-out seed(s) [42] have no run "
                                   "among the seeds [0, 3, 5, 8]")
    assert not (tmp_path / "seeds.csv").exists()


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
