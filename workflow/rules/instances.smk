# Helpers of the per-seed and sweep rules (seeds.smk, sweeps.smk): the seed and factor
# lists, where each instance writes, and each instance's config. Functions live here,
# apart from the rules, as `snakemake --lint` asks.

import copy
import shlex


def factor_label(factor):
    """A recombination factor as it appears in paths: 1.0 -> '1', 1.6 -> '1.6'."""
    return f"{float(factor):g}"


MAIN_SEED = int(config["seed"])
MAIN_FACTOR = factor_label(config["actual_plant"]["recombination_factor"])
# The seeds every over-seed table reports, in two sets (analysis/seed_sets.py): the
# development seeds, on which every setting was chosen (the main run's seed is always
# one), and the held-out seeds, on which none may be.
DEVELOPMENT_SEEDS = sorted({int(s) for s in config.get("seeds", [MAIN_SEED])} | {MAIN_SEED})
HELD_OUT_SEEDS = sorted(int(s) for s in config.get("held_out_seeds", []))
if set(HELD_OUT_SEEDS) & set(DEVELOPMENT_SEEDS):
    raise ValueError(
        f"held_out_seeds {sorted(set(HELD_OUT_SEEDS) & set(DEVELOPMENT_SEEDS))} are also "
        f"development seeds (seeds, or the main run's seed {MAIN_SEED}): a held-out seed "
        "must be one no setting was chosen on")
SEEDS = DEVELOPMENT_SEEDS + HELD_OUT_SEEDS
"""Every seed whose chain `all` flies: the development seeds, then the held-out ones."""
HELD_OUT = " ".join(["--held-out", *map(str, HELD_OUT_SEEDS)]) if HELD_OUT_SEEDS else ""
"""The over-seed stages' option naming the held-out seeds of their run list."""
SEEDS_DIR = "results/seeds"
SWEEP_DIR = "results/sweeps"


wildcard_constraints:
    seed=r"\d+",
    factor=r"\d+(\.\d+)?",


# An instance of the experiment: a seed, a model error (the recombination factor) and
# optionally more `KEY=VALUE` items of config.override (the new step's `online` values,
# a model-error family's `actual_plant` ones). Its stages read the experiment's config
# file with the items set on the command line (--set): no config file per instance is
# written, so nothing is written while the workflow is read and an edit of the config
# reaches every instance in the same invocation. These four functions are the one way
# an instance is made; each rule file only says which items its instances add.
def instance_items(seed, factor=MAIN_FACTOR, extra=()):
    """The override items of instance (seed, factor) with ``extra`` after them."""
    return [f"seed={int(seed)}", f"actual_plant.recombination_factor={float(factor)!r}",
            *extra]


def instance_config(seed, factor=MAIN_FACTOR, extra=()):
    """The instance's config, as its stages read it: the experiment's with the items."""
    data = copy.deepcopy(config)
    for item in instance_items(seed, factor, extra):
        override(data, item)
    return data


def instance_overrides(seed, factor=MAIN_FACTOR, extra=()):
    """The instance's command-line options, ``--set ITEM`` each."""
    return " ".join(f"--set {shlex.quote(item)}" for item in instance_items(seed, factor, extra))


def instance_sections(entry, seed, factor=MAIN_FACTOR, extra=(), cases=None):
    """The config sections stage module ``entry`` reads (common.smk's ``sections``, with
    its ``cases``), taken from the instance's config: the instances' rerun triggers are
    those of the main DAG."""
    return sections(entry, instance_config(seed, factor, extra), cases)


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
