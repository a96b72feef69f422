"""Typed experiment configuration, loaded once from ``config/config.yaml`` and validated
against ``workflow/schemas/config.schema.yaml`` (the same schema the Snakefile uses)."""

from __future__ import annotations

import atexit
import dataclasses
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import jsonschema
import numpy as np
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
    sensor_noise: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    """Relative sd of the sensed rho, v, P, n_e (log-normal, each reading its own draw):
    the controllers, Q networks, predictors and verification read w x exp(sd N(0, 1));
    the plant flies the true w (physics/model_error.py)."""
    recombination_drift: float = 0.0
    """Change of ``recombination_factor`` over the first ``drift_passes`` passes of a
    flight, linear, then held: the plant at the flight's end has factor + drift."""
    drift_passes: int = 750
    """Passes over which the recombination factor drifts."""
    load_factor_spread: float = 0.0
    """Each leg of the flight flies load factor k + spread x U(-1, 1), unsensed (drawn per
    seed, the same for every method); the verification is at k."""

    @property
    def end_factor(self) -> float:
        """The recombination factor at the end of the drift (the gap's yardstick)."""
        return self.recombination_factor + self.recombination_drift

    @property
    def departures(self) -> dict:
        """The model errors beyond the recombination factor, {} if none (the metrics say
        which a run flew)."""
        out = {}
        if any(self.sensor_noise):
            out["sensor_noise"] = list(self.sensor_noise)
        if self.recombination_drift:
            out["recombination_drift"] = self.recombination_drift
            out["drift_passes"] = self.drift_passes
        if self.load_factor_spread:
            out["load_factor_spread"] = self.load_factor_spread
        return out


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

    def sample(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """n flight conditions uniform over the envelope: (altitude km (n,), Mach (n,)),
        altitudes drawn first."""
        return rng.uniform(*self.altitude_km, n), rng.uniform(*self.mach, n)


@dataclass(frozen=True)
class ReportPoint:
    altitude_km: float
    """Altitude of the point the profile figures and the "before/after" values use, km."""
    mach: float
    """Its flight Mach number."""

    @property
    def label(self) -> str:
        """``(30 km, M 8)``: how the tables and figures name it."""
        return f"({self.altitude_km:g} km, M {self.mach:g})"


@dataclass(frozen=True)
class Verification:
    altitude_km: tuple[float, ...]
    """Altitudes of the verification grid (Eq. 20), km."""
    mach: tuple[float, ...]
    """Flight Mach numbers of the verification grid."""
    report_point: ReportPoint
    """One of the grid's points."""

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """The 9 points of Eq. 20, every altitude with every Mach: (altitude km (9,),
        Mach (9,))."""
        alt, mach = np.meshgrid(self.altitude_km, self.mach, indexing="ij")
        return alt.ravel(), mach.ravel()

    def report_index(self) -> int:
        """Index of the report point among :meth:`points`."""
        alt, mach = self.points()
        rp = self.report_point
        hits = np.flatnonzero(np.isclose(alt, rp.altitude_km) & np.isclose(mach, rp.mach))
        if len(hits) != 1:
            raise ValueError("verification.report_point must be one of the verification points")
        return int(hits[0])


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
class Offline:
    """The off-line design (spec section 5; ``design/offline.py``) and the Q init."""

    states_per_sensor: int
    """Inlet conditions sampled over the envelope and flown to every sensor, per sweep."""
    perturbation: float
    """sigma of the design's log-alpha perturbation exp(sigma N(0, 1)) of the sampled
    states' upstream controls (dimensionless; not the conductivity)."""
    predictor_spread: float
    """The same for the first sweep's first round of predictor samples around the baseline."""
    design_rounds: int
    """Rounds of sample, refit predictor, redesign controller per sensor and sweep."""
    design_sweeps: int
    """Backward sweeps over sensors 4..1."""
    fit_iterations: int
    """L-BFGS iterations of every network fit."""
    design_iterations: int
    """L-BFGS iterations of one controller design."""
    held_out: float
    """Share of the samples kept out of every fit, to measure its error."""
    baseline_currents: tuple[float, float, int]
    """(lowest A/m^2, highest A/m^2, count) of the baseline's log-spaced uniform-current scan."""
    baseline_grid: tuple[int, int]
    """(altitudes, Machs) of the grid the baseline's best uniform current is scanned on."""
    q_samples_per_sensor: int
    """Inlet samples per sensor for the Q-network initialisation (Eq. 7)."""


@dataclass(frozen=True)
class TrustRegionSettings:
    """The trust region's reach and its verdicts (``online/trust_region.py``); radii in
    units of the exploration's reach, log(1 + exploration). Used only with
    ``rule: trust_region``, which the config's ``adaptive_step`` section sets."""

    trial_share: float = 0.2
    """Share of each evaluation period's passes that fly the step on trial."""
    initial_radius: float = 1.0
    """Every sensor's radius before its first step (1: the exploration band)."""
    grow: float = 2.0
    """Radius factor after a confirmed step."""
    shrink: float = 0.5
    """Radius factor after a step kept unconfirmed or rolled back."""
    max_radius: float = 4.0
    """Largest radius."""
    confirm: float = 0.5
    """Observed / predicted gain at and above which a step is confirmed."""
    reject: float = 0.0
    """Observed / predicted gain below which a step is rolled back."""


@dataclass(frozen=True)
class Improvement:
    """The steepest-descent policy improvement of Eqs. 11-12."""

    initial_step: float
    """First step size on the controller's weights."""
    grow: float
    """Step factor after an accepted step."""
    shrink: float
    """Step factor after a rejected one."""
    candidates: int
    """Steps tried per improvement."""
    rule: str = "paper"
    """Which steps are accepted: ``paper`` (Eqs. 11-12: a lower mean Q within the RMS step
    limit) or ``exploration_band`` (also every log alpha weight at every state of the
    period within the exploration's reach, log(1 + exploration), of where it was: our
    addition, ``Learner.improve``) or ``trust_region`` (that bound set per sensor by the
    plant's evidence on each step's trial: ``online/trust_region.py``)."""
    trust_region: TrustRegionSettings = TrustRegionSettings()
    """The trust region's settings (read only with ``rule: trust_region``)."""


@dataclass(frozen=True)
class Simultaneous:
    """Case 1 (Sec. V.A)."""

    evaluation_steps: int
    """Time steps of one evaluation period."""
    improvements: int
    """Periods, each ending in an improvement of all four controllers."""
    step_limit: float
    """Largest RMS change of log alpha one improvement may make."""


@dataclass(frozen=True)
class Sequential:
    """Case 2 (Sec. V.B)."""

    evaluation_steps: int
    """Time steps of one evaluation period."""
    improvements_per_sensor: int
    """Periods per sensor, each ending in an improvement of its controller."""
    step_limit: float
    """Largest RMS change of log alpha one improvement may make."""


@dataclass(frozen=True)
class Bootstrapped:
    """Case 3 (Sec. V.C)."""

    schedule: tuple[tuple[int, ...], ...]
    """Per sensor learned (4, 3, 2, 1): the lengths of its evaluation periods, time steps."""
    step_limit: float
    """Largest RMS change of log alpha one improvement may make."""
    frozen_window: int
    """Samples of its own history a frozen downstream network is evaluated on."""


@dataclass(frozen=True)
class CaseSettings:
    simultaneous: Simultaneous
    sequential: Sequential
    bootstrapped: Bootstrapped

    def __getitem__(self, key: str):
        """The settings of case ``key`` (``simultaneous``, ...)."""
        return getattr(self, key)


@dataclass(frozen=True)
class Online:
    """The on-line phase (Sec. V, spec section 6)."""

    leg_steps: int
    """Time steps of one leg of the flight (Mach 7.2 -> 8.8 or back, one altitude)."""
    window: int
    """Samples of the semi-batch LM window of policy evaluation."""
    batch_iterations: int
    """LM iterations of the batch fit at the end of an evaluation period."""
    damping_floor: float
    """Smallest LM damping mu."""
    verify_every: int
    """Time steps between verifications (Eq. 19)."""
    improvement: Improvement
    cases: CaseSettings


@dataclass(frozen=True)
class Redesign:
    """The model-based baseline (``baselines/redesign.py``)."""

    periods: int
    """Redesigns over the passes (one per period)."""
    nominal_weight: float
    """Share of the predictors' loss on nominal transitions (0: none drawn)."""
    nominal_samples: int
    """Nominal transitions per section, if drawn."""
    states: int
    """Inlets propagated through the refitted predictors for a redesign."""
    fit_iterations: int
    """L-BFGS iterations of each predictor and value refit."""
    design_iterations: int
    """L-BFGS iterations of each controller redesign."""
    trust_radius: float
    """Largest log-alpha move from the controller in force (trust region)."""


@dataclass(frozen=True)
class Spsa:
    """The model-free baseline (``baselines/spsa.py``): Spall's gains
    a_k = a / (k + 1 + stability)^alpha, c_k = c / (k + 1)^gamma."""

    a: float
    c: float
    alpha: float
    gamma: float
    stability: float
    step_bound: float | None = None
    """None: Spall's update as written; b > 0: each update moves every weight by at most
    b c_k (``baselines/spsa.py``, "Why a step bound")."""


@dataclass(frozen=True)
class Baselines:
    """The baselines at equal passes through the actual plant."""

    passes: int
    """Passes every baseline flies (Case 1's budget)."""
    redesign: Redesign
    spsa: Spsa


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
    offline: Offline
    online: Online
    baselines: Baselines | None
    """None where the config has no ``baselines`` section."""
    raw: dict[str, Any]
    """The whole validated mapping, as read (every section is typed above; tests build
    variants of it)."""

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


def _online(data: dict[str, Any]) -> Online:
    cases = data["cases"]
    boot = cases["bootstrapped"]
    return _build(Online, {
        **data, "improvement": _build(Improvement, {
            **data["improvement"], "trust_region": _build(
                TrustRegionSettings, data["improvement"].get("trust_region", {}))}),
        "cases": CaseSettings(
            simultaneous=_build(Simultaneous, cases["simultaneous"]),
            sequential=_build(Sequential, cases["sequential"]),
            bootstrapped=_build(Bootstrapped, {
                **boot, "schedule": tuple(tuple(p) for p in boot["schedule"])}))})


def _baselines(data: dict[str, Any]) -> Baselines:
    return _build(Baselines, {**data, "redesign": _build(Redesign, data["redesign"]),
                              "spsa": _build(Spsa, data["spsa"])})


def read_yaml(text: str) -> Any:
    """YAML as ``yaml.safe_load`` reads it, by libyaml's parser where PyYAML has it (a
    tenth of the pure-Python parser's 0.2 s on the config and its schema)."""
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))


def check(data: dict[str, Any]) -> None:
    """Raise ConfigError naming the offending key if ``data`` breaks the schema."""
    schema = read_yaml(SCHEMA.read_text())
    error = jsonschema.exceptions.best_match(
        jsonschema.Draft202012Validator(schema).iter_errors(data))
    if error is not None:
        key = ".".join(str(p) for p in error.absolute_path) or "<top level>"
        raise ConfigError(f"config key '{key}': {error.message}")
    if data["channel"]["groups"] % (data["channel"]["sensors"] - 1):
        raise ConfigError("config key 'channel.groups': must divide into the sections")
    _check_model_error(data["actual_plant"], data["channel"]["load_factor"])


def _check_model_error(actual: dict[str, Any], load_factor: float) -> None:
    """The checks of the model errors across keys: the plant stays in its valid range."""
    end = actual["recombination_factor"] + actual.get("recombination_drift", 0.0)
    if end <= 0:
        raise ConfigError(
            f"config key 'actual_plant.recombination_drift': the recombination factor at the "
            f"drift's end, {actual['recombination_factor']} + "
            f"{actual.get('recombination_drift', 0.0)} = {end:g}, must be positive")
    spread = actual.get("load_factor_spread", 0.0)
    if spread and not (0 < load_factor - spread and load_factor + spread < 1):
        raise ConfigError(
            f"config key 'actual_plant.load_factor_spread': the load factor {load_factor} "
            f"+- {spread} must stay inside (0, 1), the generator's range")


def load_config(path: str | Path | None = None, overrides: Iterable[str] = ()) -> Config:
    """Load and validate the experiment config (default ``config/config.yaml``), with
    ``overrides`` (``KEY=VALUE``, see :func:`override`) applied first."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    try:
        data = read_yaml(path.read_text())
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
    node[last] = read_yaml(text)


def section_overrides(section: str, values: dict[str, Any]) -> list[str]:
    """``values``, a nested mapping of keys of config section ``section``, as the
    ``KEY=VALUE`` items of :func:`override` (values as JSON, which YAML reads back):
    how the workflow flies an instance with part of a section replaced (the new-step
    runs, the config's ``new_step``)."""
    items = []
    for key, value in values.items():
        path = f"{section}.{key}"
        if isinstance(value, dict):
            items += section_overrides(path, value)
        else:
            items.append(f"{path}={json.dumps(value, separators=(',', ':'))}")
    return items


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
    check(data)
    fields = dict(
        seed=data["seed"],
        channel=_build(Channel, data["channel"]),
        gas=_build(Gas, data["gas"]),
        plasma=_build(Plasma, data["plasma"]),
        limits=_build(Limits, data["limits"]),
        actual_plant=_build(ActualPlant, _tuples(data["actual_plant"])),
        cost=_build(Cost, data["cost"]),
        integrator=_build(Integrator, data["integrator"]),
        envelope=_build(Envelope, _tuples(data["envelope"])),
        verification=_build(Verification, {
            **_tuples(data["verification"]),
            "report_point": _build(ReportPoint, data["verification"]["report_point"])}),
        validation=_build(Validation, _tuples(data["validation"])),
        exploration=data["exploration"],
        offline=_build(Offline, _tuples(data["offline"])),
        online=_online(data["online"]),
        baselines=_baselines(data["baselines"]) if "baselines" in data else None,
    )
    if not os.environ.get(SECTION_LOG):
        return Config(**fields, raw=data)
    if not _READ:
        atexit.register(_write_read_sections, os.environ[SECTION_LOG])
    _READ.add("<loaded>")
    return _RecordingConfig(**fields, raw=_ReadSections(data))
