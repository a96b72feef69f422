# Baselines (`snakemake baselines`, outside `all` like `sweep`): two simpler uses of Case
# 1's 750 passes through the actual plant, per seed of `seeds`, against Cases 1-3 of the
# same seeds (seeds.smk): a model-based redesign (the off-line DP design redone on section
# models refitted on-line) and a model-free policy search (SPSA). Each flies Case 1's
# flight from the seed's off-line design. Beside them, Cases 1-3 flown with the new
# improvement step (the exploration band, online/common.py) from the same designs. The
# tables and figures compare them all by the gap to the optimum closed against the
# passes flown.

include: "baselines_common.smk"

wildcard_constraints:
    method="|".join(BASELINE_METHODS),


rule baseline:
    message:
        "Baseline {wildcards.method}, seed {wildcards.seed}: Case 1's flight, "
        "{params.passes} passes through the actual plant"
    input:
        code=code("baselines.stage"),
        design=lambda wildcards: seed_design(wildcards.seed),
        optimum=rules.optimum.output.metrics,
        optimum_currents=rules.optimum.output.currents,
    output:
        metrics=f"{BASELINES_DIR}/seed{{seed}}/{{method}}/metrics.json",
        flight_log=f"{BASELINES_DIR}/seed{{seed}}/{{method}}/flight_log.csv",
        networks=f"{BASELINES_DIR}/seed{{seed}}/{{method}}/networks.npz",
    params:
        passes=lookup(dpath="baselines/passes", within=config),
        config_file=CONFIG_FILE,
        outputs=output_options,
        overrides=lambda wildcards: instance_overrides(wildcards.seed),
        values=lambda wildcards: instance_sections("baselines.stage", wildcards.seed,
                                                   cases=[]),
    resources:
        cpus_per_task=1, mem_mb=1500, runtime=10,   # measured: 3 s (spsa), 13 s (model_based)
    log:
        "logs/baselines/seed{seed}/{method}.log",
    benchmark:
        "benchmarks/baselines/seed{seed}/{method}.tsv"
    shell:
        "NUMBA_NUM_THREADS=1 python -m mhd_repro baseline {wildcards.method} "
        "--config {params.config_file} {params.overrides} --design {input.design} "
        "--optimum-dir $(dirname {input.optimum}) {params.outputs} "
        "> {log} 2>&1"




# The three cases with our improvement steps (online/common.py, Learner.improve; the
# trust region's online/trust_region.py): the on-line rule's command on the seed's design
# and Q init, the step's rule set on the command line (STEP_ITEMS).
use rule online as band_online with:
    message:
        "Seed {wildcards.seed}: on-line Q-learning, {wildcards.case} case, with the "
        "{params.step_name}"
    input:
        **inherited_input("online", design=lambda wildcards: seed_design(wildcards.seed),
                          q_networks=lambda wildcards: seed_q_networks(wildcards.seed)),
    output:
        metrics=f"{BASELINES_DIR}/seed{{seed}}/{{case}}_{{step}}/metrics.json",
        verification=f"{BASELINES_DIR}/seed{{seed}}/{{case}}_{{step}}/verification.csv",
        flight_log=f"{BASELINES_DIR}/seed{{seed}}/{{case}}_{{step}}/flight_log.csv",
        networks=f"{BASELINES_DIR}/seed{{seed}}/{{case}}_{{step}}/networks.npz",
    wildcard_constraints:
        step="|".join(STEPS),
    params:
        step_name=lambda wildcards: STEPS[wildcards.step][1],
        overrides=lambda wildcards: instance_overrides(wildcards.seed,
                                                       extra=STEP_ITEMS[wildcards.step]),
        values=lambda wildcards: instance_sections("online.stage", wildcards.seed,
                                                   extra=STEP_ITEMS[wildcards.step],
                                                   cases=[wildcards.case]),
    log:
        "logs/baselines/seed{seed}/{case}_{step}.log",
    benchmark:
        "benchmarks/baselines/seed{seed}/{case}_{step}.tsv"


rule baseline_table:
    message:
        "Baselines table: gap closed at 150, 300, 750 passes and exit Mach, Cases 1-3 and "
        "the baselines over {params.seeds} seeds"
    input:
        code=code("analysis.baselines"),
        metrics=[f"{baseline_run_dir(s, m)}/metrics.json" for s, _, m in BASELINE_RUNS],
    output:
        runs=f"{BASELINES_DIR}/runs.csv",
        csv=report("results/tables/baselines.csv", caption="../report/baselines_table.rst",
                   category="Baselines", subcategory="Tables"),
        markdown="results/tables/baselines.md",
        ranking=report("results/tables/baselines_ranking.csv",
                       caption="../report/baselines_ranking.rst", category="Baselines",
                       subcategory="Tables"),
    params:
        runs=lambda wildcards: baseline_run_arguments(),
        held_out=HELD_OUT,
        seeds=len(SEEDS),
        target=lookup(dpath="cost/exit_mach_target", within=config),
        outputs=output_options,
    localrule: True
    log:
        "logs/baselines/table.log",
    shell:
        "python -m mhd_repro baseline-table {params.runs} {params.held_out} "
        "--exit-mach-target {params.target} {params.outputs} > {log} 2>&1"


rule figure_baselines:
    message:
        "Figure: 9-point cost against passes, Cases 1-3 and the baselines over "
        "{params.seeds} seeds"
    input:
        code=code("plots.baselines"),
        metrics=rules.baseline_table.input.metrics,
    output:
        report("figures/baselines.png", caption="../report/baselines.rst",
               category="Baselines", subcategory="Figures"),
    params:
        runs=lambda wildcards: baseline_run_arguments(),
        seeds=len(SEEDS),
        target=lookup(dpath="cost/exit_mach_target", within=config),
    localrule: True
    log:
        "logs/figures/baselines.log",
    shell:
        "python -m mhd_repro plot-baselines {params.runs} --exit-mach-target {params.target} "
        "--out {output} > {log} 2>&1"


rule improvement_step_table:
    message:
        "Improvement step: each case with the paper's step and with the exploration band, "
        "over {params.seeds} seeds"
    input:
        code=code("analysis.improvement_step"),
        metrics=[f"{baseline_run_dir(s, m)}/metrics.json" for s, _, m in IMPROVEMENT_STEP_RUNS],
    output:
        runs=f"{BASELINES_DIR}/improvement_step_runs.csv",
        csv=report("results/tables/improvement_step.csv",
                   caption="../report/improvement_step_table.rst",
                   category="Improvement step", subcategory="Tables"),
        markdown="results/tables/improvement_step.md",
    params:
        runs=lambda wildcards: baseline_run_arguments(IMPROVEMENT_STEP_RUNS),
        held_out=HELD_OUT,
        seeds=len(SEEDS),
        target=lookup(dpath="cost/exit_mach_target", within=config),
        outputs=output_options,
    localrule: True
    log:
        "logs/baselines/improvement_step_table.log",
    shell:
        "python -m mhd_repro improvement-step-table {params.runs} {params.held_out} "
        "--exit-mach-target {params.target} {params.outputs} > {log} 2>&1"


rule figure_improvement_step:
    message:
        "Figure: 9-point cost against passes, each case with either improvement step, over "
        "{params.seeds} seeds"
    input:
        code=code("plots.improvement_step"),
        metrics=rules.improvement_step_table.input.metrics,
    output:
        report("figures/improvement_step.png", caption="../report/improvement_step.rst",
               category="Improvement step", subcategory="Figures"),
    params:
        runs=lambda wildcards: baseline_run_arguments(IMPROVEMENT_STEP_RUNS),
        seeds=len(SEEDS),
        target=lookup(dpath="cost/exit_mach_target", within=config),
    localrule: True
    log:
        "logs/figures/improvement_step.log",
    shell:
        "python -m mhd_repro plot-improvement-step {params.runs} "
        "--exit-mach-target {params.target} --out {output} > {log} 2>&1"


rule baselines:
    input:
        rules.baseline_table.output,
        rules.figure_baselines.output,
        rules.improvement_step_table.output,
        rules.figure_improvement_step.output,
    localrule: True
