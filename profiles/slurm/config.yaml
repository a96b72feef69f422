# Cluster workflow profile: `snakemake --workflow-profile profiles/slurm sweep` submits each
# compute job (one design per seed, one optimum per factor, one on-line run per seed,
# factor and case) as its own SLURM job through snakemake-executor-plugin-slurm
# (`pip install -e '.[cluster]'`); the localrules (sweep configs, tables, figures) run on
# the submitting host. Run it on a login node, in a clone on a filesystem the compute
# nodes share, with the package installed editable in an environment they see.
#
# Accounts and partitions belong to the cluster, not to the workflow: give them on the
# command line, e.g.
#   --default-resources slurm_account=ACCOUNT slurm_partition=PARTITION
# (which replaces the defaults below; every sweep rule declares its own mem_mb, runtime
# and cpus_per_task), or --slurm-no-account on clusters without accounts.
executor: slurm
jobs: 100                      # SLURM jobs queued at once
latency-wait: 60               # s; shared filesystems show a job's outputs late
retries: 1                     # a node lost mid-job is not the workflow's fault
printshellcmds: true
show-failed-logs: true
# The same rerun decisions as profiles/default (code inputs and per-rule config params).
rerun-triggers: [mtime, params, input, code]
# For rules that declare no resources of their own.
default-resources:
  mem_mb: 2000
  runtime: 30                  # minutes
