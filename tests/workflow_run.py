"""One fresh end-to-end run of the workflow per test session, shared by the regression
and paper tests: a copy of this repository's working tree as it is (uncommitted edits
and new files included, ignored files left out; see :func:`snapshot`), then ``snakemake
-c2 all baselines --forceall`` there on the shipped config (about 6 minutes on 2 cores:
ten seeds' chains, then the baselines on their designs; 286-346 s in three rehearsals
of ``.ci/run`` on a 2-core AMD EPYC).

``--forceall`` because the copy carries the committed ``results/``: without it Snakemake
would find them up to date and compute nothing. The copy's ``src`` goes first on
PYTHONPATH, so the run uses the code under test even where another checkout is installed.
The copy is a git repository whose one commit is the working tree, so ``git status``
there after the run lists every result that the run did not reproduce byte for byte.

Set ``MHD_REPRO_FRESH_RUN=/some/dir`` to keep the run there and reuse it in later sessions
(for working on the tests themselves); CI leaves it unset and always computes afresh. The
kept run records the working tree it ran (its git tree id); any edit copies and computes
afresh, so that ``--force-regen`` never pins the results of other code.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
REUSE = "MHD_REPRO_FRESH_RUN"
TIMEOUT = 60 * 60
"""s, a guard against a hung run, not a speed check: the run took 5.5-6 minutes on a
2-core AMD EPYC with the networks as numba kernels (20-30 minutes while they were torch
modules)."""


@dataclass(frozen=True)
class FreshRun:
    """A finished run of ``snakemake -c2 all baselines`` in a copy of the working tree."""

    root: Path
    """The clone; its ``results/`` are freshly computed."""
    seconds: float
    """Wall time of the snakemake run."""

    def read(self, path: str) -> str:
        """A freshly computed file, e.g. ``results/online/sequential/metrics.json``."""
        return (self.root / path).read_text()

    def committed(self, path: str) -> str | None:
        """``path`` as the working tree under test holds it (None if it has none)."""
        done = subprocess.run(["git", "-C", str(self.root), "show", f"HEAD:{path}"],
                              capture_output=True, text=True)
        return done.stdout if done.returncode == 0 else None

    def json(self, path: str) -> dict:
        return json.loads(self.read(path))


_RUN: FreshRun | None = None
_FAILED: str | None = None
"""The first line of the session's failed fresh run, if it failed."""
_BACKGROUND: threading.Thread | None = None
"""The thread computing the session's fresh run, once :func:`start` has started it."""
_OUTCOME: dict = {}
"""What the background run ended with: ``run`` (a FreshRun) or ``error``."""


def head_commit(repo: Path) -> str:
    """The commit checked out in ``repo``."""
    return _git(repo, "rev-parse", "HEAD")


def _git(repo: Path, *args: str, env: dict | None = None) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True,
                          check=True, env=env).stdout.strip()


def tracked(repo: Path, *paths: str) -> set[str]:
    """The files git tracks under ``paths`` of ``repo``, relative to it."""
    return set(filter(None, _git(repo, "ls-files", "-z", *paths).split("\0")))


@contextmanager
def parsed_workflow(repo: Path):
    """``repo``'s Snakefile parsed by Snakemake's API (rules, their inputs and outputs),
    without a DAG or a run; usable inside the ``with``."""
    from snakemake import api as snakemake_api
    from snakemake.settings.types import (ConfigSettings, OutputSettings, ResourceSettings,
                                          StorageSettings)
    with snakemake_api.SnakemakeApi(OutputSettings()) as api:
        yield api.workflow(snakefile=repo / "Snakefile", workdir=repo,
                           resource_settings=ResourceSettings(),
                           config_settings=ConfigSettings(),
                           storage_settings=StorageSettings())._workflow


def working_tree(repo: Path) -> str:
    """The git tree id of ``repo``'s working tree as it is: tracked files with their
    uncommitted edits, and untracked files that are not ignored (written through a
    temporary index, so the repository's own index is untouched)."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "GIT_INDEX_FILE": str(Path(tmp) / "index")}
        _git(repo, "add", "-A", ".", env=env)
        return _git(repo, "write-tree", env=env)


def snapshot(repo: Path, dest: Path) -> str:
    """A repository at ``dest`` holding ``repo``'s working tree as one commit; returns its
    tree id. Its ``git status`` after a run shows exactly what the run changed."""
    tree = working_tree(repo)
    subprocess.run(["git", "clone", "-q", "--no-checkout", str(repo), str(dest)], check=True)
    # the objects of the uncommitted files are in repo's object store, not the clone's
    (dest / ".git" / "objects" / "info" / "alternates").write_text(
        str((repo / ".git" / "objects").resolve()) + "\n")
    _git(dest, "read-tree", "-u", "--reset", tree)
    _git(dest, "-c", "user.name=fresh run", "-c", "user.email=fresh@run", "commit", "-q",
         "--allow-empty", "-m", "the working tree under test")
    return tree


def snakemake(root: Path, *args: str) -> str:
    """``snakemake ARGS`` in the copy ``root``, its own ``src`` first on PYTHONPATH; its
    stdout (the output of a failure in the assertion message)."""
    env = {**os.environ, "PYTHONPATH": str(root / "src")}
    done = subprocess.run(["snakemake", *args], cwd=root, env=env, capture_output=True,
                          text=True)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return done.stdout


def planned(root: Path, *targets: str, force: bool = False,
            aggregates: tuple[str, ...] = ("all",)) -> dict[str, int]:
    """The jobs a dry run of ``targets`` would run in ``root``: rule -> count, the rules
    that only collect targets (``aggregates``) left out; {} when nothing is to be done."""
    out = snakemake(root, *targets, "--dry-run", *(["--forceall"] if force else []),
                    "--quiet", "rules")
    if "Nothing to be done" in out:
        return {}
    stats = out[out.index("Job stats:"):].split("total")[0]
    return {rule: int(n) for rule, n in re.findall(r"^(\w+)\s+(\d+)$", stats, flags=re.M)
            if rule not in aggregates}


def _run_workflow(root: Path) -> FreshRun:
    marker = root / ".git" / "fresh_run_seconds"       # out of the copy's git status
    tree = working_tree(REPO)
    if marker.exists():
        ran, _, seconds = marker.read_text().partition(" ")
        if ran == tree:
            return FreshRun(root, float(seconds))
    if root.exists():             # another tree's run, or one that did not finish
        shutil.rmtree(root)
    snapshot(REPO, root)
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
    marker.write_text(f"{tree} {seconds:.1f}")
    return FreshRun(root, seconds)


def _base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    keep = os.environ.get(REUSE)
    base = Path(keep) if keep else tmp_path_factory.mktemp("fresh_run")
    base.mkdir(parents=True, exist_ok=True)
    return base


def start(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Start the session's fresh run in a background thread (conftest.py does, when
    collection is done and a selected test is marked ``fresh_run``), so that it computes
    while the tests before the first that needs it run: those mostly keep one core busy,
    the run's two jobs take the rest. :func:`fresh_run` waits for it. A second call, or
    one after the run, does nothing."""
    global _BACKGROUND
    if _BACKGROUND is not None or _RUN is not None or _FAILED is not None:
        return
    root = _base(tmp_path_factory) / "repo"

    def work():
        try:
            _OUTCOME["run"] = _run_workflow(root)
        except BaseException as err:        # pytest.fail's too: re-raised by fresh_run
            _OUTCOME["error"] = err
    _BACKGROUND = threading.Thread(target=work, name="fresh run", daemon=True)
    _BACKGROUND.start()


def fresh_run(tmp_path_factory: pytest.TempPathFactory) -> FreshRun:
    """The session's fresh run (the background one of :func:`start` if it was started,
    else computed on the first call; then reused)."""
    global _RUN
    global _FAILED
    if _FAILED is not None:       # one attempt per session: a second would take as long
        pytest.fail(f"the session's fresh run failed earlier: {_FAILED}")
    if _RUN is None:
        try:
            if _BACKGROUND is not None:
                _BACKGROUND.join()
                if "error" in _OUTCOME:
                    raise _OUTCOME["error"]
                _RUN = _OUTCOME["run"]
            else:
                _RUN = _run_workflow(_base(tmp_path_factory) / "repo")
        except (subprocess.TimeoutExpired, pytest.fail.Exception) as err:
            _FAILED = str(err).splitlines()[0]
            raise
    return _RUN
