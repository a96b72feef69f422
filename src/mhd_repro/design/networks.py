"""The networks of Sec. IV and spec section 4: Gaussian-basis controller (Eqs. 4-5),
Q network (Eq. 7), cost-to-go network V* (Eq. 6) and section predictor (Ref. 10).

Every network reads the raw state w = [rho, v, P, n_e] and standardises its own features
[log rho, v, log P, log n_e] with per-sensor statistics fixed from the nominal envelope,
so a network is self-contained: it can be saved, loaded and called on plant output.
Everything is float64: the nets are tiny and float32 round-off showed up in the last
digits of Q differences the improvement step follows.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .. import portable

DTYPE = torch.float64
N_BASIS = 5
"""N, Gaussian basis functions per section (spec section 4)."""


def tensor(x) -> torch.Tensor:
    """An array (or nested lists) as a float64 tensor."""
    return torch.as_tensor(np.ascontiguousarray(x), dtype=DTYPE)


def state_features(w: torch.Tensor) -> torch.Tensor:
    """(batch, 4) w -> (batch, 4) [log rho, v, log P, log n_e]."""
    logs = portable.log(w[:, [0, 2, 3]])           # one call: element-wise, the same bits
    return torch.stack([logs[:, 0], w[:, 1], logs[:, 1], logs[:, 2]], 1)


def gaussian_basis(groups: int = 25, centres=(0, 6, 12, 18, 24), width: float = 6.0
                   ) -> torch.Tensor:
    """phi_j(k) = exp(-((k - c_j) / width)^2), shape (groups, N) (Eq. 5's fixed layer)."""
    k = torch.arange(groups, dtype=DTYPE)[:, None]
    c = torch.as_tensor(centres, dtype=DTYPE)[None, :]
    return portable.exp(-((k - c) / width) ** 2)


class Standardizer(nn.Module):
    """x -> (x - mean) / scale with fixed statistics (buffers, saved with the net)."""

    def __init__(self, size: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(size, dtype=DTYPE))
        self.register_buffer("scale", torch.ones(size, dtype=DTYPE))

    def fit(self, x: torch.Tensor) -> "Standardizer":
        """Set mean and scale from data (batch, size); a constant feature keeps scale 1."""
        std = x.std(0)
        self.mean.copy_(x.mean(0))
        self.scale.copy_(torch.where(std > 1e-9 * (1 + x.mean(0).abs()), std,
                                     torch.ones_like(std)))
        return self

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.scale

    def inverse(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.scale + self.mean


def _mlp(inputs: int, hidden: int, outputs: int, generator: torch.Generator) -> nn.Sequential:
    net = nn.Sequential(nn.Linear(inputs, hidden, dtype=DTYPE), portable.Sigmoid(),
                        nn.Linear(hidden, outputs, dtype=DTYPE))
    with torch.no_grad():
        for layer in (net[0], net[2]):
            bound = 1.0 / np.sqrt(layer.in_features)
            layer.weight.uniform_(-bound, bound, generator=generator)
            layer.bias.uniform_(-bound, bound, generator=generator)
    return net


class Controller(nn.Module):
    """Controller i (Eqs. 4-5): w_i -> alpha_i = exp(z) -> 25 beam currents.

    The sigmoid layer (10) and the linear layer to z train; the Gaussian layer phi_j(k)
    is a fixed buffer. ``log_alpha`` is what the Q network reads.
    """

    def __init__(self, generator: torch.Generator, hidden: int = 10, groups: int = 25,
                 current_max: float = 500.0):
        super().__init__()
        self.features = Standardizer(4)
        self.net = _mlp(4, hidden, N_BASIS, generator)
        self.register_buffer("basis", gaussian_basis(groups))
        self.current_max = current_max

    def inputs(self, w: torch.Tensor) -> torch.Tensor:
        """(batch, 4) w -> (batch, 4) standardised features, the trainable layers' input."""
        return self.features(state_features(w))

    def log_alpha(self, w: torch.Tensor) -> torch.Tensor:
        """(batch, 4) w -> (batch, N) z = log alpha."""
        return self.net(self.inputs(w))

    def currents(self, log_alpha: torch.Tensor) -> torch.Tensor:
        """(batch, N) log alpha -> (batch, groups) j_b = sum_j alpha_j phi_j(k), A/m^2 (Eq. 4)."""
        return torch.clamp(portable.exp(log_alpha) @ self.basis.T, max=self.current_max)

    def forward(self, w: torch.Tensor) -> torch.Tensor:
        return self.currents(self.log_alpha(w))


class QNetwork(nn.Module):
    """Q network i: (w_i, log alpha_i) -> cost-to-go from sensor i (Eq. 7), sigmoid layer of 20."""

    def __init__(self, generator: torch.Generator, hidden: int = 20):
        super().__init__()
        self.features = Standardizer(4)
        self.controls = Standardizer(N_BASIS)
        self.target = Standardizer(1)
        self.net = _mlp(4 + N_BASIS, hidden, 1, generator)

    def inputs(self, w: torch.Tensor, log_alpha: torch.Tensor) -> torch.Tensor:
        """(batch, 4 + N) standardised (w, log alpha), the trainable layers' input (fits
        compute it once: the statistics are fixed while the weights train)."""
        return torch.cat([self.features(state_features(w)), self.controls(log_alpha)], 1)

    def standardised(self, w: torch.Tensor, log_alpha: torch.Tensor) -> torch.Tensor:
        """Output in standardised target units, (batch,)."""
        return self.net(self.inputs(w, log_alpha))[:, 0]

    def forward(self, w: torch.Tensor, log_alpha: torch.Tensor) -> torch.Tensor:
        """(batch,) Q in cost units."""
        return self.target.inverse(self.standardised(w, log_alpha)[:, None])[:, 0]


class ValueNetwork(nn.Module):
    """V*(i): w_i -> optimal cost-to-go from sensor i (Eq. 6), sigmoid layer of 20."""

    def __init__(self, generator: torch.Generator, hidden: int = 20):
        super().__init__()
        self.features = Standardizer(4)
        self.target = Standardizer(1)
        self.net = _mlp(4, hidden, 1, generator)

    def inputs(self, w: torch.Tensor) -> torch.Tensor:
        """(batch, 4) standardised features, the trainable layers' input."""
        return self.features(state_features(w))

    def standardised(self, w: torch.Tensor) -> torch.Tensor:
        return self.net(self.inputs(w))[:, 0]

    def forward(self, w: torch.Tensor) -> torch.Tensor:
        return self.target.inverse(self.standardised(w)[:, None])[:, 0]


class SectionPredictor(nn.Module):
    """Ref. 10's model of section i: (w_i, log alpha_i) -> (w_{i+1}, U_i).

    Predicts standardised increments of the state features and the standardised section
    utility (the integral of Eq. 3 over the section; exit terms are V*(5)'s).
    """

    def __init__(self, generator: torch.Generator, hidden: int = 30):
        super().__init__()
        self.features = Standardizer(4)
        self.controls = Standardizer(N_BASIS)
        self.increment = Standardizer(4)
        self.utility = Standardizer(1)
        self.net = _mlp(4 + N_BASIS, hidden, 5, generator)

    inputs = QNetwork.inputs

    def standardised(self, w: torch.Tensor, log_alpha: torch.Tensor) -> torch.Tensor:
        """(batch, 5): standardised feature increments and utility."""
        return self.net(self.inputs(w, log_alpha))

    def forward(self, w: torch.Tensor, log_alpha: torch.Tensor):
        """Returns (w_next (batch, 4), utility (batch,))."""
        out = self.standardised(w, log_alpha)
        f_next = state_features(w) + self.increment.inverse(out[:, :4])
        w_next = torch.stack([portable.exp(f_next[:, 0]), f_next[:, 1],
                              portable.exp(f_next[:, 2]), portable.exp(f_next[:, 3])], 1)
        return w_next, self.utility.inverse(out[:, 4:])[:, 0]
