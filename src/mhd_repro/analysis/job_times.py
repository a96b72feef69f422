"""Where a workflow run's time went: Snakemake's per-job benchmark files summed by stage.

Every rule of the workflow writes ``benchmarks/.../<name>.tsv`` (the wall seconds ``s``
of its job, among others). ``python -m mhd_repro.analysis.job_times [benchmarks]`` prints
the cost table of docs/time.md: per stage the jobs, their summed wall time and the range of one
job. (Snakemake's ``cpu_time`` column is not used: it samples the job's processes now and
then, and read 15-16 s for on-line jobs of 17-30 s and for a Q init of 30 s.)
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd

from ..cases import BASELINES, CASES, NEW_STEP, OFF_THE_SHELF, STEPS, step_of
from .markdown import to_markdown

STAGES = {
    "validation": "plant validation", "optimum": "optimum",
    "design": "off-line design", "offline_design": "off-line design",
    "qinit": "Q init", "q_init": "Q init",
    **{key: case.name for key, case in CASES.items()},
    **{key: f"{CASES[case].name}, {STEPS[step_of(key)][1]}" for key, case in NEW_STEP.items()},
    **{key: f"baseline: {label}" for key, label in BASELINES.items()},
    **OFF_THE_SHELF,
}
"""A benchmark file's name -> its stage (the main run's and the instances' names differ;
the cases' and baselines' files are named by their keys)."""


def read_jobs(root: Path) -> pd.DataFrame:
    """One row per benchmark file under ``root``: path, stage, wall seconds."""
    rows = []
    for path in sorted(Path(root).rglob("*.tsv")):
        table = pd.read_csv(path, sep="\t")
        if "s" not in table.columns or table.empty:
            raise ValueError(f"{path}: not a Snakemake benchmark file (no column s)")
        rows.append({"path": str(path.relative_to(root)),
                     "stage": STAGES.get(path.stem, path.stem),
                     "wall_s": float(table["s"].mean())})
    if not rows:
        raise ValueError(f"no benchmark files (*.tsv) under {root}")
    return pd.DataFrame(rows)


def summarise(jobs: pd.DataFrame) -> pd.DataFrame:
    """Per stage: jobs, summed wall seconds, shortest and longest job; the stages by
    summed time, longest first, then a total row."""
    table = (jobs.groupby("stage")
             .agg(jobs=("wall_s", "size"), wall_s=("wall_s", "sum"),
                  shortest_s=("wall_s", "min"), longest_s=("wall_s", "max"))
             .sort_values("wall_s", ascending=False).reset_index())
    total = {"stage": "all jobs", "jobs": int(table["jobs"].sum()),
             "wall_s": table["wall_s"].sum(),
             "shortest_s": None, "longest_s": None}
    return pd.concat([table, pd.DataFrame([total])], ignore_index=True)


def markdown(summary: pd.DataFrame) -> str:
    return to_markdown(summary, {
        "stage": ("stage", "{}"), "jobs": ("jobs", "{:d}"),
        "wall_s": ("job time, s", "{:.0f}"),
        "shortest_s": ("shortest job, s", "{:.1f}"), "longest_s": ("longest job, s", "{:.1f}")})


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    root = Path(args[0] if args else "benchmarks")
    try:
        print(markdown(summarise(read_jobs(root))))
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
