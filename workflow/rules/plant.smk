# Stage 1: the plant. The batched RK4 plant against the solve_ivp reference over the
# flight envelope (spec: exit Mach within 1e-4). It saves its figure's data; the figure
# itself is drawn by figure_plant_validation (figures.smk).


rule plant_validation:
    message:
        "Plant validation: batched RK4 plant vs. solve_ivp reference over the envelope"
    input:
        code=code("physics.validation"),
    output:
        metrics="results/plant/validation.json",
        figure_data="results/plant/validation_figure.json",
    params:
        config_file=CONFIG_FILE,
        values=sections("physics.validation"),
    threads: 2    # numba's threads, and as many processes for the solve_ivp reference passes
    priority: 1   # at the head of the DAG, alone: the designs wait for it, the optimum does not
    resources:
        cpus_per_task=2, mem_mb=1000, runtime=10,
    log:
        "logs/plant/validation.log",
    benchmark:
        "benchmarks/plant/validation.tsv"
    shell:
        "NUMBA_NUM_THREADS={threads} python -m mhd_repro validate --config {params.config_file} "
        "--json-out {output.metrics} --figure-data {output.figure_data} > {log} 2>&1"
