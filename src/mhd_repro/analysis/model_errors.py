"""Every method on each model-error family, over seeds: when is on-line Q-learning worth
its passes? (`snakemake model_errors`, docs/model-errors.md).

A family is the experiment's actual plant with some ``actual_plant`` values replaced
(``physics/model_error.py``): the reference (recombination x1.6 alone), sensor noise, a
recombination drift, a leg-to-leg load disturbance. Each run's learning curve (the
verification on the 9 points every 30 passes, no exploration) gives, at 150, 300 and 750
passes (Case 1's budget, the baselines'), the share of the gap closed between the
off-line design and the optimum of the plant the verification flies (for the drift, the
plant at the drift's end), and the exit Mach at the report point; Cases 2 and 3 are read
at their ends too (1200 and 775 passes). From the whole curve, the passes after which the
gap closed reaches 50%, 80% and 90% and stays there to the run's end
(:func:`mhd_repro.analysis.baselines.passes_to`).

Every statistic is given once per seed set (the development seeds, the held-out seeds
given as ``--held-out``, all of them: :mod:`mhd_repro.analysis.seed_sets`), and each
family's methods are ranked by the gap closed at 750 passes on every set, the first place
printed only if the sets agree (:func:`mhd_repro.analysis.baselines.ranking`).

Outputs: ``runs.csv`` (a row per family, method and seed, with its set),
``model_errors.csv`` (long: set, family, method, metric, seeds, mean, sd, median, min,
max), ``model_errors_ranking.csv`` (a row per family and set: family and the ranking's
columns) and ``model_errors.md`` (the table of docs/model-errors.md, the development and the held-out
seeds side by side, then a line per family: the method ranked first at 750 passes on
every set or "not robust", each set's first two and their paired difference; the lines
the verdicts of docs/model-errors.md are checked against).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from .. import outputs
from ..cases import OFF_THE_SHELF, gap_closed, method_label
from . import seed_sets
from .baselines import METHODS as COMPARED
from .baselines import (PASSES, PASSES_TO, PASSES_TO_HEADERS, over_seeds, passes_cell, per_set,
                        ranking_line, run_row, sets_note, side_by_side, with_sets)
from .baselines import ranking as set_ranking
from .markdown import to_markdown
from .runs import read_metrics, read_report_point

BUDGET = PASSES[-1]
"""Case 1's budget and the baselines': the exit Mach is read here."""
METHODS = COMPARED + tuple(OFF_THE_SHELF)
"""The rows of each family, in order: Cases 1-3 with either step, the baselines, SAC."""
FAMILIES = {"reference": set(), "sensor_noise": {"sensor_noise"},
            "recombination_drift": {"recombination_drift", "drift_passes"},
            "load_disturbance": {"load_factor_spread"}}
"""Family -> the keys of its runs' ``model_error`` in ``metrics.json`` (config
``actual_plant``; the reference's runs have none)."""
FAMILY_LABELS = {"reference": "reference (recombination x1.6)",
                 "sensor_noise": "sensor noise", "recombination_drift": "recombination drift",
                 "load_disturbance": "load disturbance"}
METRICS = ("passes",) + tuple(f"gap_closed_{n}" for n in PASSES) + (
    "gap_closed_end", f"exit_mach_{BUDGET}", "exit_mach_end") + PASSES_TO

Listed = tuple[int, str, str, Path]
"""One ``--run``: (seed, family, method, run directory)."""


def read_run(seed: int, family: str, method: str, run_dir: Path) -> dict:
    """One row of ``runs.csv``; ValueError if the run flew another family, case, rule or
    seed than the list says."""
    m = read_metrics(seed, method, run_dir)
    flown = set(m.get("model_error", {}))
    if flown != FAMILIES[family]:
        raise ValueError(f"{run_dir}/metrics.json flew the model error {sorted(flown) or 'none'}"
                         f"; the run list says family {family!r} "
                         f"({sorted(FAMILIES[family]) or 'none'})")
    row = {"family": family, **run_row(m, seed, method, run_dir, BUDGET)}
    exit_mach = row.pop(f"exit_mach_{BUDGET}")          # the end's gap first, as before
    row["gap_closed_end"] = gap_closed(row["before_mean_cost"], m["after"]["mean_cost"],
                                       row["optimum_mean_cost"])
    row[f"exit_mach_{BUDGET}"] = exit_mach
    row["exit_mach_end"] = m["after"]["report_exit_mach"]
    return row


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """Long table: set, family, method, metric, seeds, mean, sd (sample), median, min,
    max (:func:`~mhd_repro.analysis.baselines.over_seeds`); sets in
    :data:`~mhd_repro.analysis.seed_sets.SETS` order, families in :data:`FAMILIES`',
    methods in :data:`METHODS`'. ``runs``: a row per run with its set
    (:func:`~mhd_repro.analysis.baselines.with_sets`)."""
    def families(part: pd.DataFrame) -> pd.DataFrame:
        tables = [over_seeds(part[part.family == family], METHODS, METRICS).assign(family=family)
                  for family in FAMILIES if family in set(part.family)]
        table = pd.concat(tables, ignore_index=True)
        return table[["family"] + [c for c in table.columns if c != "family"]]
    return per_set(runs, families)


def ranking(runs: pd.DataFrame) -> pd.DataFrame:
    """Each family's methods ranked by the gap closed at :data:`BUDGET` passes on every
    seed set: a row per family and set, the family first, then
    :func:`mhd_repro.analysis.baselines.ranking`'s columns (SAC, flown on fewer seeds,
    paired on its own)."""
    tables = [set_ranking(runs[runs.family == family], f"gap_closed_{BUDGET}", METHODS)
              .assign(family=family) for family in FAMILIES if family in set(runs.family)]
    table = pd.concat(tables, ignore_index=True)
    return table[["family"] + [c for c in table.columns if c != "family"]]


def verdicts(ranks: pd.DataFrame) -> str:
    """A line per family (:func:`mhd_repro.analysis.baselines.ranking_line`): the method
    ranked first at :data:`BUDGET` passes on every seed set, or "not robust", and each
    set's first two with their paired difference (the verdicts of docs/model-errors.md name the same
    method)."""
    return "".join(ranking_line(part, BUDGET, FAMILY_LABELS[family])
                   for family, part in ranks.groupby("family", sort=False))


def markdown(summary: pd.DataFrame, ranks: pd.DataFrame, sets: dict[str, list[int]],
             report: str) -> str:
    """``model_errors.md``: a row per family and method (mean ± sd over seeds, the worst
    seed at the budget, the end where a case flies longer, the passes to each share of the
    gap), the development and the held-out seeds side by side; then which seeds those
    are, and :func:`verdicts`. ``sets``: set -> its seeds
    (:func:`mhd_repro.analysis.seed_sets.split`); ``report`` names the report point."""
    def cells(r: pd.DataFrame) -> dict[str, str]:
        pct = lambda metric: f"{r.loc[metric, 'mean']:.0%} ± {r.loc[metric, 'sd']:.0%}"
        passes = int(r.loc["passes", "mean"])
        return {"seeds": f"{int(r.seeds.iloc[0])}",
                **{f"gap_{n}": pct(f"gap_closed_{n}") for n in PASSES},
                "worst": f"{r.loc[f'gap_closed_{BUDGET}', 'min']:.0%}",
                "end": "" if passes == BUDGET else f"{pct('gap_closed_end')} ({passes})",
                **{c: passes_cell(r.loc[c]) for c in PASSES_TO},
                "exit": f"{r.loc[f'exit_mach_{BUDGET}', 'mean']:.3f} ± "
                        f"{r.loc[f'exit_mach_{BUDGET}', 'sd']:.3f}"}

    rows = set(zip(summary.family, summary.method))
    wide = [{"family": FAMILY_LABELS[family], "method": method_label(method),
             **side_by_side(summary, {"family": family, "method": method}, cells)}
            for family in FAMILIES for method in METHODS if (family, method) in rows]
    columns = {"family": ("family", "{}"), "method": ("method", "{}"),
               "seeds": ("seeds", "{}"),
               **{f"gap_{n}": (f"gap closed at {n} passes", "{}") for n in PASSES},
               "worst": (f"worst seed at {BUDGET}", "{}"),
               "end": ("at the end (passes)", "{}"),
               **PASSES_TO_HEADERS,
               "exit": (f"exit Mach at {report} after {BUDGET} passes", "{}")}
    return (to_markdown(pd.DataFrame(wide), columns) + "\n" + sets_note(sets, summary)
            + verdicts(ranks))


# --- CLI --------------------------------------------------------------------------------
def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """``--run SEED FAMILY METHOD DIR`` (repeated) and ``--exit-mach-target``."""
    parser.add_argument("--run", nargs=4, action="append", required=True,
                        metavar=("SEED", "FAMILY", "METHOD", "DIR"),
                        help="one run: seed, model-error family, method, and the directory "
                             "holding its metrics.json")
    parser.add_argument("--exit-mach-target", type=float, required=True, metavar="M_E",
                        help="M_e of Eq. 3 (config cost.exit_mach_target)")


def parse_runs(args) -> list[Listed]:
    """The ``--run`` arguments, typed; ValueError names a bad one."""
    runs = []
    for seed, family, method, run_dir in args.run:
        if family not in FAMILIES or method not in METHODS:
            raise ValueError(f"--run {seed} {family} {method}: expected a family of "
                             f"{list(FAMILIES)} and a method of {list(METHODS)}")
        if not seed.isdigit():
            raise ValueError(f"--run {seed} {family} {method}: SEED must be an integer")
        runs.append((int(seed), family, method, Path(run_dir)))
    return runs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    seed_sets.add_arguments(parser)
    outputs.add_arguments(parser, OUTPUTS, None)


OUTPUTS = {"runs": "runs.csv", "csv": "model_errors.csv",
           "ranking": "model_errors_ranking.csv", "markdown": "model_errors.md"}
"""The stage's outputs: name -> file name under --out-dir."""


def run(args) -> int:
    listed = parse_runs(args)
    runs = with_sets(pd.DataFrame([read_run(*run) for run in listed]), args.held_out)
    summary = summarise(runs)
    ranks = ranking(runs)
    paths = outputs.paths(args, OUTPUTS)
    runs.to_csv(paths["runs"], index=False)
    summary.to_csv(paths["csv"], index=False)
    ranks.to_csv(paths["ranking"], index=False)
    table = markdown(summary, ranks, seed_sets.split(runs.seed, args.held_out),
                     read_report_point(listed))
    paths["markdown"].write_text(table)
    print(table)
    return 0
