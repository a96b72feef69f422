"""The paper's qualitative claims (Sec. VI) as measurements on the saved histories.

Each claim is a statement the paper makes about its Figs. 4-9. Here it becomes a measure
computed from every seed's ``verification.csv`` (actual and network average Q per sensor
every 30 steps, Eq. 19) and ``metrics.json`` (improvements, learning curve, report-point
profiles), a rule saying when it holds in one seed, and a verdict over the seeds: the
claim holds if it holds in more than half of them. The verdict is given on each seed set
(:mod:`mhd_repro.analysis.seed_sets`: the development seeds, the held-out seeds, all) and
reported as the one they share, or "not robust" where they differ
(:func:`mhd_repro.analysis.verdicts.agreement`). Nothing is typed in: a claim that fails
says so, with the measured values.

Conventions: "error" is abs(network - actual) average Q at one verification. A verification
at an improvement's step sees the improved policy (it runs at the start of that step).
A sensor is *frozen* (Cases 2, 3) from its last improvement to the end of the run.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from .. import outputs
from ..cases import CASE_KEYS
from . import seed_sets
from .markdown import to_markdown
from .runs import add_run_arguments, parse_runs, read_metrics, report_point
from .verdicts import agreement

TRACKING_LIMIT = 0.1
"""Largest frozen-phase error (cost units) that still counts as tracking (issue 10)."""
SIMILAR_FRACTION = 0.5
"""The three after-profiles are similar if they differ from each other by less than this
fraction of what learning changed (RMS before -> after)."""
DOWNSTREAM = (2, 3, 4)
"""Sensors with a frozen phase in Cases 2 and 3 (sensor 1 is learned last)."""


@dataclass(frozen=True)
class Count:
    """How many of a claim's events went its way in one seed ("4/5"); counts add up over
    seeds (the claims table shows the total)."""

    hits: int
    total: int

    def __add__(self, other: Count) -> Count:
        return Count(self.hits + other.hits, self.total + other.total)

    def __str__(self) -> str:
        return f"{self.hits}/{self.total}"


@dataclass(frozen=True)
class Run:
    """One seed's saved on-line results of one case."""

    metrics: dict
    verification: pd.DataFrame

    def table(self, column: str) -> pd.DataFrame:
        """(step x sensor) table of one verification column."""
        return self.verification.pivot(index="step", columns="sensor", values=column)

    def error(self) -> pd.DataFrame:
        return (self.table("network_q") - self.table("actual_q")).abs()

    def improvement_steps(self, sensor: int | None = None) -> list[int]:
        return [imp["step"] for imp in self.metrics["improvements"]
                if sensor is None or any(u["sensor"] == sensor for u in imp["updates"])]


def read_runs(runs: list[tuple[int, float, str, Path]]) -> dict[int, dict[str, Run]]:
    """seed -> case -> Run, from ``--run SEED FACTOR CASE DIR`` arguments."""
    out: dict[int, dict[str, Run]] = {}
    for seed, _factor, case, run_dir in runs:
        metrics = read_metrics(seed, case, run_dir)
        out.setdefault(int(seed), {})[case] = Run(
            metrics, pd.read_csv(Path(run_dir) / "verification.csv"))
    for seed, cases in out.items():
        missing = [c for c in CASE_KEYS if c not in cases]
        if missing:
            raise ValueError(f"seed {seed}: no run of case(s) {missing}")
    return out


# --- the measures: each returns (numbers for the table, holds in this seed) -------------
def period_tracking(runs: dict[str, Run]) -> tuple[dict, bool]:
    """(i) Case 1: mean error over sensors at the start and the end of each period."""
    run = runs["simultaneous"]
    error = run.error().mean(axis=1)
    bounds = [0] + run.improvement_steps()
    start, end = [], []
    for first, stop in zip(bounds[:-1], bounds[1:]):
        inside = error[(error.index >= first) & (error.index < stop)]
        start.append(inside.iloc[0])
        end.append(inside.iloc[-1])
    start, end = np.array(start), np.array(end)
    return ({"error at period start": start.mean(), "error at period end": end.mean(),
             "periods closer": Count(int(np.sum(end < start)), len(start))},
            bool(np.all(end < start)))


def _changes_at_improvements(run: Run, sensor: int) -> np.ndarray:
    """Actual average Q after each improvement minus before it (Case 1: all sensors)."""
    actual = run.table("actual_q")[sensor]
    steps = [0] + run.improvement_steps()
    return np.diff(actual.loc[steps].to_numpy())


def sensor1_first_rise(runs: dict[str, Run]) -> tuple[dict, bool]:
    """(ii) Fig. 4a: sensor 1 rises at the first improvement, then falls at each next."""
    change = _changes_at_improvements(runs["simultaneous"], 1)
    return ({"change at 1st improvement": change[0],
             "falls at the later ones": Count(int(np.sum(change[1:] < 0)), len(change) - 1)},
            bool(change[0] > 0 and np.all(change[1:] < 0)))


def downstream_fall_then_rise(runs: dict[str, Run]) -> tuple[dict, bool]:
    """(iii) Figs. 4b-d: sensors 2-4 fall at the first improvement, then rise (net)."""
    run = runs["simultaneous"]
    first, later = [], []
    for sensor in DOWNSTREAM:
        change = _changes_at_improvements(run, sensor)
        first.append(change[0])
        later.append(change[1:].sum())
    first, later = np.array(first), np.array(later)
    return ({"change at 1st improvement (mean of 2-4)": first.mean(),
             "net change after it (mean of 2-4)": later.mean()},
            bool(np.all(first < 0) and np.all(later > 0)))


def frozen_errors(run: Run) -> tuple[np.ndarray, np.ndarray]:
    """Per downstream sensor: its error at the last verification before its last
    improvement (how well it had learned its own policy) and its mean error over the
    verifications after it (frozen)."""
    error = run.error()
    at_freeze, frozen = [], []
    for sensor in DOWNSTREAM:
        last = max(run.improvement_steps(sensor))
        at_freeze.append(error.loc[error.index < last, sensor].iloc[-1])
        frozen.append(error.loc[error.index > last, sensor].mean())
    return np.array(at_freeze), np.array(frozen)


def case2_separates(runs: dict[str, Run]) -> tuple[dict, bool]:
    """(iv) Fig. 6: Case 2's frozen downstream networks drift from the actual average: the
    mean error while frozen grows past the error when frozen and past TRACKING_LIMIT."""
    at_freeze, frozen = frozen_errors(runs["sequential"])
    return ({"error when frozen (mean of 2-4)": at_freeze.mean(),
             "error while frozen (mean of 2-4)": frozen.mean()},
            bool(frozen.mean() > max(at_freeze.mean(), TRACKING_LIMIT)))


def case3_tracks(runs: dict[str, Run]) -> tuple[dict, bool]:
    """(v) Fig. 8: Case 3's frozen networks keep tracking: error at most TRACKING_LIMIT at
    every downstream sensor and below Case 2's on their mean."""
    _, case3 = frozen_errors(runs["bootstrapped"])
    _, case2 = frozen_errors(runs["sequential"])
    numbers = {f"Case 3 error while frozen, sensor {s}": e for s, e in zip(DOWNSTREAM, case3)}
    numbers["Case 2 error while frozen (mean of 2-4)"] = case2.mean()
    return numbers, bool(np.all(case3 <= TRACKING_LIMIT) and case3.mean() < case2.mean())


def _rms(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    both = np.isfinite(a) & np.isfinite(b)        # Mach is NaN past a choke
    return float(np.sqrt(np.mean((a[both] - b[both]) ** 2)))


def similar_solutions(runs: dict[str, Run]) -> tuple[dict, bool]:
    """(vi) Figs. 5, 7, 9: the three after-profiles at the report point, their pairwise RMS
    difference against the RMS change learning made (before -> after)."""
    profiles = {c: runs[c].metrics["report_point"]["profiles"] for c in CASE_KEYS}
    numbers, holds = {}, True
    for quantity, unit in (("mach", ""), ("current", " A/m^2")):
        between = np.mean([_rms(profiles[a]["after"][quantity], profiles[b]["after"][quantity])
                           for i, a in enumerate(CASE_KEYS) for b in CASE_KEYS[i + 1:]])
        learned = np.mean([_rms(profiles[c]["before"][quantity], profiles[c]["after"][quantity])
                           for c in CASE_KEYS])
        numbers[f"RMS {quantity} between cases{unit}"] = between
        numbers[f"RMS {quantity} change by learning{unit}"] = learned
        holds &= bool(between < SIMILAR_FRACTION * learned)
    return numbers, holds


def case3_faster(runs: dict[str, Run]) -> tuple[dict, bool]:
    """(vii) Case 3's 9-point cost after its 775 steps against Case 2's after 1200 (and
    Case 2's at step 775: the policy then in force, verified at the last step <= 775)."""
    case3, case2 = runs["bootstrapped"].metrics, runs["sequential"].metrics
    at = case3["steps"]
    curve = pd.DataFrame(case2["curve"]).set_index("step")["mean_cost"]
    return ({f"Case 3 J at {at}": case3["after"]["mean_cost"],
             f"Case 2 J at {case2['steps']}": case2["after"]["mean_cost"],
             f"Case 2 J at {at}": curve[curve.index <= at].iloc[-1]},
            bool(case3["after"]["mean_cost"] <= case2["after"]["mean_cost"]))


@dataclass(frozen=True)
class Claim:
    key: str
    figure: str
    paper: str
    """The paper's words (Sec. VI)."""
    measure: str
    """What is measured and when it holds in one seed; ``{report_point}`` stands for the
    report point's name (:func:`mhd_repro.analysis.runs.report_point`)."""
    compute: Callable[[dict[str, Run]], tuple[dict, bool]]


CLAIMS = [
    Claim("i", "Fig. 4", "during every policy evaluation period of 150 time steps, the average "
          "Q-function output of the neural network gets closer to the average Q-function "
          "output of the actual system",
          "Case 1: error abs(network - actual) of the average Q (mean of sensors 1-4) at each "
          "period's first and last verification; holds if smaller at the end of every period",
          period_tracking),
    Claim("ii", "Fig. 4a", "the actual average Q-function increases slightly at the first "
          "policy improvement step before decreasing for the subsequent 4 improvement steps",
          "Case 1, sensor 1: actual average Q after minus before each improvement; holds if "
          "> 0 at the first and < 0 at each of the next four", sensor1_first_rise),
    Claim("iii", "Figs. 4b-d", "at the first policy improvement step, the average Q-function "
          "for each of these sensor locations decreases ... For all the subsequent policy "
          "improvement steps, however, the average Q-function shows a slight increase",
          "Case 1, sensors 2-4: change at the first improvement, and the net change over the "
          "next four; holds if each sensor falls at the first and rises after it",
          downstream_fall_then_rise),
    Claim("iv", "Fig. 6", "when they remain frozen while the previous sensor policies get "
          "improved ... This leads to the separation of the averaged Q-function evaluated for "
          "the actual system and that computed by the neural network",
          "Case 2, sensors 2-4: error at the last verification before a sensor's last "
          "improvement, and its mean over the verifications after it; holds if it grows "
          f"past both that and {TRACKING_LIMIT} (mean of 2-4)",
          case2_separates),
    Claim("v", "Fig. 8", "in Figs. 8a and 8b, the output of the neural network keeps tracking "
          "the Q-function for the actual system while in Figs. 6a and 6b, it separates",
          f"Case 3, sensors 2-4: mean error after the sensor's last improvement; holds if at "
          f"most {TRACKING_LIMIT} at every sensor and below Case 2's on their mean",
          case3_tracks),
    Claim("vi", "Figs. 5, 7, 9", "the resulting optimal solutions are similar regardless of "
          "the method used",
          "after-profiles at {report_point}: mean pairwise RMS difference of Mach and current "
          f"between the cases; holds if below {SIMILAR_FRACTION:g} x the mean RMS change "
          f"learning made (before -> after), for both", similar_solutions),
    Claim("vii", "Sec. VI.D", "The total updates therefore equal 775 versus 1200 for the "
          "previous case",
          "9-point mean cost J: Case 3 after 775 steps, Case 2 after 1200 and at step 775; "
          "holds if Case 3's is at most Case 2's final", case3_faster),
]
"""The claims of Sec. VI, in the paper's order."""


def evaluate(runs: dict[int, dict[str, Run]], held_out: Iterable[int] = ()
             ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(claims table, per-seed table): each claim's measures and verdict over seeds.

    Parameters
    ----------
    runs : dict
        seed -> case -> Run (:func:`read_runs`).
    held_out : iterable of int
        The held-out seeds among ``runs`` (:func:`mhd_repro.analysis.seed_sets.split`);
        the others are development seeds.

    Returns
    -------
    claims : DataFrame
        One row per claim: claim, figure, paper, measure, value (the numbers averaged
        over all the seeds, a :class:`Count` summed); for each seed set (``{set}``:
        ``development``, ``held-out``, ``all``, those with seeds) ``{set}_seeds_holding``,
        ``{set}_seeds`` and ``{set}_verdict`` ("yes" if it holds in more than half of the
        set's seeds, else "no"); and verdict: the sets' common one, or "not robust".
    per_seed : DataFrame
        One row per (claim, seed): claim, seed, set (development or held-out), holds and
        the claim's numbers (``value: {name}``).
    """
    sets = seed_sets.split(runs, held_out)
    report = report_point(run.metrics for cases in runs.values() for run in cases.values())
    per_seed = []
    for claim in CLAIMS:
        for seed in sorted(runs):
            numbers, holds = claim.compute(runs[seed])
            per_seed.append({"claim": claim.key, "seed": seed,
                             "set": seed_sets.set_of(seed, sets), "holds": holds,
                             **{f"value: {name}": value for name, value in numbers.items()}})
    per_seed = pd.DataFrame(per_seed)
    rows = []
    for claim in CLAIMS:
        part = per_seed[per_seed.claim == claim.key].dropna(axis=1, how="all")
        values = []
        for column in [c for c in part.columns if c.startswith("value: ")]:
            name = column.removeprefix("value: ")
            cells = part[column]
            if isinstance(cells.iloc[0], Count):
                values.append(f"{name} {sum(cells, Count(0, 0))}")
            else:
                values.append(f"{name} {cells.mean():.3g}")
        row = {"claim": claim.key, "figure": claim.figure, "paper": claim.paper,
               "measure": claim.measure.format(report_point=report),
               "value": "; ".join(values)}
        verdicts = {}
        for name, members in sets.items():
            held = int(part[part.seed.isin(members)].holds.sum())
            verdicts[name] = "yes" if held > len(members) / 2 else "no"
            row |= {f"{name}_seeds_holding": held, f"{name}_seeds": len(members),
                    f"{name}_verdict": verdicts[name]}
        rows.append({**row, "verdict": agreement(verdicts)})
    return pd.DataFrame(rows), per_seed


def readme_table(claims: pd.DataFrame) -> tuple[pd.DataFrame, dict[str, tuple[str, str]]]:
    """``claims`` as printed in ``claims.md``, and its headers: per seed set
    :func:`.seed_sets.shown` shows (only all the seeds when none is held out), the seeds
    where a claim holds and that set's verdict ("6/10 (yes)"); then the verdict over the
    sets (yes, no or not robust)."""
    shown = seed_sets.shown(s for s in seed_sets.SETS if f"{s}_seeds" in claims.columns)
    table = claims.assign(**{f"{name} holds": [
        f"{h}/{n} ({v})" for h, n, v in zip(claims[f"{name}_seeds_holding"],
                                            claims[f"{name}_seeds"],
                                            claims[f"{name}_verdict"])] for name in shown})
    columns = {"claim": ("claim", "({})"), "figure": ("figure", "{}"),
               "paper": ("the paper's words", "\"{}\""), "measure": ("measure", "{}"),
               "value": ("value, mean over all seeds", "{}"),
               **{f"{name} holds": (f"{name} seeds where it holds", "{}") for name in shown},
               "verdict": ("holds", "{}")}
    return table, columns


OUTPUTS = {"csv": "claims.csv", "markdown": "claims.md", "per_seed": "claims_per_seed.csv"}
"""The stage's outputs: name -> file name under --out-dir."""


def write_tables(claims: pd.DataFrame, per_seed: pd.DataFrame, paths: dict[str, Path]
                 ) -> dict[str, Path]:
    """The claims as CSV and Markdown and the per-seed table, to ``paths``
    (:data:`OUTPUTS`' names)."""
    claims.to_csv(paths["csv"], index=False)
    per_seed.to_csv(paths["per_seed"], index=False)
    paths["markdown"].write_text(to_markdown(*readme_table(claims)))
    return paths


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    seed_sets.add_arguments(parser)
    outputs.add_arguments(parser, OUTPUTS, None)


def run(args) -> int:
    claims, per_seed = evaluate(read_runs(parse_runs(args)), args.held_out)
    paths = write_tables(claims, per_seed, outputs.paths(args, OUTPUTS))
    print("claims -> " + ", ".join(map(str, paths.values())))
    print(paths["markdown"].read_text())
    return 0
