# Helpers of the sweep rules (workflow/rules/sweeps.smk): the sweep lists and each
# instance's config file. The shared instance helpers are in instances.smk.

# The config's `sweep:` section; an instance config (which leaves it out) sweeps itself.
SWEEP = config.get("sweep", {"seeds": [config["seed"]],
                             "recombination_factors": [config["actual_plant"]["recombination_factor"]]})
SWEEP_SEEDS = sorted({int(s) for s in SWEEP["seeds"]})
# The seed sweep is at the experiment's own model error, so that factor is always in.
SWEEP_FACTORS = sorted({factor_label(f) for f in SWEEP["recombination_factors"]} | {MAIN_FACTOR},
                       key=float)


def sweep_optimum(factor):
    """The actual plant's optimum at a model error: the main one at the experiment's."""
    if factor_label(factor) == MAIN_FACTOR:
        return "results/offline/optimum.json"
    return f"{SWEEP_DIR}/beta{factor_label(factor)}/optimum/optimum.json"


def sweep_optimum_currents(factor):
    """The optimum's 100 currents per point, beside sweep_optimum(factor)."""
    return sweep_optimum(factor).replace("optimum.json", "optimum_currents.csv")


SWEEP_RUNS = [(s, f, c) for s in SWEEP_SEEDS for f in SWEEP_FACTORS for c in CASE_KEYS]
"""Every on-line run of the sweep: (seed, factor label, case); those at the experiment's
model error are the seeds' runs of `all` (seeds.smk)."""
