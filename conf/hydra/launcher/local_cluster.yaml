# @package hydra
# hydra-submitit-launcher on this machine: every job is its own process, started at once, logs
# and pickles in <sweep dir>/.submitit/. The same path a SLURM sweep takes, without a cluster.
# `imitcli sweep ... hydra/launcher=local_cluster`
defaults:
  - /hydra/launcher/submitit_local@launcher
  - _self_
launcher:
  timeout_min: 60
  cpus_per_task: 1
  tasks_per_node: 1
  nodes: 1
job:
  env_set:
    OMP_NUM_THREADS: "1"
    MKL_NUM_THREADS: "1"
