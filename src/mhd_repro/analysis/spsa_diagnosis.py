"""The SPSA diagnosis's tables (``figures/spsa_load_diagnosis.png``'s command,
``plots/spsa_diagnosis.py``): the iterations by the leg's distance from the nominal load,
and the gap closed per variant and seed set. The runs are flown and recorded by
``baselines/spsa_diagnosis.py``; this module reads their tables only."""

from __future__ import annotations

import numpy as np
import pandas as pd

from .seed_sets import HELD_OUT, set_of

LOAD_BINS = (0.0, 0.03, 0.07, np.inf)
"""Bins of |k_leg - k_nominal| for :func:`by_load`."""


def by_load(table: pd.DataFrame, nominal: float) -> pd.DataFrame:
    """Iterations by |k_leg - nominal| (:data:`LOAD_BINS`): how many, the median and 95th
    percentile of |difference| at the leg's load and at the nominal one, the largest
    step, the share of updates over c_k and the 9-point mean cost change those made and
    the others made (summed)."""
    distance = (table.load_factor - nominal).abs()
    out = []
    for lo, hi in zip(LOAD_BINS[:-1], LOAD_BINS[1:]):
        part = table[(distance >= lo) & (distance < hi)]
        if part.empty:
            continue
        over = part.unbounded_step_rms > part.c_k
        out.append({"load_off_nominal": f"{lo:g}-{hi:g}", "iterations": len(part),
                    "median_difference": part.difference.abs().median(),
                    "p95_difference": part.difference.abs().quantile(0.95),
                    "median_nominal_difference": part.nominal_difference.abs().median(),
                    "p95_nominal_difference": part.nominal_difference.abs().quantile(0.95),
                    "largest_step_rms": part.unbounded_step_rms.max(),
                    "share_over_c_k": over.mean(),
                    "cost_change_over_c_k": part.mean_cost_change[over].sum(),
                    "cost_change_rest": part.mean_cost_change[~over].sum()})
    return pd.DataFrame(out)


def gap_summary(gaps: pd.DataFrame, held_out: list[int]) -> pd.DataFrame:
    """Per variant and seed set (development, held-out): the gap closed after the run,
    mean, sample sd, worst seed; ``gaps`` has columns variant, seed, gap_closed."""
    sets = {HELD_OUT: list(held_out)}
    gaps = gaps.assign(set=[set_of(int(s), sets) for s in gaps.seed])
    rows = []
    for (variant, name), part in gaps.groupby(["variant", "set"], sort=False):
        worst = part.loc[part.gap_closed.idxmin()]
        rows.append({"variant": variant, "set": name, "seeds": len(part),
                     "mean": part.gap_closed.mean(), "sd": part.gap_closed.std(ddof=1),
                     "worst": worst.gap_closed, "worst_seed": int(worst.seed)})
    return pd.DataFrame(rows)
