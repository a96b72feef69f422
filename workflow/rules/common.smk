# Helpers shared by the rules files.
from pathlib import Path

import yaml

try:
    from mhd_repro.cases import CASE_KEYS, CASES, NEW_STEP, STEPS, method_label, step_of
    from mhd_repro.code_inputs import code_inputs, declared_sections
    from mhd_repro.config import from_mapping, override, section_overrides
except ImportError as err:
    raise ImportError(f"{err}: install the package first, pip install -e .") from None

# The schema (Snakefile) checks each value; the package adds the checks across keys,
# e.g. the groups must divide into the sections.
from_mapping(config)


# The stages read the config file themselves (`--config`), so the config Snakemake sees
# must be exactly that file: `--configfile other.yaml` works, `--config key=value` would
# silently not reach the stages and is refused.
CONFIG_FILE = (workflow.overwrite_configfiles or ["config/config.yaml"])[-1]
if yaml.safe_load(Path(CONFIG_FILE).read_text()) != config:
    raise ValueError(
        f"the stages read {CONFIG_FILE}: put changes in a config file and pass it with "
        "--configfile, not with --config key=value"
    )


def code(entry):
    """Source files the stage module `entry` (e.g. "validation", "plots.online") runs, as
    code inputs: it and the package modules it imports, transitively, with the packages'
    __init__.py (so __init__.py and numerics.py for every rule), read statically from src/.

    Snakemake tracks only a rule's command text; the code inputs make an edit of the
    plant rerun the plant's descendants and nothing else.
    """
    return code_inputs(entry, src="src")


def output_options(wildcards, output):
    """`--output NAME=PATH` for each of the rule's named outputs: the stage writes where
    the rule says (its OUTPUTS name the same files), not where a convention puts them."""
    return " ".join(f"--output {name}={path}" for name, path in output.items())


def sections(entry, data=None, cases=None):
    """The config sections stage module `entry` declares it reads (its CONFIG_SECTIONS,
    read statically like the code inputs), as a params mapping: a changed value there
    reruns the rule. tests/test_config_sections.py runs every stage and fails if one reads
    a section it does not declare.

    ``data``: the config they are taken from (an instance's, instances.smk; the
    experiment's by default). ``cases``: the on-line cases whose entries of `online.cases`
    the stage reads (a case's run reads its own alone; the baselines read none); the
    tracked `online` section then holds those entries only, so that an edit of one case's
    entry reruns that case's runs and what reads them, not the other cases'
    (tests/test_dry_run.py checks the plan). None: the whole section.
    """
    data = config if data is None else data
    values = {name: data[name] for name in declared_sections(entry, src="src")}
    if cases is not None and "online" in values:
        online = dict(values["online"])
        online["cases"] = {case: online["cases"][case] for case in cases}
        values["online"] = online
    return values
