"""Sweeps: the statistics over seeds, the sweep figures, and the sweep DAG.

Unit tests build synthetic on-line results with known numbers (``synthetic_results``) and
check that the tables and figures show exactly those numbers. The workflow tests work in
a copy of the repository's working tree (its own ``src`` first on PYTHONPATH, so nothing
here writes into the repository): dry runs prove what the sweep shares and what it leaves
alone, and one tiny real run proves that a sweep instance at the experiment's own seed and
model error reproduces the main run number for number.
"""

from __future__ import annotations

import copy
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
import yaml

import synthetic_results as synth
from mhd_repro import cli
from mhd_repro.analysis import sweeps
from mhd_repro.analysis.runs import collect
from mhd_repro.plots import sweeps as sweep_plots
from mhd_repro.cases import CASE_KEYS, PAPER_EXIT_MACH_AFTER

REPO = Path(__file__).resolve().parents[1]
TARGET = 1.5
"""M_e of Eq. 3 in the shipped config (cost.exit_mach_target)."""


# --- synthetic sweep results ------------------------------------------------------------
def after_exit_mach(seed: int, factor: float, case: str) -> float:
    """A known exit Mach per run: seed 2 undershoots M_e the most, seed 0 overshoots."""
    return {0: 1.52, 1: 1.49, 2: 1.40}[seed] + 0.01 * factor + 0.001 * len(case)


def write_run(root: Path, seed: int, factor: float, case: str) -> Path:
    metrics = synth.online_metrics(case)
    metrics["seed"] = seed
    metrics["after"]["report_exit_mach"] = after_exit_mach(seed, factor, case)
    metrics["after"]["mean_cost"] = -6.0 - 0.1 * seed + 0.2 * factor
    metrics["before"]["report_exit_mach"] = 1.6 + 0.1 * factor + 0.01 * seed
    metrics["before"]["mean_cost"] = -5.5 + 0.2 * factor
    metrics["optimum"]["mean_cost"] = -6.5 + 0.2 * factor
    metrics["gap_closed"] = 0.5 + 0.1 * seed
    metrics["choked_episodes"] = seed
    out = root / f"seed{seed}_beta{factor:g}" / "online" / case
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics))
    table = synth.verification_table(metrics)
    table["actual_q"] += 0.1 * seed          # the seeds' band has a known width
    table.to_csv(out / "verification.csv", index=False)
    return out


SEEDS, FACTORS = (0, 1, 2), (1.0, 1.6)


@pytest.fixture()
def synthetic_sweep(tmp_path):
    runs = [(s, f, c, write_run(tmp_path, s, f, c))
            for s in SEEDS for f in FACTORS for c in CASE_KEYS]
    return runs, collect(runs)


# --- tables -----------------------------------------------------------------------------
def test_summary_holds_the_statistics_over_seeds(synthetic_sweep):
    _, runs = synthetic_sweep
    summary = sweeps.summarise(runs, TARGET)
    assert len(runs) == len(SEEDS) * len(FACTORS) * 3
    for case in CASE_KEYS:
        for factor in FACTORS:
            values = [after_exit_mach(s, factor, case) for s in SEEDS]
            row = summary[(summary["case"] == case) & (summary["recombination_factor"] == factor)
                          & (summary["metric"] == "after_exit_mach")].iloc[0]
            assert row["seeds"] == 3
            assert row["mean"] == pytest.approx(np.mean(values), abs=1e-12)
            assert row["std"] == pytest.approx(np.std(values, ddof=1), abs=1e-12)
            assert (row["min"], row["max"]) == pytest.approx((min(values), max(values)))


def test_worst_case_follows_the_cost(synthetic_sweep):
    """Worst exit Mach: farthest from M_e (seed 2's undershoot, not the largest value);
    worst J: the largest; worst share of the gap closed: the smallest."""
    _, runs = synthetic_sweep
    summary = sweeps.summarise(runs, TARGET).set_index(["case", "recombination_factor",
                                                        "metric"])
    mach = summary.loc[("sequential", 1.6, "after_exit_mach")]
    assert mach["worst_seed"] == 2 and mach["worst"] == mach["min"]
    # Around a target below every value the same runs' worst is the largest.
    high = sweeps.summarise(runs, 1.0).set_index(["case", "recombination_factor", "metric"])
    assert high.loc[("sequential", 1.6, "after_exit_mach"), "worst_seed"] == 0
    cost = summary.loc[("simultaneous", 1.0, "after_mean_cost")]
    assert cost["worst_seed"] == 0 and cost["worst"] == cost["max"]
    gap = summary.loc[("bootstrapped", 1.0, "gap_closed")]
    assert gap["worst_seed"] == 0 and gap["worst"] == pytest.approx(0.5)


def test_one_seed_has_no_spread(tmp_path):
    runs = collect([(0, 1.6, "simultaneous", write_run(tmp_path, 0, 1.6, "simultaneous"))])
    row = sweeps.summarise(runs, TARGET).query("metric == 'after_exit_mach'").iloc[0]
    assert row["seeds"] == 1 and np.isnan(row["std"])
    assert "±" not in sweeps.readme_table(sweeps.summarise(runs, TARGET)).loc[0, "after"]


def test_tables_are_written_with_the_paper_only_at_the_main_factor(synthetic_sweep, tmp_path):
    _, runs = synthetic_sweep
    paths = {name: tmp_path / file for name, file in sweeps.OUTPUTS.items()}
    assert sweeps.write_tables(runs, TARGET, paths, main_factor=1.6) == paths
    assert pd.read_csv(paths["runs"]).shape[0] == len(runs)
    assert set(pd.read_csv(paths["summary"])["metric"]) == set(sweeps.WORST)
    markdown = paths["markdown"].read_text().splitlines()
    rows = [line for line in markdown[2:] if line.startswith("| Case")]
    assert len(rows) == 3 * len(FACTORS)
    for line in rows:
        cells = [c.strip() for c in line.strip("|").split("|")]
        case = next(c for c in CASE_KEYS if c in cells[0])
        paper = cells[list(sweeps.README_COLUMNS).index("paper")]
        if cells[1] == "1.6":
            assert paper.endswith(f"{PAPER_EXIT_MACH_AFTER[case]:.2f}")
        else:
            assert paper == "-"


def test_a_mislabelled_or_repeated_run_is_refused(tmp_path):
    out = write_run(tmp_path, 1, 1.6, "sequential")
    with pytest.raises(ValueError, match="expects case 'simultaneous'"):
        collect([(1, 1.6, "simultaneous", out)])
    with pytest.raises(ValueError, match="seed 0"):
        collect([(0, 1.6, "sequential", out)])
    with pytest.raises(ValueError, match="twice"):
        collect([(1, 1.6, "sequential", out)] * 2)


def test_cli_writes_tables_and_reports_errors_in_one_line(synthetic_sweep, tmp_path):
    runs, _ = synthetic_sweep
    args = [a for s, f, c, d in runs for a in ("--run", str(s), f"{f:g}", c, str(d))]
    done = subprocess.run([sys.executable, "-m", "mhd_repro", "sweep-tables", *args,
                           "--exit-mach-target", "1.5", "--main-factor", "1.6",
                           "--out-dir", str(tmp_path / "out")], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "out" / "summary.md").exists()
    bad = subprocess.run([sys.executable, "-m", "mhd_repro", "sweep-tables", "--run", "0", "1.6",
                          "simultaneous", str(tmp_path / "missing"), "--exit-mach-target",
                          "1.5"], capture_output=True, text=True)
    assert bad.returncode == 2
    assert len(bad.stderr.strip().splitlines()) == 1 and "missing" in bad.stderr


# --- figures ----------------------------------------------------------------------------
def test_seed_figure_shows_each_seed_and_the_paper_value(synthetic_sweep):
    _, runs = synthetic_sweep
    fig = sweep_plots.seed_figure(runs, 1.6, TARGET)
    axes = fig.axes
    assert len(axes) == 3
    for ax, case in zip(axes, CASE_KEYS):
        points = next(line for line in ax.lines if line.get_marker() == "o")
        assert list(points.get_xdata()) == list(SEEDS)
        assert np.allclose(points.get_ydata(), [after_exit_mach(s, 1.6, case) for s in SEEDS])
        levels = {round(float(line.get_ydata()[0]), 6) for line in ax.lines
                  if line.get_linestyle() == "--"}
        assert PAPER_EXIT_MACH_AFTER[case] in levels
    plt.close(fig)


def test_model_error_figure_shows_means_over_seeds(synthetic_sweep):
    _, runs = synthetic_sweep
    fig = sweep_plots.model_error_figure(runs, 1.6, TARGET)
    mach_ax = fig.axes[0]
    label = "after Case 2"
    bars = next(c for c in mach_ax.containers if c.get_label() == label)
    x, y = bars.lines[0].get_data()
    assert np.allclose(y, [np.mean([after_exit_mach(s, f, "sequential") for s in SEEDS])
                           for f in FACTORS])
    assert np.allclose(np.round(x, 1), FACTORS)       # offset a little, not moved
    plt.close(fig)


def test_q_band_spans_the_seeds(synthetic_sweep):
    runs, _ = synthetic_sweep
    verification = {s: sweep_plots.read_verification(d) for s, f, c, d in runs
                    if f == 1.6 and c == "simultaneous"}
    fig = sweep_plots.q_band_figure("simultaneous", verification, [150, 300])
    ax = fig.axes[0]                                           # sensor 1
    band = ax.collections[0].get_paths()[0].vertices           # the actual-Q band
    steps = verification[0].query("sensor == 1")["step"].to_numpy()
    # at every step (but where the policy, drawn as steps, jumps) the band spans the
    # seeds 0..2, whose actual Q lie 0.1 apart
    for step in [s for s in steps[1:-1] if s % 150]:
        at = band[np.isclose(band[:, 0], step), 1]
        assert at.max() - at.min() == pytest.approx(0.2, abs=1e-9), step
    mean = ax.lines[0].get_ydata()
    base = verification[0].query("sensor == 1")["actual_q"].to_numpy()
    assert np.allclose(mean, base + 0.1)                       # mean of +0, +0.1, +0.2
    plt.close(fig)
    with pytest.raises(ValueError, match="sensor 1"):
        sweep_plots.q_band_figure("simultaneous", {0: verification[0].query("sensor > 1")}, [])


def test_figure_cli_writes_every_sweep_figure(synthetic_sweep, tmp_path):
    runs, _ = synthetic_sweep
    args = [a for s, f, c, d in runs for a in ("--run", str(s), f"{f:g}", c, str(d))]
    assert cli.main(["plot-sweeps", *args, "--exit-mach-target", "1.5", "--main-factor", "1.6",
                     "--out-dir", str(tmp_path / "fig")]) == 0
    names = sorted(p.name for p in (tmp_path / "fig").iterdir())
    assert names == sorted(["exit_mach_seeds.png", "exit_mach_model_error.png"]
                           + [f"q_band_{c}.png" for c in CASE_KEYS])
    assert cli.main(["plot-sweeps", *args, "--exit-mach-target", "1.5", "--main-factor", "3",
                     "--out-dir", str(tmp_path / "fig")]) == 2


# --- the sweep in the workflow ----------------------------------------------------------
INCLUDE = 'include: "workflow/rules/sweeps.smk"'


def workflow_copy(dest: Path, include: bool = True) -> Path:
    """The repository's workflow, config, profiles and src in ``dest`` (no results)."""
    dest.mkdir(parents=True, exist_ok=True)
    for name in ("workflow", "config", "profiles", "src"):
        shutil.copytree(REPO / name, dest / name,
                        ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    snakefile = (REPO / "Snakefile").read_text()
    lines = [line for line in snakefile.splitlines() if line.strip() != INCLUDE]
    if include:
        last = max(i for i, line in enumerate(lines) if line.startswith("include:"))
        lines.insert(last + 1, INCLUDE)
    (dest / "Snakefile").write_text("\n".join(lines) + "\n")
    return dest


def snakemake(root: Path, *args: str, check: bool = True, timeout: float = 900
              ) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(root / "src")}
    done = subprocess.run([sys.executable, "-m", "snakemake", *args], cwd=root, env=env,
                          capture_output=True, text=True, timeout=timeout)
    if check:
        assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-4000:]
    return done


def planned(root: Path, *args: str) -> dict[str, int]:
    """Jobs a dry run would run: rule -> count."""
    out = snakemake(root, *args, "--dry-run", "--quiet", "rules").stdout
    if "Nothing to be done" in out:
        return {}
    stats = out[out.index("Job stats:"):].split("total")[0]
    return {rule: int(n) for rule, n in re.findall(r"^(\w+)\s+(\d+)$", stats, flags=re.M)}


def write_config(root: Path, data: dict, name: str) -> str:
    path = root / "config" / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path.relative_to(root))


def shipped_config() -> dict:
    return yaml.safe_load((REPO / "config" / "config.yaml").read_text())


def test_the_snakefile_includes_the_sweep():
    assert INCLUDE in (REPO / "Snakefile").read_text().splitlines()


@pytest.fixture(scope="module")
def dag_copy(tmp_path_factory):
    return workflow_copy(tmp_path_factory.mktemp("sweepdag") / "repo")


def test_sweep_shares_the_design_per_seed_and_the_optimum_per_factor(dag_copy):
    data = shipped_config()
    data["sweep"] = {"seeds": [0, 4, 7], "recombination_factors": [1.0, 2.5]}
    config = write_config(dag_copy, data, "sweep3x3.yaml")
    jobs = planned(dag_copy, "sweep", "--forceall", "--configfile", config)
    # One design per seed, the seeds' of `all`: the main rules' for the config's seed 0.
    assert (jobs["offline_design"], jobs["q_init"]) == (1, 1)
    assert (jobs["seed_offline_design"], jobs["seed_q_init"]) == (2, 2)
    # One optimum per factor: the main one at the experiment's own 1.6.
    assert (jobs["optimum"], jobs["sweep_optimum"]) == (1, 2)
    # At 1.6 the on-line runs are those of `all`; the sweep runs only 1.0 and 2.5.
    assert (jobs["online"], jobs["seed_online"], jobs["sweep_online"]) == (3, 2 * 3, 3 * 2 * 3)
    assert jobs["plant_validation"] == 1         # the gate before any design, as in `all`


def test_the_sweep_leaves_all_alone(tmp_path):
    with_sweep = planned(workflow_copy(tmp_path / "with"), "all", "--forceall")
    without = planned(workflow_copy(tmp_path / "without", include=False), "all", "--forceall")
    assert with_sweep == without
    assert not any(rule.startswith("sweep") for rule in with_sweep)


def test_an_instance_changes_only_the_seed_and_the_model_error(dag_copy):
    """An instance's job runs the main command on the experiment's config file with the
    seed and the model error replaced on its command line, and no config file written."""
    from mhd_repro.config import load_config

    target = "results/sweeps/seed5_beta2.2/online/sequential/metrics.json"
    out = snakemake(dag_copy, target, "--dry-run", "--forceall", "--printshellcmds").stdout
    command = next(line for line in out.splitlines() if "mhd_repro online sequential" in line)
    overrides = re.findall(r"--set (\S+)", command)
    assert overrides == ["seed=5", "actual_plant.recombination_factor=2.2"]
    assert "--config config/config.yaml" in command
    expected = copy.deepcopy(shipped_config())
    expected["seed"] = 5
    expected["actual_plant"]["recombination_factor"] = 2.2
    assert load_config(dag_copy / "config" / "config.yaml", overrides).raw == expected
    assert not (dag_copy / "results" / "sweeps" / "configs").exists()


def test_what_reruns_a_finished_sweep(tmp_path):
    """On a sweep whose compute outputs are recorded as done (``--touch``): a seed added
    to the config runs that seed only, an edit of the on-line code reruns every on-line
    run and no design, an edit of the design reruns everything, an edit of the config's
    `online` section reruns every on-line run at once and no design."""
    root = workflow_copy(tmp_path / "repo")
    data = shipped_config()
    data["sweep"] = {"seeds": [0, 1], "recombination_factors": [1.6]}
    # The main config file itself: the main rules track its path as a param.
    write_config(root, data, "config.yaml")
    summary = snakemake(root, "sweep", "--summary").stdout
    compute = [cells[0] for cells in (line.split("\t") for line in summary.splitlines())
               if len(cells) > 2 and cells[0] != "output_file"
               and cells[2] not in {"sweep_tables", "sweep_figures"}]
    for path in compute:
        (root / path).parent.mkdir(parents=True, exist_ok=True)
        (root / path).touch()
    snakemake(root, *compute, "--touch", "--forceall", "-c1")
    online = [p for p in compute if p.endswith("metrics.json") and "/online/" in p]
    assert len(online) == 6 and planned(root, *online) == {}

    data["sweep"]["seeds"] = [0, 1, 2]
    write_config(root, data, "config.yaml")
    assert planned(root, *online) == {}                 # the existing runs stay done
    added = planned(root, "sweep")
    assert (added["seed_offline_design"], added["seed_q_init"], added["seed_online"]) \
        == (1, 1, 3)
    assert not {"sweep_optimum", "optimum", "plant_validation", "offline_design"} & set(added)

    for module, expected in (("online/common.py", {"online": 3, "seed_online": 3}),
                             ("design/offline.py", {"offline_design": 1,
                                                    "seed_offline_design": 1, "q_init": 1,
                                                    "seed_q_init": 1, "online": 3,
                                                    "seed_online": 3})):
        path = root / "src" / "mhd_repro" / module
        original = path.read_text()
        path.write_text(original + "\n# an edit\n")
        try:
            jobs = planned(root, *online)
        finally:
            path.write_text(original)
        assert {rule: jobs.get(rule) for rule in expected} == expected, jobs
        assert "sweep_optimum" not in jobs and "optimum" not in jobs

    # An edit of a config section reruns every run that tracks it, in one invocation:
    # the instances read the experiment's config file itself (with their seed set on the
    # command line), so there is no instance config to bring up to date first.
    data["online"]["window"] = 31
    write_config(root, data, "config.yaml")
    jobs = planned(root, *online)
    assert (jobs.get("online"), jobs.get("seed_online")) == (3, 3), jobs
    assert not {"offline_design", "seed_offline_design"} & set(jobs), jobs


def tiny_config(seeds: list[int], factors: list[float]) -> dict:
    """The shipped config with every stage shrunk to seconds, and a sweep over it."""
    from conftest import small_config

    data = copy.deepcopy(small_config().raw)
    data["validation"].update(currents=[0.0, 11.0], random_profiles=1,
                              grid_altitude_km=[30.0], grid_mach=[8.0])
    data["sweep"] = {"seeds": seeds, "recombination_factors": factors}
    return data


def test_a_seed_instance_is_the_main_run(tmp_path):
    """The other seeds run the main rules' commands with their seed set on the command
    line (``--set seed=...``): at the config's own seed that path gives the main run to
    the last bit."""
    root = workflow_copy(tmp_path / "repo")
    data = tiny_config([0], [1.6])
    config = write_config(root, data, "tiny.yaml")
    main = "results/online/sequential/metrics.json"
    instance = "results/seeds/seed0/online/sequential/metrics.json"
    snakemake(root, main, instance, "-c2", "--configfile", config)
    a, b = (json.loads((root / p).read_text()) for p in (main, instance))
    assert a == b
