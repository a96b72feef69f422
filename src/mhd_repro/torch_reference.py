"""The networks in torch: the formulation the numba kernels replaced, kept as their oracle.

No workflow stage imports this module (SAC's aside, none imports torch). The tests check
every hand-written derivative of the kernels against ``torch.autograd`` of the functions
below, and ``mhd-repro bench`` times the kernels against them in one process. Each
function takes the kernels' arrays (the flat weights of ``design/mlp.py``, standardised
inputs) and returns float64 tensors; the derivatives are torch's own.
"""

from __future__ import annotations

import numpy as np
import torch

from .design import mlp
from .design.objectives import TRUST_WEIGHT

DTYPE = torch.float64


def tensor(x) -> torch.Tensor:
    """An array as a float64 tensor (a copy)."""
    return torch.tensor(np.asarray(x, dtype=np.float64), dtype=DTYPE)


def mlp_forward(theta: torch.Tensor, x: torch.Tensor, inputs: int, hidden: int,
                outputs: int) -> torch.Tensor:
    """(n, outputs) y = W2 sigmoid(W1 x + b1) + b2 of the flat weights (``mlp.layers``)."""
    w1, b1, w2, b2 = mlp.layers(theta, inputs, hidden, outputs)
    return torch.sigmoid(x @ w1.T + b1) @ w2.T + b2


def mse(theta: torch.Tensor, x: torch.Tensor, target: torch.Tensor, hidden: int
        ) -> torch.Tensor:
    """Mean squared error of the network against targets (``mlp.mse_and_gradient``)."""
    return ((mlp_forward(theta, x, x.shape[1], hidden, target.shape[1]) - target) ** 2).mean()


def jacobian(theta: torch.Tensor, x: torch.Tensor, hidden: int) -> torch.Tensor:
    """dy/dtheta (n, size) of a one-output network (``mlp.jacobian``), by ``jacrev``."""
    return torch.func.jacrev(lambda th: mlp_forward(th, x, x.shape[1], hidden, 1)[:, 0])(theta)


def lm_step(theta: torch.Tensor, x: torch.Tensor, y: torch.Tensor, hidden: int, mu: float
            ) -> torch.Tensor:
    """The damped Gauss-Newton step -(J^T J + mu I)^-1 J^T r by torch's solve."""
    jac = jacobian(theta, x, hidden)
    r = mlp_forward(theta, x, x.shape[1], hidden, 1)[:, 0] - y
    eye = torch.eye(len(theta), dtype=DTYPE)
    return torch.linalg.solve(jac.T @ jac + mu * eye, -(jac.T @ r))


def features(w: torch.Tensor) -> torch.Tensor:
    """[log rho, v, log P, log n_e] of states (n, 4)."""
    return torch.stack([torch.log(w[:, 0]), w[:, 1], torch.log(w[:, 2]), torch.log(w[:, 3])], 1)


def standardise(x: torch.Tensor, s) -> torch.Tensor:
    """(x - mean) / scale with a ``networks.Standardizer``'s statistics."""
    return (x - tensor(s.mean)) / tensor(s.scale)


def mean_q(theta: torch.Tensor, controller, q, w: np.ndarray) -> torch.Tensor:
    """mean over states w of Q_i(w, ctrl_i(w; theta)) (``online/improvement.mean_q``)."""
    f = features(tensor(w))
    z = mlp_forward(theta, standardise(f, controller.features), 4, controller.HIDDEN,
                    controller.OUTPUTS)
    x = torch.cat([standardise(f, q.features), standardise(z, q.controls)], 1)
    qs = mlp_forward(tensor(q.theta), x, q.INPUTS, q.HIDDEN, 1)
    return (qs * tensor(q.target.scale) + tensor(q.target.mean)).mean()


def design_objective(theta: torch.Tensor, controller, predictor, value_next, w: np.ndarray,
                     centre: np.ndarray, radius: float, exit_cost: tuple[float, float, float]
                     ) -> torch.Tensor:
    """The controller design's objective (``objectives.design_objective``): the predicted
    U_i + V*(i+1) (or the exit cost, ``value_next`` None) plus the trust-region penalty."""
    f = features(tensor(w))
    z = mlp_forward(theta, standardise(f, controller.features), 4, controller.HIDDEN,
                    controller.OUTPUTS)
    x = torch.cat([standardise(f, predictor.features), standardise(z, predictor.controls)], 1)
    out = mlp_forward(tensor(predictor.theta), x, predictor.INPUTS, predictor.HIDDEN, 5)
    f_next = f + (out[:, :4] * tensor(predictor.increment.scale)
                  + tensor(predictor.increment.mean))
    u = out[:, 4] * tensor(predictor.utility.scale)[0] + tensor(predictor.utility.mean)[0]
    if value_next is None:
        gamma, p1, target = exit_cost
        mach = f_next[:, 1] / torch.sqrt(gamma * torch.exp(f_next[:, 2])
                                         / torch.exp(f_next[:, 0]))
        v = p1 * (mach - target) ** 2
    else:
        vs = mlp_forward(tensor(value_next.theta), standardise(f_next, value_next.features),
                         4, value_next.HIDDEN, 1)[:, 0]
        v = vs * tensor(value_next.target.scale)[0] + tensor(value_next.target.mean)[0]
    outside = torch.relu((z - tensor(centre)).abs() - radius)
    return (u + v).mean() + TRUST_WEIGHT * outside.pow(2).sum(1).mean()


# --- the rest of the torch formulation, for ``mhd-repro bench`` ----------------------------
# What the learner, the Q initialisation and the off-line design computed in torch before
# the kernels (the code at the commit before them), on the kernels' arrays: the bench
# patches these in for the duration of its torch timings (``bench_stages.py``).

def closed_form_jacobian(theta: torch.Tensor, x: torch.Tensor, hidden: int) -> torch.Tensor:
    """dy/dtheta (n, size) of a one-output network, the chain rule written out in torch
    operations (the torch learner's closed form; :func:`jacobian` is ``jacrev``'s)."""
    w1, b1, w2, _ = mlp.layers(theta, x.shape[1], hidden, 1)
    h = torch.sigmoid(x @ w1.T + b1)                                  # (n, hidden)
    d_pre = w2[0] * h * (1 - h)                   # d y / d (W1 x + b1), (n, hidden)
    d_w1t = (x[:, :, None] * d_pre[:, None, :]).reshape(len(x), -1)  # W1^T row-major
    return torch.cat([d_w1t, d_pre, h, torch.ones(len(x), 1, dtype=DTYPE)], 1)


def damped_step(jac: torch.Tensor, r: torch.Tensor):
    """mu -> -(J^T J + mu I)^-1 J^T r by torch's solve, as the torch learner solved it: in
    sample space, J^T (J J^T + mu I)^-1 (-r), an m x m system, with fewer samples m than
    weights (the semi-batch window), else in weight space."""
    sample_space = len(jac) < jac.shape[1]
    gram, rhs = (jac @ jac.T, r) if sample_space else (jac.T @ jac, jac.T @ r)
    eye = torch.eye(len(gram), dtype=DTYPE)

    def step(mu: float) -> torch.Tensor:
        solved = torch.linalg.solve(gram + mu * eye, -rhs)
        return jac.T @ solved if sample_space else solved
    return step


def lm_iteration(theta: torch.Tensor, x: torch.Tensor, y: torch.Tensor, hidden: int,
                 mu: float, floor: float, ceiling: float, max_tries: int
                 ) -> tuple[torch.Tensor, bool, float]:
    """One Levenberg-Marquardt step on sum (f(theta, x) - y)^2 of a one-output network
    (``levenberg_marquardt.lm_step``'s rule): on rejection mu grows x10 and the step is
    retried up to ``max_tries`` times, on acceptance mu shrinks /10, not below ``floor``.
    Returns (theta, accepted, mu)."""
    r = mlp_forward(theta, x, x.shape[1], hidden, 1)[:, 0] - y
    loss = float(r @ r)
    step = damped_step(closed_form_jacobian(theta, x, hidden), r)
    for _ in range(max_tries):
        candidate = theta + step(mu)
        r_new = mlp_forward(candidate, x, x.shape[1], hidden, 1)[:, 0] - y
        if float(r_new @ r_new) < loss:
            return candidate, True, max(mu / 10.0, floor)
        mu = min(mu * 10.0, ceiling)
    return theta, False, mu


def lbfgs(loss, theta: np.ndarray, iterations: int) -> tuple[np.ndarray, int]:
    """Minimise ``loss`` (a function of the flat weights, a tensor) from ``theta`` by
    ``torch.optim.LBFGS`` with the off-line fits' settings (``fitting.minimise``: strong
    Wolfe, history 20, tolerances 1e-10 on the gradient and 1e-14 on the change).
    Returns (the final weights, the number of loss evaluations)."""
    flat = tensor(theta).requires_grad_(True)
    opt = torch.optim.LBFGS([flat], lr=1.0, max_iter=iterations, history_size=20,
                            tolerance_grad=1e-10, tolerance_change=1e-14,
                            line_search_fn="strong_wolfe")

    def closure():
        opt.zero_grad()
        value = loss(flat)
        value.backward()
        return value

    opt.step(closure)
    return flat.detach().numpy().copy(), int(opt.state[flat]["func_evals"])


def log_alpha(theta: torch.Tensor, controller, w: torch.Tensor) -> torch.Tensor:
    """(n, N) controller i's log alpha at states w (n, 4) (``Controller.log_alpha``)."""
    return mlp_forward(theta, standardise(features(w), controller.features), 4,
                       controller.HIDDEN, controller.OUTPUTS)


def currents(controller, z: torch.Tensor) -> torch.Tensor:
    """(n, groups) min(sum_j exp(z_j) phi_j(k), current_max), A/m^2 (Eq. 4)."""
    return torch.clamp(torch.exp(z) @ tensor(controller.basis).T, max=controller.current_max)


def improvement_objective(theta: torch.Tensor, controller, q, w: np.ndarray
                          ) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean over states w of Q_i(w, ctrl_i(w; theta)), ctrl_i's log alpha (n, N)):
    :func:`mean_q` and the log alpha the improvement's step limit reads."""
    f = features(tensor(w))
    z = mlp_forward(theta, standardise(f, controller.features), 4, controller.HIDDEN,
                    controller.OUTPUTS)
    x = torch.cat([standardise(f, q.features), standardise(z, q.controls)], 1)
    qs = mlp_forward(tensor(q.theta), x, q.INPUTS, q.HIDDEN, 1)
    return (qs * tensor(q.target.scale) + tensor(q.target.mean)).mean(), z


def rollout(plant, controllers, state: np.ndarray, start: int = 0,
            log_alpha_offset: np.ndarray | None = None,
            sensor_noise: np.ndarray | None = None, beta: np.ndarray | None = None,
            load_factor: np.ndarray | None = None, stop: int | None = None):
    """``closed_loop.rollout`` (same arguments, same ``Rollout``) as it was flown before
    its kernel: section by section over the batch, controller i in torch on the readings
    of the passes still flying (:func:`log_alpha`, :func:`currents`), then the plant's
    section i for those passes (``kernels.sections``, the code of ``Plant.section``), each
    pass with its own recombination coefficient and load factor; sections ``start`` to
    ``stop`` - 1 (default: to the exit)."""
    from .design.closed_loop import Rollout
    from .physics import kernels

    sections = len(controllers)
    per = plant.config.groups_per_section
    state = np.atleast_2d(np.asarray(state, dtype=np.float64))
    batch = len(state)
    n = controllers[0].basis.shape[1]
    states = np.full((batch, sections + 1, 4), np.nan)
    log_alphas = np.full((batch, sections, n), np.nan)
    applied = np.full((batch, sections * per), np.nan)
    utility = np.full((batch, sections), np.nan)
    choked = np.zeros(batch, bool)
    x_choke = np.full(batch, np.nan)
    states[:, start] = state
    alive = np.all(np.isfinite(state), axis=1)
    beta = np.full(batch, plant.beta) if beta is None else np.asarray(beta, dtype=np.float64)
    load = (np.full(batch, plant.config.channel.load_factor) if load_factor is None
            else np.asarray(load_factor, dtype=np.float64))
    for i in range(start, sections if stop is None else stop):
        rows = np.flatnonzero(alive)
        if len(rows) == 0:
            break
        w = states[rows, i]
        read = w if sensor_noise is None else w * sensor_noise[rows, i]
        with torch.no_grad():
            z = log_alpha(tensor(controllers[i].theta), controllers[i], tensor(read))
            if log_alpha_offset is not None:
                z = z + tensor(log_alpha_offset[rows, i])
            j = plant.clip_currents(currents(controllers[i], z).numpy())
        z = z.numpy()
        w_next, u = np.empty((len(rows), 4)), np.empty(len(rows))
        ch, xc = np.zeros(len(rows), bool), np.empty(len(rows))
        for k in np.unique(load[rows]):             # the load factor is a plant constant
            pick = np.flatnonzero(load[rows] == k)
            c = plant.constants.copy()
            c[kernels.K] = k
            out = (np.empty((len(pick), 4)), np.empty(len(pick)), np.zeros(len(pick), bool),
                   np.empty(len(pick)))
            kernels.sections(np.ascontiguousarray(w[pick]), np.ascontiguousarray(j[pick]),
                             np.ascontiguousarray(beta[rows][pick]), c, plant.exit_constants,
                             plant.section_start(i), i == sections - 1, *out)
            w_next[pick], u[pick], ch[pick], xc[pick] = out
        log_alphas[rows, i] = z
        applied[rows, i * per:(i + 1) * per] = j
        utility[rows, i] = u
        states[rows, i + 1] = w_next
        choked[rows[ch]] = True
        x_choke[rows[ch]] = xc[ch]
        alive[rows[ch]] = False
    sensed = None if sensor_noise is None else states * sensor_noise
    return Rollout(states, log_alphas, applied, utility, choked, x_choke, start, sensed)
