"""Every method on each model-error family, over seeds: when is on-line Q-learning worth
its passes? (`snakemake model_errors`, README "Model errors of several kinds").

A family is the experiment's actual plant with some ``actual_plant`` values replaced
(``physics/model_error.py``): the reference (recombination x1.6 alone), sensor noise, a
recombination drift, a leg-to-leg load disturbance. Each run's learning curve (the
verification on the 9 points every 30 passes, no exploration) gives, at 150, 300 and 750
passes (Case 1's budget, the baselines'), the share of the gap closed between the
off-line design and the optimum of the plant the verification flies (for the drift, the
plant at the drift's end), and the exit Mach at the report point; Cases 2 and 3 are read
at their ends too (1200 and 775 passes).

Outputs: ``runs.csv`` (a row per family, method and seed), ``model_errors.csv`` (long:
family, method, metric, seeds, mean, sd, min, max) and ``model_errors.md`` (the README's
table, then the method ranked first per family at 750 passes: the line the README's
verdicts are checked against).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from .. import outputs
from ..cases import OFF_THE_SHELF, gap_closed, method_label
from .baselines import METHODS as COMPARED, PASSES, over_seeds, run_row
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
    "gap_closed_end", f"exit_mach_{BUDGET}", "exit_mach_end")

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
    """Long table: family, method, metric, seeds, mean, sd (sample), min, max; families in
    :data:`FAMILIES` order, methods in :data:`METHODS`'."""
    parts = []
    for family in [f for f in FAMILIES if f in set(runs.family)]:
        part = over_seeds(runs[runs.family == family], METHODS, METRICS)
        parts.append(part.assign(family=family))
    summary = pd.concat(parts, ignore_index=True)
    return summary[["family"] + [c for c in summary.columns if c != "family"]]


def ranking(summary: pd.DataFrame) -> dict[str, pd.Series]:
    """Family -> its methods' mean gap closed at :data:`BUDGET` passes, best first."""
    at_budget = summary[summary.metric == f"gap_closed_{BUDGET}"]
    return {family: part.set_index("method")["mean"].sort_values(ascending=False, kind="stable")
            for family, part in at_budget.groupby("family", sort=False)}


def verdicts(summary: pd.DataFrame) -> str:
    """A line per family: the method ranked first at :data:`BUDGET` passes on the seed
    mean, and the runner-up (the README's verdicts name the same method)."""
    lines = []
    for family, order in ranking(summary).items():
        first, second = order.index[0], order.index[1] if len(order) > 1 else None
        line = (f"- {FAMILY_LABELS[family]}: first at {BUDGET} passes, "
                f"{method_label(first)} ({order.iloc[0]:.1%})")
        if second is not None:
            line += (f"; then {method_label(second)} ({order.iloc[1]:.1%}, "
                     f"{(order.iloc[0] - order.iloc[1]) * 100:.1f} points behind)")
        lines.append(line + ".")
    return "\n".join(lines) + "\n"


def markdown(summary: pd.DataFrame, report: str) -> str:
    """``model_errors.md``: a row per family and method (mean ± sd over seeds, the worst
    seed at the budget, the end where a case flies longer), then :func:`verdicts`;
    ``report`` names the report point."""
    wide = []
    for (family, method), part in summary.groupby(["family", "method"], sort=False):
        r = part.set_index("metric")
        pct = lambda metric: f"{r.loc[metric, 'mean']:.0%} ± {r.loc[metric, 'sd']:.0%}"
        passes = int(r.loc["passes", "mean"])
        row = {"family": FAMILY_LABELS[family], "method": method_label(method),
               "seeds": int(r.seeds.iloc[0]),
               **{f"gap_{n}": pct(f"gap_closed_{n}") for n in PASSES},
               "worst": f"{r.loc[f'gap_closed_{BUDGET}', 'min']:.0%}",
               "end": ("" if passes == BUDGET else
                       f"{pct('gap_closed_end')} ({passes})"),
               "exit": f"{r.loc[f'exit_mach_{BUDGET}', 'mean']:.3f} ± "
                       f"{r.loc[f'exit_mach_{BUDGET}', 'sd']:.3f}"}
        wide.append(row)
    columns = {"family": ("family", "{}"), "method": ("method", "{}"),
               "seeds": ("seeds", "{}"),
               **{f"gap_{n}": (f"gap closed at {n} passes", "{}") for n in PASSES},
               "worst": (f"worst seed at {BUDGET}", "{}"),
               "end": ("at the end (passes)", "{}"),
               "exit": (f"exit Mach at {report} after {BUDGET} passes", "{}")}
    return to_markdown(pd.DataFrame(wide), columns) + "\n" + verdicts(summary)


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
    outputs.add_arguments(parser, OUTPUTS, None)


OUTPUTS = {"runs": "runs.csv", "csv": "model_errors.csv", "markdown": "model_errors.md"}
"""The stage's outputs: name -> file name under --out-dir."""


def run(args) -> int:
    listed = parse_runs(args)
    runs = pd.DataFrame([read_run(*run) for run in listed])
    summary = summarise(runs)
    paths = outputs.paths(args, OUTPUTS)
    runs.to_csv(paths["runs"], index=False)
    summary.to_csv(paths["csv"], index=False)
    table = markdown(summary, read_report_point(listed))
    paths["markdown"].write_text(table)
    print(table)
    return 0
