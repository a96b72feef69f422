# Helpers of the baseline rules (workflow/rules/baselines.smk): the methods, where each
# run writes, and the run list of the table and the figure.

BASELINE_METHODS = ["model_based", "spsa"]      # src/mhd_repro/baselines/stage.py
BASELINES_DIR = "results/baselines"
# What a baseline run reads of the config (baselines/stage.py's CONFIG_SECTIONS).
BASELINE_SECTIONS = declared_sections("baselines.stage", src="src")
BASELINE_RUNS = SEED_RUNS + [(s, MAIN_FACTOR, m) for s in SEEDS for m in BASELINE_METHODS]
"""Cases 1-3 and the baselines over the seeds: (seed, factor label, method)."""


def baseline_run_dir(seed, method):
    if method in BASELINE_METHODS:
        return f"{BASELINES_DIR}/seed{seed}/{method}"
    return seed_run_dir(seed, method)


def baseline_run_arguments():
    return " ".join(f"--run {s} {f} {m} {baseline_run_dir(s, m)}" for s, f, m in BASELINE_RUNS)
