"""The claims table (claims.py): each verdict follows from the saved histories. Synthetic
histories are built so that a claim holds, then changed so that it fails."""

import json

import pandas as pd
import pytest
import synthetic_results as synth

from mhd_repro import claims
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


def test_period_tracking_fails_if_the_network_drifts_away(runs):
    case1 = runs["simultaneous"]
    v = case1.verification.copy()
    v["network_q"] = v["actual_q"] + 0.3 * (v["step"] % 150) / 150      # error grows
    numbers, holds = claims.period_tracking({"simultaneous": claims.Run(case1.metrics, v)})
    assert not holds and numbers["periods closer"] == "0/5"
    assert numbers["error at period end"] > numbers["error at period start"]


def test_fig4_claims_fail_on_the_opposite_shape(runs):
    metrics = runs["simultaneous"].metrics
    flipped = lambda st, se, p: -paper_like_actual(st, se, p)        # noqa: E731
    run = {"simultaneous": claims.Run(metrics, verification(metrics, flipped, flipped))}
    assert not claims.sensor1_first_rise(run)[1]
    assert not claims.downstream_fall_then_rise(run)[1]
    numbers, _ = claims.sensor1_first_rise(run)
    assert numbers["change at 1st improvement"] == pytest.approx(-0.1)
    assert numbers["falls at the later ones"] == "0/4"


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


def test_verdict_is_the_majority_of_seeds(runs):
    bad = dict(runs)
    v = runs["simultaneous"].verification.copy()
    v["network_q"] = v["actual_q"] + 0.3 * (v["step"] % 150) / 150
    bad["simultaneous"] = claims.Run(runs["simultaneous"].metrics, v)
    table, per_seed = claims.evaluate({0: runs, 1: bad, 2: bad})
    row = table.set_index("claim").loc["i"]
    assert (row.seeds_holding, row.seeds, row.verdict) == (1, 3, "no")
    assert per_seed[per_seed.claim == "i"].holds.tolist() == [True, False, False]
    table, _ = claims.evaluate({0: runs, 1: runs, 2: bad})
    assert table.set_index("claim").loc["i"].verdict == "yes"
    assert "periods closer 10/15" in table.set_index("claim").loc["i"].value


def test_claims_command_writes_the_tables(runs, tmp_path):
    from mhd_repro.cli import main

    args = []
    for seed in (0, 1):
        for case, run in runs.items():
            out = tmp_path / f"seed{seed}" / case
            out.mkdir(parents=True)
            (out / "metrics.json").write_text(json.dumps({**run.metrics, "seed": seed}))
            run.verification.to_csv(out / "verification.csv", index=False)
            args += ["--run", str(seed), "1.6", case, str(out)]
    assert main(["claims", *args, "--exit-mach-target", "1.5", "--out-dir",
                 str(tmp_path / "tables"), "--per-seed-out", str(tmp_path / "per_seed.csv")]) == 0
    table = pd.read_csv(tmp_path / "tables" / "claims.csv")
    assert table.claim.tolist() == ["i", "ii", "iii", "iv", "v", "vi", "vii"]
    assert (table.verdict == "yes").all()
    markdown = (tmp_path / "tables" / "claims.md").read_text()
    assert markdown.count("\n") == 2 + 7 and "| 2/2 | yes |" in markdown
    assert len({line.count("|") for line in markdown.splitlines()}) == 1   # no stray pipes
    assert len(pd.read_csv(tmp_path / "per_seed.csv")) == 7 * 2
