"""The networks of Sec. IV and spec section 4: Gaussian-basis controller (Eqs. 4-5),
Q network (Eq. 7), cost-to-go network V* (Eq. 6) and section predictor (Ref. 10).

Every network reads the raw state w = [rho, v, P, n_e] and standardises its own features
[log rho, v, log P, log n_e] with per-sensor statistics fixed from the nominal envelope,
so a network is self-contained: it can be saved, loaded and called on plant output.

A network is plain float64 arrays: its standardisation statistics and one flat weight
vector ``theta`` of a one-hidden-layer sigmoid network, evaluated and differentiated by the
numba kernels of ``mlp.py`` (why not torch modules: docs/time.md). They
are saved as arrays (``.npz``, :func:`save`), one key per array.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numba
import numpy as np

from . import mlp
from ..portable import JIT, exp, exp_array, log

N_BASIS = 5
"""N, Gaussian basis functions per section (spec section 4)."""


@numba.njit(**JIT)
def _features(w, out):
    for r in range(w.shape[0]):
        out[r, 0] = log(w[r, 0])
        out[r, 1] = w[r, 1]
        out[r, 2] = log(w[r, 2])
        out[r, 3] = log(w[r, 3])


def state_features(w: np.ndarray) -> np.ndarray:
    """(batch, 4) w -> (batch, 4) [log rho, v, log P, log n_e] (glibc's log)."""
    w = np.ascontiguousarray(w, dtype=np.float64).reshape(-1, 4)
    out = np.empty_like(w)
    with np.errstate(all="ignore"):
        _features(w, out)
    return out


def gaussian_basis(groups: int = 25, centres=(0, 6, 12, 18, 24), width: float = 6.0
                   ) -> np.ndarray:
    """phi_j(k) = exp(-((k - c_j) / width)^2), shape (groups, N) (Eq. 5's fixed layer)."""
    k = np.arange(groups, dtype=np.float64)[:, None]
    c = np.asarray(centres, dtype=np.float64)[None, :]
    return exp_array(-((k - c) / width) ** 2)


@numba.njit(**JIT)
def _statistics(x, mean, std):
    n, m = x.shape
    for c in range(m):
        s = 0.0
        for r in range(n):
            s += x[r, c]
        mean[c] = s / n
        s = 0.0
        for r in range(n):
            d = x[r, c] - mean[c]
            s += d * d
        std[c] = np.sqrt(s / (n - 1))


@dataclass
class Standardizer:
    """x -> (x - mean) / scale with fixed statistics (saved with the network)."""

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def identity(cls, size: int) -> Standardizer:
        return cls(np.zeros(size), np.ones(size))

    def fit(self, x: np.ndarray) -> Standardizer:
        """Set mean and scale from data (batch, size), both summed in row order; the
        scale is the sample standard deviation, and a constant feature keeps scale 1."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        if len(x) < 2:
            raise ValueError(f"standardisation statistics need at least 2 samples, got {len(x)}")
        mean, std = np.empty(x.shape[1]), np.empty(x.shape[1])
        _statistics(x, mean, std)
        self.mean = mean
        self.scale = np.where(std > 1e-9 * (1 + np.abs(mean)), std, 1.0)
        return self

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return (x - self.mean) / self.scale

    def inverse(self, x: np.ndarray) -> np.ndarray:
        return x * self.scale + self.mean


@dataclass
class Network:
    """A one-hidden-layer sigmoid network (``mlp.py``) with its standardisers; subclasses
    set the sizes and name the standardisers (fields of type :class:`Standardizer`)."""

    INPUTS: ClassVar[int]
    HIDDEN: ClassVar[int]
    OUTPUTS: ClassVar[int]
    theta: np.ndarray

    @classmethod
    def size(cls) -> int:
        return mlp.size(cls.INPUTS, cls.HIDDEN, cls.OUTPUTS)

    @classmethod
    def new(cls, rng: np.random.Generator, **kwargs):
        """Initial weights (``mlp.init``) drawn from ``rng``, identity standardisers."""
        stats = {f.name: Standardizer.identity(f.metadata["size"])
                 for f in dataclasses.fields(cls) if "size" in f.metadata}
        return cls(mlp.init(rng, cls.INPUTS, cls.HIDDEN, cls.OUTPUTS), **stats, **kwargs)

    def net(self, x: np.ndarray, theta: np.ndarray | None = None) -> np.ndarray:
        """The trainable layers on standardised inputs x (batch, INPUTS): (batch, OUTPUTS)."""
        return mlp.evaluate(self.theta if theta is None else theta, x, self.HIDDEN, self.OUTPUTS)

    def copy(self):
        return dataclasses.replace(self, theta=self.theta.copy())

    # -- saving -------------------------------------------------------------------------
    def arrays(self) -> dict[str, np.ndarray]:
        out = {"theta": self.theta}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Standardizer):
                out[f"{f.name}.mean"], out[f"{f.name}.scale"] = value.mean, value.scale
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], **kwargs):
        stats = {f.name: Standardizer(np.array(arrays[f"{f.name}.mean"]),
                                      np.array(arrays[f"{f.name}.scale"]))
                 for f in dataclasses.fields(cls) if "size" in f.metadata}
        theta = np.array(arrays["theta"], dtype=np.float64)
        if theta.shape != (cls.size(),):
            raise ValueError(f"{cls.__name__}: {theta.size} weights, expected {cls.size()}")
        return cls(theta, **stats, **kwargs)


def _standardizer(size: int):
    return field(default=None, metadata={"size": size})


@dataclass
class Controller(Network):
    """Controller i (Eqs. 4-5): w_i -> alpha_i = exp(z) -> 25 beam currents.

    The sigmoid layer (10) and the linear layer to z train; the Gaussian layer phi_j(k)
    is fixed. ``log_alpha`` is what the Q network reads.
    """

    INPUTS, HIDDEN, OUTPUTS = 4, 10, N_BASIS
    features: Standardizer = _standardizer(4)
    basis: np.ndarray = field(default_factory=gaussian_basis)
    """(groups, N) the fixed Gaussian layer."""
    current_max: float = 500.0

    @classmethod
    def new(cls, rng, groups: int = 25, current_max: float = 500.0):
        return super().new(rng, basis=gaussian_basis(groups), current_max=current_max)

    def inputs(self, w: np.ndarray) -> np.ndarray:
        """(batch, 4) w -> (batch, 4) standardised features, the trainable layers' input."""
        return self.features(state_features(w))

    def log_alpha(self, w: np.ndarray, theta: np.ndarray | None = None) -> np.ndarray:
        """(batch, 4) w -> (batch, N) z = log alpha."""
        return self.net(self.inputs(w), theta)

    def currents(self, log_alpha: np.ndarray) -> np.ndarray:
        """(batch, N) log alpha -> (batch, groups) j_b = min(sum_j alpha_j phi_j(k), max),
        A/m^2 (Eq. 4; :func:`basis_currents`)."""
        return basis_currents(log_alpha, self.basis, self.current_max)

    @classmethod
    def from_arrays(cls, arrays, groups: int = 25, current_max: float = 500.0):
        return super().from_arrays(arrays, basis=gaussian_basis(groups),
                                   current_max=current_max)


@numba.njit(**JIT)
def currents_row(z, basis, current_max, out):
    """One row of Eq. 4: out[k] = min(sum_j exp(z_j) phi_j(k), current_max)."""
    groups, n = basis.shape
    alpha = np.empty(n)
    for j in range(n):
        alpha[j] = exp(z[j])
    for k in range(groups):
        s = 0.0
        for j in range(n):
            s = s + alpha[j] * basis[k, j]
        out[k] = min(s, current_max)


@numba.njit(**JIT)
def _currents(z, basis, current_max, out):
    for r in range(z.shape[0]):
        currents_row(z[r], basis, current_max, out[r])


def basis_currents(log_alpha: np.ndarray, basis: np.ndarray, current_max: float) -> np.ndarray:
    """(batch, N) log alpha -> (batch, groups) currents min(sum_j alpha_j phi_j(k), max),
    A/m^2 (Eq. 4; the sum in j order, the rollout kernel's ``currents_row``)."""
    z = np.ascontiguousarray(log_alpha, dtype=np.float64).reshape(-1, basis.shape[1])
    out = np.empty((len(z), len(basis)))
    _currents(z, np.ascontiguousarray(basis, dtype=np.float64), float(current_max), out)
    return out


@dataclass
class QNetwork(Network):
    """Q network i: (w_i, log alpha_i) -> cost-to-go from sensor i (Eq. 7), sigmoid layer of 20."""

    INPUTS, HIDDEN, OUTPUTS = 4 + N_BASIS, 20, 1
    features: Standardizer = _standardizer(4)
    controls: Standardizer = _standardizer(N_BASIS)
    target: Standardizer = _standardizer(1)

    def inputs(self, w: np.ndarray, log_alpha: np.ndarray) -> np.ndarray:
        """(batch, 4 + N) standardised (w, log alpha), the trainable layers' input (fits
        compute it once: the statistics are fixed while the weights train)."""
        return np.concatenate([self.features(state_features(w)), self.controls(log_alpha)], 1)

    def standardised(self, w: np.ndarray, log_alpha: np.ndarray) -> np.ndarray:
        """Output in standardised target units, (batch,)."""
        return self.net(self.inputs(w, log_alpha))[:, 0]

    def __call__(self, w: np.ndarray, log_alpha: np.ndarray) -> np.ndarray:
        """(batch,) Q in cost units."""
        return self.target.inverse(self.standardised(w, log_alpha)[:, None])[:, 0]


@dataclass
class ValueNetwork(Network):
    """V*(i): w_i -> optimal cost-to-go from sensor i (Eq. 6), sigmoid layer of 20."""

    INPUTS, HIDDEN, OUTPUTS = 4, 20, 1
    features: Standardizer = _standardizer(4)
    target: Standardizer = _standardizer(1)

    def inputs(self, w: np.ndarray) -> np.ndarray:
        """(batch, 4) standardised features, the trainable layers' input."""
        return self.features(state_features(w))

    def standardised(self, w: np.ndarray) -> np.ndarray:
        return self.net(self.inputs(w))[:, 0]

    def __call__(self, w: np.ndarray) -> np.ndarray:
        return self.target.inverse(self.standardised(w)[:, None])[:, 0]


@dataclass
class SectionPredictor(Network):
    """Ref. 10's model of section i: (w_i, log alpha_i) -> (w_{i+1}, U_i).

    Predicts standardised increments of the state features and the standardised section
    utility (the integral of Eq. 3 over the section; exit terms are V*(5)'s).
    """

    INPUTS, HIDDEN, OUTPUTS = 4 + N_BASIS, 30, 5
    features: Standardizer = _standardizer(4)
    controls: Standardizer = _standardizer(N_BASIS)
    increment: Standardizer = _standardizer(4)
    utility: Standardizer = _standardizer(1)

    inputs = QNetwork.inputs

    def standardised(self, w: np.ndarray, log_alpha: np.ndarray) -> np.ndarray:
        """(batch, 5): standardised feature increments and utility."""
        return self.net(self.inputs(w, log_alpha))

    def next_features(self, w: np.ndarray, out: np.ndarray) -> np.ndarray:
        """(batch, 4) the features at the next sensor from the standardised output."""
        return state_features(w) + self.increment.inverse(out[:, :4])

    def __call__(self, w: np.ndarray, log_alpha: np.ndarray):
        """Returns (w_next (batch, 4), utility (batch,))."""
        out = self.standardised(w, log_alpha)
        return features_state(self.next_features(w, out)), self.utility.inverse(out[:, 4:])[:, 0]


def features_state(f: np.ndarray) -> np.ndarray:
    """(batch, 4) features [log rho, v, log P, log n_e] -> w (``portable.exp``)."""
    w = exp_array(f)
    w[:, 1] = f[:, 1]
    return w


# --- saving -------------------------------------------------------------------------------
def save(path: Path, **groups: list[Network]) -> None:
    """Lists of networks into one ``.npz``: keys ``<group>/count`` and
    ``<group>/<index>/<array>``."""
    arrays = {}
    for name, nets in groups.items():
        arrays[f"{name}/count"] = np.array(len(nets))
        for i, net in enumerate(nets):
            arrays.update({f"{name}/{i}/{key}": value for key, value in net.arrays().items()})
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def load(path: Path, **kinds) -> dict[str, list]:
    """The lists saved by :func:`save`: ``kinds`` maps each group to a function of its
    arrays (e.g. ``Controller.from_arrays``); a group missing from the file is an error."""
    with np.load(path) as data:
        arrays = {key: data[key] for key in data.files}
    out = {}
    for name, make in kinds.items():
        if f"{name}/count" not in arrays:
            raise ValueError(f"{path}: no '{name}' networks (keys: {sorted(arrays)[:6]}...)")
        out[name] = [make({k[len(f"{name}/{i}/"):]: v for k, v in arrays.items()
                           if k.startswith(f"{name}/{i}/")})
                     for i in range(int(arrays[f"{name}/count"]))]
    return out
