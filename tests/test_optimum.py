"""The true-optimum reference: 100 beam currents optimised directly (L-BFGS-B, adjoint)."""

import copy

import numpy as np
import pytest
import yaml

from mhd_repro.config import from_mapping, load_config
from mhd_repro.physics.gradient import CostGradientKernel
from mhd_repro.cli import build_parser
from mhd_repro.design.optimum import (best_of_uniform_scan, load_optimum,
                               optimise_pass, reference_check, run)
from mhd_repro.physics.plant import Plant


@pytest.fixture(scope="module")
def config():
    return load_config()


def _with(config, **changes):
    raw = copy.deepcopy(config.raw)
    for key, value in changes.items():
        section, name = key.split("__")
        raw[section][name] = value
    return from_mapping(raw)


def test_optimiser_beats_the_best_uniform_current_within_bounds(config):
    # At (30 km, M 8) the nominal optimum ramps from ~10 to ~15.6 A/m^2; with the upper
    # bound at 13 A/m^2 the bound must hold, bind somewhere, and the cost still drop
    # below the best uniform current's. KKT: a group held at the upper bound wants more.
    plant = Plant(_with(config, limits__current_max=13.0))
    inlet = plant.inlet(30.0, 8.0)[0]
    uniform, uniform_cost = best_of_uniform_scan(plant, inlet)
    result = optimise_pass(plant, inlet)
    assert result.start_current == uniform[0]
    assert result.cost < uniform_cost[0] - 1e-4
    assert np.all(result.currents >= 0.0) and np.all(result.currents <= 13.0)
    at_max = result.currents == 13.0
    assert at_max.any() and not at_max.all()
    grad = CostGradientKernel(plant).single(inlet, result.currents)[1]
    assert np.all(grad[at_max] < 0.0)
    assert result.projected_gradient < 1e-6
    assert not result.choked


@pytest.mark.parametrize("kind", Plant.KINDS)
def test_optimum_passes_the_reference_recheck(config, kind):
    # 33 km, M 8.8 is where the optimum's currents are lowest and the plant's error vs
    # solve_ivp the largest of the 9 points; the spec asks 1e-4 in exit Mach.
    plant = Plant(config, kind)
    inlet = plant.inlet(33.0, 8.8)[0]
    result = optimise_pass(plant, inlet)
    check = reference_check(plant, inlet, result.currents)
    assert check["exit_mach_error"] < 1e-4
    assert check["cost_error"] < 1e-4
    assert not check["choked"]
    # p1 pulls the exit Mach to M_e = 1.5; the energy term pulls it a little below
    assert abs(result.exit_mach - config.cost.exit_mach_target) < 0.1


def test_a_choking_start_is_left(config):
    # Uniform 30 A/m^2 chokes at 2.25 m (J = +3.5); the optimiser must come off the
    # penalty and reach the same optimum as from the scan start.
    plant = Plant(config)
    inlet = plant.inlet(30.0, 8.0)[0]
    choking = optimise_pass(plant, inlet, np.full(100, 30.0))
    scanned = optimise_pass(plant, inlet)
    assert choking.start_cost > 3.0
    assert not choking.choked
    assert choking.cost == pytest.approx(scanned.cost, abs=1e-8)


def test_same_inputs_same_optimum(config):
    plant = Plant(config, "actual")
    inlet = plant.inlet(27.0, 7.2)[0]
    a = optimise_pass(plant, inlet)
    b = optimise_pass(plant, inlet)
    np.testing.assert_array_equal(a.currents, b.currents)
    assert a.cost == b.cost and a.iterations == b.iterations


def test_command_writes_what_load_optimum_reads(config, tmp_path):
    # One verification point keeps this a unit test; the shape of the outputs is the
    # same as for the 9 of Eq. 20.
    raw = copy.deepcopy(config.raw)
    raw["verification"]["altitude_km"] = [30.0]
    raw["verification"]["mach"] = [8.0]
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(raw))
    parser = build_parser("optimum")       # the stage's options and the CLI's common ones
    assert run(parser.parse_args(["optimum", "--config", str(path), "--out-dir",
                                  str(tmp_path)])) == 0
    saved = load_optimum(tmp_path)
    assert list(saved.currents) == ["plant", "altitude_km", "mach", "group", "current"]
    assert all(len(column) == 2 * config.channel.groups for column in saved.currents.values())
    # Every number of optimum.json re-derived from the currents in the CSV: flown on the
    # plant, re-integrated with the solve_ivp reference, and averaged.
    inlet = Plant(config).inlet(30.0, 8.0)
    for kind in Plant.KINDS:
        plant = Plant(config, kind)
        entry = saved.point(kind, 30.0, 8.0)
        currents = saved.profile(kind, 30.0, 8.0)
        assert entry["current_min"] == currents.min() and entry["current_max"] == currents.max()
        flown = plant.fly(30.0, 8.0, currents)
        assert flown.cost[0] == pytest.approx(entry["cost"], abs=1e-12)
        assert flown.exit_mach[0] == pytest.approx(entry["exit_mach"], abs=1e-12)
        assert entry["choked"] is bool(flown.choked[0]) is False and entry["x_choke"] is None
        assert saved.metrics["plants"][kind]["mean_cost"] == pytest.approx(flown.cost[0],
                                                                           abs=1e-12)
        ref = reference_check(plant, inlet[0], currents)
        assert entry["reference"] == pytest.approx(ref, abs=1e-12)
        assert entry["reference"]["exit_mach_error"] < 1e-4
        assert abs(entry["restart"]["cost_difference"]) < 1e-6
        profile = saved.metrics["report_point"]["profiles"][kind]
        assert profile["current"] == currents.tolist()
        np.testing.assert_allclose(profile["mach"], plant.profile(30.0, 8.0, currents)["mach"],
                                   rtol=1e-12)
    # the nominal optimum on the actual plant exits higher: less n_e, less extraction
    nominal = saved.profile("nominal", 30.0, 8.0)
    on_actual = saved.metrics["nominal_optimum_on_actual"]["points"][0]
    flown = Plant(config, "actual").fly(30.0, 8.0, nominal)
    assert on_actual["cost"] == pytest.approx(flown.cost[0], abs=1e-12)
    assert on_actual["exit_mach"] == pytest.approx(flown.exit_mach[0], abs=1e-12)
    assert on_actual["exit_mach"] > saved.point("nominal", 30.0, 8.0)["exit_mach"] + 0.1
    assert saved.metrics["report_point"]["profiles"]["nominal_on_actual"]["current"] == \
        nominal.tolist()
