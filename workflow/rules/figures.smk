# Stage 5: figures and tables, from saved results only (no plant pass, no training), so
# restyling a figure reruns that figure and nothing upstream. Each rule lists as code
# inputs only the plotting modules it runs: editing plots/online.py reruns Figs. 4-9,
# plots/offline.py the off-line figure, tables.py the tables.

# The paper's figure numbers per case (Sec. VI, src/mhd_repro/cases.py).
Q_FIGURES = {key: case.q_figure_file for key, case in CASES.items()}
PROFILE_FIGURES = {key: case.profile_figure_file for key, case in CASES.items()}
CASE_OF_FIGURE = {name: case for figures in (Q_FIGURES, PROFILE_FIGURES)
                  for case, name in figures.items()}

FIGURES = (
    [f"figures/{name}_q.png" for name in Q_FIGURES.values()]
    + [f"figures/{name}_profiles.png" for name in PROFILE_FIGURES.values()]
    + ["figures/offline_design.png", "figures/plant_validation.png"]
)
TABLES = expand("results/tables/{table}.{ext}", table=["table1_cost_weights", "results"],
                ext=["csv", "md"])


# Cheap: a second or two each, on the submit host under a cluster profile.
localrules:
    figure_plant_validation,
    figure_q,
    figure_profiles,
    figure_offline_design,
    tables,


rule figure_plant_validation:
    message:
        "Figure: plant validation (profiles, convergence order, error over the grid)"
    input:
        code=code("plots.plant"),
        data=rules.plant_validation.output.figure_data,
    output:
        report("figures/plant_validation.png", caption="../report/plant_validation.rst",
               category="Plant"),
    log:
        "logs/figures/plant_validation.log",
    shell:
        "python -m mhd_repro plot-plant --data {input.data} --out {output} > {log} 2>&1"


rule figure_q:
    message:
        "Figure {wildcards.figure}: average Q per sensor, actual and network, against the "
        "time step"
    input:
        code=code("plots.online"),
        # the on-line outputs of the case this figure belongs to
        metrics=lambda w: expand(rules.online.output.metrics, case=CASE_OF_FIGURE[w.figure]),
        verification=lambda w: expand(rules.online.output.verification,
                                      case=CASE_OF_FIGURE[w.figure]),
    output:
        report("figures/{figure}_q.png", caption="../report/figure_q.rst",
               category="Paper figures", subcategory="Average Q (Figs. 4, 6, 8)"),
    wildcard_constraints:
        figure="|".join(Q_FIGURES.values()),
    params:
        case=lambda wildcards: CASE_OF_FIGURE[wildcards.figure],
    log:
        "logs/figures/{figure}_q.log",
    shell:
        "python -m mhd_repro plot-online q --metrics {input.metrics} "
        "--verification {input.verification} --out {output} > {log} 2>&1"


rule figure_profiles:
    message:
        "Figure {wildcards.figure}: Mach number and beam current along the channel at the "
        "report point, before and after"
    input:
        code=code("plots.online"),
        metrics=lambda w: expand(rules.online.output.metrics, case=CASE_OF_FIGURE[w.figure]),
    output:
        report("figures/{figure}_profiles.png", caption="../report/figure_profiles.rst",
               category="Paper figures", subcategory="Profiles (Figs. 5, 7, 9)"),
    wildcard_constraints:
        figure="|".join(PROFILE_FIGURES.values()),
    params:
        config_file=CONFIG_FILE,
        case=lambda wildcards: CASE_OF_FIGURE[wildcards.figure],
        values=sections("plots.online"),
    log:
        "logs/figures/{figure}_profiles.log",
    shell:
        "python -m mhd_repro plot-online profiles --config {params.config_file} "
        "--metrics {input.metrics} --out {output} > {log} 2>&1"


rule figure_offline_design:
    message:
        "Figure: off-line design vs. the direct optimum along the channel, both plants"
    input:
        code=code("plots.offline"),
        design=rules.offline_design.output.metrics,
        optimum=rules.optimum.output.metrics,
    output:
        report("figures/offline_design.png", caption="../report/offline_design.rst",
               category="Off-line design"),
    params:
        config_file=CONFIG_FILE,
        values=sections("plots.offline"),
    log:
        "logs/figures/offline_design.log",
    shell:
        "python -m mhd_repro plot-offline --config {params.config_file} "
        "--design-metrics {input.design} --optimum {input.optimum} --out {output} > {log} 2>&1"


rule tables:
    message:
        "Tables: Table I (cost weights) and the results table, CSV and Markdown"
    input:
        code=code("analysis.tables"),
        simultaneous=expand(rules.online.output.metrics, case="simultaneous"),
        sequential=expand(rules.online.output.metrics, case="sequential"),
        bootstrapped=expand(rules.online.output.metrics, case="bootstrapped"),
        optimum=rules.optimum.output.metrics,
    output:
        table_i_csv=report("results/tables/table1_cost_weights.csv",
                           caption="../report/table_i.rst", category="Paper figures",
                           subcategory="Tables (Table I, results)"),
        table_i_md="results/tables/table1_cost_weights.md",
        results_csv=report("results/tables/results.csv", caption="../report/results_table.rst",
                           category="Paper figures", subcategory="Tables (Table I, results)"),
        results_md="results/tables/results.md",
    params:
        config_file=CONFIG_FILE,
        outputs=output_options,
        values=sections("analysis.tables"),
    log:
        "logs/figures/tables.log",
    shell:
        "python -m mhd_repro tables --config {params.config_file} "
        "--simultaneous {input.simultaneous} --sequential {input.sequential} "
        "--bootstrapped {input.bootstrapped} --optimum {input.optimum} "
        "{params.outputs} > {log} 2>&1"
