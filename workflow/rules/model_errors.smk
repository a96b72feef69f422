# Model errors (`snakemake model_errors`, outside `all` like `sweep` and `baselines`):
# every method (Cases 1-3 with the paper's step and with the exploration band, the
# model-based redesign, SPSA) on each family of the config's `model_errors`, over the
# config's seeds, from the seeds' off-line designs. A family is the experiment with some
# actual_plant values replaced (physics/model_error.py); each (family, seed, method) is
# its own job, the same command as its rule of `all` or `baselines` with the family's
# values set on the command line. Reused, never recomputed: the designs and Q inits
# (seeds.smk), the optima (the main one; the sweep's at a drift's end factor) and the
# reference family's runs (those of `all` and `baselines`).

include: "model_errors_common.smk"


wildcard_constraints:
    family="|".join(NEW_FAMILIES) or "^$",


use rule online as model_error_online with:
    message:
        "Model error {wildcards.family}, seed {wildcards.seed}: on-line Q-learning, "
        "{wildcards.case} case"
    input:
        **inherited_input("online", design=lambda w: seed_design(w.seed),
                          q_networks=lambda w: seed_q_networks(w.seed),
                          optimum=lambda w: family_optimum(w.family),
                          optimum_currents=lambda w: family_optimum_currents(w.family)),
    output:
        metrics=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/{{case}}/metrics.json",
        verification=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/{{case}}/verification.csv",
        flight_log=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/{{case}}/flight_log.csv",
        networks=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/{{case}}/networks.npz",
    params:
        overrides=lambda w: instance_overrides(w.seed, extra=family_items(w.family, w.case)),
        values=lambda w: instance_sections("online.stage", w.seed,
                                           extra=family_items(w.family, w.case), cases=[w.case]),
    log:
        "logs/model_errors/{family}/seed{seed}/{case}.log",
    benchmark:
        "benchmarks/model_errors/{family}/seed{seed}/{case}.tsv"


use rule model_error_online as model_error_band with:
    message:
        "Model error {wildcards.family}, seed {wildcards.seed}: on-line Q-learning, "
        "{wildcards.case} case, with the {params.step_name}"
    output:
        metrics=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/{{case}}_{{step}}/metrics.json",
        verification=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/{{case}}_{{step}}/verification.csv",
        flight_log=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/{{case}}_{{step}}/flight_log.csv",
        networks=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/{{case}}_{{step}}/networks.npz",
    wildcard_constraints:
        step="|".join(STEPS),
    params:
        step_name=lambda w: STEPS[w.step][1],
        overrides=lambda w: instance_overrides(
            w.seed, extra=family_items(w.family, f"{w.case}_{w.step}")),
        values=lambda w: instance_sections("online.stage", w.seed,
                                           extra=family_items(w.family, f"{w.case}_{w.step}"),
                                           cases=[w.case]),
    log:
        "logs/model_errors/{family}/seed{seed}/{case}_{step}.log",
    benchmark:
        "benchmarks/model_errors/{family}/seed{seed}/{case}_{step}.tsv"


use rule baseline as model_error_baseline with:
    message:
        "Model error {wildcards.family}, seed {wildcards.seed}: baseline {wildcards.method}, "
        "{params.passes} passes"
    input:
        **inherited_input("baseline", design=lambda w: seed_design(w.seed),
                          optimum=lambda w: family_optimum(w.family),
                          optimum_currents=lambda w: family_optimum_currents(w.family)),
    output:
        metrics=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/{{method}}/metrics.json",
        flight_log=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/{{method}}/flight_log.csv",
        networks=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/{{method}}/networks.npz",
    params:
        overrides=lambda w: instance_overrides(w.seed, extra=family_items(w.family, w.method)),
        values=lambda w: instance_sections("baselines.stage", w.seed,
                                           extra=family_items(w.family, w.method),
                                           cases=[]),
    log:
        "logs/model_errors/{family}/seed{seed}/{method}.log",
    benchmark:
        "benchmarks/model_errors/{family}/seed{seed}/{method}.tsv"


# SAC from scratch on the reference family (baselines/sac.py): needs the optional extra,
# pip install -e '.[sac]'; the stage says so if it is missing.
rule model_error_sac:
    message:
        "SAC (Stable-Baselines3) from scratch, seed {wildcards.seed}: {params.passes} passes "
        "through the actual plant"
    input:
        code=code("baselines.sac"),
        design=lambda w: seed_design(w.seed),
        optimum=rules.optimum.output.metrics,
        optimum_currents=rules.optimum.output.currents,
    output:
        metrics=f"{MODEL_ERRORS_DIR}/{REFERENCE_FAMILY}/seed{{seed}}/sac/metrics.json",
        agent=f"{MODEL_ERRORS_DIR}/{REFERENCE_FAMILY}/seed{{seed}}/sac/sac.zip",
    params:
        config_file=CONFIG_FILE,
        passes=SAC["passes"],
        every=SAC["evaluate_every"],
        overrides=lambda w: instance_overrides(w.seed),
        values=lambda w: instance_sections("baselines.sac", w.seed, cases=[]),
        outputs=output_options,
    resources:
        cpus_per_task=1, mem_mb=2000, runtime=30,
    log:
        "logs/model_errors/reference/seed{seed}/sac.log",
    benchmark:
        "benchmarks/model_errors/reference/seed{seed}/sac.tsv"
    shell:
        "NUMBA_NUM_THREADS=1 python -m mhd_repro sac --config {params.config_file} "
        "{params.overrides} --design {input.design} --optimum-dir $(dirname {input.optimum}) "
        "--passes {params.passes} --evaluate-every {params.every} {params.outputs} "
        "> {log} 2>&1"


# SAC and TD3 started from the seed's off-line design on the reference family
# (baselines/warm_rl.py): the optional extra [sac], as model_error_sac. torch keeps the
# portability pins: --native-torch is 1.9-3.2x faster, but its bits follow the CPU, and
# under the pins SAC's rows from a machine without AVX-512 reproduced bit for bit on one with it.
rule model_error_warm_rl:
    message:
        "{params.label}, seed {wildcards.seed}: pre-trained on the nominal model, then "
        "{params.passes} passes through the actual plant"
    input:
        code=code("baselines.warm_rl"),
        design=lambda w: seed_design(w.seed),
        optimum=rules.optimum.output.metrics,
        optimum_currents=rules.optimum.output.currents,
    output:
        metrics=f"{MODEL_ERRORS_DIR}/{REFERENCE_FAMILY}/seed{{seed}}/warm_{{agent}}/metrics.json",
        agent=f"{MODEL_ERRORS_DIR}/{REFERENCE_FAMILY}/seed{{seed}}/warm_{{agent}}/agent.zip",
    wildcard_constraints:
        agent="sac|td3",
    params:
        label=lambda w: method_label(f"warm_{w.agent}"),
        config_file=CONFIG_FILE,
        passes=WARM_RL["passes"],
        every=WARM_RL["evaluate_every"],
        overrides=lambda w: instance_overrides(w.seed),
        values=lambda w: instance_sections("baselines.warm_rl", w.seed, cases=[]),
        outputs=output_options,
    resources:
        cpus_per_task=1, mem_mb=2000, runtime=30,
    log:
        "logs/model_errors/reference/seed{seed}/warm_{agent}.log",
    benchmark:
        "benchmarks/model_errors/reference/seed{seed}/warm_{agent}.tsv"
    shell:
        "NUMBA_NUM_THREADS=1 python -m mhd_repro warm-rl --agent {wildcards.agent} "
        "--config {params.config_file} {params.overrides} --design {input.design} "
        "--optimum-dir $(dirname {input.optimum}) --passes {params.passes} "
        "--evaluate-every {params.every} {params.outputs} > {log} 2>&1"


use rule model_error_warm_rl as model_error_warm_rl_family with:
    message:
        "Model error {wildcards.family}, seed {wildcards.seed}: {params.label}, pre-trained on "
        "the nominal model, then {params.passes} passes through the actual plant"
    input:
        code=code("baselines.warm_rl"),
        design=lambda w: seed_design(w.seed),
        optimum=lambda w: family_optimum(w.family),
        optimum_currents=lambda w: family_optimum_currents(w.family),
    output:
        metrics=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/warm_{{agent}}/metrics.json",
        agent=f"{MODEL_ERRORS_DIR}/{{family}}/seed{{seed}}/warm_{{agent}}/agent.zip",
    params:
        label=lambda w: method_label(f"warm_{w.agent}"),
        config_file=CONFIG_FILE,
        passes=WARM_RL["passes"],
        every=WARM_RL["evaluate_every"],
        overrides=lambda w: instance_overrides(
            w.seed, extra=family_items(w.family, f"warm_{w.agent}")),
        values=lambda w: instance_sections("baselines.warm_rl", w.seed,
                                           extra=family_items(w.family, f"warm_{w.agent}"),
                                           cases=[]),
        outputs=output_options,
    log:
        "logs/model_errors/{family}/seed{seed}/warm_{agent}.log",
    benchmark:
        "benchmarks/model_errors/{family}/seed{seed}/warm_{agent}.tsv"


rule model_error_table:
    message:
        "Model errors table: gap closed at 150, 300, 750 passes and exit Mach per family "
        "and method over {params.seeds} seeds"
    input:
        code=code("analysis.model_errors"),
        metrics=[f"{model_error_run_dir(s, f, m)}/metrics.json" for s, f, m in MODEL_ERROR_RUNS],
    output:
        runs=f"{MODEL_ERRORS_DIR}/runs.csv",
        csv=report("results/tables/model_errors.csv", caption="../report/model_errors_table.rst",
                   category="Model errors", subcategory="Tables"),
        markdown="results/tables/model_errors.md",
        ranking=report("results/tables/model_errors_ranking.csv",
                       caption="../report/model_errors_ranking.rst", category="Model errors",
                       subcategory="Tables"),
    params:
        runs=lambda wildcards: model_error_run_arguments(),
        held_out=HELD_OUT,
        seeds=len(SEEDS),
        target=lookup(dpath="cost/exit_mach_target", within=config),
        outputs=output_options,
    localrule: True
    log:
        "logs/model_errors/table.log",
    shell:
        "python -m mhd_repro model-error-table {params.runs} {params.held_out} "
        "--exit-mach-target {params.target} {params.outputs} > {log} 2>&1"


rule figure_model_errors:
    message:
        "Figures: the model-error map (families by methods) and each family's learning "
        "curves over {params.seeds} seeds"
    input:
        code=code("plots.model_errors"),
        metrics=rules.model_error_table.input.metrics,
    output:
        map=report("figures/model_errors.png", caption="../report/model_errors.rst",
                   category="Model errors", subcategory="Figures"),
        curves=report("figures/model_error_curves.png", caption="../report/model_error_curves.rst",
                      category="Model errors", subcategory="Figures"),
    params:
        runs=lambda wildcards: model_error_run_arguments(),
        seeds=len(SEEDS),
        target=lookup(dpath="cost/exit_mach_target", within=config),
        outputs=output_options,
    localrule: True
    log:
        "logs/figures/model_errors.log",
    shell:
        "python -m mhd_repro plot-model-errors {params.runs} "
        "--exit-mach-target {params.target} {params.outputs} > {log} 2>&1"


# SPSA on the diagnosis's family (config `spsa_diagnosis`) flown again, recorded pass by
# pass, refused unless it reproduces the family's committed runs, and flown with the
# bounded update (plots/spsa_diagnosis.py; baselines/ and analysis/spsa_diagnosis.py).
DIAGNOSED = config.get("spsa_diagnosis", {"family": "load_disturbance", "step_bound": 1.0})


rule figure_spsa_diagnosis:
    message:
        "SPSA on the {params.family} family, pass by pass, over {params.seeds} seeds: the "
        "diagnosis figure and the bounded update"
    input:
        code=code("plots.spsa_diagnosis"),
        metrics=[f"{model_error_run_dir(s, DIAGNOSED['family'], 'spsa')}/metrics.json"
                 for s in SEEDS],
        references=[f"{model_error_run_dir(s, REFERENCE_FAMILY, 'spsa')}/metrics.json"
                    for s in SEEDS],
        designs=[seed_design(s) for s in SEEDS],
        optimum=lambda w: family_optimum(DIAGNOSED["family"]),
    output:
        figure=report("figures/spsa_load_diagnosis.png", caption="../report/spsa_diagnosis.rst",
                      category="Model errors", subcategory="SPSA diagnosis"),
        gaps=f"{MODEL_ERRORS_DIR}/spsa_diagnosis/gaps.csv",
        summary=report(f"{MODEL_ERRORS_DIR}/spsa_diagnosis/gap_summary.csv",
                       caption="../report/spsa_diagnosis_gaps.rst", category="Model errors",
                       subcategory="SPSA diagnosis"),
        by_load=report(f"{MODEL_ERRORS_DIR}/spsa_diagnosis/by_load.csv",
                       caption="../report/spsa_diagnosis_by_load.rst",
                       category="Model errors", subcategory="SPSA diagnosis"),
    params:
        family=DIAGNOSED["family"],
        seeds=len(SEEDS),
        overrides=" ".join(f"--set {item}" for item in section_overrides(
            "actual_plant", FAMILIES[DIAGNOSED["family"]])),
        runs=" ".join(f"--run {s} {seed_design(s)} "
                      f"{model_error_run_dir(s, DIAGNOSED['family'], 'spsa')}/metrics.json"
                      for s in SEEDS),
        references=" ".join(f"--reference {s} "
                            f"{model_error_run_dir(s, REFERENCE_FAMILY, 'spsa')}/metrics.json"
                            for s in SEEDS),
        held_out=HELD_OUT,
        bound=DIAGNOSED["step_bound"],
        config_file=CONFIG_FILE,
        values=instance_sections("plots.spsa_diagnosis", MAIN_SEED,
                                 extra=family_items(DIAGNOSED["family"], "spsa"), cases=[]),
    log:
        "logs/model_errors/spsa_diagnosis.log",
    benchmark:
        "benchmarks/model_errors/spsa_diagnosis.tsv"
    shell:
        "NUMBA_NUM_THREADS=1 python -m mhd_repro spsa-diagnosis --config {params.config_file} "
        "{params.overrides} {params.runs} {params.references} {params.held_out} "
        "--optimum-dir $(dirname {input.optimum}) --step-bound {params.bound} "
        "--out-dir $(dirname {output.gaps}) --figure {output.figure} > {log} 2>&1"


rule model_errors:
    input:
        rules.model_error_table.output,
        rules.figure_model_errors.output,
        rules.figure_spsa_diagnosis.output,
    localrule: True
