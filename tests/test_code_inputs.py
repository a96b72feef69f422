"""The rules' code inputs are their stage module's import closure: every rule that runs
``python -m mhd_repro <command>`` lists exactly the source files of the command's module
and of what it imports from the package, transitively (code_inputs.py), and that static
closure is what Python really loads."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import workflow_run

from mhd_repro.cli import COMMANDS
from mhd_repro.code_inputs import code_inputs, import_closure

REPO = Path(__file__).resolve().parents[1]
SRC = REPO / "src"


def rule_code_inputs() -> dict[str, tuple[str, list[str]]]:
    """Rule -> (the sub-command its shell runs, its code inputs), from the workflow."""
    pytest.importorskip("snakemake.api")
    with workflow_run.parsed_workflow(REPO) as workflow:
        found = {}
        for rule in workflow.rules:
            command = re.search(r"python -m mhd_repro ([\w-]+)", rule.shellcmd or "")
            code = rule.input.get("code") if command else None
            found[rule.name] = (command and command.group(1), code and [str(p) for p in code])
    return found


@pytest.fixture(scope="module")
def rules():
    return rule_code_inputs()


def test_every_stage_rule_lists_its_modules_import_closure(rules):
    stage_rules = {name: found for name, found in rules.items() if found[0]}
    assert len(stage_rules) >= 15
    for name, (command, code) in stage_rules.items():
        entry = COMMANDS[command][0].removeprefix("mhd_repro.")
        assert code == code_inputs(entry, src="src"), name


def test_every_rule_depends_on_the_package_init_and_numerics(rules):
    for name, (command, code) in rules.items():
        if command:
            assert {"src/mhd_repro/__init__.py", "src/mhd_repro/numerics.py"} <= set(code), name


def test_the_closure_follows_relative_and_nested_imports():
    online = import_closure("online.stage", SRC)
    # from . import bootstrapped; common -> ..design.offline -> .objectives -> ..portable
    assert {"mhd_repro.online.bootstrapped", "mhd_repro.design.offline",
            "mhd_repro.design.objectives", "mhd_repro.portable", "mhd_repro.online",
            "mhd_repro", "mhd_repro.numerics"} <= online
    assert "mhd_repro.plots" not in online
    # from ..analysis import sweeps (plots/sweeps.py) is the module, not the package
    assert "mhd_repro.analysis.sweeps" in import_closure("plots.sweeps", SRC)
    assert "mhd_repro.analysis" in import_closure("plots.sweeps", SRC)
    # compute never plots
    assert "mhd_repro.plots.plant" not in import_closure("physics.validation", SRC)


@pytest.mark.parametrize("entry", ["physics.validation", "online.stage", "plots.learning"])
def test_the_static_closure_is_what_python_loads(entry):
    script = ("import json, sys; import mhd_repro." + entry + "; print(json.dumps(sorted("
              "name for name, m in sys.modules.items() if name.split('.')[0] == 'mhd_repro' "
              "and getattr(m, '__file__', None))))")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=True, env={**os.environ, "PYTHONPATH": str(SRC)},
                          cwd=REPO)
    assert set(json.loads(done.stdout)) == import_closure(entry, SRC)
