"""Portable arithmetic (numerics.py): the package pins numpy's, torch's, MKL's and
OpenBLAS's code paths as it loads, over whatever the environment says, and says so when
it loaded too late to.

The end-to-end check that this makes the stages bit-identical under the AVX2 code paths
is tests/test_portability.py."""

import json
import os
import subprocess
import sys

import pytest

from mhd_repro import cli, numerics

HOSTILE = {"MKL_CBWR": "AUTO", "MKL_ENABLE_INSTRUCTIONS": "AVX2",
           "ATEN_CPU_CAPABILITY": "avx512", "NPY_DISABLE_CPU_FEATURES": "X86_V4",
           "NUMBA_CPU_NAME": "haswell", "OPENBLAS_NUM_THREADS": "4"}
"""An environment that asks every library for another code path."""

PROBE = ("import json, os; import mhd_repro; import numpy, torch; "
         "from mhd_repro import numerics; "
         "print(json.dumps({'problems': numerics.check(), 'mkl': numerics.mkl_cbwr(), "
         "'capability': torch.backends.cpu.get_cpu_capability(), "
         "'env': {k: os.environ.get(k) for k in ['MKL_CBWR', 'ATEN_CPU_CAPABILITY', "
         "'NPY_ENABLE_CPU_FEATURES', 'NPY_DISABLE_CPU_FEATURES', 'OPENBLAS_NUM_THREADS']}}))")


def probe(code: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], env={**os.environ, **env},
                          capture_output=True, text=True, timeout=120)


def test_the_package_overrides_what_the_environment_asks_for():
    done = probe(PROBE, **HOSTILE)
    assert done.returncode == 0, done.stderr
    seen = json.loads(done.stdout)
    assert seen["problems"] == []
    assert seen["capability"] == "DEFAULT"
    assert seen["mkl"] == numerics.MKL_CBWR_COMPATIBLE_STRICT
    assert seen["env"] == {**numerics.SETTINGS, "NPY_DISABLE_CPU_FEATURES": None}


def test_libraries_loaded_before_the_package_are_reported_by_check_not_at_import():
    # The ordinary import order of a Gymnasium user (gymnasium loads numpy first) prints
    # nothing, even with every warning an error; check() (and every stage, below) says it.
    code = ("import warnings; warnings.simplefilter('error'); import gymnasium, numpy, torch; "
            "torch.sigmoid(torch.ones(3)); import mhd_repro.gym_env; "
            "from mhd_repro import numerics; print(numerics.check())")
    done = probe(code, ATEN_CPU_CAPABILITY="avx2")
    assert done.returncode == 0, done.stderr
    assert done.stderr == ""
    assert "torch's CPU capability is AVX2" in done.stdout


def test_openblas_runs_one_thread_whatever_the_job_asks_for():
    # Snakemake sets OPENBLAS_NUM_THREADS to a job's threads; at 2 instead of 1 scipy's
    # L-BFGS-B ended three of the optimum's restart checks 1-2 ulp apart.
    code = ("import json; import mhd_repro; import numpy, scipy.optimize; "
            "from mhd_repro import numerics; "
            "print(json.dumps([numerics.openblas_threads(), numerics.check()]))")
    done = probe(code, OPENBLAS_NUM_THREADS="2")
    assert done.returncode == 0, done.stderr
    threads, problems = json.loads(done.stdout)
    assert len(threads) == 2, threads             # numpy's OpenBLAS and scipy's
    assert set(threads.values()) == {1} and problems == []
    # Loaded before the package, OpenBLAS keeps the job's threads, and check() says so.
    done = probe(code.replace("import mhd_repro; import numpy, scipy.optimize",
                              "import numpy, scipy.optimize; import mhd_repro"),
                 OPENBLAS_NUM_THREADS="2")
    threads, problems = json.loads(done.stdout)
    assert set(threads.values()) == {2}
    assert sum("OpenBLAS" in line and "runs 2 threads" in line for line in problems) == 2


def test_this_test_process_runs_the_portable_paths():
    # conftest imports mhd_repro first: every in-process test computes portably.
    assert numerics.check() == []


def test_openblas_is_pinned_only_where_the_machine_leaves_it(monkeypatch):
    monkeypatch.delenv("OPENBLAS_CORETYPE", raising=False)
    numerics.configure()
    if {"avx2", "fma"} <= numerics.cpu_flags():
        assert os.environ["OPENBLAS_CORETYPE"] == numerics.OPENBLAS_CORE
    else:
        assert "OPENBLAS_CORETYPE" not in os.environ
    # A value the machine set (some do, for OpenBLAS builds that fail on their CPU) stays.
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Zen")
    numerics.configure()
    assert os.environ["OPENBLAS_CORETYPE"] == "Zen"


def test_a_stage_refuses_to_run_on_non_portable_arithmetic(monkeypatch, capsys):
    monkeypatch.setattr(numerics, "check", lambda: ["torch's CPU capability is AVX2"])
    with pytest.raises(numerics.NonPortableError, match="AVX2"):
        numerics.require()
    assert cli.main(["simulate", "--altitude", "30", "--mach", "8", "--current", "11"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mhd-repro: error: non-portable arithmetic")


def test_numba_caches_the_kernels_per_digest_of_the_sources():
    # numba checks only the timestamp of a cached function's own file: a cache per digest
    # of every source a kernel may inline is what makes an edit of mlp.py recompile
    # objectives.py's kernels (numerics.numba_cache_dir).
    import numba

    digest = numerics.source_digest()
    assert len(digest) == 16 and numba.config.CACHE_DIR.endswith(digest)
    assert os.environ[numerics.NUMBA_CACHE_ROOT].endswith(digest)


def test_an_edit_of_a_kernel_module_changes_the_digest_and_a_plot_does_not(tmp_path):
    import shutil
    from pathlib import Path

    copy = tmp_path / "mhd_repro"
    shutil.copytree(Path(numerics.__file__).parent, copy,
                    ignore=shutil.ignore_patterns("__pycache__"))
    probe = [sys.executable, "-c", "import mhd_repro.numerics as n; print(n.source_digest())"]
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}

    def digest() -> str:
        return subprocess.run(probe, env=env, capture_output=True, text=True,
                              check=True).stdout.strip()

    before = digest()
    assert before == numerics.source_digest()          # the copy is the same sources
    plot = copy / "plots" / "style.py"
    plot.write_text(plot.read_text() + "\n# a comment\n")
    assert digest() == before                           # no kernel reads a plot module
    mlp = copy / "design" / "mlp.py"
    mlp.write_text(mlp.read_text() + "\n# a comment\n")
    assert digest() != before


def test_numba_loaded_before_the_package_keeps_a_stale_cache_and_is_refused():
    code = ("import numba, mhd_repro\nfrom mhd_repro import numerics\n"
            "print(numerics.check())")
    env = {k: v for k, v in os.environ.items() if k != numerics.NUMBA_CACHE_ROOT}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, check=True)
    assert "numba caches its kernels in" in done.stdout
