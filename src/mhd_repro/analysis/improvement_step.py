"""The paper's improvement step against ours, case by case, over seeds.

Each case flies the same flight, exploration and evaluation three times from the same
off-line design: with the paper's steepest descent (Eqs. 11-12, ``online.improvement.rule:
paper``), with the exploration band (``exploration_band``, ``online/common.py``), which
accepts a descent step only if it keeps every state's action within the exploration's
reach, and with the trust region (``trust_region``, ``online/trust_region.py``), whose
reach per sensor grows or shrinks by each step's trial on the plant, a step the trial does
not bear out rolled back. The table says, per case and step, over the seeds:

- the share of the gap to the actual plant's optimum closed at the end of the flight
  (750, 1200, 775 passes) and at Case 1's 750 passes, mean, sd and the worst seed, of the
  9-point mean cost J (:func:`mhd_repro.cases.gap_closed`);
- the improvements that left the 9-point cost no worse than before them. The 9-point
  check flies the controllers in force through the actual plant without exploration: it
  has no noise (the same controllers give the same bits), so "no worse" is exact. A trust
  region's improvement is its period's outcome: a step rolled back leaves the cost as it
  was, no worse;
- the exit Mach at the report point at the end.

And, from the model-based redesign's runs (``baselines/``), whether the best new-step case
is ahead of it at 750 passes on the seed mean: the line under the table.

Every statistic and that line are given per seed set (the development seeds, the held-out
seeds given as ``--held-out``, and, in the CSV, all of them:
:mod:`mhd_repro.analysis.seed_sets`).

Outputs: ``runs.csv`` (one row per run, with its set), ``improvement_step.csv`` (long:
set, method, metric, seeds, mean, sd, median, min, max) and ``improvement_step.md`` (the
table of docs/improvement-step.md, the development and the held-out seeds side by side, and a line per set
shown).
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from .. import outputs
from ..cases import CASE_KEYS, CASES, NEW_STEP, STEPS, gap_closed, method_label, step_of
from . import seed_sets
from .baselines import (SET_NAMES, at, over_seeds, per_set, sets_note, shown_sets, side_by_side,
                        with_sets)
from .markdown import to_markdown
from .runs import Listed, add_run_arguments, parse_runs, read_metrics

BUDGET = 750
"""Case 1's passes, where the cases are compared with the model-based redesign."""
REFERENCE = "model_based"
"""The baseline the new step is compared with at :data:`BUDGET` (issue 16's yardstick)."""
OURS = {case: tuple(f"{case}_{suffix}" for suffix in STEPS) for case in CASE_KEYS}
"""Case -> its methods with our steps (:data:`mhd_repro.cases.STEPS`: the band, the trust
region)."""
METHODS = tuple(m for case in CASE_KEYS for m in (case, *OURS[case])) + (REFERENCE,)
"""Rows in order: each case with the paper's step, then with each of ours; the
reference."""
METRICS = ("passes", "gap_closed_end", "gap_closed_750", "improvements",
           "improvements_not_worse", "exit_mach_end")


def read_run(seed: int, method: str, run_dir) -> dict:
    """One row of ``runs.csv``: the run's gaps, its improvements and its end."""
    m = read_metrics(seed, method, run_dir)
    before, optimum = m["before"]["mean_cost"], m["optimum"]["mean_cost"]
    costs = [before] + [imp["mean_cost"] for imp in m.get("improvements", [])]
    improvements = len(costs) - 1
    not_worse = sum(after <= prior for prior, after in zip(costs, costs[1:]))
    return {"method": method, "seed": int(seed), "passes": int(m["steps"]),
            "gap_closed_end": gap_closed(before, m["after"]["mean_cost"], optimum),
            "gap_closed_750": gap_closed(before, at(m["curve"], BUDGET, "mean_cost", run_dir),
                                         optimum),
            "improvements": improvements if method != REFERENCE else np.nan,
            "improvements_not_worse": not_worse if method != REFERENCE else np.nan,
            "exit_mach_end": m["after"]["report_exit_mach"]}


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """Long table: set, method, metric, seeds, mean, sd (sample), median, min, max;
    ``runs`` with their sets (:func:`~mhd_repro.analysis.baselines.with_sets`)."""
    return per_set(runs, lambda part: over_seeds(part, METHODS, METRICS))


def verdict(summary: pd.DataFrame) -> str:
    """The line under the table, for each set shown
    (:func:`~mhd_repro.analysis.baselines.shown_sets`; named when there are two): the
    best new-step case (either step) at 750 passes against the reference on the seed mean, ahead, level
    (within 0.5 points) or behind."""
    shown = shown_sets(summary)
    lines = []
    for name in shown:
        at750 = summary[(summary.set == name) & (summary.metric == "gap_closed_750")
                        ].set_index("method")["mean"]
        band = at750[[m for m in at750.index if m in NEW_STEP]]
        if band.empty or REFERENCE not in at750:
            continue
        best = band.idxmax()
        diff = band[best] - at750[REFERENCE]
        word = "level with" if abs(diff) < 0.005 else ("ahead of" if diff > 0 else "behind")
        where = f"On {SET_NAMES[name]}, at" if len(shown) > 1 else "At"
        lines.append(f"{where} {BUDGET} passes the best case with one of our steps "
                     f"({CASES[NEW_STEP[best]].label}, {STEPS[step_of(best)][1]}) closes "
                     f"{band[best]:.1%} of the gap on "
                     f"the seed mean: {word} the {method_label(REFERENCE)} "
                     f"({at750[REFERENCE]:.1%}, {diff * 100:+.1f} points).\n")
    return "".join(lines)


def markdown(summary: pd.DataFrame, sets: dict[str, list[int]]) -> str:
    """``improvement_step.md``: a row per case and step, the development and the held-out
    seeds side by side, then which seeds those are (``sets``: set -> its seeds) and
    :func:`verdict`."""
    def cells(r: pd.DataFrame) -> dict[str, str]:
        end, exit_mach = r.loc["gap_closed_end"], r.loc["exit_mach_end"]
        row = {"seeds": f"{int(r.seeds.iloc[0])}",
               "passes": f"{r.loc['passes', 'mean']:.0f}",
               "end": f"{end['mean']:.1%} ± {end.sd:.1%}", "worst": f"{end['min']:.1%}",
               "at750": f"{r.loc['gap_closed_750', 'mean']:.1%}",
               "exit": f"{exit_mach['mean']:.3f} ± {exit_mach.sd:.3f}", "kept": "-"}
        if "improvements" in r.index:
            total = r.loc["improvements", "mean"] * r.loc["improvements", "seeds"]
            kept = r.loc["improvements_not_worse", "mean"] * r.loc["improvements", "seeds"]
            row["kept"] = f"{kept:.0f} of {total:.0f} ({kept / total:.0%})"
        return row

    wide = [{"method": method_label(method), **side_by_side(summary, {"method": method}, cells)}
            for method in METHODS if method in set(summary.method)]
    columns = {"method": ("method", "{}"), "seeds": ("seeds", "{}"),
               "passes": ("passes", "{}"),
               "end": ("gap closed at the end, mean ± sd", "{}"),
               "worst": ("worst seed", "{}"), "at750": (f"at {BUDGET} passes, mean", "{}"),
               "kept": ("improvements not raising the 9-point cost", "{}"),
               "exit": ("exit Mach at the end, mean ± sd", "{}")}
    return (to_markdown(pd.DataFrame(wide), columns) + "\n" + sets_note(sets, summary)
            + verdict(summary))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    seed_sets.add_arguments(parser)
    outputs.add_arguments(parser, OUTPUTS, None)


OUTPUTS = {"runs": "runs.csv", "csv": "improvement_step.csv",
           "markdown": "improvement_step.md"}
"""The stage's outputs: name -> file name under --out-dir."""


def run(args) -> int:
    listed: list[Listed] = parse_runs(args, METHODS)
    runs = with_sets(pd.DataFrame([read_run(seed, method, run_dir)
                                   for seed, _, method, run_dir in listed]), args.held_out)
    missing = [m for m in METHODS if m not in set(runs.method)]
    if missing:
        raise ValueError(f"the run list has no run of {missing}: the table compares each "
                         "case's three steps and the model-based redesign")
    summary = summarise(runs)
    paths = outputs.paths(args, OUTPUTS)
    runs.to_csv(paths["runs"], index=False)
    summary.to_csv(paths["csv"], index=False)
    table = markdown(summary, seed_sets.split(runs.seed, args.held_out))
    paths["markdown"].write_text(table)
    print(table)
    return 0
