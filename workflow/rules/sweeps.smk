# Sweeps (`snakemake sweep`): the three cases of Sec. V over seeds x model errors
# (actual_plant.recombination_factor), each (seed, factor, case) its own job, so that the
# same DAG runs on 2 cores (profiles/default) or fans out on a cluster (profiles/slurm).
#
# The stages read their config file, not Snakemake's `config`, so every instance gets a
# derived config file: the experiment's config with `seed` and
# `actual_plant.recombination_factor` replaced. The sweep rules are the main rules
# (`use rule ... with:`), so they run the very commands of `all`, only with that file and
# under results/sweeps/. What each stage depends on decides what is shared, and nothing
# is computed twice:
#   off-line design, Q init: nominal model only -> one per seed, the seed's of `all`
#                            (seeds.smk; the main rules' for the config's seed);
#   true optimum:            the plant, not the learning -> one per factor (main seed),
#                            the main one at the experiment's factor;
#   on-line learning:        one per (seed, factor, case); at the experiment's factor
#                            the seed's runs of `all`.
# Nothing here writes where `all` writes, and no main rule's inputs or params change, so
# the default results are untouched.

include: "sweep_common.smk"


# Each instance runs its main rule's command on the experiment's config file with the
# seed and the model error replaced on the command line (instance_overrides), and tracks
# the config sections its stage reads, taken from the instance's config, as params.
use rule optimum as sweep_optimum with:
    message:
        "Sweep: true optimum of the 100 currents, recombination factor {wildcards.factor}"
    input:
        **inherited_input("optimum"),
    output:
        metrics=f"{SWEEP_DIR}/beta{{factor}}/optimum/optimum.json",
        currents=f"{SWEEP_DIR}/beta{{factor}}/optimum/optimum_currents.csv",
    params:
        overrides=lambda wildcards: instance_overrides(MAIN_SEED, wildcards.factor),
        values=lambda wildcards: instance_sections("design.optimum", MAIN_SEED, wildcards.factor),
    log:
        "logs/sweeps/beta{factor}/optimum.log",
    benchmark:
        "benchmarks/sweeps/beta{factor}/optimum.tsv"


use rule online as sweep_online with:
    message:
        "Sweep: on-line Q-learning, {wildcards.case} case, seed {wildcards.seed}, "
        "recombination factor {wildcards.factor}"
    input:
        **inherited_input("online", design=lambda w: seed_design(w.seed),
                          q_networks=lambda w: seed_q_networks(w.seed),
                          optimum=lambda w: sweep_optimum(w.factor),
                          optimum_currents=lambda w: sweep_optimum_currents(w.factor)),
    output:
        metrics=f"{SWEEP_DIR}/seed{{seed}}_beta{{factor}}/online/{{case}}/metrics.json",
        verification=f"{SWEEP_DIR}/seed{{seed}}_beta{{factor}}/online/{{case}}/verification.csv",
        flight_log=f"{SWEEP_DIR}/seed{{seed}}_beta{{factor}}/online/{{case}}/flight_log.csv",
        networks=f"{SWEEP_DIR}/seed{{seed}}_beta{{factor}}/online/{{case}}/networks.npz",
    params:
        overrides=lambda wildcards: instance_overrides(wildcards.seed, wildcards.factor),
        values=lambda wildcards: instance_sections("online.stage", wildcards.seed,
                                                   wildcards.factor, cases=[wildcards.case]),
    log:
        "logs/sweeps/seed{seed}_beta{factor}/{case}.log",
    benchmark:
        "benchmarks/sweeps/seed{seed}_beta{factor}/{case}.tsv"


rule sweep_tables:
    message:
        "Sweep tables: exit Mach, cost and gap closed per case and model error, over seeds"
    input:
        code=code("analysis.sweeps"),
        metrics=[f"{run_dir(s, f, c)}/metrics.json" for s, f, c in SWEEP_RUNS],
    output:
        runs=f"{SWEEP_DIR}/runs.csv",
        summary=report(f"{SWEEP_DIR}/summary.csv", caption="../report/sweep_table.rst",
                       category="Sweeps", subcategory="Tables"),
        markdown=f"{SWEEP_DIR}/summary.md",
    params:
        runs=lambda wildcards: run_arguments(SWEEP_RUNS),
        target=lookup(dpath="cost/exit_mach_target", within=config),
        main_factor=MAIN_FACTOR,
        outputs=output_options,
    localrule: True
    log:
        "logs/sweeps/tables.log",
    shell:
        "python -m mhd_repro sweep-tables {params.runs} --exit-mach-target {params.target} "
        "--main-factor {params.main_factor} {params.outputs} > {log} 2>&1"


rule sweep_figures:
    message:
        "Sweep figures: exit Mach against seed and model error; Figs. 4, 6, 8 with a band "
        "over seeds"
    input:
        code=code("plots.sweeps"),
        metrics=rules.sweep_tables.input.metrics,
        verification=[f"{run_dir(s, f, c)}/verification.csv" for s, f, c in SWEEP_RUNS],
    output:
        seeds=report("figures/sweeps/exit_mach_seeds.png",
                     caption="../report/sweep_exit_mach_seeds.rst", category="Sweeps",
                     subcategory="Exit Mach"),
        model_error=report("figures/sweeps/exit_mach_model_error.png",
                           caption="../report/sweep_exit_mach_model_error.rst",
                           category="Sweeps", subcategory="Exit Mach"),
        **{f"q_band_{case}": report(f"figures/sweeps/q_band_{case}.png",
                                    caption="../report/sweep_q_band.rst", category="Sweeps",
                                    subcategory="Average Q over seeds (Figs. 4, 6, 8)")
           for case in CASE_KEYS},
    params:
        runs=lambda wildcards: run_arguments(SWEEP_RUNS),
        main_factor=MAIN_FACTOR,
        target=lookup(dpath="cost/exit_mach_target", within=config),
        outputs=output_options,
    localrule: True
    log:
        "logs/sweeps/figures.log",
    shell:
        "python -m mhd_repro plot-sweeps {params.runs} --main-factor {params.main_factor} "
        "--exit-mach-target {params.target} {params.outputs} > {log} 2>&1"


rule sweep:
    input:
        rules.sweep_tables.output,
        rules.sweep_figures.output,
    localrule: True
