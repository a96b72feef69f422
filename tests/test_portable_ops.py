"""The portable arithmetic of ``portable.py``: its functions give numpy's (glibc's) and the
IEEE square root's bits, with correct gradients; its L-BFGS is torch's but for one
square root; and the stages' computations call no torch operation whose bits depend on
the CPU (a dispatch mode records every aten operation of a tiny design, Q init, on-line
case and the baselines)."""

import collections
import copy
import math
import traceback

import numpy as np
import pytest
import torch
import torch.optim.lbfgs as torch_lbfgs
from torch.func import jacrev, vmap
from torch.utils._python_dispatch import TorchDispatchMode

from mhd_repro import portable

from mhd_repro.design import offline, qinit
from mhd_repro.baselines import redesign, spsa
from mhd_repro.online.levenberg_marquardt import functional, jacobian
from mhd_repro.design.networks import QNetwork
from mhd_repro.online import simultaneous
from mhd_repro.online.common import Learner, case_rng, make_learner
from mhd_repro.online.results import finish

import tiny_chain

RNG = np.random.default_rng(0)
POSITIVE = np.exp(RNG.uniform(-10, 10, 5000))
WIDE = RNG.uniform(-40, 40, 5000)


# --- values -------------------------------------------------------------------------------
def test_sqrt_is_correctly_rounded():
    x = np.concatenate([RNG.uniform(1e-4, 10, 5000), POSITIVE, [0.0, 1.0, 4.0, 2.0]])
    y = portable.sqrt(torch.tensor(x))
    assert y.dtype == torch.float64
    assert [float(v) for v in y] == [math.sqrt(v) for v in x]
    assert float(portable.sqrt(torch.tensor(2.0, dtype=torch.float64))) == math.sqrt(2.0)


@pytest.mark.parametrize("name, reference, x", [
    ("exp", np.exp, WIDE), ("log", np.log, POSITIVE),
    ("sigmoid", lambda a: 1.0 / (1.0 + np.exp(-a)), WIDE)])
def test_functions_give_numpy_bits(name, reference, x):
    y = getattr(portable, name)(torch.tensor(x))
    assert y.dtype == torch.float64 and y.shape == x.shape
    assert np.array_equal(y.numpy(), reference(x))


def test_shapes_strides_and_zero_dim():
    x = torch.tensor(RNG.uniform(0.1, 5, (6, 10)))
    for f, g in ((portable.exp, np.exp), (portable.log, np.log), (portable.sqrt, np.sqrt)):
        assert np.array_equal(f(x[:, 1]).numpy(), g(x.numpy()[:, 1]))      # strided view
        assert np.array_equal(f(x.T).numpy(), g(x.numpy().T))
        assert f(x[0, 0]).shape == ()


def test_edge_values_follow_torch_quietly():
    with np.errstate(all="raise"):      # no numpy warnings or errors leak out
        assert portable.log(torch.tensor([0.0], dtype=torch.float64))[0] == -math.inf
        assert math.isnan(portable.sqrt(torch.tensor([-1.0], dtype=torch.float64))[0])
        assert portable.exp(torch.tensor([1000.0], dtype=torch.float64))[0] == math.inf
        s = portable.sigmoid(torch.tensor([-1000.0, 1000.0], dtype=torch.float64))
    assert s.tolist() == [0.0, 1.0]


def test_std_takes_a_correctly_rounded_square_root():
    """Why aten.std is allowed: its square root is the scalar IEEE one."""
    x = torch.tensor(np.exp(3 * RNG.standard_normal((300, 500))))
    assert torch.equal(x.std(0), portable.sqrt(x.var(0)))


# --- gradients ----------------------------------------------------------------------------
@pytest.mark.parametrize("name, low, high", [("exp", -3, 3), ("log", 0.1, 5),
                                             ("sqrt", 0.1, 5), ("sigmoid", -6, 6)])
def test_gradients(name, low, high):
    f = getattr(portable, name)
    x = torch.tensor(RNG.uniform(low, high, (4, 3)), requires_grad=True)
    assert torch.autograd.gradcheck(f, (x,))
    assert torch.autograd.gradgradcheck(f, (x,))
    g, = torch.autograd.grad(f(x).sum(), x)
    expected, = torch.autograd.grad(getattr(torch, name)(x).sum(), x)
    torch.testing.assert_close(g, expected, rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("name, low, high", [("exp", -40, 40), ("log", 1e-6, 1e6),
                                             ("sqrt", 1e-6, 1e6), ("sigmoid", -40, 40)])
def test_backward_gives_the_bits_of_torchs_formula(name, low, high):
    """The backward runs the derivative on numpy arrays (one numba pass for the sigmoid):
    the bits of the same formula in torch, also for the strided and expanded gradients
    that ``sum``, ``mean`` and views pass back."""
    function = getattr(portable, name)
    x = torch.tensor(RNG.uniform(low, high, (300, 7)), requires_grad=True)
    y = function(x)
    saved = y.detach() if name != "log" else x.detach()
    derivative = {"exp": lambda g, v: g * v, "log": lambda g, v: g / v,
                  "sqrt": lambda g, v: g / (2 * v), "sigmoid": lambda g, v: g * (1 - v) * v}[name]
    weights = torch.tensor(RNG.standard_normal((7, 300)))
    for outer in (lambda v: v.sum(), lambda v: v.mean(), lambda v: (v * weights.T).sum(),
                  lambda v: (v.T * weights)[:, ::2].sum()):
        probe = y.detach().requires_grad_(True)
        g_y, = torch.autograd.grad(outer(probe), probe)
        g_x, = torch.autograd.grad(outer(function(x)), x)
        assert torch.equal(g_x, derivative(g_y, saved))


def test_the_sigmoid_keeps_other_dtypes_and_their_numpy_bits():
    x = torch.tensor(RNG.uniform(-40, 40, 500), dtype=torch.float32, requires_grad=True)
    y = portable.sigmoid(x)
    a = x.detach().numpy()
    assert y.dtype == torch.float32 and np.array_equal(y.detach().numpy(), 1 / (1 + np.exp(-a)))
    y.sum().backward()
    assert x.grad.dtype == torch.float32


def test_function_transforms_work_through_them():
    x = torch.tensor(RNG.uniform(0.5, 2, (5, 3)))
    jac = jacrev(lambda v: portable.sigmoid(portable.log(v)))(x[0])
    torch.testing.assert_close(jac, jacrev(lambda v: torch.sigmoid(torch.log(v)))(x[0]))
    assert torch.equal(vmap(portable.exp)(x), portable.exp(x))


def test_closed_form_jacobian_applies_to_the_portable_sigmoid():
    net = QNetwork(torch.Generator().manual_seed(0)).net
    assert isinstance(net[1], portable.Sigmoid) and not list(net[1].parameters())
    x = torch.tensor(RNG.standard_normal((7, 9)))
    theta = torch.cat([p.detach().reshape(-1) for p in net.parameters()])
    closed = jacobian(net)(theta, x)
    torch.testing.assert_close(closed, jacrev(functional(net))(theta, x), rtol=1e-12, atol=0)


# --- L-BFGS -------------------------------------------------------------------------------
def cubic_with_math_sqrt(x1, f1, g1, x2, f2, g2):
    d1 = g1 + g2 - 3 * (f1 - f2) / (x1 - x2)
    root = math.sqrt(d1 ** 2 - g1 * g2)
    return x2 - (x2 - x1) * ((g2 + root - d1) / (g2 - g1 + 2 * root))


def test_cubic_interpolation_takes_the_correctly_rounded_root():
    """On line-search points where torch's own interpolation (``Tensor.sqrt``) lands
    elsewhere in the last bits, ours is the formula with ``math.sqrt``."""
    rng, found = np.random.default_rng(5), 0
    for _ in range(3000):
        x1, x2 = 0.0, float(rng.uniform(0.5, 2))
        f1, f2 = float(rng.standard_normal()), float(rng.standard_normal())
        g1, g2 = (torch.tensor(v, dtype=torch.float64) for v in (-abs(rng.standard_normal()),
                                                                  abs(rng.standard_normal())))
        args = (x1, f1, g1, x2, f2, g2)
        ours = portable._cubic_interpolate(*args)
        theirs = torch_lbfgs._cubic_interpolate(*args)
        expected = min(max(cubic_with_math_sqrt(*args), x1), x2)
        assert float(ours) == float(expected)
        assert float(theirs) == pytest.approx(float(expected), rel=1e-13, abs=1e-15)
        found += float(theirs) != float(expected)
    if not found:
        pytest.skip("torch's square root was correctly rounded on every point here")
    print(f"{found} of 3000 points where torch's own interpolation differs")
    bounds = (0.0, 0.5)
    assert portable._cubic_interpolate(*args, bounds=bounds) == pytest.approx(
        float(torch_lbfgs._cubic_interpolate(*args, bounds=bounds)), rel=1e-13)


def test_lbfgs_is_torchs_algorithm():
    """Same iterations and evaluations as torch's on a problem where they agree, and
    torch's own module is left as it was."""
    target = torch.tensor(RNG.standard_normal(6))

    def run(cls):
        x = torch.zeros(6, dtype=torch.float64, requires_grad=True)
        opt = cls([x], lr=1.0, max_iter=50, history_size=5, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            loss = ((x - target) ** 4).sum() + ((x[1:] - x[:-1]) ** 2).sum()
            loss.backward()
            return loss
        opt.step(closure)
        state = opt.state[x]
        return x.detach(), state["n_iter"], state["func_evals"]

    ours, theirs = run(portable.LBFGS), run(torch.optim.LBFGS)
    torch.testing.assert_close(ours[0], theirs[0], rtol=1e-10, atol=1e-12)
    assert ours[1:] == theirs[1:]
    assert torch_lbfgs._strong_wolfe.__globals__["_cubic_interpolate"] is (
        torch_lbfgs._cubic_interpolate)
    assert portable._strong_wolfe.__globals__["_cubic_interpolate"] is (
        portable._cubic_interpolate)


# --- no CPU-dependent torch operation on the results' path ---------------------------------
DENIED = {"exp", "exp2", "expm1", "log", "log1p", "log2", "log10", "sqrt", "rsqrt", "sigmoid",
          "tanh", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "asinh",
          "acosh", "atanh", "erf", "erfc", "erfinv", "lgamma", "digamma", "logit", "softplus",
          "logsumexp", "_softmax", "_log_softmax", "silu", "gelu", "elu", "mish", "hardswish",
          "norm", "linalg_vector_norm", "cdist", "logaddexp", "logaddexp2", "xlogy", "sinc",
          "polar", "special_erfcx"}
"""torch element-wise functions whose float64 result is not correctly rounded, so its bits
can follow the CPU (aten names without the in-place '_' or a '_foreach_' prefix)."""

EXACT_POWERS = {1.0, 2.0}
"""Exponents for which ``pow(x, e)`` is exact arithmetic (x, x * x); any other is libm's
``pow`` (0.5: ``sqrt``)."""


def denied(func, args) -> bool:
    name = func._schema.name.split("::")[-1].removeprefix("_foreach_")
    name = name[:-1] if name.endswith("_") and not name.startswith("_") else name
    if name == "pow":
        exponent = args[1] if len(args) > 1 else None
        return isinstance(exponent, torch.Tensor) or not isinstance(args[0], torch.Tensor) \
            or float(exponent) not in EXACT_POWERS
    return name in DENIED


class Recorder(TorchDispatchMode):
    """Counts every aten operation; remembers where each denied one was called."""

    def __init__(self):
        super().__init__()
        self.ops = collections.Counter()
        self.denied = {}

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.ops[str(func)] += 1
        if denied(func, args):
            frames = [f for f in traceback.extract_stack()[:-1]
                      if "mhd_repro" in f.filename or "torch/optim" in f.filename]
            where = " <- ".join(f"{f.filename.rsplit('/', 1)[-1]}:{f.lineno}"
                                for f in reversed(frames[-3:]))
            self.denied.setdefault(f"{func} {[a for a in args[1:2]]}", where)
        return func(*args, **(kwargs or {}))


def test_denylist_recognises_what_it_must():
    aten = torch.ops.aten
    x = torch.ones(3, dtype=torch.float64)
    assert denied(aten.sqrt.default, (x,)) and denied(aten.exp_.default, (x,))
    assert denied(aten.pow.Tensor_Scalar, (x, 0.5)) and denied(aten.pow.Tensor_Scalar, (x, 3))
    assert denied(aten.pow.Tensor_Tensor, (x, x)) and denied(aten._foreach_sqrt.default, ([x],))
    assert not denied(aten.pow.Tensor_Scalar, (x, 2)) and not denied(aten.mul.Tensor, (x, x))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The aten operations of small real stage computations: the off-line design and its
    evaluation, the Q initialisation, Case 1 (LM steps, batch fits, an improvement) and
    both baselines, on the tiny chain's config."""
    config = tiny_chain.tiny_config()
    out = tmp_path_factory.mktemp("stages")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    recorder = Recorder()
    try:
        with recorder:
            design = offline.run_design(config)
            offline.save_design(design, out / "design.pt")
            offline.evaluate(config, design.controllers)
            q_networks, _ = qinit.initialise_q_networks(config, out / "design.pt")
            qinit.save_q_networks(q_networks, out / "q_networks.pt")
            learner = make_learner(config, "simultaneous", out / "design.pt",
                                   out / "q_networks.pt", simultaneous.steps(config), 0.2)
            simultaneous.learn(learner)
            finish(learner)
            controllers, values, predictors = offline.load_design(config, out / "design.pt")
            for method in ("model_based", "spsa"):
                learner = Learner(config, method, copy.deepcopy(controllers), [], math.inf,
                                  case_rng(config, "simultaneous"), 8).start()
                if method == "model_based":
                    redesign.learn(learner, copy.deepcopy(values), copy.deepcopy(predictors))
                else:
                    spsa.learn(learner)
                finish(learner)
    finally:
        torch.set_num_threads(threads)
    return recorder


def test_stages_ran_under_the_recorder(recorded):
    ops = recorded.ops
    for op in ("aten.addmm.default", "aten.mm.default", "aten._linalg_solve_ex.default",
               "aten.std.correction", "aten.mul.Tensor"):
        assert ops[op] > 0, op


def test_stages_call_no_cpu_dependent_operation(recorded):
    assert recorded.denied == {}, "CPU-dependent torch operations on the results' path: " + \
        "; ".join(f"{op} at {where}" for op, where in recorded.denied.items())
