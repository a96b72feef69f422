"""The benchmark runs and reports its keys (on tiny sizes: this is not a timing test)."""

from __future__ import annotations

import argparse
import json

import numpy as np

from conftest import small_config
from mhd_repro import bench, bench_stages
from mhd_repro.cli import build_parser
from mhd_repro.config import load_config

CONFIG = load_config()


def _args(*argv: str) -> argparse.Namespace:
    return build_parser("bench").parse_args(["bench", *argv])


def test_bench_json_on_tiny_sizes(capsys):
    args = _args("--json", "--batches", "1", "4", "--reference-passes", "2",
                 "--latency-repeats", "3", "--parts", "plant")
    assert bench.run(args) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) >= {"plant", "single_pass_ms", "single_pass_ms_one_thread", "reference", "speedup_single_pass",
                           "speedup_largest_batch", "reference_max_exit_mach_error", "goals",
                           "threads", "plant_kind", "load_average_1min"}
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


def test_smooth_currents_span_the_controller_range():
    currents = bench.smooth_currents(np.random.default_rng(0), 2000, CONFIG)
    assert currents.shape == (2000, CONFIG.channel.groups)
    assert 1.0 < np.percentile(currents, 1) and np.percentile(currents, 99) < 100.0
    # smooth: neighbouring groups differ by far less than the currents themselves
    assert np.median(np.abs(np.diff(currents, axis=1)) / currents[:, 1:]) < 0.2


def test_the_learner_bench_flies_the_same_passes_both_ways():
    # The previous implementation (torch's Function.apply, functional_call, the weight-
    # space LM step, the atmosphere per pass) is put back only inside the block.
    from mhd_repro import portable
    from mhd_repro.online import common, levenberg_marquardt
    shipped = (portable._Elementwise.apply, common.functional,
               levenberg_marquardt.DampedStep, common.Learner.inlet)
    result = bench_stages.learner_benchmark(small_config(**{
        "online.cases.simultaneous.evaluation_steps": 8,
        "online.cases.simultaneous.improvements": 1}))
    assert result["passes"] == 8 and result["same_passes"]
    assert result["seconds"] > 0 and result["previous_seconds"] > 0
    assert (portable._Elementwise.apply, common.functional, levenberg_marquardt.DampedStep,
            common.Learner.inlet) == shipped


def test_the_design_bench_gives_the_same_bits_both_ways(capsys):
    config = small_config(**{"offline.states_per_sensor": 60})
    result = bench_stages.design_benchmark(config, full=True)
    assert result["same_bits"] and result["settings"] == "config"
    assert "same bits: yes" in bench.format_stages({"design": result})
