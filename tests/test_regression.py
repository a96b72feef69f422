"""End-to-end regression: the whole workflow, run afresh in a clean clone on the shipped
config (``workflow_run.py``), pins the pipeline's key metrics with pytest-regressions and
reproduces the committed ``results/``.

Tolerances are explicit and per quantity (the default ``isclose`` would be rtol 1e-5):

- The optimum is a converged bounded L-BFGS-B (projected gradient ~1e-8) on a deterministic
  plant: 1e-5 on its exit Mach and cost is far above round-off and far below anything
  that matters.
- The design and the on-line cases train tiny networks (L-BFGS, Levenberg-Marquardt,
  accept/reject steps): same seed, same machine gives the same numbers, but the last bits
  of a BLAS or instruction set can tip an accept/reject decision. Exit Mach to 1e-3 and
  the 9-point mean cost J (about -6) to 1e-2 catch every real change of the method (the
  paper check allows 0.05 in exit Mach) while allowing last-bit noise to settle; the
  gap closed, (J_before - J_after)/(J_before - J_opt) with a denominator of about 0.4-0.5,
  gets 0.03 accordingly.

Regenerate the pinned files only on purpose (a change of the method), with
``python -m pytest tests/test_regression.py --force-regen``, and say why in the commit.
"""

import io
import json

import numpy as np
import pandas as pd
import pytest
import workflow_run

CASES = ("simultaneous", "sequential", "bootstrapped")
MACH_ATOL = 1e-3
COST_ATOL = 1e-2
GAP_ATOL = 0.03
OPTIMUM_ATOL = 1e-5


@pytest.fixture(scope="session")
def fresh(tmp_path_factory):
    return workflow_run.fresh_run(tmp_path_factory)


def _report_index(points: dict, report: dict) -> int:
    hits = [k for k, (a, m) in enumerate(zip(points["altitude_km"], points["mach"]))
            if a == report["altitude_km"] and m == report["mach"]]
    assert len(hits) == 1
    return hits[0]


def key_metrics(read) -> dict[str, dict[str, np.ndarray]]:
    """The pinned quantities, grouped by tolerance: ``{group: {name: 1-d array}}``.

    Arrays over the 9 verification points of Eq. 20 (in the stages' order) or over the
    improvements; scalars as length-1 arrays. ``read(path) -> str`` gives a results file
    (fresh or committed).
    """
    optimum = json.loads(read("results/offline/optimum.json"))
    design = json.loads(read("results/offline/design_metrics.json"))
    out = {"optimum": {}, "mach": {}, "cost": {}, "gap": {}}
    for kind in ("nominal", "actual"):
        plant = optimum["plants"][kind]
        out["optimum"][f"optimum_{kind}_exit_mach"] = [p["exit_mach"] for p in plant["points"]]
        out["optimum"][f"optimum_{kind}_cost"] = [p["cost"] for p in plant["points"]]
        out["mach"][f"design_{kind}_exit_mach"] = design["points"][kind]["exit_mach"]
        out["cost"][f"design_{kind}_cost"] = design["points"][kind]["cost"]
    out["optimum"]["nominal_optimum_on_actual_cost"] = [
        p["cost"] for p in optimum["nominal_optimum_on_actual"]["points"]]
    for case in CASES:
        m = json.loads(read(f"results/online/{case}/metrics.json"))
        out["mach"][f"{case}_report_exit_mach_before_after"] = [
            m["before"]["report_exit_mach"], m["after"]["report_exit_mach"]]
        out["mach"][f"{case}_after_exit_mach"] = m["after"]["exit_mach"]
        out["mach"][f"{case}_report_exit_mach_per_improvement"] = [
            imp["report_exit_mach"] for imp in m["improvements"]]
        out["cost"][f"{case}_mean_cost_before_after"] = [m["before"]["mean_cost"],
                                                         m["after"]["mean_cost"]]
        out["cost"][f"{case}_mean_cost_per_improvement"] = [
            imp["mean_cost"] for imp in m["improvements"]]
        out["gap"][f"{case}_gap_closed"] = [m["gap_closed"]]
    return {group: {name: np.asarray(v, float) for name, v in values.items()}
            for group, values in out.items()}


TOLERANCE = {"optimum": OPTIMUM_ATOL, "mach": MACH_ATOL, "cost": COST_ATOL, "gap": GAP_ATOL}


@pytest.mark.parametrize("group", list(TOLERANCE))
def test_pipeline_metrics_are_pinned(fresh, num_regression, group):
    num_regression.check(key_metrics(fresh.read)[group], basename=f"metrics_{group}",
                         default_tolerance={"atol": TOLERANCE[group], "rtol": 0.0})


def test_pipeline_structure_is_pinned(fresh, data_regression):
    # Schedules, improvement order, counts: exact by nature.
    data = {}
    for case in CASES:
        m = fresh.json(f"results/online/{case}/metrics.json")
        verification = pd.read_csv(io.StringIO(fresh.read(f"results/online/{case}/"
                                                          "verification.csv")))
        data[case] = {
            "steps": m["steps"], "seed": m["seed"],
            "improvements": [{"step": imp["step"],
                              "sensors": sorted(u["sensor"] for u in imp["updates"])}
                             for imp in m["improvements"]],
            "verification_steps": sorted(int(s) for s in verification.step.unique()),
            "flight_log_rows": len(pd.read_csv(io.StringIO(
                fresh.read(f"results/online/{case}/flight_log.csv")))),
            "before_choked_points": int(sum(np.asarray(m["before"]["exit_mach"]) <= 1.05)),
            "after_choked_points": int(sum(np.asarray(m["after"]["exit_mach"]) <= 1.05)),
        }
    data_regression.check(data, basename="structure")


@pytest.mark.parametrize("case", CASES)
def test_actual_average_q_changes_only_at_improvements(fresh, case):
    # The verification passes are deterministic, so between two improvements the actual
    # average Q (Eq. 19) cannot move: the Q figures draw it flat on this ground.
    m = fresh.json(f"results/online/{case}/metrics.json")
    v = pd.read_csv(io.StringIO(fresh.read(f"results/online/{case}/verification.csv")))
    breaks = np.array([imp["step"] for imp in m["improvements"]])
    v["policy"] = np.searchsorted(breaks, v.step.to_numpy(), side="right")
    spread = v.groupby(["sensor", "policy"]).actual_q.agg(lambda q: q.max() - q.min())
    assert spread.max() < 1e-9, spread[spread >= 1e-9]
    # ... and the stage's own numbers agree with each other
    final = v[v.step == m["steps"]]
    assert final[final.sensor == 1].actual_q.item() == pytest.approx(m["after"]["mean_cost"],
                                                                     abs=1e-9)


def test_cases_start_from_the_design_on_the_actual_plant(fresh):
    design = fresh.json("results/offline/design_metrics.json")
    k = _report_index(design["points"], design["report_point"])
    for case in CASES:
        before = fresh.json(f"results/online/{case}/metrics.json")["before"]
        assert before["report_exit_mach"] == pytest.approx(
            design["points"]["actual"]["exit_mach"][k], abs=1e-9)
        assert before["mean_cost"] == pytest.approx(design["points"]["actual"]["mean_cost"],
                                                    abs=1e-9)


def test_fresh_run_reproduces_the_committed_results(fresh):
    if fresh.committed("results/online/simultaneous/metrics.json") is None:
        pytest.skip("results/ are not committed yet")
    fresh_metrics = key_metrics(fresh.read)
    committed = key_metrics(fresh.committed)
    for group, tolerance in TOLERANCE.items():
        assert set(committed[group]) == set(fresh_metrics[group]), group
        off = {name: (committed[group][name].tolist(), value.tolist())
               for name, value in fresh_metrics[group].items()
               if value.shape != committed[group][name].shape
               or not np.all(np.abs(value - committed[group][name]) <= tolerance)}
        assert not off, f"{group} (atol {tolerance}): committed vs fresh {off}"


@pytest.mark.parametrize("table", ["results", "table1_cost_weights"])
def test_fresh_tables_match_the_committed_ones(fresh, table):
    text = fresh.committed(f"results/tables/{table}.csv")
    if text is None:
        pytest.skip("results/tables are not committed yet")
    committed = pd.read_csv(io.StringIO(text))
    new = pd.read_csv(io.StringIO(fresh.read(f"results/tables/{table}.csv")))
    assert list(new.columns) == list(committed.columns)
    assert len(new) == len(committed)
    atol = {"exit_mach": MACH_ATOL, "difference": MACH_ATOL, "exit_mach_min": MACH_ATOL,
            "exit_mach_max": MACH_ATOL, "mean_cost": COST_ATOL, "gap_closed": GAP_ATOL}
    for column in new.columns:
        if column in atol:
            np.testing.assert_allclose(new[column], committed[column], rtol=0,
                                       atol=atol[column], err_msg=column)
        else:          # labels, steps, the paper's values, the weights: exact
            pd.testing.assert_series_equal(new[column], committed[column])


def test_every_figure_and_table_is_built(fresh):
    for name in ["fig4_case1_q", "fig5_case1_profiles", "fig6_case2_q", "fig7_case2_profiles",
                 "fig8_case3_q", "fig9_case3_profiles", "offline_design", "plant_validation"]:
        assert (fresh.root / "figures" / f"{name}.png").stat().st_size > 20_000, name
    for name in ["results", "table1_cost_weights"]:
        for ext in ("csv", "md"):
            assert (fresh.root / "results" / "tables" / f"{name}.{ext}").exists()
