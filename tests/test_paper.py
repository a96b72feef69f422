"""The paper check: exit Mach at (30 km, M 8) from a fresh run of the workflow against the
paper's Sec. VI values, within 0.05. It gates CI.

A value that honestly misses is marked ``xfail(strict=True)`` with the measured number and
the reason, never passed by widening the tolerance: when the method improves and the value
lands, the strict xfail fails and the mark must go.
"""

import pytest
import workflow_run

TOLERANCE = 0.05
"""Exit Mach, absolute (issue 5)."""

# The paper's Sec. VI (../shared/paper/README.md, "Reported results").
PAPER = {"before": 1.81, "simultaneous": 1.47, "sequential": 1.44, "bootstrapped": 1.51}

MISSES = {
    "before": "measured 1.624 (seed 0; paper 1.81): the off-line design on the actual plant. "
              "Its controllers read the sensor states and raise the section-4 currents on the "
              "actual plant (mean 23 vs 13 A/m^2 on the nominal model), which corrects most "
              "of the model error; the nominal optimum flown open-loop on the actual plant "
              "gives 1.805, near the paper's value.",
    "sequential": "measured 1.494 (seed 0; paper 1.44): Case 2 reaches 1.449 after sensor 4's "
                  "second improvement, and the upstream improvements of sensors 3-1 bring it "
                  "back to 1.49; the learning is sensitive to last-bit changes (the fast-math "
                  "build of the same code gave 1.484), so one seed decides little.",
    "bootstrapped": "measured 1.450 (seed 0; paper 1.51): Case 3 overshoots at sensor 4's "
                    "second improvement (1.439) and stays there; its 9-point mean cost ends "
                    "at -5.967 (29% of the gap to the optimum closed). The fast-math build of "
                    "the same code gave 1.477.",
}
"""Stage -> why it misses, with the measured value (update both with the method)."""


@pytest.fixture(scope="session")
def fresh(tmp_path_factory):
    return workflow_run.fresh_run(tmp_path_factory)


def _exit_mach(fresh, stage: str) -> float:
    if stage == "before":
        return fresh.json("results/offline/design_metrics.json")["report_point"][
            "exit_mach_actual"]
    return fresh.json(f"results/online/{stage}/metrics.json")["after"]["report_exit_mach"]


@pytest.mark.parametrize("stage", [
    pytest.param(stage, marks=pytest.mark.xfail(strict=True, reason=MISSES[stage]))
    if stage in MISSES else stage
    for stage in PAPER])
def test_exit_mach_at_30_km_mach_8_matches_the_paper(fresh, stage):
    measured = _exit_mach(fresh, stage)
    assert measured == pytest.approx(PAPER[stage], abs=TOLERANCE), (
        f"{stage}: exit Mach {measured:.3f}, paper {PAPER[stage]}")
