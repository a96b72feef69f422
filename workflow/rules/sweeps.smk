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


# Existing instance configs are brought up to date as the workflow is read; the rule
# only creates missing ones (see refresh_instance_configs in instances.smk for why).
refresh_instance_configs(f"{SWEEP_DIR}/configs/seed*_beta*.yaml",
                         lambda match: (match.group(1), match.group(2)))


rule sweep_config:
    message:
        "Sweep config: seed {wildcards.seed}, recombination factor {wildcards.factor}"
    output:
        f"{SWEEP_DIR}/configs/seed{{seed}}_beta{{factor}}.yaml",
    localrule: True
    log:
        "logs/sweeps/configs/seed{seed}_beta{factor}.log",
    run:
        write_instance_config(instance_config(wildcards.seed, wildcards.factor), output[0],
                              log[0])


# The rules below track the config by params, as the main rules do: the instance file is
# ancient(), so rewriting it (e.g. after editing the sweep lists) reruns nothing.
use rule optimum as sweep_optimum with:
    message:
        "Sweep: true optimum of the 100 currents, recombination factor {wildcards.factor}"
    input:
        **inherited_input("optimum", config=ancient(instance_file(MAIN_SEED, "{factor}"))),
    output:
        metrics=f"{SWEEP_DIR}/beta{{factor}}/optimum/optimum.json",
        currents=f"{SWEEP_DIR}/beta{{factor}}/optimum/optimum_currents.csv",
    params:
        config_file=lambda wildcards, input: input.config,
        seed=MAIN_SEED,
        values=lambda wildcards: instance_sections("optimum", MAIN_SEED, wildcards.factor),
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
                          config=ancient(instance_file("{seed}", "{factor}"))),
    output:
        metrics=f"{SWEEP_DIR}/seed{{seed}}_beta{{factor}}/online/{{case}}/metrics.json",
        verification=f"{SWEEP_DIR}/seed{{seed}}_beta{{factor}}/online/{{case}}/verification.csv",
        flight_log=f"{SWEEP_DIR}/seed{{seed}}_beta{{factor}}/online/{{case}}/flight_log.csv",
        networks=f"{SWEEP_DIR}/seed{{seed}}_beta{{factor}}/online/{{case}}/networks.pt",
    params:
        config_file=lambda wildcards, input: input.config,
        values=lambda wildcards: instance_sections("online", wildcards.seed, wildcards.factor),
    log:
        "logs/sweeps/seed{seed}_beta{factor}/{case}.log",
    benchmark:
        "benchmarks/sweeps/seed{seed}_beta{factor}/{case}.tsv"


rule sweep_tables:
    message:
        "Sweep tables: exit Mach, cost and gap closed per case and model error, over seeds"
    input:
        code=code("sweeps"),
        metrics=[f"{run_dir(s, f, c)}/metrics.json" for s, f, c in SWEEP_RUNS],
    output:
        runs=f"{SWEEP_DIR}/runs.csv",
        summary=f"{SWEEP_DIR}/summary.csv",
        markdown=f"{SWEEP_DIR}/summary.md",
    params:
        runs=lambda wildcards: run_arguments(SWEEP_RUNS),
        target=lookup(dpath="cost/exit_mach_target", within=config),
        main_factor=MAIN_FACTOR,
    localrule: True
    log:
        "logs/sweeps/tables.log",
    shell:
        "python -m mhd_repro sweep-tables {params.runs} --exit-mach-target {params.target} "
        "--main-factor {params.main_factor} --out-dir $(dirname {output.summary}) "
        "> {log} 2>&1"


rule sweep_figures:
    message:
        "Sweep figures: exit Mach against seed and model error; Figs. 4, 6, 8 with a band "
        "over seeds"
    input:
        code=code("plots.sweeps"),
        metrics=rules.sweep_tables.input.metrics,
        verification=[f"{run_dir(s, f, c)}/verification.csv" for s, f, c in SWEEP_RUNS],
    output:
        seeds="figures/sweeps/exit_mach_seeds.png",
        model_error="figures/sweeps/exit_mach_model_error.png",
        bands=expand("figures/sweeps/q_band_{case}.png", case=CASES),
    params:
        runs=lambda wildcards: run_arguments(SWEEP_RUNS),
        main_factor=MAIN_FACTOR,
        target=lookup(dpath="cost/exit_mach_target", within=config),
    localrule: True
    log:
        "logs/sweeps/figures.log",
    shell:
        "python -m mhd_repro plot-sweeps {params.runs} --main-factor {params.main_factor} "
        "--exit-mach-target {params.target} --out-dir $(dirname {output.seeds}) > {log} 2>&1"


rule sweep:
    input:
        rules.sweep_tables.output,
        rules.sweep_figures.output,
    localrule: True
