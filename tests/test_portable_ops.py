"""The op denylist of the numba kernels: the machine code the stages run holds no
fast-math, no fused multiply-add and no call to a maths function whose bits may follow
the CPU or the library's code path; only IEEE ``+ - * /``, the square root, exact
operations (fabs, ldexp, ...), ``portable.exp`` written in those, and glibc's ``log``.

Which kernels. Every numba dispatcher (``CPUDispatcher``) defined at the top level of a
package module that imports numba (found by walking ``mhd_repro``; the modules that do
not import numba cannot define a kernel, and importing them all would load torch, SAC's
and the oracles', for nothing). Each must end up with at least one compiled signature.

Which signatures. Two child processes (run side by side) call the kernels through the
Python layers the stages call them through (``Plant.run`` and ``section``, the
validation's closures on a pass's states and its profiles, the adjoint gradient,
``rollout``, the networks, ``fitting.mse_objective`` under ``lbfgs.minimise``,
``design_problem``, ``MeanQ``, ``levenberg_marquardt.step`` and ``fit``) on the tiny
chain's config (``tiny_chain.py``) and small arrays: the argument types are the stages',
so are the signatures (the values do not matter, the code compiled is the same); a kernel
called by another is compiled with the types its caller gives it. The kernels no stage
calls from Python are called directly: the ``inline='always'`` pieces (numba inlines them
into their callers, whose code is checked, and never compiles them alone), the row-by-row
definitions the tests compare the blocked kernels with, ``portable.sigmoid`` and
``portable.log_array``.

How the code is seen. numba refuses to show code it loaded from its cache ("Inspection
disabled for cached code"), so each child compiles every kernel afresh: an empty private
``NUMBA_CACHE_DIR`` (a tmp dir), ``NUMBA_DISABLE_JIT=0``, the stages' environment
otherwise (``tiny_chain.base_env``: the host CPU as numba's target, as a stage's first
run compiles it; its cache then holds the object code of this compilation). The child
writes, for every signature, ``inspect_llvm`` (the optimised LLVM module, with every
kernel it calls linked in and the parallel loops' bodies) and ``inspect_asm`` (the
assembly the JIT's target machine emits from that module), and records numba's cache
hits (all zero: nothing was loaded from a cache) and its target (triple, CPU, features).
The checks read these files: fast-math flags on floating-point instructions and
fast-math function attributes in the IR; ``llvm.fma`` / ``llvm.fmuladd`` in the IR and
FMA instructions in the assembly (the target has FMA, or that check would see nothing);
every external function the IR declares and every external symbol the assembly
references (numba's JIT calls through ``movabsq $symbol``, so libcalls that LLVM's
backend adds, such as ``log`` for ``llvm.log.f64``, show there) against ``MATHS``, the
allowed maths with the reason for each, and ``RUNTIME``, numba's and CPython's runtime.

Run time: ~120 s of CPU, almost all of it compiling every kernel from nothing, in two
children side by side: a little over a minute on 2 idle cores (3.7 min measured on 2 cores
shared with a running workflow).
"""

import mhd_repro  # noqa: F401  (first: fixes numpy's code paths as it loads)

import ast
import importlib.util
import json
import pkgutil
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import tiny_chain

# --- the rules ----------------------------------------------------------------------------
FAST_MATH_FLAGS = ("fast", "reassoc", "contract", "afn", "arcp", "nnan", "ninf", "nsz")
FAST_MATH_INSTRUCTION = re.compile(
    r"\b(fadd|fsub|fmul|fdiv|frem|fneg|fcmp|fptrunc|fpext|select|phi|call)\s+"
    r"((?:(?:" + "|".join(FAST_MATH_FLAGS) + r")\s+)+)")
"""An LLVM instruction carrying fast-math flags (``fmul contract double``, ``call fast
double @llvm.sqrt.f64``); a flag is followed by a space, so ``fastcc`` is not one."""

FAST_MATH_ATTRIBUTE = re.compile(
    r'"(unsafe-fp-math|no-nans-fp-math|no-infs-fp-math|no-signed-zeros-fp-math|'
    r'approx-func-fp-math|less-precise-fpmad)"="true"|"denormal-fp-math(-f32)?"="'
    r'(?!ieee)[^"]*"')
"""Function attributes that give the backend fast-math licence (or flush subnormals)."""

FUSED_INTRINSIC = re.compile(r"@llvm\.(fma|fmuladd)\.")

FMA_INSTRUCTION = re.compile(r"^\s*(vf(?:n?m(?:add|sub)|maddsub|msubadd)[0-9a-z]*)\s", re.M)
"""x86 fused multiply-adds: FMA3 (vfmadd231sd, vfnmsub213pd, vfmaddsub132pd ...) and
AMD's FMA4 (vfmaddsd ...): one rounding where the source has two."""

APPROXIMATE_INSTRUCTION = re.compile(
    r"^\s*(v?(?:rcp|rsqrt)[0-9a-z]*|f(?:sin|cos|sincos|ptan|patan|2xm1|yl2x|yl2xp1|scale|"
    r"prem|prem1))\s", re.M)
"""Instructions whose results differ between CPUs: the approximate reciprocals
(rcpps, vrsqrt14pd: Intel and AMD give other bits) and x87's transcendentals."""

MATHS = {
    "llvm.sqrt": "IEEE 754's square root, correctly rounded: sqrtsd/sqrtpd on every x86-64",
    "sqrt": "numba's math.sqrt and np.sqrt: libm's sqrt declared pure, which LLVM turns "
            "into sqrtsd (no call is left in the assembly); glibc's is correctly rounded too",
    "llvm.fabs": "exact: clears the sign bit (abs of a float, also in vector lanes)",
    "llvm.copysign": "exact: moves a sign bit",
    "llvm.floor": "exact: the result is an integer-valued double, no rounding",
    "llvm.ceil": "exact, as floor",
    "llvm.trunc": "exact, as floor",
    "numba_ldexp": "numba's wrapper of libm's ldexp, x 2^k (math.ldexp: portable.exp "
                   "outside the vector range): exact, or IEEE's one rounding of a subnormal "
                   "result; glibc computes it on the bits, one code path on every CPU",
    "ldexp": "as numba_ldexp",
    "llvm.ldexp": "as numba_ldexp",
    "llvm.log": "math.log (portable.log, the networks' features, the rollout's sensors): "
                "numba emits llvm.log.f64, which LLVM lowers to a call of glibc's log",
    "log": "glibc's log, the one transcendental the kernels call (on the states' "
           "features, three values a state, never in a training loop): a scalar call, no "
           "vector library, and glibc takes its FMA build on every CPU with AVX2 and FMA, "
           "the CPUs the bits are promised on (docs/bit-reproducibility.md)",
}
"""External functions and LLVM intrinsics with floating-point results that the kernels may
call, and why each gives the same bits on every x86-64 CPU with AVX2 and FMA. An
intrinsic's name matches with any type suffix (``llvm.sqrt.f64``, ``llvm.fabs.v4f64``)."""

DENIED = re.compile(
    r"^llvm\.(fma|fmuladd|exp|exp2|exp10|log2|log10|pow|powi|sin|cos|tan|sincos)\."
    r"|^llvm\.x86\.(?!atomic\.)"
    r"|^(exp|exp2|exp10|expm1|pow|log1p|log2|log10|sin|cos|tan|sinh|cosh|tanh|asin|acos|"
    r"atan|atan2|asinh|acosh|atanh|erf|erfc|tgamma|lgamma|cbrt|hypot|fma|sincos)f?$"
    r"|^llvm\.vector\.reduce\.f"
    r"|^__powi|__svml|^_ZGV|_finite$|(?i:sleef)|^amd_vr|^numba_(gamma|lgamma|erf|erfc|cpow)")
"""Maths that must not come back, named here for a clear message (anything on neither
list fails too): libm's and LLVM's transcendentals, not correctly rounded, whose bits
follow the library's code path; fused multiply-adds; x86-specific intrinsics (the
approximate rcp/rsqrt among them); floating-point reductions across vector lanes
(``llvm.vector.reduce.fadd``: a sum in another order than the source's); the vector maths
libraries (Intel's SVML, glibc's libmvec ``_ZGV...``, SLEEF, AMD's libm), whose loops
differ by vector width."""

RUNTIME = re.compile(
    r"^(_?Py[A-Z_]\w*|NRT_\w+|numba_(gil_ensure|gil_release|unpickle|do_raise|"
    r"runtime_build_excinfo_struct|attempt_nocopy_reshape|complex_adaptor|parallel_for)|"
    r"get_num_threads|get_parallel_chunksize|set_parallel_chunksize|get_sched_size|"
    r"allocate_sched|deallocate_sched|do_scheduling_(un)?signed|printf|memset|memcpy|memmove)$"
    r"|^llvm\.(memset|memcpy|memmove|lifetime\.(start|end)|assume|expect|abs|[su](max|min)|"
    r"[su](add|sub|mul)\.with\.overflow|x86\.atomic|masked\.(load|store|gather|scatter)|"
    r"experimental\.noalias\.scope\.decl|stacksave|stackrestore|"
    r"vector\.reduce\.(add|mul|and|or|xor|[su](max|min)))(\.|$)")
"""Calls that do no floating-point arithmetic: CPython's C API (boxing, errors), numba's
runtime (NRT memory, the GIL, exceptions, reshapes; the parallel loops' scheduler and
its printf of a bad thread count), libc's memory copies, and LLVM's integer, memory and
masked load/store intrinsics."""


def classify(symbol: str) -> str | None:
    """Why a called external symbol is not allowed (None if it is)."""
    if DENIED.match(symbol):
        return "denied maths"
    if any(symbol == name or symbol.startswith(name + ".") for name in MATHS):
        return None
    if RUNTIME.match(symbol):
        return None
    return "on neither list (MATHS or RUNTIME: add it there, with the reason, if it is exact)"


# --- reading IR and assembly ----------------------------------------------------------------
IR_FUNCTION = re.compile(r"^define\b[^@]*@(\"[^\"]+\"|[\w.$]+)\(")
IR_DECLARE = re.compile(r"^declare\b[^@]*@(\"[^\"]+\"|[\w.$]+)\(", re.M)
ASM_LABEL = re.compile(r"^([A-Za-z_$][\w.$]*):", re.M)
ASM_SYMBOL = re.compile(r"^\s*(?:movabsq\s+\$|callq?\s+|jmpq?\s+)([A-Za-z_][\w.$]*)", re.M)
NUMBA_SYMBOL = re.compile(r"^(_ZN|cpython\.|cfunc\.|__gufunc__\.)")
"""numba's own compiled functions and their environments (mangled ``_ZN``), linked in."""


def readable(symbol: str) -> str:
    """A numba-mangled name as a dotted Python name (``_ZN9mhd_repro8portable3expB...`` ->
    ``mhd_repro.portable.exp``); other names as they are."""
    symbol = symbol.strip('"')
    prefix, _, rest = symbol.partition("_ZN")
    if not rest:
        return symbol
    parts, i = [], 0
    while i < len(rest) and rest[i].isdigit():
        j = i
        while j < len(rest) and rest[j].isdigit():
            j += 1
        n = int(rest[i:j])
        parts.append(rest[j:j + n])
        i = j + n
    name = ".".join(parts).replace("_3c", "<").replace("_3e", ">")
    return prefix + name


Finding = tuple[str, str, str, str]
"""(rule, the function the line is in, what is wrong there, the line)."""


def ir_findings(text: str) -> list[Finding]:
    """What breaks the rules in one LLVM module."""
    found = []
    declared = {m.strip('"') for m in IR_DECLARE.findall(text)}
    bad = {name: why for name in declared if (why := classify(name))}
    called = set()
    function = "<module>"
    for line in text.splitlines():
        if line.startswith("define"):
            m = IR_FUNCTION.match(line)
            function = readable(m.group(1)) if m else line[:80]
        stripped = line.strip()
        flags = FAST_MATH_INSTRUCTION.search(line)
        if flags:
            found.append(("fast-math flag", function,
                          f"{flags.group(1)} {flags.group(2).strip()}", stripped))
        attribute = FAST_MATH_ATTRIBUTE.search(line)
        if attribute:
            found.append(("fast-math attribute", function, attribute.group(0), stripped[:160]))
        if line.startswith("declare") or "@" not in line:
            continue
        fused = FUSED_INTRINSIC.search(line)
        if fused:
            found.append(("fused multiply-add", function, f"llvm.{fused.group(1)}", stripped))
        for name, why in bad.items():
            if f"@{name}(" in line or f'@"{name}"(' in line:
                called.add(name)
                found.append(("maths call", function, f"{name}: {why}", stripped))
    for name in sorted(set(bad) - called):      # declared, called through a pointer
        found.append(("maths call", "<module>", f"{name}: {bad[name]}", f"declare {name}"))
    return found


def asm_findings(text: str) -> list[Finding]:
    """What breaks the rules in one module's assembly."""
    found = []
    defined = set(ASM_LABEL.findall(text))
    function = "<module>"
    for line in text.splitlines():
        label = ASM_LABEL.match(line)
        if label:
            if not label.group(1).startswith(".L"):
                function = readable(label.group(1))
            continue
        fma = FMA_INSTRUCTION.match(line)
        if fma:
            found.append(("FMA instruction", function, fma.group(1), line.strip()))
        approximate = APPROXIMATE_INSTRUCTION.match(line)
        if approximate:
            found.append(("approximate instruction", function, approximate.group(1),
                          line.strip()))
        symbol = ASM_SYMBOL.match(line)
        if symbol and symbol.group(1) not in defined and not NUMBA_SYMBOL.match(symbol.group(1)):
            why = classify(symbol.group(1))
            if why:
                found.append(("maths call", function, f"{symbol.group(1)}: {why}",
                              line.strip()))
    return found


# --- the kernels ----------------------------------------------------------------------------
def kernel_modules() -> list[str]:
    """The package's modules that import numba (parsed, not imported: the others
    cannot define a kernel)."""
    names = []
    for info in pkgutil.walk_packages(mhd_repro.__path__, "mhd_repro."):
        if info.name.endswith(".__main__"):
            continue
        tree = ast.parse(Path(importlib.util.find_spec(info.name).origin).read_text())
        for node in ast.walk(tree):
            modules = ([a.name for a in node.names] if isinstance(node, ast.Import)
                       else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(m == "numba" or m.startswith("numba.") for m in modules):
                names.append(info.name)
                break
    return sorted(names)


def dispatchers() -> dict[str, object]:
    """'module.name' -> every numba dispatcher defined at the top of a kernel module."""
    from numba.core.registry import CPUDispatcher

    found = {}
    for name in kernel_modules():
        module = importlib.import_module(name)
        for attr, value in vars(module).items():
            if isinstance(value, CPUDispatcher) and value.py_func.__module__ == name:
                found[f"{name}.{attr}"] = value
    return found


def other_numba_kernels() -> list[str]:
    """Compiled numba objects in the kernel modules that are not ``njit`` dispatchers
    (``vectorize``, ``guvectorize``, ``cfunc``), which the checks here would not see."""
    from numba.core.ccallback import CFunc
    from numba.np.ufunc.dufunc import DUFunc
    from numba.np.ufunc.gufunc import GUFunc

    return [f"{name}.{attr}" for name in kernel_modules()
            for attr, value in vars(importlib.import_module(name)).items()
            if isinstance(value, (CFunc, DUFunc, GUFunc))]


def exercise_plant():
    """The plant, its adjoint and the closed loop, as the stages call them."""
    import numpy as np

    from mhd_repro.design import closed_loop
    from mhd_repro.design.networks import Controller
    from mhd_repro.physics import gradient, kernels, validation
    from mhd_repro.physics.plant import Plant

    config = tiny_chain.tiny_config()
    plant = Plant(config)
    rng = np.random.default_rng(0)
    groups, per = config.channel.groups, config.groups_per_section
    sections = config.channel.sensors - 1
    inlet = plant.inlet(np.full(2, 30.0), np.array([7.5, 8.0]))
    plant.run(inlet, np.full((2, groups), 11.0))                      # propagate_serial
    plant.run(np.repeat(inlet, kernels.SERIAL_BATCH // 2, 0),
              np.full((kernels.SERIAL_BATCH, groups), 11.0))          # propagate (parallel)
    plant.section(inlet, np.full((2, per), 11.0), sections - 1)
    w = plant.propagate(inlet[:1], np.full((1, groups), 11.0)).states[0]
    sigma = kernels.conductivity(w[:, 0], w[:, 3], plant.constants)     # as power_budget
    kernels.electrical_power(sigma, w[:, 1], plant.constants)
    validation.profile_data(config, groups)
    gradient.cost_gradient(plant, inlet, np.full((2, groups), 11.0))
    kernel = gradient.CostGradientKernel(plant)
    kernel.single(inlet[0], np.full(groups, 11.0))
    controllers = [Controller.new(rng, per) for _ in range(sections)]
    closed_loop.rollout(plant, controllers, inlet, 0, 0.1 * rng.standard_normal((2, sections, 5)),
                        np.ones((2, sections + 1, 4)), np.full(2, plant.beta), np.full(2, 0.5))
    closed_loop.rollout(plant, controllers, inlet, 1)
    # inline='always': compiled only inside their callers unless called alone
    c, cost_par = plant.constants, kernel.cost_par
    y = (0.02, 2400.0, 1000.0, 1e17, 0.0)
    gradient._forward_sweep(inlet[0], np.full(groups, 11.0), plant.beta, c, kernel._ys[0],
                            kernel._hs[0], kernel._gs[0])
    gradient._exit_cost(y, True, 1.0, c, cost_par)
    gradient._exit_adjoint(y, 2.0, cost_par)
    gradient._through_choke(y, 11.0, plant.beta, c, 1e-3, y, y, 2.0, cost_par)


def exercise_networks():
    """The networks, their fits, the design objective and the improvement, as the stages
    call them; the portable functions."""
    import numpy as np

    from mhd_repro import portable
    from mhd_repro.design import fitting, lbfgs, mlp, networks, objectives
    from mhd_repro.design.networks import Controller, QNetwork, SectionPredictor, ValueNetwork
    from mhd_repro.online import improvement
    from mhd_repro.physics.plant import Plant

    config = tiny_chain.tiny_config()
    rng = np.random.default_rng(0)
    plant = Plant(config)
    w = plant.inlet(np.full(70, 30.0), np.full(70, 8.0)) * rng.uniform(0.9, 1.1, (70, 4))
    controller = Controller.new(rng, config.groups_per_section)
    q, value, predictor = QNetwork.new(rng), ValueNetwork.new(rng), SectionPredictor.new(rng)
    for net in (controller, q, value, predictor):
        net.features.fit(networks.state_features(w))
    z = controller.log_alpha(w)
    controller.currents(z)
    q(w, z), value(w)
    predictor(w, z)
    x, y = rng.standard_normal((70, 9)), rng.standard_normal((70, 5))
    objective = fitting.mse_objective(predictor, x, y)
    lbfgs.minimise(objective, predictor.theta, 3)
    mlp.mse_and_gradient_rows(predictor.theta, x, y, predictor.HIDDEN, np.empty(predictor.size()))
    f = networks.state_features(w)
    for value_next in (value, None):
        design, predicted = objectives.design_problem(controller, predictor, value_next, w, z,
                                                      0.5, (1.4, 1.0, 6.0))
        design(controller.theta), predicted(controller.theta)
        objectives.design_objective_rows(
            controller.theta, controller.features(f), predictor.features(f), f, z, 0.5,
            predictor.theta, predictor.controls.mean, predictor.controls.scale,
            predictor.increment.mean, predictor.increment.scale, predictor.utility.mean,
            predictor.utility.scale, value.theta, value.features.mean, value.features.scale,
            np.zeros(1), np.ones(1), value_next is None, 1.4, 1.0, 6.0,
            np.empty(controller.size()))
    mean_q = improvement.MeanQ(controller, q, w)
    mean_q(controller.theta), mean_q.with_gradient(controller.theta)
    improvement.change(mean_q.z, z)
    # what no stage calls from Python
    portable.sigmoid(0.5), portable.exp(800.0), portable.log_array(np.ones((2, 3)))
    portable._exp_r(0.5, 1.0)
    scratch = np.empty(8)
    portable.sigmoid_into(np.ones(8), np.empty(8), scratch, 8)


def exercise_levenberg_marquardt():
    """The on-line policy evaluation's LM steps, in both spaces."""
    import numpy as np

    from mhd_repro.design.networks import QNetwork
    from mhd_repro.online import levenberg_marquardt

    rng = np.random.default_rng(0)
    q = QNetwork.new(rng)
    damping = levenberg_marquardt.Damping()
    levenberg_marquardt.step(q.theta, rng.standard_normal((30, 9)), rng.standard_normal(30),
                             q.HIDDEN, damping)                       # samples < weights
    levenberg_marquardt.fit(q.theta, rng.standard_normal((300, 9)), rng.standard_normal(300),
                            q.HIDDEN, damping, 1)                     # samples > weights


EXERCISES = {"plant": (exercise_plant, exercise_levenberg_marquardt),
             "networks": (exercise_networks,)}
"""Child process -> what it compiles; the two run side by side, ~40 s of compilation each."""


def compile_and_dump(group: str, out: Path) -> None:
    """Run one exercise in this (fresh) process and write every kernel's IR and assembly
    under ``out``, with ``index.json``."""
    from numba.core.registry import cpu_target

    for exercise in EXERCISES[group]:
        exercise()
    out.mkdir(parents=True, exist_ok=True)
    index = {"target": list(cpu_target.target_context.codegen().magic_tuple()),
             "dispatchers": {}}
    for name, dispatcher in dispatchers().items():
        entries = []
        for i, sig in enumerate(dispatcher.signatures):
            stem = f"{name}.{i}"
            (out / f"{stem}.ll").write_text(dispatcher.inspect_llvm(sig))
            (out / f"{stem}.s").write_text(dispatcher.inspect_asm(sig))
            entries.append({"signature": str(sig), "stem": stem,
                            "cache_hits": dispatcher.stats.cache_hits[sig]})
        index["dispatchers"][name] = {"signatures": entries}
    (out / "index.json").write_text(json.dumps(index, indent=1))


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    """Every kernel compiled afresh in the child processes: {'target': (triple, cpu,
    features) of each child, 'kernels': name -> [(signature, IR path, asm path,
    cache hits)]}."""
    root = tmp_path_factory.mktemp("kernel_code")

    def run(group):
        env = {**tiny_chain.base_env(root / f"numba_cache_{group}"), "NUMBA_DISABLE_JIT": "0"}
        done = subprocess.run([sys.executable, __file__, group, str(root / group)],
                              cwd=tiny_chain.ROOT, env=env, capture_output=True, text=True,
                              timeout=900)
        assert done.returncode == 0, f"{group}: {done.stderr[-3000:]}"
        return json.loads((root / group / "index.json").read_text())

    with ThreadPoolExecutor(len(EXERCISES)) as pool:
        indices = dict(zip(EXERCISES, pool.map(run, EXERCISES)))
    kernels: dict[str, list] = {}
    for group, index in indices.items():
        for name, entry in index["dispatchers"].items():
            seen = {s[0] for s in kernels.setdefault(name, [])}
            for e in entry["signatures"]:
                if e["signature"] not in seen:
                    kernels[name].append((e["signature"], root / group / f"{e['stem']}.ll",
                                          root / group / f"{e['stem']}.s", e["cache_hits"]))
    return {"target": {g: i["target"] for g, i in indices.items()}, "kernels": kernels}


def short(signature: str) -> str:
    """``(Array(float64, 2, 'C', False, aligned=True), int64)`` -> ``(float64[2d C], int64)``."""
    return re.sub(r"Array\((\w+), (\d), '(\w)', \w+, aligned=\w+\)", r"\1[\2d \3]", signature)


_FINDINGS: dict[Path, list[Finding]] = {}


def scan(compiled, kind: str, rules: tuple[str, ...]) -> list[tuple[str, Finding]]:
    """(kernel, finding) of the given rules in every compiled signature's IR (``kind``
    'll') or assembly ('s'); each file is read once for all the tests."""
    reader, column = {"ll": (ir_findings, 1), "s": (asm_findings, 2)}[kind]
    out = []
    for name, entries in sorted(compiled["kernels"].items()):
        for entry in entries:
            path = entry[column]
            if path not in _FINDINGS:
                _FINDINGS[path] = reader(path.read_text())
            out += [(name, f) for f in _FINDINGS[path] if f[0] in rules]
    return out


def fail(title: str, found: list[tuple[str, Finding]], limit: int = 15):
    """Fail with the findings grouped by the function they are in and what is wrong: how
    often, in the code of which kernels (a kernel's module holds every kernel it calls),
    and one line of each."""
    groups: dict[tuple[str, str, str], list] = {}
    for kernel, (rule, function, what, line) in found:
        group = groups.setdefault((rule, function, what), [0, [], line])
        group[0] += 1
        if kernel not in group[1]:
            group[1].append(kernel)
    lines = [f"{rule} in {function}: {what}: {n} times, in the code of {len(kernels)} "
             f"kernel(s) ({', '.join(kernels[:3])}{', ...' if len(kernels) > 3 else ''}); "
             f"e.g. `{line}`"
             for (rule, function, what), (n, kernels, line)
             in sorted(groups.items(), key=lambda item: -item[1][0])]
    more = [f"... and {len(lines) - limit} more"] if len(lines) > limit else []
    pytest.fail("\n".join([f"{title} ({len(found)} findings):", *lines[:limit], *more]),
                pytrace=False)


# --- tests ----------------------------------------------------------------------------------
def test_the_jit_options_are_exact():
    from mhd_repro import portable
    from mhd_repro.physics import kernels

    assert portable.JIT["fastmath"] is False, f"portable.JIT = {portable.JIT}"
    assert kernels.FASTMATH is False, f"physics/kernels.py: FASTMATH = {kernels.FASTMATH!r}"


def test_every_kernel_is_declared_without_fastmath():
    found = dispatchers()
    assert len(found) > 40, f"only {sorted(found)}: is the module walk broken?"
    fast = [f"{name} fastmath={d.targetoptions['fastmath']!r}" for name, d in found.items()
            if d.targetoptions.get("fastmath", False) is not False]
    assert not fast, f"kernels declared with fast-math: {', '.join(fast)}"
    others = other_numba_kernels()
    assert not others, f"numba kernels this test cannot inspect (not njit): {others}"


def test_every_kernel_was_compiled_afresh(compiled):
    missing = sorted(name for name, entries in compiled["kernels"].items() if not entries)
    if missing:
        pytest.fail("kernels with no compiled signature, so no code to check: "
                    f"{', '.join(missing)}; call them in exercise_plant, exercise_networks "
                    "or exercise_levenberg_marquardt as their stage does", pytrace=False)
    loaded = sorted(f"{name} {short(e[0])}" for name, entries in compiled["kernels"].items()
                    for e in entries if e[3])
    if loaded:
        pytest.fail(f"loaded from numba's cache, not compiled: {loaded}", pytrace=False)
    assert set(compiled["kernels"]) == set(dispatchers())


def test_no_fast_math_in_the_ir(compiled):
    found = scan(compiled, "ll", ("fast-math flag", "fast-math attribute"))
    if found:
        fail("fast-math in the kernels' LLVM IR", found)


def test_no_fused_multiply_add(compiled):
    found = scan(compiled, "ll", ("fused multiply-add",))
    if found:
        fail("llvm.fma / llvm.fmuladd in the kernels' IR", found)
    features = {group: target[2] for group, target in compiled["target"].items()}
    if not all("+fma" in f.split(",") for f in features.values()):
        pytest.skip("numba's target has no FMA: its assembly cannot show a fused "
                    "multiply-add (the IR check above still holds)")
    found = scan(compiled, "s", ("FMA instruction", "approximate instruction"))
    if found:
        fail("fused multiply-adds or approximate instructions in the kernels' assembly", found)


def test_no_maths_call_outside_the_allowlist(compiled):
    found = scan(compiled, "ll", ("maths call",)) + scan(compiled, "s", ("maths call",))
    if found:
        fail("calls outside the allowlist, in the IR and the assembly", found)


def test_the_kernels_call_what_the_allowlist_expects(compiled):
    """The allowlist is not stale in the other direction: the kernels really call glibc's
    log and numba's ldexp, and ``sqrt`` is an instruction, not a call."""
    calls = set()
    for entries in compiled["kernels"].values():
        for _, _, asm_path, _ in entries:
            calls |= {m for m in ASM_SYMBOL.findall(asm_path.read_text())
                      if not NUMBA_SYMBOL.match(m)}
    assert {"log", "numba_ldexp"} <= calls
    assert "sqrt" not in calls


IR_SAMPLE = """\
define double @_ZN9mhd_repro3pkg1fB2v1E(double %a, double %b) {
  %1 = fmul contract double %a, %b
  %2 = fadd reassoc nsz double %1, %a
  %3 = call fast double @llvm.sqrt.f64(double %2)
  %4 = call double @llvm.fmuladd.f64(double %a, double %b, double %3)
  %5 = call double @llvm.exp.f64(double %4)
  %6 = call double @tanh(double %5)
  %7 = call <4 x double> @__svml_exp4(<4 x double> %v)
  %8 = tail call fastcc double @g(double %a)
  %9 = fmul double %a, %b
  %10 = call double @llvm.log.f64(double %9)
  %11 = call double @llvm.vector.reduce.fadd.v4f64(double 0.0, <4 x double> %v)
  %12 = call i1 @llvm.expect.i1(i1 %c, i1 true)
}
declare double @llvm.fmuladd.f64(double, double, double)
declare double @llvm.exp.f64(double)
declare double @tanh(double)
declare <4 x double> @__svml_exp4(<4 x double>)
declare double @llvm.log.f64(double)
declare double @llvm.sqrt.f64(double)
declare double @llvm.vector.reduce.fadd.v4f64(double, <4 x double>)
declare i1 @llvm.expect.i1(i1, i1)
declare double @sin(double)
attributes #0 = { "unsafe-fp-math"="true" }
"""

ASM_SAMPLE = """\
_ZN9mhd_repro3pkg1fB2v1E:
\tvfmadd231sd\t%xmm1, %xmm2, %xmm0
\tvfnmsub213pd\t%ymm1, %ymm2, %ymm0
\tvfmaddsd\t%xmm1, %xmm2, %xmm3, %xmm0
\tvrsqrtps\t%ymm1, %ymm0
\tvmulsd\t%xmm1, %xmm2, %xmm0
\tvsqrtsd\t%xmm0, %xmm0, %xmm0
\tvfixupimmsd\t$0, %xmm1, %xmm2, %xmm0
\tmovabsq\t$log, %rax
\tmovabsq\t$exp, %rax
\tmovabsq\t$_ZGVdN4v_exp, %rax
\tmovabsq\t$NRT_decref, %rax
\tmovabsq\t$PyExc_TypeError, %rax
\tmovabsq\t$_ZN9mhd_repro8portable3expB3v6E, %rax
\tmovabsq\t$.LCPI0_1, %rax
\tcallq\t*%rax
\tjmp\tpow
"""


def test_the_rules_recognise_what_they_must():
    found = ir_findings(IR_SAMPLE)
    assert {f[1] for f in found if f[1] != "<module>"} == {"mhd_repro.pkg.f"}
    assert [f[2] for f in found if f[0] == "fast-math flag"] == [
        "fmul contract", "fadd reassoc nsz", "call fast"]
    assert [f[0] for f in found].count("fast-math attribute") == 1
    assert [f[2] for f in found if f[0] == "fused multiply-add"] == ["llvm.fmuladd"]
    assert sorted(f[2].split(":")[0] for f in found if f[0] == "maths call") == [
        "__svml_exp4", "llvm.exp.f64", "llvm.fmuladd.f64", "llvm.vector.reduce.fadd.v4f64",
        "sin", "tanh"]
    found = asm_findings(ASM_SAMPLE)
    assert [f[2] for f in found if f[0] == "FMA instruction"] == [
        "vfmadd231sd", "vfnmsub213pd", "vfmaddsd"]
    assert [f[2] for f in found if f[0] == "approximate instruction"] == ["vrsqrtps"]
    assert sorted(f[2].split(":")[0] for f in found if f[0] == "maths call") == [
        "_ZGVdN4v_exp", "exp", "pow"]
    assert readable("_ZN9mhd_repro8portable3expB3v62B56c8tJTIeFE") == "mhd_repro.portable.exp"
    assert readable("cfunc._ZN9mhd_repro8portable3expB3v62E") == "cfunc.mhd_repro.portable.exp"
    assert classify("llvm.fabs.v4f64") is None and classify("llvm.log10.f64")
    assert classify("llvm.x86.atomic.sub.cc.i64") is None and classify("llvm.x86.avx.rcp.ps.256")
    assert classify("llvm.expect.i1") is None and classify("llvm.exp.v4f64")
    assert classify("log1p") and classify("numba_gamma") and classify("sqrt") is None


if __name__ == "__main__":      # a child of the ``compiled`` fixture: GROUP OUT_DIR
    compile_and_dump(sys.argv[1], Path(sys.argv[2]))
