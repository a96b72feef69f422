"""Portable arithmetic: the same bits on any x86-64 CPU, whatever the environment says.

The off-line design's training turns a last-bit difference into a different design, and
the on-line learning turns that into ~0.03 in exit Mach, so every library that picks its
code path by CPU, or by an environment variable, is pinned to one path here. Each was
found by running the stages under the AVX2 code paths (``MKL_ENABLE_INSTRUCTIONS=AVX2
ATEN_CPU_CAPABILITY=avx2 NUMBA_CPU_NAME=haswell NPY_DISABLE_CPU_FEATURES=X86_V4``) and
comparing their outputs bit for bit; ``tests/test_portability.py`` now runs every stage
of a shrunken chain under ``qemu-x86_64 -cpu Haswell``, where every library reads
another CPU through CPUID, against the native run:

- MKL, torch's BLAS and LAPACK, picks its kernels by CPU and, in its default mode, by
  memory alignment: ``MKL_CBWR=COMPATIBLE,STRICT`` fixes one branch that every x86-64 CPU
  runs (MKL then ignores ``MKL_ENABLE_INSTRUCTIONS``), independent of alignment.
- torch's element-wise and reduction kernels (exp, sigmoid, sum) come in default, AVX2
  and AVX-512 builds whose vectorised maths differ in the last bits:
  ``ATEN_CPU_CAPABILITY=default`` takes the scalar build on every CPU.
- numpy's ufuncs dispatch to X86_V3 (AVX2) and X86_V4 (AVX-512) loops whose float64
  exp, log and power differ in the last bits from each other and from the baseline:
  ``NPY_ENABLE_CPU_FEATURES=X86_V2`` keeps the baseline loops (the features numpy 2.4
  requires anyway). numpy 2.4 ignores the pre-2.4 names AVX512F, AVX512_SKX, ... in
  ``NPY_DISABLE_CPU_FEATURES``; only its group names (X86_V4) change the dispatch.
- numpy's and scipy's OpenBLAS (numpy's matrix products and lstsq; scipy's L-BFGS-B
  in the optimum and LSODA in the reference, which call BLAS ddot and daxpy) pick their
  kernels by CPU: ``OPENBLAS_CORETYPE=Haswell`` takes the AVX2 kernels on every CPU that
  has AVX2 and FMA. Where the machine sets ``OPENBLAS_CORETYPE`` itself (some do, because
  older OpenBLAS builds crash or compute wrong results on their CPUs), it is left alone,
  and so is a CPU without AVX2: there whatever goes through OpenBLAS (the optimum, the
  reference re-checks, the design's baseline) may differ in its last bits.
- numba's kernels are compiled without fast-math, so LLVM neither reassociates nor fuses
  multiply-adds: AVX2 and AVX-512 builds give the same bits (measured with
  ``NUMBA_CPU_NAME`` and ``NUMBA_CPU_FEATURES`` both set to the emulated Haswell's: the
  name alone keeps the host's features, AVX-512 included).
- Threads: the training stages run numba on one thread (``NUMBA_NUM_THREADS=1`` in the
  rules); numba's parallel kernels (the plant's large batches) split the batch, never a sum.
  OpenBLAS runs one thread (``OPENBLAS_NUM_THREADS=1``, forced): Snakemake sets it to a
  job's threads, and scipy's L-BFGS-B in the optimum's random restarts ended 1-2 ulp apart
  at 1 and 2 (three of its 18 restart checks, the optima themselves the same), so a rule's
  ``threads:`` or ``-c1`` would have moved committed bits. No stage's BLAS work is large
  enough to gain from threads.

The networks are numba kernels (``design/mlp.py`` and the modules that chain them), built
from IEEE ``+ - * /`` and ``sqrt``, ``portable.py``'s own ``exp`` (IEEE operations alone)
and glibc's ``log``, with every sum in an order the source fixes: no pin is needed for
them. glibc's libm (exp, log, pow), which numpy's baseline loops and the plant's
atmosphere and reference call, picks an FMA build on CPUs with AVX2 and FMA (x86-64-v3:
Intel since 2013, AMD since 2015). torch is loaded by no stage but SAC (Stable-Baselines3,
whose arithmetic is reproducible on one machine only) and by the tests' torch oracles; the
torch and MKL pins stay for them. Older CPUs, other operating systems or architectures,
other glibc or numpy versions may differ in the last bits.

:func:`configure` runs when the package is imported, before numpy or torch load;
:func:`check` tells whether the libraries really run so (a library loaded before the
package keeps the settings it was loaded with).
"""

from __future__ import annotations

import ctypes
import os
import sys

import_order_hint = "import mhd_repro before numpy and torch"

SETTINGS = {
    "MKL_CBWR": "COMPATIBLE,STRICT",
    "ATEN_CPU_CAPABILITY": "default",
    "NPY_ENABLE_CPU_FEATURES": "X86_V2",
    "OPENBLAS_NUM_THREADS": "1",
}
"""Environment variables forced at import, over whatever the environment says."""

OPENBLAS_CORE = "Haswell"
"""OpenBLAS kernels pinned where OPENBLAS_CORETYPE is unset and the CPU has AVX2 and FMA."""

CLEARED = ("NPY_DISABLE_CPU_FEATURES",)
"""Variables removed at import: numpy refuses to start with both ENABLE and DISABLE set."""

MKL_CBWR_BRANCH_ALL = -1
MKL_CBWR_COMPATIBLE_STRICT = 0x10003
"""``mkl_cbwr_get(MKL_CBWR_ALL)`` in COMPATIBLE branch with the STRICT flag (mkl.h)."""


NUMBA_CACHE_ROOT = "NUMBA_CACHE_DIR"
"""numba's cache directory variable: :func:`configure` points it at :func:`numba_cache_dir`."""
UNCOMPILED = ("analysis", "plots")
"""Subpackages with no numba kernel (tests/test_figures.py checks they load no numba)."""


def source_digest() -> str:
    """A digest of the package's sources that its numba kernels can depend on (every
    module but :data:`UNCOMPILED`'s): 16 hex digits of SHA-256 over paths and bytes."""
    import hashlib
    from pathlib import Path

    package = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        relative = path.relative_to(package)
        if relative.parts[0] in UNCOMPILED:
            continue
        digest.update(str(relative).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def numba_cache_dir(base: str | None = None) -> str:
    """Where numba caches the kernels: ``base`` (default ``$NUMBA_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/mhd-repro/numba``, ``~/.cache`` without it) / the source digest.

    numba checks only the timestamp of the file that defines a cached function, not of
    the files it calls into: after an edit of ``design/mlp.py``, ``design/objectives.py``'s
    cached kernels would keep the old network code inlined (measured: a derivative broken
    on purpose in ``mlp.row_backward`` left ``online/improvement.py``'s cached kernel right).
    A cache per digest of the sources compiles anew after any edit (numba keeps each source
    directory's kernels in a subdirectory of its own below it)."""
    if base is None:
        base = os.environ.get(NUMBA_CACHE_ROOT) or os.path.join(
            os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
            "mhd-repro", "numba")
    return os.path.join(base, source_digest())


def configure() -> None:
    """Force the portable settings into this process's environment (and its children's).

    numpy or torch imported before keep the code paths they loaded with. That is said
    nowhere at import: a library user (``import gymnasium`` loads numpy first) computes
    correctly, only perhaps not to the same last bit on another CPU, and a warning on
    every import would teach users to ignore warnings. What refuses is the workflow's:
    every stage calls :func:`require` before it computes; :func:`check` tells anyone.
    """
    for name in CLEARED:
        os.environ.pop(name, None)
    os.environ.update(SETTINGS)
    if not os.environ.get(NUMBA_CACHE_ROOT, "").endswith(source_digest()):
        os.environ[NUMBA_CACHE_ROOT] = numba_cache_dir()
    if "OPENBLAS_CORETYPE" not in os.environ and {"avx2", "fma"} <= cpu_flags():
        os.environ["OPENBLAS_CORETYPE"] = OPENBLAS_CORE


def cpu_flags() -> set[str]:
    """The CPU's feature flags as Linux lists them (empty where /proc/cpuinfo is not)."""
    try:
        with open("/proc/cpuinfo") as info:
            for line in info:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def check() -> list[str]:
    """The libraries loaded in this process that do not run the portable code paths.

    Returns one line per problem; an empty list means numpy (if loaded) dispatches its
    baseline loops, torch (if loaded) runs its default kernels and MKL its COMPATIBLE,
    STRICT branch.
    """
    problems = []
    if "numba" in sys.modules:
        cache = sys.modules["numba"].config.CACHE_DIR
        if not cache.endswith(source_digest()):
            problems.append(f"numba caches its kernels in {cache or 'the source tree'}, not in "
                            "a directory of this source digest (stale kernels after an edit)")
    if "numpy" in sys.modules:
        from numpy.lib.introspect import opt_func_info

        target = opt_func_info(func_name="^exp$", signature="float64")["exp"]["dd"]["current"]
        if not target.startswith("baseline"):
            problems.append(f"numpy's float64 exp dispatches to {target}, not its baseline")
    for library, threads in openblas_threads().items():
        if threads != 1:
            problems.append(f"OpenBLAS ({library}) runs {threads} threads, not 1")
    if "torch" in sys.modules:
        torch = sys.modules["torch"]
        capability = torch.backends.cpu.get_cpu_capability()
        if capability != "DEFAULT":
            problems.append(f"torch's CPU capability is {capability}, not DEFAULT")
        branch = mkl_cbwr()
        if branch is not None and branch != MKL_CBWR_COMPATIBLE_STRICT:
            problems.append(f"MKL's reproducibility branch is {branch:#x}, not "
                            f"COMPATIBLE,STRICT ({MKL_CBWR_COMPATIBLE_STRICT:#x})")
    return problems


OPENBLAS_THREAD_QUERIES = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
                           "openblas_get_num_threads64_", "openblas_get_num_threads")
"""The thread-count query of an OpenBLAS build (numpy's 64-bit-integer one, scipy's, a
system one), tried in this order."""


def openblas_threads() -> dict[str, int]:
    """Library file name -> thread count, for every OpenBLAS loaded in this process
    (numpy and scipy each bundle one); {} where none is loaded yet."""
    try:
        with open("/proc/self/maps") as maps:
            paths = sorted({line.split()[-1] for line in maps
                            if "openblas" in line and line.rstrip().endswith(".so")})
    except OSError:                   # no /proc: not Linux, outside what the pins cover
        return {}
    counts = {}
    for path in paths:
        library = ctypes.CDLL(path)
        for name in OPENBLAS_THREAD_QUERIES:
            query = getattr(library, name, None)
            if query is not None:
                query.restype, query.argtypes = ctypes.c_int, []
                counts[os.path.basename(path)] = int(query())
                break
    return counts


def mkl_cbwr() -> int | None:
    """MKL's CNR setting as ``mkl_cbwr_get(MKL_CBWR_ALL)`` returns it, or None if torch
    carries no MKL. Asking makes MKL read ``MKL_CBWR`` if it has not yet."""
    import torch

    library = os.path.join(os.path.dirname(torch.__file__), "lib", "libtorch_cpu.so")
    try:
        get = ctypes.CDLL(library).mkl_serv_cbwr_get
    except (OSError, AttributeError):
        return None
    get.restype, get.argtypes = ctypes.c_int, [ctypes.c_int]
    return int(get(MKL_CBWR_BRANCH_ALL))


class NonPortableError(RuntimeError):
    """This process does not run the portable code paths."""


def require() -> None:
    """Raise NonPortableError unless this process runs the portable code paths (every
    stage checks before it computes)."""
    problems = check()
    if problems:
        raise NonPortableError("non-portable arithmetic: " + "; ".join(problems)
                           + f" ({import_order_hint})")
