"""The claims table (claims.py): each verdict follows from the saved histories. Synthetic
histories are built so that a claim holds, then changed so that it fails."""

import json

import pandas as pd
import pytest
import synthetic_results as synth

from mhd_repro.analysis import claims
from mhd_repro.cases import CASE_KEYS


def verification(metrics, actual, network) -> pd.DataFrame:
    """verification.csv from functions (step, sensor, policy) -> value; ``policy`` is the
    number of improvements in force (a verification at an improvement's step sees it)."""
    improvements = [imp["step"] for imp in metrics["improvements"]]
    steps = sorted(set(range(0, metrics["steps"] + 1, 30)) | {metrics["steps"]})
    rows = []
    for step in steps:
        policy = sum(s <= step for s in improvements)
        for sensor in (1, 2, 3, 4):
            rows.append({"step": step, "sensor": sensor,
                         "actual_q": actual(step, sensor, policy),
                         "network_q": network(step, sensor, policy), "points": 9})
    return pd.DataFrame(rows)


def paper_like_actual(step, sensor, policy):
    """Fig. 4: sensor 1 rises at the 1st improvement then falls; sensors 2-4 the reverse."""
    base = -1.6 * (5 - sensor)
    if policy == 0:
        return base
    sign = 1.0 if sensor == 1 else -1.0
    return base + sign * 0.1 - sign * 0.01 * (policy - 1)


def converging(actual):
    """Network error 0.3 at each period's start, shrinking to ~0 by its end."""
    return lambda step, sensor, policy: actual(step, sensor, policy) + 0.3 * (1 - (step % 150) / 150)


def runs_holding_every_claim() -> dict[str, claims.Run]:
    out = {}
    for case in CASE_KEYS:
        metrics = synth.online_metrics(case)
        if case == "simultaneous":
            table = verification(metrics, paper_like_actual, converging(paper_like_actual))
        else:
            # Case 2's frozen networks drift away by 0.3; Case 3's stay within 0.02
            drift = 0.3 if case == "sequential" else 0.02
            last = {s: max(imp["step"] for imp in metrics["improvements"]
                           if any(u["sensor"] == s for u in imp["updates"])) for s in (1, 2, 3, 4)}
            table = verification(
                metrics, lambda st, se, p: -1.6 * (5 - se) - 0.05 * p,
                lambda st, se, p: -1.6 * (5 - se) - 0.05 * p + (drift if st > last[se] else 0.01))
        metrics["after"]["mean_cost"] = {"simultaneous": -6.2, "sequential": -6.1,
                                         "bootstrapped": -6.15}[case]
        out[case] = claims.Run(metrics, table)
    return out


@pytest.fixture()
def runs():
    return runs_holding_every_claim()


def test_every_claim_holds_on_histories_built_to_hold(runs):
    for claim in claims.CLAIMS:
        numbers, holds = claim.compute(runs)
        assert holds, (claim.key, numbers)


def test_period_tracking_reads_each_periods_first_and_last_verification(runs):
    """A period runs from an improvement's step (its first verification sees the new
    policy) to the verification before the next: errors 0.3 and 0.3 x (1 - 120/150)."""
    numbers, holds = claims.period_tracking(runs)
    assert holds and numbers["periods closer"] == claims.Count(5, 5)
    assert numbers["error at period start"] == pytest.approx(0.3)
    assert numbers["error at period end"] == pytest.approx(0.06)


def _one_period_not_closer(run: claims.Run, period: int, excess: float) -> claims.Run:
    """Case 1 with the network at the end of one period (step 150k + 120) as far from the
    actual average Q as at its start (excess 0) or farther; the other periods unchanged."""
    v = run.verification.copy()
    start, end = v.step == 150 * period, v.step == 150 * period + 120
    v.loc[end, "network_q"] = v.loc[start, "network_q"].to_numpy() + excess
    return claims.Run(run.metrics, v)


@pytest.mark.parametrize("excess", [0.0, 0.1], ids=["as-far", "farther"])
@pytest.mark.parametrize("period", range(5))
def test_period_tracking_fails_if_one_period_does_not_get_closer(runs, period, excess):
    """Claim (i) is "every period": one period whose error does not shrink (strictly)
    fails it, however well the other four track."""
    run = _one_period_not_closer(runs["simultaneous"], period, excess)
    numbers, holds = claims.period_tracking({"simultaneous": run})
    assert numbers["periods closer"] == claims.Count(4, 5)
    assert not holds


def test_period_tracking_fails_if_the_network_drifts_away(runs):
    case1 = runs["simultaneous"]
    v = case1.verification.copy()
    v["network_q"] = v["actual_q"] + 0.3 * (v["step"] % 150) / 150      # error grows
    numbers, holds = claims.period_tracking({"simultaneous": claims.Run(case1.metrics, v)})
    assert not holds and numbers["periods closer"] == claims.Count(0, 5)
    assert numbers["error at period end"] > numbers["error at period start"]


def test_fig4_claims_fail_on_the_opposite_shape(runs):
    metrics = runs["simultaneous"].metrics
    flipped = lambda st, se, p: -paper_like_actual(st, se, p)        # noqa: E731
    run = {"simultaneous": claims.Run(metrics, verification(metrics, flipped, flipped))}
    assert not claims.sensor1_first_rise(run)[1]
    assert not claims.downstream_fall_then_rise(run)[1]
    numbers, _ = claims.sensor1_first_rise(run)
    assert numbers["change at 1st improvement"] == pytest.approx(-0.1)
    assert numbers["falls at the later ones"] == claims.Count(0, 4)


def test_tracking_claims_swap_when_case3_drifts_and_case2_tracks(runs):
    swapped = {**runs, "sequential": runs["bootstrapped"], "bootstrapped": runs["sequential"]}
    assert not claims.case2_separates(swapped)[1]
    numbers, holds = claims.case3_tracks(swapped)
    assert not holds
    assert numbers["Case 3 error while frozen, sensor 2"] == pytest.approx(0.3)
    # at most 0.1 per sensor is the limit: 0.11 at one sensor fails even if below Case 2
    v = runs["bootstrapped"].verification.copy()
    v.loc[(v.sensor == 3) & (v.step > 425), "network_q"] += 0.09
    numbers, holds = claims.case3_tracks({**runs, "bootstrapped": claims.Run(
        runs["bootstrapped"].metrics, v)})
    assert numbers["Case 3 error while frozen, sensor 3"] == pytest.approx(0.11)
    assert not holds


def test_similar_solutions_fails_when_one_case_ends_elsewhere(runs):
    metrics = json.loads(json.dumps(runs["sequential"].metrics))
    before = metrics["report_point"]["profiles"]["before"]
    metrics["report_point"]["profiles"]["after"] = before      # learning changed nothing
    numbers, holds = claims.similar_solutions({**runs, "sequential": claims.Run(
        metrics, runs["sequential"].verification)})
    assert not holds
    assert numbers["RMS mach between cases"] > 0


def test_case3_faster_compares_its_final_cost_with_case2s(runs):
    numbers, holds = claims.case3_faster(runs)
    assert holds and numbers["Case 3 J at 775"] == -6.15 and numbers["Case 2 J at 1200"] == -6.1
    # Case 2's cost at step 775 is the policy in force then: its curve at step 750
    curve = pd.DataFrame(runs["sequential"].metrics["curve"]).set_index("step")["mean_cost"]
    assert numbers["Case 2 J at 775"] == curve[750]
    metrics = json.loads(json.dumps(runs["bootstrapped"].metrics))
    metrics["after"]["mean_cost"] = -6.0
    assert not claims.case3_faster({**runs, "bootstrapped": claims.Run(
        metrics, runs["bootstrapped"].verification)})[1]


PAPER_CHANGES = {1: (0.1, -0.01, -0.01, -0.01, -0.01),
                 **{s: (-0.1, 0.01, 0.01, 0.01, 0.01) for s in (2, 3, 4)}}
"""Fig. 4's shape as the change of each sensor's actual average Q at the 5 improvements."""


def case1_with_changes(metrics, **changed) -> dict[str, claims.Run]:
    """Case 1 whose actual average Q changes by PAPER_CHANGES at each improvement, except
    ``changed`` (``s2=(...)``: sensor 2's five changes). A change of 0 repeats the value
    exactly, so a tie is a tie."""
    changes = {**PAPER_CHANGES, **{int(k[1:]): v for k, v in changed.items()}}

    def actual(step, sensor, policy):
        return -1.6 * (5 - sensor) + sum(changes[sensor][:policy])
    return {"simultaneous": claims.Run(metrics, verification(metrics, actual, converging(actual)))}


def test_fig4_claims_hold_on_the_paper_shape_and_on_a_net_rise(runs):
    """(iii) asks for a net rise after the first improvement, not a rise at each one."""
    metrics = runs["simultaneous"].metrics
    run = case1_with_changes(metrics)
    assert claims.sensor1_first_rise(run)[1] and claims.downstream_fall_then_rise(run)[1]
    run = case1_with_changes(metrics, s3=(-0.1, 0.03, -0.01, 0.01, -0.01))
    numbers, holds = claims.downstream_fall_then_rise(run)
    assert holds       # sensor 3 nets +0.02, sensors 2 and 4 +0.04
    assert numbers["net change after it (mean of 2-4)"] == pytest.approx((0.04 + 0.02 + 0.04) / 3)


@pytest.mark.parametrize("value", [0.0, 0.01], ids=["no-change", "wrong-sign"])
@pytest.mark.parametrize("improvement", range(5))
def test_sensor1_claim_fails_on_one_wrong_change(runs, improvement, value):
    """(ii): a rise (> 0) at the first improvement and a fall (< 0) at each of the next
    four; one of the five not changing, or changing the wrong way, fails it."""
    changes = list(PAPER_CHANGES[1])
    changes[improvement] = -value if improvement == 0 else value
    run = case1_with_changes(runs["simultaneous"].metrics, s1=tuple(changes))
    numbers, holds = claims.sensor1_first_rise(run)
    assert not holds, numbers
    assert numbers["falls at the later ones"] == claims.Count(4 if improvement == 0 else 3, 4)
    assert claims.downstream_fall_then_rise(run)[1]        # sensors 2-4 untouched


@pytest.mark.parametrize("value", [0.0, 0.01], ids=["no-change", "wrong-sign"])
@pytest.mark.parametrize("part", ["first", "later"])
@pytest.mark.parametrize("sensor", [2, 3, 4])
def test_downstream_claim_fails_on_one_sensor(runs, sensor, part, value):
    """(iii): each of sensors 2-4 falls (< 0) at the first improvement and rises (net > 0)
    over the next four; one sensor not doing one of them fails it."""
    changes = (value, *PAPER_CHANGES[sensor][1:]) if part == "first" else (
        PAPER_CHANGES[sensor][0], -value, 0.0, 0.0, 0.0)
    run = case1_with_changes(runs["simultaneous"].metrics, **{f"s{sensor}": changes})
    numbers, holds = claims.downstream_fall_then_rise(run)
    assert not holds, numbers
    assert claims.sensor1_first_rise(run)[1]               # sensor 1 untouched


def frozen_run(run: claims.Run, at_freeze=0.01, frozen=0.3, at_last=None) -> claims.Run:
    """``run``'s case with the network's error (abs(network - actual), all the claims read)
    ``at_freeze`` up to a sensor's last improvement, ``frozen`` after it and ``at_last``
    (default ``at_freeze``) at its step. Each may be a dict sensor -> error (0 if absent)."""
    last = {s: max(run.improvement_steps(s)) for s in (1, 2, 3, 4)}
    pick = lambda e, s: e.get(s, 0.0) if isinstance(e, dict) else e    # noqa: E731
    at_last = at_freeze if at_last is None else at_last
    v = run.verification.copy()
    v["actual_q"] = 0.0
    v["network_q"] = [pick(frozen, se) if st > last[se] else pick(at_last, se)
                      if st == last[se] else pick(at_freeze, se)
                      for st, se in zip(v.step, v.sensor)]
    return claims.Run(run.metrics, v)


def test_frozen_errors_read_either_side_of_the_last_improvement(runs):
    """The error when frozen is the last verification before the sensor's last improvement,
    the error while frozen the mean of those after it; the one at its step (already the
    improved policy) is neither."""
    run = frozen_run(runs["sequential"], at_freeze=0.01, frozen=0.25, at_last=0.5)
    at_freeze, frozen = claims.frozen_errors(run)
    assert at_freeze.tolist() == [0.01] * 3 and frozen.tolist() == [0.25] * 3


@pytest.mark.parametrize("at_freeze, frozen, holds", [
    (0.01, 0.3, True),
    (0.375, 0.25, False),      # past the limit, but below the error it had when frozen
    (0.25, 0.25, False),       # no growth at all
    (0.01, 0.08, False),       # grown, but it still tracks (at most TRACKING_LIMIT)
    ({2: 0.0, 3: 0.0, 4: 0.375}, {2: 0.25, 3: 0.25, 4: 0.25}, True),    # on the mean of 2-4
])
def test_case2_separates_needs_growth_past_both(runs, at_freeze, frozen, holds):
    """(iv): the mean error while frozen grows past the error when frozen AND past
    TRACKING_LIMIT (strictly); each alone is not enough."""
    run = frozen_run(runs["sequential"], at_freeze, frozen)
    numbers, held = claims.case2_separates({**runs, "sequential": run})
    assert held == holds, numbers


def test_case2_separates_fails_at_exactly_the_limit(runs, monkeypatch):
    """(iv) grows *past* TRACKING_LIMIT: a mean error equal to it fails. (0.1 cannot be the
    float mean of three errors, so the limit is set to 0.125 here.)"""
    monkeypatch.setattr(claims, "TRACKING_LIMIT", 0.125)
    run = frozen_run(runs["sequential"], at_freeze=0.0, frozen=0.125)
    numbers, holds = claims.case2_separates({**runs, "sequential": run})
    assert numbers["error while frozen (mean of 2-4)"] == 0.125
    assert not holds
    run = frozen_run(runs["sequential"], at_freeze=0.0, frozen=0.1875)
    assert claims.case2_separates({**runs, "sequential": run})[1]


@pytest.mark.parametrize("error, holds", [(0.1, True), (0.125, False)],
                         ids=["at-the-limit", "past-it"])
@pytest.mark.parametrize("sensor", [2, 3, 4])
def test_case3_tracks_needs_every_sensor_within_the_limit(runs, sensor, error, holds):
    """(v): at most TRACKING_LIMIT at every downstream sensor (the limit itself tracks);
    one sensor past it fails, though the mean stays far below Case 2's."""
    run = frozen_run(runs["bootstrapped"], frozen={2: 0.02, 3: 0.02, 4: 0.02, sensor: error})
    numbers, held = claims.case3_tracks({**runs, "bootstrapped": run})
    assert numbers[f"Case 3 error while frozen, sensor {sensor}"] == error
    assert numbers["Case 2 error while frozen (mean of 2-4)"] == pytest.approx(0.3)
    assert held == holds, numbers


@pytest.mark.parametrize("case2_error", [0.01, 0.02], ids=["below", "equal"])
def test_case3_tracks_needs_a_mean_below_case2s(runs, case2_error):
    """(v): Case 3 within the limit everywhere but not (strictly) below Case 2 on the mean
    fails: Case 2 tracking as well or better means there is nothing to tell apart."""
    case3 = frozen_run(runs["bootstrapped"], frozen=0.02)
    case2 = frozen_run(runs["bootstrapped"], frozen=case2_error)   # same schedule: a tie is exact
    numbers, holds = claims.case3_tracks({**runs, "bootstrapped": case3, "sequential": case2})
    assert numbers["Case 3 error while frozen, sensor 2"] == 0.02
    assert not holds, numbers


def with_profiles(runs, quantity, before, after) -> dict[str, claims.Run]:
    """``runs`` whose report-point ``quantity`` profile is the constant ``before`` before
    learning and ``after[i]`` after it in case i; the other quantity as in ``runs``."""
    out = {}
    for case, value in zip(CASE_KEYS, after):
        metrics = json.loads(json.dumps(runs[case].metrics))
        profiles = metrics["report_point"]["profiles"]
        n = len(profiles["before"][quantity])
        profiles["before"][quantity] = [before] * n
        profiles["after"][quantity] = [value] * n
        out[case] = claims.Run(metrics, runs[case].verification)
    return out


SIMILAR = {"mach": (1.75, (1.5, 1.5, 1.5)), "current": (12.0, (18.0, 18.0, 18.0))}
"""Constant profiles for which learning moved every case to the same place."""


@pytest.mark.parametrize("quantity", ["mach", "current"])
@pytest.mark.parametrize("after, holds", [
    ("similar", True),
    ("apart", False),        # one case ends as far from the others as learning moved
    ("tie", False),          # between cases exactly 0.5 x the change learning made
])
def test_similar_solutions_needs_both_quantities(runs, quantity, after, holds):
    """(vi) holds for Mach AND current: one of them not similar (difference between the
    cases not strictly below half of what learning changed) fails it, the other kept."""
    before, similar = SIMILAR[quantity]
    d = similar[0] - before               # what learning changed
    shapes = {"similar": similar, "apart": (before + d, before + d, before + 3 * d),
              "tie": (before + d, before + d, before + 2 * d)}
    base = runs
    for q, (b, a) in SIMILAR.items():     # both quantities similar to start from
        base = with_profiles(base, q, b, a)
    numbers, held = claims.similar_solutions(with_profiles(base, quantity, before,
                                                           shapes[after]))
    unit = "" if quantity == "mach" else " A/m^2"
    between = numbers[f"RMS {quantity} between cases{unit}"]
    learned = numbers[f"RMS {quantity} change by learning{unit}"]
    if after == "tie":
        assert between == claims.SIMILAR_FRACTION * learned      # exactly at the boundary
    assert held == holds, numbers


def test_case3_faster_holds_at_equal_cost(runs):
    """(vii) "at most Case 2's final": the same 9-point cost after fewer steps holds."""
    metrics = json.loads(json.dumps(runs["bootstrapped"].metrics))
    metrics["after"]["mean_cost"] = runs["sequential"].metrics["after"]["mean_cost"]
    assert claims.case3_faster({**runs, "bootstrapped": claims.Run(
        metrics, runs["bootstrapped"].verification)})[1]


def failing_claim_i(runs) -> dict[str, claims.Run]:
    """``runs`` with Case 1's network error growing over each period: claim (i) fails."""
    bad = dict(runs)
    v = runs["simultaneous"].verification.copy()
    v["network_q"] = v["actual_q"] + 0.3 * (v["step"] % 150) / 150
    bad["simultaneous"] = claims.Run(runs["simultaneous"].metrics, v)
    return bad


@pytest.mark.parametrize("holding, seeds, verdict", [
    (0, 1, "no"), (1, 1, "yes"), (1, 2, "no"), (2, 3, "yes"), (5, 10, "no"), (6, 10, "yes")])
def test_verdict_needs_more_than_half_of_the_seeds(runs, holding, seeds, verdict):
    """A claim holds if it holds in MORE than half of the seeds: exactly half is no."""
    bad = failing_claim_i(runs)
    table, _ = claims.evaluate({s: runs if s < holding else bad for s in range(seeds)})
    row = table.set_index("claim").loc["i"]
    assert (row.all_seeds_holding, row.all_seeds, row.all_verdict, row.verdict) == (
        holding, seeds, verdict, verdict)


def test_verdict_is_the_majority_of_seeds(runs):
    bad = failing_claim_i(runs)
    table, per_seed = claims.evaluate({0: runs, 1: bad, 2: bad})
    row = table.set_index("claim").loc["i"]
    assert (row.all_seeds_holding, row.all_seeds, row.verdict) == (1, 3, "no")
    assert per_seed[per_seed.claim == "i"].holds.tolist() == [True, False, False]
    table, _ = claims.evaluate({0: runs, 1: runs, 2: bad})
    assert table.set_index("claim").loc["i"].verdict == "yes"
    assert "periods closer 10/15" in table.set_index("claim").loc["i"].value


def test_a_verdict_that_differs_between_the_seed_sets_is_not_robust(runs):
    """Claim (i) holds on both development seeds and on neither held-out one: yes on the
    development set, no on the held-out set and on all four (2/4 is not more than half),
    so the verdict is "not robust"; the other claims hold everywhere."""
    bad = failing_claim_i(runs)
    table, per_seed = claims.evaluate({0: runs, 1: runs, 2: bad, 3: bad}, held_out=[2, 3])
    row = table.set_index("claim").loc["i"]
    assert [(row[f"{s}_seeds_holding"], row[f"{s}_seeds"], row[f"{s}_verdict"])
            for s in ("development", "held-out", "all")] == [(2, 2, "yes"), (0, 2, "no"),
                                                             (2, 4, "no")]
    assert row.verdict == "not robust"
    assert (table.set_index("claim").drop(index="i").verdict == "yes").all()
    assert per_seed[per_seed.claim == "i"]["set"].tolist() == ["development"] * 2 + [
        "held-out"] * 2
    # the same claims without held-out seeds: one set of four, and its verdict
    table, per_seed = claims.evaluate({0: runs, 1: runs, 2: bad, 3: bad})
    assert "held-out_verdict" not in table.columns
    assert table.set_index("claim").loc["i"].verdict == "no"
    assert set(per_seed["set"]) == {"development"}
    with pytest.raises(ValueError, match=r"held-out seed\(s\) \[7\] have no run"):
        claims.evaluate({0: runs, 1: runs}, held_out=[7])


def write_runs(root, seeds: dict[int, dict[str, claims.Run]]) -> list[str]:
    """Each seed's runs in the saved layout; their ``--run`` arguments."""
    args = []
    for seed, cases in seeds.items():
        for case, run in cases.items():
            out = root / f"seed{seed}" / case
            out.mkdir(parents=True)
            (out / "metrics.json").write_text(json.dumps({**run.metrics, "seed": seed}))
            run.verification.to_csv(out / "verification.csv", index=False)
            args += ["--run", str(seed), "1.6", case, str(out)]
    return args


def test_claims_command_writes_the_tables(runs, tmp_path):
    from mhd_repro.cli import main

    args = write_runs(tmp_path, {0: runs, 1: runs})
    assert main(["claims", *args, "--exit-mach-target", "1.5", "--out-dir",
                 str(tmp_path / "tables"), "--output", f"per_seed={tmp_path / 'per_seed.csv'}"]) == 0
    table = pd.read_csv(tmp_path / "tables" / "claims.csv")
    assert table.claim.tolist() == ["i", "ii", "iii", "iv", "v", "vi", "vii"]
    assert (table.verdict == "yes").all()
    markdown = (tmp_path / "tables" / "claims.md").read_text()
    # without held-out seeds: one column of all the seeds, no development column
    assert markdown.splitlines()[0].endswith("| all seeds where it holds | holds |")
    assert "development" not in markdown
    assert markdown.count("\n") == 2 + 7 and "| 2/2 (yes) | yes |" in markdown
    assert len({line.count("|") for line in markdown.splitlines()}) == 1   # no stray pipes
    assert len(pd.read_csv(tmp_path / "per_seed.csv")) == 7 * 2


def test_claims_command_prints_a_verdict_differing_between_sets_as_not_robust(runs, tmp_path,
                                                                              capsys):
    from mhd_repro.cli import main

    bad = failing_claim_i(runs)
    args = write_runs(tmp_path, {0: runs, 1: runs, 2: bad, 3: bad})
    out = tmp_path / "tables"
    assert main(["claims", *args, "--held-out", "2", "3", "--exit-mach-target", "1.5",
                 "--out-dir", str(out)]) == 0
    table = pd.read_csv(out / "claims.csv").set_index("claim")
    assert table.loc["i", ["development_verdict", "held-out_verdict", "all_verdict",
                           "verdict"]].tolist() == ["yes", "no", "no", "not robust"]
    lines = (out / "claims.md").read_text().splitlines()
    assert lines[0].endswith("| development seeds where it holds | held-out seeds where it "
                             "holds | all seeds where it holds | holds |")
    assert lines[2].startswith("| (i) |")
    assert lines[2].endswith("| 2/2 (yes) | 0/2 (no) | 2/4 (no) | not robust |")
    assert lines[3].endswith("| 2/2 (yes) | 2/2 (yes) | 4/4 (yes) | yes |")
    assert "not robust" in capsys.readouterr().out
    # a held-out seed the run list lacks is refused with one clear line
    assert main(["claims", *args, "--held-out", "2", "9", "--exit-mach-target", "1.5",
                 "--out-dir", str(tmp_path / "refused")]) == 2
    assert capsys.readouterr().err.strip() == (
        "mhd-repro: error: held-out seed(s) [9] have no run among the seeds [0, 1, 2, 3]")
