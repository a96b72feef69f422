"""The workflow's DAG, proved with dry runs in a temporary copy of the repository's
working tree (``workflow_run.snapshot``): a figure target pulls in only what that figure
needs, an edit of a plotting module reruns only its figures (and touching a file reruns
nothing), a changed config section reruns exactly the rules whose stages read it, reading
the workflow writes nothing, and the HTML report builds.

The copy's own ``src`` goes first on PYTHONPATH, so its edits are what the jobs run.
"""

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import workflow_run
import yaml
from conftest import flown_seeds

from mhd_repro.cases import CASE_KEYS

REPO = Path(__file__).resolve().parents[1]
FIGURE_RULES = {"figure_q", "figure_profiles", "figure_offline_design", "tables",
                "seed_statistics", "figure_learning_curves", "claims"}
ALL_FIGURES = {"figure_q": 3, "figure_profiles": 3, "figure_offline_design": 1,
               "figure_learning_curves": 1}
SHIPPED_SEEDS = flown_seeds(yaml.safe_load((REPO / "config" / "config.yaml").read_text()))
"""Every seed `all` flies: the development and the held-out ones."""

pytestmark = pytest.mark.skipif(shutil.which("git") is None or shutil.which("snakemake") is None,
                                reason="needs git and snakemake")


def clone(dest: Path) -> Path:
    workflow_run.snapshot(REPO, dest)
    return dest


snakemake, planned = workflow_run.snakemake, workflow_run.planned


@pytest.fixture(scope="module")
def bare_clone(tmp_path_factory):
    return clone(tmp_path_factory.mktemp("dag") / "repo")


def test_one_q_figure_needs_its_case_only(bare_clone):
    jobs = planned(bare_clone, "figures/fig4_case1_q.png", force=True)
    assert jobs.pop("figure_q") == 1
    assert jobs.pop("online") == 1           # Case 1 only, not the other two
    assert not FIGURE_RULES & set(jobs)     # no other figure, no table
    assert {"offline_design", "q_init", "optimum"} <= set(jobs)


def test_offline_figure_needs_no_online_learning(bare_clone):
    jobs = planned(bare_clone, "figures/offline_design.png", force=True)
    assert jobs.pop("figure_offline_design") == 1
    assert "online" not in jobs and "q_init" not in jobs
    assert not FIGURE_RULES & set(jobs)
    assert {"offline_design", "optimum"} <= set(jobs)


def test_all_builds_every_figure_and_table(bare_clone):
    jobs = planned(bare_clone, "all", force=True)
    assert {rule: jobs.get(rule) for rule in ALL_FIGURES} == ALL_FIGURES
    assert jobs["tables"] == 1 and jobs["online"] == 3 and jobs["seed_statistics"] == 1


def test_all_runs_every_seed_once(bare_clone):
    """The config's seed is the main rules' run; every other seed its own whole chain."""
    jobs = planned(bare_clone, "all", force=True)
    others = len(set(SHIPPED_SEEDS) - {0})
    assert (jobs["offline_design"], jobs["q_init"], jobs["online"]) == (1, 1, 3)
    assert (jobs["seed_offline_design"], jobs["seed_q_init"], jobs["seed_online"]) == \
        (others, others, 3 * others)
    assert jobs["optimum"] == 1 and jobs["plant_validation"] == 1


def edit(path: Path) -> str:
    original = path.read_text()
    path.write_text(original + "\n# an edit\n")
    return original


@pytest.mark.parametrize("module, expected", [
    ("plots/online.py", {"figure_q": 3, "figure_profiles": 3}),
    ("plots/offline.py", {"figure_offline_design": 1}),
    ("plots/channel.py", {"figure_q": 3, "figure_profiles": 3,      # plots/online.py and
                          "figure_offline_design": 1}),           # plots/offline.py import it
    ("plots/style.py", ALL_FIGURES),
    ("plots/learning.py", {"figure_learning_curves": 1}),
    ("analysis/seeds.py", {"seed_statistics": 1}),
])
def test_editing_a_plotting_module_reruns_only_its_figures(touched_clone, module, expected):
    path = touched_clone / "src" / "mhd_repro" / module
    original = edit(path)
    try:
        assert planned(touched_clone, "all") == expected
    finally:
        path.write_text(original)
    assert planned(touched_clone, "all") == {}       # same checksum again: nothing to do


def test_touching_a_module_reruns_nothing(touched_clone):
    os.utime(touched_clone / "src" / "mhd_repro" / "plots" / "online.py")
    assert planned(touched_clone, "all") == {}


def test_editing_the_plant_reruns_the_stages_and_every_figure(touched_clone):
    path = touched_clone / "src" / "mhd_repro" / "physics" / "plant.py"
    original = edit(path)
    try:
        jobs = planned(touched_clone, "all")
    finally:
        path.write_text(original)
    assert {"plant_validation", "offline_design", "online", "tables"} <= set(jobs)
    assert {rule: jobs.get(rule) for rule in ALL_FIGURES} == ALL_FIGURES


def readme_redraw_line() -> str:
    lines = [line.strip() for line in (REPO / "README.md").read_text().splitlines()
             if "--workflow-profile profiles/redraw" in line and line.strip().startswith("git")]
    assert len(lines) == 1, "the README shows one redraw command"
    return lines[0]


@pytest.mark.parametrize("target", ["figures/fig8_case3_q.png", "results/tables/claims.md"])
def test_the_readme_redraws_from_committed_results_alone(tmp_path, target):
    """On a fresh clone (committed results, no trained networks) the README's one line
    redraws a figure or a table and runs nothing but that."""
    root = clone(tmp_path / "repo")
    line = readme_redraw_line().replace("figures/fig8_case3_q.png", target)
    env = {**os.environ, "PYTHONPATH": str(root / "src")}
    done = subprocess.run(["bash", "-c", line], cwd=root, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    log = done.stdout + done.stderr
    stats = log[log.index("Job stats:"):].split("total")[0]
    ran = dict(re.findall(r"^(\w+)\s+(\d+)$", stats, flags=re.M))
    assert set(ran) == {"figure_q" if target.endswith(".png") else "claims"}
    assert (root / target).stat().st_size > 0


def test_report_builds_with_the_figures_and_captions(touched_clone):
    snakemake(touched_clone, "--report", "report.html")
    html = (touched_clone / "report.html").read_text()
    for case in CASE_KEYS:      # the captions, rendered per figure from the rule's params
        assert f"Average Q per sensor, {case} case" in html
        assert f"Mach number and e-beam current along the channel, {case} case" in html
    assert "Off-line design against the direct optimum" in html
    assert "Table I: the weights of the cost J" in html
    assert "{{" not in html.split("<script")[0]


def params_changed(root: Path) -> set[str]:
    """Rules with an output whose recorded params differ from what the config now gives
    (the status column of ``snakemake --summary``): each rule judged by its own params,
    not hidden behind an upstream rule that reruns first."""
    rules = set()
    for line in snakemake(root, "all", "--summary").splitlines():
        cells = line.split("\t")
        if len(cells) >= 5 and cells[4] == "params changed":
            rules.add(cells[2])
    return rules


COMPUTE_RULES = {"plant_validation", "optimum", "offline_design", "seed_offline_design",
                 "q_init", "seed_q_init", "online", "seed_online"}
# What each stage declares it reads (its CONFIG_SECTIONS): the rules whose params change.
READERS = {
    "seed": {"plant_validation", "optimum", "offline_design", "q_init", "online"},
    "verification": {"plant_validation", "optimum", "offline_design", "seed_offline_design",
                     "online", "seed_online"},
    "envelope": {"offline_design", "seed_offline_design", "q_init", "seed_q_init", "online",
                 "seed_online"},
}


@pytest.mark.parametrize("section, change", [
    ("seed", lambda data: data.update(seed=21)),     # in neither seed set
    ("verification", lambda data: data["verification"].update(mach=[7.2, 8.0, 8.7])),
    ("envelope", lambda data: data["envelope"].update(mach=[7.2, 8.7])),
])
def test_a_changed_section_reruns_exactly_the_rules_that_read_it(touched_clone, section, change):
    """The config's seed, verification points and envelope: each change reruns the rules
    whose stages read that section (by the params their stages declare), the seeds'
    instances included, and no other rule by itself (what reruns downstream of them
    reruns because its inputs do). The seed is the main run's: an instance's own seed
    comes from its wildcard."""
    path = touched_clone / "config" / "config.yaml"
    original = path.read_text()
    assert params_changed(touched_clone) == set()
    data = yaml.safe_load(original)
    change(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    try:
        assert params_changed(touched_clone) == READERS[section]
        compute = {rule for rule in planned(touched_clone, "all") if rule in COMPUTE_RULES}
        # the plant validation reads the seed and the verification points; every design
        # waits for it, so those two rerun the whole chain; the envelope only its readers
        assert compute == (READERS["envelope"] if section == "envelope" else COMPUTE_RULES)
    finally:
        path.write_text(original)
    assert planned(touched_clone, "all") == {}


def test_reading_the_workflow_writes_nothing(bare_clone):
    """Dry runs of every target, a lint and a summary leave the tree as it was: no
    config, result or other file is written while the workflow is parsed."""
    def tree():
        return subprocess.run(["git", "-C", str(bare_clone), "status", "--porcelain",
                               "--ignored", "--untracked-files=all"], capture_output=True,
                              text=True, check=True).stdout.splitlines()
    before = {line for line in tree() if ".snakemake/" not in line}
    for args in (["all", "baselines", "sweep", "--dry-run"], ["--summary"], ["--lint"]):
        subprocess.run(["snakemake", *args], cwd=bare_clone, capture_output=True,
                       env={**os.environ, "PYTHONPATH": str(bare_clone / "src")})
    after = {line for line in tree() if ".snakemake/" not in line}
    assert after - before == set()
