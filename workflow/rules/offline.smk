# Stage 2: the off-line design on the nominal model, and its yardstick: the true
# optimum of the 100 beam currents at the 9 points of Eq. 20 on both plants.


rule optimum:
    message:
        "True optimum: 100 beam currents per pass by L-BFGS-B with adjoint gradients, "
        "9 points x 2 plants, re-checked with solve_ivp"
    input:
        code=code("design.optimum"),
    output:
        metrics="results/offline/optimum.json",
        currents="results/offline/optimum_currents.csv",
    params:
        config_file=CONFIG_FILE,
        overrides="",      # an instance's --set seed=... (seeds.smk, sweeps.smk)
        outputs=output_options,
        values=sections("design.optimum"),
    threads: 1    # 10.6 s on one thread, 8.3 s on two (warm): the other core goes to a design
    resources:
        cpus_per_task=1, mem_mb=1000, runtime=10,
    log:
        "logs/offline/optimum.log",
    benchmark:
        "benchmarks/offline/optimum.tsv"
    shell:
        "NUMBA_NUM_THREADS={threads} python -m mhd_repro optimum "
        "--config {params.config_file} {params.overrides} {params.outputs} "
        "> {log} 2>&1"


rule offline_design:
    message:
        "Off-line design on the nominal model: section predictors, controllers 4..1 by "
        "predictive control + DP, V* networks"
    input:
        code=code("design.offline"),
        validation=rules.plant_validation.output.metrics,
    output:
        design="results/offline/design.npz",
        metrics="results/offline/design_metrics.json",
    params:
        config_file=CONFIG_FILE,
        overrides="",      # an instance's --set seed=... (seeds.smk, sweeps.smk)
        outputs=output_options,
        values=sections("design.offline"),
    resources:
        cpus_per_task=1, mem_mb=2500, runtime=20,   # measured: 1.2 GB, 60 s
    log:
        "logs/offline/design.log",
    benchmark:
        "benchmarks/offline/design.tsv"
    shell:
        "NUMBA_NUM_THREADS=1 python -m mhd_repro offline --config {params.config_file} "
        "{params.overrides} {params.outputs} > {log} 2>&1"


rule q_init:
    message:
        "Q-network initialisation from the design (Eq. 7)"
    input:
        code=code("design.qinit"),
        design=rules.offline_design.output.design,
    output:
        q_networks="results/offline/q_networks.npz",
        metrics="results/offline/qinit_metrics.json",
    params:
        config_file=CONFIG_FILE,
        overrides="",      # an instance's --set seed=... (seeds.smk, sweeps.smk)
        outputs=output_options,
        values=sections("design.qinit"),
    resources:
        cpus_per_task=1, mem_mb=1000, runtime=10,   # measured: 0.5 GB, 11 s
    log:
        "logs/offline/qinit.log",
    benchmark:
        "benchmarks/offline/qinit.tsv"
    shell:
        "NUMBA_NUM_THREADS=1 python -m mhd_repro qinit --config {params.config_file} "
        "{params.overrides} --design {input.design} {params.outputs} > {log} 2>&1"
