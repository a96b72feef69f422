"""End-to-end regression: the whole workflow, run afresh on a copy of the working tree with
the shipped config (``workflow_run.py``), pins the pipeline's key metrics with
pytest-regressions and reproduces the committed ``results/`` (every committed file byte
for byte is ``test_rerun.py``'s check: a clean ``git status`` of the copy).

Everything is compared exactly (atol 0, rtol 0; the default ``isclose`` would be rtol
1e-5): the arithmetic is portable (``numerics.py``), so the same code and package versions
give the same bits on any x86-64 Linux CPU with AVX2, with or without AVX-512
(``test_portability.py`` runs every stage of a shrunken chain under an emulated Haswell). The design and the
on-line cases train tiny networks whose accept/reject decisions turn a last-bit change
into a different result, so anything looser would only hide such a change; how much one
run tells is the seed statistics' business (the ``seeds`` group, and ``test_paper.py``).

Regenerate the pinned files only on purpose (a change of the method or of its
arithmetic), with ``python -m pytest tests/test_regression.py --force-regen``, and say
why in the commit.
"""

import io
import json

import numpy as np
import pandas as pd
import pytest
import workflow_run

pytestmark = pytest.mark.fresh_run

CASES = ("simultaneous", "sequential", "bootstrapped")
EXACT = {"atol": 0.0, "rtol": 0.0}
STATISTICS = ["seeds", "mean", "sd", "min", "max", "main_seed", "pi_low", "pi_high"]
"""Columns of results/tables/seeds.csv pinned per (seed set, stage, measure): the
development seeds, the held-out ones and all."""
BASELINES = ["seeds", "mean", "sd", "min", "max", "median"]
"""Columns of results/tables/baselines.csv pinned per (seed set, method, metric)."""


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
    out = {"optimum": {}, "mach": {}, "cost": {}, "gap": {}, "seeds": {}, "baselines": {},
           "improvement_step": {}}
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
    seeds = pd.read_csv(io.StringIO(read("results/tables/seeds.csv")))
    for row in seeds.itertuples():
        out["seeds"][f"{row.set}_{row.stage}_{row.measure}"] = [getattr(row, c)
                                                                for c in STATISTICS]
    baselines = pd.read_csv(io.StringIO(read("results/tables/baselines.csv")))
    for row in baselines.itertuples():
        out["baselines"][f"{row.set}_{row.method}_{row.metric}"] = [getattr(row, c)
                                                                    for c in BASELINES]
    step = pd.read_csv(io.StringIO(read("results/tables/improvement_step.csv")))
    for row in step.itertuples():
        out["improvement_step"][f"{row.set}_{row.method}_{row.metric}"] = [
            getattr(row, c) for c in BASELINES]
    return {group: {name: np.asarray(v, float) for name, v in values.items()}
            for group, values in out.items()}


GROUPS = ("optimum", "mach", "cost", "gap", "seeds", "baselines", "improvement_step")


@pytest.mark.parametrize("group", GROUPS)
def test_pipeline_metrics_are_pinned(fresh, num_regression, group):
    num_regression.check(key_metrics(fresh.read)[group], basename=f"metrics_{group}",
                         default_tolerance=EXACT)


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
    for group in GROUPS:
        assert set(committed[group]) == set(fresh_metrics[group]), group
        off = {name: (committed[group][name].tolist(), value.tolist())
               for name, value in fresh_metrics[group].items()
               if not np.array_equal(value, committed[group][name], equal_nan=True)}
        assert not off, f"{group}: committed vs fresh {off}"


@pytest.mark.parametrize("table", ["results", "table1_cost_weights", "seeds", "paper_check",
                                   "baselines", "baselines_ranking", "claims",
                                   "improvement_step"])
def test_fresh_tables_match_the_committed_ones(fresh, table):
    text = fresh.committed(f"results/tables/{table}.csv")
    if text is None:
        pytest.skip("results/tables are not committed yet")
    committed = pd.read_csv(io.StringIO(text))
    new = pd.read_csv(io.StringIO(fresh.read(f"results/tables/{table}.csv")))
    pd.testing.assert_frame_equal(new, committed, check_exact=True)


def test_every_figure_and_table_is_built(fresh):
    for name in ["fig4_case1_q", "fig5_case1_profiles", "fig6_case2_q", "fig7_case2_profiles",
                 "fig8_case3_q", "fig9_case3_profiles", "offline_design", "plant_validation",
                 "learning_curves", "baselines", "improvement_step"]:
        assert (fresh.root / "figures" / f"{name}.png").stat().st_size > 20_000, name
    for name in ["results", "table1_cost_weights", "seeds", "paper_check", "baselines",
                 "claims", "improvement_step"]:
        for ext in ("csv", "md"):
            assert (fresh.root / "results" / "tables" / f"{name}.{ext}").exists()


# --- the model-error map (`snakemake model_errors`, outside the fresh run) --------------
FAMILY_PINS = [(family, method) for family in ("sensor_noise", "recombination_drift",
                                               "load_disturbance")
               for method in ("simultaneous", "model_based")]
"""One real instance per family and kind of stage, rerun in the fresh copy after `all`
and `baselines` and compared with the committed run byte for byte (the whole map is 240
runs and five SAC runs, about 17 minutes: `snakemake model_errors`, outside the suite)."""


def test_each_model_error_family_reruns_to_its_committed_runs(fresh):
    paths = [f"results/model_errors/{family}/seed0/{method}/metrics.json"
             for family, method in FAMILY_PINS]
    if fresh.committed(paths[0]) is None:
        pytest.skip("results/model_errors are not committed yet")
    workflow_run.snakemake(fresh.root, "-c2", *paths, "--forcerun", "model_error_online",
                           "model_error_baseline")
    for path in paths:
        for name in ("metrics.json", "flight_log.csv"):
            file = path.replace("metrics.json", name)
            assert fresh.read(file) == fresh.committed(file), file
