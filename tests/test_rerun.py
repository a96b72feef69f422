"""Reruns on the fresh run of the working tree (``workflow_run.py``): every committed
result and figure comes back byte for byte (``git status`` of the copy is clean), a second
run has nothing to do, and a run killed mid-job resumes, after an unlock, to the same bits.
"""

import os
import signal
import subprocess
import time

import pytest
import workflow_run

pytestmark = pytest.mark.fresh_run

KILLED_TARGET = "results/online/bootstrapped/metrics.json"
KILLED_LOG = "logs/online/bootstrapped.log"
"""Case 3, the longest on-line job (its learning 3-5 s after its first log line): Case 1
now learns in 0.8 s, so the kill a second after its first line came after its outputs
were written, and the killed run had nothing left to resume."""


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    return workflow_run.fresh_run(tmp_path_factory)


def status(root) -> str:
    return subprocess.run(["git", "-C", str(root), "status", "--porcelain"],
                          capture_output=True, text=True, check=True).stdout


def snakemake(root, *args, **kwargs):
    env = {**os.environ, "PYTHONPATH": str(root / "src")}
    return subprocess.run(["snakemake", *args], cwd=root, env=env, capture_output=True,
                          text=True, **kwargs)


def test_a_rerun_reproduces_every_committed_file(fresh):
    """Every committed result, table and figure, rewritten by the run, is the committed
    file byte for byte, and the run leaves nothing new outside the ignored files (logs,
    benchmarks, trained networks)."""
    assert status(fresh.root) == ""


def test_a_second_run_does_nothing(fresh):
    done = snakemake(fresh.root, "-c2", "all", "baselines", "--dry-run")
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Nothing to be done" in done.stdout + done.stderr


def test_a_killed_run_resumes_to_the_committed_bits(fresh):
    """Kill snakemake and its job while Case 3 learns (as a crash or a lost node would),
    unlock, resume: the job reruns from scratch and its results are the committed ones."""
    root = fresh.root
    env = {**os.environ, "PYTHONPATH": str(root / "src")}
    log = root / KILLED_LOG
    log.unlink(missing_ok=True)
    job = subprocess.Popen(["snakemake", "-c1", "--forcerun", "online", "--", KILLED_TARGET],
                           cwd=root, env=env, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        # mid-job: the learner has started writing its log (imports done, passes flying)
        while not (log.exists() and log.stat().st_size > 0):
            assert job.poll() is None, "the run ended before it could be killed"
            assert time.monotonic() < deadline, "Case 1 never started"
            time.sleep(0.2)
        time.sleep(1.0)
        assert job.poll() is None, "the job finished before it could be killed"
    finally:
        os.killpg(job.pid, signal.SIGKILL)
        job.wait()
    assert status(root) != "", "the killed job left its outputs as they were"
    unlocked = snakemake(root, "--unlock")
    assert unlocked.returncode == 0, unlocked.stderr[-2000:]
    resumed = snakemake(root, "-c1", "--rerun-incomplete", KILLED_TARGET, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert status(root) == ""
