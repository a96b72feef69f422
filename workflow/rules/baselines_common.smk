# Helpers of the baseline rules (workflow/rules/baselines.smk): the methods, where each
# run writes, and the run list of the table and the figure.

BASELINE_METHODS = ["model_based", "spsa"]      # src/mhd_repro/baselines/stage.py
BASELINES_DIR = "results/baselines"
# The cases flown with our improvement steps as runs of their own, beside the paper's
# (src/mhd_repro/cases.py, STEPS): the experiment's config with the config's `new_step`
# values (the band) or `adaptive_step` values (the trust region) replaced in its `online`
# section (the improvement rule, optionally the schedules).
NEW_STEP_METHODS = list(NEW_STEP)
STEP_ITEMS = {
    "band": section_overrides(
        "online", config.get("new_step", {"improvement": {"rule": "exploration_band"}})),
    "trust": section_overrides(
        "online", config.get("adaptive_step", {"improvement": {"rule": "trust_region"}})),
}
"""A new step's suffix -> the override items of its runs (an instance's ``extra``,
instances.smk)."""
BAND_RUNS = [(s, MAIN_FACTOR, m) for s in SEEDS for m in NEW_STEP_METHODS]
BASELINE_RUNS = (SEED_RUNS + BAND_RUNS
                 + [(s, MAIN_FACTOR, m) for s in SEEDS for m in BASELINE_METHODS])
"""Cases 1-3 with either step and the baselines over the seeds: (seed, factor, method)."""
IMPROVEMENT_STEP_RUNS = (SEED_RUNS + BAND_RUNS
                         + [(s, MAIN_FACTOR, "model_based") for s in SEEDS])
"""The improvement-step table's runs: each case with either step, the model-based
redesign as the yardstick."""


def baseline_run_dir(seed, method):
    if method in BASELINE_METHODS or method in NEW_STEP_METHODS:
        return f"{BASELINES_DIR}/seed{seed}/{method}"
    return seed_run_dir(seed, method)


def method_items(method):
    """The override items a method's runs add to their seed's instance: the new step's
    for a case flown with it (``simultaneous_band``, ``sequential_trust``, ...), none
    otherwise."""
    return STEP_ITEMS[step_of(method)] if method in NEW_STEP_METHODS else []


# A `new_step` or `adaptive_step` that names a key `online` lacks, or gives a bad value,
# fails here, once, with the key named, before any job runs.
for _items in STEP_ITEMS.values():
    from_mapping(instance_config(MAIN_SEED, extra=_items))


def baseline_run_arguments(runs=BASELINE_RUNS):
    """`--run SEED FACTOR METHOD DIR` for every run of ``runs`` (the baselines table's by
    default)."""
    return " ".join(f"--run {s} {f} {m} {baseline_run_dir(s, m)}" for s, f, m in runs)
