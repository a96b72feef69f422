# Redraw figures and tables from the committed results alone, in seconds (a fresh clone
# has no trained networks, so the plain target would retrain the whole chain): only the
# rules that read saved results may run; every compute rule's outputs are taken as they
# are. A fresh clone's files all look new to Snakemake (it has no records of them yet),
# so touch the committed results first; `-f` redraws the target even if up to date:
#   git ls-files -z results | xargs -0 touch && snakemake --workflow-profile profiles/redraw -f figures/fig8_case3_q.png
cores: 2
printshellcmds: false
allowed-rules:
  - figure_q
  - figure_profiles
  - figure_offline_design
  - figure_learning_curves
  - tables
  - seed_statistics
  - claims
  - baseline_table
  - figure_baselines
