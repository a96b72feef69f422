"""The fresh-run helper's reuse (``MHD_REPRO_FRESH_RUN``): a kept run is reused only at the
commit it ran, so ``--force-regen`` cannot pin an older commit's results. Snakemake itself
is replaced by a stub here; the clone is real."""

import subprocess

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


def test_a_kept_run_is_reused_only_at_its_commit(tmp_path, monkeypatch):
    runs = _stub_snakemake(monkeypatch)
    root = tmp_path / "repo"
    head = workflow_run.head_commit(workflow_run.REPO)
    first = workflow_run._run_workflow(root)
    marker = root / ".fresh_run_seconds"
    assert runs == [root] and workflow_run.head_commit(root) == head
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
