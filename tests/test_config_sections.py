"""Each stage reads only the config sections it declares (its ``CONFIG_SECTIONS``), which
are exactly what its rule tracks as params (``workflow/rules/common.smk``): a stage that
read an undeclared section would not rerun when that section changed.

Every stage runs for real on the shrunken chain (``tiny_chain.py``) with
``MHD_REPRO_SECTION_LOG`` set, so that the config records each top-level section read,
through its typed fields or ``raw``; then the figures and tables that read the config.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import tiny_chain

from mhd_repro.code_inputs import declared_sections
from mhd_repro.config import SECTION_LOG

ENTRY = {"validate": "physics.validation", "optimum": "design.optimum",
         "offline": "design.offline", "qinit": "design.qinit", "online": "online.stage",
         "baseline": "baselines.stage", "plot-online": "plots.online",
         "plot-offline": "plots.offline", "tables": "analysis.tables"}
"""Sub-command -> the stage module whose CONFIG_SECTIONS its rule tracks."""


def read_sections(log: Path) -> set[str]:
    lines = set(log.read_text().split()) if log.exists() else set()
    assert "<loaded>" in lines, f"{log}: the stage never loaded the config"
    return lines - {"<loaded>"}


@pytest.fixture(scope="module")
def sections_read(tmp_path_factory, tiny_native) -> dict[str, set[str]]:
    """Stage name -> the sections it read: every stage of the session's shrunken chain
    (conftest.py), then the figures and tables that read the config, on its results."""
    chain, logs = tiny_native
    out = tmp_path_factory.mktemp("sections")
    config = tiny_chain.write_config(out / "config.yaml")
    env = {**os.environ, "PYTHONPATH": str(tiny_chain.ROOT / "src"), "NUMBA_NUM_THREADS": "1"}
    online = chain / "online"
    extra = [
        ("plot-online", ["plot-online", "profiles", "--metrics",
                         online / "simultaneous" / "metrics.json", "--out", out / "p.png"]),
        ("plot-offline", ["plot-offline", "--design-metrics",
                          chain / "offline" / "design_metrics.json",
                          "--optimum", chain / "optimum" / "optimum.json", "--out", out / "o.png"]),
        ("tables", ["tables", *[a for case in tiny_chain.CASES
                                for a in (f"--{case}", online / case / "metrics.json")],
                    "--optimum", chain / "optimum" / "optimum.json", "--out-dir", out / "tables"]),
    ]
    for name, args in extra:
        done = subprocess.run([sys.executable, "-m", "mhd_repro", *map(str, args),
                               "--config", str(config)], cwd=tiny_chain.ROOT,
                              env={**env, SECTION_LOG: str(logs / f"{name}.txt")},
                              capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, f"{name}: {done.stderr[-3000:]}"
    return {(name, args[0]): read_sections(logs / f"{name}.txt")
            for name, args, *_ in [*tiny_chain.stages(chain), *extra]}


def test_every_stage_reads_only_the_sections_its_rule_tracks(sections_read):
    undeclared = {name: sorted(read - set(declared_sections(ENTRY[command])))
                  for (name, command), read in sections_read.items()}
    assert {name: extra for name, extra in undeclared.items() if extra} == {}


def test_every_declared_section_is_read(sections_read):
    """No stage declares more than it reads (a needless rerun on another section's edit):
    over the stages of one module (the three cases, the two baselines), each declared
    section is read by at least one."""
    read_by_entry: dict[str, set[str]] = {}
    for (name, command), read in sections_read.items():
        read_by_entry.setdefault(ENTRY[command], set()).update(read)
    unread = {entry: sorted(set(declared_sections(entry)) - read)
              for entry, read in read_by_entry.items()}
    assert {entry: names for entry, names in unread.items() if names} == {}


def test_the_recorder_sees_a_section_read_through_raw(tmp_path):
    """The check itself: a process that reads one section through ``raw`` and one through
    its typed field records exactly those two."""
    log = tmp_path / "read.txt"
    code = ("from mhd_repro.config import load_config; c = load_config(); "
            "c.raw['offline']; c.envelope")
    subprocess.run([sys.executable, "-c", code], check=True,
                   env={**os.environ, SECTION_LOG: str(log)})
    assert read_sections(log) == {"offline", "envelope"}
