# Helpers of the per-seed and sweep rules (seeds.smk, sweeps.smk): the seed and factor
# lists, where each instance writes, and each instance's config. Functions live here,
# apart from the rules, as `snakemake --lint` asks.

import copy


def factor_label(factor):
    """A recombination factor as it appears in paths: 1.0 -> '1', 1.6 -> '1.6'."""
    return f"{float(factor):g}"


MAIN_SEED = int(config["seed"])
MAIN_FACTOR = factor_label(config["actual_plant"]["recombination_factor"])
# The main run's seed is always one of the seeds: its statistics report it.
SEEDS = sorted({int(s) for s in config.get("seeds", [MAIN_SEED])} | {MAIN_SEED})
SEEDS_DIR = "results/seeds"
SWEEP_DIR = "results/sweeps"


wildcard_constraints:
    seed=r"\d+",
    factor=r"\d+(\.\d+)?",


def instance_config(seed, factor):
    """The experiment's config with the seed and the actual plant's model error replaced:
    what an instance's stages read (the main config file with instance_overrides)."""
    data = copy.deepcopy(config)
    data["seed"] = int(seed)
    data["actual_plant"]["recombination_factor"] = float(factor)
    return data


def instance_overrides(seed, factor):
    """The command-line options that make a stage read the experiment's config file as
    instance (seed, factor): no config file per instance is written, so nothing is
    written while the workflow is read and an edit of the config reaches every instance
    in the same invocation."""
    return (f"--set seed={int(seed)} "
            f"--set actual_plant.recombination_factor={float(factor)!r}")


def instance_sections(rule, seed, factor):
    """The config sections `rule` tracks as params, taken from the instance's config.

    The main rules list their sections in `params.values`; reusing those names keeps the
    instances' rerun triggers those of the main DAG.
    """
    names = getattr(rules, rule).params.values
    data = instance_config(seed, factor)
    return {name: data[name] for name in names}


def inherited_input(rule, **replace):
    """The main rule's named inputs (its code, the validation gate) with ``replace`` in.

    An input list given in `use rule ... with` replaces the whole list (params are merged
    by name instead); restating the main rule's inputs keeps its code inputs, so an edit
    of a stage reruns its instances as it reruns the main one.
    """
    return {**dict(getattr(rules, rule).input.items()), **replace}


def seed_root(seed):
    """Where a seed's chain writes at the experiment's model error: the main rules'
    results for the config's seed, results/seeds/seed{seed} for the others."""
    return "results" if int(seed) == MAIN_SEED else f"{SEEDS_DIR}/seed{seed}"


def seed_design(seed):
    return f"{seed_root(seed)}/offline/design.npz"


def seed_q_networks(seed):
    return f"{seed_root(seed)}/offline/q_networks.npz"


def seed_run_dir(seed, case):
    return f"{seed_root(seed)}/online/{case}"


def run_dir(seed, factor, case):
    """The directory of one on-line run: a seed's run at the experiment's model error,
    a sweep's own run at another."""
    if factor_label(factor) == MAIN_FACTOR:
        return seed_run_dir(seed, case)
    return f"{SWEEP_DIR}/seed{seed}_beta{factor_label(factor)}/online/{case}"


def run_arguments(runs):
    """`--run SEED FACTOR CASE DIR` for every on-line run (seed, factor, case)."""
    return " ".join(f"--run {s} {f} {c} {run_dir(s, f, c)}" for s, f, c in runs)
