# Helpers of the sweep rules (workflow/rules/sweeps.smk): the sweep lists, the layout of
# results/sweeps/, and each instance's config. Functions live here, apart from the rules,
# as `snakemake --lint` asks.

import copy

# The config's `sweep:` section; an instance config (which leaves it out) sweeps itself.
SWEEP = config.get("sweep", {"seeds": [config["seed"]],
                             "recombination_factors": [config["actual_plant"]["recombination_factor"]]})
SWEEP_DIR = "results/sweeps"


def factor_label(factor):
    """A recombination factor as it appears in paths: 1.0 -> '1', 1.6 -> '1.6'."""
    return f"{float(factor):g}"


MAIN_SEED = int(config["seed"])
MAIN_FACTOR = factor_label(config["actual_plant"]["recombination_factor"])
SWEEP_SEEDS = sorted({int(s) for s in SWEEP["seeds"]})
# The seed sweep is at the experiment's own model error, so that factor is always in.
SWEEP_FACTORS = sorted({factor_label(f) for f in SWEEP["recombination_factors"]} | {MAIN_FACTOR},
                       key=float)


def instance_config(seed, factor):
    """The experiment's config with the seed and the actual plant's model error replaced.

    The sweep lists are no part of one experiment: leaving them out means that adding a
    seed changes no existing instance's config.
    """
    data = copy.deepcopy({key: value for key, value in config.items() if key != "sweep"})
    data["seed"] = int(seed)
    data["actual_plant"]["recombination_factor"] = float(factor)
    return data


def write_instance_config(data, path, log):
    """Write one instance's config file, checked by the package as a stage will read it."""
    from_mapping(data)
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))
    Path(log).write_text(f"{path}: seed {data['seed']}, recombination factor "
                         f"{data['actual_plant']['recombination_factor']}\n")


def instance_sections(rule, seed, factor):
    """The config sections `rule` tracks as params, taken from the instance's config.

    The main rules list their sections in `params.values`; reusing those names keeps the
    sweep's rerun triggers those of the main DAG.
    """
    names = getattr(rules, rule).params.values
    data = instance_config(seed, factor)
    return {name: data[name] for name in names}


def inherited_input(rule, **replace):
    """The main rule's named inputs (its code, the validation gate) with ``replace`` in.

    An input list given in `use rule ... with` replaces the whole list (params are merged
    by name instead); restating the main rule's inputs keeps its code inputs, so an edit
    of a stage reruns its sweep jobs as it reruns the main one.
    """
    return {**dict(getattr(rules, rule).input.items()), **replace}


def instance_file(seed, factor):
    return f"{SWEEP_DIR}/configs/seed{seed}_beta{factor}.yaml"


def run_dir(seed, factor, case):
    return f"{SWEEP_DIR}/seed{seed}_beta{factor}/online/{case}"


SWEEP_RUNS = [(s, f, c) for s in SWEEP_SEEDS for f in SWEEP_FACTORS for c in CASES]
"""Every on-line run of the sweep: (seed, factor label, case)."""


def run_arguments(wildcards, input):
    """`--run SEED FACTOR CASE DIR` for every on-line run, DIR holding its results."""
    return " ".join(f"--run {s} {f} {c} {run_dir(s, f, c)}" for s, f, c in SWEEP_RUNS)
