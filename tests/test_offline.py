"""Off-line design (Ref. 10, spec section 5) and the Q-network initialisation (Eq. 7)."""

import numpy as np
import pytest

from conftest import small_config
from mhd_repro.design import baseline_policy, offline, qinit
from mhd_repro.design.closed_loop import rollout
from mhd_repro.physics.plant import Plant, mach_number


def test_value_of_exit_is_the_exit_cost():
    config = small_config()
    plant = Plant(config, "nominal")
    r = plant.fly([27.0, 30.0, 33.0], [7.2, 8.0, 8.8], np.full((3, 100), 4.0))
    w = r.sensor_states[:, -1]
    v5 = offline.exit_cost(config, w)
    np.testing.assert_allclose(v5, plant.exit_cost(mach_number(w, plant.gamma),
                                                   np.full(3, np.nan)), rtol=1e-12)


def test_uniform_log_alpha_gives_a_nearly_uniform_profile():
    from mhd_repro.design.networks import gaussian_basis
    profile = np.exp(baseline_policy.uniform_log_alpha(25)) @ gaussian_basis(25).T
    assert np.max(np.abs(profile - 1.0)) < 0.05


def test_best_uniform_current_beats_its_neighbours():
    config = small_config()
    plant = Plant(config, "nominal")
    j = baseline_policy.interpolated_uniform_current(plant, np.array([30.0]), np.array([8.0]),
                                                     (2.0, 100.0, 40),
                                                     config.offline.baseline_grid,
                                                     config.envelope)
    costs = [plant.fly(30.0, 8.0, np.full((1, 100), j[0] * f)).cost[0] for f in (0.9, 1.0, 1.1)]
    assert costs[1] < costs[0] and costs[1] < costs[2]


def test_predictors_beat_the_trivial_baseline(small_offline):
    _, _, _, design = small_offline
    # measured: held-out rms 0.07-0.30 of the trivial one (0.39 at worst over seeds 0-2)
    for entry in design.metrics["sweeps"][-1]:
        fit = entry["predictor"]
        assert np.all(np.array(fit["held_out_rms"]) < 0.5 * np.array(fit["trivial_rms"])), entry


def test_design_is_judged_on_the_plant_close_to_its_prediction(small_offline):
    _, _, _, design = small_offline
    # measured: 0.008-0.024 per sensor (0.063 and 0.056 at worst with seeds 1 and 2, so
    # 0.1 stays: the small design's training is chaotic in this)
    for entry in design.metrics["sweeps"][-1]:
        assert abs(entry["predicted_objective"] - entry["plant_objective"]) < 0.1, entry


def test_value_networks_fit_the_achieved_cost_to_go(small_offline):
    config, design_path, _, _ = small_offline
    controllers, values, _ = offline.load_design(config, design_path)
    plant = Plant(config, "nominal")
    inlet = plant.inlet([27.0, 30.0, 33.0], [7.2, 8.0, 8.8])
    r = rollout(plant, controllers, inlet)
    v1 = values[0](inlet)
    # measured: |V* - J| 0.0002, 0.002, 0.049 (0.071 at worst over seeds 0-2)
    np.testing.assert_allclose(v1, r.cost, rtol=0, atol=0.2)


def test_design_is_deterministic_under_the_seed(small_offline):
    config, _, _, design = small_offline
    again = offline.run_design(config)
    for a, b in zip(design.controllers + design.values + design.predictors,
                    again.controllers + again.values + again.predictors):
        sa, sb = a.arrays(), b.arrays()
        assert sorted(sa) == sorted(sb)
        assert all(np.array_equal(sa[k], sb[k]) for k in sa)


def test_q_networks_fit_equation_7(small_offline):
    config, design_path, q_path, _ = small_offline
    controllers, values, _ = offline.load_design(config, design_path)
    q_nets = qinit.load_q_networks(q_path)
    rng = np.random.default_rng(5)
    for i in (0, 3):
        w, z, q = qinit.q_samples(config, controllers, values, rng, i, 100)
        pred = q_nets[i](w, z)
        # measured: rms 0.023 (sensor 1, std of Q 1.20) and 0.027 (sensor 4, std 0.15);
        # 0.060 at worst over seeds 0-2
        assert np.sqrt(np.mean((pred - q) ** 2)) < 0.1


@pytest.mark.fresh_run
def test_design_is_within_0_03_of_the_nominal_optimum_at_every_point(tmp_path_factory):
    """From the session's fresh workflow run: the DP design on the nominal model against the
    direct optimum of its 100 currents. Measured: the design is 0.0017-0.0135 above the
    optimum at every point with this code (0.0018-0.0098 in the results committed before
    the interpolated baseline; 9-point means 0.0048-0.0076 over the sweep's seeds 0-2);
    0.03 is 2.2 times the largest."""
    import workflow_run
    fresh = workflow_run.fresh_run(tmp_path_factory)
    design = fresh.json("results/offline/design_metrics.json")["points"]["nominal"]
    optimum = fresh.json("results/offline/optimum.json")["plants"]["nominal"]["points"]
    gap = np.array(design["cost"]) - np.array([p["cost"] for p in optimum])
    assert np.all(gap >= -1e-6)              # nothing beats the optimum
    assert np.all(gap < 0.03), gap
