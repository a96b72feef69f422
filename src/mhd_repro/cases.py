"""The three on-line update algorithms of Sec. V and what the paper reports of them: one
home for their names, figure numbers, panel order and the paper's values (Sec. VI,
Table I), read by the tables, the figures, the checks and the workflow's rules.

The paper's values are constants here because they are what the reproduction is compared
with, not results of it (``../shared/paper/README.md``, "Reported results").
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Case:
    """One update algorithm of Sec. V, as the paper names and shows it."""

    key: str
    """Name in configs, paths and the command line (``simultaneous``, ...)."""
    number: int
    """The paper's case number (1-3)."""
    algorithm: str
    """What it does, in a few words (Sec. V)."""
    q_figure: int
    """The paper's figure of its average Q per sensor (Figs. 4, 6, 8)."""
    profile_figure: int
    """The paper's figure of Mach and current along the channel (Figs. 5, 7, 9)."""
    panel_sensors: tuple[int, int, int, int]
    """The sensor in panels (a)-(d) of its Q figure: Fig. 4 from sensor 1; Figs. 6 and 8
    from sensor 4, the order Cases 2 and 3 learn in ("Fig. 6a illustrates the policy
    evaluation and improvement for sensor-4 location")."""
    paper_exit_mach: float
    """Exit Mach at (30 km, M 8) after the case (Sec. VI)."""

    @property
    def name(self) -> str:
        return f"Case {self.number}"

    @property
    def label(self) -> str:
        """``Case 1, simultaneous``: the tables' row name."""
        return f"{self.name}, {self.key}"

    @property
    def q_figure_file(self) -> str:
        """Stem of its Q figure in ``figures/`` (``fig4_case1``)."""
        return f"fig{self.q_figure}_case{self.number}"

    @property
    def profile_figure_file(self) -> str:
        return f"fig{self.profile_figure}_case{self.number}"


CASES = {case.key: case for case in (
    Case("simultaneous", 1, "simultaneous all-sensor update", 4, 5, (1, 2, 3, 4), 1.47),
    Case("sequential", 2, "one sensor at a time, backward", 6, 7, (4, 3, 2, 1), 1.44),
    Case("bootstrapped", 3, "mixed Monte Carlo-bootstrapped", 8, 9, (4, 3, 2, 1), 1.51),
)}
"""Case key -> Case, in the paper's order."""

CASE_KEYS = tuple(CASES)

PAPER_EXIT_MACH_BEFORE = 1.81
"""Exit Mach at (30 km, M 8), the off-line controller on the actual plant (Sec. VI)."""
PAPER_EXIT_MACH_AFTER = {key: case.paper_exit_mach for key, case in CASES.items()}
"""After Case 1 (750 steps), Case 2 (1200 steps), Case 3 (775 steps) (Sec. VI)."""
PAPER_TABLE_I = {"p1": 20.0, "q1": 1.0e-5, "r1": 0.005, "r2": 25.0}
"""Cost weights as printed in the paper's Table I."""


BASELINES = {"model_based": "model-based redesign", "spsa": "SPSA (model-free)"}
OFF_THE_SHELF = {"sac": "SAC (Stable-Baselines3, from scratch)",
                 "warm_sac": "SAC (Stable-Baselines3, from the design)",
                 "warm_td3": "TD3 (Stable-Baselines3, from the design)"}
"""Off-the-shelf deep RL agents through the Gymnasium environment, from scratch
(baselines/sac.py) and started from the off-line design (baselines/warm_rl.py): rows of
the model-error table, on the reference family."""
"""The baselines at equal passes (``baselines/``): method name (configs, paths, the
command line) -> the tables' row name."""


STEPS = {"band": ("exploration_band", "exploration band"),
         "trust": ("trust_region", "trust region")}
"""Our improvement steps beside the paper's: a method's suffix -> (its
``online.improvement.rule``, its name in the tables). The band (``online/common.py``)
keeps every step within the exploration's reach; the trust region
(``online/trust_region.py``) sets that reach by each step's trial on the plant."""
NEW_STEP = {f"{key}_{suffix}": key for suffix in STEPS for key in CASE_KEYS}
"""The cases flown with one of our improvement steps (:data:`STEPS`) as runs of their
own: method name (paths, the run lists) -> the case. The paper's rows stay the cases'."""


def step_of(method: str) -> str:
    """A new-step method's suffix (``simultaneous_trust`` -> ``trust``)."""
    return method.rsplit("_", 1)[1]


def method_case_and_rule(method: str) -> tuple[str, str | None]:
    """The case a run list's method flies and its improvement rule: a case key ->
    (it, ``paper``); a new-step key (:data:`NEW_STEP`) -> (its case, its rule,
    :data:`STEPS`); a baseline -> (it, None: it makes no improvement step)."""
    if method in NEW_STEP:
        return NEW_STEP[method], STEPS[step_of(method)][0]
    return method, ("paper" if method in CASES else None)


def method_label(method: str) -> str:
    """A method's row name in the tables: ``Case 1, simultaneous``, ``Case 1,
    simultaneous, exploration band``, ``SPSA (model-free)``."""
    if method in NEW_STEP:
        return f"{CASES[NEW_STEP[method]].label}, {STEPS[step_of(method)][1]}"
    if method in OFF_THE_SHELF:
        return OFF_THE_SHELF[method]
    return CASES[method].label if method in CASES else BASELINES[method]


def gap_closed(before: float, after: float, optimum: float) -> float:
    """The share of the gap to the optimum a run closed, of the 9-point mean cost J:
    (J_before - J_after) / (J_before - J_opt); 0 for the off-line design, 1 at the optimum.
    How every case and baseline is scored."""
    return (before - after) / (before - optimum)


def case(key: str) -> Case:
    """The Case of a key; ValueError naming the known ones if unknown."""
    try:
        return CASES[key]
    except KeyError:
        raise ValueError(f"unknown case {key!r}; expected one of {list(CASES)}") from None
