"""The results table over the seeds, and the paper's values judged against it on each
seed set.

Every seed runs the whole chain (off-line design, Q initialisation, the three cases) at
the experiment's model error. One seed's comparison with the paper is a draw: the paper
reports one run, so its number is judged as one more draw of ours. For each row of the
results table (the design "before", each case "after", the actual plant's optimum) and
each measure (exit Mach at the report point, 9-point mean J, gap to the optimum closed)
this gives, on each seed set (:mod:`mhd_repro.analysis.seed_sets`: the development
seeds, the held-out seeds, all), the mean, the sample standard deviation, the range, the
value of the config's ``seed`` (the run Figs. 4-9 draw, a development seed), and the 95%
prediction interval of one run,

    mean +- t(0.975, n - 1) sd sqrt(1 + 1/n),

with whether the paper's value lies in it and how far it lies from the interval's nearer
edge, in units of the set's sd (:func:`distance_sd`: positive inside, negative outside),
so that a verdict near an edge shows as one. The paper check's verdict is "inside" or
"outside" when every set says so, "not robust" when they differ
(:func:`mhd_repro.analysis.verdicts.agreement`): a verdict that holds on the development
seeds, where every setting was chosen, but not on the held-out ones is never picked.

Outputs (:func:`write_tables`, :data:`OUTPUTS`): ``runs.csv`` (one row per seed and case,
as :func:`mhd_repro.analysis.runs.collect` reads it), ``seeds.csv`` (long: stage,
measure, set, statistics), ``seeds.md`` (the table of docs/paper.md: all the seeds, with each
set's mean beside them when some are held out), ``paper_check.csv`` and
``paper_check.md`` (one row per paper value: each set's interval, inside or not, the
distance in sd, and the verdict).
"""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

from .. import outputs
from ..cases import CASE_KEYS, CASES, PAPER_EXIT_MACH_AFTER, PAPER_EXIT_MACH_BEFORE
from . import seed_sets
from .markdown import to_markdown
from .runs import add_run_arguments, collect, parse_runs, read_report_point
from .verdicts import agreement

CONFIDENCE = 0.95
"""Coverage of the prediction interval of one run."""

MEASURES = ("exit_mach", "mean_cost", "gap_closed")
"""The results table's measures: exit Mach at the report point, 9-point mean J, gap to
the optimum closed."""


def measure_names(report: str) -> dict[str, str]:
    """Measure -> its name in ``seeds.md`` (the results table's columns); ``report`` names
    the report point (:func:`mhd_repro.analysis.runs.report_point`)."""
    return {"exit_mach": f"exit Mach at {report}", "mean_cost": "9-point mean J",
            "gap_closed": "gap to optimum closed"}


def prediction_interval(values, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The interval that holds one more run with probability ``confidence``, for normal
    draws: mean +- t((1 + c)/2, n - 1) sd sqrt(1 + 1/n). NaNs for fewer than two values."""
    values = np.asarray(values, float)
    n = len(values)
    if n < 2:
        return np.nan, np.nan
    half = (stats.t.ppf((1 + confidence) / 2, n - 1) * values.std(ddof=1)
            * np.sqrt(1 + 1 / n))
    return float(values.mean() - half), float(values.mean() + half)


def per_stage(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (stage, seed) with the three measures, from ``collect``'s table.

    The design ("before") and the optimum do not depend on the case: they are read from
    the first case's run and checked against the others (a mismatch means the runs came
    from different designs).
    """
    rows = []
    for seed, group in runs.groupby("seed", sort=True):
        group = group.set_index("case")
        missing = [c for c in CASE_KEYS if c not in group.index]
        if missing:
            raise ValueError(f"seed {seed}: no run of case(s) {missing}")
        for column in ("before_exit_mach", "before_mean_cost", "optimum_mean_cost"):
            if np.ptp(group.loc[list(CASE_KEYS), column].to_numpy()) > 1e-12:
                raise ValueError(f"seed {seed}: the cases disagree on {column} "
                                 f"{group[column].tolist()}: not one design and optimum")
        first = group.loc[CASE_KEYS[0]]
        rows.append({"stage": "before", "seed": seed, "exit_mach": first.before_exit_mach,
                     "mean_cost": first.before_mean_cost, "gap_closed": 0.0})
        rows += [{"stage": case, "seed": seed, "exit_mach": group.loc[case, "after_exit_mach"],
                  "mean_cost": group.loc[case, "after_mean_cost"],
                  "gap_closed": group.loc[case, "gap_closed"]} for case in CASE_KEYS]
        rows.append({"stage": "optimum", "seed": seed, "exit_mach": first.optimum_exit_mach,
                     "mean_cost": first.optimum_mean_cost, "gap_closed": 1.0})
    return pd.DataFrame(rows)


STAGE_NAMES = {"before": "off-line design (before)",
               **{key: case.label for key, case in CASES.items()},
               "optimum": "optimum of the actual plant"}
"""Stage -> its row name (the results table's)."""
PAPER = {("before", "exit_mach"): PAPER_EXIT_MACH_BEFORE,
         **{(case, "exit_mach"): value for case, value in PAPER_EXIT_MACH_AFTER.items()}}
"""The paper's values (Sec. VI): the exit Mach at the report point only."""


def distance_sd(value: float, low: float, high: float, sd: float) -> float:
    """Signed distance of ``value`` from the nearer edge of the interval [low, high], in
    units of ``sd``: positive inside, negative outside, 0 on an edge; NaN without an
    interval (fewer than two seeds). A verdict at +0.1 sd sits on the edge, one at +2 sd
    does not."""
    return float(np.minimum(value - low, high - value) / sd)


def statistics(runs: pd.DataFrame, main_seed: int, held_out: Iterable[int] = ()
               ) -> pd.DataFrame:
    """The seed statistics of every (stage, measure) of the results table, on each seed
    set.

    Parameters
    ----------
    runs : DataFrame
        :func:`mhd_repro.analysis.runs.collect`'s table.
    main_seed : int
        The config's seed; a development seed.
    held_out : iterable of int
        The held-out seeds among the runs (:func:`mhd_repro.analysis.seed_sets.split`);
        the others are development seeds.

    Returns
    -------
    DataFrame
        One row per (stage, measure, set), the sets in :data:`~.seed_sets.SETS`' order
        and only those with seeds. Columns stage, measure, set, seeds, mean, sd, min, max,
        main_seed (the value of the config's seed; NaN in a set without it), paper (NaN
        where the paper gives none), pi_low, pi_high (95% prediction interval of one run;
        NaN for fewer than two seeds), paper_in_interval and paper_distance_sd
        (:func:`distance_sd`; both NaN without a paper value or an interval). The
        definitional rows (gap closed by the design, 0, and by the optimum, 1) are left
        out.
    """
    table = per_stage(runs)
    if main_seed not in set(table.seed):
        raise ValueError(f"the config's seed {main_seed} is not among the seeds run "
                         f"{sorted(set(table.seed))}")
    sets = seed_sets.split(table.seed, held_out)
    if main_seed in sets.get(seed_sets.HELD_OUT, []):
        raise ValueError(f"the config's seed {main_seed} is a held-out seed: the run the "
                         "figures draw must be a development seed")
    rows = []
    for stage in STAGE_NAMES:
        part = table[table.stage == stage].set_index("seed")
        for measure in MEASURES:
            if measure == "gap_closed" and stage in ("before", "optimum"):
                continue
            paper = PAPER.get((stage, measure), np.nan)
            for name, members in sets.items():
                values = part.loc[members, measure].to_numpy(float)
                sd = values.std(ddof=1) if len(values) > 1 else np.nan
                low, high = prediction_interval(values)
                judged = not (np.isnan(paper) or np.isnan(low))
                rows.append({
                    "stage": stage, "measure": measure, "set": name, "seeds": len(values),
                    "mean": values.mean(), "sd": sd, "min": values.min(),
                    "max": values.max(),
                    "main_seed": part.loc[main_seed, measure] if main_seed in members
                    else np.nan,
                    "paper": paper, "pi_low": low, "pi_high": high,
                    "paper_in_interval": bool(low <= paper <= high) if judged else np.nan,
                    "paper_distance_sd": distance_sd(paper, low, high, sd) if judged
                    else np.nan})
    return pd.DataFrame(rows)


INSIDE, OUTSIDE = "inside", "outside"
"""One seed set's verdict on a paper value."""


def paper_check(table: pd.DataFrame) -> pd.DataFrame:
    """One row per paper value: each seed set's verdict on it and whether they agree.

    Parameters
    ----------
    table : DataFrame
        :func:`statistics`' table.

    Returns
    -------
    DataFrame
        Columns stage, measure, paper; for each set of ``table`` (``{set}`` its name,
        ``development``, ``held-out``, ``all``) ``{set}_seeds``, ``{set}_pi_low``,
        ``{set}_pi_high``, ``{set}_inside`` (NaN without an interval) and
        ``{set}_distance_sd`` (:func:`distance_sd`); and verdict: "inside" or "outside"
        when every set that has an interval says so, "not robust" when they differ
        (:func:`mhd_repro.analysis.verdicts.agreement`), None when no set has one.
    """
    judged = table[table.paper.notna()]
    rows = []
    for (stage, measure), part in judged.groupby(["stage", "measure"], sort=False):
        row = {"stage": stage, "measure": measure, "paper": part.paper.iloc[0]}
        per_set = {}
        for r in part.itertuples():
            row |= {f"{r.set}_seeds": r.seeds, f"{r.set}_pi_low": r.pi_low,
                    f"{r.set}_pi_high": r.pi_high, f"{r.set}_inside": r.paper_in_interval,
                    f"{r.set}_distance_sd": r.paper_distance_sd}
            per_set[r.set] = (None if pd.isna(r.paper_in_interval) else
                              INSIDE if r.paper_in_interval else OUTSIDE)
        rows.append({**row, "verdict": agreement(per_set)})
    return pd.DataFrame(rows)


def _format(measure: str, value) -> str:
    """A value of ``measure`` as ``seeds.md`` prints it ("-" if missing)."""
    if pd.isna(value):
        return "-"
    return f"{value:.0%}" if measure == "gap_closed" else f"{value:.3f}"


def readme_table(table: pd.DataFrame, check: pd.DataFrame, report: str) -> pd.DataFrame:
    """``statistics`` as printed in ``seeds.md``: one row per (stage, measure), the
    statistics of all the seeds, with the mean ± sd of each set :func:`.seed_sets.shown`
    puts beside them (none without held-out seeds) and, for a paper value, the paper
    check's verdict (``check``, :func:`paper_check`: yes, no or not robust); ``report``
    names the report point."""
    names = measure_names(report)
    inside = {(r.stage, r.measure): {INSIDE: "yes", OUTSIDE: "no"}.get(r.verdict, r.verdict)
              for r in check.itertuples()}
    beside = [s for s in seed_sets.shown(table["set"].unique()) if s != seed_sets.ALL]
    rows = []
    for (stage, measure), part in table.groupby(["stage", "measure"], sort=False):
        part = part.set_index("set")
        r = part.loc[seed_sets.ALL]
        row = {"stage": STAGE_NAMES[stage], "measure": names[measure],
               "mean_sd": f"{_format(measure, r['mean'])} ± {_format(measure, r.sd)}"}
        row |= {name: f"{_format(measure, part.loc[name, 'mean'])} ± "
                      f"{_format(measure, part.loc[name, 'sd'])}" for name in beside}
        rows.append(row | {
            "range": f"{_format(measure, r['min'])} - {_format(measure, r['max'])}",
            "main_seed": _format(measure, r.main_seed),
            "interval": f"{_format(measure, r.pi_low)} - {_format(measure, r.pi_high)}",
            "paper": "-" if pd.isna(r.paper) else f"{r.paper:.2f}",
            "inside": inside.get((stage, measure), "-")})
    return pd.DataFrame(rows)


def readme_columns(sets: dict[str, list[int]], main_seed: int) -> dict[str, tuple[str, str]]:
    """Headers of ``seeds.md``; ``sets`` as :func:`.seed_sets.split` gives them."""
    beside = [s for s in seed_sets.shown(sets) if s != seed_sets.ALL]
    return {"stage": ("controllers", "{}"), "measure": ("measure", "{}"),
            "mean_sd": (f"mean ± sd, {len(sets[seed_sets.ALL])} seeds", "{}"),
            **{name: (f"{name} ({len(sets[name])})", "{}") for name in beside},
            "range": ("min - max", "{}"), "main_seed": (f"seed {main_seed}", "{}"),
            "interval": (f"{CONFIDENCE:.0%} prediction interval of one run", "{}"),
            "paper": ("paper (Sec. VI)", "{}"), "inside": ("paper inside", "{}")}


def check_table(check: pd.DataFrame, sets: dict[str, list[int]]) -> tuple[
        pd.DataFrame, dict[str, tuple[str, str]]]:
    """:func:`paper_check` as printed in ``paper_check.md``, and its headers: per set
    :func:`.seed_sets.shown` shows, the interval and where the paper's value lies
    ("1.453 - 1.536, inside by 0.92 sd"); then the verdict."""
    shown = seed_sets.shown(sets)

    def cell(row, name):
        if pd.isna(row[f"{name}_inside"]):
            return "-"
        where = INSIDE if row[f"{name}_inside"] else OUTSIDE
        return (f"{row[f'{name}_pi_low']:.3f} - {row[f'{name}_pi_high']:.3f}, {where} by "
                f"{abs(row[f'{name}_distance_sd']):.2f} sd")

    rows = [{"stage": STAGE_NAMES[row.stage], "paper": f"{row.paper:.2f}",
             **{name: cell(row, name) for name in shown}, "verdict": row.verdict}
            for _, row in check.iterrows()]
    columns = {"stage": ("controllers", "{}"), "paper": ("paper (Sec. VI)", "{}"),
               **{name: (f"{name} ({len(sets[name])} seeds): {CONFIDENCE:.0%} interval",
                         "{}") for name in shown},
               "verdict": ("verdict", "{}")}
    return pd.DataFrame(rows), columns


OUTPUTS = {"runs": "runs.csv", "csv": "seeds.csv", "markdown": "seeds.md",
           "paper_check_csv": "paper_check.csv", "paper_check_markdown": "paper_check.md"}
"""The stage's outputs: name -> file name under --out-dir."""


def write_tables(runs: pd.DataFrame, main_seed: int, paths: dict[str, Path], report: str,
                 held_out: Iterable[int] = ()) -> dict[str, Path]:
    """Write the per-seed runs, the statistics and the paper check, each as CSV and as
    Markdown, to ``paths`` (:data:`OUTPUTS`' names); ``report`` names the report point,
    ``held_out`` the held-out seeds among the runs."""
    table = statistics(runs, main_seed, held_out)
    check = paper_check(table)
    sets = seed_sets.split(runs.seed, held_out)
    runs.drop(columns=["run_dir"]).to_csv(paths["runs"], index=False)
    table.to_csv(paths["csv"], index=False)
    paths["markdown"].write_text(to_markdown(readme_table(table, check, report),
                                             readme_columns(sets, main_seed)))
    check.to_csv(paths["paper_check_csv"], index=False)
    paths["paper_check_markdown"].write_text(to_markdown(*check_table(check, sets)))
    return paths


# --- CLI --------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    seed_sets.add_arguments(parser)
    parser.add_argument("--main-seed", type=int, required=True,
                        help="the config's seed (the run the figures draw; a development "
                             "seed)")
    outputs.add_arguments(parser, OUTPUTS, None)


def run(args) -> int:
    listed = parse_runs(args)
    runs = collect(listed)
    paths = write_tables(runs, args.main_seed, outputs.paths(args, OUTPUTS),
                         read_report_point(listed), args.held_out)
    print(f"seeds: {runs.seed.nunique()} seeds -> " + ", ".join(map(str, paths.values())))
    print(paths["markdown"].read_text())
    print(paths["paper_check_markdown"].read_text())
    return 0
