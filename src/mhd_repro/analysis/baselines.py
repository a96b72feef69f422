"""The baselines against Cases 1-3 at equal passes through the actual plant, over seeds.

Every run's learning curve (the verification on the 9 points every 30 passes, no
exploration) gives, at 150, 300 and 750 passes, the share of the gap between the
off-line design and the actual plant's optimum closed, (J_before - J) / (J_before - J_opt)
of the 9-point mean cost J, and the exit Mach at the report point after the budget: the
passes the baselines flew, Case 1's 750 (config ``baselines.passes``). Case 2 flies 1200
passes and Case 3 775: they are read at the budget, mid-run for Case 2. The three cases
flown with the exploration band (``simultaneous_band``, ...: the new improvement step of
``online/common.py``) are rows of their own beside the paper's. From the whole curve, the
passes after which the gap closed reaches 50%, 80% and 90% and stays there to the run's
end (:func:`passes_to`; "never" where it does not).

The seeds fall into sets (:mod:`mhd_repro.analysis.seed_sets`: the development seeds,
the held-out seeds given as ``--held-out``, all of them); every statistic is given once
per set, and the methods are ranked by the gap closed at the budget on each set, the
first place printed only if every set agrees (:func:`ranking`).

Outputs: ``runs.csv`` (one row per method and seed: the set, the gaps, the passes to each
share of the gap, ``inf`` for never, the exit Mach), ``baselines.csv`` (long: set,
method, metric, seeds, mean, sd, median, min, max; :func:`over_seeds`),
``baselines_ranking.csv`` (a row per set: :func:`ranking`'s columns) and ``baselines.md``
(the table of docs/baselines.md, the development and the held-out seeds side by side, then the
ranking's line).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np
import pandas as pd

from .. import outputs
from ..cases import BASELINES, CASE_KEYS, NEW_STEP, gap_closed, method_label
from . import seed_sets
from .markdown import to_markdown
from .runs import Listed, add_run_arguments, parse_runs, read_metrics, read_report_point
from .verdicts import NOT_ROBUST, agreement

PASSES = (150, 300, 750)
"""Passes at which the gap closed is compared."""
LEVELS = (0.5, 0.8, 0.9)
"""Shares of the gap closed whose passes to reach and keep are given (:func:`passes_to`)."""
PASSES_TO = tuple(f"passes_to_{round(100 * level)}" for level in LEVELS)
"""The columns of :data:`LEVELS`: ``passes_to_50``, ``passes_to_80``, ``passes_to_90``."""
NEVER = math.inf
"""The passes to a share a run never reaches and keeps: more than any count, so that a
median and a worst seed order it last (``inf`` in the CSVs, "never" in the tables)."""
METHODS = CASE_KEYS + tuple(NEW_STEP) + tuple(BASELINES)
"""The rows, in order: Cases 1-3 (the paper's step), the same with the exploration band
(``online.improvement.rule``), the baselines."""
LABELS = {method: method_label(method) for method in METHODS}
"""Method -> its row name (:func:`mhd_repro.cases.method_label`)."""
SHOWN = (seed_sets.DEVELOPMENT, seed_sets.HELD_OUT)
"""The seed sets a markdown table shows side by side; all the seeds together are in the
CSVs and the ranking."""
SET_NAMES = {seed_sets.DEVELOPMENT: "the development seeds",
             seed_sets.HELD_OUT: "the held-out seeds", seed_sets.ALL: "all the seeds"}
"""Set -> its name in the tables' lines."""


def read_budget(runs: list[Listed]) -> int:
    """The passes the baselines flew (the ``steps`` of their ``metrics.json``), at which
    the exit Mach is compared; ValueError if the list has no baseline run or they flew
    different numbers of passes."""
    steps = {int(read_metrics(seed, method, run_dir)["steps"])
             for seed, _, method, run_dir in runs if method in BASELINES}
    if len(steps) != 1:
        raise ValueError("the baseline runs must all fly the same passes (the budget), "
                         f"they flew {sorted(steps) or 'none: no baseline run'}")
    return steps.pop()


def at(curve: list[dict], passes: int, key: str, where: Path) -> float:
    """The learning curve's ``key`` at ``passes`` (ValueError if the run never got there)."""
    for point in curve:
        if point["step"] == passes:
            return float(point[key])
    raise ValueError(f"{where}: the learning curve has no point at {passes} passes")


def passes_to(steps: Sequence[int], gaps: Sequence[float], level: float) -> float:
    """The passes after which a run's gap closed reaches ``level`` and stays there.

    Parameters
    ----------
    steps : sequence of int, (points,)
        The learning curve's pass counts, increasing: the verifications every 30 passes
        from 0 to the run's end.
    gaps : sequence of float, (points,)
        The share of the gap closed at each (of the 9-point mean cost J).
    level : float
        The share, 0.8 for 80%.

    Returns
    -------
    float
        The first pass count from which the gap closed is >= ``level`` at every later
        verification to the curve's end, :data:`NEVER` if it is below at the last one.
        The whole curve counts, not the budget: Case 2 (1200 passes) or Case 3 (775)
        that falls below the level after 750 passes is judged on its fall, and one that
        gets there after 750 is counted there. A run at the level only at its last
        verification counts as reaching it at that pass count, its end: nothing after
        it can show it falling back, so such a count says "by the end", not "for good".
    """
    below = [k for k, gap in enumerate(gaps) if gap < level]
    if not below:
        return float(steps[0])
    if below[-1] == len(gaps) - 1:
        return NEVER
    return float(steps[below[-1] + 1])


def read_run(seed: int, method: str, run_dir: Path, budget: int) -> dict:
    """One row of ``runs.csv``; ``budget``: the passes after which the exit Mach is read."""
    return run_row(read_metrics(seed, method, run_dir), seed, method, run_dir, budget)


def run_row(m: dict, seed: int, method: str, run_dir: Path, budget: int) -> dict:
    """:func:`read_run`'s row of a run's metrics ``m`` (read and checked by the caller)."""
    before, optimum = m["before"]["mean_cost"], m["optimum"]["mean_cost"]
    row = {"method": method, "seed": seed, "passes": int(m["steps"]),
           "before_mean_cost": before, "optimum_mean_cost": optimum}
    for n in PASSES:
        row[f"gap_closed_{n}"] = gap_closed(before, at(m["curve"], n, "mean_cost", run_dir),
                                            optimum)
    steps = [point["step"] for point in m["curve"]]
    gaps = [gap_closed(before, point["mean_cost"], optimum) for point in m["curve"]]
    for level, column in zip(LEVELS, PASSES_TO):
        row[column] = passes_to(steps, gaps, level)
    row[f"exit_mach_{budget}"] = at(m["curve"], budget, "report_exit_mach", run_dir)
    return row


def with_sets(runs: pd.DataFrame, held_out: Iterable[int]) -> pd.DataFrame:
    """``runs`` with a ``set`` column after ``seed``: development or held-out (ValueError
    if a held-out seed has no run, :func:`mhd_repro.analysis.seed_sets.split`)."""
    sets = seed_sets.split(runs.seed, held_out)
    runs = runs.copy()
    runs.insert(runs.columns.get_loc("seed") + 1, "set",
                [seed_sets.set_of(s, sets) for s in runs.seed])
    return runs


def by_set(runs: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Set name -> the runs of its seeds, for the sets :func:`with_sets`' runs have (all
    of them together last)."""
    held_out = runs.seed[runs.set == seed_sets.HELD_OUT]
    return {name: runs[runs.seed.isin(seeds)]
            for name, seeds in seed_sets.split(runs.seed, held_out).items()}


def summarise(runs: pd.DataFrame, budget: int) -> pd.DataFrame:
    """Long table: set, method, metric, seeds, mean, sd (sample), median, min, max."""
    metrics = [f"gap_closed_{n}" for n in PASSES] + [f"exit_mach_{budget}", *PASSES_TO]
    return per_set(runs, lambda part: over_seeds(part, METHODS, metrics))


def per_set(runs: pd.DataFrame, statistics: Callable[[pd.DataFrame], pd.DataFrame]
            ) -> pd.DataFrame:
    """``statistics`` of each set's runs (:func:`by_set`), stacked, a ``set`` column first."""
    parts = [statistics(part).assign(set=name) for name, part in by_set(runs).items()]
    table = pd.concat(parts, ignore_index=True)
    return table[["set"] + [c for c in table.columns if c != "set"]]


def lower_median(values: np.ndarray) -> float:
    """The median of ``values``, the lower of the two middle ones for an even count: a
    value one of the seeds has (a pass count at which a verification was made), and
    :data:`NEVER` exactly when more than half of them are."""
    return float(np.sort(values)[(len(values) - 1) // 2])


def over_seeds(runs: pd.DataFrame, methods, metrics) -> pd.DataFrame:
    """Long table of ``runs`` (a row per method and seed): method, metric, seeds, mean,
    sd (sample), median (:func:`lower_median`), min, max, for the ``methods`` the runs
    have, in that order. A metric a method does not have (all NaN, e.g. a baseline's
    improvements) has no row; the mean and sd of one with a :data:`NEVER` are empty (the
    median and the worst seed, max, say how many passes it takes)."""
    rows = []
    for method in [m for m in methods if m in set(runs.method)]:
        part = runs[runs.method == method]
        for metric in metrics:
            v = part[metric].to_numpy(float)
            if np.isnan(v).all():
                continue
            finite = np.isfinite(v).all()
            rows.append({"method": method, "metric": metric, "seeds": len(v),
                         "mean": v.mean() if finite else np.nan,
                         "sd": v.std(ddof=1) if finite and len(v) > 1 else np.nan,
                         "median": lower_median(v), "min": v.min(), "max": v.max()})
    return pd.DataFrame(rows)


# --- the ranking and its robustness -------------------------------------------------------
def ranking(runs: pd.DataFrame, metric: str, methods: Sequence[str]) -> pd.DataFrame:
    """The first two methods by the seed mean of ``metric`` on each seed set, and whether
    the first place holds on every set.

    Parameters
    ----------
    runs : DataFrame
        A row per method and seed with a ``set`` column (:func:`with_sets`) and
        ``metric`` (higher is better: a gap closed).
    metric : str
    methods : sequence of str
        The methods in their table order, which breaks a tie.

    Returns
    -------
    DataFrame
        A row per set (:func:`by_set`): set; first, first_mean, second, second_mean: the
        two best means over the seeds of the set each method flew (a method flown on
        fewer seeds, SAC on five, takes part with its own); paired_seeds,
        difference_mean, difference_sd, first_ahead: the paired difference first -
        second over the seeds of the set both flew (its mean, sample sd, and on how many
        of them the first is ahead); verdict, the same on every row: the first method if
        every set ranks the same one first, else "not robust"
        (:func:`mhd_repro.analysis.verdicts.agreement`: a first place that holds on the
        seeds the settings were chosen on but not on the held-out ones is not picked). A
        set with one method has no second and no paired difference.
    """
    rows = []
    for name, part in by_set(runs).items():
        means = part.groupby("method")[metric].mean()
        order = means.reindex([m for m in methods if m in means.index]).sort_values(
            ascending=False, kind="stable")
        first, second = order.index[0], (order.index[1] if len(order) > 1 else None)
        row = {"set": name, "first": first, "first_mean": order.iloc[0], "second": second,
               "second_mean": order.iloc[1] if second else np.nan}
        row.update(paired(part, metric, first, second) if second else
                   {"paired_seeds": 0, "difference_mean": np.nan, "difference_sd": np.nan,
                    "first_ahead": 0})
        rows.append(row)
    table = pd.DataFrame(rows)
    table["verdict"] = agreement(dict(zip(table.set, table["first"])))
    return table


def paired(runs: pd.DataFrame, metric: str, first: str, second: str) -> dict:
    """The paired difference ``first`` - ``second`` of ``metric`` over the seeds both
    flew: paired_seeds, difference_mean, difference_sd (sample; NaN for one seed),
    first_ahead (seeds where the difference is > 0)."""
    wide = runs[runs.method.isin([first, second])].pivot(index="seed", columns="method",
                                                         values=metric)
    d = (wide[first] - wide[second]).dropna().to_numpy(float)
    return {"paired_seeds": len(d), "difference_mean": d.mean(),
            "difference_sd": d.std(ddof=1) if len(d) > 1 else np.nan,
            "first_ahead": int((d > 0).sum())}


def ranking_line(table: pd.DataFrame, budget: int, scope: str | None = None) -> str:
    """:func:`ranking`'s table as a markdown list item: the verdict in bold, then a
    sentence per set with its first two and their paired difference (all the seeds
    together left out when they are the one set's seeds). ``scope``: what was ranked
    (a model-error family), none for the baselines table."""
    verdict = table.verdict.iloc[0]
    head = f"{scope}, first at {budget} passes" if scope else f"First at {budget} passes"
    sentences = [f"- {head}: **{verdict if verdict == NOT_ROBUST else method_label(verdict)}**."]
    for r in table.itertuples():
        if r.set == seed_sets.ALL and len(table) < len(seed_sets.SETS):
            continue
        text = f"On {SET_NAMES[r.set]}: {method_label(r.first)} {r.first_mean:.1%}"
        if pd.notna(r.second):
            spread = f" ± {100 * r.difference_sd:.1f}" if r.paired_seeds > 1 else ""
            text += (f", then {method_label(r.second)} {r.second_mean:.1%} (the paired "
                     f"difference {100 * r.difference_mean:.1f}{spread} points over "
                     f"{r.paired_seeds} seeds, the first ahead on {r.first_ahead})")
        sentences.append(text + ".")
    return " ".join(sentences) + "\n"


# --- the markdown ---------------------------------------------------------------------
def shown_sets(summary: pd.DataFrame) -> list[str]:
    """The sets of :data:`SHOWN` the summary has, in that order."""
    return [name for name in SHOWN if name in set(summary.set)]


def side_by_side(summary: pd.DataFrame, select: dict[str, str],
                 cells: Callable[[pd.DataFrame], dict[str, str]]) -> dict[str, str]:
    """One row of a markdown table over the :func:`shown_sets`: ``cells`` of each set's
    rows of ``summary`` that match ``select`` (column -> value), indexed by metric,
    joined " / " column by column; "-" for a set without such rows, and an empty cell
    where every set's is."""
    per_set = []
    for name in shown_sets(summary):
        keep = summary.set == name
        for column, value in select.items():
            keep &= summary[column] == value
        per_set.append(cells(summary[keep].set_index("metric")) if keep.any() else None)
    columns = next(c for c in per_set if c is not None)
    return {column: "" if not any(c and c[column] for c in per_set) else
            " / ".join("-" if c is None else c[column] for c in per_set)
            for column in columns}


def passes_cell(row: pd.Series) -> str:
    """A passes-to column's cell from its summary row: "median (worst seed)", each
    "never" where it is :data:`NEVER`; a median of never alone (the worst is never too)."""
    median, worst = (("never" if math.isinf(v) else f"{v:.0f}") for v in (row["median"],
                                                                          row["max"]))
    return "never" if median == "never" else f"{median} ({worst})"


def sets_note(sets: dict[str, list[int]], summary: pd.DataFrame) -> str:
    """The line under a table showing two sets: which seeds each value is of; empty for
    one set."""
    shown = shown_sets(summary)
    if len(shown) < 2:
        return ""
    return ("Cells a / b: " + " / ".join(f"{SET_NAMES[name]} ({seed_list(sets[name])})"
                                         for name in shown) + ".\n")


def seed_list(seeds: Sequence[int]) -> str:
    """``0-9`` or ``0, 2, 5-7``: consecutive seeds as ranges."""
    groups: list[list[int]] = []
    for s in sorted(seeds):
        if groups and s == groups[-1][-1] + 1:
            groups[-1].append(s)
        else:
            groups.append([s])
    return ", ".join(f"{g[0]}-{g[-1]}" if len(g) > 1 else f"{g[0]}" for g in groups)


PASSES_TO_HEADERS = {column: (f"passes to {level:.0%} of the gap, median (worst seed)", "{}")
                     for level, column in zip(LEVELS, PASSES_TO)}
"""The markdown headers of the :data:`PASSES_TO` columns."""


def readme_table(summary: pd.DataFrame, ranks: pd.DataFrame, sets: dict[str, list[int]],
                 budget: int, report: str) -> str:
    """``baselines.md``: one row per method, mean ± sd over seeds, the development and
    the held-out seeds side by side; then which seeds those are and the ranking
    (:func:`ranking_line`). ``report`` names the report point."""
    def cells(r: pd.DataFrame) -> dict[str, str]:
        row = {"seeds": f"{int(r.seeds.iloc[0])}",
               **{c: f"{r.loc[c, 'mean']:.0%} ± {r.loc[c, 'sd']:.0%}"
                  for c in (f"gap_closed_{n}" for n in PASSES)},
               f"exit_mach_{budget}": (f"{r.loc[f'exit_mach_{budget}', 'mean']:.3f} ± "
                                       f"{r.loc[f'exit_mach_{budget}', 'sd']:.3f}")}
        return row | {c: passes_cell(r.loc[c]) for c in PASSES_TO}

    methods = [m for m in METHODS if m in set(summary.method)]
    wide = [{"method": LABELS[m], **side_by_side(summary, {"method": m}, cells)}
            for m in methods]
    columns = {"method": ("method", "{}"), "seeds": ("seeds", "{}"),
               **{f"gap_closed_{n}": (f"gap closed at {n} passes", "{}") for n in PASSES},
               **PASSES_TO_HEADERS,
               f"exit_mach_{budget}": (f"exit Mach at {report} after {budget} passes", "{}")}
    return (to_markdown(pd.DataFrame(wide), columns) + "\n" + sets_note(sets, summary)
            + ranking_line(ranks, budget))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_run_arguments(parser)
    seed_sets.add_arguments(parser)
    outputs.add_arguments(parser, OUTPUTS, None)


OUTPUTS = {"runs": "runs.csv", "csv": "baselines.csv", "ranking": "baselines_ranking.csv",
           "markdown": "baselines.md"}
"""The stage's outputs: name -> file name under --out-dir."""


def run(args) -> int:
    listed = parse_runs(args, METHODS)
    budget = read_budget(listed)
    runs = with_sets(pd.DataFrame([read_run(seed, method, run_dir, budget)
                                   for seed, _, method, run_dir in listed]), args.held_out)
    summary = summarise(runs, budget)
    ranks = ranking(runs, f"gap_closed_{budget}", METHODS)
    paths = outputs.paths(args, OUTPUTS)
    runs.to_csv(paths["runs"], index=False)
    summary.to_csv(paths["csv"], index=False)
    ranks.to_csv(paths["ranking"], index=False)
    table = readme_table(summary, ranks, seed_sets.split(runs.seed, args.held_out), budget,
                         read_report_point(listed))
    paths["markdown"].write_text(table)
    print(table)
    return 0
