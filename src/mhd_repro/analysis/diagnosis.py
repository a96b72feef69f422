"""Where the policy improvements go wrong: the diagnosis runs' rows (``online/diagnosis.py``)
over cases and seeds, grouped.

A row is one improved controller i at one verification point p whose pass reached sensor
i: the change of log alpha there, the Q network's error, the change it predicted and the
change on the actual plant (controller i alone changed). Per case, and per case and
altitude, sensor or improvement number, the table gives:

- ``changes``: the rows;
- ``predicted_gain``: the share the Q network predicted to lower the cost-to-go;
- ``lost_on_plant``: of those, the share whose cost-to-go rose on the actual plant;
- ``median_q_error``: median |Q - actual cost-to-go| at the state, before the step;
- ``mean_predicted``, ``mean_actual``: the mean predicted and actual change;
- ``mean_log_alpha_change``: the mean RMS change of log alpha.

A second table (``by_improvement``) gives, per case and improvement number, the change
of the 9-point mean cost the improvement made (all its controllers together), its mean
over the seeds and the seeds where it rose.

Outputs: ``improvement_diagnosis.csv`` (the first table, long over groups) and
``improvement_diagnosis.md`` (both, for docs/improvement-step.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from .. import outputs
from ..cases import CASE_KEYS, CASES
from .markdown import to_markdown

OUTPUTS = {"csv": "improvement_diagnosis.csv", "markdown": "improvement_diagnosis.md"}

REQUIRED = ("case", "seed", "improvement", "sensor", "point", "altitude_km", "mach",
            "log_alpha_change_rms", "q_error", "predicted_change", "actual_change",
            "pass_cost_before", "pass_cost_after")
"""The columns of ``online.diagnosis.COLUMNS`` this module and the figure read (a table
module loads no compute room, so it names them rather than importing them)."""


def read_rows(paths: list[Path]) -> pd.DataFrame:
    """Every run's ``improvements.csv``, one frame; ValueError on a file that is not one."""
    frames = []
    for path in paths:
        frame = pd.read_csv(path)
        missing = set(REQUIRED) - set(frame.columns)
        if missing:
            raise ValueError(f"{path}: not a diagnosis file (no column {sorted(missing)[0]})")
        frames.append(frame)
    if not frames:
        raise ValueError("no diagnosis file given")
    return pd.concat(frames, ignore_index=True)


def gains_and_losses(rows: pd.DataFrame) -> tuple[pd.Series, pd.Series]:
    """Two masks of the rows: the Q network predicted a gain (a lower cost-to-go), and it
    predicted a gain that was a loss on the actual plant."""
    gain = rows.predicted_change < 0
    return gain, gain & (rows.actual_change > 0)


def _summary(part: pd.DataFrame) -> dict:
    gain, lost = gains_and_losses(part)
    return {"changes": len(part), "predicted_gain": gain.mean(),
            "lost_on_plant": lost.sum() / gain.sum() if gain.any() else np.nan,
            "median_q_error": part.q_error.abs().median(),
            "mean_predicted": part.predicted_change.mean(),
            "mean_actual": part.actual_change.mean(),
            "mean_log_alpha_change": part.log_alpha_change_rms.mean()}


def summarise(rows: pd.DataFrame) -> pd.DataFrame:
    """The first table: case, group (all / altitude / sensor / improvement), value, the
    summary columns."""
    out = []
    for case in [c for c in CASE_KEYS if c in set(rows.case)]:
        part = rows[rows.case == case]
        out.append({"case": case, "group": "all", "value": "", **_summary(part)})
        for group, column, fmt in (("altitude", "altitude_km", "{:g} km"),
                                   ("sensor", "sensor", "{}"),
                                   ("improvement", "improvement", "{}")):
            for value, sub in part.groupby(column):
                out.append({"case": case, "group": group, "value": fmt.format(value),
                            **_summary(sub)})
    return pd.DataFrame(out)


def by_improvement(rows: pd.DataFrame) -> pd.DataFrame:
    """Per case and improvement number: the change of the 9-point mean cost (its pass
    costs at the points reached before), mean, min and max over seeds, and the seeds
    where it rose."""
    points = rows.drop_duplicates(["case", "seed", "improvement", "point"])
    change = (points.assign(change=points.pass_cost_after - points.pass_cost_before)
              .groupby(["case", "improvement", "seed"]).change.mean().reset_index())
    out = []
    for case in [c for c in CASE_KEYS if c in set(change.case)]:
        for number, part in change[change.case == case].groupby("improvement"):
            v = part.change.to_numpy()
            out.append({"case": case, "improvement": int(number), "seeds": len(v),
                        "mean_change": v.mean(), "min_change": v.min(),
                        "max_change": v.max(), "rose": int((v > 0).sum())})
    return pd.DataFrame(out)


def markdown(table: pd.DataFrame, improvements: pd.DataFrame) -> str:
    label = {key: case.label for key, case in CASES.items()}
    shown = table[table.group.isin(["all", "altitude", "sensor"])].assign(
        case=lambda f: f.case.map(label),
        group=lambda f: np.where(f.group == "all", "all", f.group + " " + f.value))
    first = to_markdown(shown, {
        "case": ("case", "{}"), "group": ("changes at", "{}"), "changes": ("changes", "{:d}"),
        "predicted_gain": ("predicted a gain", "{:.0%}"),
        "lost_on_plant": ("of those, lost on the plant", "{:.0%}"),
        "median_q_error": ("median abs Q error", "{:.3f}"),
        "mean_predicted": ("mean predicted change", "{:+.4f}"),
        "mean_actual": ("mean actual change", "{:+.4f}"),
        "mean_log_alpha_change": ("mean RMS change of log alpha", "{:.3f}")})
    second = to_markdown(improvements.assign(case=lambda f: f.case.map(label)), {
        "case": ("case", "{}"), "improvement": ("improvement", "{:d}"), "seeds": ("seeds", "{:d}"),
        "mean_change": ("mean pass cost change at the points, mean over seeds", "{:+.4f}"),
        "min_change": ("min", "{:+.4f}"), "max_change": ("max", "{:+.4f}"),
        "rose": ("seeds where it rose", "{:d}")})
    return first + "\n" + second


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", type=Path,
                        help="the diagnosis runs' improvements.csv")
    outputs.add_arguments(parser, OUTPUTS, None)


def run(args) -> int:
    rows = read_rows(args.files)
    paths = outputs.paths(args, OUTPUTS, Path("results/tables"))
    table = summarise(rows)
    for path in paths.values():
        path.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(paths["csv"], index=False)
    paths["markdown"].write_text(markdown(table, by_improvement(rows)))
    print(f"{len(rows)} changes over {rows.seed.nunique()} seeds and "
          f"{rows.case.nunique()} cases -> {paths['markdown']}")
    return 0
