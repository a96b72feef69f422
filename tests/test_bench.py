"""The benchmark runs and reports its keys (on tiny sizes: this is not a timing test), and
its torch formulation is what it says: it really runs in place of the kernels, only inside
its block, does the same work and agrees with them."""

from __future__ import annotations

import argparse
import inspect
import json
import subprocess
import sys
from unittest import mock

import numpy as np
import pytest
import torch

from conftest import small_config
from mhd_repro import bench, bench_stages, torch_reference as ref
from mhd_repro.cli import build_parser
from mhd_repro.config import load_config
from mhd_repro.design import closed_loop, fitting, mlp, networks, offline, qinit
from mhd_repro.online import common, levenberg_marquardt
from mhd_repro.physics.plant import Plant

CONFIG = load_config()

TINY = {"offline.states_per_sensor": 60, "offline.fit_iterations": 20,
        "offline.design_iterations": 10, "offline.q_samples_per_sensor": 100,
        "online.cases.simultaneous.evaluation_steps": 12,
        "online.cases.simultaneous.improvements": 1, "online.batch_iterations": 5,
        "online.improvement.candidates": 10}
"""Every part at a size that runs in seconds (12 passes: every sensor gets samples)."""


def _args(*argv: str) -> argparse.Namespace:
    return build_parser("bench").parse_args(["bench", *argv])


def _sets(settings: dict) -> list[str]:
    return [arg for key, value in settings.items() for arg in ("--set", f"{key}={value}")]


def _shipped():
    """What the torch formulation patches, as shipped."""
    return (networks.Network.net, networks.Controller.currents, closed_loop.rollout,
            offline.rollout, qinit.rollout, common.rollout, common.Learner.flight,
            common.MeanQ, levenberg_marquardt.step, levenberg_marquardt.fit,
            fitting.fit_network, qinit.fit_network, offline.design_controller)


@pytest.fixture(scope="module")
def tiny_design(tmp_path_factory):
    """A tiny design and its Q networks (the kernels'): (config, design.npz, q_networks.npz)."""
    config = small_config(**TINY)
    out = tmp_path_factory.mktemp("bench_design")
    offline.save_design(offline.run_design(config), out / "design.npz")
    q_networks, _ = qinit.initialise_q_networks(config, out / "design.npz")
    qinit.save_q_networks(q_networks, out / "q_networks.npz")
    return config, out / "design.npz", out / "q_networks.npz"


def test_bench_json_on_tiny_sizes(capsys):
    args = _args("--json", "--batches", "1", "4", "--reference-passes", "2",
                 "--latency-repeats", "3", "--parts", "plant")
    assert bench.run(args) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) >= {"plant", "single_pass_ms", "single_pass_ms_one_thread", "reference",
                           "speedup_single_pass", "speedup_largest_batch",
                           "reference_max_exit_mach_error", "goals", "threads", "plant_kind",
                           "load_average_1min"}
    assert [row["batch"] for row in result["plant"]] == [1, 4]
    assert all(row["passes_per_s"] > 0 for row in result["plant"])
    assert result["reference"]["passes"] == 2 and result["reference"]["passes_per_s"] > 0
    assert result["reference_max_exit_mach_error"] < 1e-4
    assert result["goals"]["passes_per_s_met"] is None      # batch 10,000 was not timed
    assert isinstance(result["goals"]["single_pass_met"], bool)


def test_bench_table_on_tiny_sizes(capsys):
    assert bench.run(_args("--batches", "2", "--reference-passes", "1",
                           "--latency-repeats", "2", "--parts", "plant")) == 0
    out = capsys.readouterr().out
    assert "passes/s" in out and "latency" in out and "not measured" in out


def test_the_plant_bench_does_not_import_torch():
    code = "import sys, mhd_repro.bench; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"


def test_smooth_currents_span_the_controller_range():
    currents = bench.smooth_currents(np.random.default_rng(0), 2000, CONFIG)
    assert currents.shape == (2000, CONFIG.channel.groups)
    assert 1.0 < np.percentile(currents, 1) and np.percentile(currents, 99) < 100.0
    # smooth: neighbouring groups differ by far less than the currents themselves
    assert np.median(np.abs(np.diff(currents, axis=1)) / currents[:, 1:]) < 0.2


def test_the_torch_rollout_flies_what_the_kernel_flies(tiny_design):
    # Same arguments (a new one of the kernel's must be added to the torch one too) and the
    # same passes to rounding, exploring, with sensor noise and per-pass plants.
    assert (list(inspect.signature(ref.rollout).parameters)
            == list(inspect.signature(closed_loop.rollout).parameters))
    config, design, _ = tiny_design
    controllers, _, _ = offline.load_design(config, design)
    plant = Plant(config, "actual")
    rng = np.random.default_rng(1)
    w = plant.inlet(*config.envelope.sample(rng, 12))
    args = (w, 0, 0.2 * rng.standard_normal((12, 4, 5)),
            np.exp(0.01 * rng.standard_normal((12, 5, 4))),
            plant.beta * rng.uniform(0.9, 1.1, 12), np.where(np.arange(12) < 6, 0.45, 0.55))
    a, b = closed_loop.rollout(plant, controllers, *args), ref.rollout(plant, controllers, *args)
    assert np.array_equal(a.choked, b.choked)
    for name in ("states", "log_alpha", "currents", "utility", "sensed"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=1e-12, atol=1e-12)
    a, b = (closed_loop.rollout(plant, controllers, w, 1, stop=3),
            ref.rollout(plant, controllers, w, 1, stop=3))
    np.testing.assert_allclose(b.utility, a.utility, rtol=1e-12)


def test_the_torch_lm_step_is_the_kernels_step():
    rng = np.random.default_rng(2)
    theta = mlp.init(rng, 9, 20, 1)
    x, y = rng.standard_normal((30, 9)), rng.standard_normal(30)
    jac = ref.closed_form_jacobian(ref.tensor(theta), ref.tensor(x), 20)
    torch.testing.assert_close(jac, ref.jacobian(ref.tensor(theta), ref.tensor(x), 20),
                               rtol=0, atol=1e-14)
    new, accepted, mu = ref.lm_iteration(ref.tensor(theta), ref.tensor(x), ref.tensor(y), 20,
                                         1.0, 1e-2, 1e10, 8)
    damping = levenberg_marquardt.Damping(mu=1.0)
    kernel = theta.copy()
    assert levenberg_marquardt.step(kernel, x, y, 20, damping) == accepted
    assert damping.mu == mu
    np.testing.assert_allclose(new.numpy(), kernel, rtol=0, atol=1e-10)


def test_the_learner_bench_runs_both_formulations(tiny_design, capsys):
    config, design, q_networks = tiny_design
    shipped = _shipped()
    assert bench.run(_args("--parts", "learner", "--repeats", "1", "--json", "--design",
                           str(design), "--q-networks", str(q_networks), *_sets(TINY))) == 0
    assert _shipped() == shipped                   # the torch formulation left as it came
    r = json.loads(capsys.readouterr().out)["learner"]
    assert r["passes"] == 12 and r["same_work"] and r["same_flight"]
    assert r["work"]["torch"]["lm_steps"] > 0 and r["work"]["torch"]["improvements"] == 4
    # torch really flew (each pass one rollout, plus the checks), stepped and improved
    assert r["torch_calls"]["rollout"] >= 12 and r["torch_calls"]["lm_step"] == r["work"][
        "torch"]["lm_steps"] and r["torch_calls"]["mean_q"] == 4
    assert not r["torch_calls_in_numba_runs"]
    assert r["agree"] and r["final_mean_cost_difference"] <= bench_stages.LEARNER_TOLERANCE
    assert r["seconds"]["numba"][0] > 0 and r["seconds"]["torch"][0] > 0 and r["ratio"] > 0
    text = bench.format_stages({"learner": r})
    assert "numba" in text and "torch" in text and "torch / numba: x" in text
    assert "agree" in text and "passes/s" in text


def test_the_qinit_and_design_benches_run_both_formulations(tiny_design):
    config, design, _ = tiny_design
    shipped = _shipped()
    parts = bench_stages.run_parts(config, ["qinit", "design"], design, full_design=True,
                                   full_qinit=True, repeats=1)
    assert _shipped() == shipped
    q, d = parts["qinit"], parts["design"]
    assert q["settings"] == "config" and q["work"]["numba"]["samples"] == [100] * 4
    assert q["torch_calls"]["fit_network"] == 4 and d["torch_calls"]["design_controller"] == 4
    for r in (q, d):
        assert r["same_work"] and r["lockstep"]["agree"] and r["agree"]
        assert r["work"]["torch"]["lbfgs_runs"] == r["work"]["numba"]["lbfgs_runs"] > 0
        assert not r["torch_calls_in_numba_runs"] and all(r["rounds_reproduce"].values())
    text = bench.format_stages(parts)
    assert text.count("torch / numba: x") == 2 and "lockstep probe" in text
    assert "DISAGREE" not in text and "DIFFERENT" not in text


def test_the_lockstep_probe_tells_other_work(tiny_design):
    # A torch fit one iteration short of the kernels' is caught: the probe can fail.
    config, design, _ = tiny_design
    controllers, _, _ = offline.load_design(config, design)
    w = Plant(config, "nominal").inlet(*config.envelope.sample(np.random.default_rng(3), 200))
    controller = controllers[0]
    first = (controller, controller.inputs(w), controller.log_alpha(w) + 0.1)
    assert bench_stages.lockstep(first)["agree"]
    stock = ref.lbfgs
    with mock.patch.object(ref, "lbfgs", lambda loss, theta, n: stock(loss, theta, n - 1)):
        assert not bench_stages.lockstep(first)["agree"]


def test_without_a_design_the_bench_makes_one(tiny_design):
    config = tiny_design[0]
    small = {"states_per_sensor": 40, "fit_iterations": 10, "design_iterations": 5,
             "q_samples_per_sensor": 60}
    with (mock.patch.dict(bench_stages.SYNTHETIC_DESIGN, small),
          mock.patch.dict(bench_stages.SMALL_QINIT, {"q_samples_per_sensor": 60})):
        r = bench_stages.run_parts(config, ["qinit"], repeats=1)["qinit"]
    assert r["synthetic_design"] and r["work"]["numba"]["samples"] == [60] * 4
    assert r["agree"] and "a small design made for the bench" in bench.format_stages({"qinit": r})


def test_the_learner_bench_needs_q_networks_with_a_design(tiny_design):
    config, design, _ = tiny_design
    with pytest.raises(ValueError, match="q-networks"):
        bench_stages.run_parts(config, ["learner"], design)
