"""The plant validation stage on a tiny grid, and the spec's power-budget anchor."""

from __future__ import annotations

import copy
import json

import matplotlib.image
import numpy as np
import pytest
import yaml

from mhd_repro.physics import validation
from mhd_repro.cli import build_parser, main
from mhd_repro.config import DEFAULT_CONFIG, load_config
from mhd_repro.physics.plant import Plant
from mhd_repro.plots import plant as plant_figure

CONFIG = load_config()
TIMING_KEYS = {"seconds", "wall_time_s", "plant_passes_per_s", "reference_passes_per_s",
               "speedup"}


def all_keys(data):
    """Every key of a nested JSON object."""
    if isinstance(data, dict):
        for key, value in data.items():
            yield key
            yield from all_keys(value)
    elif isinstance(data, list):
        for value in data:
            yield from all_keys(value)


def test_power_budget_matches_the_spec_anchor():
    # Spec section 1 (after Macheret, Shneider and Miles): at 30 km, M 8, 11 A/m^2 this model
    # extracts about 2.1 MW for 0.165 MW of beam power at 2.78 kg/s. Measured: 2.1231 MW
    # from the energy balance, 2.1124 MW by the trapezoidal rule on the 3 cm profile (which
    # cuts the n_e rise in the first group), 0.165000 MW, 2.7772 kg/s.
    budget = validation.power_budget(Plant(CONFIG, "nominal"), 30.0, 8.0, 11.0)
    assert budget["mass_flow_kg_s"] == pytest.approx(2.78, abs=0.01)
    assert budget["beam_power_W"] == pytest.approx(0.165e6, rel=1e-12)
    assert budget["electrical_power_W"] == pytest.approx(2.1e6, abs=0.05e6)
    assert budget["electrical_power_trapezoid_W"] == pytest.approx(
        budget["electrical_power_W"], rel=1e-2)


def test_random_profiles_are_seeded_and_in_range():
    a = validation.random_profiles(np.random.default_rng(3), 4, 100)
    b = validation.random_profiles(np.random.default_rng(3), 4, 100)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (4, 100) and a.min() >= 1.0 and a.max() <= 100.0
    # log-uniform: the median of log j sits near the middle of [log 1, log 100]
    assert np.median(np.log(a)) == pytest.approx(np.log(10.0), abs=0.3)


def _tiny_config(tmp_path, **integrator):
    raw = copy.deepcopy(yaml.safe_load(DEFAULT_CONFIG.read_text()))
    raw["validation"].update({"grid_altitude_km": [30.0], "grid_mach": [8.0],
                              "currents": [0.0, 11.0, 500.0], "random_profiles": 1})
    raw["integrator"].update(integrator)
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _run_stage(config_path, tmp_path, monkeypatch) -> int:
    # Two refinement levels against LSODA keep this to seconds; the stage's own defaults
    # (5 levels, Radau) are what the workflow runs.
    monkeypatch.setattr(validation, "CONVERGENCE_LEVELS", 2)
    monkeypatch.setattr(validation, "CONVERGENCE_REFERENCE", {"method": "LSODA", "rtol": 1e-10})
    args = build_parser("validate").parse_args(["validate", "--config", str(config_path),
                              "--json-out", str(tmp_path / "plant" / "validation.json"),
                              "--figure-data", str(tmp_path / "plant" / "validation_figure.json")])
    return validation.run(args)


def test_stage_fails_when_the_integrator_is_too_coarse(tmp_path, monkeypatch):
    # Steps of 2.5 relaxation lengths sit near RK4's stability limit (|h lambda| < 2.78).
    # Measured on the tiny grid (30 km, M 8): nominal |dM| 2.5e-5 but |dx_choke| 1.8e-2 m,
    # actual |dM| 2.4e-2. Both plants must fail, each on its own criterion.
    config_path = _tiny_config(tmp_path, relaxation_fraction=2.5, transient_fraction=2.5)
    assert _run_stage(config_path, tmp_path, monkeypatch) == 1
    metrics = json.loads((tmp_path / "plant" / "validation.json").read_text())
    assert metrics["within_tolerance"] is False
    assert metrics["plants"]["nominal"]["within_tolerance"] is False
    assert metrics["plants"]["nominal"]["x_choke_max_abs_error"] > metrics["x_choke_tolerance_m"]
    assert metrics["plants"]["actual"]["exit_mach_max_abs_error"] > metrics["mach_tolerance"]


def test_stage_runs_on_a_tiny_grid(tmp_path, monkeypatch):
    json_out = tmp_path / "plant" / "validation.json"
    figure_data = tmp_path / "plant" / "validation_figure.json"
    assert _run_stage(_tiny_config(tmp_path), tmp_path, monkeypatch) == 0

    metrics = json.loads(json_out.read_text())
    assert metrics["cases_per_plant"] == 4
    assert metrics["within_tolerance"] is True and metrics["choke_disagreements"] == 0
    for kind in Plant.KINDS:
        plant = metrics["plants"][kind]
        for key in ("exit_mach_max_abs_error", "exit_mach_mean_abs_error", "cost_max_abs_error",
                    "cost_mean_abs_error", "x_choke_max_abs_error", "choke_disagreements",
                    "mass_flux_max_rel_deviation", "energy_max_rel_residual"):
            assert np.isfinite(plant[key]), key
        assert plant["choked_cases"] >= 1           # 500 A/m^2 chokes
        assert plant["exit_mach_max_abs_error"] <= metrics["mach_tolerance"]
    assert set(metrics["power_budget"]) >= {"mass_flow_kg_s", "beam_power_W",
                                            "electrical_power_W"}
    convergence = metrics["convergence"]
    assert len(convergence["cases"]) == 2 and np.isfinite(convergence["order"])
    for study in convergence["cases"].values():
        assert len(study["exit_mach_error"]) == 2
        assert study["mean_step_m"][1] < study["mean_step_m"][0]
    # A committed result carries no wall time or speed: a rerun must leave git clean.
    assert not TIMING_KEYS & set(all_keys(metrics))

    # The stage saves its figure's data (standard JSON: NaN as null); the figure is drawn
    # from it by its own command.
    data = json.loads(figure_data.read_text(), parse_constant=pytest.fail)
    assert data["convergence"] == metrics["convergence"]
    assert data["tolerance"] == metrics["mach_tolerance"]
    assert set(data["scatter"]) == set(Plant.KINDS)
    _assert_the_figure_shows(figure_data)
    figure = tmp_path / "figures" / "plant_validation.png"
    assert main(["plot-plant", "--data", str(figure_data), "--out", str(figure)]) == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    height, width = matplotlib.image.imread(figure).shape[:2]
    assert width > 1000 and height > 600


def _assert_the_figure_shows(path):
    """Each panel of the validation figure draws the saved numbers, point for point."""
    data = plant_figure.read_figure_data(path)
    fig = plant_figure.validation_figure(data)
    axes = fig.axes
    profiles = data["profiles"]
    for ax, key in zip(axes[:4], ["profile_mach", "pressure", "electron_density",
                                  "conductivity"]):
        lines = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == len(profiles["x"])]
        assert len(lines) == len(profiles["mach"])
        for b, line in enumerate(lines):
            np.testing.assert_array_equal(line.get_xdata(), profiles["x"])
            np.testing.assert_array_equal(line.get_ydata(), profiles[key][b])
    choked = np.isfinite(profiles["x_choke"])
    chokes = [ln for ln in axes[0].get_lines() if ln.get_marker() == "x"]
    np.testing.assert_array_equal(chokes[0].get_xdata(), profiles["x_choke"][choked])
    curves = [ln for ln in axes[4].get_lines() if ln.get_marker() in ("o", "s")]
    for line, study in zip(curves, data["convergence"]["cases"].values()):
        np.testing.assert_array_equal(line.get_xdata(), study["mean_step_m"] * 1e3)
        np.testing.assert_array_equal(line.get_ydata(), np.maximum(
            study["exit_mach_error"], plant_figure.ERROR_FLOOR))
    drawn = np.vstack([c.get_offsets() for c in axes[5].collections])
    saved = np.vstack([np.column_stack([s["mean_current"], np.maximum(
        s["error"], plant_figure.ERROR_FLOOR)]) for s in data["scatter"].values()])
    assert len(drawn) == len(saved)
    assert sorted(map(tuple, drawn)) == sorted(map(tuple, saved))
    tolerance = [ln for ln in axes[5].get_lines() if set(ln.get_ydata()) == {data["tolerance"]}]
    assert len(tolerance) == 1


def test_figure_data_round_trips_exactly(tmp_path):
    data = {"a": np.array([[1.0, np.nan], [0.1 + 0.2, -2.5e-300]]), "flags": np.array([True, False]),
            "n": np.float64(3.0), "nested": {"list": [1e-17, 2.0]}, "name": "x"}
    path = tmp_path / "data.json"
    path.write_text(json.dumps(validation.plain(data), allow_nan=False))
    back = plant_figure.read_figure_data(path)
    np.testing.assert_array_equal(back["a"], data["a"])     # NaN where NaN, every bit else
    assert back["flags"].dtype == bool and back["flags"].tolist() == [True, False]
    assert back["n"] == 3.0 and back["name"] == "x"
    np.testing.assert_array_equal(back["nested"]["list"], [1e-17, 2.0])


def test_reference_passes_in_worker_processes_equal_the_serial_ones(monkeypatch):
    # The rule gives the stage two threads and so two spawned processes for the solve_ivp
    # passes: each pass must come back with the bits it has when run in this process, in
    # the cases' order.
    rng = np.random.default_rng(3)
    cases = validation.validation_cases(CONFIG, rng)
    cases = {key: value[:5] for key, value in cases.items()}
    plant = Plant(CONFIG, "nominal")
    monkeypatch.setenv("NUMBA_NUM_THREADS", "1")
    assert validation.workers() == 1
    serial = validation.compare_with_reference(plant, cases)["reference"]
    monkeypatch.setenv("NUMBA_NUM_THREADS", "2")
    assert validation.workers() == 2
    with validation.reference_map(validation.workers()) as mapper:
        assert mapper is not map
        pooled = validation.compare_with_reference(plant, cases, mapper)["reference"]
    for key in validation.REFERENCE_KEYS:
        np.testing.assert_array_equal(pooled[key], serial[key], err_msg=key)
