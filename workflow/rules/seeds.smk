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


# Each instance runs its main rule's command on the experiment's config file with the
# seed replaced on the command line (instance_overrides); like the main rules, it tracks
# the config sections its stage reads, taken from the instance's config, as params.
use rule offline_design as seed_offline_design with:
    message:
        "Seed {wildcards.seed}: off-line design on the nominal model"
    input:
        **inherited_input("offline_design"),
    output:
        design=f"{SEEDS_DIR}/seed{{seed}}/offline/design.npz",
        metrics=f"{SEEDS_DIR}/seed{{seed}}/offline/design_metrics.json",
    params:
        overrides=lambda wildcards: instance_overrides(wildcards.seed),
        values=lambda wildcards: instance_sections("design.offline", wildcards.seed),
    log:
        "logs/seeds/seed{seed}/offline_design.log",
    benchmark:
        "benchmarks/seeds/seed{seed}/offline_design.tsv"


use rule q_init as seed_q_init with:
    message:
        "Seed {wildcards.seed}: Q-network initialisation (Eq. 7)"
    input:
        **inherited_input("q_init", design=rules.seed_offline_design.output.design),
    output:
        q_networks=f"{SEEDS_DIR}/seed{{seed}}/offline/q_networks.npz",
        metrics=f"{SEEDS_DIR}/seed{{seed}}/offline/qinit_metrics.json",
    params:
        overrides=lambda wildcards: instance_overrides(wildcards.seed),
        values=lambda wildcards: instance_sections("design.qinit", wildcards.seed),
    log:
        "logs/seeds/seed{seed}/q_init.log",
    benchmark:
        "benchmarks/seeds/seed{seed}/q_init.tsv"


use rule online as seed_online with:
    message:
        "Seed {wildcards.seed}: on-line Q-learning, {wildcards.case} case"
    input:
        **inherited_input("online", design=rules.seed_offline_design.output.design,
                          q_networks=rules.seed_q_init.output.q_networks),
    output:
        metrics=f"{SEEDS_DIR}/seed{{seed}}/online/{{case}}/metrics.json",
        verification=f"{SEEDS_DIR}/seed{{seed}}/online/{{case}}/verification.csv",
        flight_log=f"{SEEDS_DIR}/seed{{seed}}/online/{{case}}/flight_log.csv",
        networks=f"{SEEDS_DIR}/seed{{seed}}/online/{{case}}/networks.npz",
    params:
        overrides=lambda wildcards: instance_overrides(wildcards.seed),
        values=lambda wildcards: instance_sections("online.stage", wildcards.seed,
                                                   cases=[wildcards.case]),
    log:
        "logs/seeds/seed{seed}/{case}.log",
    benchmark:
        "benchmarks/seeds/seed{seed}/{case}.tsv"


SEED_RUNS = [(s, MAIN_FACTOR, c) for s in SEEDS for c in CASE_KEYS]
"""Every on-line run over the seeds: (seed, factor label, case)."""


rule seed_statistics:
    message:
        "Seed statistics: the results table over {params.seeds} seeds (development and "
        "held-out), with the 95% prediction interval of one run against the paper's values"
    input:
        code=code("analysis.seeds"),
        metrics=[f"{seed_run_dir(s, c)}/metrics.json" for s, _, c in SEED_RUNS],
    output:
        runs=f"{SEEDS_DIR}/runs.csv",
        csv=report("results/tables/seeds.csv", caption="../report/seeds_table.rst",
                   category="Seeds", subcategory="Tables"),
        markdown="results/tables/seeds.md",
        paper_check_csv=report("results/tables/paper_check.csv",
                               caption="../report/paper_check_table.rst", category="Seeds",
                               subcategory="Tables"),
        paper_check_markdown="results/tables/paper_check.md",
    params:
        runs=lambda wildcards: run_arguments(SEED_RUNS),
        held_out=HELD_OUT,
        seeds=len(SEEDS),
        main_seed=MAIN_SEED,
        target=lookup(dpath="cost/exit_mach_target", within=config),
        outputs=output_options,
    localrule: True
    log:
        "logs/seeds/statistics.log",
    shell:
        "python -m mhd_repro seed-statistics {params.runs} {params.held_out} "
        "--exit-mach-target {params.target} --main-seed {params.main_seed} {params.outputs} "
        "> {log} 2>&1"


rule figure_learning_curves:
    message:
        "Figure: learning curves of the three cases over {params.seeds} seeds"
    input:
        code=code("plots.learning"),
        metrics=rules.seed_statistics.input.metrics,
    output:
        report("figures/learning_curves.png", caption="../report/learning_curves.rst",
               category="Seeds", subcategory="Figures"),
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
        code=code("analysis.claims"),
        metrics=rules.seed_statistics.input.metrics,
        verification=[f"{seed_run_dir(s, c)}/verification.csv" for s, _, c in SEED_RUNS],
    output:
        csv=report("results/tables/claims.csv", caption="../report/claims_table.rst",
                   category="Seeds", subcategory="Tables"),
        markdown="results/tables/claims.md",
        per_seed=f"{SEEDS_DIR}/claims_per_seed.csv",
    params:
        runs=lambda wildcards: run_arguments(SEED_RUNS),
        held_out=HELD_OUT,
        seeds=len(SEEDS),
        target=lookup(dpath="cost/exit_mach_target", within=config),
        outputs=output_options,
    localrule: True
    log:
        "logs/seeds/claims.log",
    shell:
        "python -m mhd_repro claims {params.runs} {params.held_out} "
        "--exit-mach-target {params.target} {params.outputs} > {log} 2>&1"
