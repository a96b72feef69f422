"""The paper check: the paper's four exit-Mach values at (30 km, M 8) (Sec. VI) judged as
one more run of ours. Each seed of the config's ``seeds`` runs the whole chain; the paper
reports one run, so its value passes if it lies in the 95% prediction interval of one run
over our seeds (``results/tables/seeds.csv`` of a fresh run of the workflow). It gates CI.

A value that honestly misses is ``xfail(strict=True, raises=AssertionError)`` with the
measured interval and the reason, never passed by widening anything; the measured
interval in the reason is itself checked, so it cannot go stale, and when the method
improves and the value lands, the strict xfail fails and the mark must go.
"""

import io

import pandas as pd
import pytest
import workflow_run

# The paper's Sec. VI (../shared/paper/README.md, "Reported results"), carried here so
# that the check does not read the package it checks.
PAPER = {"before": 1.81, "simultaneous": 1.47, "sequential": 1.44, "bootstrapped": 1.51}

MISSES = {
    "before": ((1.580, 1.651),
               "the off-line design on the actual plant: its controllers read the sensor "
               "states and raise the downstream currents on the actual plant, which corrects "
               "most of the model error before any learning; the nominal optimum flown "
               "open-loop on the actual plant gives 1.805, the paper's value (the README's "
               "results)"),
    "sequential": ((1.447, 1.538),
                   "Case 2 over the ten seeds ends at 1.492 +- 0.019 (1.461-1.525), near the "
                   "actual plant's optimum (1.493); the paper's 1.44 is below every seed. With "
                   "torch's own sqrt in the fits (before portable.py) the interval was "
                   "1.434-1.549 and held it, with the torch networks after it 1.455-1.524, "
                   "with the numba kernels 1.447-1.538: the miss is within what a last-bit "
                   "change of the arithmetic moves ten seeds"),
}
"""Stage -> (measured 95% prediction interval, rounded to 3 decimals; why it misses)."""


@pytest.fixture(scope="session")
def fresh(tmp_path_factory):
    return workflow_run.fresh_run(tmp_path_factory)


def exit_mach_row(fresh, stage: str) -> pd.Series:
    table = pd.read_csv(io.StringIO(fresh.read("results/tables/seeds.csv")))
    rows = table[(table.stage == stage) & (table.measure == "exit_mach")]
    assert len(rows) == 1, stage
    return rows.iloc[0]


def _mark(stage):
    if stage not in MISSES:
        return stage
    (low, high), why = MISSES[stage]
    return pytest.param(stage, marks=pytest.mark.xfail(
        strict=True, raises=AssertionError,
        reason=f"paper {PAPER[stage]} outside the measured interval {low:.3f}-{high:.3f}: {why}"))


@pytest.mark.parametrize("stage", [_mark(stage) for stage in PAPER])
def test_paper_value_is_a_plausible_run_of_ours(fresh, stage):
    row = exit_mach_row(fresh, stage)
    assert row.pi_low <= PAPER[stage] <= row.pi_high, (
        f"{stage}: paper {PAPER[stage]}, our 95% prediction interval "
        f"{row.pi_low:.3f}-{row.pi_high:.3f} over {row.seeds} seeds (mean {row['mean']:.3f})")


@pytest.mark.parametrize("stage", list(MISSES))
def test_a_miss_quotes_the_measured_interval(fresh, stage):
    row = exit_mach_row(fresh, stage)
    assert (round(row.pi_low, 3), round(row.pi_high, 3)) == MISSES[stage][0]


def test_the_table_judges_the_paper_values_this_check_uses(fresh):
    for stage, value in PAPER.items():
        row = exit_mach_row(fresh, stage)
        assert row.paper == value
        assert bool(row.paper_in_interval) == (row.pi_low <= value <= row.pi_high)
        assert row.seeds >= 10              # the config's ten seeds, never one
