# Helpers of the baseline rules (workflow/rules/baselines.smk): the methods, where each
# run writes, and the run list of the table and the figure.

BASELINE_METHODS = ["model_based", "spsa"]      # src/mhd_repro/baselines/stage.py
BASELINES_DIR = "results/baselines"
# What a baseline run reads of the config: the plant, the flight and its verification,
# the off-line perturbation it flies its models with, and its own section.
BASELINE_SECTIONS = (*PLANT_SECTIONS, "seed", "envelope", "exploration", "offline", "online",
                     "verification", "baselines")
BASELINE_RUNS = SEED_RUNS + [(s, MAIN_FACTOR, m) for s in SEEDS for m in BASELINE_METHODS]
"""Cases 1-3 and the baselines over the seeds: (seed, factor label, method)."""


def baseline_run_dir(seed, method):
    if method in BASELINE_METHODS:
        return f"{BASELINES_DIR}/seed{seed}/{method}"
    return seed_run_dir(seed, method)


def baseline_run_arguments():
    return " ".join(f"--run {s} {f} {m} {baseline_run_dir(s, m)}" for s, f, m in BASELINE_RUNS)
