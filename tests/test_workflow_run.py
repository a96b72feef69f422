"""The fresh-run helper: it runs on the working tree as it is (an uncommitted edit is what
it tests), and a kept run (``MHD_REPRO_FRESH_RUN``) is reused only for the working tree it
ran, so ``--force-regen`` cannot pin other code's results. Snakemake itself is replaced
by a stub here; the copy is real."""

import subprocess

import pytest

import workflow_run


def _stub_snakemake(monkeypatch):
    """Record the directories snakemake would run in instead of running it."""
    runs, real = [], subprocess.run

    def run(args, **kwargs):
        if args[0] == "git":
            return real(args, **kwargs)
        assert args[0] == "snakemake", args          # nothing else may run for real
        runs.append(kwargs["cwd"])
        return subprocess.CompletedProcess(args, 0)
    monkeypatch.setattr(workflow_run.subprocess, "run", run)
    return runs


def test_a_kept_run_is_reused_only_for_its_working_tree(tmp_path, monkeypatch):
    runs = _stub_snakemake(monkeypatch)
    root = tmp_path / "repo"
    head = workflow_run.working_tree(workflow_run.REPO)
    first = workflow_run._run_workflow(root)
    marker = root / ".git" / "fresh_run_seconds"
    assert runs == [root] and workflow_run.working_tree(root) == head
    assert marker.read_text() == f"{head} {first.seconds:.1f}"
    # the same commit: reused, nothing recomputed
    marker.write_text(f"{head} 123.4")
    assert workflow_run._run_workflow(root).seconds == 123.4 and runs == [root]
    # another commit's run, or a marker from before commits were recorded: a fresh clone
    for stale in (f"{'0' * 40} 123.4", "123.4"):
        marker.write_text(stale)
        (root / "left_over").write_text("from the old run")
        again = workflow_run._run_workflow(root)
        assert runs[-1] == root and not (root / "left_over").exists()
        assert marker.read_text() == f"{head} {again.seconds:.1f}"
    assert len(runs) == 3


def test_the_copy_is_the_working_tree_with_its_edits(tmp_path):
    """An uncommitted edit and a new file are in the copy, committed there, so that its
    git status is clean before a run; ignored files stay out."""
    repo = tmp_path / "repo"
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    (repo / ".gitignore").write_text("*.pt\n")
    (repo / "a.txt").write_text("committed\n")
    subprocess.run(["git", "-C", str(repo), "add", "-A"], check=True)
    subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t",
                    "commit", "-qm", "one"], check=True)
    (repo / "a.txt").write_text("edited, not committed\n")
    (repo / "new.txt").write_text("new\n")
    (repo / "net.pt").write_text("ignored\n")
    copy = tmp_path / "copy"
    workflow_run.snapshot(repo, copy)
    assert (copy / "a.txt").read_text() == "edited, not committed\n"
    assert (copy / "new.txt").read_text() == "new\n"
    assert not (copy / "net.pt").exists()
    status = subprocess.run(["git", "-C", str(copy), "status", "--porcelain"],
                            capture_output=True, text=True, check=True).stdout
    assert status == ""


def test_a_failed_fresh_run_is_not_retried_in_the_session(tmp_path_factory, monkeypatch):
    """A run that times out fails every test that needs it at once, with its reason,
    instead of starting another run of minutes for the next test."""
    calls = []

    def timeout(root):
        calls.append(root)
        raise subprocess.TimeoutExpired(["snakemake"], workflow_run.TIMEOUT)
    monkeypatch.setattr(workflow_run, "_run_workflow", timeout)
    monkeypatch.setattr(workflow_run, "_RUN", None)
    monkeypatch.setattr(workflow_run, "_FAILED", None)
    monkeypatch.setattr(workflow_run, "_BACKGROUND", None)
    monkeypatch.delenv(workflow_run.REUSE, raising=False)
    with pytest.raises(subprocess.TimeoutExpired):
        workflow_run.fresh_run(tmp_path_factory)
    with pytest.raises(pytest.fail.Exception, match="failed earlier: .*timed out"):
        workflow_run.fresh_run(tmp_path_factory)
    assert len(calls) == 1
