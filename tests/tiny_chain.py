"""A shrunken run of every stage of the chain, as the workflow runs them (subprocesses of
``python -m mhd_repro``), and a bit-for-bit comparison of two such runs.

Stages, in the workflow's order: plant validation, optimum, off-line design, Q init,
Cases 1-3 (``online simultaneous|sequential|bootstrapped``), the baselines
``model_based`` and ``spsa``. The config is config/config.yaml with every size cut down
(a few dozen states, a few iterations, a dozen passes), valid for the schema.

``tests/test_portability.py`` runs it natively and under ``qemu-x86_64 -cpu Haswell``;
by hand::

    python tests/tiny_chain.py OUT_DIR [--emulate] [--workers 2]   # prints the wall times
    python tests/tiny_chain.py --compare DIR_A DIR_B                # lists what differs
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
QEMU = "qemu-x86_64"
QEMU_CPU = "Haswell"
"""AVX2 + FMA, no AVX-512: what every library reads through CPUID under the emulator."""

CASES = ("simultaneous", "sequential", "bootstrapped")
BASELINES = ("model_based", "spsa")
OUTPUTS = [
    "baselines/model_based/flight_log.csv", "baselines/model_based/metrics.json",
    "baselines/model_based/networks.npz", "baselines/spsa/flight_log.csv",
    "baselines/spsa/metrics.json", "baselines/spsa/networks.npz",
    "offline/design.npz", "offline/design_metrics.json", "offline/q_networks.npz",
    "offline/qinit_metrics.json",
    *[f"online/{case}/{name}" for case in sorted(CASES)
      for name in ("flight_log.csv", "metrics.json", "networks.npz", "verification.csv")],
    "optimum/optimum.json", "optimum/optimum_currents.csv",
    "plant/validation.json", "plant/validation_figure.json",
]
"""Every file the chain writes under its directory (sorted), relative."""

SHRINK = {
    "validation.currents": [0.0, 11.0, 150.0],
    "validation.random_profiles": 1,
    "validation.grid_altitude_km": [30.0],
    "validation.grid_mach": [8.0],
    "verification.altitude_km": [30.0],
    "verification.mach": [7.2, 8.0],
    "offline.states_per_sensor": 40,
    "offline.fit_iterations": 12,
    "offline.design_iterations": 6,
    "offline.design_rounds": 2,
    "offline.design_sweeps": 1,
    "offline.baseline_currents": [2.0, 100.0, 6],
    "offline.baseline_grid": [2, 2],
    "offline.q_samples_per_sensor": 40,
    "online.window": 5,
    "online.batch_iterations": 2,
    "online.verify_every": 4,
    "online.improvement.candidates": 6,
    "online.cases.simultaneous.evaluation_steps": 8,
    "online.cases.simultaneous.improvements": 1,
    "online.cases.sequential.evaluation_steps": 2,
    "online.cases.sequential.improvements_per_sensor": 1,
    "online.cases.bootstrapped.schedule": [[2], [2], [2], [2]],
    "online.cases.bootstrapped.frozen_window": 4,
    "baselines.passes": 8,
    "baselines.redesign.periods": 2,
    "baselines.redesign.states": 20,
    "baselines.redesign.fit_iterations": 4,
    "baselines.redesign.design_iterations": 4,
}
"""'a.b' keys of config/config.yaml -> their shrunken values."""


def tiny_mapping() -> dict:
    """config/config.yaml with the sizes of ``SHRINK`` (a mapping, checked against the schema)."""
    from mhd_repro.config import DEFAULT_CONFIG, from_mapping

    data = copy.deepcopy(yaml.safe_load(DEFAULT_CONFIG.read_text()))
    for key, value in SHRINK.items():
        node = data
        *parents, last = key.split(".")
        for p in parents:
            node = node[p]
        assert last in node, key
        node[last] = value
    from_mapping(data)
    return data


def tiny_config():
    """The shrunken config as a ``Config`` (for in-process stage computations)."""
    from mhd_repro.config import from_mapping

    return from_mapping(tiny_mapping())


def write_config(path: Path) -> Path:
    """The shrunken config as a YAML file at ``path``."""
    path.write_text(yaml.safe_dump(tiny_mapping(), sort_keys=False))
    return path


def stages(out: Path) -> list[tuple[str, list[str], set[str]]]:
    """(name, arguments of ``python -m mhd_repro``, the stages whose outputs it reads) of
    every stage, writing under ``out``, in the order a single worker runs them (the long
    chain first)."""
    off, opt = out / "offline", out / "optimum"
    design, q = off / "design.npz", off / "q_networks.npz"
    return [
        ("offline", ["offline", "--out-dir", off], set()),
        ("optimum", ["optimum", "--out-dir", opt], set()),
        ("validate", ["validate", "--json-out", out / "plant" / "validation.json",
                      "--figure-data", out / "plant" / "validation_figure.json"], set()),
        ("qinit", ["qinit", "--design", design, "--out-dir", off], {"offline"}),
        *[(case, ["online", case, "--design", design, "--q-networks", q, "--optimum-dir", opt,
                  "--out-dir", out / "online" / case], {"offline", "qinit", "optimum"})
          for case in CASES],
        *[(method, ["baseline", method, "--design", design, "--optimum-dir", opt,
                    "--out-dir", out / "baselines" / method], {"offline", "optimum"})
          for method in BASELINES],
    ]


def emulator_prefix() -> list[str]:
    return ["nice", QEMU, "-cpu", QEMU_CPU]


def base_env(numba_cache: Path, extra: dict | None = None) -> dict:
    """The workflow's environment for a stage: one numba thread, a private numba cache."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "NUMBA_NUM_THREADS": "1",
           "NUMBA_CACHE_DIR": str(numba_cache)}
    env.pop("NUMBA_CPU_NAME", None)
    env.pop("NUMBA_CPU_FEATURES", None)
    env.update(extra or {})
    return env


def emulated_numba_target() -> dict:
    """NUMBA_CPU_NAME and NUMBA_CPU_FEATURES as LLVM detects the emulated CPU.

    numba keys its cache on (triple, CPU name, features); with these set, a native process
    compiles exactly the code an emulated one (or a real Haswell) would, into a cache the
    emulated process then loads, so it does not spend minutes in LLVM under the emulator.
    """
    probe = ("import llvmlite.binding as ll; ll.initialize_native_target(); "
             "print(ll.get_host_cpu_name()); print(ll.get_host_cpu_features().flatten())")
    done = subprocess.run([*emulator_prefix(), sys.executable, "-c", probe],
                          capture_output=True, text=True, check=True, timeout=300)
    name, features = done.stdout.split()
    return {"NUMBA_CPU_NAME": name, "NUMBA_CPU_FEATURES": features}


def run_chain(out: Path, env: dict, prefix: list[str] = (), workers: int = 1,
              names: list[str] | None = None, timeout: float = 1800,
              section_logs: Path | None = None) -> dict[str, float]:
    """Every stage (or those ``names``) into ``out``, ``workers`` at a time as their inputs
    are ready; returns each stage's wall time, s. Raises RuntimeError with the log of a
    stage that failed. With ``section_logs``, each stage records the config sections it
    reads in ``section_logs/<stage>.txt`` (``MHD_REPRO_SECTION_LOG``, which changes no
    result: tests/test_portability.py compares such a run with an emulated one without)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    config = write_config(out / "config.yaml")
    times: dict[str, float] = {}

    def run(name: str, args: list[str]) -> float:
        start = time.perf_counter()
        stage_env = env
        if section_logs is not None:
            section_logs.mkdir(parents=True, exist_ok=True)
            stage_env = {**env, "MHD_REPRO_SECTION_LOG": str(section_logs / f"{name}.txt")}
        done = subprocess.run([*prefix, sys.executable, "-m", "mhd_repro", *map(str, args),
                               "--config", str(config)], cwd=ROOT, env=stage_env,
                              capture_output=True, text=True, timeout=timeout)
        (out / "logs" / f"{name}.log").write_text(done.stdout + done.stderr)
        if done.returncode != 0:
            raise RuntimeError(f"stage {name} failed ({done.returncode}):\n"
                               f"{done.stderr[-3000:]}")
        return round(time.perf_counter() - start, 1)

    todo, running = [s for s in stages(out) if names is None or s[0] in names], {}
    with ThreadPoolExecutor(workers) as pool:
        while todo or running:
            for stage in [s for s in todo if s[2] <= set(times)]:
                if len(running) < workers:
                    todo.remove(stage)
                    running[stage[0]] = pool.submit(run, stage[0], stage[1])
            assert running, f"stages {[s[0] for s in todo]} wait for stages that never run"
            finished, _ = wait(running.values(), return_when=FIRST_COMPLETED)
            for name in [n for n, f in running.items() if f in finished]:
                times[name] = running.pop(name).result()
    (out / "times.json").write_text(json.dumps(times, indent=1))
    return times


# --- comparison ---------------------------------------------------------------------------
def outputs(out: Path) -> list[Path]:
    """Every result file the stages wrote under ``out`` (relative), logs and config aside."""
    skip = {"logs", "numba_cache", "sections"}
    return sorted(p.relative_to(out) for p in out.rglob("*")
                  if p.is_file() and p.relative_to(out).parts[0] not in skip
                  and p.name not in {"config.yaml", "times.json"})


def arrays(path: Path) -> dict:
    """The arrays of a saved networks file (``.npz``), by key."""
    import numpy as np

    with np.load(path) as data:
        return {key: data[key] for key in data.files}


def same(a: Path, b: Path) -> bool:
    """Whether two result files are bit-identical: arrays equal bit for bit (``.npz``:
    the zip's timestamps aside), every other file byte for byte (the results carry no
    wall times)."""
    if a.suffix == ".npz":
        xa, xb = arrays(a), arrays(b)
        return (sorted(xa) == sorted(xb) and len(xa) > 0
                and all(xa[k].dtype == xb[k].dtype and xa[k].shape == xb[k].shape
                        and xa[k].tobytes() == xb[k].tobytes() for k in xa))
    return a.read_bytes() == b.read_bytes()         # CSV: the same digits


def differences(a: Path, b: Path) -> list[str]:
    """Result files of run ``a`` missing from ``b`` or differing (empty: bit-identical)."""
    files_a, files_b = outputs(a), outputs(b)
    if files_a != files_b:
        return [f"files differ: {sorted(set(files_a) ^ set(files_b))}"]
    assert files_a, f"no results under {a}"
    return [str(f) for f in files_a if not same(a / f, b / f)]


def main(argv: list[str]) -> int:
    import argparse

    parser = argparse.ArgumentParser(description="the tiny chain, or a comparison of two")
    parser.add_argument("out", type=Path, nargs="+", help="OUT_DIR, or DIR_A DIR_B with --compare")
    parser.add_argument("--compare", action="store_true")
    parser.add_argument("--emulate", action="store_true",
                        help=f"under {QEMU} -cpu {QEMU_CPU} (after OUT_DIR_warm: natively, "
                             "numba compiled for the emulated CPU)")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--stages", nargs="*", help="only these (with what they read)")
    args = parser.parse_args(argv)
    if args.compare:
        diff = differences(*args.out)
        print("\n".join(diff) or "bit-identical")
        return int(bool(diff))
    out, = args.out
    cache = out.parent / f"{out.name}_numba_cache"
    if args.emulate:
        env = base_env(cache, emulated_numba_target())
        warm = run_chain(out.parent / f"{out.name}_warm", env, (), args.workers, args.stages)
        print("warm (native, numba for the emulated CPU):", json.dumps(warm),
              f"total {sum(warm.values()):.1f} s")
        start = time.perf_counter()
        times = run_chain(out, env, emulator_prefix(), args.workers, args.stages)
    else:
        start = time.perf_counter()
        times = run_chain(out, base_env(cache), (), args.workers, args.stages)
    print(json.dumps(times), f"total {sum(times.values()):.1f} s, "
          f"wall {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "src"))
    import mhd_repro  # noqa: F401  (before numpy and torch)

    sys.exit(main(sys.argv[1:]))
