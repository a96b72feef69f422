"""No workflow stage imports torch: the networks are numba kernels (``design/mlp.py``), and
torch, whose float64 maths follow the CPU (docs/bit-reproducibility.md), is left to
SAC (Stable-Baselines3) and to the tests' oracles (``torch_reference.py``).

Every sub-command of ``mhd_repro.cli`` but ``EXEMPT`` runs ``--help`` through
``cli.main`` (which imports its stage module to add the stage's arguments), then imports
the stage module itself, in one fresh process, one stage after the other, with a hook on
``sys.meta_path`` that refuses torch and records the package's import lines that asked for
it: a stage that imports torch, directly or through a module it imports, fails to load and
is named with those lines, and so is every later stage that imports the same module (a
module whose import failed is imported afresh). After each stage, torch must not be in
``sys.modules`` either.
"""

import json
import os
import subprocess
import sys

import pytest

from mhd_repro import cli

import tiny_chain

EXEMPT = {
    "sac": "SAC is Stable-Baselines3's, on torch (an optional baseline)",
    "bench": "times the kernels against their torch formulation (torch_reference.py)",
}
"""Sub-commands that may import torch, and why."""

CHILD = r"""
import contextlib, importlib, io, json, sys, traceback

class RefuseTorch:
    "Refuses to import torch; records the package's frames that asked for it."
    stack = None

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] != "torch":
            return None
        frames = traceback.extract_stack()[:-1]
        self.stack = self.stack or [f"{f.filename.rsplit('src/', 1)[-1]}:{f.lineno}: {f.line}"
                                    for f in frames if "/src/mhd_repro/" in f.filename
                                    and not f.filename.endswith("/mhd_repro/cli.py")]
        raise ModuleNotFoundError("torch is refused here (tests/test_imports.py)", name=name)

hook = RefuseTorch()
sys.meta_path.insert(0, hook)
from mhd_repro import cli

result = []
for command in json.loads(sys.argv[1]):
    hook.stack, error = None, None
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            code = cli.main([command, "--help"])
    except SystemExit as exit:
        code = exit.code
    except Exception as err:
        code = f"{type(err).__name__}: {err}"
    try:
        importlib.import_module(cli.COMMANDS[command][0])
    except Exception as err:
        error = f"{type(err).__name__}: {err}"
    result.append({"command": command, "help_exit": code, "error": error, "via": hook.stack,
                   "loaded": "torch" in sys.modules})
print(json.dumps(result))
"""


def run_stages(commands: list[str]) -> list[dict]:
    """``--help`` and the import of each stage in one fresh process: one record each."""
    env = {**os.environ, "PYTHONPATH": str(tiny_chain.ROOT / "src")}
    done = subprocess.run([sys.executable, "-c", CHILD, json.dumps(commands)],
                          cwd=tiny_chain.ROOT, env=env, capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.splitlines()[-1])


def test_the_exempt_commands_exist():
    assert set(EXEMPT) <= set(cli.COMMANDS)


def test_no_stage_imports_torch():
    commands = [c for c in cli.COMMANDS if c not in EXEMPT]
    records = run_stages(commands)
    assert [r["command"] for r in records] == commands
    torch = [f"{r['command']} ({cli.COMMANDS[r['command']][0]}) imports torch:\n    "
             + "\n    ".join(r["via"] or ["(no import line of the package: a library's)"])
             for r in records if r["via"] or r["loaded"]]
    if torch:
        pytest.fail("stages that import torch:\n" + "\n".join(torch), pytrace=False)
    broken = [f"{r['command']}: --help exit {r['help_exit']}, import {r['error']}"
              for r in records if r["help_exit"] != 0 or r["error"]]
    if broken:
        pytest.fail("stages that do not load:\n" + "\n".join(broken), pytrace=False)
