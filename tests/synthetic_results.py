"""Small, made-up stage results with the saved layout of the real ones, for the figure,
table and workflow tests (which must not wait minutes for the real stages).

The numbers are shaped like a real run (Mach falling from the flight Mach towards ~1.5,
currents of tens of A/m^2, average Q that changes only at improvements) but are not
results of anything; the regression test checks the real ones.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

CASES = ("simultaneous", "sequential", "bootstrapped")
GROUPS = 100
SENSORS = 4
BEFORE_EXIT_MACH = 1.63
AFTER_EXIT_MACH = {"simultaneous": 1.49, "sequential": 1.455, "bootstrapped": 1.489}
BEFORE_COST = -5.85
AFTER_COST = {"simultaneous": -6.2, "sequential": -6.04, "bootstrapped": -6.15}
OPTIMUM_COST = -6.236
OPTIMUM_EXIT_MACH = 1.4933
REPORT_POINT = {"altitude_km": 30.0, "mach": 8.0}
# Improvement steps and the sensors each improved (the shipped schedules, Sec. V).
SCHEDULES = {
    "simultaneous": [(150 * (k + 1), [1, 2, 3, 4]) for k in range(5)],
    "sequential": [(150 * (k + 1), [4 - k // 2]) for k in range(8)],
    "bootstrapped": list(zip([150, 300, 425, 525, 615, 675, 725, 775],
                             [[4], [4], [3], [3], [2], [2], [1], [1]])),
}


def profile(exit_mach: float, level: float, seed: int = 0, choke_at: int | None = None) -> dict:
    """A Mach/current profile: ``x`` (101,) m, ``mach`` (101,), ``current`` (100,)."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, 3.0, GROUPS + 1)
    mach = exit_mach + (8.0 - exit_mach) * (np.exp(-x / 0.6) - np.exp(-5.0)) / (1 - np.exp(-5.0))
    if choke_at is not None:
        mach[choke_at:] = np.nan       # the plant's profile is NaN past a choke
    current = level * (1 + 0.2 * rng.standard_normal(GROUPS)).clip(0.1)
    return {"x": x.tolist(), "mach": mach.tolist(), "current": current.tolist(),
            "exit_mach": float(exit_mach), "cost": float(-6.0 - 0.5 * (1.6 - exit_mach))}


def online_metrics(case: str) -> dict:
    """A case's ``metrics.json``."""
    schedule = SCHEDULES[case]
    steps = schedule[-1][0]
    before_points = list(np.linspace(1.59, 1.68, 9))
    after_points = list(np.linspace(1.40, 1.55, 9))
    return {
        "case": case, "steps": steps, "step_limit": 0.2, "seed": 0,
        "improvement_rule": "paper",
        "verification_points": {"altitude_km": [27.0, 27.0, 27.0, 30.0, 30.0, 30.0, 33.0,
                                                33.0, 33.0],
                                "mach": [7.2, 8.0, 8.8] * 3},
        "before": {"report_exit_mach": BEFORE_EXIT_MACH, "exit_mach": before_points,
                   "cost": [BEFORE_COST] * 9, "mean_cost": BEFORE_COST},
        "after": {"report_exit_mach": AFTER_EXIT_MACH[case], "exit_mach": after_points,
                  "cost": [AFTER_COST[case]] * 9, "mean_cost": AFTER_COST[case]},
        "improvements": [{"step": step, "updates": [{"sensor": s} for s in sensors],
                          "report_exit_mach": 1.5, "exit_mach": after_points,
                          "mean_cost": -6.0} for step, sensors in schedule],
        "report_point": {**REPORT_POINT, "profiles": {
            "before": profile(BEFORE_EXIT_MACH, 12.0, 1),
            "after": profile(AFTER_EXIT_MACH[case], 18.0, 2),
            "optimum": profile(OPTIMUM_EXIT_MACH, 17.0, 3)}},
        "optimum": {"mean_cost": OPTIMUM_COST, "report_exit_mach": OPTIMUM_EXIT_MACH},
        "gap_closed": (BEFORE_COST - AFTER_COST[case]) / (BEFORE_COST - OPTIMUM_COST),
        "curve": [{"step": step, "mean_cost": BEFORE_COST + (AFTER_COST[case] - BEFORE_COST)
                   * step / steps, "report_exit_mach": BEFORE_EXIT_MACH
                   + (AFTER_EXIT_MACH[case] - BEFORE_EXIT_MACH) * step / steps}
                  for step in sorted(set(range(0, steps + 1, 30)) | {steps})],
    }


def verification_table(metrics: dict, every: int = 30) -> pd.DataFrame:
    """``verification.csv``: actual average Q constant between improvements, network noisy."""
    rng = np.random.default_rng(7)
    improvements = [imp["step"] for imp in metrics["improvements"]]
    steps = sorted(set(range(0, metrics["steps"] + 1, every)) | {metrics["steps"]})
    rows = []
    for step in steps:
        policy = sum(s <= step for s in improvements)     # improvements in force
        for sensor in range(1, SENSORS + 1):
            actual = -1.6 * (5 - sensor) - 0.05 * policy
            rows.append({"step": step, "sensor": sensor, "actual_q": actual,
                         "network_q": actual + 0.1 * rng.standard_normal(), "points": 9})
    return pd.DataFrame(rows)


def design_metrics() -> dict:
    """``design_metrics.json`` (only what the figures and tables read, plus its shape)."""
    return {"report_point": {**REPORT_POINT, "exit_mach_nominal": 1.484,
                             "exit_mach_actual": BEFORE_EXIT_MACH,
                             "profiles": {"nominal": profile(1.484, 11.0, 4),
                                          "actual": profile(BEFORE_EXIT_MACH, 12.0, 1)}}}


def optimum_metrics() -> dict:
    """``optimum.json`` (the actual plant's 9 points and the report-point profiles)."""
    alt = [27.0, 30.0, 33.0]
    mach = [7.2, 8.0, 8.8]
    points = [{"altitude_km": a, "mach": m, "cost": OPTIMUM_COST,
               "exit_mach": OPTIMUM_EXIT_MACH if (a, m) == (30.0, 8.0) else 1.5}
              for a in alt for m in mach]
    return {"plants": {"actual": {"points": points, "mean_cost": OPTIMUM_COST,
                                  "exit_mach_range": [1.464, 1.546]},
                       "nominal": {"points": points, "mean_cost": -6.76,
                                   "exit_mach_range": [1.47, 1.53]}},
            "report_point": {**REPORT_POINT, "profiles": {
                "nominal": profile(1.483, 11.5, 5), "actual": profile(OPTIMUM_EXIT_MACH, 17.0, 3),
                "nominal_on_actual": profile(1.805, 11.5, 5)}}}


def write_results(root: Path, seeds=(0,)) -> None:
    """Write every file the figure and table rules read, under ``root/results``: the main
    run (seed 0) and the on-line metrics of the other ``seeds``."""
    for seed in seeds:
        online = root / "results" / ("online" if seed == 0 else f"seeds/seed{seed}/online")
        for case in CASES:
            out = online / case
            out.mkdir(parents=True, exist_ok=True)
            metrics = online_metrics(case)
            metrics["seed"] = seed
            metrics["after"]["report_exit_mach"] += 0.002 * seed
            (out / "metrics.json").write_text(json.dumps(metrics))
            verification_table(metrics).to_csv(out / "verification.csv", index=False)
    offline = root / "results" / "offline"
    offline.mkdir(parents=True, exist_ok=True)
    (offline / "design_metrics.json").write_text(json.dumps(design_metrics()))
    (offline / "optimum.json").write_text(json.dumps(optimum_metrics()))
