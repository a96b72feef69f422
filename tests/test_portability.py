"""The stages give the same bits on a CPU without AVX-512: the off-line design, the Q
initialisation, one on-line case and the two baselines, run afresh in subprocesses under the AVX2 code paths
of every library, against the fresh native run of the workflow (``workflow_run.py``).

The emulation variables make MKL, torch, numba and numpy take the code paths they take
on a CPU without AVX-512. numpy 2.4 ignores the pre-2.4 names (AVX512F, AVX512_SKX, ...)
and reads only its group name X86_V4, so both are given. OPENBLAS_CORETYPE stays as the
machine sets it (numerics.py pins it where the machine does not).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import torch
import workflow_run

AVX2_CODE_PATHS = {
    "MKL_ENABLE_INSTRUCTIONS": "AVX2", "NUMBA_CPU_NAME": "haswell",
    "ATEN_CPU_CAPABILITY": "avx2",
    "NPY_DISABLE_CPU_FEATURES": "AVX512F,AVX512CD,AVX512_SKX,AVX512_CLX,AVX512_CNL,"
                                "AVX512_ICL,AVX512_SPR,X86_V4",
}
CASE = "simultaneous"
BASELINES = ("model_based", "spsa")
TIMINGS = {"seconds"}
"""Keys holding wall times, the only numbers allowed to differ."""


@pytest.fixture(scope="module")
def emulated(tmp_path_factory):
    """(fresh native run, results of the design, Q init, one case and the baselines under
    AVX2 paths)."""
    fresh = workflow_run.fresh_run(tmp_path_factory)
    out = tmp_path_factory.mktemp("avx2")
    env = {**os.environ, **AVX2_CODE_PATHS, "PYTHONPATH": str(fresh.root / "src"),
           "NUMBA_NUM_THREADS": "1", "NUMBA_CACHE_DIR": str(out / "numba_cache")}
    config = str(fresh.root / "config" / "config.yaml")
    stages = [
        ["offline", "--out-dir", out / "offline"],
        ["qinit", "--design", out / "offline" / "design.pt", "--out-dir", out / "offline"],
        ["online", CASE, "--design", out / "offline" / "design.pt",
         "--q-networks", out / "offline" / "q_networks.pt",
         "--optimum-dir", fresh.root / "results" / "offline", "--out-dir", out / CASE],
        *[["baseline", method, "--design", out / "offline" / "design.pt",
           "--optimum-dir", fresh.root / "results" / "offline", "--out-dir", out / method]
          for method in BASELINES],
    ]
    for stage in stages:
        done = subprocess.run([sys.executable, "-m", "mhd_repro", *map(str, stage),
                               "--config", config], cwd=fresh.root, env=env,
                              capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, done.stderr[-3000:]
    return fresh, out


def without_timings(data):
    if isinstance(data, dict):
        return {k: without_timings(v) for k, v in data.items() if k not in TIMINGS}
    if isinstance(data, list):
        return [without_timings(v) for v in data]
    return data


def tensors(path: Path) -> list[torch.Tensor]:
    def flat(node):
        if isinstance(node, torch.Tensor):
            return [node]
        items = node.values() if isinstance(node, dict) else node
        return [t for item in items for t in flat(item)]
    return flat(torch.load(path, weights_only=True))


@pytest.mark.parametrize("name", ["design_metrics.json", "qinit_metrics.json"])
def test_offline_metrics_are_bit_identical(emulated, name):
    fresh, out = emulated
    native = json.loads((fresh.root / "results" / "offline" / name).read_text())
    avx2 = json.loads((out / "offline" / name).read_text())
    assert without_timings(avx2) == without_timings(native)


@pytest.mark.parametrize("path", ["offline/design.pt", "offline/q_networks.pt",
                                  f"{CASE}/networks.pt"])
def test_trained_networks_are_bit_identical(emulated, path):
    fresh, out = emulated
    native_path = fresh.root / "results" / (path if path.startswith("offline")
                                            else f"online/{path}")
    native, avx2 = tensors(native_path), tensors(out / path)
    assert len(native) == len(avx2) > 0
    assert all(torch.equal(a, b) for a, b in zip(native, avx2))


def test_online_results_are_bit_identical(emulated):
    fresh, out = emulated
    native = fresh.root / "results" / "online" / CASE
    assert (without_timings(json.loads((out / CASE / "metrics.json").read_text()))
            == without_timings(json.loads((native / "metrics.json").read_text())))
    for name in ("verification.csv", "flight_log.csv"):
        pd.testing.assert_frame_equal(pd.read_csv(out / CASE / name),
                                      pd.read_csv(native / name), check_exact=True)


@pytest.mark.parametrize("method", BASELINES)
def test_baseline_results_are_bit_identical(emulated, method):
    fresh, out = emulated
    native = fresh.root / "results" / "baselines" / "seed0" / method
    assert (without_timings(json.loads((out / method / "metrics.json").read_text()))
            == without_timings(json.loads((native / "metrics.json").read_text())))
    pd.testing.assert_frame_equal(pd.read_csv(out / method / "flight_log.csv"),
                                  pd.read_csv(native / "flight_log.csv"), check_exact=True)
    assert all(torch.equal(a, b) for a, b in zip(tensors(native / "networks.pt"),
                                                 tensors(out / method / "networks.pt")))
