# @package hydra
# hydra-submitit-launcher on a SLURM cluster: one array job, one task per grid point.
# `imitcli sweep +experiment=fig9_beta0 hydra/launcher=slurm hydra.launcher.partition=cpu`
# Each task gets cpus_per_task cores and torch uses as many threads; set account, qos,
# partition, gres (e.g. gpu:1) for your site. A job that hit its time limit is resumed by
# re-running the same sweep with hydra.sweep.dir=<its folder> (finished runs are skipped).
defaults:
  - /hydra/launcher/submitit_slurm@launcher
  - _self_
launcher:
  timeout_min: 240
  cpus_per_task: 4
  mem_gb: 8
  tasks_per_node: 1
  nodes: 1
  array_parallelism: 64
job:
  env_set:
    OMP_NUM_THREADS: ${hydra.launcher.cpus_per_task}
    MKL_NUM_THREADS: ${hydra.launcher.cpus_per_task}
