# @package hydra
# Local parallel jobs with hydra-joblib-launcher: `imitcli sweep ... hydra/launcher=parallel`.
# n_jobs jobs at once, each job's torch/OpenMP limited to OMP_NUM_THREADS threads (set before the
# job imports torch), so that n_jobs x threads matches the cores: 2 x 1 on a 2-core machine.
# A 16-core machine: hydra.launcher.n_jobs=8 hydra.job.env_set.OMP_NUM_THREADS=2
defaults:
  - /hydra/launcher/joblib@launcher
  - _self_
launcher:
  n_jobs: 2
job:
  env_set:
    OMP_NUM_THREADS: "1"
    MKL_NUM_THREADS: "1"
