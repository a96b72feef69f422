"""One fresh end-to-end run of the workflow per test session, shared by the regression
and paper tests: a clean ``git clone`` of this repository, then ``snakemake -c2 all
baselines --forceall`` there on the shipped config (about 14 minutes on 2 cores: ten
seeds' chains, then the baselines on their designs).

``--forceall`` because the clone carries the committed ``results/``: without it Snakemake
would find them up to date and compute nothing. The clone's ``src`` goes first on
PYTHONPATH, so the run uses the committed code even where another checkout is installed.

Set ``MHD_REPRO_FRESH_RUN=/some/dir`` to keep the run there and reuse it in later sessions
(for working on the tests themselves); CI leaves it unset and always computes afresh. The
kept run records the commit it ran; a later commit clones and computes afresh, so that
``--force-regen`` never pins the results of older code.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
REUSE = "MHD_REPRO_FRESH_RUN"
TIMEOUT = 30 * 60
"""s; the run itself takes about 14 minutes on 2 cores."""


@dataclass(frozen=True)
class FreshRun:
    """A finished run of ``snakemake -c2 all baselines`` in a clean clone."""

    root: Path
    """The clone; its ``results/`` are freshly computed."""
    seconds: float
    """Wall time of the snakemake run."""

    def read(self, path: str) -> str:
        """A freshly computed file, e.g. ``results/online/sequential/metrics.json``."""
        return (self.root / path).read_text()

    def committed(self, path: str) -> str | None:
        """The version of ``path`` committed in the repository (None if not committed)."""
        done = subprocess.run(["git", "-C", str(self.root), "show", f"HEAD:{path}"],
                              capture_output=True, text=True)
        return done.stdout if done.returncode == 0 else None

    def json(self, path: str) -> dict:
        return json.loads(self.read(path))


_RUN: FreshRun | None = None


def head_commit(repo: Path) -> str:
    """The commit checked out in ``repo``."""
    return subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()


def _run_workflow(root: Path) -> FreshRun:
    marker = root / ".fresh_run_seconds"
    commit = head_commit(REPO)
    if marker.exists():
        ran, _, seconds = marker.read_text().partition(" ")
        if ran == commit:
            return FreshRun(root, float(seconds))
    if root.exists():                  # another commit's run, or one that did not finish
        shutil.rmtree(root)
    subprocess.run(["git", "clone", "-q", str(REPO), str(root)], check=True)
    env = {**os.environ, "PYTHONPATH": str(root / "src")}
    log = root.parent / "fresh_run.log"
    start = time.perf_counter()
    with log.open("w") as out:
        done = subprocess.run(["snakemake", "-c2", "all", "baselines", "--forceall"],
                              cwd=root, env=env,
                              stdout=out, stderr=subprocess.STDOUT, timeout=TIMEOUT)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        pytest.fail(f"snakemake -c2 all baselines failed in the fresh clone {root}; last lines of "
                    f"{log}:\n" + "\n".join(log.read_text().splitlines()[-40:]))
    marker.write_text(f"{head_commit(root)} {seconds:.1f}")
    return FreshRun(root, seconds)


def fresh_run(tmp_path_factory: pytest.TempPathFactory) -> FreshRun:
    """The session's fresh run (computed on the first call, then reused)."""
    global _RUN
    if _RUN is None:
        keep = os.environ.get(REUSE)
        base = Path(keep) if keep else tmp_path_factory.mktemp("fresh_run")
        base.mkdir(parents=True, exist_ok=True)
        _RUN = _run_workflow(base / "repo")
    return _RUN
