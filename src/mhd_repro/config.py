"""Typed experiment configuration, loaded once from ``config/config.yaml`` and validated
against ``workflow/schemas/config.schema.yaml`` (the same schema the Snakefile uses)."""

from __future__ import annotations

import atexit
import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import jsonschema
import yaml

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = REPO_ROOT / "config" / "config.yaml"
SCHEMA = REPO_ROOT / "workflow" / "schemas" / "config.schema.yaml"

PLANT_SECTIONS = ("channel", "gas", "plasma", "limits", "actual_plant", "cost", "integrator")
"""The sections every plant computation reads (a stage's CONFIG_SECTIONS starts with them)."""

SECTION_LOG = "MHD_REPRO_SECTION_LOG"
"""Environment variable: a file to which a process appends, at exit, the top-level config
sections it read (one per line). Set by tests/test_config_sections.py, which runs every
stage so and fails if a stage reads a section its rule does not track."""


class ConfigError(ValueError):
    """A config value is missing or out of range; the message names the key."""


@dataclass(frozen=True)
class Channel:
    length: float
    """L, channel length, m."""
    groups: int
    """Number of piecewise-constant beam-current values along the channel."""
    sensors: int
    """Equally spaced sensors including inlet and exit (sections = sensors - 1)."""
    area: float
    """A, channel cross-section, m^2 (constant)."""
    beam_path: float
    """Z, beam path across the channel, m."""
    magnetic_field: float
    """B, T."""
    load_factor: float
    """k, Faraday generator load factor."""
    group_beam_area: float
    """a_g, area one beam group covers, m^2 (beam current I_b = j_b a_g)."""


@dataclass(frozen=True)
class Gas:
    gamma: float
    """Ratio of specific heats."""
    gas_constant: float
    """R, J/(kg K)."""


@dataclass(frozen=True)
class Plasma:
    beam_energy: float
    """eps_b, beam electron energy, V."""
    ion_pair_energy: float
    """Y, energy per ion pair, eV."""
    recombination: float
    """beta, dissociative recombination coefficient of the nominal model, m^3/s."""
    mobility_density: float
    """muN, electron mobility times number density, 1/(V m s)."""
    inlet_electron_density: float
    """n_e at the inlet, 1/m^3."""


@dataclass(frozen=True)
class Limits:
    choke_mach: float
    """M_choke: the pass ends if M falls to this."""
    current_min: float
    """Lower bound of the beam current density j_b, A/m^2."""
    current_max: float
    """Upper bound of j_b, A/m^2."""


@dataclass(frozen=True)
class ActualPlant:
    recombination_factor: float
    """beta_actual / beta_nominal: the model error of spec section 2."""


@dataclass(frozen=True)
class Cost:
    exit_mach_target: float
    """M_e, prescribed exit Mach number."""
    p1: float
    """Weight of the exit-Mach error (Table I)."""
    q1: float
    """Weight of the net-power term, per J/kg (Table I)."""
    r1: float
    """Weight of the beam-current term, per A^2 m (Table I)."""
    r2: float
    """Weight of the choking penalty (Table I)."""


@dataclass(frozen=True)
class Integrator:
    relaxation_fraction: float
    """Step as a fraction of the local n_e relaxation length once n_e is near n_eq."""
    transient_fraction: float
    """The same fraction inside the transient that follows a current jump."""
    equilibrium_band: float
    """|n_e - n_eq| / n_eq below which n_e counts as relaxed."""
    max_step: float
    """Upper bound on the RK4 step, m."""
    choke_fraction: float
    """Step as a fraction of the distance to choking, in M^2, near M_choke."""
    choke_min_step: float
    """Smallest step while approaching choking, m (the crossing is then bisected)."""
    choke_tolerance: float
    """Bisection tolerance on the choke position, m."""


@dataclass(frozen=True)
class Envelope:
    altitude_km: tuple[float, float]
    """(lowest, highest) flight altitude, km: the off-line design's samples, the on-line
    legs."""
    mach: tuple[float, float]
    """(lowest, highest) flight Mach number."""


@dataclass(frozen=True)
class ReportPoint:
    altitude_km: float
    """Altitude of the point the profile figures and the "before/after" values use, km."""
    mach: float
    """Its flight Mach number."""


@dataclass(frozen=True)
class Verification:
    altitude_km: tuple[float, ...]
    """Altitudes of the verification grid (Eq. 20), km."""
    mach: tuple[float, ...]
    """Flight Mach numbers of the verification grid."""
    report_point: ReportPoint
    """One of the grid's points."""


@dataclass(frozen=True)
class Validation:
    currents: tuple[float, ...]
    """Uniform current profiles of the validation grid, A/m^2."""
    random_profiles: int
    """Random piecewise-constant profiles per grid point (log-uniform 1-100 A/m^2)."""
    grid_altitude_km: tuple[float, ...]
    """Altitudes of the validation grid, km."""
    grid_mach: tuple[float, ...]
    """Flight Mach numbers of the validation grid."""
    plot_current: float
    """Uniform current of the profile figure and of the power budget, A/m^2."""
    mach_tolerance: float
    """Largest exit-Mach difference from the solve_ivp reference allowed (dimensionless)."""
    x_choke_tolerance: float
    """Largest choke-position difference from the reference allowed, m."""


@dataclass(frozen=True)
class Config:
    seed: int
    """Seed of every random draw."""
    channel: Channel
    gas: Gas
    plasma: Plasma
    limits: Limits
    actual_plant: ActualPlant
    cost: Cost
    integrator: Integrator
    envelope: Envelope
    verification: Verification
    validation: Validation
    exploration: float
    """eps of Eqs. 8-9: the explored section's alpha x (1 + U(-eps, eps)) (dimensionless)."""
    raw: dict[str, Any]
    """The whole validated mapping, for the sections not typed yet (offline, online)."""

    @property
    def sensor_positions(self) -> list[float]:
        """x of each sensor, m."""
        n = self.channel.sensors - 1
        return [self.channel.length * i / n for i in range(n + 1)]

    @property
    def groups_per_section(self) -> int:
        return self.channel.groups // (self.channel.sensors - 1)

    def replace(self, **changes) -> Config:
        """A copy with some sections replaced (``integrator=...``). Unlike
        ``dataclasses.replace`` it reads no section, so that a stage run under
        SECTION_LOG records only the sections it really uses."""
        kept = {f.name: object.__getattribute__(self, f.name) for f in dataclasses.fields(self)}
        return type(self)(**{**kept, **changes})


def _build(cls, data: dict[str, Any]):
    names = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: v for k, v in data.items() if k in names})


def _tuples(data: dict[str, Any]) -> dict[str, Any]:
    """The section with its lists as tuples (the dataclasses are frozen); numbers keep
    the type YAML gave them."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}


def validate(data: dict[str, Any]) -> None:
    """Raise ConfigError naming the offending key if ``data`` breaks the schema."""
    schema = yaml.safe_load(SCHEMA.read_text())
    error = jsonschema.exceptions.best_match(
        jsonschema.Draft202012Validator(schema).iter_errors(data))
    if error is not None:
        key = ".".join(str(p) for p in error.absolute_path) or "<top level>"
        raise ConfigError(f"config key '{key}': {error.message}")
    if data["channel"]["groups"] % (data["channel"]["sensors"] - 1):
        raise ConfigError("config key 'channel.groups': must divide into the sections")


def load_config(path: str | Path | None = None, overrides: Iterable[str] = ()) -> Config:
    """Load and validate the experiment config (default ``config/config.yaml``), with
    ``overrides`` (``KEY=VALUE``, see :func:`override`) applied first."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file not found: {path}") from None
    for item in overrides:
        override(data, item)
    return from_mapping(data)


def override(data: dict[str, Any], item: str) -> None:
    """Set one value of a config mapping in place from ``KEY=VALUE``: KEY a dotted path to
    an existing key (``actual_plant.recombination_factor``), VALUE read as YAML (``2``,
    ``1.6``, ``[0, 1]``). How the workflow runs one seed or model error of the
    experiment's config without writing a config file per instance."""
    key, sep, text = item.partition("=")
    if not sep:
        raise ConfigError(f"override '{item}': expected KEY=VALUE")
    *parents, last = key.split(".")
    node = data
    for name in parents:
        node = node.get(name) if isinstance(node, dict) else None
    if not isinstance(node, dict) or last not in node:
        raise ConfigError(f"config key '{key}' (override): no such key")
    node[last] = yaml.safe_load(text)


class _ReadSections(dict):
    """The raw mapping, noting each top-level key read."""

    def __getitem__(self, key):
        _READ.add(key)
        return super().__getitem__(key)

    def get(self, key, default=None):
        _READ.add(key)
        return super().get(key, default)


@dataclass(frozen=True)
class _RecordingConfig(Config):
    """A Config noting each section read, through its fields or ``raw``."""

    def __getattribute__(self, name):
        if name in _SECTIONS:
            _READ.add(name)
        return super().__getattribute__(name)


_SECTIONS = {f.name for f in dataclasses.fields(Config)} - {"raw"}
_READ: set[str] = set()


def _write_read_sections(path: str) -> None:
    with open(path, "a") as out:
        out.writelines(f"{name}\n" for name in sorted(_READ))


def from_mapping(data: dict[str, Any]) -> Config:
    """Validate a config mapping (as Snakemake's ``config``) and type it."""
    data = dict(data)       # a plain copy: typing it reads every section, and means none
    validate(data)
    fields = dict(
        seed=data["seed"],
        channel=_build(Channel, data["channel"]),
        gas=_build(Gas, data["gas"]),
        plasma=_build(Plasma, data["plasma"]),
        limits=_build(Limits, data["limits"]),
        actual_plant=_build(ActualPlant, data["actual_plant"]),
        cost=_build(Cost, data["cost"]),
        integrator=_build(Integrator, data["integrator"]),
        envelope=_build(Envelope, _tuples(data["envelope"])),
        verification=_build(Verification, {
            **_tuples(data["verification"]),
            "report_point": _build(ReportPoint, data["verification"]["report_point"])}),
        validation=_build(Validation, _tuples(data["validation"])),
        exploration=data["exploration"],
    )
    if not os.environ.get(SECTION_LOG):
        return Config(**fields, raw=data)
    if not _READ:
        atexit.register(_write_read_sections, os.environ[SECTION_LOG])
    _READ.add("<loaded>")
    return _RecordingConfig(**fields, raw=_ReadSections(data))
