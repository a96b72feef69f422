"""The improvement diagnosis (``online/diagnosis.py``, its table and figure): it flies each
case's own run bit for bit, its rows say what the improvement did, a change that changes
nothing reads as zero, and bad input ends with one clear line."""

import copy
import json
import math
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from mhd_repro.analysis import diagnosis as table
from mhd_repro.cases import CASE_KEYS
from mhd_repro.online import diagnosis, stage
from mhd_repro.online.results import finish
from mhd_repro.plots import diagnosis as plot

import tiny_chain


@pytest.fixture(scope="module")
def diagnosed(tiny_native):
    """Every case of the tiny chain flown again by a diagnosing learner: case -> (learner,
    its metrics, the tiny chain's own metrics of the case)."""
    chain, _ = tiny_native
    config = tiny_chain.tiny_config()
    out = {}
    for case in CASE_KEYS:
        learner = diagnosis.diagnosed_learner(config, case, chain / "offline" / "design.npz",
                                              chain / "offline" / "q_networks.npz")
        stage.ALGORITHMS[case].learn(learner)
        own = json.loads((chain / "online" / case / "metrics.json").read_text())
        out[case] = (learner, finish(learner), own)
    return out


@pytest.mark.parametrize("case", CASE_KEYS)
def test_the_diagnosis_flies_the_cases_own_run(diagnosed, case):
    learner, metrics, own = diagnosed[case]
    assert metrics["after"] == own["after"]
    assert [i["mean_cost"] for i in metrics["improvements"]] == \
        [i["mean_cost"] for i in own["improvements"]]
    assert learner.rows, "no improvement recorded"


@pytest.mark.parametrize("case", CASE_KEYS)
def test_the_rows_say_what_the_improvement_did(diagnosed, case):
    learner, metrics, _ = diagnosed[case]
    rows = pd.DataFrame(learner.rows)
    assert list(rows.columns) == list(diagnosis.COLUMNS)
    # every improvement, every sensor it improved
    expected = {(k + 1, d["sensor"]) for k, imp in enumerate(metrics["improvements"])
                for d in imp["updates"]}
    assert set(zip(rows.improvement, rows.sensor)) == expected
    np.testing.assert_array_equal(rows.q_error, rows.q_network - rows.actual_cost_to_go)
    assert (rows.log_alpha_change_rms >= 0).all()
    first = rows[rows.sensor == 1]
    np.testing.assert_array_equal(first.actual_cost_to_go, first.pass_cost_before)
    alt, mach = learner.config.verification.points()
    np.testing.assert_array_equal(rows.altitude_km, alt[rows.point])
    np.testing.assert_array_equal(rows.mach, mach[rows.point])
    # the pass costs after an improvement are the next improvement's before
    by = rows.drop_duplicates(["improvement", "point"]).set_index(["improvement", "point"])
    for (number, point), row in by.iterrows():
        if (number + 1, point) in by.index:
            assert by.loc[(number + 1, point), "pass_cost_before"] == row.pass_cost_after


def test_a_change_that_changes_nothing_reads_zero(diagnosed):
    learner, _, _ = diagnosed["simultaneous"]
    rows = diagnosis.improvement_rows(learner, copy.deepcopy(learner.controllers),
                                      [0, 1, 2, 3], 1)
    assert len(rows) >= len(learner.point_inlets)          # sensor 1: every point
    for r in rows:
        assert r["log_alpha_change_rms"] == 0 and r["predicted_change"] == 0
        assert r["actual_change"] == 0 and r["pass_cost_after"] == r["pass_cost_before"]


def synthetic_rows() -> pd.DataFrame:
    """Two cases, one seed each, with known signs: Case 1 predicts gains on 3 of 4
    changes and loses on 1 of them."""
    base = dict(step=150, mach=8.0, log_alpha_change_rms=0.1, q_network=-1.0,
                actual_cost_to_go=-1.0, q_error=0.0, pass_cost_before=-6.0)
    rows = []
    for case, predicted, actual in (("simultaneous", [-0.1, -0.1, -0.1, 0.1], [0.1, -0.1, -0.2, 0.0]),
                                    ("sequential", [-0.2, 0.2], [-0.1, 0.1])):
        for k, (p, a) in enumerate(zip(predicted, actual)):
            rows.append({**base, "case": case, "seed": 0, "improvement": 1 + k // 2,
                         "sensor": 1, "point": k % 2, "altitude_km": 27.0 + 3 * (k % 2),
                         "predicted_change": p, "actual_change": a,
                         "pass_cost_after": -6.0 + a})
    return pd.DataFrame(rows)[list(diagnosis.COLUMNS)]


def test_the_table_counts_the_predicted_gains_lost_on_the_plant():
    summary = table.summarise(synthetic_rows()).set_index(["case", "group", "value"])
    whole = summary.loc[("simultaneous", "all", "")]
    assert whole.changes == 4 and whole.predicted_gain == 0.75
    assert math.isclose(whole.lost_on_plant, 1 / 3)
    assert summary.loc[("sequential", "all", "")].lost_on_plant == 0
    improvements = table.by_improvement(synthetic_rows()).set_index(["case", "improvement"])
    assert math.isclose(improvements.loc[("simultaneous", 1)].mean_change, 0.0)   # (+0.1 - 0.1) / 2
    assert improvements.loc[("simultaneous", 2)].rose == 0
    assert "of those, lost on the plant" in table.markdown(table.summarise(synthetic_rows()),
                                                           improvements.reset_index())


def test_the_table_and_the_figure_from_files(tmp_path, diagnosed):
    files = []
    for case, (learner, _, _) in diagnosed.items():
        path = tmp_path / case / "improvements.csv"
        diagnosis.write_rows(learner.rows, path)
        files.append(path)
    assert len(table.read_rows(files)) == sum(len(d[0].rows) for d in diagnosed.values())
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "plot-diagnosis", *map(str, files),
                           "--exploration", "0.2", "--out", str(tmp_path / "figure.png")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "figure.png").stat().st_size > 10_000


def test_the_table_reads_columns_the_diagnosis_writes():
    assert set(table.REQUIRED) <= set(diagnosis.COLUMNS)


def test_a_file_that_is_not_a_diagnosis_is_one_clear_error(tmp_path):
    bad = tmp_path / "metrics.csv"
    bad.write_text("step,mean_cost\n0,-6.0\n")
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "diagnosis-table", str(bad),
                           "--out-dir", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2
    assert done.stderr.strip().count("\n") == 0 and "not a diagnosis file" in done.stderr
    assert not (tmp_path / "out").exists()


def test_the_actual_change_is_that_of_the_one_controller(diagnosed):
    """Case 2 improves one controller a round: at sensor 1 its change alone is the whole
    pass's. Case 1 improves four at once: there the one controller's change is not."""
    rows = pd.DataFrame(diagnosed["sequential"][0].rows)
    first = rows[rows.sensor == 1]
    assert len(first) > 0
    np.testing.assert_array_equal(first.actual_change,
                                  first.pass_cost_after - first.pass_cost_before)
    rows = pd.DataFrame(diagnosed["simultaneous"][0].rows)
    first = rows[rows.sensor == 1]
    assert not np.array_equal(first.actual_change, first.pass_cost_after - first.pass_cost_before)
