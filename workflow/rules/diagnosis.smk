# Improvement diagnosis (`snakemake diagnosis`, outside `all` like `baselines`): every
# case on every seed of `seeds` flown again as its stage flies it (the same bits), with
# what each policy improvement does at the 9 verification points recorded: the change of
# log alpha, the Q network's error, its predicted and the actual change of the cost-to-go
# (online/diagnosis.py). Then the table (analysis/diagnosis.py) and the figure
# (plots/diagnosis.py).

include: "diagnosis_common.smk"


rule diagnose:
    message:
        "Diagnosis, seed {wildcards.seed}, {wildcards.case} case: what each improvement "
        "does at the 9 points"
    input:
        code=code("online.diagnosis"),
        design=lambda wildcards: seed_design(wildcards.seed),
        q_networks=lambda wildcards: seed_q_networks(wildcards.seed),
    output:
        improvements=diagnosis_file("{seed}", "{case}"),
    params:
        config_file=CONFIG_FILE,
        outputs=output_options,
        overrides=lambda wildcards: instance_overrides(wildcards.seed),
        values=lambda wildcards: instance_sections("online.diagnosis", wildcards.seed,
                                                   cases=[wildcards.case]),
    resources:
        cpus_per_task=1, mem_mb=1500, runtime=20,   # measured: 10-40 s, as the case's own run
    log:
        "logs/diagnosis/seed{seed}/{case}.log",
    benchmark:
        "benchmarks/diagnosis/seed{seed}/{case}.tsv"
    shell:
        "NUMBA_NUM_THREADS=1 python -m mhd_repro diagnose {wildcards.case} "
        "--config {params.config_file} {params.overrides} --design {input.design} "
        "--q-networks {input.q_networks} {params.outputs} > {log} 2>&1"


rule diagnosis_table:
    message:
        "Improvement diagnosis table over {params.seeds} seeds and the three cases"
    input:
        code=code("analysis.diagnosis"),
        files=[diagnosis_file(s, c) for s in DEVELOPMENT_SEEDS for c in CASE_KEYS],
    output:
        csv=report("results/tables/improvement_diagnosis.csv",
                   caption="../report/improvement_diagnosis_table.rst",
                   category="Improvement diagnosis", subcategory="Tables"),
        markdown="results/tables/improvement_diagnosis.md",
    params:
        seeds=len(DEVELOPMENT_SEEDS),
        outputs=output_options,
    localrule: True
    log:
        "logs/diagnosis/table.log",
    shell:
        "python -m mhd_repro diagnosis-table {input.files} {params.outputs} > {log} 2>&1"


rule figure_diagnosis:
    message:
        "Figure: what each improvement does at the 9 points, over {params.seeds} seeds"
    input:
        code=code("plots.diagnosis"),
        files=rules.diagnosis_table.input.files,
    output:
        report("figures/improvement_diagnosis.png", caption="../report/improvement_diagnosis.rst",
               category="Improvement diagnosis", subcategory="Figures"),
    params:
        seeds=len(DEVELOPMENT_SEEDS),
        exploration=lookup(dpath="exploration", within=config),
    localrule: True
    log:
        "logs/figures/improvement_diagnosis.log",
    shell:
        "python -m mhd_repro plot-diagnosis {input.files} --exploration {params.exploration} "
        "--out {output} > {log} 2>&1"


rule diagnosis:
    input:
        rules.diagnosis_table.output,
        rules.figure_diagnosis.output,
    localrule: True
