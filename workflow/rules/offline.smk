# Stage 2: the off-line design on the nominal model, and its yardstick: the true
# optimum of the 100 beam currents at the 9 points of Eq. 20 on both plants.


rule optimum:
    message:
        "True optimum: 100 beam currents per pass by L-BFGS-B with adjoint gradients, "
        "9 points x 2 plants, re-checked with solve_ivp"
    input:
        code=code("optimum", "gradient", "plant", "reference", "atmosphere", "config",
                  "constants"),
    output:
        metrics="results/offline/optimum.json",
        currents="results/offline/optimum_currents.csv",
    params:
        config_file=CONFIG_FILE,
        out_dir=lambda wildcards, output: Path(output.metrics).parent,
        seed=lookup(dpath="seed", within=config),
        values=sections(*PLANT_SECTIONS, "verification"),
    threads: 2
    log:
        "logs/offline/optimum.log",
    benchmark:
        "benchmarks/offline/optimum.tsv"
    shell:
        "NUMBA_NUM_THREADS={threads} python -m mhd_repro optimum "
        "--config {params.config_file} --out-dir {params.out_dir} > {log} 2>&1"
