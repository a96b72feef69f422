# Stage 4: on-line policy-iteration Q-learning on the actual plant, one rule instance per
# update algorithm (Sec. V): simultaneous (Case 1), sequential (Case 2), bootstrapped
# (Case 3). The three run in parallel under -c2.


wildcard_constraints:
    case="|".join(CASE_KEYS),


rule online:
    message:
        "On-line Q-learning, {wildcards.case} case, on the actual plant over the flight"
    input:
        code=code("online.stage"),
        design=rules.offline_design.output.design,
        q_networks=rules.q_init.output.q_networks,
        optimum=rules.optimum.output.metrics,
        optimum_currents=rules.optimum.output.currents,
    output:
        metrics="results/online/{case}/metrics.json",
        verification="results/online/{case}/verification.csv",
        flight_log="results/online/{case}/flight_log.csv",
        networks="results/online/{case}/networks.npz",
    params:
        config_file=CONFIG_FILE,
        overrides="",      # an instance's --set seed=... (seeds.smk, sweeps.smk)
        outputs=output_options,
        values=lambda wildcards: sections("online.stage", cases=[wildcards.case]),
    resources:
        cpus_per_task=1, mem_mb=1500, runtime=20,   # measured: 0.6 GB, 10-35 s
    log:
        "logs/online/{case}.log",
    benchmark:
        "benchmarks/online/{case}.tsv"
    shell:
        "NUMBA_NUM_THREADS=1 python -m mhd_repro online {wildcards.case} "
        "--config {params.config_file} {params.overrides} --design {input.design} "
        "--q-networks {input.q_networks} --optimum-dir $(dirname {input.optimum}) "
        "{params.outputs} > {log} 2>&1"
