# mhd-repro: the DAG of the reproduction, stage by stage (plant <- off-line design <-
# on-line learning <- figures). Run `snakemake -c2 all`; the package must be installed
# editable (`pip install -e .`), because the rules run `python -m mhd_repro` and track
# src/ as code inputs.
#
# The HTML report (one self-contained file: every figure and table of every target, with
# its caption from workflow/report/), from the results as they are, committed or rerun; it
# runs no job and needs no trained network (the README shows it; tests/test_report.py):
#   snakemake --report report.html all baselines model_errors diagnosis sweep
from snakemake.utils import min_version, validate

min_version("9.20")

configfile: "config/config.yaml"


validate(config, "workflow/schemas/config.schema.yaml")


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/plant.smk"
include: "workflow/rules/offline.smk"
include: "workflow/rules/online.smk"
include: "workflow/rules/figures.smk"
include: "workflow/rules/seeds.smk"
include: "workflow/rules/sweeps.smk"
include: "workflow/rules/baselines.smk"
include: "workflow/rules/model_errors.smk"
include: "workflow/rules/diagnosis.smk"


# Cheap rules run on the submit host under a cluster profile; figure rules join later.
localrules:
    all,


rule all:
    input:
        rules.plant_validation.output.metrics,
        rules.optimum.output.metrics,
        rules.q_init.output.metrics,
        expand(rules.online.output.metrics, case=CASE_KEYS),
        FIGURES,
        TABLES,
        rules.seed_statistics.output,
        rules.figure_learning_curves.output,
        rules.claims.output,
