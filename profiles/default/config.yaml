# Default workflow profile, picked up automatically by `snakemake` in this directory.
cores: 2
printshellcmds: true
show-failed-logs: true
# No software-env: the project has no conda envs on purpose (one pip-installed package).
# Code inputs (src/) and per-rule config params decide what reruns.
rerun-triggers: [mtime, params, input, code]
