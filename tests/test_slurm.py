"""The cluster path, for real: a small sweep through ``profiles/slurm`` on a SLURM cluster.

Every compute job of the sweep is submitted with sbatch by snakemake-executor-plugin-slurm
and must finish there; the localrules (instance configs, tables, figures) run here. Needs
a SLURM controller that answers with an idle node and the executor plugin (pip extra
``cluster``). ``.ci/slurm-setup`` (root, Debian) installs and starts a single-node cluster
on localhost; where no cluster answers, the test skips and says why.

The local cluster has no accounts and no accounting database, so the test passes
``--slurm-no-account`` and, if accounting is off, ``--slurm-status-command squeue``;
on a real cluster neither is needed (see docs/cluster.md).
"""

from __future__ import annotations

import re
import shutil
import subprocess

import pandas as pd
import pytest

from test_sweeps import planned, snakemake, tiny_config, workflow_copy, write_config

SEEDS, FACTORS = [0, 1], [1.6, 2.0]
"""The small sweep: two seeds at the experiment's model error and at one other (the
plant validation, 2 optima, 2 designs and Q inits, 12 on-line runs: 19 SLURM jobs)."""
LOCAL_RULES = {"sweep", "sweep_config", "seed_config", "sweep_tables", "sweep_figures"}
SETUP_HINT = "run .ci/slurm-setup as root to start a single-node SLURM on this host"


def _run(*command: str) -> subprocess.CompletedProcess:
    return subprocess.run(command, capture_output=True, text=True, timeout=30)


def cluster_or_skip() -> list[str]:
    """Skip unless a SLURM cluster takes jobs here; the extra snakemake flags it needs."""
    pytest.importorskip("snakemake_executor_plugin_slurm",
                        reason="no snakemake-executor-plugin-slurm: pip install -e '.[cluster]'")
    if shutil.which("sbatch") is None or shutil.which("sinfo") is None:
        pytest.skip(f"no SLURM client (sbatch, sinfo) on this host: {SETUP_HINT}")
    try:
        state = _run("sinfo", "--noheader", "-o", "%t")
    except subprocess.TimeoutExpired:
        pytest.skip(f"sinfo did not answer in 30 s: {SETUP_HINT}")
    if state.returncode != 0:
        pytest.skip(f"no SLURM controller answers ({state.stderr.strip()}): {SETUP_HINT}")
    if not re.search(r"^(idle|mix)", state.stdout, flags=re.M):
        pytest.skip(f"no idle SLURM node (states: {' '.join(state.stdout.split())})")
    flags = ["--slurm-no-account"]
    config = _run("scontrol", "show", "config").stdout
    if re.search(r"AccountingStorageType\s*=\s*accounting_storage/none", config):
        flags += ["--slurm-status-command", "squeue"]
    return flags


def test_a_small_sweep_runs_to_completion_through_the_slurm_profile(tmp_path):
    flags = cluster_or_skip()
    root = workflow_copy(tmp_path / "repo")
    config = write_config(root, tiny_config(SEEDS, FACTORS), "tiny.yaml")
    profile = ["--workflow-profile", "profiles/slurm", "--configfile", config]
    expected = planned(root, "sweep", *profile)
    compute = {rule: n for rule, n in expected.items() if rule not in LOCAL_RULES}
    assert compute["online"] + compute["seed_online"] + compute["sweep_online"] \
        == 3 * len(SEEDS) * len(FACTORS)

    done = snakemake(root, "sweep", *profile, *flags, "--slurm-keep-successful-logs",
                     "--slurm-init-seconds-before-status-checks", "1",
                     "--seconds-between-status-checks", "2", timeout=1200)

    # Every compute job went through sbatch and finished there, one SLURM job each.
    log = done.stdout + done.stderr
    slurm_ids = re.findall(r"submitted with SLURM jobid (\d+)", log)
    assert len(slurm_ids) == sum(compute.values()), log[-3000:]
    kept = list((root / ".snakemake" / "slurm_logs").rglob("*.log"))
    assert len(kept) == len(slurm_ids)
    assert all("Finished jobid" in path.read_text() for path in kept)
    states = _run("squeue", "--states=all", "--noheader", "-o", "%i %T",
                  "--jobs", ",".join(slurm_ids)).stdout.split("\n")
    listed = dict(line.split() for line in states if line.strip())
    assert set(listed.values()) <= {"COMPLETED"}, listed      # as long as SLURM lists them

    # The localrules made the sweep's tables and figures from the cluster's results.
    runs = pd.read_csv(root / "results" / "sweeps" / "runs.csv")
    assert len(runs) == 3 * len(SEEDS) * len(FACTORS)
    assert sorted(set(runs["seed"])) == SEEDS
    assert runs["after_exit_mach"].between(1.05, 8.8).all()
    summary = (root / "results" / "sweeps" / "summary.md").read_text()
    assert summary.count("| Case") == 3 * len(FACTORS)
    figures = root / "figures" / "sweeps"
    assert len(list(figures.glob("*.png"))) == 5
    assert planned(root, "sweep", *profile) == {}        # complete: nothing left to do
