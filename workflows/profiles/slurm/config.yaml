# Snakemake profile for a Slurm cluster (UNTESTED here: no Slurm on the development machine).
#   pip install snakemake-executor-plugin-slurm
#   snakemake -s workflows/collection.smk --profile workflows/profiles/slurm --config dir=... out=...
# Every job is one tool call on one thread (threads=1 in collection.sh), a few seconds and
# < 1 GB for 5k-vertex meshes; fm-network at the end needs more memory for many shapes
# (N K x N K dense: 100 shapes at K = 20 is 2000 x 2000).
executor: slurm
jobs: 200
latency-wait: 60
retries: 1
default-resources:
  slurm_partition: "normal"
  runtime: 30
  mem_mb: 2000
  cpus_per_task: 1
set-resources:
  network:
    runtime: 120
    mem_mb: 16000
    cpus_per_task: 8
set-threads:
  network: 8
