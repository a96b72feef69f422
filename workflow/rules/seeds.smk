# Stage 4b: the config's `seeds`, each the whole chain (off-line design, Q init, the three
# cases) at the experiment's model error, and their statistics: the results table over
# seeds with the 95% prediction interval of one run, and the learning curves.
#
# The config's `seed` is the main run (Figs. 4-9): its chain is the main rules' output
# (results/offline, results/online), never computed twice. Every other seed runs the main
# rules' commands (`use rule ... with:`) on a derived config file, the experiment's config
# with `seed` replaced, under results/seeds/seed{seed}/. The sweep (sweeps.smk) takes
# its runs at the experiment's model error from here.

include: "instances.smk"


# Existing instance configs are brought up to date as the workflow is read; the rule
# only creates missing ones (see refresh_instance_configs for why).
refresh_instance_configs(f"{SEEDS_DIR}/configs/seed*.yaml",
                         lambda match: (match.group(1), MAIN_FACTOR))


rule seed_config:
    message:
        "Seed config: seed {wildcards.seed}, the experiment's model error"
    output:
        f"{SEEDS_DIR}/configs/seed{{seed}}.yaml",
    localrule: True
    log:
        "logs/seeds/configs/seed{seed}.log",
    run:
        write_instance_config(instance_config(wildcards.seed, MAIN_FACTOR), output[0], log[0])


# Like the sweep's, these rules track the config by params: the instance file is
# ancient(), so rewriting it (after editing the seed list) reruns nothing.
use rule offline_design as seed_offline_design with:
    message:
        "Seed {wildcards.seed}: off-line design on the nominal model"
    input:
        **inherited_input("offline_design", config=ancient(seed_config_file("{seed}"))),
    output:
        design=f"{SEEDS_DIR}/seed{{seed}}/offline/design.pt",
        metrics=f"{SEEDS_DIR}/seed{{seed}}/offline/design_metrics.json",
    params:
        config_file=lambda wildcards, input: input.config,
        values=lambda wildcards: instance_sections("offline_design", wildcards.seed,
                                                   MAIN_FACTOR),
    log:
        "logs/seeds/seed{seed}/offline_design.log",
    benchmark:
        "benchmarks/seeds/seed{seed}/offline_design.tsv"


use rule q_init as seed_q_init with:
    message:
        "Seed {wildcards.seed}: Q-network initialisation (Eq. 7)"
    input:
        **inherited_input("q_init", design=rules.seed_offline_design.output.design,
                          config=ancient(seed_config_file("{seed}"))),
    output:
        q_networks=f"{SEEDS_DIR}/seed{{seed}}/offline/q_networks.pt",
        metrics=f"{SEEDS_DIR}/seed{{seed}}/offline/qinit_metrics.json",
    params:
        config_file=lambda wildcards, input: input.config,
        values=lambda wildcards: instance_sections("q_init", wildcards.seed, MAIN_FACTOR),
    log:
        "logs/seeds/seed{seed}/q_init.log",
    benchmark:
        "benchmarks/seeds/seed{seed}/q_init.tsv"


use rule online as seed_online with:
    message:
        "Seed {wildcards.seed}: on-line Q-learning, {wildcards.case} case"
    input:
        **inherited_input("online", design=rules.seed_offline_design.output.design,
                          q_networks=rules.seed_q_init.output.q_networks,
                          config=ancient(seed_config_file("{seed}"))),
    output:
        metrics=f"{SEEDS_DIR}/seed{{seed}}/online/{{case}}/metrics.json",
        verification=f"{SEEDS_DIR}/seed{{seed}}/online/{{case}}/verification.csv",
        flight_log=f"{SEEDS_DIR}/seed{{seed}}/online/{{case}}/flight_log.csv",
        networks=f"{SEEDS_DIR}/seed{{seed}}/online/{{case}}/networks.pt",
    params:
        config_file=lambda wildcards, input: input.config,
        values=lambda wildcards: instance_sections("online", wildcards.seed, MAIN_FACTOR),
    log:
        "logs/seeds/seed{seed}/{case}.log",
    benchmark:
        "benchmarks/seeds/seed{seed}/{case}.tsv"


SEED_RUNS = [(s, MAIN_FACTOR, c) for s in SEEDS for c in CASES]
"""Every on-line run over the seeds: (seed, factor label, case)."""


rule seed_statistics:
    message:
        "Seed statistics: the results table over {params.seeds} seeds, with the 95% "
        "prediction interval of one run against the paper's values"
    input:
        code=code("seeds"),
        metrics=[f"{seed_run_dir(s, c)}/metrics.json" for s, _, c in SEED_RUNS],
    output:
        runs=f"{SEEDS_DIR}/runs.csv",
        csv=report("results/tables/seeds.csv", caption="../report/seeds_table.rst",
                   category="Tables"),
        markdown="results/tables/seeds.md",
    params:
        runs=lambda wildcards: run_arguments(SEED_RUNS),
        seeds=len(SEEDS),
        main_seed=MAIN_SEED,
        target=lookup(dpath="cost/exit_mach_target", within=config),
    localrule: True
    log:
        "logs/seeds/statistics.log",
    shell:
        "python -m mhd_repro seed-statistics {params.runs} --exit-mach-target {params.target} "
        "--main-seed {params.main_seed} --runs-out {output.runs} "
        "--out-dir $(dirname {output.csv}) > {log} 2>&1"


rule figure_learning_curves:
    message:
        "Figure: learning curves of the three cases over {params.seeds} seeds"
    input:
        code=code("plots.learning"),
        metrics=rules.seed_statistics.input.metrics,
    output:
        report("figures/learning_curves.png", caption="../report/learning_curves.rst",
               category="On-line learning", subcategory="Over seeds"),
    params:
        runs=lambda wildcards: run_arguments(SEED_RUNS),
        seeds=len(SEEDS),
        target=lookup(dpath="cost/exit_mach_target", within=config),
    localrule: True
    log:
        "logs/figures/learning_curves.log",
    shell:
        "python -m mhd_repro plot-learning {params.runs} --exit-mach-target {params.target} "
        "--out {output} > {log} 2>&1"


rule claims:
    message:
        "Claims: the paper's qualitative statements (Sec. VI) measured on the histories of "
        "{params.seeds} seeds"
    input:
        code=code("claims"),
        metrics=rules.seed_statistics.input.metrics,
        verification=[f"{seed_run_dir(s, c)}/verification.csv" for s, _, c in SEED_RUNS],
    output:
        csv=report("results/tables/claims.csv", caption="../report/claims_table.rst",
                   category="Tables"),
        markdown="results/tables/claims.md",
        per_seed=f"{SEEDS_DIR}/claims_per_seed.csv",
    params:
        runs=lambda wildcards: run_arguments(SEED_RUNS),
        seeds=len(SEEDS),
        target=lookup(dpath="cost/exit_mach_target", within=config),
    localrule: True
    log:
        "logs/seeds/claims.log",
    shell:
        "python -m mhd_repro claims {params.runs} --exit-mach-target {params.target} "
        "--out-dir $(dirname {output.csv}) --per-seed-out {output.per_seed} > {log} 2>&1"
