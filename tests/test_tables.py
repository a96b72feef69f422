"""The tables: Table I follows the config, the results table follows the metrics, the
paper's values are the paper's, and the Markdown is a well-formed table."""

import copy
import json

import numpy as np
import pandas as pd
import pytest
import synthetic_results as synth
from conftest import small_config

from mhd_repro import cases

from mhd_repro.analysis import tables
from mhd_repro.cli import main
from mhd_repro.config import load_config
from mhd_repro.online import stage as online_stage


GAP_CLOSED = {"simultaneous": 0.907, "sequential": 0.492, "bootstrapped": 0.777}
"""(-5.85 - J_after) / (-5.85 + 6.236) for J_after -6.2, -6.04, -6.15 (the remaining gap,
J_after - J_opt over the same, would be 0.093, 0.508, 0.223)."""


def _metrics():
    return {case: synth.online_metrics(case) for case in synth.CASES}


def test_paper_values_are_those_of_the_paper():
    # Table I and Sec. VI of the paper (../shared/paper/README.md, "Reported results").
    assert cases.PAPER_TABLE_I == {"p1": 20.0, "q1": 1.0e-5, "r1": 0.005, "r2": 25.0}
    assert cases.PAPER_EXIT_MACH_BEFORE == 1.81
    assert cases.PAPER_EXIT_MACH_AFTER == {"simultaneous": 1.47, "sequential": 1.44,
                                           "bootstrapped": 1.51}
    # Figs. 4-9 and their panel order (Sec. VI)
    assert [(c.number, c.q_figure, c.profile_figure, c.panel_sensors[0])
            for c in cases.CASES.values()] == [(1, 4, 5, 1), (2, 6, 7, 4), (3, 8, 9, 4)]
    with pytest.raises(ValueError, match="unknown case 'parallel'"):
        cases.case("parallel")


def test_table_i_reads_the_weights_from_the_config():
    shipped = tables.table_i(load_config()).set_index("weight")
    np.testing.assert_array_equal(shipped["value"], shipped["paper"])   # the paper's weights
    changed = tables.table_i(small_config(**{"cost.p1": 7.0})).set_index("weight")
    assert changed.loc["p1", "value"] == 7.0 and changed.loc["p1", "paper"] == 20.0
    assert list(changed.index) == ["p1", "q1", "r1", "r2"]


class _OptimumPlant:
    """Stands in for the actual plant: add_optimum only asks it for the optimum's profile."""

    def profile(self, altitude_km, mach, currents):
        assert (altitude_km, mach, len(currents)) == (30.0, 8.0, synth.GROUPS)
        return synth.profile(synth.OPTIMUM_EXIT_MACH, float(np.mean(currents)), 3)


def _metrics_from_the_online_stage(tmp_path):
    """The synthetic metrics with their optimum and gap closed written by the on-line
    stage's own add_optimum (not by the synthetic results' formula)."""
    optimum = tmp_path / "optimum"
    optimum.mkdir()
    (optimum / "optimum.json").write_text(json.dumps(synth.optimum_metrics()))
    pd.DataFrame({"plant": "actual", "altitude_km": 30.0, "mach": 8.0,
                  "group": range(synth.GROUPS), "current": 17.0}).to_csv(
        optimum / "optimum_currents.csv", index=False)
    metrics = _metrics()
    for m in metrics.values():
        del m["gap_closed"], m["optimum"], m["report_point"]["profiles"]["optimum"]
        online_stage.add_optimum(m, _OptimumPlant(), optimum)
    return metrics


@pytest.mark.parametrize("before, after, optimum, share", [
    (-5.0, -5.75, -6.0, 0.75),      # the wrong way round, (J_after - J_opt) / ..., is 0.25
    (-5.0, -5.0, -6.0, 0.0),        # learning changed nothing
    (-5.0, -6.0, -6.0, 1.0),        # reached the optimum
    (-5.0, -4.5, -6.0, -0.5),       # got worse: a negative share, not clipped
    (2.0, -1.0, -4.0, 0.5),         # a choked (positive-cost) design
])
def test_gap_closed_is_the_share_of_the_cost_gap(before, after, optimum, share):
    """Gap closed = (J_before - J_after) / (J_before - J_opt), on numbers for which the
    usual slips (J_after in the denominator, the remaining gap, no sign) give others."""
    assert cases.gap_closed(before, after, optimum) == pytest.approx(share, abs=1e-12)


def test_results_table_differences_and_gap_closed(tmp_path):
    metrics = _metrics_from_the_online_stage(tmp_path)
    table = tables.results_table(metrics, synth.optimum_metrics()).set_index("stage")
    assert list(table.index) == ["off-line design (before)", "Case 1, simultaneous",
                                 "Case 2, sequential", "Case 3, bootstrapped",
                                 "optimum of the actual plant"]
    before = table.loc["off-line design (before)"]
    assert before["exit_mach"] == synth.BEFORE_EXIT_MACH
    assert before["difference"] == pytest.approx(synth.BEFORE_EXIT_MACH - 1.81)
    for case, info in cases.CASES.items():
        row = table.loc[info.label]
        assert row["exit_mach"] == synth.AFTER_EXIT_MACH[case]
        assert row["difference"] == pytest.approx(row["exit_mach"] - row["paper"])
        # the share of the cost gap closed, recomputed here from the 9-point mean costs
        assert row["mean_cost"] == synth.AFTER_COST[case]
        j_before, j_after, j_opt = synth.BEFORE_COST, synth.AFTER_COST[case], synth.OPTIMUM_COST
        assert row["gap_closed"] == pytest.approx((j_before - j_after) / (j_before - j_opt))
        assert row["gap_closed"] == pytest.approx(GAP_CLOSED[case], abs=5e-4)
        assert row["steps"] == metrics[case]["steps"]
        assert row["exit_mach_min"] <= row["exit_mach"] <= row["exit_mach_max"]
    assert before["gap_closed"] == 0.0
    optimum = table.loc["optimum of the actual plant"]
    assert optimum["gap_closed"] == 1.0 and optimum["mean_cost"] == synth.OPTIMUM_COST
    assert optimum["exit_mach"] == synth.OPTIMUM_EXIT_MACH
    assert pd.isna(optimum["paper"]) and pd.isna(optimum["difference"])


def test_results_table_refuses_cases_that_start_from_different_designs():
    metrics = _metrics()
    metrics["sequential"]["before"]["report_exit_mach"] += 0.01
    with pytest.raises(ValueError, match="sequential starts from"):
        tables.results_table(metrics, synth.optimum_metrics())


def test_results_table_refuses_metrics_of_another_optimum():
    optimum = copy.deepcopy(synth.optimum_metrics())
    optimum["plants"]["actual"]["mean_cost"] -= 0.1
    with pytest.raises(ValueError, match="another optimum"):
        tables.results_table(_metrics(), optimum)


def test_results_table_needs_every_case():
    metrics = _metrics()
    del metrics["bootstrapped"]
    with pytest.raises(ValueError, match="bootstrapped"):
        tables.results_table(metrics, synth.optimum_metrics())


def _markdown_rows(text):
    lines = text.strip().splitlines()
    cells = [[c.strip() for c in line.strip().strip("|").split("|")] for line in lines]
    assert all(len(row) == len(cells[0]) for row in cells)      # every row complete
    assert set(lines[1]) <= {"|", "-"}
    return cells[0], cells[2:]


def test_written_tables_csv_and_markdown_agree(tmp_path):
    paths = {name: tmp_path / file for name, file in tables.OUTPUTS.items()}
    written = tables.write_tables(load_config(), _metrics(), synth.optimum_metrics(), paths)
    assert written == {"table_i": tmp_path / "table1_cost_weights.md",
                       "results": tmp_path / "results.md"}
    csv = pd.read_csv(tmp_path / "results.csv")
    header, rows = _markdown_rows((tmp_path / "results.md").read_text())
    assert header[:3] == ["controllers", "time steps", "exit Mach at (30 km, M 8)"]
    assert len(rows) == len(csv) == 5
    for row, (_, line) in zip(rows, csv.iterrows()):
        assert row[0] == line["stage"]
        assert float(row[2]) == pytest.approx(line["exit_mach"], abs=5e-4)
    assert rows[1][4] == f"{csv.loc[1, 'difference']:+.3f}"          # signed difference
    assert rows[-1][3] == "-" and rows[-1][-1] == "100%"                # no paper value
    header, rows = _markdown_rows((tmp_path / "table1_cost_weights.md").read_text())
    assert [r[0] for r in rows] == ["p1", "q1", "r1", "r2"]
    assert rows[1][2] == "1e-05"


def test_tables_command(tmp_path):
    synth.write_results(tmp_path)
    res = tmp_path / "results"
    args = ["tables", "--out-dir", str(tmp_path / "tables"),
            "--optimum", str(res / "offline/optimum.json")]
    for case in synth.CASES:
        args += [f"--{case}", str(res / "online" / case / "metrics.json")]
    assert main(args) == 0
    assert sorted(p.name for p in (tmp_path / "tables").iterdir()) == [
        "results.csv", "results.md", "table1_cost_weights.csv", "table1_cost_weights.md"]
