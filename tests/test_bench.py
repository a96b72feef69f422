"""The benchmark runs and reports its keys (on tiny sizes: this is not a timing test)."""

from __future__ import annotations

import argparse
import json

import numpy as np

from mhd_repro import bench
from mhd_repro.cli import build_parser
from mhd_repro.config import load_config

CONFIG = load_config()


def _args(*argv: str) -> argparse.Namespace:
    return build_parser("bench").parse_args(["bench", *argv])


def test_bench_json_on_tiny_sizes(capsys):
    args = _args("--json", "--batches", "1", "4", "--reference-passes", "2",
                 "--latency-repeats", "3")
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
                           "--latency-repeats", "2")) == 0
    out = capsys.readouterr().out
    assert "passes/s" in out and "latency" in out and "not measured" in out


def test_smooth_currents_span_the_controller_range():
    currents = bench.smooth_currents(np.random.default_rng(0), 2000, CONFIG)
    assert currents.shape == (2000, CONFIG.channel.groups)
    assert 1.0 < np.percentile(currents, 1) and np.percentile(currents, 99) < 100.0
    # smooth: neighbouring groups differ by far less than the currents themselves
    assert np.median(np.abs(np.diff(currents, axis=1)) / currents[:, 1:]) < 0.2
