"""The paper check: the paper's four exit-Mach values at (30 km, M 8) (Sec. VI) judged as
one more run of ours. Each seed of the config's ``seeds`` and ``held_out_seeds`` runs the
whole chain; the paper reports one run, so its value passes if it lies in the 95%
prediction interval of one run over all our seeds (``results/tables/seeds.csv`` of a fresh
run of the workflow). It gates CI; ``paper_check.csv`` says whether the development and
the held-out seeds alone give the same verdict (checked here too).

A value that honestly misses is ``xfail(strict=True, raises=AssertionError)`` with the
measured interval and the reason, never passed by widening anything; the measured
interval in the reason is itself checked, so it cannot go stale, and when the method
improves and the value lands, the strict xfail fails and the mark must go.
"""

import io

import pandas as pd
import pytest
import workflow_run

pytestmark = pytest.mark.fresh_run

# The paper's Sec. VI (../shared/paper/README.md, "Reported results"), carried here so
# that the check does not read the package it checks.
PAPER = {"before": 1.81, "simultaneous": 1.47, "sequential": 1.44, "bootstrapped": 1.51}

MISSES = {
    "before": ((1.586, 1.647),
               "the off-line design on the actual plant: its controllers read the sensor "
               "states and raise the downstream currents on the actual plant, which corrects "
               "most of the model error before any learning; the nominal optimum flown "
               "open-loop on the actual plant gives 1.805, the paper's value (docs/paper.md's "
               "results); outside on the development and the held-out seeds alike"),
    "sequential": ((1.455, 1.529),
                   "Case 2 over the twenty seeds ends at 1.492 +- 0.017 (1.461-1.525), near "
                   "the actual plant's optimum (1.493); the paper's 1.44 is below every seed. "
                   "Outside on the development and the held-out seeds alike, each within "
                   "one sd of the interval's edge (results/tables/paper_check.md): a "
                   "last-bit change of the arithmetic once moved the development interval "
                   "over it, so the miss is near the edge, not far outside"),
}
"""Stage -> (measured 95% prediction interval, rounded to 3 decimals; why it misses)."""


@pytest.fixture(scope="session")
def fresh(tmp_path_factory):
    return workflow_run.fresh_run(tmp_path_factory)


def exit_mach_row(fresh, stage: str) -> pd.Series:
    table = pd.read_csv(io.StringIO(fresh.read("results/tables/seeds.csv")))
    # judged on all the seeds, development and held-out (the most runs, the narrowest
    # interval's error); whether each set alone gives the same verdict is
    # results/tables/paper_check.csv's, which test_the_table_judges_... reads
    table = table[table["set"] == "all"]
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
        assert row.seeds >= 20              # the ten development and ten held-out seeds


SETS = ("development", "held-out", "all")
"""The seed sets the paper check reports (analysis/seed_sets.py)."""


def test_the_paper_check_gives_each_sets_verdict_and_their_agreement(fresh):
    """results/tables/paper_check.csv: per seed set, inside or not as that set's interval
    in seeds.csv says, the distance from the nearer edge in that set's sd (positive
    inside), and the verdict "inside"/"outside" only where every set agrees."""
    seeds = pd.read_csv(io.StringIO(fresh.read("results/tables/seeds.csv")))
    check = pd.read_csv(io.StringIO(fresh.read("results/tables/paper_check.csv")))
    for stage, value in PAPER.items():
        row = check[check.stage == stage]
        assert len(row) == 1, stage
        row = row.iloc[0]
        insides = set()
        for name in SETS:
            per = seeds[(seeds.stage == stage) & (seeds.measure == "exit_mach")
                        & (seeds["set"] == name)].iloc[0]
            inside = bool(per.pi_low <= value <= per.pi_high)
            assert bool(row[f"{name}_inside"]) == inside, (stage, name)
            edge = min(value - per.pi_low, per.pi_high - value)
            assert row[f"{name}_distance_sd"] == pytest.approx(edge / per.sd, rel=1e-9)
            insides.add(inside)
        expected = ("not robust" if len(insides) > 1
                    else "inside" if insides.pop() else "outside")
        assert row.verdict == expected, stage
