"""Which rules an edit of a module or of one config entry reruns, by dry runs of ``all
baselines sweep`` in one temporary copy of the working tree whose every output is marked
up to date (conftest.py's ``touched_clone``: the committed results and figures as they
are, placeholders for what is not committed, all recorded by ``snakemake --touch``). A dry
run of the pristine copy has nothing to do; then, one module at a time, a comment line is
appended (Snakemake sees code inputs by their checksum, so it must be a real edit), the
dry run lists the rules it would run, and the file is put back as it was (content and
mtime). A config entry is edited the same way (its rules track it as params).

What each edit may rerun follows from the code inputs (``code_inputs.py``): a rule
reruns when its stage module imports the edited one, transitively, and so does every
rule downstream of it. A failure names the rules that should not rerun and, for those
whose own code inputs hold the edited module, the import chain that pulls it in.

The copy's own ``src`` goes first on PYTHONPATH, so the Snakefile reads its code inputs.
"""

from __future__ import annotations

import os
import re
import shutil
from collections import deque
from pathlib import Path

import pytest
import workflow_run
from conftest import flown_seeds

from mhd_repro.code_inputs import PACKAGE, imported_names, module_file

REPO = Path(__file__).resolve().parents[1]
TARGETS = ("all", "baselines", "sweep")
AGGREGATES = {"all", "baselines", "sweep"}
"""Rules that only collect targets; left out of the job lists."""

UPSTREAM = {"plant_validation", "optimum", "sweep_optimum", "offline_design",
            "seed_offline_design", "q_init", "seed_q_init"}
"""The stages before the on-line learning, with their seeds' and the sweep's instances."""
ONLINE = {"online", "seed_online", "sweep_online"}
BEFORE_ONLINE = UPSTREAM | {"figure_plant_validation", "figure_offline_design"}
"""Rules no on-line code can feed: the stages up to the off-line design and their figures."""
SWEEP_ONLY = {"sweep_tables", "sweep_figures"}

pytestmark = pytest.mark.skipif(shutil.which("git") is None or shutil.which("snakemake") is None,
                                reason="needs git and snakemake")


snakemake = workflow_run.snakemake


def planned(root: Path) -> dict[str, int]:
    """Jobs a dry run of ``TARGETS`` would run: rule -> count (aggregates left out)."""
    return workflow_run.planned(root, *TARGETS, aggregates=tuple(AGGREGATES))


def rule_entries(root: Path) -> dict[str, str]:
    """Rule -> the stage module of its code inputs (``code("...")`` in its block), the
    ``use rule A as B`` instances with A's, read from workflow/rules/*.smk."""
    entries: dict[str, str] = {}
    aliases: dict[str, str] = {}
    for smk in sorted((root / "workflow" / "rules").glob("*.smk")):
        rule = None
        for line in smk.read_text().splitlines():
            if match := re.match(r"rule (\w+):", line):
                rule = match[1]
            elif match := re.match(r"use rule (\w+) as (\w+)", line):
                aliases[match[2]], rule = match[1], None
            elif rule and (match := re.search(r'\bcode\("([\w.]+)"\)', line)):
                entries[rule] = match[1]
    entries.update({new: entries[old] for new, old in aliases.items() if old in entries})
    return entries


def import_chain(root: Path, entry: str, target: str) -> list[str] | None:
    """The shortest chain of package imports from ``entry`` (e.g. "analysis.seeds") to
    ``target`` (e.g. "analysis.sweeps"), both names and the steps between; None if
    ``entry`` does not import it (as ``code_inputs.import_closure`` reads the imports)."""
    src = root / "src"
    start, goal = f"{PACKAGE}.{entry}", f"{PACKAGE}.{target}"
    previous: dict[str, str | None] = {start: None}
    todo = deque([start])
    while todo:
        module = todo.popleft()
        if module == goal:
            chain = []
            while module is not None:
                chain.append(module.removeprefix(PACKAGE + "."))
                module = previous[module]
            return chain[::-1]
        for name in sorted(imported_names(module, module_file(module, src))):
            if name not in previous and module_file(name, src) is not None:
                previous[name] = module
                todo.append(name)
    return None


def explain(root: Path, module: str, jobs: dict[str, int], unexpected: set[str]) -> str:
    """The failure message: the unexpected rules, why each reruns, and the whole plan."""
    target = module.removesuffix(".py").replace("/", ".")
    entries = rule_entries(root)
    lines = [f"editing {module} reruns {', '.join(sorted(unexpected))}:"]
    for rule in sorted(unexpected):
        chain = import_chain(root, entries[rule], target) if rule in entries else None
        why = (f"its code {entries[rule]} imports it: {' -> '.join(chain)}" if chain
               else "downstream of a rule that reruns")
        lines.append(f"  {rule} (x{jobs[rule]}): {why}")
    lines.append(f"all planned jobs: {dict(sorted(jobs.items()))}")
    return "\n".join(lines)


def planned_after_edit(root: Path, path: Path, edit) -> dict[str, int]:
    """The jobs a dry run plans with ``path``'s bytes replaced by ``edit(bytes)``; the file
    is then restored, content and mtime, so the copy is pristine again."""
    original, stat = path.read_bytes(), path.stat()
    path.write_bytes(edit(original))
    try:
        return planned(root)
    finally:
        path.write_bytes(original)
        os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns))


def rerun_by_edit(root: Path, module: str) -> dict[str, int]:
    """The jobs a dry run plans after a comment line is appended to src/mhd_repro/module."""
    return planned_after_edit(root, root / "src" / PACKAGE / module,
                              lambda text: text + b"\n# edited\n")


def test_editing_the_flight_reruns_only_online_and_later_rules(touched_clone):
    """online/flight.py is on-line code: nothing before the on-line learning reruns (the
    baselines, which fly Case 1's flight, may)."""
    module = "online/flight.py"
    jobs = rerun_by_edit(touched_clone, module)
    assert not BEFORE_ONLINE & set(jobs), explain(touched_clone, module, jobs,
                                                  BEFORE_ONLINE & set(jobs))
    assert ONLINE <= set(jobs), f"editing {module} must rerun {ONLINE}: {jobs}"


def test_editing_the_sweep_tables_reruns_only_the_sweep_outputs(touched_clone):
    """analysis/sweeps.py is the sweep tables' code: nothing of ``all`` or ``baselines``."""
    module = "analysis/sweeps.py"
    jobs = rerun_by_edit(touched_clone, module)
    assert set(jobs) <= SWEEP_ONLY, explain(touched_clone, module, jobs,
                                            set(jobs) - SWEEP_ONLY)
    assert "sweep_tables" in jobs, f"editing {module} must rerun sweep_tables: {jobs}"


def test_editing_a_case_reruns_the_online_rules_and_no_baseline(touched_clone):
    """online/sequential.py is Case 2's: the baselines fly Case 1's flight without it."""
    module = "online/sequential.py"
    jobs = rerun_by_edit(touched_clone, module)
    assert "baseline" not in jobs, explain(touched_clone, module, jobs, {"baseline"})
    assert ONLINE <= set(jobs), f"editing {module} must rerun {ONLINE}: {jobs}"
    assert not BEFORE_ONLINE & set(jobs), explain(touched_clone, module, jobs,
                                                  BEFORE_ONLINE & set(jobs))


def test_editing_table_one_reruns_only_the_tables(touched_clone):
    """analysis/tables.py is Table I's (and the results table's) code alone."""
    module = "analysis/tables.py"
    jobs = rerun_by_edit(touched_clone, module)
    assert set(jobs) <= {"tables"}, explain(touched_clone, module, jobs,
                                            set(jobs) - {"tables"})
    assert "tables" in jobs, f"editing {module} must rerun tables: {jobs}"


def rerun_by_config_edit(root: Path, old: str, new: str) -> dict[str, int]:
    """The jobs a dry run plans after ``old`` (once in config/config.yaml) is replaced by
    ``new`` (the rules track config entries as params)."""
    path = root / "config" / "config.yaml"
    assert path.read_text().count(old) == 1, f"{old!r} is not once in the config"
    return planned_after_edit(root, path,
                              lambda text: text.replace(old.encode(), new.encode()))


def test_editing_one_cases_entry_reruns_that_cases_runs_and_their_readers(touched_clone):
    """Case 1's ``step_limit`` is read by Case 1's runs alone (each case's stage reads its
    own entry of ``online.cases``; common.smk's ``sections``): the edit plans Case 1's run
    of every seed, with the paper's step and with each of ours (the band, the trust
    region), and the tables and figures that
    read them; no run of Cases 2 and 3, no baseline, nothing before the on-line learning."""
    import yaml

    raw = yaml.safe_load((touched_clone / "config" / "config.yaml").read_text())
    seeds = len(flown_seeds(raw))
    main_factor = raw["actual_plant"]["recombination_factor"]
    sweep = len(raw["sweep"]["seeds"]) * len(set(raw["sweep"]["recombination_factors"])
                                             - {main_factor})
    jobs = rerun_by_config_edit(touched_clone, "      step_limit: 0.2 ",
                                "      step_limit: 0.25 ")
    runs = {rule: jobs.get(rule, 0)
            for rule in ("online", "seed_online", "band_online", "sweep_online")}
    assert runs == {"online": 1, "seed_online": seeds - 1, "band_online": 2 * seeds,
                    "sweep_online": sweep}, jobs
    assert "baseline" not in jobs, jobs
    assert not BEFORE_ONLINE & set(jobs), jobs
    readers = {"seed_statistics", "claims", "figure_learning_curves", "baseline_table",
               "improvement_step_table"}
    assert readers <= set(jobs), jobs
