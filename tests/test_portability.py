"""The same bits on another CPU: every stage of a shrunken chain (``tiny_chain.py``: plant
validation, optimum, off-line design, Q init, Cases 1-3, the baselines ``model_based`` and
``spsa``) run as the workflow runs them, natively and under ``qemu-x86_64 -cpu Haswell``,
and every output compared bit for bit (``tiny_chain.same``): the networks' ``.npz``
arrays key by key, same dtype, shape and bytes (the zip's timestamps aside), JSON and CSV
byte for byte (the results carry no wall times).

Under the emulator every library reads a Haswell through CPUID (AVX2 and FMA, no
AVX-512) and takes the code paths it takes on one: OpenBLAS, numpy's dispatch, glibc's
libm, LLVM's code for numba. numba's kernels (the plant, its adjoint and the networks,
``design/mlp.py``) are compiled natively for the emulated CPU first (a third run, which
also checks that numba's target changes no bit) and loaded from that cache under the
emulator, where LLVM would take minutes. No stage imports torch (tests/test_imports.py),
so torch's and MKL's code paths are no longer on the results' path.

Measured on a quiet 2-core AMD EPYC (AVX2 and FMA, no AVX-512), 2 stages at a time, the
numba kernels compiled into an empty cache: native chain 34 s (66 s of stage time),
emulated 2 min 25 s (229 s of stage time, 133 s of it the plant validation, whose solve_ivp
passes are Python run by qemu); the whole module 3 min 39 s. (With the networks in torch,
on an AVX-512 machine: native 22 s, emulated 4 min 41 s, each emulated stage spending ~20 s
importing torch.)
"""

import shutil

import pytest

import tiny_chain
from mhd_repro import numerics


def skip_reason() -> str | None:
    if shutil.which(tiny_chain.QEMU) is None:
        return f"{tiny_chain.QEMU} is not installed (Debian: apt-get install qemu-user)"
    if not {"avx2", "fma"} <= numerics.cpu_flags():
        return "the host has no AVX2 and FMA: the native run is not on the portable paths"
    return None


pytestmark = pytest.mark.skipif(skip_reason() is not None, reason=skip_reason() or "")


@pytest.fixture(scope="module")
def runs(tmp_path_factory, tiny_native):
    """(native, native with numba compiled for the emulated CPU, emulated) result dirs and
    the emulated CPU's numba target. The native run is the session's (conftest.py), which
    also recorded the sections each stage read."""
    root = tmp_path_factory.mktemp("portability")
    target = tiny_chain.emulated_numba_target()
    native, _ = tiny_native
    haswell, emulated = root / "native_haswell", root / "emulated"
    env = tiny_chain.base_env(root / "numba_haswell", target)
    tiny_chain.run_chain(haswell, env, workers=2)
    tiny_chain.run_chain(emulated, env, tiny_chain.emulator_prefix(), workers=2)
    return native, haswell, emulated, target


def test_the_emulated_cpu_has_avx2_and_fma_but_no_avx512(runs):
    *_, target = runs
    features = set(target["NUMBA_CPU_FEATURES"].split(","))
    assert target["NUMBA_CPU_NAME"] == "haswell"
    assert {"+avx2", "+fma"} <= features and "-avx512f" in features


def test_every_stage_wrote_its_outputs(runs):
    native, _, emulated, _ = runs
    expected = sorted(map(tiny_chain.Path, tiny_chain.OUTPUTS))
    assert tiny_chain.outputs(native) == expected
    assert tiny_chain.outputs(emulated) == expected


@pytest.mark.parametrize("name", tiny_chain.OUTPUTS)
def test_emulated_haswell_gives_the_native_bits(runs, name):
    native, _, emulated, _ = runs
    assert tiny_chain.same(native / name, emulated / name)


def test_numba_target_changes_no_bit(runs):
    native, haswell, _, _ = runs
    assert tiny_chain.differences(native, haswell) == []
